"""The MuJoCo plant against Pinocchio's numerics and the rigid-contact plant on Talos.

Independent references: Pinocchio's kinematics, crba, nonLinearEffects and frame Jacobians
(never the plant's own conversions), MuJoCo's per-contact ``mj_contactForce`` (the plant reads a
net-force sensor), and the rigid plant. Randomness is seeded.

Tolerances, per quantity:

* Kinematics, M(q), CoM, free-flight dynamics: two exact double-precision implementations of the
  same rigid-body model agree to round-off (observed 1e-16 … 1e-12 relative); 1e-9 / 1e-8.
* Soft contacts against rigid ones: MuJoCo's contact constraint has impedance ``d₀ = 0.99``, so
  the contact accelerations answer a change of load with ≈ (1 − d₀) = 1 % of the unconstrained
  response (the rigid plant: 0). A torque step therefore gives accelerations within a few percent
  (observed 1.3 %; bound 3 (1 − d₀) = 3 %). At a settled state both plants are in equilibrium, so
  accelerations (observed 1e-5) and sole wrenches (observed 0.01 N) agree far below that.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from hierbal_cli.errors import PlantError
from hierbal_cli.model import load_model
from hierbal_cli.sim.mujoco_plant import FALL_REASONS, MujocoPlant
from hierbal_cli.sim.rigid import VIOLATION_KEYS, RigidContactPlant

LOCAL = pin.ReferenceFrame.LOCAL
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
HAND = "gripper_left_base_link"


@pytest.fixture(scope="module")
def robot():
    return load_model("talos")


@pytest.fixture(scope="module")
def plant(robot):
    return MujocoPlant(robot)


# --------------------------------------------------------------------------- references


def mass_matrix(model, q):
    """Pinocchio's M(q) incl. armature, symmetric (nv, nv)."""
    M = pin.crba(model, model.createData(), q)
    return np.triu(M) + np.triu(M, 1).T


def random_state(model, rng, base_height=1.0):
    """A random (q, v): base anywhere within ±1 m (z = base_height ± 0.3), any orientation,
    joints inside their URDF limits, velocities of order 1."""
    lo, hi = model.lowerPositionLimit.copy(), model.upperPositionLimit.copy()
    lo[:3], hi[:3] = (-1.0, -1.0, base_height - 0.3), (1.0, 1.0, base_height + 0.3)
    lo[3:7], hi[3:7] = -1.0, 1.0
    pin.seed(
        int(rng.integers(2**31))
    )  # pin.randomConfiguration draws from Pinocchio's own generator
    q = pin.randomConfiguration(model, lo, hi)
    v = rng.uniform(-1.0, 1.0, model.nv)
    return q, v


def holding_torque(robot, q):
    """Gravity compensation through the contacts at rest: the minimum-norm sole wrenches that
    satisfy the 6 base rows of ``g = J_cᵀ F``, and the joint torques ``τ = g_θ − J_θᵀ F``."""
    model = robot.model
    data = model.createData()
    g = pin.computeGeneralizedGravity(model, data, q).copy()
    fids = [robot.frame_ids["sole_l"], robot.frame_ids["sole_r"]]
    J = np.vstack([pin.computeFrameJacobian(model, data, q, f, LOCAL) for f in fids])  # (12, nv)
    F = np.linalg.pinv(J[:, :6].T) @ g[:6]
    return g[6:] - J[:, 6:].T @ F


class StandingPD:
    """τ = τ_hold(q0) + Kp (θ0 − θ) − Kd θ̇: a stiff posture, stable on flat feet (no balance)."""

    Kp, Kd = 1500.0, 30.0  # Nm/rad, Nms/rad; Kp above the squat mode's negative gravity stiffness

    def __init__(self, robot):
        self.theta0 = robot.q0[7:].copy()
        self.tau_hold = holding_torque(robot, robot.q0)

    def __call__(self, q, v):
        return self.tau_hold + self.Kp * (self.theta0 - q[7:]) - self.Kd * v[6:]


def settle(plant, robot, seconds):
    ctrl = StandingPD(robot)
    plant.reset(robot.q0)
    for _ in range(round(seconds / plant.dt)):
        res = plant.step(ctrl(plant.q, plant.v))
    return res


# --------------------------------------------------------------------------- model and mapping


def test_state_mapping_matches_pinocchio_poses_and_velocities(robot, plant):
    """Sole sites and hand bodies: MuJoCo pose and twist of mapped random states == Pinocchio's."""
    model, data = robot.model, robot.model.createData()
    m, d = plant.mj_model, mujoco.MjData(plant.mj_model)
    rng = np.random.default_rng(11)
    hand_body = m.body(HAND).id
    twist = np.empty(6)
    for case in range(10):
        q, v = random_state(model, rng)
        qpos, qvel = plant.to_mujoco(q, v)
        d.qpos[:], d.qvel[:] = qpos, qvel
        mujoco.mj_forward(m, d)
        pin.forwardKinematics(model, data, q, v)
        pin.updateFramePlacements(model, data)
        targets = [
            (robot.frame_ids[k], mujoco.mjtObj.mjOBJ_SITE, s, d.site_xpos, d.site_xmat)
            for k, s in zip(("sole_l", "sole_r"), plant.sole_site_ids)
        ]
        targets.append(
            (model.getFrameId(HAND), mujoco.mjtObj.mjOBJ_XBODY, hand_body, d.xpos, d.xmat)
        )
        for fid, objtype, oid, xpos, xmat in targets:
            oMf = data.oMf[fid]
            name = model.frames[fid].name
            assert np.abs(xpos[oid] - oMf.translation).max() < 1e-9, (case, name, "position")
            R = xmat[oid].reshape(3, 3)
            assert np.abs(R - oMf.rotation).max() < 1e-9, (case, name, "rotation")
            mujoco.mj_objectVelocity(m, d, objtype, oid, twist, 1)  # (ω, v) at the origin, local
            V = pin.getFrameVelocity(model, data, fid, LOCAL)
            assert np.abs(twist[3:] - V.linear).max() < 1e-9, (case, name, "linear velocity")
            assert np.abs(twist[:3] - V.angular).max() < 1e-9, (case, name, "angular velocity")
        q2, v2 = plant.from_mujoco(qpos, qvel)
        assert np.abs(q2 - q).max() < 1e-12 and np.abs(v2 - v).max() < 1e-12, case


def test_mass_matrix_com_and_energy_match_pinocchio(robot, plant):
    model = robot.model
    data = model.createData()
    assert abs(plant.mass - robot.mass) < 1e-9
    assert abs(float(plant.mj_model.body_mass.sum()) - robot.mass) < 1e-9
    rng = np.random.default_rng(5)
    m, d = plant.mj_model, mujoco.MjData(plant.mj_model)
    for case in range(5):
        q, v = random_state(model, rng)
        M = mass_matrix(model, q)
        err = np.abs(plant.mass_matrix(q) - M).max() / np.abs(M).max()
        assert err < 1e-8, (case, "M", err)
        d.qpos[:], _ = plant.to_mujoco(q)
        mujoco.mj_fwdPosition(m, d)
        c = pin.centerOfMass(model, data, q)
        assert np.abs(d.subtree_com[0] - c).max() < 1e-9, (case, "CoM")
    plant.reset(q, v)
    T, V = plant.energy()
    assert abs(T - 0.5 * v @ M @ v) < 1e-8 * max(1.0, T), "kinetic energy"
    assert abs(V + robot.mass * model.gravity.linear @ c) < 1e-8 * abs(V), "potential energy"


@pytest.mark.parametrize("mass_scale", [1.2, {"arm_left_4_link": 1.5, "leg_right_3_joint": 0.7}])
def test_mass_mismatch_matches_the_rigid_plant(robot, mass_scale):
    mj = MujocoPlant(robot, mass_scale=mass_scale)
    rigid = RigidContactPlant(robot, mass_scale=mass_scale)
    assert abs(mj.mass - rigid.mass) < 1e-9
    q, _ = random_state(robot.model, np.random.default_rng(2))
    M = mass_matrix(rigid.model, q)
    assert np.abs(mj.mass_matrix(q) - M).max() / np.abs(M).max() < 1e-8


def test_locked_joints_welded_at_their_stance_angle(robot, tmp_path):
    """Head and gripper locked at non-zero stance angles: same M(q) and CoM as Pinocchio."""
    toml = robot.config.toml_path.read_text().replace(
        "[stance.joints]\n",
        "[stance.joints]\nhead_1_joint = 0.4\nhead_2_joint = -0.7\ngripper_left_joint = -0.5\n",
    )
    path = tmp_path / "talos_locked.toml"
    path.write_text(toml)
    locked = load_model(path)
    plant = MujocoPlant(locked)  # the constructor checks mass and CoM at q0 to 1e-9
    q, _ = random_state(locked.model, np.random.default_rng(4))
    M = mass_matrix(locked.model, q)
    assert np.abs(plant.mass_matrix(q) - M).max() / np.abs(M).max() < 1e-8
    assert np.abs(plant.mass_matrix(q) - mass_matrix(robot.model, q)).max() > 1e-6  # it matters


def test_free_flight_dynamics_match_pinocchio(robot, plant):
    """In the air (no contact): ddq = M⁻¹ (Sᵀτ + J_extᵀ w − h(q, v)), all terms exercised —
    torque mapping, the external wrench moved to the body CoM, base velocity/acceleration frames."""
    model, data = robot.model, robot.model.createData()
    rng = np.random.default_rng(7)
    fid = model.getFrameId(HAND)
    for case in range(3):
        q = robot.q0.copy()
        q[2] += 1.0
        q[3:7] = pin.Quaternion(pin.rpy.rpyToMatrix(*rng.uniform(-0.3, 0.3, 3))).coeffs()
        q[7:] += rng.uniform(-0.1, 0.1, robot.n)  # inside the joint limits
        v = rng.uniform(-1.0, 1.0, model.nv)
        tau = rng.uniform(-0.5, 0.5, robot.n) * robot.tau_max  # inside the ctrlrange
        w = rng.uniform(-50.0, 50.0, 6)
        plant.reset(q, v)
        res = plant.step(tau, {HAND: w})
        assert plant.mj_data.ncon == 0
        J = pin.computeFrameJacobian(model, data, q, fid, LWA)
        rhs = np.concatenate([np.zeros(6), tau]) + J.T @ w - pin.nonLinearEffects(model, data, q, v)
        ddq = np.linalg.solve(mass_matrix(model, q), rhs)
        assert np.abs(res.ddq - ddq).max() < 1e-9 * np.abs(ddq).max(), case
        assert not res.violations["slip"].any() and res.violations["lift_off"].all()


def test_joint_friction_is_damping_plus_coulomb(robot):
    """Sliding joints (|θ̇| ≥ 0.2 rad/s, far above the 0.02 rad/s one step of friction removes):
    tau_f = −b θ̇ − c sign(θ̇), exact to the solver tolerance."""
    plant = MujocoPlant(robot, viscous_friction=0.5, coulomb_friction=2.0)
    rng = np.random.default_rng(8)
    q = robot.q0.copy()
    q[2] += 1.0
    theta_dot = rng.choice([-1.0, 1.0], robot.n) * rng.uniform(0.2, 1.0, robot.n)
    plant.reset(q, np.concatenate([np.zeros(6), theta_dot]))
    res = plant.step(np.zeros(robot.n))
    expected = -0.5 * theta_dot - 2.0 * np.sign(theta_dot)
    assert np.abs(res.tau_friction - expected).max() < 1e-6


# --------------------------------------------------------------------------- contacts


def test_sole_wrenches_equal_the_sum_of_contact_forces(robot, plant):
    """PlantStep wrenches (from MuJoCo's net-force sensor) == Σ mj_contactForce per sole box,
    rotated to world and taken about the sole origin; standing, they carry the weight."""
    res = settle(plant, robot, 0.2)
    m, d = plant.mj_model, plant.mj_data
    F = np.zeros((2, 6))
    f6 = np.empty(6)
    for i in range(d.ncon):
        con = d.contact[i]
        mujoco.mj_contactForce(m, d, i, f6)
        f_w = con.frame.reshape(3, 3).T @ f6[:3]  # frame rows: normal, tangents (world)
        for s, (gid, sid) in enumerate(zip(plant.sole_geom_ids, plant.sole_site_ids)):
            if gid in con.geom:
                f = f_w if con.geom[1] == gid else -f_w  # force of geom[0] on geom[1]
                F[s, :3] += f
                F[s, 3:] += np.cross(con.pos - d.site_xpos[sid], f)
    assert np.abs(res.F_world - F).max() < 1e-9
    for s, sid in enumerate(plant.sole_site_ids):
        R = d.site_xmat[sid].reshape(3, 3)
        assert np.abs(res.F_sole[s] - np.concatenate([R.T @ F[s, :3], R.T @ F[s, 3:]])).max() < 1e-9
    weight = -robot.mass * robot.model.gravity.linear[2]
    assert abs(res.F_world[:, 2].sum() - weight) < 1e-3 * weight
    (x0, x1), (y0, y1) = robot.structure.contacts[0].cop_x, robot.structure.contacts[0].cop_y
    cop = res.cop_sole
    assert np.all((x0 < cop[:, 0]) & (cop[:, 0] < x1) & (y0 < cop[:, 1]) & (cop[:, 1] < y1))
    assert not res.violated


def test_same_torque_same_acceleration_at_closed_contacts(robot, plant):
    """Both plants at MuJoCo's settled standing state: the settled torque gives the same (≈ 0)
    accelerations and sole wrenches; a random torque step gives the same acceleration change
    within 3 (1 − d₀) (module docstring)."""
    settle(plant, robot, 0.3)
    qs, vs = plant.q, plant.v
    ctrl = StandingPD(robot)
    tau1 = ctrl(qs, vs)
    dtau = np.random.default_rng(1).uniform(-5.0, 5.0, robot.n)
    rigid = RigidContactPlant(robot)
    out = {}
    for name, p in (("mujoco", plant), ("rigid", rigid)):
        steps = []
        for tau in (tau1, tau1 + dtau):
            p.reset(qs, vs)  # MuJoCo's contact forces are a function of the state: no memory
            steps.append(p.step(tau))
        out[name] = steps
    (mj0, mj1), (rg0, rg1) = out["mujoco"], out["rigid"]
    assert np.abs(mj0.ddq - rg0.ddq).max() < 1e-3  # observed 1e-5 rad/s², m/s²
    assert np.abs(mj0.F_sole[:, :3] - rg0.F_sole[:, :3]).max() < 0.1  # N, observed 0.01
    assert np.abs(mj0.F_sole[:, 3:] - rg0.F_sole[:, 3:]).max() < 0.05  # Nm
    d_mj, d_rg = mj1.ddq - mj0.ddq, rg1.ddq - rg0.ddq
    rel = np.linalg.norm(d_mj - d_rg) / np.linalg.norm(d_rg)
    assert rel < 3 * (1 - plant.solimp[0]), rel  # observed 0.013


def test_holding_torque_settles_to_rest(robot, plant):
    """The rigid plant's holding torque at q0 (ddq ≈ 0 there) alone, no feedback: after 0.1 s
    (20 contact time constants) MuJoCo's accelerations are small and the weight is carried as
    the rigid plant carries it. Not much longer: without feedback the stance is an inverted
    pendulum (observed: max |ddq| 1.2e-3 at 0.1 s, 3.8e-3 at 0.3 s)."""
    tau = holding_torque(robot, robot.q0)
    rigid = RigidContactPlant(robot)
    assert np.abs(rigid.step(tau).ddq).max() < 1e-6
    plant.reset(robot.q0)
    for _ in range(100):
        res = plant.step(tau)
    assert np.abs(res.ddq).max() < 1e-2  # observed 1.2e-3 rad/s²
    F_z_rigid = rigid.step(tau).F_sole[:, 2]
    assert np.abs(res.F_sole[:, 2] - F_z_rigid).max() < 0.5  # N of 443; observed 0.01


def test_stands_three_seconds_with_posture_pd(robot, plant):
    ctrl = StandingPD(robot)
    plant.reset(robot.q0)
    z0 = plant.q[2]
    for _ in range(3000):
        res = plant.step(ctrl(plant.q, plant.v))
        assert not res.violated, (plant.t, {k: v for k, v in res.violations.items() if v.any()})
    assert not plant.fell and plant.time_of_fall is None
    assert np.abs(res.drift[:, :3]).max() < 2e-5  # m: the rest penetration (5 µm), no creep
    assert np.abs(res.drift[:, :2]).max() < 1e-7  # m: no sliding (observed 1e-10)
    assert abs(plant.q[2] - z0) < 1e-4
    assert np.abs(plant.v).max() < 1e-2


@pytest.mark.parametrize("friction, slips", [(0.05, True), (0.4, False)])
def test_slip_when_the_push_exceeds_the_friction_cone(robot, friction, slips):
    """100 N horizontally at the base for 0.2 s needs |f_t| / f_n = 100 / 886 = 0.11: the feet
    slide on μ = 0.05 (slip flagged, soles displaced) and stick on the TOML's μ = 0.4."""
    plant = MujocoPlant(robot, friction=friction)
    ctrl = StandingPD(robot)
    plant.reset(robot.q0)
    slipped = False
    for _ in range(500):
        push = {"base_link": (100.0, 0, 0, 0, 0, 0)} if 0.1 <= plant.t < 0.3 else None
        slipped |= bool(plant.step(ctrl(plant.q, plant.v), push).violations["slip"].any())
    shift = np.abs(plant.drift()[:, 0]).max()  # m, along the push
    assert slipped == slips and not plant.fell
    assert (shift > 1e-4) if slips else (shift < 1e-6), shift  # observed 3.4e-4 / 1.7e-7


@pytest.mark.parametrize("posture", ["stiff", "limp"])
def test_push_topples_and_is_detected(robot, plant, posture):
    """1000 N at the base for 0.2 s (200 Ns, 2.2 m/s of CoM velocity) from t = 0.1 s, with the
    posture PD (the robot tips over as a rigid body) or zero torque (it also buckles): a fall
    with its time; stepping on after the fall does not raise."""
    ctrl = StandingPD(robot)
    plant.reset(robot.q0)
    zero = np.zeros(robot.n)
    for _ in range(1500):
        t = plant.t
        push = {"base_link": (1000.0, 0, 0, 0, 0, 0)} if 0.1 <= t < 0.3 else None
        tau = ctrl(plant.q, plant.v) if posture == "stiff" or t < 0.1 else zero
        plant.step(tau, push)
        if plant.fell:
            break
    assert plant.fell, posture
    assert 0.1 < plant.time_of_fall < 1.5
    assert plant.fall_reason in FALL_REASONS
    t_fall = plant.time_of_fall
    for _ in range(300):
        res = plant.step(zero)
    assert plant.fell and plant.time_of_fall == t_fall
    assert isinstance(res.violated, bool) and set(res.violations) == set(VIOLATION_KEYS)


# --------------------------------------------------------------------------- bad input


def test_nan_torque_raises_and_leaves_the_state_unchanged(robot, plant):
    settle(plant, robot, 0.02)
    q, v, t = plant.q, plant.v, plant.t
    tau = holding_torque(robot, robot.q0)
    tau[3] = math.nan
    with pytest.raises(PlantError, match="NaN.*leg_left_4_joint.*unchanged"):
        plant.step(tau)
    with pytest.raises(PlantError, match="shape"):
        plant.step(np.zeros(robot.n + 1))
    with pytest.raises(PlantError, match="finite"):
        plant.step(np.zeros(robot.n), {HAND: (0, 0, math.inf, 0, 0, 0)})
    with pytest.raises(PlantError, match="did you mean"):
        plant.step(np.zeros(robot.n), {"gripper_left_base_lnk": np.zeros(6)})
    assert np.array_equal(plant.q, q) and np.array_equal(plant.v, v) and plant.t == t
    plant.step(np.zeros(robot.n))  # still usable
    with pytest.raises(PlantError, match="substeps"):
        MujocoPlant(robot, substeps=0)


def test_sustained_airborne_foot_is_a_fall(robot):
    """Without gravity, lifted 0.5 m: neither height nor tilt changes, the soles never touch —
    the third criterion fires once a sole has had no contact for fall_airborne_time."""
    plant = MujocoPlant(robot)
    plant.mj_model.opt.gravity[:] = 0.0
    q = robot.q0.copy()
    q[2] += 0.5
    plant.reset(q)
    for _ in range(700):
        plant.step(np.zeros(robot.n))
    assert plant.fell and plant.fall_reason == "foot_airborne"
    assert plant.fall_airborne_time <= plant.time_of_fall <= plant.fall_airborne_time + 0.01
