"""The contract between the generated library and every caller, declared once.

Everything a caller of ``libhierbal_<m>`` must agree on lives here and nowhere else: the
status codes of a step and their meaning, the reasons for refusing an input, the flat buffer
layouts as functions of the model's structure (its contacts, tasks and hierarchies,
:mod:`.structure`), the run-time parameters with their ranges by kind (the one set of ranges the
TOML schema, the Python controller and the C library check) and their relations, the reasons for
refusing a parameter vector, and the numerical constants of the QP certificate and of the
degradation ladder. :mod:`hierbal_codegen.generate` emits all of it into the generated headers
(``<m>_hierbal.h`` for C users, ``hb_model.h`` for the core) and into ``manifest.json``; the
Python runtime reads it back from the manifest. This module imports
nothing but the standard library.

Buffers (all ``double``, matrices column-major):

* ``ref``: the references of one step (:func:`ref_layout`);
* ``params``: gains, contact model, torque limits and soft-constraint weights, set once per
  controller (:func:`params_layout`; defaults from the model TOML);
* ``core``: outputs of the controller core, the task wrenches and the projected columns of
  eq. (10) that the wrench-distribution QP needs (:func:`core_layout`);
* ``step``: outputs of one whole step, eqs. (7)–(17) and (21) with the degradation ladder; its
  last field is the ``core`` block of that step (:func:`step_layout`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .structure import CONTACT_TYPES, TASK_TYPES, Structure, Task

#: Version of the manifest's format (a reader refuses any other).
MANIFEST_VERSION = 4

#: Version of the generated library and of its C API (major, minor, patch), emitted as
#: ``<M>_HB_VERSION*`` and returned by ``<m>_hb_version()``; CMake builds the shared library with
#: the SONAME ``libhierbal_<m>.so.<major>.<minor>`` (before 1.0 a minor release may change the
#: API) and refuses to build a header of another version. ``pyproject.toml`` carries the same.
LIBRARY_VERSION: tuple[int, int, int] = (0, 2, 0)


def version_string() -> str:
    """``LIBRARY_VERSION`` as ``"major.minor.patch"``."""
    return ".".join(str(x) for x in LIBRARY_VERSION)


def version_number() -> int:
    """``LIBRARY_VERSION`` as one integer, ``major * 10000 + minor * 100 + patch``."""
    major, minor, patch = LIBRARY_VERSION
    return major * 10000 + minor * 100 + patch


#: Status of one step, by code. The order of the ladder (see ``csrc/hb_step.cpp``): the QP
#: scales the lower task wrenches down (``relaxed``); the torque limits of joints that ``F_bal``
#: cannot reach are released and the actuators saturate (``saturated``); a recovery QP misses
#: eq. (11) by the least amount (``recovered``); the last torque is held (``qp_fallback``).
#: ``bad_input`` holds the last torque; ``singular`` maps the task wrenches without projection.
STATUSES: tuple[tuple[str, str], ...] = (
    ("ok", "every task wrench applied in full"),
    ("relaxed", "the QP scaled lower task wrenches down (soft constraints of Sec. II-E)"),
    ("singular", "the hierarchy is singular: the non-projected (HRO) mapping was used"),
    ("qp_fallback", "no certified distribution: the last torque is held"),
    ("bad_input", "the input was refused: the last torque is held"),
    ("recovered", "eqs. (11)-(16) infeasible: the recovery QP missed eq. (11) by the least amount"),
    (
        "saturated",
        "the torque limits of joints F_bal cannot reach were released; the actuators saturate",
    ),
    (
        "watchdog",
        "more than watchdog_steps steps in a row held the last torque (bad_input, qp_fallback): "
        "the safe output, pure joint damping -D_pose theta_dot within tau_max (zero torque where "
        "v is refused), until a step is not held",
    ),
)
STATUS_CODES: dict[str, int] = {name: i for i, (name, _) in enumerate(STATUSES)}

#: Why an input was refused (``bad_input``), by code; 0 = accepted.
BAD_INPUT: tuple[tuple[str, str], ...] = (
    ("none", ""),
    ("q_nonfinite", "NaN/Inf in the configuration q"),
    ("v_nonfinite", "NaN/Inf in the velocity v"),
    ("ref_nonfinite", "NaN/Inf in the references"),
    (
        "q_range",
        "the configuration q is out of range (|position| > {max_position} m or |angle| > {max_angle} rad)",
    ),
    ("v_range", "the velocity v is out of range (|v| > {max_velocity} m/s or rad/s)"),
    (
        "ref_range",
        "a reference is out of range (positions {max_position} m, angles {max_angle} rad, "
        "velocities {max_velocity}, wrenches {max_wrench} N or Nm)",
    ),
    ("base_quat_zero", "the base quaternion q[3:7] is zero"),
    ("base_quat_norm", "the base quaternion q[3:7] is not unit (|norm - 1| > {quat_norm_tol})"),
    ("ref_quat_zero", "a reference quaternion (a task's _quat field) is zero"),
    (
        "ref_quat_norm",
        "a reference quaternion (a task's _quat field) is not unit (|norm - 1| > {quat_norm_tol})",
    ),
    ("null_pointer", "a null pointer was given for q, v or the references (C API)"),
    (
        "params",
        "the parameters were refused (NaN/Inf, out of their ranges or inconsistent): check them with "
        "hb_check_params",
    ),
)

#: Return codes of the controller core and of the analysis functions.
CORE_CODES: tuple[tuple[str, str], ...] = (
    ("ok", ""),
    ("mass_matrix", "M(q) is not positive definite at this configuration"),
    (
        "singular",
        "the hierarchy is singular at this configuration (J_aug M^-1 J_aug^T, or for HRO J_h J_h^T "
        "of eq. (21), not positive definite or conditioned below cond_min)",
    ),
    ("bad_input", "bad input to the core (NaN/Inf or unknown variant)"),
    ("basis", "the null-space basis of J_aug is ill-conditioned at this configuration"),
    (
        "null_pointer",
        "a null pointer was given for the context, the arguments, the results or q (C API)",
    ),
    ("no_memory", "the context of the call could not be allocated"),
)

#: Status of one QP solve, by code.
QP_STATUSES: tuple[str, ...] = (
    "solved",
    "almost_solved",
    "inaccurate",
    "infeasible",
    "max_iter",
    "failed",
    "not_run",
)

#: Numerical constants of the step. Each is explained where the Python reference uses it
#: (:mod:`hierbal_cli.qp`); the C step uses the same values.
CONSTANTS: dict[str, float] = {
    "gravity": 9.81,  # m/s², F_bal^d and the certification scales
    # QP certificate: residual tolerance relative to each row's natural scale (m g for forces,
    # m g · 1 m for base moments, m g · CoP length for CoP rows, tau_max for torques).
    "cert_rel_tol": 1e-6,
    "s_clip_tol": 1e-4,  # s outside [0, 1] by at most this is clipped, more refused
    "relaxed_tol": 1e-6,  # s_k < 1 - relaxed_tol is reported as relaxed
    "active_rel_tol": 1e-5,  # |tau_j| >= (1 - this) tau_max,j counts as at the limit
    # Degradation ladder: solve again with the passive joints' limits released when the CoM
    # scale drops below 1 - release_s_com; keep that answer if it raises the CoM scale by more
    # than release_gain; released limits are this many Nm.
    "release_s_com": 1e-3,
    "release_gain": 1e-6,
    "released_tau": 1e6,
    # Recovery QP: weight of the miss of eq. (11) [1/N², 1/(Nm)²] and the factor on the task
    # weights inside it, so that 1 N of miss costs as much as giving up the CoM wrench (1e8 · 1e-3)
    # while the weights span no more than 1e8 over Q (DAQP's accuracy needs that); tolerance of
    # its certificate (contact rows and torque limits, relative).
    "recovery_w_e": 1e5,
    "recovery_task_scale": 1e-3,
    "recovery_tol": 1e-5,
    # Input ranges: larger finite values are refused as bad input.
    "max_position": 1e3,  # m (base and reference positions)
    "max_angle": 1e2,  # rad (joint angles and posture references)
    "max_velocity": 1e3,  # m/s, rad/s
    "max_wrench": 1e6,  # N, Nm (feed-forward and desired sole wrenches)
    "quat_norm_tol": 1e-3,  # a quaternion is normalised if |norm - 1| <= this, else refused
    "quat_zero_norm": 1e-6,  # a quaternion of norm at most this is refused as zero
    # Hierarchy conditioning below which the core reports the hierarchy singular (default of
    # the params field cond_min).
    "cond_min": 1e-12,
}

#: The DAQP settings of the wrench-distribution QP (DAQP's defaults, written down so that the C
#: step and the Python reference solve with the same ones).
DAQP_SETTINGS: dict[str, float] = {
    "primal_tol": 1e-6,
    "dual_tol": 1e-12,
    "zero_tol": 1e-11,
    "pivot_tol": 1e-6,
    "progress_tol": 1e-14,
    "cycle_tol": 10,
    "iter_limit": 1000,
}


@dataclass(frozen=True)
class Layout:
    """Ordered ``(name, size)`` fields of one flat ``double`` buffer."""

    name: str
    fields: tuple[tuple[str, int], ...]

    @property
    def offsets(self) -> dict[str, tuple[int, int]]:
        out, off = {}, 0
        for fname, size in self.fields:
            out[fname] = (off, size)
            off += size
        return out

    @property
    def size(self) -> int:
        return sum(s for _, s in self.fields)

    def as_dict(self) -> dict:
        """``{field: [offset, size], ..., "size": total}`` (the manifest's form)."""
        return {k: list(v) for k, v in self.offsets.items()} | {"size": self.size}


def _task_ref_fields(t: Task, n: int) -> list[tuple[str, int]]:
    if t.type == "posture":
        return [(f"{t.name}_theta_d", n)]
    return [(f"{t.name}_{kind}", size * max(1, t.n_frames)) for kind, size in t.kind.refs]


def ref_layout(st: Structure, n: int) -> Layout:
    """References of one step, per task in declaration order, then ``F_bal_d``.

    A ``frame6d`` or ``com_frame`` task has ``<task>_pos`` (3 per frame; ``com_frame``: the CoM),
    ``_quat`` (4 per frame, ``(x, y, z, w)``), ``_twist`` (6 per frame, LOCAL_WORLD_ALIGNED
    (linear, angular); ``com_frame``: CoM velocity, hip angular velocity) and ``_ff`` (6 per
    frame: a feed-forward wrench added to the task wrench of eq. 7, zero by default); a
    ``position3d`` task ``_pos``, ``_vel``, ``_ff`` (3 per frame); an ``orientation3d`` task
    ``_quat``, ``_omega``, ``_ff`` (a moment); the posture ``_theta_d`` (n). ``F_bal_d``: the
    desired contact forces of eq. (12), per contact in declaration order (world axes at the
    contact: ``(f, m)`` for a sole, ``f`` for a point).
    """
    fields: list[tuple[str, int]] = []
    for t in st.tasks:
        fields += _task_ref_fields(t, n)
    fields.append(("F_bal_d", st.n_force))
    return Layout("ref", tuple(fields))


#: Range class of each kind of reference field (the ``max_*`` constants above; ``quat``: a unit
#: quaternion per 4 entries).
REF_RANGE_KINDS: dict[str, str] = {
    "pos": "max_position",
    "quat": "quat",
    "twist": "max_velocity",
    "vel": "max_velocity",
    "omega": "max_velocity",
    "ff": "max_wrench",
    "theta_d": "max_angle",
}


def ref_ranges(st: Structure, n: int) -> dict[str, str]:
    """The range class of every reference field (:data:`REF_RANGE_KINDS`)."""
    out = {}
    for t in st.tasks:
        for fname, _ in _task_ref_fields(t, n):
            out[fname] = REF_RANGE_KINDS[fname[len(t.name) + 1 :]]
    out["F_bal_d"] = "max_wrench"
    return out


@dataclass(frozen=True)
class ParamRange:
    """The range of every entry of one kind of params field: ``lo < x <= hi`` if ``lo_open``,
    else ``lo <= x <= hi`` (always finite)."""

    lo: float
    hi: float
    lo_open: bool
    unit: str
    doc: str

    def contains(self, x: float) -> bool:
        return math.isfinite(x) and (x > self.lo if self.lo_open else x >= self.lo) and x <= self.hi

    @property
    def text(self) -> str:
        """``(0, 1e+06] N/m``: the interval and the unit."""
        return f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}]" + (
            f" {self.unit}" if self.unit else ""
        )


_GAIN_MAX = 1e6  # every gain: far beyond what a 1 kHz loop can use

#: The range of each *kind* of params field (:func:`params_fields` gives every field its kind).
#: ``tau_max`` stays below ``released_tau``, the limit a released joint gets; ``Q`` at most 1e12
#: apart keeps eq. (12)'s projection of F_bal^d well posed.
PARAM_RANGES: dict[str, ParamRange] = {
    "K": ParamRange(0.0, _GAIN_MAX, True, "N/m", "translational stiffness"),
    "D": ParamRange(0.0, _GAIN_MAX, True, "Ns/m", "translational damping"),
    "L": ParamRange(0.0, _GAIN_MAX, True, "Nm/rad", "rotational stiffness"),
    "B": ParamRange(0.0, _GAIN_MAX, True, "Nms/rad", "rotational damping"),
    "K_pose": ParamRange(0.0, _GAIN_MAX, True, "Nm/rad", "joint stiffness"),
    "D_pose": ParamRange(0.0, _GAIN_MAX, True, "Nms/rad", "joint damping"),
    "e_max": ParamRange(0.0, 10.0, False, "m", "spring saturation error (0: never)"),
    "cond_min": ParamRange(0.0, 1.0, True, "", "least accepted conditioning of the hierarchy"),
    "Q": ParamRange(1e-6, 1e6, False, "", "weight of the contact's forces, eq. (12)"),
    "f_min": ParamRange(0.0, 1e5, False, "N", "least normal force, eq. (13)"),
    "f_max": ParamRange(0.0, 1e5, True, "N", "largest normal force"),
    "mu": ParamRange(0.0, 10.0, True, "", "friction coefficient, eq. (14)"),
    "cop": ParamRange(
        -1.0, 1.0, False, "m", "CoP limits (min, max) in the contact frame, eq. (15)"
    ),
    "tau_max": ParamRange(
        0.0, 1e5, True, "Nm", "joint torque limits, eq. (16) (the URDF's effort limits)"
    ),
    "relax_w": ParamRange(
        0.0, 1e12, True, "", "soft-constraint weights, per hierarchy, per task (Sec. II-E)"
    ),
    "relax_linear": ParamRange(0.0, 1e3, False, "", "exact-penalty factor of the soft constraints"),
    "watchdog_steps": ParamRange(
        0.0, 1e9, False, "steps", "held steps in a row before the watchdog's safe output (0: off)"
    ),
}


@dataclass(frozen=True)
class ParamField:
    """One params field: its name, size, kind (:data:`PARAM_RANGES`), the TOML key it comes from
    (empty: not from the TOML) and what it is."""

    name: str
    size: int
    kind: str
    toml: str
    doc: str

    @property
    def range(self) -> ParamRange:
        return PARAM_RANGES[self.kind]


def params_fields(st: Structure, n: int) -> tuple[ParamField, ...]:
    """The run-time parameters of one controller, in their order (defaults from the model TOML).

    Per task in declaration order, its gains (``<task>_K`` etc., 3 per frame in the frames'
    order; the posture's per joint) and ``<task>_e_max`` for a translational spring; ``cond_min``,
    the smallest accepted conditioning of ``J_aug M⁻¹ J_augᵀ`` (the estimate of its reciprocal
    condition number in the 1-norm, Eigen's ``LLT::rcond``; for HRO also of ``J_h J_hᵀ`` of
    eq. 21) before the hierarchy is declared singular; per contact ``<contact>_Q`` (its weight
    per force variable, eq. 12), ``_f_min``, ``_f_max`` [N], ``_mu`` and for a sole ``_cop_x``,
    ``_cop_y`` [m] (eqs. 13-15); ``tau_max`` (n) [Nm]; ``relax_w`` (hierarchies × tasks, by
    hierarchy) the soft-constraint weight of each task in each hierarchy; ``relax_linear`` an
    optional exact-penalty term (0 by default); ``watchdog_steps`` the steps in a row that may
    hold the last torque (``bad_input``, ``qp_fallback``) before the watchdog gives the safe
    output (status ``watchdog``); 0 (the default): no watchdog.
    """
    out: list[ParamField] = []
    for t in st.tasks:
        for g in t.kind.gains:
            if t.type == "posture":
                kind, size = f"{g}_pose", n
            else:
                kind, size = g, 3 * max(1, t.n_frames)
            out.append(
                ParamField(
                    f"{t.name}_{g}", size, kind, f"tasks.{t.name}.{g}", PARAM_RANGES[kind].doc
                )
            )
        if t.kind.saturates:
            out.append(
                ParamField(
                    f"{t.name}_e_max",
                    1,
                    "e_max",
                    f"tasks.{t.name}.e_max",
                    PARAM_RANGES["e_max"].doc,
                )
            )
    out.append(ParamField("cond_min", 1, "cond_min", "", PARAM_RANGES["cond_min"].doc))
    for c in st.contacts:
        key = f"contacts.{c.name}"
        out += [
            ParamField(f"{c.name}_Q", c.dim, "Q", f"{key}.Q", PARAM_RANGES["Q"].doc),
            ParamField(f"{c.name}_f_min", 1, "f_min", f"{key}.f_min", PARAM_RANGES["f_min"].doc),
            ParamField(f"{c.name}_f_max", 1, "f_max", f"{key}.f_max", PARAM_RANGES["f_max"].doc),
            ParamField(f"{c.name}_mu", 1, "mu", f"{key}.mu", PARAM_RANGES["mu"].doc),
        ]
        if c.type == "surface6d":
            out += [
                ParamField(
                    f"{c.name}_cop_x", 2, "cop", f"{key}.cop_x", "CoP limits along x, eq. (15)"
                ),
                ParamField(
                    f"{c.name}_cop_y", 2, "cop", f"{key}.cop_y", "CoP limits along y, eq. (15)"
                ),
            ]
    out += [
        ParamField("tau_max", n, "tau_max", "", PARAM_RANGES["tau_max"].doc),
        ParamField(
            "relax_w",
            len(st.hierarchies) * st.n_tasks,
            "relax_w",
            "hierarchies.*.relax_weights",
            PARAM_RANGES["relax_w"].doc,
        ),
        ParamField("relax_linear", 1, "relax_linear", "", PARAM_RANGES["relax_linear"].doc),
        ParamField("watchdog_steps", 1, "watchdog_steps", "", PARAM_RANGES["watchdog_steps"].doc),
    ]
    return tuple(out)


def params_layout(st: Structure, n: int) -> Layout:
    """The params buffer (:func:`params_fields`)."""
    return Layout("params", tuple((f.name, f.size) for f in params_fields(st, n)))


@dataclass(frozen=True)
class Relation:
    """A cross-check of a whole params vector, after the ranges: its refusal name and what it
    requires. The C library implements each by name (``csrc/hb_step.cpp``), the Python
    controller and the TOML schema with :func:`relation_problem`."""

    name: str
    message: str


#: The relations between params fields, in the order they are checked.
PARAM_RELATIONS: tuple[Relation, ...] = (
    Relation(
        "cop_interval", "a contact's CoP interval cop_x or cop_y is not (min, max) with min < max"
    ),
    Relation("f_bounds", "a contact's f_min is not below its f_max"),
    Relation(
        "f_min_weight",
        "the contacts' f_min add up to more than the weight m g: no standing robot can meet them",
    ),
    Relation(
        "relax_weights",
        "a hierarchy's soft-constraint weights do not increase strictly along its relax_order, "
        "or one is not above every contact's Q entry (giving up a task must cost more than "
        "moving the contact forces)",
    ),
)

#: Why a params vector was refused (``hb_set_params``, ``hb_check_params``), by code; 0 = accepted.
#: The checks run in this order, the ranges field by field in the layout's order, then
#: :data:`PARAM_RELATIONS`.
PARAMS_REFUSALS: tuple[tuple[str, str], ...] = (
    ("none", ""),
    (
        "null_pointer",
        "a null pointer for the context or the parameters, or a context of another model (C API)",
    ),
    ("nonfinite", "a parameter is NaN or infinite"),
    ("range", "a parameter is outside its range"),
    *((r.name, r.message) for r in PARAM_RELATIONS),
)


def relation_problem(
    st: Structure, p: dict[str, list[float]], mass: float
) -> tuple[str, str, str] | None:
    """The first :data:`PARAM_RELATIONS` entry the params ``p`` (field → values) break, as
    ``(relation name, the params field the library reports, what is wrong)``, or None: the Python
    twin of the library's check (the same order, rules and field). The field: a sole's
    ``<c>_cop_x`` / ``_cop_y``; a contact's ``<c>_f_min`` (``f_bounds``); the first contact's
    ``<c>_f_min`` (``f_min_weight``); ``relax_w`` (``relax_weights``)."""
    for c in st.contacts:
        if c.type == "surface6d":
            for ax in ("cop_x", "cop_y"):
                lo, hi = p[f"{c.name}_{ax}"]
                if not lo < hi:
                    return "cop_interval", f"{c.name}_{ax}", f"{c.name}'s {ax} = [{lo:g}, {hi:g}]"
    for c in st.contacts:
        lo, hi = p[f"{c.name}_f_min"][0], p[f"{c.name}_f_max"][0]
        if not lo < hi:
            return "f_bounds", f"{c.name}_f_min", f"{c.name}'s f_min = {lo:g} N, f_max = {hi:g} N"
    total = sum(p[f"{c.name}_f_min"][0] for c in st.contacts)
    weight = mass * CONSTANTS["gravity"]
    if not total <= weight:
        return (
            "f_min_weight",
            f"{st.contacts[0].name}_f_min",
            f"the f_min add up to {total:g} N, the weight is {weight:.6g} N",
        )
    q_max = max(max(p[f"{c.name}_Q"]) for c in st.contacts)
    w = p["relax_w"]
    for h in st.hierarchies:
        row = [w[h.index * st.n_tasks + st.task_index(t)] for t in h.relax_order]
        if any(not a < b for a, b in zip(row[:-1], row[1:])) or any(not x > q_max for x in row):
            shown = ", ".join(f"{t} {x:g}" for t, x in zip(h.relax_order, row))
            return (
                "relax_weights",
                "relax_w",
                f"{h.name}'s weights along its relax_order: {shown} (the largest Q is {q_max:g})",
            )
    return None


def core_layout(st: Structure, nv: int) -> Layout:
    """Outputs of one controller-core call (column-major matrices).

    ``Xi_bal = J_balᵀ`` (nv × contact forces); ``W`` (nv × tasks) the projected task wrenches
    ``N_i J_iᵀ F_i`` of eq. (10), a column per task; ``u_null`` (n) the HRO posture term
    ``(N_null J_poseᵀ τ_pose)_θ`` of eq. (21), zero for the hierarchical variants; ``F_bal_d``
    the desired distribution made consistent with eq. (11) at full task wrenches (s = 1): the
    Q⁻¹-weighted projection of the reference ``F_bal^d`` onto the affine set of eq. (11), so that
    the soft constraints are not relaxed at all while no inequality is active. ``p_frames`` /
    ``R_frames`` the operational frames; ``xdot_t``, ``F_t``, ``e_t`` the stacked task twists,
    wrenches (eq. 7) and errors of the non-posture tasks; ``V`` and ``sat`` per task: the
    potential and 1 where a translational spring saturated (a reference beyond ``e_max``:
    unreachable or far); ``cond`` (2): the conditioning of the hierarchy and 1 if accepted.
    """
    n = nv - 6
    nt, nfr, ntr = st.n_tasks, len(st.frames), st.n_task_rows
    return Layout(
        "core",
        (
            ("Xi_bal", nv * st.n_force),
            ("W", nv * nt),
            ("g", nv),
            ("u_null", n),
            ("F_bal_d", st.n_force),
            ("p_frames", 3 * nfr),
            ("R_frames", 9 * nfr),
            ("x_com", 3),
            ("xdot_t", ntr),
            ("F_t", ntr),
            ("tau_pose", n),
            ("e_t", ntr),
            ("V", nt),
            ("sat", nt),
            ("cond", 2),
        ),
    )


#: Stages of the step timed in ``t_us``: the model terms, the task wrenches, the hierarchy
#: (factorisation and projections), the QP (every solve of the ladder), and the whole step.
TIMING_STAGES: tuple[str, ...] = ("terms", "tasks", "hierarchy", "qp", "total")


def step_layout(st: Structure, nv: int) -> Layout:
    """Outputs of one step (:data:`STATUSES` for ``status``; the other codes are indices into
    :data:`BAD_INPUT`, :data:`CORE_CODES` and :data:`QP_STATUSES`).

    ``tau`` (n) [Nm] the joint torques, always finite; ``F_bal`` the contact forces (world axes
    at the contacts); ``s`` the task-wrench scales, per task; ``qp_iterations`` of the main
    solve; ``released`` 1 if the released-limits answer was taken; ``saturated`` 1 if the torque
    was clipped to the limits; ``recovery_miss`` [N, Nm] how far the recovery QP missed
    eq. (11); ``u`` (nv) ``g − Ξ F`` of the certified answer (its base rows are the residual of
    eq. 11, its joint rows the torque of eq. 17 before the HRO term); ``rc`` the contact rows
    ``C̃ w̃`` of the answer, per contact in the order of its type's rows; ``t_us`` [µs] per
    stage (:data:`TIMING_STAGES`); ``core`` the controller-core block of this step.
    """
    n = nv - 6
    return Layout(
        "step",
        (
            ("tau", n),
            ("F_bal", st.n_force),
            ("s", st.n_tasks),
            ("status", 1),
            ("bad_input", 1),
            ("core_status", 1),
            ("qp_status", 1),
            ("qp_iterations", 1),
            ("released", 1),
            ("saturated", 1),
            ("recovery_miss", 1),
            ("u", nv),
            ("rc", st.n_contact_rows),
            ("t_us", len(TIMING_STAGES)),
            ("core", core_layout(st, nv).size),
        ),
    )


#: What every buffer means, for the generated header (above the layout macros).
BUFFER_CONVENTIONS: tuple[str, ...] = (
    "Buffers: flat arrays of double; a field is at <BUFFER>_<FIELD> (offset) with the size given;",
    "matrices are dense and column-major. q (NQ) = (p_base [m], quat_base (x, y, z, w), theta",
    "[rad]), Pinocchio's free flyer, the base pose in the world frame; v (NV) = (v_base [m/s],",
    "omega_base [rad/s], theta_dot [rad/s]) with the base twist in the BASE frame; joints in the",
    "order of JOINT_NAMES. Contacts, tasks and frames in the order of CONTACT_NAMES, TASK_NAMES",
    "and FRAME_NAMES; world axes, z up, gravity -z. Task quantities are LOCAL_WORLD_ALIGNED (at",
    "the frame, world axes), frame by frame, linear then angular; a wrench is (force [N], moment",
    "[Nm]), a twist (linear [m/s], angular [rad/s]). Quaternions are (x, y, z, w).",
)

_REF_KIND_DOCS = {
    "pos": "desired positions [m], world (3 per frame; com_frame: the CoM)",
    "quat": "desired orientations, world (x, y, z, w) per frame",
    "twist": "desired twists, LOCAL_WORLD_ALIGNED (lin, ang) per frame",
    "vel": "desired velocities [m/s], world, per frame",
    "omega": "desired angular velocities [rad/s], world axes, per frame",
    "ff": "feed-forward wrench added to eq. (7), per frame",
    "theta_d": "desired joint angles of the posture [rad]",
}

#: Meaning, frame and unit of the fixed fields of the core and step buffers.
FIELD_DOCS: dict[str, dict[str, str]] = {
    "core": {
        "Xi_bal": "Xi_bal = J_bal^T (NV x contact forces), column-major",
        "W": "projected task wrenches N_i J_i^T F_i (NV x tasks), a column per task",
        "g": "gravity torques g(q) (NV) [N, Nm]",
        "u_null": "HRO posture term of eq. (21) (NJ) [Nm]; zero for the hierarchical variants",
        "F_bal_d": "F_bal^d made consistent with eq. (11) at s = 1, per contact",
        "p_frames": "frame positions (3 x frames) [m], world, in the order of FRAME_NAMES",
        "R_frames": "frame rotations (one 3 x 3 block per frame, same order), world",
        "x_com": "CoM position [m], world",
        "xdot_t": "task twists, LOCAL_WORLD_ALIGNED, the non-posture tasks stacked",
        "F_t": "task wrenches of eq. (7), the non-posture tasks stacked",
        "tau_pose": "posture torque of eq. (7) (NJ) [Nm]",
        "e_t": "task errors (pos [m], rot [rad] per frame), the non-posture tasks stacked",
        "V": "potentials of the task springs [J], per task",
        "sat": "1 where a task's translational spring saturated (reference beyond e_max)",
        "cond": "conditioning of J_aug M^-1 J_aug^T; 1 if accepted (else singular)",
    },
    "step": {
        "tau": "joint torques (NJ) [Nm], always finite",
        "F_bal": "contact forces, world axes at the contacts, per contact",
        "s": "task-wrench scales in [0, 1], per task",
        "status": "the step's status (status_t)",
        "bad_input": "why the input was refused (bad_input_t), 0 if it was not",
        "core_status": "the core's code (core_code_t)",
        "qp_status": "the main QP's status (qp_status_t)",
        "qp_iterations": "DAQP iterations of the main solve",
        "released": "1 if the answer with the passive joints' limits released was taken",
        "saturated": "1 if the torque was clipped to tau_max",
        "recovery_miss": "how far the recovery QP missed eq. (11) [N, Nm]",
        "u": "g - Xi F of the certified answer (NV): base rows eq. (11)'s residual",
        "rc": "contact rows C w of the answer, per contact (CONTACT_ROWS)",
        "t_us": "time [us]: terms, tasks, hierarchy, QP, whole step",
        "core": "the core block of this step (CORE_* offsets within it)",
    },
}


def field_doc(st: Structure, n: int, layout: str, field: str) -> str:
    """What a field of a buffer means (a params field: its kind's range and unit)."""
    if layout == "params":
        f = next(f for f in params_fields(st, n) if f.name == field)
        return f"{f.doc} {f.range.text}"
    if layout == "ref":
        if field == "F_bal_d":
            return "desired contact forces of eq. (12), world axes, per contact"
        t = next(t for t in st.tasks if field.startswith(t.name + "_"))
        return f"{t.name}: " + _REF_KIND_DOCS[field[len(t.name) + 1 :]]
    return FIELD_DOCS[layout][field]


def layouts(st: Structure, nv: int) -> tuple[Layout, ...]:
    """Every buffer layout of a model, in emission order."""
    n = nv - 6
    return ref_layout(st, n), params_layout(st, n), core_layout(st, nv), step_layout(st, nv)


def manifest_contract() -> dict:
    """The model-independent part of the contract, in the manifest's JSON form."""
    return {
        "statuses": [{"name": s, "doc": d} for s, d in STATUSES],
        "bad_input": [{"name": s, "message": m.format(**CONSTANTS)} for s, m in BAD_INPUT],
        "core_codes": [{"name": s, "message": m} for s, m in CORE_CODES],
        "qp_statuses": list(QP_STATUSES),
        "constants": dict(CONSTANTS),
        "daqp_settings": dict(DAQP_SETTINGS),
        "param_ranges": {
            k: {"lo": r.lo, "hi": r.hi, "lo_open": r.lo_open, "unit": r.unit, "doc": r.doc}
            for k, r in PARAM_RANGES.items()
        },
        "params_refusals": [{"name": s, "message": m} for s, m in PARAMS_REFUSALS],
        "timing_stages": list(TIMING_STAGES),
        "contact_types": {
            k: {"dim": c.dim, "rows": list(c.rows), "doc": c.doc} for k, c in CONTACT_TYPES.items()
        },
        "task_types": {
            k: {
                "rows_per_frame": t.rows_per_frame,
                "gains": list(t.gains),
                "refs": [list(r) for r in t.refs],
                "saturates": t.saturates,
            }
            for k, t in TASK_TYPES.items()
        },
    }


def manifest_structure(st: Structure, nv: int) -> dict:
    """The model's structure and its derived tables, in the manifest's JSON form."""
    n = nv - 6
    return st.as_dict() | {
        "frames": [list(f) for f in st.frames],
        "ref_ranges": ref_ranges(st, n),
        "params_fields": [
            {"name": f.name, "size": f.size, "kind": f.kind, "toml": f.toml, "doc": f.doc}
            for f in params_fields(st, n)
        ],
    }


def default_F_bal_d(contacts, mass: float) -> list[float]:
    """The default desired contact forces of eq. (12) for ``contacts`` (each with ``type`` and
    ``dim``, in declaration order): the weight ``m g`` shared equally by the normal forces of the
    soles (the ``surface6d`` contacts), nothing on a point contact, no moments; the C library's
    ``hb_references_at`` gives the same."""
    soles = [c for c in contacts if c.type == "surface6d"]
    out: list[float] = []
    for c in contacts:
        f = [0.0] * c.dim
        if c.type == "surface6d":
            f[2] = mass * CONSTANTS["gravity"] / len(soles)
        out += f
    return out
