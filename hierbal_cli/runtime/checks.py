"""Input conversion shared by the runtime's callers: arrays of numbers of a given shape."""

from __future__ import annotations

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
