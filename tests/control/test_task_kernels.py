"""The task kernels of eq. (7) against finite differences: a ``position3d`` task's force is the
gradient of its (saturated) spring potential plus its damping, an ``orientation3d`` task's moment
the gradient of the orientation potential ``V = 2 εᵀ L ε`` with respect to a rotation of the frame
in world axes, plus its damping; the rows of the stacked task Jacobian are the derivatives of the
frames' positions and orientations along the velocity coordinates."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from hierbal_cli.base.structure import Structure, Task
from hierbal_cli.control import References
from hierbal_cli.control.reference import orientation_wrench, task_wrench
from hierbal_cli.control.rotations import rot_to_quat
from hierbal_cli.model import load_model
from hierbal_codegen.model_values import stacked_jacobians

SEED = 20261224


def _spring_potential(K, e, e_max):
    n = np.sqrt(e @ (K * e))
    rho = e_max * np.sqrt(np.max(K))
    return 0.5 * n * n if (e_max <= 0 or n <= rho) else rho * (n - 0.5 * rho)


def _structure(*tasks: Task) -> Structure:
    return Structure((), (*tasks, Task("posture", "posture", gains={"K": (1.0,), "D": (1.0,)})), ())


@pytest.mark.parametrize("e_scale", [0.02, 0.5])  # inside and beyond e_max (saturated)
def test_position3d_force_is_the_spring_gradient_plus_damping(e_scale):
    rng = np.random.default_rng([SEED, int(1000 * e_scale)])
    K, D = np.array([200.0, 300.0, 400.0]), np.array([20.0, 10.0, 5.0])
    t = Task("elbow", "position3d", ("f",), ("elbow",), {"K": tuple(K), "D": tuple(D)}, 0.1)
    refs = References(_structure(t), 1)
    p_d = rng.normal(size=3)
    refs.elbow_pos = p_d
    refs.elbow_vel = rng.normal(size=3)
    refs.elbow_ff = rng.normal(size=3)
    p = p_d + e_scale * rng.normal(size=3)
    xd = rng.normal(size=3)
    F = task_wrench(t, [(p, np.eye(3))], xd, refs, t.e_max)
    h = 1e-6
    grad = np.array(
        [
            (
                _spring_potential(K, p + h * ei - p_d, 0.1)
                - _spring_potential(K, p - h * ei - p_d, 0.1)
            )
            / (2 * h)
            for ei in np.eye(3)
        ]
    )
    np.testing.assert_allclose(
        F, grad + D * (xd - refs.elbow_vel) + refs.elbow_ff, rtol=1e-7, atol=1e-7
    )


def test_orientation3d_moment_is_the_potential_gradient_plus_damping():
    rng = np.random.default_rng(SEED)
    pin.seed(SEED)
    L, B = np.array([100.0, 50.0, 30.0]), np.array([10.0, 5.0, 1.0])
    t = Task("torso", "orientation3d", ("f",), ("torso",), {"L": tuple(L), "B": tuple(B)})
    refs = References(_structure(t), 1)
    for _ in range(20):
        R_d = pin.SE3.Random().rotation
        R = pin.exp3(0.8 * rng.normal(size=3)) @ R_d
        refs.torso_quat = rot_to_quat(R_d)
        refs.torso_omega = rng.normal(size=3)
        xd = rng.normal(size=3)
        m = task_wrench(t, [(np.zeros(3), R)], xd, refs, 0.0)
        h = 1e-6
        grad = np.array(
            [
                (
                    orientation_wrench(pin.exp3(h * ei) @ R, R_d, L)[1]
                    - orientation_wrench(pin.exp3(-h * ei) @ R, R_d, L)[1]
                )
                / (2 * h)
                for ei in np.eye(3)
            ]
        )
        np.testing.assert_allclose(m, grad + B * (xd - refs.torso_omega), rtol=1e-6, atol=1e-6)


FOUR = Path(__file__).resolve().parents[1] / "models" / "talos_four.toml"


@pytest.fixture(scope="module")
def robot_four():
    return load_model(FOUR)


@pytest.mark.parametrize("which", ["talos", "talos_four"])
def test_task_rows_are_derivatives_of_the_frames(request, which):
    """The rows of the stacked Jacobians (the contacts' and the tasks': frame6d, com_frame on
    Talos; position3d, orientation3d and point contacts on the four-contact model) against
    central differences of the frames' positions and rotations along each velocity coordinate."""
    robot = request.getfixturevalue("robot" if which == "talos" else "robot_four")
    m = robot.model
    d = m.createData()
    pin.seed(SEED)
    rng = np.random.default_rng(SEED)
    q = pin.integrate(m, robot.q0, 0.2 * rng.normal(size=m.nv))
    J_bal, J_t = stacked_jacobians(robot, q)
    fid = robot.frame_ids

    def placement(qq, key):
        pin.framesForwardKinematics(m, d, qq)
        f = d.oMf[fid[key]]
        return f.translation.copy(), f.rotation.copy()

    h = 1e-6
    for t in robot.structure.tasks:
        if t.type == "posture":
            continue
        J = J_t[t.name]
        for j in range(m.nv):
            dv = np.zeros(m.nv)
            dv[j] = h
            qp, qm = pin.integrate(m, q, dv), pin.integrate(m, q, -dv)
            rows = []
            for k in t.keys:
                (pp, Rp), (pm, Rm) = placement(qp, k), placement(qm, k)
                lin = (pp - pm) / (2 * h)
                ang = pin.log3(Rp @ Rm.T) / (2 * h)
                if t.type == "com_frame":
                    lin = (pin.centerOfMass(m, d, qp) - pin.centerOfMass(m, d, qm)) / (2 * h)
                rows.append(
                    {
                        "frame6d": np.r_[lin, ang],
                        "com_frame": np.r_[lin, ang],
                        "position3d": lin,
                        "orientation3d": ang,
                    }[t.type]
                )
            np.testing.assert_allclose(J[:, j], np.concatenate(rows), atol=1e-6)
    for c, sl in zip(robot.structure.contacts, robot.structure.force_slices()):
        for j in range(m.nv):
            dv = np.zeros(m.nv)
            dv[j] = h
            (pp, Rp), (pm, Rm) = (
                placement(pin.integrate(m, q, dv), c.name),
                placement(pin.integrate(m, q, -dv), c.name),
            )
            row = np.r_[(pp - pm) / (2 * h), pin.log3(Rp @ Rm.T) / (2 * h)][: c.dim]
            np.testing.assert_allclose(J_bal[sl, j], row, atol=1e-6)
