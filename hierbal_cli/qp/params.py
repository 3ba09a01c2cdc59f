"""What the wrench-distribution QP needs that does not change from step to step: the contact
model of the soles, the torque limits, the weights of eq. (12) and of the soft constraints, and
the numerical constants of its certificate (from the contract, ``hierbal_cli/base/contract.py``)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from hierbal_cli.base import contract as _contract

from ..arguments import NotNumbers, array, float_array, instance, number, robot_model, shown
from ..errors import QPError

#: Columns of ``W`` and entries of ``s``, in this order (the contract's).
TASKS: tuple[str, ...] = _contract.TASKS
#: Default soft-constraint weights (the lowest weight is given up first).
DEFAULT_RELAX_WEIGHTS: dict[str, float] = {"posture": 1e4, "interaction": 1e6, "com": 1e8}
#: The solvers of the Python wrench-distribution QP (one module each in :mod:`.backends`).
QP_SOLVERS: tuple[str, ...] = ("clarabel", "daqp")
FRICTION_MODELS: tuple[str, ...] = ("cone", "pyramid")
_C = _contract.CONSTANTS
GRAVITY = _C["gravity"]  # m/s², for F_bal^d and the certification scales

#: Certification tolerance, relative to each quantity's natural scale: the body weight ``m g`` for
#: forces [N] (eq. 11 force rows, eqs. 13-14), ``m g · 1 m`` for the base moments of eq. (11) [Nm],
#: ``m g ·`` (largest CoP bound) for the multiplied-out CoP rows of eq. (15) [Nm], ``τ_max,j`` for
#: the joint torques [Nm], and 1 for ``s``. Why 1e-6: a healthy solve sits far inside it (Clarabel
#: stops at 1e-8 relative feasibility; DAQP meets equalities to round-off and inequalities to
#: 1e-6 *absolute*, i.e. ~1e-9 of m g; round-off itself is ~1e-13), and it is far below anything
#: physical (1 mN of base-wrench imbalance on a 900 N robot, 3 µNm on a 3 Nm wrist). An answer
#: outside it is a solver malfunction, not noise, and is refused.
CERT_REL_TOL = _C["cert_rel_tol"]
#: Joint j counts as torque-saturated when |τ_j| ≥ (1 − ACTIVE_REL_TOL) τ_max,j (an interior-point
#: answer approaches an active bound only to ~1e-8 relative).
ACTIVE_REL_TOL = _C["active_rel_tol"]
#: An answer's ``s`` outside [0, 1] by at most this much is clipped (and the clipped answer is what
#: gets certified); more is refused. Interior-point stopping tests are relative to the largest data
#: (~1e3 here), so a bound row in units of ``s`` may miss by ~1e-6..1e-5.
S_CLIP_TOL = _C["s_clip_tol"]
#: ``s_k < 1 − RELAXED_TOL`` is reported as relaxed.
RELAXED_TOL = _C["relaxed_tol"]
#: DAQP's settings, the same as the embedded step's (``eps_prox = 0``: the Hessian is the
#: identity in the scaled variables, no regularisation).
DAQP_SETTINGS: dict[str, float] = dict(_contract.DAQP_SETTINGS) | {"eps_prox": 0.0}


# =========================================================================== parameters

_PARAM_RANGES = _contract.PARAM_RANGES


def _ranged(value, field: str, what: str) -> float:
    """``value`` as a number in the range of the params field ``field`` (the contract's, the one
    the TOML schema and the library check)."""
    r = _PARAM_RANGES[field]
    return number(
        value, what, QPError, r.lo, r.hi, f" {r.unit}" if r.unit else "", open_lo=r.lo_open
    )


@dataclass(frozen=True)
class ContactModel:
    """Contact model of each sole, eqs. (13)-(15), in the sole frame.

    ``f_min`` [N] minimum normal force; ``mu`` friction coefficient; ``px``, ``py`` [m] the CoP
    rectangle ``(min, max)`` along the sole x/y axes. ``mu_torsion`` [m] (optional, off by default)
    adds ``|m̃_z| ≤ mu_torsion · f̃_z``, a simple bound on the yaw moment.
    """

    f_min: float = 50.0
    mu: float = 0.4
    px: tuple[float, float] = (-0.07, 0.13)
    py: tuple[float, float] = (-0.045, 0.045)
    mu_torsion: float | None = None

    def __post_init__(self):
        _ranged(self.f_min, "f_min", "ContactModel.f_min")
        _ranged(self.mu, "mu", "ContactModel.mu")
        for name in ("px", "py"):
            lo, hi = array(getattr(self, name), (2,), f"ContactModel.{name}", QPError)
            for x in (lo, hi):
                _ranged(float(x), name, f"ContactModel.{name}")
            if not lo < hi:
                raise QPError(
                    f"ContactModel.{name} must be (min, max) in metres with min < max, got ({lo}, {hi})"
                )
        if self.mu_torsion is not None:
            number(
                self.mu_torsion, "ContactModel.mu_torsion", QPError, 0.0, 1.0, " m", open_lo=True
            )


@dataclass(frozen=True)
class QPParams:
    """What the QP needs that does not change from step to step.

    - ``contact``: the :class:`ContactModel` of both soles.
    - ``tau_max`` (n,) [Nm]: joint torque limits, eq. (16).
    - ``mass`` [kg]: total mass; gives the default ``F_bal^d`` and the certification scales.
    - ``Q_sole`` (6,): diagonal weight of one sole's (f, m) in eq. (12); Q = blockdiag(Q_sole, Q_sole).
    - ``relax_weights``: task → ``w_k`` of ``(1 − s_k)²``, exactly the names in :data:`TASKS`; the
      lowest weight is given up first.
    - ``relax_linear`` (default 0, i.e. the cost above as specified): adds
      ``relax_linear · w_k · (1 − s_k)``, an exact penalty. With the quadratic term alone, a task
      wrench whose base-row part pushes ``F_bal`` away from ``F_bal^d`` is always scaled down a
      little even when the problem is feasible (1e-5..1e-3 on Talos, so ``relaxed`` is rarely
      empty); the linear term keeps ``s_k = 1`` exactly while ``relax_linear · w_k`` exceeds the
      task's marginal benefit (0.05 did on every feasible test state), and makes the order strict —
      the next task gives nothing until the previous one is at ``s = 0`` — once
      ``relax_linear ≥ 2/(r − 1)`` for neighbouring weight ratio ``r`` (0.02 for the default 100).
      Costs Clarabel iterations (9 → 15 measured on random states), not DAQP's.
    """

    contact: ContactModel
    tau_max: np.ndarray
    mass: float
    Q_sole: np.ndarray = field(default_factory=lambda: np.array([1e-3, 1e-3, 1e-3, 1.0, 1.0, 1.0]))
    relax_weights: Mapping[str, float] = field(default_factory=lambda: dict(DEFAULT_RELAX_WEIGHTS))
    relax_linear: float = 0.0

    def __post_init__(self):
        instance(
            self.contact,
            ContactModel,
            "QPParams.contact",
            QPError,
            "a ContactModel(f_min, mu, px, py)",
        )
        try:
            tau_max = float_array(self.tau_max, copy=True).reshape(-1)
        except NotNumbers as why:
            raise QPError(f"QPParams.tau_max must be positive torques [Nm], got {why}") from None
        if tau_max.size == 0 or not np.all(np.isfinite(tau_max)) or np.any(tau_max <= 0):
            raise QPError(
                "QPParams.tau_max must be a non-empty vector of positive finite torques [Nm]"
            )
        Q_sole = array(self.Q_sole, (6,), "QPParams.Q_sole (6 weights of f, m)", QPError).copy()
        rq = _PARAM_RANGES["Q_sole"]
        if not all(rq.contains(float(x)) for x in Q_sole):
            raise QPError(
                f"QPParams.Q_sole must be 6 weights of (f, m) in {rq.text} (Q positive definite), "
                f"got {Q_sole.tolist()}"
            )
        number(self.mass, "QPParams.mass", QPError, 0.0, 1e5, " kg", open_lo=True)
        instance(
            self.relax_weights,
            Mapping,
            "QPParams.relax_weights",
            QPError,
            f"a mapping of {', '.join(TASKS)} to weights",
        )
        weights = dict(self.relax_weights)
        if sorted(map(str, weights)) != sorted(TASKS):
            raise QPError(
                f"QPParams.relax_weights must give a weight for exactly {', '.join(TASKS)}, "
                f"got {shown(sorted(map(str, weights)))}"
            )
        for t, w in weights.items():
            _ranged(w, "relax_w", f"QPParams.relax_weights[{t!r}]")
        _ranged(self.relax_linear, "relax_linear", "QPParams.relax_linear")
        tau_max.setflags(write=False)
        Q_sole.setflags(write=False)
        object.__setattr__(self, "tau_max", tau_max)
        object.__setattr__(self, "Q_sole", Q_sole)
        object.__setattr__(self, "relax_weights", {t: float(weights[t]) for t in TASKS})

    @property
    def n(self) -> int:
        return int(self.tau_max.size)

    @property
    def nv(self) -> int:
        return self.n + 6

    @property
    def weight(self) -> float:
        """Body weight m g [N]."""
        return self.mass * GRAVITY

    @classmethod
    def from_robot(cls, robot, **overrides) -> QPParams:
        """Parameters of a :class:`hierbal_cli.model.RobotModel` (its TOML's ``[contact]``, ``[qp]``)."""
        c = robot_model(robot, QPError).config.contact
        kw = dict(
            contact=ContactModel(f_min=c.f_min, mu=c.mu, px=tuple(c.px), py=tuple(c.py)),
            tau_max=robot.tau_max,
            mass=robot.mass,
            Q_sole=np.asarray(c.Q, dtype=float),
            relax_weights=dict(zip(robot.config.relax_order, robot.config.relax_weights)),
        )
        kw.update(overrides)
        return cls(**kw)


def default_F_bal_d(mass: float, g0: float = GRAVITY) -> np.ndarray:
    """Default desired distribution: the weight shared equally by the soles, no moments. (12,) [N, Nm]."""
    F = np.zeros(12)
    F[2] = F[8] = 0.5 * mass * g0
    return F
