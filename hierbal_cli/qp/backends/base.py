"""The interface every QP backend implements, and what it returns."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True, slots=True)
class BackendAnswer:
    """What a backend returns: the answer ``x`` in the scaled variables (None without one), the
    solver's status (``solved``, ``almost_solved``, ``infeasible``, ``max_iter``, ``failed``),
    iterations, the workspace set-up and solve times [s], and the solver's message."""

    x: np.ndarray | None
    status: str
    iterations: int = 0
    setup_time_s: float = 0.0
    solve_time_s: float = 0.0
    message: str = ""


class Backend(Protocol):
    """The interface of a backend: built as ``Backend(staged, settings)`` on the
    :class:`~hierbal_cli.qp.staging.StagedProblem` it solves (the distribution QP assembles it in
    place before every :meth:`solve`) and the solver's settings."""

    #: all-zero columns of ``W`` in this step (their ``s_k`` is reported as 1), or None
    unused_columns: list[bool] | None
    #: solver set-ups so far (workspaces, patterns)
    n_setups: int

    def cost_changed(self) -> None:
        """The cost (weights) changed: take it at the next solve."""

    def reset(self) -> None:
        """Forget anything carried over between steps (a working set)."""

    def after_failure(self) -> None:
        """The last answer failed its certificate: start the next solve afresh."""

    def retry(self, status: str) -> bool:
        """After a failed solve: prepare one more attempt and say whether it is worth it."""

    def solve(self) -> BackendAnswer:
        """Solve the staged problem as assembled for this step (``D``, ``h``)."""
