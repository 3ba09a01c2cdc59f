"""The wrench-distribution QP of the balancing level (eqs. 11-16, Sec. II-E), for any contacts
and tasks.

:class:`QPParams` describes the contacts and the task columns; :class:`WrenchDistributionQP`
stages the problem once (:class:`StagedProblem`), solves it each step (one backend per module in
:mod:`.backends`) and certifies the answer; :class:`RecoveryQP` is the last resort when
eqs. (11)-(16) are infeasible.
"""

from .distribution import WrenchDistributionQP
from .params import (
    ACTIVE_REL_TOL,
    CERT_REL_TOL,
    DAQP_SETTINGS,
    FRICTION_MODELS,
    GRAVITY,
    QP_SOLVERS,
    RELAXED_TOL,
    S_CLIP_TOL,
    QPContact,
    QPParams,
    default_F_bal_d,
)
from .problem import ContactRows, WrenchProblem, contact_rows
from .recovery import RecoveryQP, RecoveryResult
from .result import ContactMargins, QPResult, certificate_spec
from .staging import StagedProblem

__all__ = [
    "ACTIVE_REL_TOL",
    "CERT_REL_TOL",
    "DAQP_SETTINGS",
    "FRICTION_MODELS",
    "GRAVITY",
    "QP_SOLVERS",
    "RELAXED_TOL",
    "S_CLIP_TOL",
    "ContactMargins",
    "ContactRows",
    "QPContact",
    "QPParams",
    "QPResult",
    "RecoveryQP",
    "RecoveryResult",
    "StagedProblem",
    "WrenchDistributionQP",
    "WrenchProblem",
    "certificate_spec",
    "contact_rows",
    "default_F_bal_d",
]
