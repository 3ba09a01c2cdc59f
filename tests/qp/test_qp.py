"""The wrench-distribution QP, eqs. (11)-(16) with the soft constraints of Sec. II-E.

Every check is made against an independent computation: the constraints are evaluated here from
the raw Pinocchio quantities (not from the module's staging matrix or certificate), the optimum is
compared with a closed-form KKT solve, and the two backends with each other. Randomness is seeded.

Tolerances, per quantity (m g ≈ 886 N for Talos):
- feasibility: the module's own certification tolerance, CERT_REL_TOL = 1e-6 of each row's
  natural scale (m g for forces, m g · 1 m for base moments, m g · 0.1 m for CoP rows, τ_max,j for
  torques) — the tests hold the solver to the documented promise, evaluated independently;
- optimality: DAQP solves the same KKT system as the closed form once its active set is right,
  so they agree to round-off (condition ~1e4 → 1e-8 N is generous); Clarabel stops on a relative
  duality gap of 1e-8, which bounds ‖x − x*‖_P by √(2 gap) (‖ΔF‖ ≲ 1e-2 N in the worst case for
  force weights 1e-3); observed errors are ≤ 2e-6 N, so 1e-4 N / 1e-6 in s leave margin and are
  physically nil;
- clarabel-pyramid vs daqp: 1e-5 m g (≈ 9 mN) on F_bal and 1e-5 on s, by the same gap bound
  with the observed ≤ 1e-3 N on these moderately loaded states.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pinocchio as pin
import pytest

from hierbal_cli.errors import QPError
from hierbal_cli.qp import (
    CERT_REL_TOL,
    QPParams,
    WrenchDistributionQP,
    WrenchProblem,
    default_F_bal_d,
)

TASKS = ("interaction", "com", "posture")  # Talos's tasks, in declaration order

N_STATES = 100
CONFIGS = [("clarabel", "cone"), ("clarabel", "pyramid"), ("daqp", "pyramid")]


# --------------------------------------------------------------------------- problem builders


class Kin:
    """Pinocchio quantities at one configuration (LOCAL_WORLD_ALIGNED Jacobians, gravity)."""

    def __init__(self, robot, q, model=None):
        model = model or robot.model
        data = model.createData()
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        fid = robot.frame_ids
        self.J = {
            k: pin.getFrameJacobian(model, data, fid[k], pin.LOCAL_WORLD_ALIGNED) for k in fid
        }
        self.g = pin.computeGeneralizedGravity(model, data, q).copy()
        self.Xi_bal = np.vstack([self.J["sole_l"], self.J["sole_r"]]).T  # (nv, 12) = J_balᵀ
        self.R_c = np.stack([data.oMf[fid["sole_l"]].rotation, data.oMf[fid["sole_r"]].rotation])


def perturbed_q(robot, rng, scale=1.0):
    """q0 moved on the manifold: base ±2 cm / ±0.05 rad, joints ±0.06 rad (soles tilt ≲ 10°)."""
    nv = robot.model.nv
    dq = np.concatenate(
        [rng.uniform(-0.02, 0.02, 3), rng.uniform(-0.05, 0.05, 3), rng.uniform(-0.06, 0.06, nv - 6)]
    )
    return pin.integrate(robot.model, robot.q0, scale * dq)


def wrench(rng, f, m):
    return np.concatenate([rng.uniform(-f, f, 3), rng.uniform(-m, m, 3)])


def task_columns(kin, rng, hand=(15.0, 0.3), com=(30.0, 8.0), pose=1.0):
    """W: hands' J_handᵀ F, the hip's J_hipᵀ F_c, and a posture column with base-row content
    (the projector N_4 of eq. 10 gives the posture torque base rows; the QP does not care how)."""
    nv = kin.g.size
    W = np.zeros((nv, 3))
    W[:, 0] = kin.J["hand_l"].T @ wrench(rng, *hand) + kin.J["hand_r"].T @ wrench(rng, *hand)
    W[:, 1] = kin.J["hip"].T @ wrench(rng, *com)
    W[6:, 2] = rng.uniform(-pose, pose, nv - 6)
    W[:6, 2] = rng.uniform(-pose, pose, 6)
    return W


def problem_at(kin, W, F_bal_d=None):
    return WrenchProblem(kin.Xi_bal, W, kin.g, kin.R_c, F_bal_d)


@pytest.fixture(scope="module")
def params(robot):
    return QPParams.from_robot(robot)


@pytest.fixture(scope="module")
def states(robot):
    rng = np.random.default_rng(20240601)
    out = []
    for _ in range(N_STATES):
        kin = Kin(robot, perturbed_q(robot, rng))
        out.append(problem_at(kin, task_columns(kin, rng)))
    return out


@pytest.fixture(scope="module")
def nominal(robot):
    return Kin(robot, robot.q0)


@pytest.fixture(scope="module")
def solved(params, states):
    """Results of every backend on the perturbed states (solved once, checked by several tests)."""
    out = {}
    for backend, friction in CONFIGS:
        qp = WrenchDistributionQP(params, backend=backend, friction=friction)
        out[(backend, friction)] = [qp.solve(p) for p in states]
    return out


# --------------------------------------------------------------------------- independent checks


def sole_wrenches(F, R_c):
    """(2, 6) sole-frame wrenches (f̃, m̃) = (R_cᵀ f, R_cᵀ m)."""
    out = np.empty((2, 6))
    for i in range(2):
        out[i, :3] = R_c[i].T @ F[6 * i : 6 * i + 3]
        out[i, 3:] = R_c[i].T @ F[6 * i + 3 : 6 * i + 6]
    return out


def check_solution(res, prob, params, friction, label):
    """Every constraint of eqs. (11)-(16), from the raw inputs, to the documented tolerance."""
    mg = params.weight
    tol = CERT_REL_TOL
    F, s, tau = res.F_bal, res.s, res.tau
    assert np.all(np.isfinite(F)) and np.all(np.isfinite(s)) and np.all(np.isfinite(tau)), label
    u = prob.g - prob.Xi_bal @ F - prob.W @ s
    assert np.abs(u[:6]).max() <= tol * mg, f"{label}: eq. (11) residual {np.abs(u[:6]).max():.3g}"
    np.testing.assert_allclose(
        tau, u[6:], rtol=0, atol=1e-9 * mg, err_msg=f"{label}: tau is not eq. (17)"
    )
    assert np.all(np.abs(tau) <= params.tau_max * (1 + tol)), f"{label}: torque limit (16)"
    assert np.all(s >= 0) and np.all(s <= 1), f"{label}: s outside [0, 1]: {s}"
    for i, w in enumerate(sole_wrenches(F, prob.R_c)):
        c = params.contacts[i]
        fx, fy, fz, mx, my, _ = w
        side = f"{label}, sole {i}"
        assert fz >= c.f_min - tol * mg, f"{side}: f_z {fz:.3f} < f_min (13)"
        assert fz <= c.f_max + tol * mg, f"{side}: f_z {fz:.3f} > f_max"
        if friction == "cone":
            assert np.hypot(fx, fy) <= c.mu * fz + tol * mg, f"{side}: friction cone (14)"
        else:
            assert max(abs(fx), abs(fy)) <= c.mu * fz + tol * mg, f"{side}: friction pyramid (14)"
        cop_tol = tol * mg * 0.1
        assert c.cop_x[0] * fz - cop_tol <= -my <= c.cop_x[1] * fz + cop_tol, f"{side}: CoP x (15)"
        assert c.cop_y[0] * fz - cop_tol <= mx <= c.cop_y[1] * fz + cop_tol, f"{side}: CoP y (15)"


def kkt_solution(prob, params):
    """Closed form of eq. (12) with only eq. (11): min (x−x_d)ᵀH(x−x_d) s.t. A x = b, x = (F, s)."""
    H = np.concatenate([params.Q, [params.relax_weights[t] for t in TASKS]])
    A = np.hstack([prob.Xi_bal[:6], prob.W[:6]])
    x_d = np.concatenate([default_F_bal_d(params), np.ones(3)])
    lam = np.linalg.solve((A / H) @ A.T, prob.g[:6] - A @ x_d)
    x = x_d + (A.T @ lam) / H
    return x[:12], x[12:]


def inequality_slack(F, s, prob, params):
    """Smallest margin of the contact and torque inequalities at (F, s), in N / Nm."""
    c = params.contacts[0]  # both soles alike
    tau = prob.g[6:] - prob.Xi_bal[6:] @ F - prob.W[6:] @ s
    m = [np.min(params.tau_max - np.abs(tau))]
    for fx, fy, fz, mx, my, _ in sole_wrenches(F, prob.R_c):
        m += [
            fz - c.f_min,
            c.mu * fz - max(abs(fx), abs(fy)),
            c.mu * fz - np.hypot(fx, fy),
            -my - c.cop_x[0] * fz,
            c.cop_x[1] * fz + my,
            mx - c.cop_y[0] * fz,
            c.cop_y[1] * fz - mx,
        ]
    return min(m)


# --------------------------------------------------------------------------- feasibility


@pytest.mark.parametrize("backend,friction", CONFIGS)
def test_every_constraint_holds_at_perturbed_states(backend, friction, params, states, solved):
    results = solved[(backend, friction)]
    for k, (res, prob) in enumerate(zip(results, states)):
        label = f"{backend}/{friction} state {k}"
        assert res.ok and res.status == "solved" and not res.fallback, (
            f"{label}: {res.status} {res.message}"
        )
        check_solution(res, prob, params, friction, label)
        assert res.max_violation <= CERT_REL_TOL, label


def test_reported_certificate_matches_an_independent_evaluation(params, states, solved):
    c = params.contacts[0]  # both soles alike
    for (backend, friction), results in solved.items():
        for k in (0, 37, 99):
            res, prob = results[k], states[k]
            label = f"{backend}/{friction} state {k}"
            u = prob.g - prob.Xi_bal @ res.F_bal - prob.W @ res.s
            assert res.eq_residual == pytest.approx(np.abs(u[:6]).max(), abs=1e-9), label
            w = sole_wrenches(res.F_bal, prob.R_c)
            m = res.margins
            np.testing.assert_allclose(m.normal, w[:, 2] - c.f_min, atol=1e-9, err_msg=label)
            np.testing.assert_allclose(m.f_max, c.f_max - w[:, 2], atol=1e-9, err_msg=label)
            px, py = -w[:, 4] / w[:, 2], w[:, 3] / w[:, 2]
            cx, cy = c.cop_x, c.cop_y
            cop = np.stack([px - cx[0], cx[1] - px, py - cy[0], cy[1] - py], axis=1)
            np.testing.assert_allclose(m.cop, cop, atol=1e-12, err_msg=label)
            fric = (
                c.mu * w[:, 2] - np.hypot(w[:, 0], w[:, 1])
                if friction == "cone"
                else c.mu * w[:, 2] - np.maximum(abs(w[:, 0]), abs(w[:, 1]))
            )
            np.testing.assert_allclose(m.friction, fric, atol=1e-9, err_msg=label)
            assert res.contact_violation <= CERT_REL_TOL * params.weight, (
                label
            )  # active rows: round-off
            assert res.torque_violation <= CERT_REL_TOL * params.tau_max.max(), label
            assert set(res.relaxed) == {t for t, sk in zip(TASKS, res.s) if sk < 1 - 1e-6}, label


# --------------------------------------------------------------------------- optimality


def interior_cases(robot, params, n_cases=5):
    """States and sign patterns of the task wrenches whose closed-form optimum leaves every
    inequality (including 0 < s < 1) inactive with margin — there the QP must equal the closed form."""
    rng = np.random.default_rng(7)
    cases = []
    for _ in range(40):
        kin = Kin(robot, perturbed_q(robot, rng, 0.5))
        W0 = task_columns(kin, rng, hand=(10.0, 0.2), com=(30.0, 5.0), pose=1.0)
        for signs in itertools.product((1.0, -1.0), repeat=3):
            prob = problem_at(kin, W0 * np.array(signs))
            F, s = kkt_solution(prob, params)
            if (
                np.all(s > 1e-2)
                and np.all(s < 1 - 1e-3)
                and inequality_slack(F, s, prob, params) > 1.0
            ):
                cases.append((prob, F, s))
                break
        if len(cases) == n_cases:
            return cases
    raise AssertionError(f"only {len(cases)} interior cases found; widen the search")


def test_equals_the_closed_form_when_no_inequality_is_active(robot):
    # Weights low enough that the task scales visibly trade against Q (s clearly inside (0, 1)).
    params = QPParams.from_robot(
        robot, relax_weights={"posture": 10.0, "interaction": 100.0, "com": 1000.0}
    )
    cases = interior_cases(robot, params)
    for backend, friction, tol_F, tol_s in (
        ("daqp", "pyramid", 1e-8, 1e-10),
        ("clarabel", "pyramid", 1e-4, 1e-6),
        ("clarabel", "cone", 1e-4, 1e-6),
    ):
        qp = WrenchDistributionQP(params, backend=backend, friction=friction)
        for k, (prob, F, s) in enumerate(cases):
            res = qp.solve(prob)
            label = f"{backend}/{friction} case {k}"
            assert res.ok, f"{label}: {res.status} {res.message}"
            assert np.abs(res.F_bal - F).max() <= tol_F, (
                f"{label}: |ΔF| {np.abs(res.F_bal - F).max():.3g} N"
            )
            assert np.abs(res.s - s).max() <= tol_s, f"{label}: |Δs| {np.abs(res.s - s).max():.3g}"


def test_closed_form_without_task_wrenches(robot, params, nominal):
    """W = 0: s is free of cost and stays 1; F_bal is the weighted least-squares distribution."""
    prob = problem_at(nominal, np.zeros((robot.nv, 3)))
    F, _ = kkt_solution(prob, params)
    assert inequality_slack(F, np.full(3, 0.5), prob, params) > 1.0
    for backend, friction in CONFIGS:
        res = WrenchDistributionQP(params, backend=backend, friction=friction).solve(prob)
        assert res.ok, backend
        np.testing.assert_allclose(res.F_bal, F, rtol=0, atol=1e-4, err_msg=f"{backend}/{friction}")
        np.testing.assert_allclose(res.s, 1.0, atol=1e-6, err_msg=f"{backend}/{friction}")
        assert res.relaxed == {}


def test_clarabel_pyramid_and_daqp_agree(params, states, solved):
    mg = params.weight
    for k, (a, b) in enumerate(zip(solved[("clarabel", "pyramid")], solved[("daqp", "pyramid")])):
        dF = np.abs(a.F_bal - b.F_bal).max()
        assert dF <= 1e-5 * mg, f"state {k}: |ΔF| {dF:.3g} N"
        assert np.abs(a.s - b.s).max() <= 1e-5, f"state {k}"


def test_clarabel_rebuild_equals_update_in_place(params, states):
    upd = WrenchDistributionQP(params, "clarabel")
    reb = WrenchDistributionQP(params, "clarabel", settings={"rebuild": True})
    for prob in states[:10]:
        a, b = upd.solve(prob), reb.solve(prob)
        assert a.ok and b.ok
        np.testing.assert_allclose(a.F_bal, b.F_bal, atol=1e-4)
    assert upd.n_setups == 1


def test_daqp_hot_start_on_a_moving_state(robot, params):
    """On a smooth trajectory the previous working set is (nearly) right: ≤ 2 iterations a step."""
    rng = np.random.default_rng(3)
    qp = WrenchDistributionQP(params, "daqp")
    dq_dir = rng.uniform(-1, 1, robot.nv) * np.r_[np.full(6, 0.02), np.full(robot.nv - 6, 0.05)]
    F_hand = wrench(rng, 15.0, 0.3)
    iters = []
    for k in range(60):
        t = k * 1e-3
        kin = Kin(robot, pin.integrate(robot.model, robot.q0, np.sin(2 * np.pi * t) * dq_dir))
        W = np.zeros((robot.nv, 3))
        W[:, 0] = kin.J["hand_r"].T @ (F_hand * np.cos(2 * np.pi * t))
        res = qp.solve(problem_at(kin, W))
        assert res.ok, k
        iters.append(res.iterations)
    assert max(iters[1:]) <= 2, iters


def test_support_pattern_grows_when_a_new_nonzero_appears(robot, nominal):
    """Clarabel's CSC pattern is read from the first problem. A later nonzero outside it is
    harmless while its row is inactive (the certificate, computed from the full data, passes); when
    it matters the certificate fails, the solver is set up with the grown pattern and the step is
    solved again."""
    W = np.zeros((robot.nv, 3))
    prob = problem_at(nominal, W)
    knee = robot.joint_names.index("leg_left_4_joint")
    free = WrenchDistributionQP(QPParams.from_robot(robot), "daqp").solve(prob)
    tau_max = robot.tau_max.copy()
    tau_max[knee] = 0.6 * abs(free.tau[knee])  # the left knee limit becomes active
    p = QPParams.from_robot(robot, tau_max=tau_max)
    Xi = nominal.Xi_bal.copy()
    Xi[6:12, 0:6] = 0.0  # first problem: as if the left leg did not move the left sole
    qp = WrenchDistributionQP(p, "clarabel")
    qp.solve(WrenchProblem(Xi, W, nominal.g, nominal.R_c))
    assert qp.n_setups == 1
    res = qp.solve(prob)
    assert res.ok and qp.n_setups == 2, (res.status, res.message, qp.n_setups)
    assert knee in res.tau_active
    check_solution(res, prob, p, "cone", "after growth")


def passive_joints(robot, kin):
    """Joints outside both soles' chains (their rows of Xi_bal vanish: torso, arms)."""
    return np.flatnonzero(np.abs(kin.Xi_bal[6:]).max(axis=1) == 0.0)


def test_clarabel_reduced_rows_equal_full_rows(params, states):
    """When no passive joint can reach its limit for any s in [0, 1]³ Clarabel drops their rows
    (implied by 0 ≤ s ≤ 1); forcing all rows must give the same answer to Clarabel's accuracy:
    1e-5 m g on F_bal and 1e-5 on s, the gap bound of test_clarabel_pyramid_and_daqp_agree
    (observed ≤ 2e-3 N: the force weights are 1e-3, so F_bal is the loosest part of the optimum)."""
    red = WrenchDistributionQP(params, "clarabel")
    full = WrenchDistributionQP(params, "clarabel")
    full._impl._passive_rows_implied = lambda: False
    used = []
    for k, prob in enumerate(states[:30]):
        a, b = red.solve(prob), full.solve(prob)
        assert a.ok and b.ok, k
        used.append(red._impl.active is red._impl.sets.get((True, False)))
        assert full._impl.active is full._impl.sets[(False, False)]
        np.testing.assert_allclose(
            a.F_bal, b.F_bal, rtol=0, atol=1e-5 * params.weight, err_msg=f"state {k}"
        )
        np.testing.assert_allclose(a.s, b.s, rtol=0, atol=1e-5, err_msg=f"state {k}")
        check_solution(a, prob, params, "cone", f"reduced rows, state {k}")
    assert all(used), "the perturbed states keep the arms far from their limits"
    assert red.n_setups == full.n_setups == 1


@pytest.mark.parametrize("margin", [0.999, 1.001])
def test_passive_rows_are_dropped_only_when_implied(robot, nominal, margin):
    """The box test against brute force: τ_j = g_j − W_j s at the 8 corners of s ∈ [0, 1]³, from
    the raw inputs; one arm joint's limit just below / above its largest |τ_j| there."""
    rng = np.random.default_rng(13)
    W = task_columns(nominal, rng, hand=(15.0, 0.3), com=(30.0, 8.0), pose=3.0)
    prob = problem_at(nominal, W)
    passive = passive_joints(robot, nominal)
    corners = np.array(list(itertools.product((0.0, 1.0), repeat=3)))  # (8, 3) values of s
    reach = np.abs(nominal.g[6:][passive, None] - W[6:][passive] @ corners.T).max(axis=1)
    j = int(np.argmax(reach / robot.tau_max[passive]))
    tau_max = robot.tau_max.copy()
    tau_max[passive[j]] = margin * reach[j]
    assert np.all(reach <= tau_max[passive]) == (margin > 1.0)
    p = QPParams.from_robot(robot, tau_max=tau_max)
    qp = WrenchDistributionQP(p, "clarabel")
    res = qp.solve(prob)
    assert res.ok, res.message
    assert (qp._impl.active is qp._impl.sets.get((True, False))) == (margin > 1.0)
    check_solution(res, prob, p, "cone", f"margin {margin}")
    ref = WrenchDistributionQP(p, "daqp").solve(prob)  # all rows, always
    assert np.abs(res.s - ref.s).max() <= 1e-3, (res.s, ref.s)


def test_clarabel_cost_scale_jump_is_solved_again_at_scale_one(robot, params, nominal):
    """In closed loop F_bal^d is nearly optimal (J ≈ 0), so the automatic cost scale sits at its
    cap; a state that needs a large relaxation in the next step fails at that scale, and the step
    is solved again at c = 1."""
    qp = WrenchDistributionQP(params, "clarabel")
    F_opt = qp.solve(problem_at(nominal, np.zeros((robot.nv, 3)))).F_bal
    for _ in range(3):
        assert qp.solve(problem_at(nominal, np.zeros((robot.nv, 3)), F_opt.copy())).ok
    cap = qp._impl.AUTO_MAX
    assert qp._impl.objective_scale == cap
    rng = np.random.default_rng(5)
    for _ in range(20):  # a strongly relaxed state that the capped scale cannot solve
        kin = Kin(robot, perturbed_q(robot, rng))
        hard = problem_at(
            kin, task_columns(kin, rng, hand=(150.0, 10.0), com=(200.0, 50.0), pose=10.0)
        )
        if (
            not WrenchDistributionQP(params, "clarabel", settings={"objective_scale": cap})
            .solve(hard)
            .ok
        ):
            break
    else:
        raise AssertionError("no state fails at the capped scale; make the tasks stronger")
    res = qp.solve(hard)
    assert res.ok and res.relaxed, (res.status, res.message)
    check_solution(res, hard, params, "cone", "after the jump")
    assert qp._impl.objective_scale < cap


# --------------------------------------------------------------------------- soft constraints


def shared_column_problem(nominal, F_hand, split=(1 / 3, 1 / 3, 1 / 3)):
    """All three task columns pull the same way (one hand wrench split between them), so giving up
    any of them helps equally and only the weights decide the order."""
    d = nominal.J["hand_r"].T @ F_hand
    return problem_at(nominal, np.stack([a * d for a in split], axis=1))


@pytest.mark.parametrize("backend", ["clarabel", "daqp"])
def test_huge_hand_force_is_given_up_in_the_documented_order(backend, robot, params, nominal):
    prob = shared_column_problem(nominal, np.array([0.0, 0.0, -60.0, 0.0, 0.0, 0.0]))
    res = WrenchDistributionQP(params, backend=backend).solve(prob)
    assert res.ok and not res.fallback, res.message
    check_solution(res, prob, params, "pyramid" if backend == "daqp" else "cone", backend)
    order = tuple(params.relax_weights)  # posture, interaction, com: lowest weight first
    gave = [1 - res.s[TASKS.index(t)] for t in order]
    assert gave[0] == pytest.approx(1.0, abs=1e-6), f"{order[0]} must be dropped first: {res.s}"
    assert gave[0] > gave[1] > gave[2], f"relaxed out of order {order}: {dict(zip(order, gave))}"
    assert gave[2] < 0.05 * gave[1], "the highest weight gives up ~100x less"
    assert set(res.relaxed) == set(order) and res.relaxed["interaction"] == pytest.approx(gave[1])
    assert res.tau_active, "a torque limit must be what forced the relaxation"


def test_weights_decide_the_order(robot, nominal):
    prob = shared_column_problem(nominal, np.array([0.0, 0.0, -60.0, 0.0, 0.0, 0.0]))
    swapped = QPParams.from_robot(
        robot, relax_weights={"interaction": 1e4, "posture": 1e6, "com": 1e8}
    )
    qp = WrenchDistributionQP(swapped, "daqp")
    res = qp.solve(prob)
    assert res.ok
    assert res.s[TASKS.index("interaction")] == pytest.approx(0.0, abs=1e-6)
    assert res.s[TASKS.index("posture")] < 1 and res.s[TASKS.index("posture")] > res.s[0]
    qp.set_relax_weights({"posture": 1e4, "interaction": 1e6, "com": 1e8})
    res = qp.solve(prob)
    assert res.s[TASKS.index("posture")] == pytest.approx(0.0, abs=1e-6)


def test_exact_penalty_makes_the_order_strict(robot, nominal):
    """relax_linear ≥ 2/(ratio − 1) of the weights: the next task gives nothing until the previous is at 0."""
    prob = shared_column_problem(nominal, np.array([0.0, 0.0, -60.0, 0.0, 0.0, 0.0]))
    p = QPParams.from_robot(robot, relax_linear=0.05)
    for backend in ("daqp", "clarabel"):
        res = WrenchDistributionQP(p, backend).solve(prob)
        assert res.ok, backend
        s = dict(zip(TASKS, res.s))
        assert s["posture"] == pytest.approx(0.0, abs=1e-6) and 0 < s["interaction"] < 1, (
            backend,
            s,
        )
        assert s["com"] == pytest.approx(1.0, abs=1e-6), (backend, s)
        assert "com" not in res.relaxed, backend


def test_exact_penalty_keeps_s_at_one_when_feasible(robot, states):
    p = QPParams.from_robot(robot, relax_linear=0.05)
    qp = WrenchDistributionQP(p, "daqp")
    for k, prob in enumerate(states[:30]):
        res = qp.solve(prob)
        assert res.ok and res.relaxed == {}, (k, res.relaxed)


@pytest.mark.parametrize("backend", ["clarabel", "daqp"])
def test_cut_torque_limits_relax_the_tasks(backend, robot, nominal):
    rng = np.random.default_rng(11)
    W = task_columns(nominal, rng, hand=(15.0, 0.3), com=(30.0, 8.0), pose=3.0)
    tau_max = robot.tau_max.copy()
    arms = [i for i, n in enumerate(robot.joint_names) if n.startswith("arm")]
    g_arm = np.abs(nominal.g[6:][arms])
    tau_max[arms] = (
        1.2 * g_arm + 0.05
    )  # just above what holding the arms takes (feasible with s = 0)
    p = QPParams.from_robot(robot, tau_max=tau_max)
    prob = problem_at(nominal, W)
    res = WrenchDistributionQP(p, backend).solve(prob)
    assert res.ok, res.message
    check_solution(res, prob, p, "pyramid" if backend == "daqp" else "cone", backend)
    assert res.relaxed and max(res.relaxed.values()) > 0.01, res.relaxed
    assert all(np.isfinite(v) and 0 < v <= 1 for v in res.relaxed.values())


# --------------------------------------------------------------------------- failures


@pytest.fixture(scope="module")
def com_outside(robot, nominal):
    """The same kinematics with 60 kg hung 1 m in front of the base: the CoM leaves the support
    polygon, so no contact wrench balances gravity even with every task wrench dropped (s = 0)."""
    heavy = pin.Model(robot.model)
    heavy.inertias[1] = heavy.inertias[1] + pin.Inertia(
        60.0, np.array([1.0, 0.0, 0.0]), 0.01 * np.eye(3)
    )
    g = pin.computeGeneralizedGravity(heavy, heavy.createData(), robot.q0).copy()
    return WrenchProblem(nominal.Xi_bal, np.zeros((robot.nv, 3)), g, nominal.R_c)


@pytest.mark.parametrize("backend", ["clarabel", "daqp"])
def test_infeasible_even_without_tasks_falls_back_to_the_last_certified(
    backend, params, states, com_outside
):
    qp = WrenchDistributionQP(params, backend)
    good = qp.solve(states[0])
    assert good.ok
    for k in (1, 2):
        bad = qp.solve(com_outside)
        assert not bad.ok and bad.fallback and bad.status == "infeasible", bad.status
        assert bad.consecutive_failures == k
        assert np.array_equal(bad.F_bal, good.F_bal) and np.array_equal(bad.tau, good.tau)
        assert np.array_equal(bad.s, good.s)
        assert np.all(np.isfinite(bad.F_bal)) and np.all(np.isfinite(bad.tau))
        assert bad.eq_residual == np.inf and bad.margins is None
        with pytest.raises(QPError, match="infeasible"):
            bad.check()
    again = qp.solve(states[1])  # the working set was reset: the next feasible step solves normally
    assert again.ok and again.consecutive_failures == 0


def test_first_step_infeasible_gives_the_safe_default(params, com_outside):
    res = WrenchDistributionQP(params, "daqp").solve(com_outside)
    assert not res.ok and res.fallback
    np.testing.assert_array_equal(res.F_bal, default_F_bal_d(params))
    np.testing.assert_array_equal(res.s, np.zeros(3))
    expected = np.clip(
        com_outside.g[6:] - com_outside.Xi_bal[6:] @ res.F_bal, -params.tau_max, params.tau_max
    )
    np.testing.assert_allclose(res.tau, expected)
    assert not res.F_bal.flags.writeable, "fallback arrays are shared: read-only"


@pytest.mark.parametrize("backend", ["clarabel", "daqp"])
def test_an_uncertified_answer_is_never_used(backend, params, states, monkeypatch):
    """A solver that claims success with a wrong answer: the certificate refuses it."""
    qp = WrenchDistributionQP(params, backend)
    good = qp.solve(states[0])
    real = qp._impl.solve

    def lying(*args):
        a = real(*args)
        x = a.x.copy()
        x[5] += 1e3  # shifts the left sole's vertical force by ~30 N (scaled variables)
        return dataclasses.replace(a, x=x)

    monkeypatch.setattr(qp._impl, "solve", lying)
    res = qp.solve(states[1])
    assert res.status == "inaccurate" and not res.ok and res.fallback
    assert "eq. (11)" in res.message, res.message
    assert res.eq_residual > CERT_REL_TOL * params.weight
    np.testing.assert_array_equal(res.tau, good.tau)


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "field,value,match",
    [
        ("Xi_bal", np.zeros((34, 11)), r"Xi_bal has shape \(34, 11\), expected \(34, 12\)"),
        ("W", np.zeros((34, 2)), r"W has shape"),
        ("g", np.zeros(33), r"g has shape"),
        ("R_c", np.zeros((3, 3)), r"R_c has shape"),
        ("F_bal_d", np.zeros(6), r"F_bal_d has shape"),
    ],
)
def test_wrong_shapes_are_refused(field, value, match, params, states):
    prob = states[0]
    kw = dict(Xi_bal=prob.Xi_bal, W=prob.W, g=prob.g, R_c=prob.R_c, F_bal_d=None)
    kw[field] = value
    with pytest.raises(QPError, match=match):
        WrenchDistributionQP(params, "daqp").solve(WrenchProblem(**kw))


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # NumPy notes the NaN before we refuse it
@pytest.mark.parametrize("backend", ["clarabel", "daqp"])
@pytest.mark.parametrize(
    "field,index",
    [("Xi_bal", (20, 3)), ("W", (3, 2)), ("g", (7,)), ("R_c", (1, 2, 0)), ("F_bal_d", (4,))],
)
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_inputs_are_refused(backend, field, index, bad, params, states):
    prob = states[0]
    kw = dict(
        Xi_bal=prob.Xi_bal.copy(),
        W=prob.W.copy(),
        g=prob.g.copy(),
        R_c=prob.R_c.copy(),
        F_bal_d=default_F_bal_d(params),
    )
    kw[field][index] = bad
    qp = WrenchDistributionQP(params, backend)
    with pytest.raises(QPError, match=rf"WrenchProblem\.{field} has 1 NaN/Inf"):
        qp.solve(WrenchProblem(**kw))
    assert qp.solve(states[0]).ok  # the instance is still usable


def test_bad_configuration_is_refused(robot, params):
    with pytest.raises(QPError, match="unknown QP backend 'osqp': use one of clarabel, daqp"):
        WrenchDistributionQP(params, "osqp")
    with pytest.raises(QPError, match="only friction='pyramid'"):
        WrenchDistributionQP(params, "daqp", "cone")
    with pytest.raises(QPError, match="unknown friction model"):
        WrenchDistributionQP(params, "clarabel", "ellipse")
    with pytest.raises(QPError, match="unknown Clarabel setting 'tol'"):
        WrenchDistributionQP(params, "clarabel", settings={"tol": 1e-9})
    for scale in ("fast", None, [100.0], -1.0, "nan"):  # a non-number is refused like a bad one
        with pytest.raises(QPError, match="objective_scale must be 'auto' or > 0"):
            WrenchDistributionQP(params, "clarabel", settings={"objective_scale": scale})
    with pytest.raises(QPError, match="unknown: hands"):
        QPParams.from_robot(robot, relax_weights={"posture": 1e4, "hands": 1e6})
    with pytest.raises(QPError, match="tau_max"):
        QPParams.from_robot(robot, tau_max=-robot.tau_max)
    with pytest.raises(QPError) as info:
        WrenchDistributionQP(params, "osqp")
    assert "\n" not in str(info.value)


def test_a_result_without_certificate_constants_says_so(solved):
    """A QPResult built by hand without the certificate constants refuses its numbers with a
    QPError that names the cause (not an AttributeError of None)."""
    res = dataclasses.replace(solved[("daqp", "pyramid")][0], _spec=None)
    for name in ("max_violation", "torque_violation", "contact_violation", "margins", "tau_active"):
        with pytest.raises(QPError, match="no certificate constants"):
            getattr(res, name)
    assert res.eq_residual < 1e-3  # needs no constants


# --------------------------------------------------------------------------- helpers


def test_default_distribution_shares_the_weight(params):
    F = default_F_bal_d(params)
    assert F[2] == F[8] == pytest.approx(params.mass * 9.81 / 2)
    assert np.count_nonzero(F) == 2


def test_optional_yaw_moment_bound(robot, states):
    base = QPParams.from_robot(robot)
    p = QPParams.from_robot(
        robot, contacts=tuple(dataclasses.replace(c, mu_torsion=0.002) for c in base.contacts)
    )
    for backend in ("clarabel", "daqp"):
        res = WrenchDistributionQP(p, backend).solve(states[3])
        assert res.ok, backend
        w = sole_wrenches(res.F_bal, states[3].R_c)
        assert np.all(np.abs(w[:, 5]) <= 0.002 * w[:, 2] + 1e-6 * p.weight * 0.1), backend


def test_new_weights_move_the_passive_row_box(params, states):
    """The passive-row test checks the box 0 ≤ δ ≤ 1 in the scaled variables δ̂ = δ / S_δ, which
    the weights set: after set_relax_weights it is the new weights' box."""
    qp = WrenchDistributionQP(params, "clarabel")
    assert qp.solve(states[0]).ok
    weights = {"posture": 1e3, "interaction": 1e5, "com": 1e7}
    qp.set_relax_weights(weights)
    w = np.array([weights[t] for t in TASKS])
    corners = np.array(list(itertools.product((0.0, 1.0), repeat=3))).T
    np.testing.assert_allclose(
        qp._impl.box_corners, corners * np.sqrt(2.0 * w)[:, None], rtol=1e-15
    )
    res = qp.solve(states[1])
    ref = WrenchDistributionQP(params.with_relax_weights(weights), "clarabel").solve(states[1])
    assert res.ok and ref.ok
    np.testing.assert_allclose(res.F_bal, ref.F_bal, rtol=0, atol=1e-5 * params.weight)
