"""The QP for other structures than Talos's two soles: one sole, a hand on a table (point3d), four
contacts and five tasks, a binding f_max, and the refusal of bad parameters.

The problems are a floating body whose base rows are exact statics (``qp_cases.Body``), so every
answer is checked against an independent evaluation from the raw inputs: eq. (11) as the sums of
forces and moments, the contact rows in each contact's own frame (a point contact's frame rebuilt
from its normal with ``surface_frame``). Tolerances: the certificate's, CERT_REL_TOL of each row's
natural scale (m g for forces and base moments, m g · 0.1 m for CoP rows); where two backends are
compared, 1e-5 m g and 1e-5 in s (Clarabel's gap bound, see test_qp.py).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from qp_cases import TASKS, Body, hierarchies, point, sole, talos_structure

from hierbal_cli.base.structure import Hierarchy, Structure, Task, surface_frame
from hierbal_cli.errors import QPError
from hierbal_cli.qp import (
    CERT_REL_TOL,
    QPContact,
    QPParams,
    RecoveryQP,
    WrenchDistributionQP,
    WrenchProblem,
    default_F_bal_d,
)

CONFIGS = [("clarabel", "cone"), ("clarabel", "pyramid"), ("daqp", "pyramid")]
SOLES = (sole("sole_l", "left_sole_link"), sole("sole_r", "right_sole_link"))
SOLE_AT = [(0.0, 0.1, 0.0), (0.0, -0.1, 0.0)]


def contact_frame_forces(F, prob: WrenchProblem, params: QPParams, normals):
    """Each contact's force (and moment) in its own frame, from the raw inputs: a sole's frame is
    its ``R_c``; a point contact's is rebuilt from its normal (``normals``; default: up)."""
    out = []
    for k, (c, sl) in enumerate(zip(params.contacts, params.force_slices())):
        R = (
            prob.R_c[k]
            if c.type == "surface6d"
            else np.array(surface_frame(normals.get(c.name, (0.0, 0.0, 1.0))))
        )
        w = F[sl]
        out.append(np.concatenate([R.T @ w[:3], R.T @ w[3:]]) if c.dim == 6 else R.T @ w)
    return out


def check(res, prob, params, friction, normals=None, label=""):
    """Every constraint of eqs. (11)-(16) and f_max, from the raw inputs."""
    mg, tol = params.weight, CERT_REL_TOL
    assert res.ok, f"{label}: {res.status} {res.message}"
    F, s, tau = res.F_bal, res.s, res.tau
    u = prob.g - prob.Xi_bal @ F - prob.W @ s
    assert np.abs(u[:6]).max() <= tol * mg, f"{label}: eq. (11) residual {np.abs(u[:6]).max():.3g}"
    np.testing.assert_allclose(tau, u[6:], rtol=0, atol=1e-9 * mg, err_msg=f"{label}: eq. (17)")
    assert np.all(np.abs(tau) <= params.tau_max * (1 + tol)), f"{label}: torque limit (16)"
    assert np.all(s >= 0) and np.all(s <= 1), f"{label}: s = {s}"
    for c, w in zip(params.contacts, contact_frame_forces(F, prob, params, normals or {})):
        side = f"{label}, {c.name}"
        fz = w[2]
        assert c.f_min - tol * mg <= fz <= c.f_max + tol * mg, (
            f"{side}: f_z {fz:.3f} N outside [f_min, f_max]"
        )
        ft = np.hypot(w[0], w[1]) if friction == "cone" else max(abs(w[0]), abs(w[1]))
        assert ft <= c.mu * fz + tol * mg, (
            f"{side}: friction ({friction}) {ft:.3f} > mu f_z {c.mu * fz:.3f}"
        )
        if c.type == "surface6d":
            ct = tol * mg * 0.1
            assert c.cop_x[0] * fz - ct <= -w[4] <= c.cop_x[1] * fz + ct, f"{side}: CoP x (15)"
            assert c.cop_y[0] * fz - ct <= w[3] <= c.cop_y[1] * fz + ct, f"{side}: CoP y (15)"
    return F, s


# --------------------------------------------------------------------------- one sole


def one_sole_body():
    st = Structure((SOLES[0],), TASKS, hierarchies())
    return Body(st, [(0.0, 0.0, 0.0)])


@pytest.mark.parametrize(("backend", "friction"), CONFIGS)
def test_one_sole_carries_the_weight_at_the_cop_under_the_com(backend, friction):
    """W = 0 and one sole: eq. (11) alone fixes the wrench, f = m g e_z with the CoP under the CoM."""
    body = one_sole_body()
    params = body.params()
    prob = body.problem(com=(0.03, -0.02, 0.9))
    res = WrenchDistributionQP(params, backend, friction).solve(prob)
    F, s = check(res, prob, params, friction, label=f"{backend}/{friction}")
    mg = params.weight
    np.testing.assert_allclose(F[:3], [0.0, 0.0, mg], rtol=0, atol=1e-6 * mg)
    np.testing.assert_allclose([-F[4] / F[2], F[3] / F[2]], [0.03, -0.02], rtol=0, atol=1e-8)
    np.testing.assert_array_equal(s, 1.0)  # every column of W is zero
    np.testing.assert_array_equal(default_F_bal_d(params), [0, 0, mg, 0, 0, 0])


@pytest.mark.parametrize("backend", ["clarabel", "daqp"])
def test_one_sole_with_the_com_outside_it_is_infeasible(backend):
    body = one_sole_body()
    prob = body.problem(com=(0.2, 0.0, 0.9))  # CoP would be 0.2 m, the sole reaches 0.10 m
    res = WrenchDistributionQP(body.params(), backend).solve(prob)
    assert not res.ok and res.status == "infeasible", (res.status, res.message)
    assert res.F_bal.shape == (6,) and res.s.shape == (3,)
    rec = RecoveryQP(body.params(), backend=backend).solve(prob)
    assert rec.ok and rec.miss > 1.0, rec.message  # it misses eq. (11) to stay in the sole


# --------------------------------------------------------------------------- a hand on a table


def hand_on_table(normal, **hand):
    st = Structure(
        (*SOLES, point("hand_r", "gripper_right_base_link", normal=normal, **hand)),
        TASKS,
        hierarchies(),
    )
    return Body(st, [*SOLE_AT, (0.45, -0.3, 0.8)])


@pytest.mark.parametrize("normal", [(0.0, 0.0, 1.0), (-0.3, 0.2, 1.0)])
@pytest.mark.parametrize(("backend", "friction"), CONFIGS)
def test_a_hand_on_a_table_takes_the_load_the_soles_cannot(backend, friction, normal):
    """The CoM 6 cm in front of the soles' CoP limit: the hand must push on the table, inside its
    friction pyramid (or cone) about the table's normal and within [f_min, f_max]."""
    body = hand_on_table(normal)
    params = body.params()
    prob = body.problem(com=(0.16, 0.0, 0.9))
    res = WrenchDistributionQP(params, backend, friction).solve(prob)
    F, _ = check(
        res, prob, params, friction, {"hand_r": normal}, f"{backend}/{friction} n={normal}"
    )
    hand = contact_frame_forces(F, prob, params, {"hand_r": normal})[2]
    # moments about the soles' front edge (x = 0.10): the hand's normal force carries ≥ ~150 N
    assert hand[2] > 100.0, f"the hand carries {hand[2]:.1f} N"
    m = res.margins
    assert m.cop.shape == (3, 4) and np.all(np.isinf(m.cop[2])), "a point has no CoP"
    np.testing.assert_allclose(m.f_max[2], 250.0 - hand[2], atol=1e-9)
    # the default F_bal^d gives the point contact nothing
    assert np.count_nonzero(default_F_bal_d(params)[12:]) == 0


@pytest.mark.parametrize("backend", ["clarabel", "daqp"])
def test_the_hand_f_max_makes_the_table_case_infeasible(backend):
    body = hand_on_table((0.0, 0.0, 1.0), f_max=60.0)  # the hand may carry 60 N, ~150 N needed
    res = WrenchDistributionQP(body.params(), backend).solve(body.problem(com=(0.16, 0.0, 0.9)))
    assert not res.ok and res.status == "infeasible", (res.status, res.message)


# --------------------------------------------------------------------------- four contacts, five tasks

FIVE_TASKS = (
    *TASKS,
    Task("gaze", "orientation3d", ("head_2_link",), ("head",)),
    Task("reach", "position3d", ("gripper_left_base_link",), ("tip",)),
)
ORDER = ("posture", "gaze", "interaction", "reach", "com")
WEIGHTS = (1e2, 1e3, 1e4, 1e5, 1e6)


def four_contacts(seed=0):
    hs = (
        Hierarchy(
            "all",
            0,
            (("interaction", "reach"), ("com",), ("gaze",), ("posture",)),
            True,
            ORDER,
            WEIGHTS,
            "com",
        ),
        Hierarchy(
            "no-reach",
            1,
            (("interaction",), ("com",), ("gaze",), ("posture",)),
            True,
            ("posture", "gaze", "interaction", "com"),
            (1e2, 1e3, 1e4, 1e6),
            "com",
        ),
    )
    st = Structure(
        (
            *SOLES,
            point("hand_l", "gripper_left_base_link"),
            point("hand_r", "gripper_right_base_link"),
        ),
        FIVE_TASKS,
        hs,
    )
    return Body(st, [*SOLE_AT, (0.45, 0.3, 0.8), (0.45, -0.3, 0.8)], seed=seed)


def shared_columns(body, total, split):
    """Every column pulls the same way (one lateral wrench at the CoM split between them), so giving
    up any of them helps equally and only the weights decide the order."""
    col = body.task_column((0.05, 0.0, 0.9), total)
    return np.stack([a * col for a in split], axis=1)


def test_four_contacts_five_tasks_give_up_in_the_weights_order():
    body = four_contacts()
    params = body.params("all")
    # 900 N sideways: beyond the soles' and hands' friction (~0.4 · 883 N and the hands' share)
    W = shared_columns(body, (0.0, 900.0, 0.0, 0.0, 0.0, 0.0), np.full(5, 0.2))
    prob = body.problem(com=(0.05, 0.0, 0.9), W=W)
    answers = {}
    for backend, friction in CONFIGS:
        res = WrenchDistributionQP(params, backend, friction).solve(prob)
        F, s = check(res, prob, params, friction, label=f"{backend}/{friction}")
        assert F.shape == (18,) and s.shape == (5,)
        gave = [1.0 - s[params.tasks.index(t)] for t in ORDER]
        label = f"{backend}/{friction}: {dict(zip(ORDER, gave))}"
        # the lowest weights are given up entirely, the next partly, the highest least
        assert all(a >= b - 1e-6 for a, b in zip(gave[:-1], gave[1:])), label
        assert gave[0] == pytest.approx(1.0, abs=1e-6) and 0.0 < gave[-1] < 0.2 * gave[-2], label
        assert set(res.relaxed) == {t for t, g in zip(ORDER, gave) if g > 1e-6}, label
        answers[(backend, friction)] = res
    a, b = answers[("clarabel", "pyramid")], answers[("daqp", "pyramid")]
    assert np.abs(a.F_bal - b.F_bal).max() <= 1e-5 * params.weight
    assert np.abs(a.s - b.s).max() <= 1e-5


@pytest.mark.parametrize(("backend", "friction"), CONFIGS)
def test_a_task_outside_the_hierarchy_reports_s_one(backend, friction):
    """Hierarchy "no-reach" has no weight for reach: its column is zero and its s is 1."""
    body = four_contacts(seed=1)
    params = body.params("no-reach")
    rng = np.random.default_rng(4)
    W = np.stack(
        [
            body.task_column(rng.uniform(-0.5, 0.5, 3), rng.uniform(-20, 20, 6), rng)
            for _ in range(5)
        ],
        axis=1,
    )
    W[:, params.tasks.index("reach")] = 0.0
    prob = body.problem(com=(0.02, 0.01, 0.9), W=W)
    res = WrenchDistributionQP(params, backend, friction).solve(prob)
    _, s = check(res, prob, params, friction, label=f"{backend}/{friction}")
    assert s[params.tasks.index("reach")] == 1.0
    assert "reach" not in res.relaxed


# --------------------------------------------------------------------------- f_max


@pytest.mark.parametrize(("backend", "friction"), CONFIGS)
def test_a_small_f_max_on_one_sole_moves_the_load_to_the_other(backend, friction):
    """The CoM 2 cm toward the left sole: unbounded, the left sole takes 60 % of the weight (moving
    force costs less than moving the CoP); with f_max = 0.45 m g on it, it takes exactly f_max and
    the right sole the rest."""
    st = talos_structure()
    body = Body(st, SOLE_AT)
    prob = body.problem(com=(0.0, 0.02, 0.9))
    free = WrenchDistributionQP(body.params(), backend, friction).solve(prob)
    mg = body.mass * 9.81
    assert free.ok and free.F_bal[2] > 0.55 * mg, free.F_bal[[2, 8]]
    params = body.params().with_contact("sole_l", f_max=0.45 * mg)
    qp = WrenchDistributionQP(params, backend, friction)
    res = qp.solve(prob)
    F, _ = check(res, prob, params, friction, label=f"{backend}/{friction}")
    assert F[2] == pytest.approx(0.45 * mg, abs=1e-6 * mg), "f_max binds on the left sole"
    assert F[8] == pytest.approx(0.55 * mg, abs=1e-6 * mg), "the right sole takes the rest"
    assert res.margins.f_max[0] == pytest.approx(0.0, abs=1e-6 * mg)
    if backend == "clarabel":  # the relaxation's answer broke f_max: solved again with its rows
        assert qp._impl.active.f_max
        assert not WrenchDistributionQP(body.params(), backend, friction)._impl.sets


@pytest.mark.parametrize("backend", ["clarabel", "daqp"])
def test_the_recovery_qp_keeps_f_max(backend):
    st = talos_structure()
    mg = 90.0 * 9.81
    small = dataclasses.replace(st.contacts[0], f_max=0.45 * mg)
    body = Body(Structure((small, st.contacts[1]), st.tasks, st.hierarchies), SOLE_AT)
    prob = body.problem(com=(0.0, 0.02, 0.9))
    rec = RecoveryQP(body.params(), backend=backend).solve(prob)
    assert rec.ok, rec.message
    assert rec.F_bal[2] <= 0.45 * mg * (1 + 1e-6)
    assert rec.miss < 1e-6 * mg  # feasible: the recovery meets eq. (11)


# --------------------------------------------------------------------------- bad parameters


def talos_params(tau_max=None, mass=90.0, **overrides):
    tau_max = np.full(12, 100.0) if tau_max is None else tau_max
    return QPParams.from_structure(talos_structure(), "int-over-com", tau_max, mass, **overrides)


def contacts_with(**kw):
    st = talos_structure()
    return tuple(QPContact.from_contact(c, **kw) for c in st.contacts)


BAD = [
    (
        "unknown type",
        lambda: QPContact("x", "line2d", [1, 1], 0, 10, 0.4),
        "unknown contact type 'line2d'",
    ),
    ("Q size", lambda: QPContact("x", "point3d", [1, 1], 0, 10, 0.4), r"Q \(3 weights\)"),
    (
        "Q range",
        lambda: contacts_with(Q=(0, 1, 1, 1, 1, 1)),
        r"Q .* every entry in \[1e-06, 1e\+06\]",
    ),
    ("mu range", lambda: contacts_with(mu=-0.1), r"mu must be a finite number in \(0, 10\]"),
    ("f_max range", lambda: contacts_with(f_max=0.0), "f_max"),
    ("cop range", lambda: contacts_with(cop_x=(-2.0, 0.1)), "cop_x"),
    (
        "torsion on a point",
        lambda: QPContact("x", "point3d", [1, 1, 1], 0, 10, 0.4, mu_torsion=0.01),
        "mu_torsion",
    ),
    (
        "R_surface",
        lambda: QPContact("x", "point3d", [1, 1, 1], 0, 10, 0.4, R_surface=2 * np.eye(3)),
        "surface_frame",
    ),
    (
        "name",
        lambda: QPContact("Left Sole", "surface6d", [1] * 6, 0, 10, 0.4),
        "lower-case identifier",
    ),
    (
        "cop interval",
        lambda: talos_params(contacts=contacts_with(cop_x=(0.1, -0.1))),
        r"\(cop_interval\).*sole_l_cop_x",
    ),
    (
        "f bounds",
        lambda: talos_params(contacts=contacts_with(f_min=500.0, f_max=400.0)),
        r"\(f_bounds\)",
    ),
    (
        "f_min over m g",
        lambda: talos_params(contacts=contacts_with(f_min=600.0)),
        r"\(f_min_weight\)",
    ),
    (
        "weights order",
        lambda: talos_params(relax_weights={"posture": 1e6, "interaction": 1e4, "com": 1e8}),
        r"\(relax_weights\)",
    ),
    (
        "weights below Q",
        lambda: talos_params(relax_weights={"posture": 0.5, "interaction": 1e4, "com": 1e8}),
        r"\(relax_weights\)",
    ),
    (
        "unknown task",
        lambda: talos_params(relax_weights={"posture": 1e4, "hands": 1e6}),
        "unknown: hands",
    ),
    ("weight range", lambda: talos_params(relax_weights={"posture": -1.0}), "relax_weights"),
    ("no contacts", lambda: talos_params(contacts=()), "at least one contact"),
    ("repeated contacts", lambda: talos_params(contacts=contacts_with()[:1] * 2), "repeated names"),
    ("repeated tasks", lambda: talos_params(tasks=("com", "com")), "repeated"),
    ("tau_max", lambda: talos_params(tau_max=np.zeros(12)), "tau_max"),
    ("mass", lambda: talos_params(mass=-1.0), "mass"),
    ("relax_linear", lambda: talos_params(relax_linear=-1.0), "relax_linear"),
    (
        "hierarchy",
        lambda: QPParams.from_structure(talos_structure(), "stand", np.ones(12), 90.0),
        "unknown hierarchy 'stand': use one of int-over-com, com-over-int, hro",
    ),
    (
        "robot without structure",
        lambda: QPParams.from_robot(object()),
        "robot must be a RobotModel",
    ),
]


@pytest.mark.parametrize(("case", "make", "match"), BAD, ids=[b[0] for b in BAD])
def test_bad_parameters_are_refused_with_one_clear_error(case, make, match):
    with pytest.raises(QPError, match=match) as info:
        make()
    assert "\n" not in str(info.value), case


def test_bad_problem_shapes_name_the_contacts_and_tasks():
    body = hand_on_table((0.0, 0.0, 1.0))
    prob = body.problem()
    prob.R_c = prob.R_c[:2]
    with pytest.raises(
        QPError, match=r"R_c has shape \(2, 3, 3\), expected \(3, 3, 3\) .*sole_l/sole_r/hand_r"
    ):
        WrenchDistributionQP(body.params(), "daqp").solve(prob)


def test_from_structure_takes_the_hierarchy_weights_in_relax_order():
    p = talos_params()
    assert list(p.relax_weights) == ["posture", "interaction", "com"]
    assert p.tasks == ("interaction", "com", "posture")
    np.testing.assert_array_equal(p.task_weights, [1e6, 1e8, 1e4])
    assert p.n_force == 12 and p.n_tasks == 3


def test_params_values_are_the_contract_fields():
    """The per-contact values carry the contract's params field names (``params_fields``)."""
    from hierbal_cli.base.contract import params_fields

    st = Structure((*SOLES, point("hand_r", "gripper_right_base_link")), TASKS, hierarchies())
    p = QPParams.from_structure(st, "hro", np.full(12, 100.0), 90.0)
    values = p.params_values()
    fields = {f.name: f.size for f in params_fields(st, 12)}
    for name, v in values.items():
        assert fields[name] == len(v), name
    assert values["hand_r_f_max"] == [250.0] and "hand_r_cop_x" not in values


@pytest.mark.parametrize(("backend", "friction"), CONFIGS)
def test_new_weights_give_the_answer_of_a_qp_built_with_them(backend, friction):
    """set_relax_weights restages the cost (the scaling of δ and everything derived from it,
    Clarabel's passive-row box included): the next answer is the one of a QP built with them."""
    body = four_contacts(seed=2)
    params = body.params("all")
    W = shared_columns(body, (0.0, 900.0, 0.0, 0.0, 0.0, 0.0), np.full(5, 0.2))
    W[6:] = 0.5 * np.random.default_rng(8).normal(size=(body.n, 5))
    prob = body.problem(com=(0.05, 0.0, 0.9), W=W)
    order = ("com", "reach", "interaction", "gaze", "posture")  # reversed
    weights = dict(zip(order, WEIGHTS))
    qp = WrenchDistributionQP(params, backend, friction)
    assert qp.solve(prob).ok
    qp.set_relax_weights(weights)
    a = qp.solve(prob)
    b = WrenchDistributionQP(params.with_relax_weights(weights), backend, friction).solve(prob)
    check(a, prob, qp.params, friction, label=f"{backend}/{friction}")
    assert np.abs(a.F_bal - b.F_bal).max() <= 1e-5 * params.weight
    assert np.abs(a.s - b.s).max() <= 1e-5
    assert a.s[params.tasks.index("com")] == pytest.approx(0.0, abs=1e-6), a.s


def test_a_backend_solves_a_staged_problem_alone():
    """The backends see only the staged problem (qpsolvers style): built, assembled and solved
    without a WrenchDistributionQP, they give its answer."""
    from hierbal_cli.qp.backends import make_backend
    from hierbal_cli.qp.staging import StagedProblem

    body = hand_on_table((0.0, 0.0, 1.0))
    params = body.params()
    prob = body.problem(com=(0.16, 0.0, 0.9))
    for backend, friction in CONFIGS:
        st = StagedProblem(params, friction)
        st.assemble(prob)
        x = make_backend(backend, st, {}).solve().x
        F = (x + st.x_ref)[st.n_tasks :] * st.S_y
        ref = WrenchDistributionQP(params, backend, friction).solve(prob)
        np.testing.assert_array_equal(F, ref.F_bal, err_msg=f"{backend}/{friction}")


def test_with_contact_changes_one_contact_and_checks_it_again():
    p = talos_params()
    q = p.with_contact("sole_r", cop_x=(-0.05, 0.05), f_max=900.0)
    assert q.contacts[0] == contacts_with()[0] and len({*p.contacts, *contacts_with()}) == 2
    assert q.contacts[1].cop_x == (-0.05, 0.05) and q.contacts[1].f_max == 900.0
    with pytest.raises(QPError, match=r"\(cop_interval\).*sole_r_cop_x"):
        p.with_contact("sole_r", cop_x=(0.05, -0.05))
    with pytest.raises(QPError, match="unknown contact 'hand': use one of sole_l, sole_r"):
        p.with_contact("hand", f_max=1.0)
