"""The references of one control step, as views into the flat buffer the library reads."""

from __future__ import annotations

import numpy as np

from ..arguments import NotNumbers, float_array
from ..errors import ControllerError


class References:
    """Desired values of every task (world frame; quaternions ``(x, y, z, w)``).

    ``hand_pos`` (2, 3) [m], ``hand_quat`` (2, 4), ``hand_twist`` (2, 6) (linear, angular) for the
    left and right hands; ``com_pos`` (3,), ``com_vel`` (3,), ``hip_quat`` (4,), ``hip_omega`` (3,)
    for the CoM frame C; ``theta_d`` (n,) [rad] the posture; ``ff_int`` (12,) and ``ff_c`` (6,)
    optional feed-forward task wrenches (tracking; zero by default); ``F_bal_d`` (12,) the desired
    sole wrench distribution of eq. (12) (None: the controller's default, the weight shared
    equally with no moments).

    All fields are views into one flat buffer laid out as the generated core expects
    (:func:`hierbal_cli.base.contract.ref_layout`), so a step passes it without copying. Write in place
    (``refs.com_pos[2] += 0.05``) or assign (``refs.com_pos = x``, copied into the buffer).
    """

    FIELDS: dict[str, tuple[int, ...]] = {
        "hand_pos": (2, 3),
        "hand_quat": (2, 4),
        "hand_twist": (2, 6),
        "com_pos": (3,),
        "com_vel": (3,),
        "hip_quat": (4,),
        "hip_omega": (3,),
        "theta_d": (-1,),
        "ff_int": (12,),
        "ff_c": (6,),
        "F_bal_d": (12,),
    }

    def __init__(
        self,
        hand_pos,
        hand_quat,
        com_pos,
        hip_quat,
        theta_d,
        hand_twist=None,
        com_vel=None,
        hip_omega=None,
        ff_int=None,
        ff_c=None,
        F_bal_d=None,
    ):
        try:
            theta_d = float_array(theta_d).reshape(-1)
        except NotNumbers:
            raise ControllerError(
                f"reference theta_d must be n numbers [rad], got {type(theta_d).__name__}"
            ) from None
        if theta_d.size == 0:
            raise ControllerError(
                "reference theta_d must be n numbers [rad] (one per actuated joint), got none"
            )
        self.n = theta_d.size
        shapes = {k: (self.n,) if v == (-1,) else v for k, v in self.FIELDS.items()}
        size = sum(int(np.prod(sh)) for sh in shapes.values())
        object.__setattr__(self, "buffer", np.zeros(size))
        object.__setattr__(self, "_address", self.buffer.ctypes.data)  # fixed for the buffer's life
        views, off = {}, 0
        for k, sh in shapes.items():
            m = int(np.prod(sh))
            views[k] = self.buffer[off : off + m].reshape(sh)
            off += m
        object.__setattr__(self, "_views", views)
        for k, view in views.items():  # plain attributes: reading a field costs no __getattr__ call
            if k != "F_bal_d":
                object.__setattr__(self, k, view)
        self.F_bal_d_default = F_bal_d is None
        vals = dict(
            hand_pos=hand_pos,
            hand_quat=hand_quat,
            com_pos=com_pos,
            hip_quat=hip_quat,
            theta_d=theta_d,
            hand_twist=hand_twist,
            com_vel=com_vel,
            hip_omega=hip_omega,
            ff_int=ff_int,
            ff_c=ff_c,
            F_bal_d=F_bal_d,
        )
        for k, v in vals.items():
            if v is not None:
                setattr(self, k, v)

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
        else:
            object.__setattr__(self, name, value)

    def copy(self) -> References:
        out = References.__new__(References)
        object.__setattr__(out, "n", self.n)
        object.__setattr__(out, "buffer", self.buffer.copy())
        object.__setattr__(out, "_address", out.buffer.ctypes.data)
        views, off = {}, 0
        for k, v in self._views.items():
            views[k] = out.buffer[off : off + v.size].reshape(v.shape)
            off += v.size
        object.__setattr__(out, "_views", views)
        for k, view in views.items():
            if k != "F_bal_d":
                object.__setattr__(out, k, view)
        object.__setattr__(out, "F_bal_d_default", self.F_bal_d_default)
        return out

    def __copy__(self) -> References:
        return self.copy()

    def __deepcopy__(self, _memo) -> References:
        return self.copy()

    def __reduce__(self):
        kw = {k: np.array(v) for k, v in self._views.items() if k != "F_bal_d"}
        kw["F_bal_d"] = None if self.F_bal_d_default else np.array(self._views["F_bal_d"])
        return (_references_from_kwargs, (kw,))

    def layout(self) -> dict[str, tuple[int, int]]:
        """Offsets and sizes of the fields in :attr:`buffer`."""
        out, off = {}, 0
        for k, v in self._views.items():
            out[k] = (off, v.size)
            off += v.size
        return out


def _references_from_kwargs(kw: dict) -> References:
    return References(**kw)
