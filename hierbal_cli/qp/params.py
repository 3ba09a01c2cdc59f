"""What the wrench-distribution QP needs that does not change from step to step: the contacts
(their type and contact model), the task columns and their soft-constraint weights, the torque
limits, and the numerical constants of its certificate (from the contract,
``hierbal_cli/base/contract.py``)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from hierbal_cli.base import contract as _contract
from hierbal_cli.base.structure import (
    CONTACT_TYPES,
    NAME_RE,
    Contact,
    Hierarchy,
    Structure,
    Task,
    surface_frame,
)

from ..arguments import NotNumbers, array, float_array, instance, number, robot_model, shown
from ..errors import QPError

#: The solvers of the Python wrench-distribution QP (one module each in :mod:`.backends`).
QP_SOLVERS: tuple[str, ...] = ("clarabel", "daqp")
FRICTION_MODELS: tuple[str, ...] = ("cone", "pyramid")
_C = _contract.CONSTANTS
GRAVITY = _C["gravity"]  # m/s², for F_bal^d and the certification scales

#: Certification tolerance, relative to each quantity's natural scale: the body weight ``m g`` for
#: forces [N] (eq. 11 force rows, eqs. 13-14, f_max), ``m g · 1 m`` for the base moments of eq. (11)
#: [Nm], ``m g ·`` (the contact's largest CoP bound) for the multiplied-out CoP rows of eq. (15)
#: [Nm], ``τ_max,j`` for the joint torques [Nm], and 1 for ``s``. Why 1e-6: a healthy solve sits far
#: inside it (Clarabel stops at 1e-8 relative feasibility; DAQP meets equalities to round-off and
#: inequalities to 1e-6 *absolute*, i.e. ~1e-9 of m g; round-off itself is ~1e-13), and it is far
#: below anything physical (1 mN of base-wrench imbalance on a 900 N robot, 3 µNm on a 3 Nm wrist).
#: An answer outside it is a solver malfunction, not noise, and is refused.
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


def _ranged(value, kind: str, what: str) -> float:
    """``value`` as a number in the range of the params kind ``kind`` (the contract's, the one
    the TOML schema and the library check)."""
    r = _PARAM_RANGES[kind]
    return number(
        value, what, QPError, r.lo, r.hi, f" {r.unit}" if r.unit else "", open_lo=r.lo_open
    )


def _ranged_vector(value, size: int, kind: str, what: str) -> tuple[float, ...]:
    """``value`` as ``size`` floats, each in the range of ``kind``."""
    a = array(value, (size,), what, QPError)
    r = _PARAM_RANGES[kind]
    if not all(r.contains(float(x)) for x in a):
        raise QPError(f"{what} must have every entry in {r.text}, got {shown(a.tolist())}")
    return tuple(float(x) for x in a)


@dataclass(frozen=True)
class QPContact:
    """One contact of the QP and its contact model (:data:`~hierbal_cli.base.structure.CONTACT_TYPES`).

    - ``type`` ``"surface6d"`` (a sole: a wrench ``(f, m)`` at the contact frame, eqs. 13-15) or
      ``"point3d"`` (a force ``f`` in the friction pyramid or cone of a surface normal);
    - ``Q`` (dim,): diagonal weight of the contact's force variables in eq. (12);
    - ``f_min``, ``f_max`` [N]: the normal force's bounds (eq. 13 and the largest normal force);
    - ``mu``: friction coefficient, eq. (14);
    - ``cop_x``, ``cop_y`` [m] (surface6d): the CoP rectangle ``(min, max)`` in the contact frame,
      eq. (15); ``mu_torsion`` [m] (surface6d, optional, off by default) adds
      ``|m̃_z| ≤ mu_torsion · f̃_z``, a simple bound on the yaw moment;
    - ``R_surface`` (3, 3) (point3d): the constant world-from-surface rotation
      ``surface_frame(normal)``, the rotation the caller passes as the contact's ``R_c``.

    Values are stored as tuples (a contact compares and hashes by value).
    """

    name: str
    type: str
    Q: tuple[float, ...]
    f_min: float
    f_max: float
    mu: float
    cop_x: tuple[float, float] = (0.0, 0.0)
    cop_y: tuple[float, float] = (0.0, 0.0)
    R_surface: tuple[tuple[float, ...], ...] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    mu_torsion: float | None = None

    def __post_init__(self):
        if not isinstance(self.name, str) or not NAME_RE.match(self.name):
            raise QPError(
                f"QPContact.name must be a lower-case identifier (letters, digits, _), got "
                f"{shown(self.name)}"
            )
        what = f"contact {self.name!r}"
        if not isinstance(self.type, str) or self.type not in CONTACT_TYPES:
            raise QPError(
                f"{what}: unknown contact type {shown(self.type)}: use one of "
                f"{', '.join(CONTACT_TYPES)}"
            )
        dim = CONTACT_TYPES[self.type].dim
        object.__setattr__(
            self, "Q", _ranged_vector(self.Q, dim, "Q", f"{what}: Q ({dim} weights)")
        )
        for name in ("f_min", "f_max", "mu"):
            object.__setattr__(
                self, name, float(_ranged(getattr(self, name), name, f"{what}: {name}"))
            )
        if self.type == "surface6d":
            for name in ("cop_x", "cop_y"):
                v = _ranged_vector(getattr(self, name), 2, "cop", f"{what}: {name} (min, max)")
                object.__setattr__(self, name, (float(v[0]), float(v[1])))
            if self.mu_torsion is not None:
                object.__setattr__(
                    self,
                    "mu_torsion",
                    float(
                        number(
                            self.mu_torsion,
                            f"{what}: mu_torsion",
                            QPError,
                            0.0,
                            1.0,
                            " m",
                            open_lo=True,
                        )
                    ),
                )
        else:
            if self.mu_torsion is not None:
                raise QPError(
                    f"{what}: mu_torsion bounds a sole's yaw moment; a point3d contact has none"
                )
            R = array(self.R_surface, (3, 3), f"{what}: R_surface", QPError).astype(
                float, copy=True
            )
            if np.abs(R.T @ R - np.eye(3)).max() > 1e-9 or np.linalg.det(R) < 0:
                raise QPError(
                    f"{what}: R_surface must be a rotation (world from surface): build it with "
                    "surface_frame(normal)"
                )
            object.__setattr__(self, "R_surface", tuple(tuple(float(x) for x in r) for r in R))

    @property
    def dim(self) -> int:
        return CONTACT_TYPES[self.type].dim

    @property
    def cop_length(self) -> float:
        """The length [m] of the moment rows' scale: the largest CoP (or torsion) bound, 0 for a point."""
        return max(abs(v) for v in (*self.cop_x, *self.cop_y, self.mu_torsion or 0.0))

    @classmethod
    def from_contact(cls, c: Contact, **overrides) -> QPContact:
        """The QP's contact of a declared :class:`~hierbal_cli.base.structure.Contact`."""
        kw: dict = dict(name=c.name, type=c.type, Q=c.Q, f_min=c.f_min, f_max=c.f_max, mu=c.mu)
        if c.type == "surface6d":
            kw |= dict(cop_x=tuple(c.cop_x), cop_y=tuple(c.cop_y))
        else:
            kw["R_surface"] = surface_frame(c.normal)
        return cls(**(kw | overrides))

    def as_contact(self) -> Contact:
        """The declared form (for the contract's relations; the frame is not the QP's business)."""
        return Contact(
            self.name,
            "",
            self.type,
            self.mu,
            self.f_min,
            self.f_max,
            self.Q,
            self.cop_x,
            self.cop_y,
        )


@dataclass(frozen=True)
class QPParams:
    """What the QP needs that does not change from step to step.

    - ``contacts``: the :class:`QPContact` of every contact, in declaration order (they stack
      ``F_bal``);
    - ``tasks``: the task names in declaration order (the columns of ``W``, the entries of ``s``);
    - ``relax_weights``: task → ``w_k`` of ``(1 − s_k)²`` for the tasks of the current hierarchy, in
      its ``relax_order`` (first given up first: the weights increase strictly along it, each above
      every contact's ``Q``, the contract's ``relax_weights`` relation). A task without a weight is
      not in the hierarchy: its column of ``W`` is zero and its ``s_k`` is reported as 1 (its
      variable is scaled with the largest weight, which keeps the Hessian the identity);
    - ``tau_max`` (n,) [Nm]: joint torque limits, eq. (16);
    - ``mass`` [kg]: total mass; gives the default ``F_bal^d`` and the certification scales;
    - ``relax_linear`` (default 0, i.e. the cost above as specified): adds
      ``relax_linear · w_k · (1 − s_k)``, an exact penalty. With the quadratic term alone, a task
      wrench whose base-row part pushes ``F_bal`` away from ``F_bal^d`` is always scaled down a
      little even when the problem is feasible (1e-5..1e-3 on Talos, so ``relaxed`` is rarely
      empty); the linear term keeps ``s_k = 1`` exactly while ``relax_linear · w_k`` exceeds the
      task's marginal benefit (0.05 did on every feasible test state), and makes the order strict —
      the next task gives nothing until the previous one is at ``s = 0`` — once
      ``relax_linear ≥ 2/(r − 1)`` for neighbouring weight ratio ``r`` (0.02 for the ratio 100).
      Costs Clarabel iterations (9 → 15 measured on random states), not DAQP's.

    Each value is checked against its kind's range (``PARAM_RANGES``) and the whole set against
    the contract's relations (``relation_problem``); a failure is one :class:`QPError`.
    """

    contacts: tuple[QPContact, ...]
    tasks: tuple[str, ...]
    relax_weights: Mapping[str, float]
    tau_max: np.ndarray
    mass: float
    relax_linear: float = 0.0

    def __post_init__(self):
        try:
            contacts = tuple(self.contacts)
            tasks = tuple(self.tasks)
        except TypeError:
            raise QPError(
                "QPParams.contacts and QPParams.tasks must be sequences (of QPContact, of task names)"
            ) from None
        if not contacts:
            raise QPError("QPParams.contacts is empty: the QP needs at least one contact")
        for c in contacts:
            instance(
                c,
                QPContact,
                "QPParams.contacts[...]",
                QPError,
                "build it with QPContact(...) or QPContact.from_contact",
            )
        names = [c.name for c in contacts]
        if len(set(names)) != len(names):
            raise QPError(
                f"QPParams.contacts has repeated names {shown(names)}: name each contact once"
            )
        if not tasks or not all(isinstance(t, str) and NAME_RE.match(t) for t in tasks):
            raise QPError(
                f"QPParams.tasks must be one or more task names (lower-case identifiers), got {shown(tasks)}"
            )
        if len(set(tasks)) != len(tasks):
            raise QPError(f"QPParams.tasks has repeated names {shown(tasks)}")
        try:
            tau_max = float_array(self.tau_max, copy=True).reshape(-1)
        except NotNumbers as why:
            raise QPError(f"QPParams.tau_max must be positive torques [Nm], got {why}") from None
        # The params field's range, or a released joint's limit (the ladder's second solve).
        r = _PARAM_RANGES["tau_max"]
        released = _contract.CONSTANTS["released_tau"]
        if tau_max.size == 0 or not all(r.contains(float(x)) or x == released for x in tau_max):
            raise QPError(
                f"QPParams.tau_max must be a non-empty vector of torques in {r.text} (or "
                f"{released:g} Nm, a released limit)"
            )
        number(self.mass, "QPParams.mass", QPError, 0.0, 1e5, " kg", open_lo=True)
        instance(
            self.relax_weights,
            Mapping,
            "QPParams.relax_weights",
            QPError,
            "a mapping of task names to weights, in relax order",
        )
        weights = {str(t): w for t, w in self.relax_weights.items()}
        unknown = sorted(set(weights) - set(tasks))
        if unknown or not weights:
            raise QPError(
                f"QPParams.relax_weights must weigh some of the tasks {', '.join(tasks)}, got "
                f"{shown(sorted(weights))}"
                + (f" (unknown: {', '.join(unknown)})" if unknown else "")
            )
        weights = {
            t: float(_ranged(w, "relax_w", f"QPParams.relax_weights[{t!r}]"))
            for t, w in weights.items()
        }
        _ranged(self.relax_linear, "relax_linear", "QPParams.relax_linear")
        tau_max.setflags(write=False)
        object.__setattr__(self, "contacts", contacts)
        object.__setattr__(self, "tasks", tasks)
        object.__setattr__(self, "tau_max", tau_max)
        object.__setattr__(self, "mass", float(self.mass))
        object.__setattr__(self, "relax_weights", weights)
        object.__setattr__(self, "relax_linear", float(self.relax_linear))
        self._check_relations()

    def _check_relations(self) -> None:
        """The contract's cross-checks (``relation_problem``) of these values, as one QPError."""
        st = Structure(
            tuple(c.as_contact() for c in self.contacts),
            # only the names matter to the relations: the task kind is not the QP's business
            tuple(Task(t, "posture") for t in self.tasks),
            (Hierarchy("qp", 0, (), True, tuple(self.relax_weights), (), ""),),
        )
        p = self.params_values() | {
            "relax_w": [self.relax_weights.get(t, np.inf) for t in self.tasks]
        }
        why = _contract.relation_problem(st, p, self.mass)
        if why is None:
            return
        rel, at, detail = why
        message = next(r.message for r in _contract.PARAM_RELATIONS if r.name == rel)
        fixes = {
            "cop_interval": f"give {at} as (min, max) with min < max",
            "f_bounds": f"lower {at} below the contact's f_max",
            "f_min_weight": "lower the contacts' f_min (their sum must not exceed m g)",
            "relax_weights": "order QPParams.relax_weights as the relax order (first given up first) "
            "with strictly increasing weights, each above every contact's Q",
        }
        raise QPError(f"QP parameters refused ({rel}): {detail}: {message}; {fixes[rel]}")

    def params_values(self) -> dict[str, list[float]]:
        """These values as the contract's params fields (``params_fields``): per contact
        ``<c>_Q``, ``<c>_f_min``, ``<c>_f_max``, ``<c>_mu`` (and a sole's ``<c>_cop_x``,
        ``<c>_cop_y``), then ``tau_max`` and ``relax_linear``. (``relax_w`` spans every hierarchy;
        these parameters hold one hierarchy's weights.)"""
        out: dict[str, list[float]] = {}
        for c in self.contacts:
            out |= {
                f"{c.name}_Q": list(c.Q),
                f"{c.name}_f_min": [c.f_min],
                f"{c.name}_f_max": [c.f_max],
                f"{c.name}_mu": [c.mu],
            }
            if c.type == "surface6d":
                out |= {f"{c.name}_cop_x": list(c.cop_x), f"{c.name}_cop_y": list(c.cop_y)}
        return out | {"tau_max": self.tau_max.tolist(), "relax_linear": [self.relax_linear]}

    # ---- sizes
    @property
    def n(self) -> int:
        return int(self.tau_max.size)

    @property
    def nv(self) -> int:
        return self.n + 6

    @property
    def n_force(self) -> int:
        """Force variables ``F_bal``: Σ contact dims."""
        return sum(c.dim for c in self.contacts)

    @property
    def n_tasks(self) -> int:
        return len(self.tasks)

    def force_slices(self) -> list[slice]:
        """Each contact's slice of ``F_bal``."""
        out, off = [], 0
        for c in self.contacts:
            out.append(slice(off, off + c.dim))
            off += c.dim
        return out

    @property
    def weight(self) -> float:
        """Body weight m g [N]."""
        return self.mass * GRAVITY

    @property
    def task_weights(self) -> np.ndarray:
        """``w_k`` per task in declaration order (n_tasks,); a task without a weight gets the largest."""
        top = max(self.relax_weights.values())
        return np.array([self.relax_weights.get(t, top) for t in self.tasks])

    @property
    def Q(self) -> np.ndarray:
        """The diagonal of eq. (12)'s ``Q`` over ``F_bal`` (n_force,)."""
        return np.concatenate([c.Q for c in self.contacts])

    def with_relax_weights(self, weights: Mapping[str, float]) -> QPParams:
        """The same parameters with other soft-constraint weights."""
        return QPParams(
            self.contacts, self.tasks, weights, self.tau_max, self.mass, self.relax_linear
        )

    def with_contact(self, name: str, **changes) -> QPParams:
        """The same parameters with the contact ``name``'s fields changed (checked again)."""
        names = [c.name for c in self.contacts]
        if name not in names:
            raise QPError(f"unknown contact {shown(name)}: use one of {', '.join(names)}")
        contacts = tuple(
            dataclasses.replace(c, **changes) if c.name == name else c for c in self.contacts
        )
        return dataclasses.replace(self, contacts=contacts)

    # ---- constructors
    @classmethod
    def from_structure(
        cls, structure: Structure, hierarchy_name: str, tau_max, mass: float, **overrides
    ) -> QPParams:
        """Parameters of a model's :class:`~hierbal_cli.base.structure.Structure` under the hierarchy
        ``hierarchy_name`` (its ``relax_order`` and ``relax_weights``); ``overrides`` replace fields."""
        instance(
            structure, Structure, "structure", QPError, "a hierbal_cli.base.structure.Structure"
        )
        try:
            h = structure.hierarchy(hierarchy_name)
        except KeyError:
            raise QPError(
                f"unknown hierarchy {shown(hierarchy_name)}: use one of "
                f"{', '.join(structure.hierarchy_names)}"
            ) from None
        kw: dict = dict(
            contacts=tuple(QPContact.from_contact(c) for c in structure.contacts),
            tasks=tuple(t.name for t in structure.tasks),
            relax_weights=dict(zip(h.relax_order, h.relax_weights)),
            tau_max=tau_max,
            mass=mass,
        )
        return cls(**(kw | overrides))

    @classmethod
    def from_robot(cls, robot, hierarchy: str = "int-over-com", **overrides) -> QPParams:
        """Parameters of a :class:`hierbal_cli.model.RobotModel` (its ``structure``, torque limits and mass)."""
        robot = robot_model(robot, QPError)
        st = getattr(robot, "structure", None)
        if not isinstance(st, Structure):
            raise QPError(
                "the robot model has no structure (robot.structure, its contacts, tasks and "
                "hierarchies): load it with hierbal_cli.model.load_model"
            )
        kw = dict(tau_max=robot.tau_max, mass=robot.mass) | overrides
        return cls.from_structure(st, hierarchy, **kw)


def default_F_bal_d(params: QPParams) -> np.ndarray:
    """Default desired distribution (n_force,) [N, Nm] of the contract
    (:func:`hierbal_cli.base.contract.default_F_bal_d`): the weight ``m g`` shared equally by the
    world-z forces of the surface6d contacts, no moments; the point contacts get zero."""
    return np.array(_contract.default_F_bal_d(params.contacts, params.mass))
