"""The references of one control step, as views into the flat buffer the library reads."""

from __future__ import annotations

import numpy as np

from hierbal_cli.base.contract import CONSTANTS, ref_layout, ref_ranges
from hierbal_cli.base.structure import Structure

from ..arguments import NotNumbers, float_array
from ..errors import ControllerError


def ref_shapes(structure: Structure, n: int) -> dict[str, tuple[int, ...]]:
    """The shape of each reference field (the contract's ``ref_layout``, in its order): a task's
    field is ``(frames, k)`` for a task of several frames and ``(k,)`` for one (``k`` the size per
    frame: 3 for a position, 4 for a quaternion, 6 for a twist or wrench); the posture's
    ``theta_d`` is ``(n,)``, ``F_bal_d`` ``(n_force,)``."""
    shapes: dict[str, tuple[int, ...]] = {}
    for t in structure.tasks:
        if t.type == "posture":
            shapes[f"{t.name}_theta_d"] = (n,)
            continue
        for kind, k in t.kind.refs:
            shapes[f"{t.name}_{kind}"] = (t.n_frames, k) if t.n_frames > 1 else (k,)
    shapes["F_bal_d"] = (structure.n_force,)
    layout = ref_layout(structure, n)
    if [f for f, _ in layout.fields] != list(shapes):  # pragma: no cover - a contract mismatch
        raise ControllerError("the references' fields do not match the contract's ref layout")
    return shapes


class References:
    """Desired values of every task (world frame; quaternions ``(x, y, z, w)``), one field per
    entry of the contract's ``ref_layout``: for a ``frame6d`` or ``com_frame`` task ``<task>_pos``,
    ``_quat``, ``_twist`` (LOCAL_WORLD_ALIGNED, linear then angular; ``com_frame``: the CoM
    velocity and the hip's angular velocity) and ``_ff`` (a feed-forward wrench, zero by
    default); for ``position3d`` ``_pos``, ``_vel``, ``_ff``; for ``orientation3d`` ``_quat``,
    ``_omega``, ``_ff``; the posture's ``<task>_theta_d`` [rad]; ``F_bal_d`` the desired contact
    forces of eq. (12) (None: the controller's default, the weight shared equally by the soles).

    All fields are views into one flat buffer laid out as the generated core expects, so a step
    passes it without copying. Write in place (``refs.com_pos[2] += 0.05``) or assign
    (``refs.com_pos = x``, copied into the buffer). Build them with
    ``Controller.references_at(q)`` or ``References(structure, n, **fields)``: fields not given
    are zero, quaternions the identity.
    """

    def __init__(self, structure: Structure, n: int, **fields):
        if not isinstance(structure, Structure):
            raise ControllerError(
                f"References needs the model's structure (robot.structure), got {type(structure).__name__}"
            )
        shapes = ref_shapes(structure, int(n))
        unknown = sorted(set(fields) - set(shapes))
        if unknown:
            raise ControllerError(
                f"unknown reference field {unknown[0]!r}: valid fields are {', '.join(shapes)}"
            )
        object.__setattr__(self, "structure", structure)
        object.__setattr__(self, "n", int(n))
        size = sum(int(np.prod(sh)) for sh in shapes.values())
        self._bind(np.zeros(size), shapes)
        for name in shapes:
            if name.endswith("_quat"):
                self._views[name].reshape(-1, 4)[:, 3] = 1.0
        object.__setattr__(self, "F_bal_d_default", True)
        for k, v in fields.items():
            setattr(self, k, v)

    def _bind(self, buffer: np.ndarray, shapes: dict[str, tuple[int, ...]]) -> None:
        object.__setattr__(self, "buffer", buffer)
        object.__setattr__(self, "_bound", buffer)  # the buffer the views and the address are of
        object.__setattr__(self, "_address", buffer.ctypes.data)  # fixed for the buffer's life
        views, off = {}, 0
        for k, sh in shapes.items():
            m = int(np.prod(sh))
            views[k] = buffer[off : off + m].reshape(sh)
            off += m
        object.__setattr__(self, "_views", views)
        for k, view in views.items():  # plain attributes: reading a field costs no __getattr__ call
            if k != "F_bal_d":
                object.__setattr__(self, k, view)

    @property
    def fields(self) -> tuple[str, ...]:
        return tuple(self._views)

    def frames(self, task: str, kind: str) -> np.ndarray:
        """The ``kind`` field of ``task`` as ``(frames, k)`` (a view), whatever its frame count."""
        view = self._views[f"{task}_{kind}"]
        return view.reshape(-1, view.shape[-1])

    def __getattr__(self, name):
        views = self.__dict__.get("_views")
        if views is not None and name in views:
            if name == "F_bal_d" and self.__dict__.get("F_bal_d_default", False):
                return None
            return views[name]
        raise AttributeError(name)

    def __setattr__(self, name, value):
        views = self.__dict__.get("_views")
        if views is not None and name in views:
            if name == "F_bal_d":
                object.__setattr__(self, "F_bal_d_default", value is None)
                if value is None:
                    return
            try:
                arr = float_array(value)
            except NotNumbers:
                raise ControllerError(
                    f"reference {name} must be numbers of shape {views[name].shape}, "
                    f"got {type(value).__name__}"
                ) from None
            if arr.size != views[name].size:
                raise ControllerError(
                    f"reference {name} must have shape {views[name].shape}, got {arr.shape}"
                )
            views[name][...] = arr.reshape(views[name].shape)
        elif views is not None and name != "F_bal_d_default":
            raise ControllerError(
                f"unknown reference field {name!r}: valid fields are {', '.join(views)}"
            )
        else:
            object.__setattr__(self, name, value)

    def copy(self) -> References:
        out = References.__new__(References)
        object.__setattr__(out, "structure", self.structure)
        object.__setattr__(out, "n", self.n)
        out._bind(self.buffer.copy(), {k: v.shape for k, v in self._views.items()})
        object.__setattr__(out, "F_bal_d_default", self.F_bal_d_default)
        return out

    def __copy__(self) -> References:
        return self.copy()

    def __deepcopy__(self, _memo) -> References:
        return self.copy()

    def __reduce__(self):
        kw = {k: np.array(v) for k, v in self._views.items() if k != "F_bal_d"}
        if not self.F_bal_d_default:
            kw["F_bal_d"] = np.array(self._views["F_bal_d"])
        return (_references_from_kwargs, (self.structure.as_dict(), self.n, kw))

    def problem(self) -> str | None:
        """Why the library would refuse these references (the step's own checks of ``ref``, in its
        order: a NaN/Inf, a field beyond its range class, a zero or non-unit quaternion), as one
        line naming the field, or None: a step with them is not ``bad_input`` for their sake."""
        c = CONSTANTS
        classes = ref_ranges(self.structure, self.n)
        fields = [
            (k, v) for k, v in self._views.items() if k != "F_bal_d" or not self.F_bal_d_default
        ]
        for k, v in fields:
            if not np.isfinite(v).all():
                return f"reference {k} has NaN/Inf: give finite values"
        for k, v in fields:
            cls = classes[k]
            if cls != "quat" and not (np.abs(v) <= c[cls]).all():
                return f"reference {k} is out of range (|x| > {c[cls]:g}): give values within it"
        for k, v in fields:
            if classes[k] == "quat":
                for quat in v.reshape(-1, 4):
                    n = float(np.sqrt(quat @ quat)) if (np.abs(quat) <= 2.0).all() else np.inf
                    if n <= c["quat_zero_norm"]:
                        return f"reference {k} has a zero quaternion: give a unit (x, y, z, w)"
                    if not abs(n - 1.0) <= c["quat_norm_tol"]:
                        return (
                            f"reference {k} has a quaternion of norm {n:.6g}: give a unit one "
                            f"(within {c['quat_norm_tol']:g})"
                        )
        return None

    def layout(self) -> dict[str, tuple[int, int]]:
        """Offsets and sizes of the fields in :attr:`buffer`."""
        out, off = {}, 0
        for k, v in self._views.items():
            out[k] = (off, v.size)
            off += v.size
        return out


def _references_from_kwargs(structure: dict, n: int, kw: dict) -> References:
    return References(Structure.from_dict(structure), n, **kw)
