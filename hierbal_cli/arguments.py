"""Checks of the Python API's arguments, one place for all stages.

A wrong type or value given to a public function or constructor raises the stage's
:class:`~hierbal_cli.errors.HierbalError` subclass (never a bare ``TypeError``, ``ValueError`` or
``AttributeError`` from deep inside NumPy or Pinocchio), with a message that names the argument,
what it must be, what it got, and so the fix. Booleans are not numbers here, NaN and infinities
are refused wherever a number is expected.
"""

from __future__ import annotations

import math
import numbers as _numbers
import os
import re
import stat

import numpy as np

from .errors import HierbalError

#: A number as a user types it in text (a command-line option, a ``--push``): ASCII digits, no
#: spaces, no ``_`` separators (Python's ``float`` also reads ``"١"``, ``" 1 "`` and ``"1_0"``).
NUMBER_TEXT = re.compile(
    r"[+-]?(([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?|nan|inf|infinity)",
    re.ASCII | re.IGNORECASE,
)
INTEGER_TEXT = re.compile(r"[+-]?[0-9]+", re.ASCII)


def number_text(text: str) -> float:
    """``text`` as a float if it is a number written as :data:`NUMBER_TEXT` says (NaN and
    infinities included: the caller checks the range), else ``ValueError``."""
    if not isinstance(text, str) or not NUMBER_TEXT.fullmatch(text):
        raise ValueError(f"not a number: {text!r}")
    return float(text)


def file_problem(path) -> str | None:
    """Why ``path`` is not a regular file one can read (None if it is): it does not exist, it is a
    folder, or it is something else (a FIFO would block the reader, a device never end)."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return "does not exist"
    except OSError as exc:
        return f"cannot be read ({exc.strerror})"
    if stat.S_ISDIR(mode):
        return "is a folder, not a file"
    if not stat.S_ISREG(mode):
        return "is not a regular file (a device, a pipe or a socket)"
    return None


def shown(value) -> str:
    """``repr(value)`` on one line, at most 60 characters (for messages)."""
    text = " ".join(repr(value).split())
    return text if len(text) <= 60 else text[:57] + "..."


class NotNumbers(Exception):  # noqa: N818 (a signal between checks, never shown as an error)
    """Raised by :func:`float_array` with the reason (the callers word their own message)."""


def float_array(value, copy: bool = False) -> np.ndarray:
    """``value`` as a float array, or :class:`NotNumbers`: text, objects, complex numbers (whose
    imaginary part NumPy would drop), masked arrays with masked entries (whose mask it would
    drop), integers too large for a float, anything whose ``__array__`` raises."""
    if (
        isinstance(value, np.ndarray)
        and value.dtype == np.float64
        and not isinstance(value, np.ma.MaskedArray)
    ):
        return value.copy() if copy else value  # the hot path: already floats
    if np.ma.isMaskedArray(value) and np.ma.is_masked(value):
        raise NotNumbers("a masked array with masked entries")
    if (
        isinstance(value, (str, bytes))
        or (isinstance(value, np.ndarray) and value.dtype.kind in "USV")
        or (isinstance(value, (list, tuple)) and any(isinstance(x, (str, bytes)) for x in value))
    ):
        raise NotNumbers("text")  # NumPy would read "1" as 1.0
    try:
        if np.iscomplexobj(value):
            raise NotNumbers("complex numbers")
        return np.array(value, dtype=float) if copy else np.asarray(value, dtype=float)
    except NotNumbers:
        raise
    except (
        Exception
    ) as exc:  # TypeError, ValueError, OverflowError, or whatever an __array__ raises
        raise NotNumbers(f"{type(value).__name__} ({type(exc).__name__})") from None


def instance(value, cls, what: str, exc: type[HierbalError], hint: str = ""):
    """``value`` if it is a ``cls`` (a class or a tuple of classes)."""
    if not isinstance(value, cls):
        names = " or ".join(c.__name__ for c in (cls if isinstance(cls, tuple) else (cls,)))
        raise exc(
            f"{what} must be a {names}, got {type(value).__name__}" + (f": {hint}" if hint else "")
        )
    return value


def choice(value, options, what: str, exc: type[HierbalError]) -> str:
    """``value`` if it is one of the strings ``options``."""
    if not isinstance(value, str) or value not in options:
        raise exc(f"unknown {what} {shown(value)}: use one of {', '.join(options)}")
    return value


def number(
    value,
    what: str,
    exc: type[HierbalError],
    lo: float = -math.inf,
    hi: float = math.inf,
    unit: str = "",
    open_lo: bool = False,
) -> float:
    """A finite real number in ``[lo, hi]`` (``(lo, hi]`` with ``open_lo``)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, _numbers.Real):
        raise exc(f"{what} must be a number{unit}, got {type(value).__name__} {shown(value)}")
    try:
        x = float(value)
    except OverflowError:
        x = math.inf
    if not math.isfinite(x) or x > hi or x < lo or (open_lo and x == lo):
        side = "(" if open_lo else "["
        raise exc(
            f"{what} must be a finite number in {side}{lo:g}, {hi:g}]{unit}, got {shown(value)}"
        )
    return x


def integer(value, what: str, exc: type[HierbalError], lo: int, hi: int) -> int:
    """An integer in ``[lo, hi]`` (a float with an integral value is not one)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, _numbers.Integral):
        raise exc(f"{what} must be an integer, got {type(value).__name__} {shown(value)}")
    if not lo <= int(value) <= hi:
        raise exc(f"{what} must be an integer in [{lo}, {hi}], got {value}")
    return int(value)


def array(
    value, shape: tuple[int, ...], what: str, exc: type[HierbalError], finite: bool = True
) -> np.ndarray:
    """``value`` as a float array of ``shape`` (any array of that many numbers is reshaped)."""
    try:
        a = float_array(value)
    except NotNumbers as why:
        raise exc(f"{what} must be {_shape_words(shape)}, got {why}") from None
    if a.size != int(np.prod(shape)):
        raise exc(f"{what} must be {_shape_words(shape)}, got shape {a.shape}")
    if finite and not np.all(np.isfinite(a)):
        raise exc(
            f"{what} must be finite, got {np.count_nonzero(~np.isfinite(a))} NaN or infinite entries"
        )
    return a.reshape(shape)


def path_like(value, what: str, exc: type[HierbalError]) -> str:
    """A file name: a ``str`` or an ``os.PathLike`` (not bytes)."""
    if isinstance(value, os.PathLike):
        value = os.fspath(value)
    if not isinstance(value, str):
        raise exc(f"{what} must be a path (str or pathlib.Path), got {type(value).__name__}")
    return value


def _shape_words(shape: tuple[int, ...]) -> str:
    n = int(np.prod(shape))
    return f"{n} numbers" + (f" (shape {shape})" if len(shape) > 1 else "")


def robot_model(value, exc: type[HierbalError]):
    """``value`` if it is a robot of :func:`~hierbal_cli.model.load_model` (checked by what every
    stage reads of it, so that this module needs no Pinocchio)."""
    if not all(hasattr(value, a) for a in ("config", "model", "nq", "nv", "n", "frame_ids")):
        raise exc(
            f"robot must be a RobotModel, got {type(value).__name__}: load one with load_model('talos') "
            "or load_model('path/to/robot.toml')"
        )
    return value
