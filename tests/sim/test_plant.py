"""The rigid-contact plant against independent computations on Talos.

Reference quantities are written out here with Pinocchio's basic algorithms (crba,
nonLinearEffects, frame Jacobians, frame accelerations, centroidal map) and a dense KKT solve,
never with ``constraintDynamics``. Randomness is seeded. Tolerances: the plant and the reference
both solve the same KKT system directly, so they agree to round-off amplified by its condition
(≈ 1e-9 relative here); 1e-6 N / 1e-6 m/s² leaves three orders of margin.
"""

from __future__ import annotations

import re

import numpy as np
import pinocchio as pin
import pytest

from hierbal_cli.errors import PlantError
from hierbal_cli.model import load_model
from hierbal_cli.sim.rigid import VIOLATION_KEYS, RigidContactPlant

LOCAL = pin.ReferenceFrame.LOCAL
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
HAND = "gripper_left_base_link"
ELBOW = "arm_left_4_joint"  # limits [−2.356, 0] rad, stance −1.3 rad


@pytest.fixture(scope="module")
def robot():
    return load_model("talos")


# --------------------------------------------------------------------------- references


def mass_matrix(model, data, q):
    """M(q) incl. armature, symmetric (nv, nv)."""
    M = pin.crba(model, data, q)
    return np.triu(M) + np.triu(M, 1).T


def sole_ids(robot):
    return [robot.frame_ids["sole_l"], robot.frame_ids["sole_r"]]


def static_forces(model, q, fids, F_d=None, tau_ext=None):
    """Sole wrenches (2, 6) (LOCAL) that satisfy the 6 base equations at rest, closest to F_d.

    Base rows of ``g(q) − τ_ext = J_cᵀ F``: ``g_b − τ_ext,b = J_bᵀ F`` (6 equations, 12 unknowns);
    the minimum-norm correction of ``F_d`` (default 0, i.e. the least-squares, symmetric share).
    Also returns the joint torques ``τ = g_θ − τ_ext,θ − J_θᵀ F`` that hold the stance with
    exactly these wrenches.
    """
    data = model.createData()
    g = pin.computeGeneralizedGravity(model, data, q).copy()
    if tau_ext is not None:
        g -= tau_ext
    J = np.vstack([pin.computeFrameJacobian(model, data, q, f, LOCAL) for f in fids])  # (12, nv)
    F_d = np.zeros(J.shape[0]) if F_d is None else np.asarray(F_d, float).ravel()
    F = F_d + np.linalg.pinv(J[:, :6].T) @ (g[:6] - J[:, :6].T @ F_d)
    tau = g[6:] - J[:, 6:].T @ F
    return F.reshape(-1, 6), tau


def kkt_reference(model, q, v, tau_full, fids, refs, kp, kd, extra_armature=None):
    """Independent rigid-contact forward dynamics: (ddq (nv,), F (k, 6) in the contact frames).

    ``M a − J_cᵀ F = τ − h``, ``J_c a = −(J̇_c v) − Kp e − Kd J_c v`` with ``J̇_c v`` the LOCAL
    spatial acceleration of the contact frame at ``a = 0`` (the time derivative of the LOCAL
    twist ``J_c v``; it equals the classical acceleration whenever the contact does not move)
    and ``e = log6(oMc_ref⁻¹ oMc)``. Dense solve of the full KKT matrix.
    """
    data = model.createData()
    M = mass_matrix(model, data, q)
    if extra_armature is not None:
        M = M + np.diag(extra_armature)
    h = pin.nonLinearEffects(model, data, q, v)
    pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
    pin.updateFramePlacements(model, data)
    J, rhs = [], []
    for fid, ref in zip(fids, refs):
        Jf = pin.computeFrameJacobian(model, data, q, fid, LOCAL)
        drift = pin.getFrameAcceleration(model, data, fid, LOCAL).vector
        e = pin.log6(ref.actInv(data.oMf[fid])).vector
        J.append(Jf)
        rhs.append(-drift - kp * e - kd * (Jf @ v))
    J, rhs = np.vstack(J), np.concatenate(rhs)
    nv, nc = model.nv, J.shape[0]
    K = np.block([[M, -J.T], [J, np.zeros((nc, nc))]])
    sol = np.linalg.solve(K, np.concatenate([tau_full - h, rhs]))
    return sol[:nv], sol[nv:].reshape(-1, 6)


def random_state(robot, rng, dq=0.1, dv=0.5):
    q = pin.integrate(robot.model, robot.q0, dq * rng.standard_normal(robot.nv))
    return q, dv * rng.standard_normal(robot.nv)


def hold_torques(plant, robot):
    """Torques that hold the plant's own model at q0 with the least-squares wrench share."""
    return static_forces(plant.model, robot.q0, sole_ids(robot))


# --------------------------------------------------------------------------- tests


def test_static_equilibrium_holds_for_one_second(robot):
    plant = RigidContactPlant(robot)
    F, tau = hold_torques(plant, robot)
    assert np.allclose(F[0, 2], F[1, 2], rtol=1e-2), "least-squares share should be symmetric"
    s = plant.step(tau)
    # a = 0 and F solve the KKT system exactly: round-off of a direct solve (see module doc).
    assert np.abs(s.ddq).max() < 1e-6
    assert np.abs(s.F_sole - F).max() < 1e-6
    assert not s.violated and not any(v.any() for v in s.violations.values())
    for _ in range(999):
        s = plant.step(tau)
    assert plant.t == pytest.approx(1.0)
    assert np.abs(s.F_sole - F).max() < 1e-6
    assert np.abs(plant.v).max() < 1e-8
    assert np.abs(plant.drift()).max() < 1e-10  # m and rad
    assert np.abs(s.drift).max() < 1e-10
    # Total vertical force carries the weight (world axes), and the CoPs are in the soles.
    assert s.F_world[:, 2].sum() == pytest.approx(robot.mass * 9.81, rel=1e-9)
    cop = np.column_stack([-F[:, 4], F[:, 3]]) / F[:, 2:3]
    np.testing.assert_allclose(s.cop_sole, cop, atol=1e-9)
    assert np.abs(s.cop_world[:, 2]).max() < 1e-9  # soles at z = 0


def test_substeps_keep_the_equilibrium(robot):
    plant = RigidContactPlant(robot, substeps=4)
    F, tau = hold_torques(plant, robot)
    for _ in range(50):
        s = plant.step(tau)
    assert plant.t == pytest.approx(0.05)
    assert np.abs(s.F_sole - F).max() < 1e-6
    assert np.abs(plant.v).max() < 1e-8


@pytest.mark.parametrize("seed", range(4))
def test_contact_wrenches_match_independent_kkt(robot, seed):
    rng = np.random.default_rng(seed)
    plant = RigidContactPlant(robot, baumgarte=(2500.0, 100.0))
    q, v = random_state(robot, rng)
    plant.reset(q, v)
    tau = 20.0 * rng.standard_normal(robot.n)
    for _ in range(3):  # build up a non-zero drift so the Baumgarte terms are exercised
        plant.step(tau)
    q, v = plant.q, plant.v
    s = plant.step(tau)
    tau_full = np.concatenate([np.zeros(6), tau])
    ddq, F = kkt_reference(
        plant.model, q, v, tau_full, sole_ids(robot), plant.contact_placements, *plant.baumgarte
    )
    assert np.abs(plant.drift(q)).max() > 1e-9, "the check needs a non-zero drift"
    scale = max(1.0, np.abs(F).max())
    assert np.abs(s.F_sole - F).max() < 1e-8 * scale, f"seed {seed}: wrench mismatch"
    assert np.abs(s.ddq - ddq).max() < 1e-6, f"seed {seed}: acceleration mismatch"
    assert plant.constraint_residual() < 1e-8
    # World-aligned wrench = rotated local wrench at the same point; drift = log6 at q.
    data = plant.model.createData()
    pin.framesForwardKinematics(plant.model, data, q)
    for i, fid in enumerate(sole_ids(robot)):
        R = data.oMf[fid].rotation
        np.testing.assert_allclose(
            s.F_world[i], np.concatenate([R @ F[i, :3], R @ F[i, 3:]]), atol=1e-8 * scale
        )
    np.testing.assert_allclose(s.drift, plant.drift(q), atol=1e-14)


def test_zero_torque_collapses_with_soles_fixed_and_no_energy_gain(robot):
    """Semi-implicit Euler: energy error O(h), here always a loss; friction dissipates more.

    Measured over 0.15 s: the joints reach 5.7 rad/s, T = 74 J; the energy error is −0.54 J
    (−0.135 J with 4 sub-steps: first order in h), every step loses energy, the sole drift is
    5e-5 m and 2e-9 rad. The bounds below leave a factor ≥ 1.4 on each.
    """
    runs = {}
    options = {"ideal": {}, "fine": {"substeps": 4}, "friction": {"viscous_friction": 2.0}}
    for name, kw in options.items():
        plant = RigidContactPlant(robot, **kw)
        E0 = sum(plant.energy())
        E = []
        for _ in range(150):
            s = plant.step(np.zeros(robot.n))
            E.append(sum(plant.energy()) - E0)
        runs[name] = (plant, np.array(E), s)
    plant, E, s = runs["ideal"]
    assert np.abs(plant.v[6:]).max() > 1.0, "the unactuated robot must collapse"
    assert np.abs(s.ddq[6:]).max() > 10.0
    # The soles stay put while the joints move at rad/s.
    assert np.abs(plant.drift()[:, :3]).max() < 1e-4  # m
    assert np.abs(plant.drift()[:, 3:]).max() < 1e-6  # rad
    T, _ = plant.energy()
    assert T > 10.0, "potential energy turns into kinetic energy"
    # No energy gain, at any step; the loss is integration error, first order in h, and small.
    for name, (_, E_run, _) in runs.items():
        assert np.diff(np.concatenate([[0.0], E_run])).max() < 1e-9, f"{name}: energy gain"
    assert abs(E[-1]) < 0.01 * T
    assert abs(runs["fine"][1][-1]) < 0.35 * abs(E[-1])
    assert runs["friction"][1][-1] < E[-1] - 5.0, "friction must dissipate (measured 9.6 J more)"


def test_external_hand_force_satisfies_newton_euler(robot):
    plant = RigidContactPlant(robot)
    F0, tau = hold_torques(plant, robot)
    w = np.array([3.0, -2.0, -5.0 * 9.81, 0.5, 0.0, -0.3])  # (f, m) world axes at the hand
    s = plant.step(tau, external={HAND: w})
    model, data = plant.model, plant.model.createData()
    q, ddq = robot.q0, s.ddq
    # Linear momentum (v = 0): Σ f_c + f_ext + m g = m a_com.
    J_com = pin.jacobianCenterOfMass(model, data, q)
    a_com = J_com @ ddq
    m, g = plant.mass, model.gravity.linear
    np.testing.assert_allclose(s.F_world[:, :3].sum(0) + w[:3] + m * g, m * a_com, atol=1e-6)
    # Angular momentum about the CoM (v = 0): Σ (p − c) × f + n = A_g,ang ddq.
    A_g = pin.computeCentroidalMap(model, data, q)
    c = data.com[0]
    pin.framesForwardKinematics(model, data, q)
    moment = sum(
        np.cross(data.oMf[f].translation - c, s.F_world[i, :3]) + s.F_world[i, 3:]
        for i, f in enumerate(sole_ids(robot))
    )
    moment = moment + np.cross(data.oMf[model.getFrameId(HAND)].translation - c, w[:3]) + w[3:]
    np.testing.assert_allclose(moment, A_g[3:] @ ddq, atol=1e-6)
    # Equal to the generalized force J_extᵀ w on the KKT reference.
    J = pin.computeFrameJacobian(model, data, q, model.getFrameId(HAND), LWA)
    tau_full = np.concatenate([np.zeros(6), tau]) + J.T @ w
    ddq_ref, F_ref = kkt_reference(
        model,
        q,
        np.zeros(model.nv),
        tau_full,
        sole_ids(robot),
        plant.contact_placements,
        *plant.baumgarte,
    )
    assert np.abs(s.F_sole - F_ref).max() < 1e-6
    assert np.abs(ddq - ddq_ref).max() < 1e-6
    # With torques that also hold the load (computed with τ_ext = J_extᵀ w), the robot stays at
    # rest and the ground takes the load: Σ f_c = −m g − f_ext for the whole second.
    F1, tau1 = static_forces(model, q, sole_ids(robot), tau_ext=J.T @ w)
    plant.reset(q)
    for _ in range(1000):
        s = plant.step(tau1, external={HAND: w})
    assert np.abs(s.F_sole - F1).max() < 1e-6
    assert np.abs(plant.v).max() < 1e-8
    np.testing.assert_allclose(s.F_world[:, :3].sum(0), -m * g - w[:3], atol=1e-6)
    assert s.F_world[:, 2].sum() - F0[:, 2].sum() == pytest.approx(5 * 9.81, abs=1e-6)


def expected_flags(F, c, tol=1e-6):
    fz = F[:, 2]
    ft = np.hypot(F[:, 0], F[:, 1])
    px, py = -F[:, 4] / fz, F[:, 3] / fz
    (x0, x1), (y0, y1) = c.cop_x, c.cop_y
    inside = (fz > 0) & (px >= x0) & (px <= x1) & (py >= y0) & (py <= y1)
    return {
        "lift_off": fz < -tol,
        "slip": ft > c.mu * fz + tol,
        "cop_outside": ~inside,
        "below_f_min": fz < c.f_min - tol,
    }


def internal_pair(model, q, fids, delta_left):
    """Sole wrench change (2, 6) (LOCAL) with ``delta_left`` at the left sole and the right-sole
    change that cancels it in the base equations (``J_bᵀ ΔF = 0``): an internal wrench."""
    data = model.createData()
    J_b = [pin.computeFrameJacobian(model, data, q, f, LOCAL)[:, :6] for f in fids]  # (6, 6) each
    d_l = np.asarray(delta_left, float)
    d_r = -np.linalg.solve(J_b[1].T, J_b[0].T @ d_l)
    return np.array([d_l, d_r])


HALF = 0.5 * 90.27 * 9.81  # N, about half the weight of Talos


@pytest.mark.parametrize(
    "case, delta_left, flagged",
    [
        # Changes of the balanced share (fz ≈ 443 N, CoP ≈ (18, 1) mm in the sole, f_t ≈ 0) sized
        # to cross a limit by ≥ 20 % of its range; the right sole gets the reaction that keeps the
        # stance static. With the CoM midway between the feet, unloading one sole pushes the
        # other's CoP outward past its edge, and the unloaded sole keeps its pitch moment (CoP far
        # forward): the flags must show both.
        ("balanced", [0, 0, 0, 0, 0, 0], {}),
        ("cop_toe_heel", [0, 0, 0, 0, -0.16 * HALF, 0], {"cop_outside": [1, 1]}),
        ("cop_side", [0, 0, 0, 0.10 * HALF, 0, 0], {"cop_outside": [1, 1]}),
        (
            "lift",
            [0, 0, -HALF - 30, 0, 0, 0],
            {"lift_off": [1, 0], "below_f_min": [1, 0], "cop_outside": [1, 1], "slip": [1, 0]},
        ),
        ("light", [0, 0, -HALF + 25, 0, 0, 0], {"below_f_min": [1, 0], "cop_outside": [1, 1]}),
        ("slip", [0.6 * HALF, 0, 0, 0, 0, 0], {"slip": [1, 1]}),
    ],
)
def test_violation_detection(robot, case, delta_left, flagged):
    """Torques that produce a designed wrench (the rigid plant realises it exactly) are flagged."""
    plant = RigidContactPlant(robot)
    fids = sole_ids(robot)
    F_bal, _ = static_forces(plant.model, robot.q0, fids)
    F, tau = static_forces(
        plant.model, robot.q0, fids, F_bal + internal_pair(plant.model, robot.q0, fids, delta_left)
    )
    s = plant.step(tau)
    assert np.abs(s.F_sole - F).max() < 1e-6, case
    want = {k: np.array(flagged.get(k, [0, 0]), bool) for k in VIOLATION_KEYS}
    exp = expected_flags(F, robot.structure.contacts[0])  # both soles: the same model
    for k in VIOLATION_KEYS:
        assert np.array_equal(exp[k], want[k]), f"{case}: the designed wrench does not test {k}"
        assert np.array_equal(s.violations[k], want[k]), f"{case}: {k} flags {s.violations[k]}"
    assert s.violated == any(want[k].any() for k in ("lift_off", "slip", "cop_outside")), case
    if case == "lift":
        assert np.isnan(s.cop_sole[0]).all() and np.isnan(s.cop_world[0]).all()
        assert np.isfinite(s.cop_sole[1]).all()


def test_viscous_and_coulomb_friction_match_linearly_implicit_reference(robot):
    b, c = 1.5, 2.0
    plant = RigidContactPlant(robot, viscous_friction=b, coulomb_friction=c)
    rng = np.random.default_rng(7)
    q, v = random_state(robot, rng, dq=0.05, dv=0.3)
    plant.reset(q, v)
    tau = 10.0 * rng.standard_normal(robot.n)
    s = plant.step(tau)
    vs, h = plant.coulomb_velocity, plant.dt
    dth = v[6:]
    tau_f = -b * dth - c * np.tanh(dth / vs)
    D = b + c / vs / np.cosh(dth / vs) ** 2  # −∂τ_f/∂θ̇
    np.testing.assert_allclose(s.tau_friction, tau_f, atol=1e-12)
    ddq, F = kkt_reference(
        plant.model,
        q,
        v,
        np.concatenate([np.zeros(6), tau + tau_f]),
        sole_ids(robot),
        plant.contact_placements,
        *plant.baumgarte,
        extra_armature=np.concatenate([np.zeros(6), h * D]),
    )
    assert np.abs(s.ddq - ddq).max() < 1e-6
    assert np.abs(s.F_sole - F).max() < 1e-6
    # The plant's model keeps its physical armature outside step() (energy uses it).
    np.testing.assert_array_equal(plant.model.armature, robot.model.armature)


def test_stiff_coulomb_friction_is_stable_and_brings_joints_to_rest(robot):
    """C = 5 Nm with v_s = 0.01 rad/s on 0.1 kg m² of armature: h c / (v_s I) = 5 > 2, so an
    explicit Euler step would chatter around θ̇ = 0 (at ≈ h c / I ≈ 0.05 rad/s, measured 0.025);
    the linearly implicit step brings the joints to rest (measured 0.003 rad/s after 0.3 s)."""
    plant = RigidContactPlant(robot, coulomb_friction=5.0)
    _, tau = hold_torques(plant, robot)
    rng = np.random.default_rng(3)
    v0 = np.concatenate([np.zeros(6), 0.5 * rng.standard_normal(robot.n)])
    plant.reset(robot.q0, v0)
    E = [sum(plant.energy())]
    for _ in range(300):
        plant.step(tau)
        E.append(sum(plant.energy()))
    assert np.abs(plant.v[6:]).max() < 0.01
    assert E[-1] < E[0]
    assert np.abs(plant.drift()[:, :3]).max() < 1e-4


def test_viscous_friction_damps_a_joint(robot):
    finals = {}
    for b in (0.0, 5.0):
        plant = RigidContactPlant(robot, viscous_friction=b)
        _, tau = hold_torques(plant, robot)
        v0 = np.zeros(robot.nv)
        v0[6 + robot.joint_names.index("arm_left_4_joint")] = 1.0
        plant.reset(robot.q0, v0)
        for _ in range(100):
            plant.step(tau)
        finals[b] = sum(plant.energy())
    assert finals[5.0] < finals[0.0] - 0.01


def test_mass_scale(robot):
    nominal_mass = robot.mass
    plant = RigidContactPlant(robot, mass_scale=1.2)
    assert plant.mass == pytest.approx(1.2 * nominal_mass)
    assert robot.mass == pytest.approx(nominal_mass), "the controller's model must stay nominal"
    # The plant's own equilibrium torques hold it with 1.2 × the weight on the soles ...
    F, tau = hold_torques(plant, robot)
    s = plant.step(tau)
    assert s.F_world[:, 2].sum() == pytest.approx(1.2 * nominal_mass * 9.81, rel=1e-9)
    assert np.abs(s.ddq).max() < 1e-6
    # ... while the nominal torques do not.
    _, tau_nominal = static_forces(robot.model, robot.q0, sole_ids(robot))
    plant.reset(robot.q0)
    assert np.abs(plant.step(tau_nominal).ddq).max() > 1e-2
    # A dict scales one body; a link name selects the body of its joint (merged links included).
    j = robot.model.getJointId("arm_left_7_joint")
    m7 = robot.model.inertias[j].mass
    for key in ("arm_left_7_joint", "gripper_left_base_link"):
        p = RigidContactPlant(robot, mass_scale={key: 2.0})
        assert p.mass == pytest.approx(nominal_mass + m7), key
        assert p.model.inertias[j].inertia == pytest.approx(2.0 * robot.model.inertias[j].inertia)
    with pytest.raises(PlantError, match="neither a joint nor a link"):
        RigidContactPlant(robot, mass_scale={"no_such_link": 2.0})
    with pytest.raises(PlantError, match="second time"):
        RigidContactPlant(robot, mass_scale={"arm_left_7_joint": 2, "gripper_left_base_link": 2})
    for bad in (0.0, 1e-300, 1e4):
        with pytest.raises(PlantError, match=r"in \[0.001, 1000\]"):
            RigidContactPlant(robot, mass_scale=bad)
    with pytest.raises(PlantError, match="within ±0.5 m"):
        RigidContactPlant(robot, com_offset=(1e300, 0, 0))


@pytest.mark.parametrize(
    "friction", [[0.5], np.array([0.5, 0.6]), 1 + 0j, object(), 10**400, "0.5", True, 0.0]
)
def test_rigid_friction_is_a_positive_number(robot, friction):
    with pytest.raises(PlantError, match="friction"):
        RigidContactPlant(robot, friction=friction)


@pytest.mark.parametrize(
    "external, words",
    [
        ({"torso_2_link": [10**400, 0, 0, 0, 0, 0]}, "finite (6,) wrench"),
        ({"torso_2_link": ["1"] * 6}, "text"),
        ({"torso_2_link": [1j, 0, 0, 0, 0, 0]}, "complex"),
        ({"universe": [1, 0, 0, 0, 0, 0]}, "fixed to the world"),
        ({True: [1, 0, 0, 0, 0, 0]}, "is not in the model"),
    ],
)
def test_rigid_external_wrenches_refused(robot, external, words):
    plant = RigidContactPlant(robot)
    with pytest.raises(PlantError, match=re.escape(words)):
        plant.step(np.zeros(robot.n), external)


def test_bad_input_raises_and_leaves_state_unchanged(robot):
    plant = RigidContactPlant(robot)
    _, tau = hold_torques(plant, robot)
    for _ in range(3):
        plant.step(tau)
    q, v, t = plant.q, plant.v, plant.t
    bad = tau.copy()
    bad[5] = np.nan
    cases = [
        (bad, None, "NaN"),
        (np.full(robot.n, np.inf), None, "NaN/Inf"),
        (tau[:-1], None, "shape"),
        (tau, {HAND: [0, 0, np.nan, 0, 0, 0]}, "finite"),
        (tau, {HAND: [0, 0, 1]}, r"\(6,\)"),
        (tau, {"gripper_left_bse_link": np.zeros(6)}, "did you mean"),
        (tau, [0, 0, 0, 0, 0, 0], "mapping"),
    ]
    for tau_i, ext, msg in cases:
        with pytest.raises(PlantError, match=msg):
            plant.step(tau_i, external=ext)
        assert np.array_equal(plant.q, q) and np.array_equal(plant.v, v) and plant.t == t, msg
    with pytest.raises(PlantError, match="NaN"):
        plant.reset(np.full(robot.nq, np.nan))
    with pytest.raises(PlantError, match="length"):
        plant.reset(robot.q0, np.zeros(3))
    assert np.array_equal(plant.q, q) and plant.t == t
    with pytest.raises(
        PlantError,
        match="'no_foot' is not a contact of the model 'talos': use one of sole_l, sole_r",
    ):
        RigidContactPlant(robot, contacts=["sole_l", "no_foot"])
    for bad in ("sole_l", [], ["sole_l", "sole_l"], [1]):
        with pytest.raises(PlantError, match="contacts"):
            RigidContactPlant(robot, contacts=bad)
    with pytest.raises(PlantError, match="unstable"):
        RigidContactPlant(robot, baumgarte=(1e7, 1e4))


def test_state_accessors_are_copies_and_reset_fixes_the_contacts(robot):
    plant = RigidContactPlant(robot)
    q = plant.q
    q[0] += 1.0
    assert not np.array_equal(plant.q, q)
    rng = np.random.default_rng(11)
    q1, v1 = random_state(robot, rng)
    plant.reset(q1, v1)
    assert plant.t == 0.0
    np.testing.assert_array_equal(plant.v, v1)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q1)
    for X, fid in zip(plant.contact_placements, sole_ids(robot)):
        assert X.isApprox(data.oMf[fid])
    assert np.abs(plant.drift()).max() < 1e-12
    J = plant.contact_jacobian()
    assert J.shape == (12, robot.nv)
    J_l = pin.computeFrameJacobian(robot.model, data, q1, sole_ids(robot)[0], LOCAL)
    np.testing.assert_allclose(J[:6], J_l, atol=1e-12)


def test_report_fields_are_each_steps_own_and_match_when_read_late(robot):
    """cop_sole, violations, drift, tau_friction, at_limit and tau_limit are derived on first read
    from the step's stored data: read after more steps they equal the values read at once (a twin
    plant), and they agree with the eagerly filled fields and with the kinematics at the step's
    start. The elbow starts past its limit, leaving it: the stop acts in the first steps only."""
    rng = np.random.default_rng(5)
    a, b = (RigidContactPlant(robot, viscous_friction=0.5) for _ in range(2))
    q, v = random_state(robot, rng, dq=0.05, dv=0.3)
    j = robot.joint_names.index(ELBOW)
    q[7 + j], v[6 + j] = a.upper_limit[j] + 0.002, -0.5
    a.reset(q, v)
    b.reset(q, v)
    tau = 10.0 * rng.standard_normal(robot.n)
    data = robot.model.createData()
    now, late, starts = [], [], []
    for _ in range(5):
        starts.append(a.q)
        s = a.step(tau)
        now.append(
            {
                k: np.copy(getattr(s, k))
                for k in (
                    "F_sole",
                    "F_world",
                    "cop_world",
                    "cop_sole",
                    "drift",
                    "tau_friction",
                    "ddq",
                    "at_limit",
                    "tau_limit",
                )
            }
            | {"violations": {k: f.copy() for k, f in s.violations.items()}}
        )
        late.append(b.step(tau))
    for k, (want, s, q0) in enumerate(zip(now, late, starts)):
        for key, val in want.items():
            if key == "violations":
                assert set(s.violations) == set(VIOLATION_KEYS)
                for flag in VIOLATION_KEYS:
                    assert np.array_equal(s.violations[flag], val[flag]), (k, flag)
            else:
                np.testing.assert_array_equal(getattr(s, key), val, err_msg=f"step {k}: {key}")
        F = s.F_sole
        np.testing.assert_array_equal(
            s.cop_sole, np.column_stack([-F[:, 4] / F[:, 2], F[:, 3] / F[:, 2]])
        )
        pin.framesForwardKinematics(robot.model, data, q0)
        for i, fid in enumerate(sole_ids(robot)):
            X = data.oMf[fid]
            np.testing.assert_allclose(
                s.cop_world[i], X.act(np.array([*s.cop_sole[i], 0.0])), atol=1e-12
            )
            np.testing.assert_allclose(
                s.F_world[i],
                np.concatenate([X.rotation @ F[i, :3], X.rotation @ F[i, 3:]]),
                atol=1e-9,
            )
        np.testing.assert_allclose(s.drift, a.drift(q0), atol=1e-14)
        assert s.violated == any(s.violations[f].any() for f in ("lift_off", "slip", "cop_outside"))
    assert now[0]["at_limit"][j] and now[0]["tau_limit"][j] < 0, "the stop acts at first"
    assert not now[-1]["at_limit"].any() and not now[-1]["tau_limit"].any(), "and then not"


# --------------------------------------------------------------------------- joint limits


def beyond(plant, j, e):
    """θ_j with the signed penetration ``e`` (> 0: past the upper limit, < 0: the lower one)."""
    return (plant.upper_limit[j] if e > 0 else plant.lower_limit[j]) + e


class Posture:
    """Holds every joint but ``j`` at ``q`` with ``τ_hold(q) + Kp (θ_ref − θ) − Kd θ̇``; joint
    ``j`` gets ``τ_hold,j + extra`` (constant). Constant torques and springs are conservative:
    ``E = T + V − τ_holdᵀ θ − extra θ_j + ½ Σ Kp (θ − θ_ref)² + ½ Σ k e²`` (stops incl.) can only
    fall through the damping, up to the integration error."""

    def __init__(self, plant, robot, q, j, kp=300.0, kd=10.0):
        self.plant, self.j, self.theta_ref = plant, j, q[7:].copy()
        self.tau0 = static_forces(plant.model, q, sole_ids(robot))[1]
        self.kp, self.kd = np.full(robot.n, kp), np.full(robot.n, kd)
        self.kp[j] = self.kd[j] = 0.0
        self.extra = 0.0

    def tau(self):
        p = self.plant
        tau = self.tau0 + self.kp * (self.theta_ref - p.q[7:]) - self.kd * p.v[6:]
        tau[self.j] += self.extra
        return tau

    def energy(self):
        p = self.plant
        T, V = p.energy()
        th = p.q[7:]
        return (
            T
            + V
            - self.tau0 @ th
            - self.extra * th[self.j]
            + 0.5 * self.kp @ (th - self.theta_ref) ** 2
            + p.limit_energy()
        )

    def run(self, steps):
        """(E (steps + 1,), θ_j, θ̇_j (steps,) after each step, the PlantSteps)."""
        E, th, dth, out = [self.energy()], [], [], []
        for _ in range(steps):
            out.append(self.plant.step(self.tau()))
            E.append(self.energy())
            th.append(self.plant.q[7 + self.j])
            dth.append(self.plant.v[6 + self.j])
        return np.array(E), np.array(th), np.array(dth), out


def test_joint_limit_torque_matches_linearly_implicit_reference(robot):
    """Three joints past a limit: moving further in (damper on), moving back (off), at rest (off);
    with friction, so both add to the armature. The step equals the dense KKT solve with
    ``τ − k e − d⁺ θ̇`` and ``h (D + d⁺)`` on the armature; the report gives ``−k e − d⁺ θ̇⁺``."""
    b = 1.0
    plant = RigidContactPlant(robot, viscous_friction=b)
    names = robot.joint_names
    cases = {  # joint: (signed penetration [rad], θ̇ [rad/s])
        ELBOW: (0.01, 0.5),
        "arm_left_2_joint": (-0.005, 0.3),
        "arm_right_4_joint": (0.003, 0.0),
    }
    rng = np.random.default_rng(13)
    q, v = random_state(robot, rng, dq=0.02, dv=0.1)
    idx = np.array([names.index(n) for n in cases])
    for j, (e, dth) in zip(idx, cases.values()):
        q[7 + j], v[6 + j] = beyond(plant, j, e), dth
    plant.reset(q, v)
    e = np.array([c[0] for c in cases.values()])
    k, d = plant.limit_stiffness[idx], plant.limit_damping[idx]
    assert plant.limit_energy() == pytest.approx(0.5 * k @ e**2, rel=1e-12)
    tau = 5.0 * rng.standard_normal(robot.n)
    s = plant.step(tau)
    h, dth = plant.h, v[6:]
    d_on = np.where(e * dth[idx] > 0, d, 0.0)
    np.testing.assert_array_equal(d_on > 0, [True, False, False])
    tau_lim = np.zeros(robot.n)
    tau_lim[idx] = -k * e - d_on * dth[idx]  # explicit part
    extra = np.zeros(robot.nv)
    extra[6:] = h * b
    extra[6 + idx] += h * d_on
    tau_full = np.concatenate([np.zeros(6), tau - b * dth + tau_lim])
    ddq, F = kkt_reference(
        plant.model,
        q,
        v,
        tau_full,
        sole_ids(robot),
        plant.contact_placements,
        *plant.baumgarte,
        extra_armature=extra,
    )
    assert np.abs(s.ddq - ddq).max() < 1e-6
    assert np.abs(s.F_sole - F).max() < 1e-6
    want = tau_lim.copy()
    want[idx] -= d_on * h * ddq[6 + idx]  # the implicit damper acts with θ̇⁺ = θ̇ + h θ̈
    np.testing.assert_allclose(s.tau_limit, want, atol=1e-9)
    assert s.tau_limit[idx[0]] < 0 and s.tau_limit[idx[1]] > 0, "a stop pushes the joint back"
    np.testing.assert_array_equal(np.flatnonzero(s.at_limit), np.sort(idx))
    np.testing.assert_array_equal(plant.model.armature, robot.model.armature)
    # Gains of the docstring: ω h = 0.2 at I_min = 1 / (M⁻¹)_jj, critical at M_jj (armature incl.).
    M = mass_matrix(plant.model, plant.model.createData(), robot.q0)
    I_min, M_jj = 1.0 / np.diag(np.linalg.inv(M))[6:], np.diag(M)[6:]
    np.testing.assert_allclose(plant.limit_stiffness, I_min * (0.2 / h) ** 2, rtol=1e-12)
    np.testing.assert_allclose(
        plant.limit_damping, 2 * np.sqrt(plant.limit_stiffness * M_jj), rtol=1e-12
    )


def test_constant_torque_stops_at_the_limit_and_the_release_gains_no_energy(robot):
    """The elbow, 0.05 rad inside its upper limit, driven by +5 Nm (the rest held by a posture PD).

    Measured: it hits the stop at 1.2 rad/s, penetrates 2.4 mrad and rests 0.40 mrad beyond the
    limit with τ_lim = −4.51 Nm (5 Nm less the gravity change); E never exceeds its start. With
    the 5 Nm removed the stop pushes the elbow back 0.09 rad and E never exceeds its value at the
    release. Without stops the same torque swings the elbow through the limit."""
    j = robot.joint_names.index(ELBOW)
    plant = RigidContactPlant(robot)
    hi, k = plant.upper_limit[j], plant.limit_stiffness[j]
    q = robot.q0.copy()
    q[7 + j] = hi - 0.05
    plant.reset(q)
    pd = Posture(plant, robot, q, j)
    pd.extra = 5.0
    E, th, dth, steps = pd.run(600)
    hit = next(i for i, s in enumerate(steps) if s.at_limit[j])
    v_hit = dth[hit - 1]
    assert 0.5 < v_hit < 3.0, "the torque must drive the elbow into the stop"
    pen = th - hi
    assert pen.max() < 3.0 * v_hit * plant.h, f"penetration {pen.max():.4g} rad"  # ≈ 2 θ̇ h + τ/k
    s = steps[-1]
    assert abs(dth[-1]) < 1e-3, "the elbow comes to rest at the stop"
    assert 0 < pen[-1] < 1e-3
    assert s.at_limit[j] and s.at_limit.sum() == 1
    assert s.tau_limit[j] == pytest.approx(-k * pen[-1], rel=1e-2)  # at rest: the spring alone
    assert -5.0 * 1.2 < s.tau_limit[j] < -5.0 * 0.8
    # No energy from the stop beyond the entry step's ½ k (θ̇ h)² (see _limit_gains).
    assert (E - E[0]).max() <= 0.5 * k * (v_hit * plant.h) ** 2
    pd.extra = 0.0
    E, th, dth, steps = pd.run(600)
    assert (E - E[0]).max() < 1e-9, "the released elbow leaves with no more energy than it had"
    assert th[-1] < hi - 0.01 and not steps[-1].at_limit.any()
    np.testing.assert_array_equal(plant.model.armature, robot.model.armature)
    # joint_limits=False: the old plant, no stops.
    free = RigidContactPlant(robot, joint_limits=False)
    free.reset(q)
    pd = Posture(free, robot, q, j)
    pd.extra = 5.0
    _, th, _, steps = pd.run(600)
    assert th.max() > hi + 0.3, "without stops the elbow swings through its limit"
    assert not any(s.at_limit.any() or s.tau_limit.any() for s in steps)
    assert free.limit_energy() == 0.0


def test_impact_on_a_stop_is_shallow_and_dissipative(robot):
    """The elbow thrown at its upper stop at 3 rad/s. Measured: penetration 4.6 mrad (1.5 θ̇ h),
    rebound at 0.84 rad/s, E at most 0.005 J above its start at the entry step (bound ½ k (θ̇ h)²
    = 0.05 J), 1.8 J lower after 0.1 s; with 4 sub-steps the stop is 16x stiffer and penetrates
    1.1 mrad."""
    j = robot.joint_names.index(ELBOW)
    v0 = 3.0
    pens = {}
    for substeps in (1, 4):
        plant = RigidContactPlant(robot, substeps=substeps)
        hi, k = plant.upper_limit[j], plant.limit_stiffness[j]
        q = robot.q0.copy()
        q[7 + j] = hi - 0.05
        v = np.zeros(robot.nv)
        v[6 + j] = v0
        plant.reset(q, v)
        E, th, dth, steps = Posture(plant, robot, q, j).run(100)
        pens[substeps] = (th - hi).max()
        assert pens[substeps] < 2.0 * v0 * plant.h, f"substeps {substeps}: {pens[substeps]:.4g} rad"
        assert any(s.at_limit[j] for s in steps)
        assert -dth.min() < 0.5 * v0, "the stop absorbs most of the impact"
        assert (E - E[0]).max() <= 0.5 * k * (v0 * plant.h) ** 2
        assert E[-1] < E[0] - 1.0
    assert pens[4] < 0.35 * pens[1]


def test_inside_the_limits_the_stops_change_nothing(robot):
    """joint_limits=True and False give bit-identical steps while no joint reaches a limit."""
    rng = np.random.default_rng(17)
    q, v = random_state(robot, rng, dq=0.05, dv=0.3)
    plants = [
        RigidContactPlant(robot, joint_limits=on, viscous_friction=0.5) for on in (True, False)
    ]
    _, tau = hold_torques(plants[0], robot)
    for p in plants:
        p.reset(q, v)
    for _ in range(100):
        a, b = (p.step(tau) for p in plants)
        assert not a.at_limit.any() and not a.tau_limit.any()
        np.testing.assert_array_equal(a.ddq, b.ddq)
        np.testing.assert_array_equal(a.F_sole, b.F_sole)
    np.testing.assert_array_equal(plants[0].q, plants[1].q)
    np.testing.assert_array_equal(plants[0].v, plants[1].v)
    th = plants[0].q[7:]
    assert ((th > plants[0].lower_limit) & (th < plants[0].upper_limit)).all()


@pytest.mark.parametrize(
    "index, value, words", [(0, 1e300, "q is out of range"), (7, 1e3, "q is out of range")]
)
def test_reset_far_outside_the_controllers_limits_is_refused(robot, index, value, words):
    plant = RigidContactPlant(robot)
    q = robot.q0.copy()
    q[index] = value
    with pytest.raises(PlantError, match=words):
        plant.reset(q)
    with pytest.raises(PlantError, match="v is out of range"):
        plant.reset(robot.q0, np.full(robot.nv, 1e4))
