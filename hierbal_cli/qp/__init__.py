"""The wrench-distribution QP of the balancing level (eqs. 11-16, Sec. II-E).

:class:`WrenchDistributionQP` assembles, solves (one backend per module in :mod:`.backends`) and
certifies one step; :class:`RecoveryQP` is the last resort when eqs. (11)-(16) are infeasible.
"""

from .distribution import WrenchDistributionQP
from .params import (
    ACTIVE_REL_TOL,
    CERT_REL_TOL,
    DAQP_SETTINGS,
    DEFAULT_RELAX_WEIGHTS,
    FRICTION_MODELS,
    GRAVITY,
    QP_SOLVERS,
    RELAXED_TOL,
    S_CLIP_TOL,
    TASKS,
    ContactModel,
    QPParams,
    default_F_bal_d,
)
from .problem import WrenchProblem, sole_rows
from .recovery import RecoveryQP, RecoveryResult
from .result import ContactMargins, QPResult, certificate_spec

__all__ = [
    "ACTIVE_REL_TOL",
    "QP_SOLVERS",
    "CERT_REL_TOL",
    "DAQP_SETTINGS",
    "DEFAULT_RELAX_WEIGHTS",
    "FRICTION_MODELS",
    "GRAVITY",
    "RELAXED_TOL",
    "S_CLIP_TOL",
    "TASKS",
    "ContactMargins",
    "ContactModel",
    "QPParams",
    "QPResult",
    "RecoveryQP",
    "RecoveryResult",
    "WrenchDistributionQP",
    "WrenchProblem",
    "certificate_spec",
    "default_F_bal_d",
    "sole_rows",
]
