"""The robot's visual model for the recordings: the URDF's visual geometries placed on the joints
of the reduced model, grouped by mesh so that each mesh is stored once, and the vectorised
kinematics that place them (and the operational frames) at recorded configurations."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from ..errors import ModelError

_ASSET_SUFFIXES = (".stl", ".obj", ".glb", ".gltf", ".ply")


@dataclass(frozen=True)
class VisualGeometry:
    """One visual geometry of the URDF, attached to a joint of the reduced model.

    ``R_jg``, ``p_jg``: placement of the geometry frame g in its parent joint frame j.
    ``kind``: ``"mesh"`` (``mesh_path``, ``scale``), ``"box"`` (``size`` = half sizes [m]),
    ``"cylinder"`` (``size`` = (radius, length) [m], axis z) or ``"sphere"`` (``size`` = (radius,)).
    """

    name: str
    parent_joint: int
    R_jg: np.ndarray  # (3, 3)
    p_jg: np.ndarray  # (3,)
    kind: str
    color: tuple[float, float, float, float]  # RGBA in [0, 1]
    mesh_path: Path | None = None
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    size: tuple[float, ...] = ()


@dataclass(frozen=True)
class RobotVisual:
    """The visual geometries of a robot, placed on the joints of ``robot.model``."""

    geometries: tuple[VisualGeometry, ...]
    skipped: tuple[str, ...]  # geometries that cannot be drawn (unsupported mesh format or shape)


def load_visual(robot) -> RobotVisual:
    """Visual geometry of ``robot``'s URDF, reduced like ``robot.model`` (locked joints, stance).

    The full model (free-flyer root) and its VISUAL GeometryModel are reduced together, so
    geometries on locked links are re-attached with their placement at the stance angles. The
    reduced joint order must equal ``robot.model``'s. Takes about 0.5 s for Talos (mesh loading).
    """
    cfg = robot.config
    urdf = str(cfg.urdf_path)
    full = pin.buildModelFromUrdf(urdf, pin.JointModelFreeFlyer())
    try:
        geom = pin.buildGeomFromUrdf(
            full, urdf, pin.GeometryType.VISUAL, package_dirs=[str(p) for p in cfg.package_dirs]
        )
    except (ValueError, RuntimeError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ModelError(
            f"the visual meshes of {cfg.urdf_path} do not load ({msg}): check [urdf] package_dirs "
            f"in {cfg.toml_path.name}"
        ) from None
    q_ref = pin.neutral(full)
    for jn, val in cfg.stance.items():
        if full.existJointName(jn):
            q_ref[full.joints[full.getJointId(jn)].idx_q] = val
    lock_ids = [full.getJointId(j) for j in cfg.locked]
    if lock_ids:
        reduced, geoms = pin.buildReducedModel(full, [geom], lock_ids, q_ref)
        geom = geoms[0]
    else:
        reduced = full
    if list(reduced.names) != list(robot.model.names):
        raise ModelError(
            f"the reduced visual model of {robot.name} has another joint order than the robot "
            f"model: rebuild both from the same TOML ({cfg.toml_path.name})"
        )

    out: list[VisualGeometry] = []
    skipped: list[str] = []
    used: set[str] = set()
    for go in geom.geometryObjects:
        name = unique_name(re.sub(r"[^A-Za-z0-9_.-]", "_", go.name), used)
        shape = type(go.geometry).__name__
        r, g, b, a = (float(c) for c in np.clip(np.asarray(go.meshColor, dtype=float), 0.0, 1.0))
        common: dict[str, Any] = dict(
            name=name,
            parent_joint=int(go.parentJoint),
            R_jg=np.array(go.placement.rotation),
            p_jg=np.array(go.placement.translation),
            color=(r, g, b, a),
        )
        if shape == "Box":
            half = tuple(float(h) for h in go.geometry.halfSide)
            out.append(VisualGeometry(kind="box", size=half, **common))
        elif shape == "Cylinder":
            out.append(
                VisualGeometry(
                    kind="cylinder",
                    size=(float(go.geometry.radius), 2.0 * float(go.geometry.halfLength)),
                    **common,
                )
            )
        elif shape == "Sphere":
            out.append(VisualGeometry(kind="sphere", size=(float(go.geometry.radius),), **common))
        elif Path(go.meshPath).suffix.lower() in _ASSET_SUFFIXES and Path(go.meshPath).is_file():
            sx, sy, sz = (float(s) for s in go.meshScale)
            out.append(
                VisualGeometry(
                    kind="mesh",
                    mesh_path=Path(go.meshPath),
                    scale=(sx, sy, sz),
                    **common,
                )
            )
        else:
            skipped.append(go.name)
    return RobotVisual(tuple(out), tuple(skipped))


def unique_name(name: str, used: set[str]) -> str:
    """``name``, or ``name_<i>`` if already in ``used``; added to ``used``."""
    base, i = name, 1
    while name in used:
        name, i = f"{base}_{i}", i + 1
    used.add(name)
    return name


def quat_xyzw_from_rot(R: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(x, y, z, w)``, ``w ≥ 0``, of rotation matrices ``R (..., 3, 3)``.

    Vectorised Shepperd's method (the branch with the largest pivot per matrix).
    """
    R = np.asarray(R, dtype=float)
    shape = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    m00, m11, m22 = R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]
    case = np.argmax(np.stack([m00 + m11 + m22, m00, m11, m22], axis=1), axis=1)
    q = np.empty((R.shape[0], 4))
    for c in range(4):
        sel = case == c
        if not np.any(sel):
            continue
        r = R[sel]
        d = r[:, 0, 0], r[:, 1, 1], r[:, 2, 2]
        if c == 0:
            s = 2.0 * np.sqrt(np.maximum(1.0 + d[0] + d[1] + d[2], 1e-300))
            q[sel] = np.stack(
                [
                    (r[:, 2, 1] - r[:, 1, 2]) / s,
                    (r[:, 0, 2] - r[:, 2, 0]) / s,
                    (r[:, 1, 0] - r[:, 0, 1]) / s,
                    0.25 * s,
                ],
                axis=1,
            )
        elif c == 1:
            s = 2.0 * np.sqrt(np.maximum(1.0 + d[0] - d[1] - d[2], 1e-300))
            q[sel] = np.stack(
                [
                    0.25 * s,
                    (r[:, 0, 1] + r[:, 1, 0]) / s,
                    (r[:, 0, 2] + r[:, 2, 0]) / s,
                    (r[:, 2, 1] - r[:, 1, 2]) / s,
                ],
                axis=1,
            )
        elif c == 2:
            s = 2.0 * np.sqrt(np.maximum(1.0 + d[1] - d[0] - d[2], 1e-300))
            q[sel] = np.stack(
                [
                    (r[:, 0, 1] + r[:, 1, 0]) / s,
                    0.25 * s,
                    (r[:, 1, 2] + r[:, 2, 1]) / s,
                    (r[:, 0, 2] - r[:, 2, 0]) / s,
                ],
                axis=1,
            )
        else:
            s = 2.0 * np.sqrt(np.maximum(1.0 + d[2] - d[0] - d[1], 1e-300))
            q[sel] = np.stack(
                [
                    (r[:, 0, 2] + r[:, 2, 0]) / s,
                    (r[:, 1, 2] + r[:, 2, 1]) / s,
                    0.25 * s,
                    (r[:, 1, 0] - r[:, 0, 1]) / s,
                ],
                axis=1,
            )
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0] *= -1.0
    return q.reshape(*shape, 4)


def joint_placements(model, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World placements of all joints at the configurations ``Q (F, nq)``.

    Returns ``R_wj (F, njoints, 3, 3)`` and ``p_wj (F, njoints, 3)`` (Pinocchio's ``oMi``).
    """
    data = model.createData()
    F, nj = Q.shape[0], model.njoints
    R_wj = np.empty((F, nj, 3, 3))
    p_wj = np.empty((F, nj, 3))
    for k in range(F):
        pin.forwardKinematics(model, data, Q[k])
        for j, oMi in enumerate(data.oMi):
            R_wj[k, j] = oMi.rotation
            p_wj[k, j] = oMi.translation
    return R_wj, p_wj


def compose(R_wj, p_wj, parents, R_jx, p_jx) -> tuple[np.ndarray, np.ndarray]:
    """World placements of objects x fixed on joints: ``oMx = oMi[parent] * jMx``.

    ``R_wj (F, nj, 3, 3)``, ``parents (G,)``, ``R_jx (G, 3, 3)``, ``p_jx (G, 3)`` →
    ``R_wx (F, G, 3, 3)``, ``p_wx (F, G, 3)``.
    """
    Rp = R_wj[:, parents]  # (F, G, 3, 3)
    R_wx = np.einsum("fgij,gjk->fgik", Rp, R_jx)
    p_wx = np.einsum("fgij,gj->fgi", Rp, p_jx) + p_wj[:, parents]
    return R_wx, p_wx


def finite_rows(Q: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Replace configurations with NaN/Inf by the previous finite one (a corrupted sensor step)."""
    Q = np.array(Q, dtype=float)
    bad = ~np.all(np.isfinite(Q), axis=1)
    if not np.any(bad):
        return Q
    last = np.asarray(fallback, dtype=float)
    for k in range(len(Q)):
        if bad[k]:
            Q[k] = last
        else:
            last = Q[k]
    return Q


def cop_offset(n_w: np.ndarray, f_w: np.ndarray, m_w: np.ndarray) -> np.ndarray:
    """CoP of a wrench (f, m) given at a sole origin, relative to it: ``r = n × m / (n·f)``.

    ``n_w (..., 3)`` the sole normal; all in world axes. NaN where ``n·f ≤ 0`` (no contact).
    """
    fn = np.sum(n_w * f_w, axis=-1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.cross(n_w, m_w) / fn
    r[np.broadcast_to(fn <= 1e-9, r.shape)] = np.nan
    return r


@dataclass(frozen=True)
class MeshAsset:
    """One shape drawn for several geometries: a mesh file (or primitive) with one colour, stored
    once in a recording and drawn once per member geometry and run (instancing).

    ``members``: indices into :attr:`RobotVisual.geometries` (a left link and its mirrored right
    twin share one STL file; the mirror is the member's ``scale``).
    """

    key: str  # entity name, unique within the robot
    kind: str
    members: tuple[int, ...]
    color: tuple[float, float, float, float]
    mesh_path: Path | None = None
    size: tuple[float, ...] = ()


def mesh_assets(visual: RobotVisual) -> tuple[MeshAsset, ...]:
    """The geometries of ``visual`` grouped by shape and colour (Talos: 52 geometries, 29 assets)."""
    groups: dict[tuple, list[int]] = {}
    for i, g in enumerate(visual.geometries):
        shape = (str(g.mesh_path),) if g.kind == "mesh" else tuple(round(x, 9) for x in g.size)
        key = (g.kind, shape, tuple(round(c, 6) for c in g.color))
        groups.setdefault(key, []).append(i)
    out: list[MeshAsset] = []
    used: set[str] = set()
    for (kind, _, _), members in groups.items():
        g = visual.geometries[members[0]]
        stem = g.mesh_path.stem if kind == "mesh" and g.mesh_path is not None else g.name
        out.append(
            MeshAsset(
                key=unique_name(re.sub(r"[^A-Za-z0-9_.-]", "_", stem), used),
                kind=kind,
                members=tuple(members),
                color=g.color,
                mesh_path=g.mesh_path,
                size=g.size,
            )
        )
    return tuple(out)
