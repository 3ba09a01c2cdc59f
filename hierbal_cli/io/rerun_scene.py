"""The 3D scene of a recording, logged block by block (so that a run can be streamed while it runs):

``world/robots/<asset>``
    one static mesh (or primitive) per shape of the robot, drawn once per geometry and per run by
    time-varying ``InstancePoses3D`` (world placement; the mirror of a right link is the
    instance's scale): a mesh is stored once, whatever the number of runs
``world/<run>`` (the run's robot ``ROBOT_SPACING`` apart along y; everything below in its frame)
    ``label``                 the controller's name above its robot
    ``frames/<key>``, ``frames/<key>_d``, ``frames/com``, ``frames/com_d``  the frames of the
                              model's tasks by their keys (``hand_l``, ``hand_r`` on Talos) and,
                              for the hand task (the first ``frame6d``), their references; the CoM
                              frame C (CoM position, hip orientation) and its reference, as axes
    ``com/actual|desired``    the CoM and its reference (inside the pelvis);
    ``com/ground``, ``com/ground_desired``, ``com/plumb``  their projections on the floor and the
                              plumb line from the CoM: what the balance is about, visible from any side
    ``support/soles``, ``support/polygon``, ``support/cop``  the soles' outlines (the CoP
                              rectangles of the ``surface6d`` contacts), the support polygon (the
                              convex hull of them and of the point contacts) and the net CoP of
                              every contact, on the floor
    ``contacts/<contact>/force``   measured contact force, an arrow rising from below the floor
                              to the measured CoP (``FORCE_SCALE``), so no shin hides it
    ``contacts/<contact>/force_cmd``  commanded ``F_bal`` force at its CoP (a point contact: at
                              the point), thinner and lighter, drawn ``CMD_OFFSET`` outside the
                              contact so that it never lies under the measured one
    ``contacts/<contact>/cop``     measured CoP of each contact (``sole_l``, ``sole_r`` on Talos)
    ``loads/<name>``          external forces (``LOAD_SCALE`` up to ``LOAD_MAX_LENGTH``, labelled
                              in N): the hand loads hang
                              from the hands, a push ends at the point it acts on
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from hierbal_cli.base.structure import Structure

from .quantities import com_task, external_loads, hand_task
from .visual import compose, cop_offset, finite_rows, joint_placements, quat_xyzw_from_rot

#: Lateral distance between the robots of several runs [m] (along world y).
ROBOT_SPACING = 1.2
#: Contact-force arrow scale [m/N] (1 mm per newton: the weight of Talos is ~0.9 m).
FORCE_SCALE = 1e-3
#: External-load arrow scale [m/N] (hand loads of a few kg), up to LOAD_MAX_LENGTH [m] (pushes of a
#: few hundred N); the label gives the force.
LOAD_SCALE = 1e-2
LOAD_MAX_LENGTH = 0.5
#: Outward offset of the commanded sole force from the measured one [m].
CMD_OFFSET = 0.04
#: Height of a run's label [m].
LABEL_HEIGHT = 1.95
#: Timeline of the recording; values are seconds of simulated time.
TIMELINE = "sim_time"

_CORNERS = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]])
_GROUND = np.array([1.0, 1.0, 0.0])
_ABOVE = np.array([0.0, 0.0, 0.002])  # floor markers drawn just above the net CoP they sit on


class RunRecord(Protocol):
    """What a track shows of a run: a :class:`~hierbal_cli.sim.SimResult`, or a run in progress
    with the attributes it already has."""

    experiment: str
    hierarchy: str
    model: str
    options: dict
    series: dict
    joint_names: list[str]
    description: str


@dataclass
class Track:
    """One run in a recording: its entity name, the paper's label, colour, lateral place and data
    (a :class:`~hierbal_cli.sim.SimResult`, or a run in progress with the same attributes)."""

    name: str
    label: str
    color: tuple[int, int, int]
    offset_y: float
    res: RunRecord

    @property
    def series(self) -> dict:
        return self.res.series


def shade(rgb, f: float) -> tuple[int, int, int]:
    """Blend towards white (f > 0) or black (f < 0)."""
    c = np.asarray(rgb, dtype=float)
    c = c + (255.0 - c) * f if f >= 0 else c * (1.0 + f)
    r, g, b = (int(round(v)) for v in np.clip(c, 0, 255))
    return r, g, b


def frame_axes(st: Structure) -> list[tuple[str, float]]:
    """The frames drawn as axes (entity ``frames/<name>``) with their length [m]: every task
    frame by its key (the hand task's also ``<key>_d``, its reference), the CoM frame ``com`` and
    ``com_d``."""
    hand, com = hand_task(st), com_task(st)
    out: list[tuple[str, float]] = []
    for t in st.tasks:
        if t.type == "posture" or t is com:
            continue
        out += [(key, 0.12) for key in t.keys]
        if t is hand:
            out += [(f"{key}_d", 0.07) for key in t.keys]
    if com is not None:
        out += [("com", 0.18), ("com_d", 0.10)]
    return out


def log_scene_static(rec, assets, tracks, structure: Structure, opacity: float = 1.0) -> None:
    """What does not change: the axes convention, the meshes (once), each run's place and label
    and the styles of its overlays (its contacts and frames: ``structure``'s)."""
    import rerun as rr

    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    for a in assets:
        _log_asset(rec, f"world/robots/{a.key}", a, len(a.members) * len(tracks), opacity)
    for tr in tracks:
        p, light = f"world/{tr.name}", shade(tr.color, 0.55)
        rec.log(p, rr.Transform3D(translation=[0.0, tr.offset_y, 0.0]), static=True)
        rec.log(
            f"{p}/label",
            rr.Points3D(
                [[0.0, 0.0, LABEL_HEIGHT]],
                radii=0.005,
                colors=[tr.color],
                labels=[tr.label],
                show_labels=True,
            ),
            static=True,
        )
        styles = {
            "com/actual": rr.Points3D.from_fields(colors=[(255, 140, 0)], radii=[0.025]),
            "com/desired": rr.Points3D.from_fields(colors=[(0, 200, 120)], radii=[0.018]),
            "com/ground": rr.Points3D.from_fields(colors=[(255, 140, 0)], radii=[0.014]),
            "com/ground_desired": rr.Points3D.from_fields(colors=[(0, 200, 120)], radii=[0.010]),
            "com/plumb": rr.LineStrips3D.from_fields(colors=[(255, 140, 0)], radii=[0.003]),
            "support/soles": rr.LineStrips3D.from_fields(colors=[(150, 150, 150)], radii=[0.003]),
            "support/polygon": rr.LineStrips3D.from_fields(colors=[tr.color], radii=[0.005]),
            "support/cop": rr.Points3D.from_fields(colors=[(255, 255, 255)], radii=[0.02]),
        }
        for side in (c.name for c in structure.contacts):
            styles[f"contacts/{side}/force"] = rr.Arrows3D.from_fields(
                colors=[tr.color], radii=[0.009]
            )
            styles[f"contacts/{side}/force_cmd"] = rr.Arrows3D.from_fields(
                colors=[light], radii=[0.004]
            )
            styles[f"contacts/{side}/cop"] = rr.Points3D.from_fields(
                colors=[(230, 60, 0)], radii=[0.012]
            )
        for ent, style in styles.items():
            rec.log(f"{p}/{ent}", style, static=True)
        for key, length in frame_axes(structure):
            rec.log(f"{p}/frames/{key}", rr.TransformAxes3D(length), static=True)


def _log_asset(rec, ent: str, a, n: int, opacity: float) -> None:
    """One shape, static; a primitive repeats its size for its ``n`` instances."""
    import rerun as rr

    rgba = tuple(int(round(255 * c)) for c in a.color[:3]) + (
        int(round(255 * a.color[3] * opacity)),
    )
    if a.kind == "mesh":
        rec.log(ent, rr.Asset3D(path=a.mesh_path, albedo_factor=rgba), static=True)
    elif a.kind == "box":
        rec.log(
            ent, rr.Boxes3D(half_sizes=[a.size] * n, colors=[rgba], fill_mode="solid"), static=True
        )
    elif a.kind == "cylinder":
        rec.log(
            ent,
            rr.Cylinders3D(
                radii=[a.size[0]] * n, lengths=[a.size[1]] * n, colors=[rgba], fill_mode="solid"
            ),
            static=True,
        )
    elif a.kind == "sphere":
        rec.log(
            ent,
            rr.Ellipsoids3D(half_sizes=[[a.size[0]] * 3] * n, colors=[rgba], fill_mode="solid"),
            static=True,
        )


@dataclass
class _Kinematics:
    """World placements of one run at the block's frames: geometries and the operational frames
    (the structure's: contacts', then tasks'), from the recorded configurations (rows past the
    run's end hold its last pose)."""

    quat_wg: np.ndarray  # (F, G, 4)
    p_wg: np.ndarray  # (F, G, 3) in the run's frame
    R_wf: np.ndarray  # (F, frames, 3, 3) in the order of structure.frames
    p_wf: np.ndarray  # (F, frames, 3)
    R_wj: np.ndarray  # (F, nj, 3, 3) joints, for frames of external loads
    p_wj: np.ndarray


def _kinematics(robot, visual, S: dict, rows: np.ndarray, n_rows: int) -> _Kinematics:
    Q = finite_rows(S["q"][np.minimum(rows, n_rows - 1)], robot.q0)
    R_wj, p_wj = joint_placements(robot.model, Q)
    geoms = visual.geometries
    if geoms:
        R_wg, p_wg = compose(
            R_wj,
            p_wj,
            np.array([g.parent_joint for g in geoms]),
            np.stack([g.R_jg for g in geoms]),
            np.stack([g.p_jg for g in geoms]),
        )
        quat_wg = quat_xyzw_from_rot(R_wg)
    else:
        quat_wg, p_wg = np.zeros((len(rows), 0, 4)), np.zeros((len(rows), 0, 3))
    frames = [robot.model.frames[robot.frame_ids[k]] for k in robot.structure.frame_keys]
    R_wf, p_wf = compose(
        R_wj,
        p_wj,
        np.array([f.parentJoint for f in frames]),
        np.stack([np.array(f.placement.rotation) for f in frames]),
        np.stack([np.array(f.placement.translation) for f in frames]),
    )
    return _Kinematics(quat_wg, p_wg, R_wf, p_wf, R_wj, p_wj)


def log_scene_block(
    rec, robot, visual, assets, tracks, rows: np.ndarray, n_rows: list[int]
) -> None:
    """The 3D frames at the series rows ``rows`` (one time stamp each) of every track;
    ``n_rows[i]``: the rows track i has (its robot holds its last pose after them, its overlays
    stop)."""
    import rerun as rr

    rows = np.asarray(rows, dtype=int)
    live = [i for i, n in enumerate(n_rows) if n > 0]
    if rows.size == 0 or not live:
        return
    longest = max(live, key=lambda i: n_rows[i])
    t = tracks[longest].series["t"][np.minimum(rows, n_rows[longest] - 1)]
    kin = {i: _kinematics(robot, visual, tracks[i].series, rows, n_rows[i]) for i in live}
    _log_robots(
        rec,
        visual,
        assets,
        [tracks[i] for i in live],
        [kin[i] for i in live],
        rr.TimeColumn(TIMELINE, duration=t),
    )
    for i in live:
        sel = rows < n_rows[i]
        if np.any(sel):
            _log_overlays(
                rec,
                robot,
                tracks[i],
                rows[sel],
                kin[i],
                sel,
                rr.TimeColumn(TIMELINE, duration=t[sel]),
            )


def _log_robots(rec, visual, assets, tracks, kins, times) -> None:
    """Every asset's instances: its member geometries × the runs, at the block's frames."""
    import rerun as rr

    F = kins[0].p_wg.shape[0]
    for a in assets:
        m = list(a.members)
        p = np.concatenate(
            [k.p_wg[:, m] + np.array([0.0, tr.offset_y, 0.0]) for tr, k in zip(tracks, kins)],
            axis=1,
        )  # (F, M K, 3)
        quat = np.concatenate([k.quat_wg[:, m] for k in kins], axis=1)
        n = p.shape[1]
        if a.kind == "mesh":
            scales = np.tile(np.array([visual.geometries[g].scale for g in m] * len(kins)), (F, 1))
            cols = rr.InstancePoses3D.columns(
                translations=p.reshape(-1, 3), quaternions=quat.reshape(-1, 4), scales=scales
            )
        elif a.kind == "box":
            cols = rr.Boxes3D.columns(centers=p.reshape(-1, 3), quaternions=quat.reshape(-1, 4))
        elif a.kind == "cylinder":
            cols = rr.Cylinders3D.columns(centers=p.reshape(-1, 3), quaternions=quat.reshape(-1, 4))
        else:
            cols = rr.Ellipsoids3D.columns(
                centers=p.reshape(-1, 3), quaternions=quat.reshape(-1, 4)
            )
        rec.send_columns(
            f"world/robots/{a.key}", indexes=[times], columns=cols.partition([n] * F), strict=True
        )


def _log_overlays(rec, robot, tr: Track, rows, kin: _Kinematics, sel, times) -> None:
    """One run's frames, CoM, support and contact overlays and loads at ``rows``."""
    import rerun as rr

    S, p, st = tr.series, f"world/{tr.name}", robot.structure
    R_wf, p_wf = kin.R_wf[sel], kin.p_wf[sel]
    quat_wf = quat_xyzw_from_rot(R_wf)
    com = S["com"][rows]
    hand, com_t = hand_task(st), com_task(st)
    poses = {}
    for t in st.tasks:
        if t.type == "posture" or t is com_t:
            continue
        for f, key in enumerate(t.keys):
            i = st.frame_index(key)
            poses[key] = (p_wf[:, i], quat_wf[:, i])
            if t is hand:
                poses[f"{key}_d"] = (S["hand_pos_d"][rows, f], S["hand_quat_d"][rows, f])
    points = {
        "com/actual": com,
        "com/ground": com * _GROUND + _ABOVE,
        "support/cop": _net_cop(S, rows),
    }
    if com_t is not None:
        com_d = S["com_d"][rows]
        poses["com"] = (com, quat_wf[:, st.frame_index(com_t.keys[0])])
        poses["com_d"] = (com_d, S["hip_quat_d"][rows])
        points["com/desired"] = com_d
        points["com/ground_desired"] = com_d * _GROUND + 2 * _ABOVE
    for key, (pos, quat) in poses.items():
        rec.send_columns(
            f"{p}/frames/{key}",
            indexes=[times],
            columns=rr.Transform3D.columns(translation=pos, quaternion=quat),
            strict=True,
        )
    for key, pos in points.items():
        send_points(rec, f"{p}/{key}", times, pos)
    send_strips(rec, f"{p}/com/plumb", times, [[np.stack([c, c * _GROUND])] for c in com])
    soles = [
        _sole_outline(c, R_wf[:, i], p_wf[:, i])
        for i, c in enumerate(st.contacts)
        if c.type == "surface6d"
    ]  # (F, 5, 3) each
    points_c = [p_wf[:, i][:, None, :] for i, c in enumerate(st.contacts) if c.type != "surface6d"]
    send_strips(
        rec,
        f"{p}/support/soles",
        times,
        [list(row) for row in zip(*soles)] if soles else [[]] * len(rows),
    )
    corners = [o[:, :4] for o in soles] + points_c  # (F, k, 3) each
    send_strips(
        rec,
        f"{p}/support/polygon",
        times,
        [[_hull_loop(np.concatenate(row))] for row in zip(*corners)]
        if corners
        else [[]] * len(rows),
    )
    _log_contacts(rec, p, st, S, rows, R_wf, p_wf, times)
    _log_loads(rec, robot, p, tr.res, rows, kin, sel, times)


def _log_contacts(rec, p: str, st: Structure, S: dict, rows, R_wf, p_wf, times) -> None:
    """Measured and commanded forces of every contact with their CoPs (a point contact's at its
    point); the commanded arrow ``CMD_OFFSET`` to the outer side of the contact (away from the
    middle of the contacts along its frame's y)."""
    F_bal = S["F_bal"][rows]
    middle = p_wf[:, : st.n_contacts].mean(axis=1)  # (F, 3)
    for i, (c, sl) in enumerate(zip(st.contacts, st.force_slices())):
        ent = f"{p}/contacts/{c.name}"
        cop = S["cop_world"][rows, i]
        f_w = np.einsum("fij,fj->fi", R_wf[:, i], S["F_sole"][rows, i, :3]) * FORCE_SCALE
        send_arrows(rec, f"{ent}/force", times, cop - f_w, f_w)
        send_points(rec, f"{ent}/cop", times, cop)
        f = F_bal[:, sl.start : sl.start + 3]
        if c.type == "surface6d":
            n_w = R_wf[:, i, :, 2]
            cop_cmd = p_wf[:, i] + cop_offset(n_w, f, F_bal[:, sl.start + 3 : sl.start + 6])
        else:
            cop_cmd = p_wf[:, i]
        y = R_wf[:, i, :, 1]
        side = np.where(np.einsum("fi,fi->f", p_wf[:, i] - middle, y) < 0.0, -1.0, 1.0)
        outward = y * (CMD_OFFSET * side)[:, None]
        f_cmd = f * FORCE_SCALE
        send_arrows(rec, f"{ent}/force_cmd", times, cop_cmd + outward - f_cmd, f_cmd)


def _log_loads(rec, robot, p: str, res, rows, kin: _Kinematics, sel, times) -> None:
    """External forces: a hand load hangs from its hand, a push ends where it acts."""
    import rerun as rr

    for load in external_loads(robot, res, rows):
        norm = np.linalg.norm(load.force, axis=1, keepdims=True)
        with np.errstate(divide="ignore", invalid="ignore"):
            vec = np.where(norm > 0, load.force / norm, 0.0) * np.minimum(
                norm * LOAD_SCALE, LOAD_MAX_LENGTH
            )
        if load.point is not None:
            at = load.point
        else:
            f = robot.model.frames[robot.model.getFrameId(load.frame)]
            _, at = compose(
                kin.R_wj[sel],
                kin.p_wj[sel],
                np.array([f.parentJoint]),
                np.array([f.placement.rotation]),
                np.array([f.placement.translation]),
            )
            at = at[:, 0]
        origin = at if load.name.startswith("load_") else at - vec
        ent = f"{p}/loads/{load.name}"
        rec.log(
            ent,
            rr.Arrows3D.from_fields(colors=[(200, 40, 200)], radii=[0.008], show_labels=True),
            static=True,
        )
        labels = [f"{np.linalg.norm(f):.0f} N" for f in load.force]
        send_arrows(rec, ent, times, origin, vec, labels=labels)


def _net_cop(S: dict, rows) -> np.ndarray:
    """CoP of every contact together [m, world]: the CoPs weighted by their normal forces (NaN in
    flight)."""
    fz = S["F_sole"][rows, :, 2]  # (F, k) along each contact's normal
    tot = fz.sum(axis=1, keepdims=True)
    cop = np.nan_to_num(S["cop_world"][rows])
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.einsum("fs,fsi->fi", np.where(fz > 0, fz, 0.0), cop) / tot
    out[(tot[:, 0] <= 1e-9)] = np.nan
    return out


def _sole_outline(contact, R_ws, p_ws) -> np.ndarray:
    """(F, 5, 3) closed rectangle of a ``surface6d`` contact's CoP limits, in world coordinates."""
    (x0, x1), (y0, y1) = contact.cop_x, contact.cop_y
    local = np.column_stack(
        [np.where(_CORNERS[:, 0] == 0, x0, x1), np.where(_CORNERS[:, 1] == 0, y0, y1), np.zeros(5)]
    )
    return np.einsum("fij,cj->fci", R_ws, local) + p_ws[:, None, :]


def _hull_loop(points: np.ndarray) -> np.ndarray:
    """Closed convex hull (monotone chain) of points projected on the floor, (h + 1, 3) at z = 0."""
    pts = sorted({(round(float(x), 9), round(float(y), 9)) for x, y in points[:, :2]})
    if len(pts) < 3:
        return np.array([[x, y, 0.0] for x, y in pts + pts[:1]])

    def half(seq):
        out = []
        for q in seq:
            while (
                len(out) >= 2
                and (
                    (out[-1][0] - out[-2][0]) * (q[1] - out[-2][1])
                    - (out[-1][1] - out[-2][1]) * (q[0] - out[-2][0])
                )
                <= 0
            ):
                out.pop()
            out.append(q)
        return out[:-1]

    loop = half(pts) + half(pts[::-1])
    return np.array([[x, y, 0.0] for x, y in loop + loop[:1]])


def _valid_rows(*arrays) -> np.ndarray:
    ok = np.ones(len(arrays[0]), dtype=bool)
    for a in arrays:
        ok &= np.all(np.isfinite(np.asarray(a, dtype=float).reshape(len(a), -1)), axis=1)
    return ok


def send_arrows(rec, ent: str, times, origins, vectors, labels=None) -> None:
    """Arrows3D with one arrow on the rows where both are finite and the vector is not zero, none
    elsewhere (no contact, no load)."""
    import rerun as rr

    ok = _valid_rows(origins, vectors) & (np.linalg.norm(np.nan_to_num(vectors), axis=1) > 0)
    kw = {"labels": [lb for lb, keep in zip(labels, ok) if keep]} if labels is not None else {}
    if not np.any(ok):
        kw = {}
    cols = rr.Arrows3D.columns(
        origins=np.asarray(origins)[ok], vectors=np.asarray(vectors)[ok], **kw
    )
    rec.send_columns(ent, indexes=[times], columns=cols.partition(ok.astype(np.int64)), strict=True)


def send_points(rec, ent: str, times, positions) -> None:
    """Points3D with one point on the rows where it is finite, none elsewhere."""
    import rerun as rr

    ok = _valid_rows(positions)
    cols = rr.Points3D.columns(positions=np.asarray(positions)[ok]).partition(ok.astype(np.int64))
    rec.send_columns(ent, indexes=[times], columns=cols, strict=True)


def send_strips(rec, ent: str, times, strips_per_row: list) -> None:
    """LineStrips3D with the given strips (each a list of (k, 3) points) on each row."""
    import rerun as rr

    flat = [np.asarray(s, dtype=float) for row in strips_per_row for s in row]
    lengths = [len(row) for row in strips_per_row]
    cols = rr.LineStrips3D.columns(strips=flat).partition(lengths)
    rec.send_columns(ent, indexes=[times], columns=cols, strict=True)
