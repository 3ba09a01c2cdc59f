"""The QP backends behind one interface (qpsolvers style): one module per solver.

A backend solves the staged problem (:class:`~hierbal_cli.qp.staging.StagedProblem`: the
staging matrix, right-hand sides, bounds and cost, in the scaled variables) and returns a
:class:`~.base.BackendAnswer`; the certificate, the fallback and the result are the distribution
QP's, the same for every backend. Adding a backend touches one new module and :data:`BACKEND_CLASSES`.
"""

from __future__ import annotations

from collections.abc import Mapping

from ..staging import StagedProblem
from .base import Backend, BackendAnswer
from .clarabel_ import ClarabelBackend
from .daqp_ import DaqpBackend

#: backend name -> class (the names of :data:`hierbal_cli.qp.params.QP_SOLVERS`)
BACKEND_CLASSES: dict[str, type[ClarabelBackend] | type[DaqpBackend]] = {
    "clarabel": ClarabelBackend,
    "daqp": DaqpBackend,
}

__all__ = [
    "BACKEND_CLASSES",
    "Backend",
    "BackendAnswer",
    "ClarabelBackend",
    "DaqpBackend",
    "make_backend",
]


def make_backend(name: str, staged: StagedProblem, settings: Mapping[str, object]) -> Backend:
    """The backend ``name`` on the staged problem ``staged`` with the solver's ``settings``."""
    return BACKEND_CLASSES[name](staged, settings)
