"""The run-time parameter buffer of a controller (layout ``params``): the task gains of eq. (7)
and the QP's parameters written into it by field name, from the model's structure."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from hierbal_cli.base.structure import Hierarchy, Structure

from ..arguments import NotNumbers, float_array, shown
from ..errors import ControllerError


def _put(params: np.ndarray, off: dict[str, tuple[int, int]], key: str, val, what: str) -> None:
    o, n = off[key]
    if isinstance(val, (bool, np.bool_)):
        raise ControllerError(f"{what} must be {n} numbers (or one for all), got {val!r}")
    try:
        a = float_array(val).reshape(-1)
        if a.size not in (1, n):
            raise ValueError
        params[o : o + n] = np.broadcast_to(a, (n,))
    except (NotNumbers, ValueError):
        raise ControllerError(
            f"{what} must be {n} numbers (or one for all), got {shown(val)}"
        ) from None


def task_gains_into(
    params: np.ndarray,
    off: dict[str, tuple[int, int]],
    structure: Structure,
    gains: Mapping[str, Mapping[str, object]],
) -> None:
    """Write ``gains`` (``{task: {kind: value}}``, kinds of the task's type and ``e_max``) into
    ``params``: a Cartesian gain is 3 numbers per axis (or one), the same for every frame of the
    task; the posture's are per joint (or one). Unknown tasks or kinds are refused."""
    names = [t.name for t in structure.tasks]
    for task, kinds in gains.items():
        if task not in names:
            raise ControllerError(
                f"gains for unknown task {shown(task)}: the model's tasks are {', '.join(names)}"
            )
        t = structure.task(task)
        if not isinstance(kinds, Mapping):
            raise ControllerError(
                f"gains[{task!r}] must be a mapping of {', '.join(t.kind.gains)} to values, "
                f"got {type(kinds).__name__}"
            )
        valid = (*t.kind.gains, *(("e_max",) if t.kind.saturates else ()))
        for kind, val in kinds.items():
            if kind not in valid:
                raise ControllerError(
                    f"gains[{task!r}] has no {shown(kind)}: a {t.type} task has {', '.join(valid)}"
                )
            what = f"gain {task}.{kind}"
            if kind == "e_max" or t.type == "posture":
                _put(params, off, f"{task}_{kind}", val, what)
                continue
            try:
                a = np.broadcast_to(float_array(val).reshape(-1), (3,))
            except (NotNumbers, ValueError):
                raise ControllerError(
                    f"{what} must be 3 numbers (x, y, z) or one for all, got {shown(val)}"
                ) from None
            _put(params, off, f"{task}_{kind}", np.tile(a, max(1, t.n_frames)), what)


def qp_into(
    params: np.ndarray,
    off: dict[str, tuple[int, int]],
    structure: Structure,
    hierarchy: Hierarchy,
    qp,
    cond_min: float,
) -> np.ndarray:
    """``params`` with the QP's parameters ``qp`` (a :class:`hierbal_cli.qp.QPParams`) written in:
    every contact's model, the torque limits, the soft-constraint weights of ``hierarchy`` (its
    row of ``relax_w``), the exact-penalty factor, and ``cond_min``. Returns ``params``."""
    for c in qp.contacts:
        _put(params, off, f"{c.name}_Q", c.Q, f"contact {c.name} Q")
        for key in ("f_min", "f_max", "mu"):
            _put(params, off, f"{c.name}_{key}", getattr(c, key), f"contact {c.name} {key}")
        if c.type == "surface6d":
            _put(params, off, f"{c.name}_cop_x", c.cop_x, f"contact {c.name} cop_x")
            _put(params, off, f"{c.name}_cop_y", c.cop_y, f"contact {c.name} cop_y")
    _put(params, off, "tau_max", qp.tau_max, "tau_max")
    o, _ = off["relax_w"]
    row = o + hierarchy.index * structure.n_tasks
    for task, w in qp.relax_weights.items():
        params[row + structure.task_index(task)] = float(w)
    _put(params, off, "relax_linear", qp.relax_linear, "relax_linear")
    _put(params, off, "cond_min", cond_min, "cond_min")
    return params
