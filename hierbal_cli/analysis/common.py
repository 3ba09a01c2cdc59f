"""What the checks of :mod:`hierbal_cli.analysis` share: the :class:`Check` record, the
structural tolerance, the levels of a hierarchy as Jacobian blocks (read from the model's
structure: the contacts, then each declared level, the posture last), the sampled configurations
and the block norms of matrices partitioned by level."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from hierbal_cli.base.structure import Hierarchy, Structure

from ..control import get_hierarchy
from ..errors import AnalysisError, ControllerError

TOL_STRUCT = 1e-9


def resolve_hierarchy(robot, hierarchy) -> Hierarchy:
    """The model's hierarchy called ``hierarchy`` (or ``hierarchy`` itself if it is one of them);
    refused with :class:`AnalysisError` naming the model's hierarchies."""
    if isinstance(hierarchy, Hierarchy) and hierarchy in robot.structure.hierarchies:
        return hierarchy
    try:
        return get_hierarchy(robot.structure, hierarchy)
    except ControllerError as exc:
        raise AnalysisError(f"{exc} (model {robot.name})") from None


@dataclass
class Check:
    """One check: its worst value over the samples against its tolerance, and the verdict."""

    name: str
    equation: str
    worst: float
    tol: float
    passed: bool
    detail: str = ""
    kind: str = "max"  # "max": worst <= tol; "min": worst >= tol; "info": not judged

    def as_dict(self) -> dict:
        return {
            "check": self.name,
            "equation": self.equation,
            "worst": self.worst,
            "tol": self.tol,
            "passed": self.passed,
            "kind": self.kind,
            "detail": self.detail,
        }


def make_check(name, eq, worst, tol, detail="", kind="max") -> Check:
    """A :class:`Check` of ``worst`` against ``tol`` (``kind``: ``max`` passes at or below it)."""
    worst = float(worst)
    if kind == "max":
        ok = bool(np.isfinite(worst) and worst <= tol)
    elif kind == "min":
        ok = bool(np.isfinite(worst) and worst >= tol)
    else:
        ok = True
    return Check(name, eq, worst, float(tol), ok, detail, kind)


# ---------------------------------------------------------------------------- samples


def samples(robot, n: int, seed: int, spread: float = 0.15) -> list[np.ndarray]:
    """The nominal stance and ``n`` seeded random configurations around it, within joint limits."""
    rng = np.random.default_rng(seed)
    m = robot.model
    out = [robot.q0.copy()]
    lo, hi = m.lowerPositionLimit[7:], m.upperPositionLimit[7:]
    for _ in range(n):
        dv = spread * rng.normal(size=m.nv)
        dv[:6] *= 0.3
        q = pin.integrate(m, robot.q0, dv)
        q[7:] = np.clip(q[7:], lo, hi)
        out.append(q)
    return out


# ---------------------------------------------------------------------------- levels


def jacobians(provider, q) -> tuple[np.ndarray, np.ndarray]:
    """``(J_bal, J_t)`` at ``q``: the contacts' rows (n_force, nv) and the stacked rows of the
    non-posture tasks (n_task_rows, nv), LOCAL_WORLD_ALIGNED, in the structure's order."""
    J_bal, J_t = provider.task_jacobians(q)
    return np.array(J_bal), np.array(J_t)


def task_rows(st: Structure, J_t: np.ndarray) -> dict[str, np.ndarray]:
    """Each non-posture task's rows of ``J_t``."""
    return {name: J_t[sl] for name, sl in st.task_row_slices().items()}


def level_tasks(st: Structure, h: Hierarchy) -> list[list[str]]:
    """The tasks of each level of ``h`` in task declaration order (the order of their rows in
    ``J_aug``), the posture's level last."""
    return [sorted(lvl, key=st.task_index) for lvl in h.levels]


def level_blocks(st: Structure, h: Hierarchy, J_bal: np.ndarray, J_t: np.ndarray) -> list:
    """The Jacobian of every level of ``h`` in level order: ``J_1 = J_bal`` (the contacts), the
    rows of each declared level stacked (its tasks in declaration order), ``J_r = J_pose = [0 I]``
    ((n, nv), joint space)."""
    rows = task_rows(st, J_t)
    nv = J_bal.shape[1]
    out = [J_bal]
    for lvl in level_tasks(st, h)[:-1]:
        out.append(np.vstack([rows[t] for t in lvl]))
    out.append(np.hstack([np.zeros((nv - 6, 6)), np.eye(nv - 6)]))
    return out


def level_sizes(Ls: list[np.ndarray]) -> list[int]:
    """The dimensions of the levels in the coordinates of ``Jbar`` (eqs. 23-24): the rows of every
    level above the posture, and ``nv`` minus all of them for the posture (``Z_r`` spans the null
    space of ``J_aug``)."""
    nv = Ls[0].shape[1]
    above = [L.shape[0] for L in Ls[:-1]]
    return above + [nv - sum(above)]


def level_label(lvl) -> str:
    """A level's name in tables and recordings: its tasks joined by ``+``."""
    return "+".join(lvl)


def block_offdiag(A, sizes_r, sizes_c=None, lower_only=False) -> float:
    """Largest off-diagonal (or strictly-lower) block entry relative to the largest entry."""
    sizes_c = sizes_c or sizes_r
    r = np.cumsum([0] + list(sizes_r))
    c = np.cumsum([0] + list(sizes_c))
    worst = 0.0
    for i in range(len(sizes_r)):
        for j in range(len(sizes_c)):
            if i == j or (lower_only and j > i):
                continue
            worst = max(worst, np.abs(A[r[i] : r[i + 1], c[j] : c[j + 1]]).max(initial=0.0))
    return worst / max(np.abs(A).max(), 1e-300)


def block_norms(A, sizes_r, sizes_c) -> np.ndarray:
    """Frobenius norm of each block of ``A`` partitioned by ``sizes_r`` × ``sizes_c``."""
    r = np.cumsum([0] + list(sizes_r))
    c = np.cumsum([0] + list(sizes_c))
    return np.array(
        [
            [np.linalg.norm(A[r[i] : r[i + 1], c[j] : c[j + 1]], 2) for j in range(len(sizes_c))]
            for i in range(len(sizes_r))
        ]
    )
