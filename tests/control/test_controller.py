"""The controller step: equilibrium, dynamic decoupling, soft constraints, safe fallbacks.

The checks use the plant (Pinocchio's rigid-contact constraint dynamics, independent of the
generated code) and the Pinocchio + NumPy reference implementation of the step.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from hierbal_cli.control import Controller, References
from hierbal_cli.control.reference import ReferenceController
from hierbal_cli.errors import ControllerError
from hierbal_cli.sim import RigidContactPlant

HIERARCHIES = ("int-over-com", "com-over-int", "hro")  # Talos's, the paper's three


@pytest.fixture(scope="module")
def controllers(robot, lib):
    return {
        (h, b): Controller(robot, h, backend=b, lib=lib)
        for h in HIERARCHIES
        for b in ("clarabel", "daqp")
    }


def base_residual(res, ctrl, q, v):
    """Base rows of u = g − Ξ F, eq. (11), from the step's own outputs."""
    st, out = ctrl.core(q, v, ctrl._last_refs)
    sl = ctrl._sl
    st_ = ctrl.structure
    Xi = out[sl["Xi_bal"]].reshape((ctrl.nv, st_.n_force), order="F")
    W = out[sl["W"]].reshape((ctrl.nv, st_.n_tasks), order="F")
    u = out[sl["g"]] - Xi @ res.F_bal - W @ res.s
    return np.abs(u[:6]).max()


@pytest.mark.parametrize("hierarchy", HIERARCHIES)
@pytest.mark.parametrize("backend", ("clarabel", "daqp"))
def test_equilibrium(robot, controllers, hierarchy, backend):
    ctrl = controllers[(hierarchy, backend)]
    q, v = robot.q0, np.zeros(robot.nv)
    refs = ctrl.references_at(q)
    ctrl._last_refs = refs
    res = ctrl.step(q, v, refs)
    assert res.status == "ok", res.message
    assert base_residual(res, ctrl, q, v) < 1e-8, "eq. (11) violated"
    plant = RigidContactPlant(robot)
    plant.reset(q)
    ps = plant.step(res.tau)
    # Pinocchio's rigid-contact dynamics: no acceleration, contact wrenches = F_bal.
    assert np.abs(ps.ddq).max() < 1e-6, f"ddq = {np.abs(ps.ddq).max():.2e}"
    assert np.abs(ps.F_world.reshape(-1) - res.F_bal).max() < 1e-6


def test_core_matches_reference(robot, controllers):
    """Task wrenches and projected columns of the generated core vs Pinocchio + NumPy (1e-9)."""
    rng = np.random.default_rng(11)
    for h in HIERARCHIES:
        ctrl = controllers[(h, "clarabel")]
        ref = ReferenceController(robot, h)
        for _ in range(5):
            q = pin.integrate(robot.model, robot.q0, 0.1 * rng.normal(size=robot.nv))
            v = 0.3 * rng.normal(size=robot.nv)
            refs = ctrl.references_at(
                pin.integrate(robot.model, robot.q0, 0.05 * rng.normal(size=robot.nv))
            )
            st, out = ctrl.core(q, v, refs)
            assert st == 0
            c = ref.core(q, v, refs)
            sl = ctrl._sl
            for key in ("F_t", "tau_pose", "u_null", "F_bal_d"):
                a, b = out[sl[key]], c[key]
                assert np.abs(a - b).max() <= 1e-9 * max(1.0, np.abs(b).max()), f"{key} ({h})"
            W = out[sl["W"]].reshape((robot.nv, robot.structure.n_tasks), order="F")
            assert np.abs(W - c["W"]).max() <= 1e-9 * max(1.0, np.abs(c["W"]).max()), f"W ({h})"


def accelerations(robot, ctrl, refs):
    plant = RigidContactPlant(robot)
    plant.reset(robot.q0)
    res = ctrl.step(robot.q0, np.zeros(robot.nv), refs)
    assert res.ok, res.message
    ddq = plant.step(res.tau).ddq
    _, J_t = (np.array(x) for x in ctrl.lib.task_jacobians(robot.q0))
    rows = robot.structure.task_row_slices()
    return J_t[rows["interaction"]] @ ddq, J_t[rows["com"]] @ ddq  # at v = 0 the J̇ v terms vanish


def test_decoupling(robot, lib):
    """A CoM-frame task wrench alone moves no hand (Int-over-CoM); a hand wrench alone moves no
    CoM frame (CoM-over-Int); HRO couples both ways (Table I)."""

    def com_only(ctrl):
        refs = ctrl.references_at(robot.q0)
        refs.com_pos[0] += 0.01
        refs.com_pos[2] -= 0.02
        return refs

    def hands_only(ctrl):
        refs = ctrl.references_at(robot.q0)
        refs.interaction_pos[:, 2] += 0.03
        refs.interaction_pos[0, 0] += 0.02
        return refs

    for h, make, moved, still in (
        ("int-over-com", com_only, 1, 0),
        ("com-over-int", hands_only, 0, 1),
    ):
        ctrl = Controller(robot, h, lib=lib)
        acc = accelerations(robot, ctrl, make(ctrl))
        assert np.linalg.norm(acc[moved]) > 1e-2, "the commanded task does not move"
        ratio = np.linalg.norm(acc[still]) / np.linalg.norm(acc[moved])
        assert ratio < 1e-8, f"{h}: higher level accelerated ({ratio:.2e} relative)"
    ctrl = Controller(robot, "hro", lib=lib)
    for make, moved, still in ((com_only, 1, 0), (hands_only, 0, 1)):
        acc = accelerations(robot, ctrl, make(ctrl))
        assert np.linalg.norm(acc[still]) / np.linalg.norm(acc[moved]) > 1e-3, "HRO should couple"


def test_large_hand_request_is_relaxed(robot, lib):
    """An unreachable hand target makes the QP give up the interaction wrench first (TOML order),
    with finite torques inside the limits."""
    for backend in ("clarabel", "daqp"):
        ctrl = Controller(robot, "int-over-com", backend=backend, lib=lib)
        refs = ctrl.references_at(robot.q0)
        refs.interaction_pos[:, 0] += 0.8  # 480 N per hand: far beyond the arms' torques
        res = ctrl.step(robot.q0, np.zeros(robot.nv), refs)
        assert res.status == "relaxed", res.message
        assert "interaction" in res.relaxed and "com" not in res.relaxed
        assert np.isfinite(res.tau).all()
        assert np.all(np.abs(res.tau) <= robot.tau_max * (1 + 1e-6))


def test_cut_torque_limits_relax_in_order(robot, lib):
    """A cut elbow limit between what gravity and what gravity + the hand wrench need: the
    interaction wrench is scaled down (first in the TOML order), the others kept."""
    from hierbal_cli.qp import QPParams

    tau_max = robot.tau_max.copy()
    j = robot.joint_names.index("arm_left_4_joint")
    tau_max[j] = 12.0  # gravity needs ~9.8 Nm at the stance
    ctrl = Controller(
        robot, "int-over-com", lib=lib, qp_params=QPParams.from_robot(robot, tau_max=tau_max)
    )
    refs = ctrl.references_at(robot.q0)
    refs.interaction_pos[0, 2] += 0.1  # 60 N up at the left hand: ~18 Nm more at the elbow
    res = ctrl.step(robot.q0, np.zeros(robot.nv), refs)
    assert res.status == "relaxed", res.message
    # interior-point noise on the untouched tasks stays below 1e-3
    assert res.relaxed["interaction"] > 0.5 and all(
        d < 1e-3 for k, d in res.relaxed.items() if k != "interaction"
    )
    assert 0.0 < res.s[0] < 1.0 and res.s[1] == pytest.approx(1.0, abs=1e-3)
    assert abs(res.tau[j]) <= 12.0 * (1 + 1e-6)

    tau_max[j] = 5.0  # below what gravity alone needs: infeasible even with every task given up
    ctrl = Controller(
        robot, "int-over-com", lib=lib, qp_params=QPParams.from_robot(robot, tau_max=tau_max)
    )
    res = ctrl.step(robot.q0, np.zeros(robot.nv), ctrl.references_at(robot.q0))
    # The elbow is a joint F_bal cannot reach: its limit is released, the balance kept, the elbow
    # torque saturated at the actuator (the arm gives way).
    assert res.status == "saturated" and res.saturated, res.message
    assert res.s[1] == pytest.approx(1.0, abs=1e-3)
    assert abs(res.tau[j]) == pytest.approx(5.0) and np.all(np.abs(res.tau) <= tau_max * (1 + 1e-9))


def test_infeasible_balance_is_recovered(robot, lib):
    """A stance no contact wrench can hold (soles tilted by 0.9 rad under the base): no distribution
    satisfies eq. (11) inside the contact model; the recovery QP keeps the contact model and the
    torque limits and reports how much it misses eq. (11)."""
    ctrl = Controller(robot, "int-over-com", lib=lib)
    q = robot.q0.copy()
    for side in ("left", "right"):
        q[7 + robot.joint_names.index(f"leg_{side}_3_joint")] -= (
            0.9  # hips flexed: soles tilted 0.9 rad
        )
    res = ctrl.step(q, np.zeros(robot.nv), ctrl.references_at(q))
    assert res.status == "recovered" and "missed by" in res.message, res.message
    assert np.isfinite(res.tau).all() and np.all(np.abs(res.tau) <= robot.tau_max * (1 + 1e-9))


def test_nan_state_holds_last_torque(robot, lib):
    ctrl = Controller(robot, "com-over-int", lib=lib)
    refs = ctrl.references_at(robot.q0)
    good = ctrl.step(robot.q0, np.zeros(robot.nv), refs)
    q = robot.q0.copy()
    q[10] = np.nan
    bad = ctrl.step(q, np.zeros(robot.nv), refs)
    assert bad.status == "bad_input" and np.array_equal(bad.tau, good.tau)
    refs.com_pos[0] = np.inf
    bad = ctrl.step(robot.q0, np.zeros(robot.nv), refs)
    assert bad.status == "bad_input" and np.isfinite(bad.tau).all()


def test_singular_hierarchy_falls_back(robot, lib):
    """Below cond_min the step uses the non-projected mapping, reported, finite."""
    q = robot.q0.copy()
    for nm in ("arm_left_4_joint", "arm_right_4_joint", "arm_left_2_joint", "arm_right_2_joint"):
        q[7 + robot.joint_names.index(nm)] = 0.0  # arms stretched: near-singular hands
    ctrl = Controller(robot, "int-over-com", lib=lib, cond_min=1e-3)
    res = ctrl.step(q, np.zeros(robot.nv), ctrl.references_at(q))
    assert res.status == "singular" and "singular" in res.message
    assert np.isfinite(res.tau).all() and res.cond_G < 1e-3


@pytest.mark.parametrize("backend", ["embedded", "daqp"])
def test_bad_inputs(robot, lib, backend):
    with pytest.raises(ControllerError, match="unknown hierarchy"):
        Controller(robot, "sideways", lib=lib)
    ctrl = Controller(robot, "hro", lib=lib, backend=backend)
    refs = ctrl.references_at(robot.q0)
    good = ctrl.step(robot.q0, np.zeros(robot.nv), refs)
    for q, v, r in (
        (robot.q0[:-1], np.zeros(robot.nv), refs),
        ("q", np.zeros(robot.nv), refs),
        (robot.q0, None, refs),
        (robot.q0, np.zeros(robot.nv), {"com_pos": 0}),
    ):
        res = ctrl.step(q, v, r)  # never raises: refused, the last torque held
        assert res.status == "bad_input" and "holding the last torque" in res.message
        assert np.array_equal(res.tau, good.tau) and np.all(np.isfinite(res.tau))
    assert "expected q" in ctrl.step(robot.q0[:-1], np.zeros(robot.nv), refs).message
    with pytest.raises(ControllerError, match="shape"):
        refs.com_pos = np.zeros(4)
    bad = {"interaction": {"K": [1.0, -1.0, 1.0]}}
    with pytest.raises(
        ControllerError, match=r"interaction_K\[1\] .* = -1 is outside \(0, 1e\+06\] N/m"
    ):
        Controller(robot, "hro", lib=lib, gains=bad)
    with pytest.raises(
        ControllerError,
        match="gains for unknown task 'hands': the model's tasks are interaction, com, posture",
    ):
        Controller(robot, "hro", lib=lib, gains={"hands": {"K": 1.0}})
    with pytest.raises(ControllerError, match="a posture task has K, D"):
        Controller(robot, "hro", lib=lib, gains={"posture": {"L": 1.0}})


def test_references_are_one_buffer(robot, lib):
    ctrl = Controller(robot, "int-over-com", lib=lib)
    refs = ctrl.references_at(robot.q0)
    r2 = refs.copy()
    r2.com_pos[2] += 1.0
    assert refs.com_pos[2] != r2.com_pos[2]
    assert refs.layout() == ctrl._ref_off
    assert isinstance(refs, References) and refs.F_bal_d is None


def test_references_copy_and_controllers_do_not_share_outputs(robot, lib):
    import copy
    import pickle

    a = Controller(robot, "int-over-com", lib=lib, backend="daqp")
    b = Controller(robot, "hro", lib=lib, backend="daqp")
    refs = a.references_at(robot.q0)
    r2 = copy.deepcopy(refs)
    r2.com_pos[2] += 0.05
    res = a.step(robot.q0, np.zeros(robot.nv), r2)
    e_com = res.e_t[robot.structure.task_row_slices()["com"]]
    assert e_com[2] == pytest.approx(-0.05), "a deep copy must drive the core with its own buffer"
    r3 = pickle.loads(pickle.dumps(r2))
    assert all(
        np.array_equal(getattr(r3, k), getattr(r2, k))
        for k in ("interaction_pos", "com_pos", "posture_theta_d")
    )
    assert r3.F_bal_d is None
    q = robot.q0.copy()
    q[3] = np.nan
    b.step(robot.q0, np.zeros(robot.nv), b.references_at(robot.q0))
    bad = a.step(q, np.zeros(robot.nv), r2)
    assert bad.status == "bad_input"
    assert np.array_equal(bad.tau, res.tau), "a refused input holds a's own last torque"
    assert not np.any(bad.x_com), "a refused input reports no outputs (not b's)"
    with pytest.raises(ValueError):
        a.params[0] = 1.0  # read-only: use set_gains
    with pytest.raises(ControllerError, match="shape"):
        a.core(robot.q0, np.zeros(robot.nv), np.zeros(3))


def test_zero_quaternion_is_bad_input(robot, lib):
    ctrl = Controller(robot, "com-over-int", lib=lib)
    refs = ctrl.references_at(robot.q0)
    refs.com_quat = np.zeros(4)
    assert ctrl.step(robot.q0, np.zeros(robot.nv), refs).status == "bad_input"


def test_task_wrenches_are_gradients_of_their_potentials(robot, lib):
    """F^K of each level equals ∂V/∂x: Jᵀ F^K against central differences of V on the manifold,
    with anisotropic gains and large orientation errors (2 rad) to catch frame and sign errors.
    Tolerance 1e-6 relative: truncation O(eps²) and round-off O(1e-16/eps) at eps = 1e-6."""
    from hierbal_cli.control.rotations import axis_angle_to_rot, quat_to_rot, rot_to_quat

    ctrl = Controller(robot, "int-over-com", lib=lib)
    ctrl.set_gains(
        {
            "interaction": {"K": [600.0, 300.0, 100.0], "D": 1.0, "L": [10.0, 4.0, 1.0], "B": 1.0},
            "com": {"K": [1000.0, 500.0, 200.0], "D": 1.0, "L": [300.0, 100.0, 30.0], "B": 1.0},
            "posture": {"K": 10.0, "D": 1.0},
        }
    )
    with pytest.raises(
        ControllerError, match="posture.K"
    ):  # text is not a number, though NumPy would read it
        ctrl.set_gains({"posture": {"K": "10"}})
    rng = np.random.default_rng(0)
    q = pin.integrate(robot.model, robot.q0, 0.2 * rng.normal(size=robot.nv))
    refs = ctrl.references_at(robot.q0)
    axis = np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])
    refs.com_quat = rot_to_quat(axis_angle_to_rot(axis, 2.2) @ quat_to_rot(refs.com_quat))
    refs.interaction_quat[1] = rot_to_quat(
        axis_angle_to_rot([1, 0, 0], 2.0) @ quat_to_rot(refs.interaction_quat[1])
    )
    ref = ctrl.pack_references(refs).copy()
    sl = ctrl._sl
    zero_v = np.zeros(robot.nv)

    def core(qq):
        st, out = ctrl.core(qq, zero_v, ref)
        assert st == 0
        return out.copy()

    o = core(q)
    _, J_t = (np.array(x) for x in lib.task_jacobians(q))
    rows = robot.structure.task_row_slices()
    F_t = o[sl["F_t"]]
    grad = np.column_stack(
        [
            J_t[rows["interaction"]].T @ F_t[rows["interaction"]],
            J_t[rows["com"]].T @ F_t[rows["com"]],
            np.concatenate([np.zeros(6), o[sl["tau_pose"]]]),
        ]
    )
    eps = 1e-6
    fd = np.zeros_like(grad)
    for j in range(robot.nv):
        e = np.zeros(robot.nv)
        e[j] = eps
        fd[j] = (
            core(pin.integrate(robot.model, q, e))[sl["V"]]
            - core(pin.integrate(robot.model, q, -e))[sl["V"]]
        ) / (2 * eps)
    for k, name in enumerate(("interaction", "com", "posture")):
        err = np.abs(fd[:, k] - grad[:, k]).max() / np.abs(grad[:, k]).max()
        assert err < 1e-6, f"{name}: dV/dq differs from J^T F^K by {err:.2e}"


@pytest.mark.parametrize("backend", ["embedded", "daqp"])
def test_unreachable_target_gives_bounded_wrench_and_is_flagged(robot, lib, backend):
    """Beyond e_max the translational spring saturates: the wrench keeps its direction and is
    bounded by K e_max (the task's e_max in the TOML), the potential stays consistent (C¹), and
    the step flags the task (``sat``): an unreachable reference is not a silent ``ok``."""
    ctrl = Controller(robot, "int-over-com", lib=lib, backend=backend)
    hg = robot.structure.task("interaction")
    refs = ctrl.references_at(robot.q0)
    res = ctrl.step(robot.q0, np.zeros(robot.nv), refs)
    assert not res.sat.any()
    refs.interaction_pos[0] += np.array([2.0, 0.0, 0.0])  # 2 m away
    res = ctrl.step(robot.q0, np.zeros(robot.nv), refs)
    f = res.F_t[0:3]
    assert np.linalg.norm(f) == pytest.approx(hg.gains["K"][0] * hg.e_max, rel=1e-9)
    assert f[0] < 0 and abs(f[1]) < 1e-9 and abs(f[2]) < 1e-9
    assert res.sat.tolist() == [1.0, 0.0, 0.0]
    ref = ReferenceController(robot, "int-over-com")
    assert np.allclose(ref.core(robot.q0, np.zeros(robot.nv), refs)["F_t"], res.F_t, atol=1e-9)
    refs = ctrl.references_at(robot.q0)
    refs.com_pos[2] += 2.0  # the CoM 2 m up
    res = ctrl.step(robot.q0, np.zeros(robot.nv), refs)
    assert res.sat.tolist() == [0.0, 1.0, 0.0]
