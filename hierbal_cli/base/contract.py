"""The contract between the generated library and every caller, declared once.

Everything a caller of ``libhierbal_<m>`` must agree on lives here and nowhere else: the
operational frames, the task and level names, the hierarchy variants (as a table of data), the
status codes of a step and their meaning, the reasons for refusing an input, the flat buffer
layouts, the run-time parameters with their TOML sources and their ranges (the one set of ranges
the TOML schema, the Python controller and the C library check), the reasons for refusing a
parameter vector, and the numerical constants of the QP
certificate and of the degradation ladder. :mod:`hierbal_codegen.generate` emits all of it into the
generated headers (``<m>_hierbal.h`` for C users, ``hb_model.h`` for the core) and into
``manifest.json``; the Python runtime reads it back from the manifest. This module imports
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

#: Version of the manifest's format (a reader refuses any other).
MANIFEST_VERSION = 3

#: Operational frames in the order the generated ``frames`` function returns them.
FRAME_KEYS: tuple[str, ...] = ("sole_l", "sole_r", "hand_l", "hand_r", "hip")

#: The four levels of the hierarchy (Sec. II-C) by name; level 1 is always the balance.
LEVELS: tuple[str, ...] = ("balance", "interaction", "com", "posture")

#: The lower task wrenches the QP may scale (columns of ``W``, entries of ``s``), in this order.
TASKS: tuple[str, ...] = ("interaction", "com", "posture")


@dataclass(frozen=True)
class Variant:
    """A controller variant as data: its level order and whether the lower levels are projected.

    ``projected`` False is the HRO baseline of Sec. II-F: ``N_2 = N_3 = I``, ``N_4 = 0``, and the
    posture through ``N_null`` of eq. (21) after the optimisation.
    """

    name: str  # C identifier (the CLI spells it with dashes)
    index: int
    levels: tuple[str, str, str, str]
    projected: bool
    label: str  # the paper's name

    @property
    def cli_name(self) -> str:
        return self.name.replace("_", "-")


VARIANTS: tuple[Variant, ...] = (
    Variant("int_over_com", 0, ("balance", "interaction", "com", "posture"), True, "Int. over CoM"),
    Variant("com_over_int", 1, ("balance", "com", "interaction", "posture"), True, "CoM over Int."),
    Variant("hro", 2, ("balance", "interaction", "com", "posture"), False, "HRO"),
)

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
    ("ref_quat_zero", "a reference quaternion (hand_quat or hip_quat) is zero"),
    (
        "ref_quat_norm",
        "a reference quaternion (hand_quat or hip_quat) is not unit (|norm - 1| > {quat_norm_tol})",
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


def ref_layout(n: int) -> Layout:
    """References: desired hand poses/twists, CoM frame C (CoM position, hip orientation), posture.

    Hands are stacked left then right (``hand_pos`` is a (2, 3) block). Quaternions are
    ``(x, y, z, w)``; twists are ``LOCAL_WORLD_ALIGNED`` (linear, angular). ``ff_int``, ``ff_c``:
    feed-forward wrenches added to the task wrenches (tracking option, zero by default).
    ``F_bal_d``: the desired sole wrench distribution of eq. (12).
    """
    return Layout(
        "ref",
        (
            ("hand_pos", 6),
            ("hand_quat", 8),
            ("hand_twist", 12),
            ("com_pos", 3),
            ("com_vel", 3),
            ("hip_quat", 4),
            ("hip_omega", 3),
            ("theta_d", n),
            ("ff_int", 12),
            ("ff_c", 6),
            ("F_bal_d", 12),
        ),
    )


#: Range class of each reference field (the ``max_*`` constants above).
REF_RANGES: dict[str, str] = {
    "hand_pos": "max_position",
    "hand_quat": "quat",
    "hand_twist": "max_velocity",
    "com_pos": "max_position",
    "com_vel": "max_velocity",
    "hip_quat": "quat",
    "hip_omega": "max_velocity",
    "theta_d": "max_angle",
    "ff_int": "max_wrench",
    "ff_c": "max_wrench",
    "F_bal_d": "max_wrench",
}


def params_layout(n: int) -> Layout:
    """Run-time parameters of one controller (defaults from the model TOML).

    Diagonal gains of eq. (7) and Table II: hands (left 3, right 3) ``K_h`` [N/m], ``D_h``
    [Ns/m], ``L_h`` [Nm/rad], ``B_h`` [Nms/rad]; CoM frame ``K_c``, ``D_c``, ``L_c``, ``B_c``;
    posture ``K_pose``, ``D_pose`` (n each); ``e_max`` (hands, CoM) [m] where the translational
    springs saturate (0: never); ``cond_min`` the smallest accepted conditioning of
    ``J_aug M⁻¹ J_augᵀ`` (the estimate of its reciprocal condition number in the 1-norm from its
    Cholesky factor, Eigen's ``LLT::rcond``; for HRO also of ``J_h J_hᵀ`` of eq. (21)) before the
    hierarchy is declared singular. Wrench distribution, eqs. (12)–(16):
    ``Q_sole`` (6) the per-sole weight of (f, m); ``f_min`` [N], ``mu``, ``px``, ``py`` [m] the
    contact model of each sole; ``tau_max`` (n) [Nm]; ``relax_w`` (3) the soft-constraint weight
    of each task of :data:`TASKS` (the lowest is given up first); ``relax_linear`` an optional
    exact-penalty term (0 by default, see :class:`hierbal_cli.qp.QPParams`).
    """
    return Layout(
        "params",
        (
            ("K_h", 6),
            ("D_h", 6),
            ("L_h", 6),
            ("B_h", 6),
            ("K_c", 3),
            ("D_c", 3),
            ("L_c", 3),
            ("B_c", 3),
            ("K_pose", n),
            ("D_pose", n),
            ("e_max", 2),
            ("cond_min", 1),
            ("Q_sole", 6),
            ("f_min", 1),
            ("mu", 1),
            ("px", 2),
            ("py", 2),
            ("tau_max", n),
            ("relax_w", 3),
            ("relax_linear", 1),
        ),
    )


#: Soles carrying the robot (level 1): standing still they share the weight m g, so the least
#: normal force f_min of eq. (13) can be at most m g / N_SOLES.
N_SOLES = 2


def f_min_max(mass: float) -> float:
    """The largest ``f_min`` [N] of eq. (13) a standing robot of ``mass`` [kg] can meet: its weight
    shared by the soles, ``m g / N_SOLES``."""
    return mass * CONSTANTS["gravity"] / N_SOLES


@dataclass(frozen=True)
class ParamRange:
    """The range of every entry of one params field: ``lo < x <= hi`` if ``lo_open``, else
    ``lo <= x <= hi`` (always finite). ``toml``: the model-TOML keys the field comes from (none:
    not from the TOML); ``doc``: what it is."""

    lo: float
    hi: float
    lo_open: bool
    unit: str
    toml: tuple[str, ...]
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


def _gain(unit: str, key: str, doc: str) -> ParamRange:
    return ParamRange(0.0, _GAIN_MAX, True, unit, (key,), doc)


#: The range of each params field (:func:`params_layout`), in its order. Cross-checks of a whole
#: vector, after the ranges (:data:`PARAMS_REFUSALS`): CoP min < max (eq. 15), f_min at most
#: :func:`f_min_max` (eq. 13), the soft-constraint weights distinct (their order is the order the
#: tasks are given up) and each above every Q_sole entry (giving up a task must cost more than
#: moving the sole wrenches). ``tau_max`` stays below ``released_tau``, the limit a released joint
#: gets; ``Q_sole`` at most 1e12 apart keeps eq. (12)'s projection of F_bal^d well posed.
PARAM_RANGES: dict[str, ParamRange] = {
    "K_h": _gain("N/m", "gains.hands.K", "hand translational stiffness"),
    "D_h": _gain("Ns/m", "gains.hands.D", "hand translational damping"),
    "L_h": _gain("Nm/rad", "gains.hands.L", "hand rotational stiffness"),
    "B_h": _gain("Nms/rad", "gains.hands.B", "hand rotational damping"),
    "K_c": _gain("N/m", "gains.com.K", "CoM translational stiffness"),
    "D_c": _gain("Ns/m", "gains.com.D", "CoM translational damping"),
    "L_c": _gain("Nm/rad", "gains.com.L", "hip rotational stiffness"),
    "B_c": _gain("Nms/rad", "gains.com.B", "hip rotational damping"),
    "K_pose": _gain("Nm/rad", "gains.posture.K", "joint stiffness"),
    "D_pose": _gain("Nms/rad", "gains.posture.D", "joint damping"),
    "e_max": ParamRange(
        0.0,
        10.0,
        False,
        "m",
        ("gains.hands.e_max", "gains.com.e_max"),
        "spring saturation error (hands, CoM; 0: never)",
    ),
    "cond_min": ParamRange(0.0, 1.0, True, "", (), "least accepted conditioning of the hierarchy"),
    "Q_sole": ParamRange(1e-6, 1e6, False, "", ("contact.Q",), "sole weight of (f, m), eq. (12)"),
    "f_min": ParamRange(
        0.0, 1e5, False, "N", ("contact.f_min",), "least normal force per sole, eq. (13)"
    ),
    "mu": ParamRange(0.0, 10.0, True, "", ("contact.mu",), "friction coefficient, eq. (14)"),
    "px": ParamRange(
        -1.0,
        1.0,
        False,
        "m",
        ("contact.px",),
        "CoP limits (min, max) along the sole x axis, eq. (15)",
    ),
    "py": ParamRange(
        -1.0,
        1.0,
        False,
        "m",
        ("contact.py",),
        "CoP limits (min, max) along the sole y axis, eq. (15)",
    ),
    "tau_max": ParamRange(
        0.0, 1e5, True, "Nm", (), "joint torque limits, eq. (16) (the URDF's effort limits)"
    ),
    "relax_w": ParamRange(
        0.0,
        1e12,
        True,
        "",
        ("qp.relax_weights",),
        "soft-constraint weights of interaction, com, posture (Sec. II-E)",
    ),
    "relax_linear": ParamRange(
        0.0, 1e3, False, "", (), "exact-penalty factor of the soft constraints"
    ),
}

#: Why a params vector was refused (``hb_set_params``, ``hb_check_params``), by code; 0 = accepted.
#: The checks run in this order, the ranges field by field in the layout's order.
PARAMS_REFUSALS: tuple[tuple[str, str], ...] = (
    ("none", ""),
    (
        "null_pointer",
        "a null pointer for the context or the parameters, or a context of another model (C API)",
    ),
    ("nonfinite", "a parameter is NaN or infinite"),
    ("range", "a parameter is outside its range"),
    ("cop_interval", "a CoP interval px or py is not (min, max) with min < max"),
    ("f_min_weight", "f_min is above the weight per sole m g / 2: no standing robot can meet it"),
    (
        "relax_weights",
        "the soft-constraint weights are not distinct or not each above every Q_sole entry",
    ),
)


def core_layout(nv: int) -> Layout:
    """Outputs of one controller-core call (column-major matrices).

    ``Xi_bal = J_balᵀ`` (nv×12); ``W`` (nv×3) the projected lower task wrenches
    ``N_k J_kᵀ F_k`` in the order of :data:`TASKS`; ``u_null`` (n) the HRO posture term
    ``(N_null J_poseᵀ τ_pose)_θ`` of eq. (21), zero for the hierarchical variants; ``F_bal_d``
    (12) the desired distribution made consistent with eq. (11) at full task wrenches (s = 1):
    the Q⁻¹-weighted projection of the reference ``F_bal^d`` onto the affine set of eq. (11).
    With it the soft constraints are not relaxed at all while no inequality is active.
    ``cond`` (2): the conditioning of the hierarchy and 1 if it was accepted.
    """
    n = nv - 6
    return Layout(
        "core",
        (
            ("Xi_bal", nv * 12),
            ("W", nv * 3),
            ("g", nv),
            ("u_null", n),
            ("F_bal_d", 12),
            ("p_frames", 15),
            ("R_frames", 45),
            ("x_com", 3),
            ("xdot_int", 12),
            ("xdot_c", 6),
            ("F_int", 12),
            ("F_c", 6),
            ("tau_pose", n),
            ("e_int", 12),
            ("e_c", 6),
            ("V", 3),
            ("cond", 2),
        ),
    )


#: Rows per sole of the wrench-distribution QP with the friction pyramid, in this order:
#: f_min (13); CoP x max, x min, y max, y min (15); pyramid +x, −x, +y, −y (14).
SOLE_ROWS_PYRAMID = 9


def step_layout(nv: int) -> Layout:
    """Outputs of one step (:data:`STATUSES` for ``status``; the other codes are indices into
    :data:`BAD_INPUT`, :data:`CORE_CODES` and :data:`QP_STATUSES`).

    ``tau`` (n) [Nm] the joint torques, always finite; ``F_bal`` (12) the sole wrenches (world
    axes at the soles); ``s`` (3) the task-wrench scales; ``qp_iterations`` of the main solve;
    ``released`` 1 if the released-limits answer was taken; ``saturated`` 1 if the torque was
    clipped to the limits; ``recovery_miss`` [N, Nm] how far the recovery QP missed eq. (11);
    ``u`` (nv) ``g − Ξ F`` of the certified answer (its base rows are the residual of eq. 11, its
    joint rows the torque of eq. 17 before the HRO term); ``rc`` (2 × 9) the sole rows ``C̃ w̃``
    of the answer (see :data:`SOLE_ROWS_PYRAMID`); ``t_us`` (core, QP, total) [µs]; ``core``
    the controller-core block of this step (:func:`core_layout`).
    """
    n = nv - 6
    return Layout(
        "step",
        (
            ("tau", n),
            ("F_bal", 12),
            ("s", 3),
            ("status", 1),
            ("bad_input", 1),
            ("core_status", 1),
            ("qp_status", 1),
            ("qp_iterations", 1),
            ("released", 1),
            ("saturated", 1),
            ("recovery_miss", 1),
            ("u", nv),
            ("rc", 2 * SOLE_ROWS_PYRAMID),
            ("t_us", 3),
            ("core", core_layout(nv).size),
        ),
    )


def layouts(nv: int) -> tuple[Layout, ...]:
    """Every buffer layout of a model with ``nv`` velocities, in emission order."""
    n = nv - 6
    return ref_layout(n), params_layout(n), core_layout(nv), step_layout(nv)


def manifest_contract() -> dict:
    """The model-independent part of the contract, in the manifest's JSON form."""
    return {
        "frames": list(FRAME_KEYS),
        "levels": list(LEVELS),
        "tasks": list(TASKS),
        "variants": [
            {
                "name": v.name,
                "index": v.index,
                "levels": list(v.levels),
                "projected": v.projected,
                "label": v.label,
            }
            for v in VARIANTS
        ],
        "statuses": [{"name": s, "doc": d} for s, d in STATUSES],
        "bad_input": [{"name": s, "message": m.format(**CONSTANTS)} for s, m in BAD_INPUT],
        "core_codes": [{"name": s, "message": m} for s, m in CORE_CODES],
        "qp_statuses": list(QP_STATUSES),
        "constants": dict(CONSTANTS),
        "daqp_settings": dict(DAQP_SETTINGS),
        "ref_ranges": dict(REF_RANGES),
        "param_ranges": [
            {
                "field": f,
                "lo": r.lo,
                "hi": r.hi,
                "lo_open": r.lo_open,
                "unit": r.unit,
                "toml": list(r.toml),
                "doc": r.doc,
            }
            for f, r in PARAM_RANGES.items()
        ],
        "params_refusals": [{"name": s, "message": m} for s, m in PARAMS_REFUSALS],
        "n_soles": N_SOLES,
        "sole_rows": SOLE_ROWS_PYRAMID,
    }
