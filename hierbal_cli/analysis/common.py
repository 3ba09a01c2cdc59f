"""What the checks of :mod:`hierbal_cli.analysis` share: the :class:`Check` record, the
structural tolerance, the levels of each hierarchy, the sampled configurations and the block
norms of matrices partitioned by level."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..control import HIERARCHIES

TOL_STRUCT = 1e-9


def _level_names():
    return {name: h.levels for name, h in HIERARCHIES.items()}


LEVEL_NAMES = _level_names()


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


def level_blocks(provider, q, hierarchy):
    """The task Jacobians of ``hierarchy``'s levels at ``q``, in level order."""
    J_bal, J_int, J_c = (np.array(x) for x in provider.task_jacobians(q))
    nv = J_bal.shape[1]
    J_pose = np.hstack([np.zeros((nv - 6, 6)), np.eye(nv - 6)])
    if hierarchy == "com-over-int":
        return [J_bal, J_c, J_int, J_pose]
    return [J_bal, J_int, J_c, J_pose]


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
