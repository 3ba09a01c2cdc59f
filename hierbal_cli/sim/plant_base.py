"""What the two simulation plants share: input checks, the mass mismatch, contact bookkeeping.

:class:`~hierbal_cli.sim.RigidContactPlant` (Pinocchio, rigid 6D sole contacts) and
:class:`~hierbal_cli.mujoco_plant.MujocoPlant` (MuJoCo, soft unilateral contacts) simulate the
same robot behind the same interface; this module holds the logic that is the same in both, so
that both validate their input with the same rules and the same error messages.

Notation (as in the plants): ``n`` actuated joints, ``q ∈ R^nq = (p, quat_xyzw, θ)``,
``v ∈ R^nv = (v_B, ω_B, θ̇)`` with ``nv = n + 6``, ``tau ∈ R^n`` the joint torques, ``k``
contacts (the model's: soles, ``surface6d``, and points, ``point3d``) with reference
placements ``oMc_ref_i`` fixed at ``reset``, and external
wrenches ``w_ext = (f [N], m [Nm]) ∈ R^6`` in world axes at a frame origin.

Plain functions, plus :class:`PlantBase`, the few state accessors that both plants define in the
same way. Everything raises :class:`~hierbal_cli.errors.PlantError` on bad input.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Callable, Mapping

import numpy as np
import pinocchio as pin

from hierbal_cli.base.contract import CONSTANTS

from ..arguments import NotNumbers, float_array, integer, number, shown
from ..errors import PlantError

__all__ = [
    "PlantBase",
    "base_state",
    "com_shift",
    "contact_errors",
    "external_wrenches",
    "frame_id",
    "joint_torques",
    "ground_friction",
    "joint_vector",
    "mass_factors",
    "offset_com",
    "placement_errors",
    "plant_contacts",
    "scale_inertias",
    "state_vector",
    "substep_count",
]


# --------------------------------------------------------------------------- construction


#: The control periods a plant takes [s] (a step of 1 µs to 0.1 s).
DT_RANGE = (1e-6, 0.1)


def control_period(dt) -> float:
    """The plant's control period ``dt`` [s], a finite number in :data:`DT_RANGE`."""
    return number(dt, "plant dt", PlantError, *DT_RANGE, " s")


def substep_count(substeps) -> int:
    """The number of sub-steps per control period: an integer from 1 to 1000."""
    return integer(substeps, "plant substeps", PlantError, 1, 1000)


def joint_vector(value, n: int, what: str) -> np.ndarray:
    """A per-joint friction coefficient (``b`` [Nms/rad], ``c`` [Nm]) as an (n,) array.

    ``value``: a scalar (the same for every joint) or an (n,) array, finite, in
    [0, :data:`MAX_JOINT_FRICTION`].
    """
    try:
        arr = float_array(value, copy=True)
    except NotNumbers:
        arr = np.full(1, math.nan)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if (
        arr.shape != (n,)
        or not np.isfinite(arr).all()
        or (arr < 0).any()
        or (arr > MAX_JOINT_FRICTION).any()
    ):
        raise PlantError(
            f"{what} must be a finite scalar or ({n},) array in [0, {MAX_JOINT_FRICTION:g}], got "
            f"{shown(value)}"
        )
    return arr


def ground_friction(value) -> float:
    """The ground's friction coefficient μ of a plant, a finite number in
    (0, :data:`MAX_CONTACT_MU`]."""
    return number(value, "friction", PlantError, 0.0, MAX_CONTACT_MU, open_lo=True)


def plant_contacts(robot, contacts=None) -> tuple:
    """The contacts a plant holds (:class:`~hierbal_cli.base.structure.Contact` of the model's
    structure, each with its own model: type, f_min, μ, the sole rectangle ``cop_x`` × ``cop_y``
    of a ``surface6d`` contact, the ``normal`` of a ``point3d`` one).

    ``contacts``: names of the structure's contacts (default all, in declaration order); refused
    unless they are distinct declared names, at least one."""
    declared = {c.name: c for c in robot.structure.contacts}
    if contacts is None:
        return tuple(declared.values())
    names = ", ".join(declared)
    if (
        isinstance(contacts, str)
        or not isinstance(contacts, (list, tuple))
        or not all(isinstance(c, str) for c in contacts)
    ):
        raise PlantError(
            f"contacts must be a list of contact names ({names}), got {shown(contacts)}"
        )
    if not contacts:
        raise PlantError(f"contacts is empty: give at least one of {names} (default: all)")
    if len(set(contacts)) != len(contacts):
        raise PlantError(f"contacts must be distinct, got {shown(contacts)}")
    for c in contacts:
        if c not in declared:
            raise PlantError(
                f"contacts: {c!r} is not a contact of the model {robot.name!r}: use one of {names}"
            )
    return tuple(declared[c] for c in contacts)


def contact_errors(refs, placements, points=()) -> np.ndarray:
    """(k, 6) contact errors of pin.SE3 pairs: ``log6(oMc_ref_i⁻¹ · oMc_i)`` (linear [m], angular
    [rad]) for a sole; for a point contact (indices ``points``), which holds a position only,
    ``(R_refᵀ (p − p_ref), 0)``."""
    out = placement_errors(refs, placements)
    for i in points:
        ref, X = refs[i], placements[i]
        out[i, :3] = ref.rotation.T @ (X.translation - ref.translation)
        out[i, 3:] = 0.0
    return out


#: The plants' mass factors (a run with mass_scale outside this is no model error but a typo), and
#: the largest whole-body CoM offset per axis [m] (half a humanoid's foot length is already a fall).
MASS_SCALE_RANGE = (1e-3, 1e3)
MAX_COM_OFFSET = 0.5
#: The joint friction coefficients a run takes: viscous b [Nms/rad] and Coulomb c [Nm] per joint,
#: each in [0, this] (1000 Nm stalls every joint of a humanoid: beyond it is a typo).
MAX_JOINT_FRICTION = 1e3
#: The ground's friction coefficient μ a run takes, in (0, this] (rubber on concrete is ~1).
MAX_CONTACT_MU = 10.0
#: The controller's gain factors a run takes (stiffness × s, damping × √s), in (0, this].
MAX_GAIN_SCALE = 100.0


def frame_id(model, name, where: str, robot_name: str) -> int:
    """Pinocchio frame id of ``name`` (a frame name, or an id < nframes); ``where`` prefixes the
    error, which suggests close frame names."""
    if (
        isinstance(name, (int, np.integer))
        and not isinstance(name, (bool, np.bool_))
        and 0 <= int(name) < model.nframes
    ):
        return int(name)
    if not isinstance(name, str) or not model.existFrame(name):
        close = difflib.get_close_matches(str(name), [f.name for f in model.frames], n=3)
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        raise PlantError(
            f"{where}: frame {name!r} is not in the model {robot_name!r}{hint}: "
            f"use a frame name of the URDF"
        )
    return model.getFrameId(name)


def mass_factors(model, mass_scale) -> dict:
    """The mass mismatch as ``{Pinocchio joint id j: s_j}``, only the factors ``s_j != 1``.

    ``mass_scale``: a number (every body) or ``{link or joint name: factor}``; a link names the
    rigid body of its parent joint in the reduced model (links merged by fixed or locked joints
    are one body, which may be named only once). Factors are finite and > 0.
    """
    m = model
    if isinstance(mass_scale, Mapping):
        raw: dict = {}
        for name, s in mass_scale.items():
            if not isinstance(name, str):
                raise PlantError(f"mass_scale: keys must be link or joint names, got {shown(name)}")
            if m.existJointName(name):
                j = m.getJointId(name)
            elif m.existFrame(name):
                j = m.frames[m.getFrameId(name)].parentJoint
            else:
                j = 0
            if j == 0:
                joints = ", ".join(m.names[i] for i in range(1, m.njoints))
                raise PlantError(
                    f"mass_scale: {name!r} is neither a joint nor a link of the model: use a "
                    f"link name or one of the joints {joints}"
                )
            if j in raw:
                raise PlantError(
                    f"mass_scale: {name!r} names the body of joint {m.names[j]!r} a second "
                    f"time (links merged into one body share one factor): give it once"
                )
            raw[j] = s
    else:
        raw = {j: mass_scale for j in range(1, m.njoints)}
    out = {}
    for j, s in raw.items():
        try:
            x = math.nan if isinstance(s, (bool, np.bool_, str, bytes)) else float(s)
        except (TypeError, ValueError, OverflowError):
            x = math.nan
        if not (math.isfinite(x) and MASS_SCALE_RANGE[0] <= x <= MASS_SCALE_RANGE[1]):
            raise PlantError(
                f"mass_scale must be a number or a dict {{link or joint: factor}} with finite "
                f"factors in [{MASS_SCALE_RANGE[0]:g}, {MASS_SCALE_RANGE[1]:g}], got {shown(s)} for "
                f"{shown(m.names[j])}"
            )
        if x != 1.0:
            out[j] = x
    return out


def scale_inertias(model, factors: dict) -> None:
    """Multiply the mass ``m_j`` and the rotational inertia ``I_j`` (about the body CoM) of each
    body ``j`` of ``factors`` (:func:`mass_factors`) by ``s_j``, in place; the CoM stays."""
    for j, s in factors.items():
        Y = model.inertias[j]
        model.inertias[j] = pin.Inertia(s * Y.mass, Y.lever.copy(), s * Y.inertia)


def com_shift(model, com_offset) -> tuple[int, np.ndarray]:
    """The CoM offset ``δ`` (3,) [m, world axes] of the whole robot as a shift of one body.

    Returns ``(j, d_j)``: the heaviest body (Pinocchio joint ``j``, after any mass scaling) moved
    rigidly by ``d_j = δ M / m_j`` (world axes at ``q0``), which moves the whole-body CoM at ``q0``
    by exactly ``δ`` and keeps every mass and every rotational inertia about its body's CoM.
    ``(0, zeros)`` for a zero offset.
    """
    try:
        delta = float_array(com_offset, copy=True).reshape(-1)
    except (NotNumbers, ValueError):
        delta = np.full(1, math.nan)
    if delta.shape != (3,) or not np.isfinite(delta).all() or np.abs(delta).max() > MAX_COM_OFFSET:
        raise PlantError(
            f"com_offset must be 3 finite numbers [m, world axes] within ±{MAX_COM_OFFSET:g} m, got "
            f"{shown(com_offset)}"
        )
    if not delta.any():
        return 0, np.zeros(3)
    masses = [model.inertias[j].mass for j in range(1, model.njoints)]
    j = 1 + int(np.argmax(masses))
    return j, delta * sum(masses) / masses[j - 1]


def offset_com(model, com_offset, q0) -> tuple[int, np.ndarray]:
    """Move the whole-body CoM of ``model`` at ``q0`` by ``com_offset`` (in place, see
    :func:`com_shift`); returns :func:`com_shift`'s ``(j, d_j)``."""
    j, d = com_shift(model, com_offset)
    if j:
        data = model.createData()
        pin.forwardKinematics(model, data, q0)
        Y = model.inertias[j]
        lever = Y.lever + data.oMi[j].rotation.T @ d  # the CoM in the joint frame
        model.inertias[j] = pin.Inertia(Y.mass, lever, Y.inertia)
    return j, d


# --------------------------------------------------------------------------- state


def state_vector(x, n: int, what: str) -> np.ndarray:
    """``x`` as a new finite (n,) float array (``what`` names it in the error)."""
    try:
        arr = float_array(x, copy=True)
    except NotNumbers as why:
        raise PlantError(f"{what} must be a numeric vector of length {n}, got {why}") from None
    if arr.shape != (n,):
        raise PlantError(f"{what} must be a vector of length {n}, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise PlantError(f"{what} contains NaN or Inf (index {bad}): pass finite values")
    return arr


def base_state(q, v, nq: int, nv: int) -> tuple[np.ndarray, np.ndarray]:
    """The state of a ``reset``: ``(q (nq,), v (nv,))`` as new arrays, ``v`` default zero.

    The base quaternion ``q[3:7]`` (x, y, z, w) must have a norm within 1e-3 of 1; it is
    normalised.
    """
    q = state_vector(q, nq, "q")
    lim_p, lim_a = CONSTANTS["max_position"], CONSTANTS["max_angle"]
    if np.abs(q[:3]).max() > lim_p or (nq > 7 and np.abs(q[7:]).max() > lim_a):
        raise PlantError(
            f"q is out of range: give base positions within ±{lim_p:g} m and joint angles within "
            f"±{lim_a:g} rad (the controller's own limits)"
        )
    quat_norm = float(np.linalg.norm(q[3:7]))
    if abs(quat_norm - 1.0) > 1e-3:
        raise PlantError(
            f"q: the base quaternion q[3:7] has norm {quat_norm:.6g}, not 1: pass a unit "
            f"quaternion (x, y, z, w)"
        )
    q[3:7] /= quat_norm
    v = np.zeros(nv) if v is None else state_vector(v, nv, "v")
    if np.abs(v).max(initial=0.0) > CONSTANTS["max_velocity"]:
        raise PlantError(
            f"v is out of range: give velocities within ±{CONSTANTS['max_velocity']:g} m/s or rad/s"
        )
    return q, v


def placement_errors(refs, placements) -> np.ndarray:
    """(k, 6) ``log6(oMc_ref_i⁻¹ · oMc_i)`` (linear [m], angular [rad]) of pin.SE3 pairs."""
    return np.array([pin.log6(ref.actInv(X)).vector for ref, X in zip(refs, placements)])


class PlantBase:
    """State accessors shared by the plants; a plant sets ``_t`` [s] and ``_oMc_ref`` (k SE3)."""

    _t: float
    _oMc_ref: list

    @property
    def t(self) -> float:
        """s, time since the last reset."""
        return self._t

    @property
    def contact_placements(self) -> list:
        """The contact placements ``oMc_ref`` fixed at ``reset`` (pin.SE3 copies), one per
        contact frame."""
        return [pin.SE3(X) for X in self._oMc_ref]


# --------------------------------------------------------------------------- step input


def joint_torques(tau, n: int, joint_names) -> np.ndarray:
    """``tau`` as a finite (n,) float array (no copy if it is one already).

    ``joint_names`` (n,) name the first non-finite entry in the error.
    """
    try:
        tau = float_array(tau)
    except NotNumbers as why:
        raise PlantError(f"tau must be a numeric vector of length {n}, got {why}") from None
    if tau.shape != (n,):
        raise PlantError(f"tau must have shape ({n},), got {tau.shape}")
    # One dot product is finite iff every entry is (or it overflowed: then look closer).
    if not math.isfinite(tau @ tau) and not np.isfinite(tau).all():
        bad = joint_names[int(np.flatnonzero(~np.isfinite(tau))[0])]
        raise PlantError(f"tau contains NaN/Inf (joint {bad!r}): the plant state is unchanged")
    return tau


def external_wrenches(external, cache: dict, resolve: Callable) -> list:
    """Validate ``{frame: (6,) wrench}`` → list of ``(target, w)``, ``w`` a new (6,) array.

    ``w = (f [N], m [Nm])`` in world axes at the frame origin (LOCAL_WORLD_ALIGNED).
    ``resolve(name)`` gives the plant's target of a frame (raising on an unknown one);
    ``cache`` keeps it per frame name (str names only). ``None`` → ``[]``.
    """
    if external is None:
        return []
    if not isinstance(external, Mapping):
        raise PlantError(
            f"external must be a mapping frame name -> (6,) wrench, got {type(external).__name__}"
        )
    out = []
    for name, w in external.items():
        target = cache.get(name) if isinstance(name, str) else None
        if target is None:
            target = resolve(name)
            if isinstance(name, str):
                cache[name] = target
        try:
            w = float_array(w, copy=True)
        except NotNumbers as why:
            raise PlantError(
                f"external[{shown(name)}] must be a finite (6,) wrench (force, moment) in world "
                f"axes, got {why}"
            ) from None
        if w.shape != (6,) or not np.isfinite(w).all():
            raise PlantError(
                f"external[{shown(name)}] must be a finite (6,) wrench (force, moment) in world "
                f"axes, got {shown(w.tolist())}"
            )
        out.append((target, w))
    return out
