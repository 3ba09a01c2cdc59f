"""Input conversion shared by the runtime's callers: arrays of numbers of a given shape, and the
configuration ``q`` as the embedded step accepts it."""

from __future__ import annotations

import math

import numpy as np

from ..arguments import NotNumbers, float_array
from ..errors import ControllerError


def as_float(x, what: str) -> np.ndarray:
    """``x`` as a float array, or a :class:`ControllerError` naming ``what``."""
    try:
        return float_array(x)
    except NotNumbers as why:
        raise ControllerError(f"{what} must be an array of numbers, got {why}") from None


def checked(x, shape: tuple, what: str) -> np.ndarray:
    """``x`` as a float array of ``shape``, or a :class:`ControllerError` naming ``what``."""
    a = as_float(x, what)
    if a.shape != shape:
        raise ControllerError(f"{what} must have shape {shape}, got {a.shape}")
    return a


class ConfigurationCheck:
    """``q`` (Pinocchio's ``(p_base, quat_xyzw, θ)``) checked as the step checks it
    (``check_input`` in ``csrc/hb_step.cpp``, in its order): finite, base position and joint angles
    within the contract's ``max_position`` and ``max_angle``, a base quaternion of norm above
    ``quat_zero_norm`` and within ``quat_norm_tol`` of 1. Calling it returns a new array with the
    quaternion normalised; a refusal is a :class:`ControllerError` with the contract's reason.

    One NumPy comparison against the bound of every entry decides the common case; only a refused
    ``q`` is looked at again for the reason, in the step's order."""

    def __init__(self, contract, nq: int):
        c = contract.constants
        self.nq = nq
        self._max_position, self._max_angle = c["max_position"], c["max_angle"]
        self._zero, self._tol = c["quat_zero_norm"], c["quat_norm_tol"]
        self._reasons = dict(zip(contract.bad_input, contract.bad_input_messages))
        # |q_i| <= bound_i (NaN fails it): positions, the quaternion (as in C: no overflow below,
        # and a larger one is not unit), joint angles.
        self._bound = np.array([self._max_position] * 3 + [2.0] * 4 + [self._max_angle] * (nq - 7))

    def _refused(self, reason: str) -> ControllerError:
        return ControllerError(
            f"q refused: {self._reasons[reason]} (give a finite q with a unit base quaternion)"
        )

    def __call__(self, q) -> np.ndarray:
        if type(q) is np.ndarray and q.dtype == np.float64 and q.shape == (self.nq,):
            a = q  # the common case, without the conversion
        else:
            a = checked(q, (self.nq,), "q")
        out = np.abs(a)  # a new array: the caller's q is never written
        if not (out <= self._bound).all():
            raise self._refused(self._why(a))
        x, y, z, w = a[3:7].tolist()
        norm = math.sqrt(x * x + y * y + z * z + w * w)
        if not norm > self._zero:
            raise self._refused("base_quat_zero")
        if not abs(norm - 1.0) <= self._tol:
            raise self._refused("base_quat_norm")
        out[:] = a
        if norm != 1.0:
            out[3:7] = (x / norm, y / norm, z / norm, w / norm)
        return out

    def _why(self, a: np.ndarray) -> str:
        """The reason a ``q`` outside its bounds is refused, in the step's order."""
        if not np.isfinite(a).all():
            return "q_nonfinite"
        if (np.abs(a[:3]) > self._max_position).any() or (np.abs(a[7:]) > self._max_angle).any():
            return "q_range"
        return "base_quat_norm"
