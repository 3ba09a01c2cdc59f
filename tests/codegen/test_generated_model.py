"""Generated model terms against Pinocchio's numerical algorithms (independent implementation).

Tolerance 1e-9 relative to the largest entry of each quantity: the symbolic and numerical
algorithms differ only in the order of floating-point operations (round-off ~1e-15 relative,
amplified by at most ~1e3 along 15-joint chains).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from hierbal_codegen.model_values import stacked_jacobians

RTOL = 1e-9


def rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return np.abs(a - b).max() / max(1.0, np.abs(b).max())


def test_dimensions(robot, lib):
    assert (robot.nq, robot.nv) == (35, 34), "Talos with grippers and head locked has nv = 34"
    assert lib.manifest["nv"] == 34


def test_mass_matrix_gravity_nle(robot, lib, random_states):
    m, d = robot.model, robot.model.createData()
    for q, v in zip(*random_states):
        M = pin.crba(m, d, q)
        M = np.triu(M) + np.triu(M, 1).T
        assert rel(lib.mass_matrix(q), M) < RTOL, "M(q) differs from pin.crba"
        assert rel(lib.gravity(q), pin.computeGeneralizedGravity(m, d, q)) < RTOL, "g(q)"
        assert rel(lib.nonlinear_effects(q, v), pin.nonLinearEffects(m, d, q, v)) < RTOL, "h(q, v)"


def test_armature_in_mass_matrix(robot, lib):
    M = lib.mass_matrix(robot.q0)
    m = robot.model
    arm = m.armature.copy()
    m.armature[:] = 0.0
    try:
        M0 = pin.crba(m, m.createData(), robot.q0)
    finally:
        m.armature[:] = arm
    assert np.allclose(np.diag(M - M0)[6:], robot.config.armature, atol=1e-12)


def test_frames_jacobians_com(robot, lib, random_states):
    """The generated frames (in the structure's order), CoM and stacked Jacobians (the contacts'
    ``J_bal``, the tasks' ``J_t``) against Pinocchio."""
    m, d = robot.model, robot.model.createData()
    st = robot.structure
    for q, _ in zip(*random_states):
        pin.computeJointJacobians(m, d, q)
        pin.framesForwardKinematics(m, d, q)
        p, R = lib.frames(q)
        J_bal, J_t = (np.array(x) for x in lib.task_jacobians(q))
        for k, key in enumerate(st.frame_keys):
            oMf = d.oMf[robot.frame_ids[key]]
            assert rel(p[:, k], oMf.translation) < RTOL, f"position of {key}"
            assert rel(R[:, 3 * k : 3 * k + 3], oMf.rotation) < RTOL, f"rotation of {key}"
        ref_bal, ref_t = stacked_jacobians(robot, q)
        assert rel(J_bal, ref_bal) < RTOL
        for t, sl in st.task_row_slices().items():
            assert rel(J_t[sl], ref_t[t]) < RTOL, t
        x, Jcom = lib.com(q)
        assert rel(x, pin.centerOfMass(m, d, q)) < RTOL
        assert rel(Jcom, pin.jacobianCenterOfMass(m, d, q)) < RTOL


def test_jacobian_finite_difference(robot, lib):
    """The interaction task's rows of J_t (the left hand first) against central differences of
    the generated frame placements, on the manifold."""
    rng = np.random.default_rng(7)
    m = robot.model
    q = pin.integrate(m, robot.q0, 0.3 * rng.normal(size=m.nv))
    J_int = np.array(lib.task_jacobians(q)[1])[robot.structure.task_row_slices()["interaction"]]
    eps = 1e-6
    for i in rng.choice(m.nv, 8, replace=False):
        dv = np.zeros(m.nv)
        dv[i] = eps
        p1, R1 = (np.array(x) for x in lib.frames(pin.integrate(m, q, dv)))
        p0, R0 = (np.array(x) for x in lib.frames(pin.integrate(m, q, -dv)))
        lin = (p1[:, 2] - p0[:, 2]) / (2 * eps)
        Rm = np.array(lib.frames(q)[1])[:, 6:9]
        ang = pin.log3(R1[:, 6:9] @ R0[:, 6:9].T) / (2 * eps)
        # 1e-6: truncation O(eps^2) ~1e-12 plus round-off O(1e-16/eps) ~1e-10, with margin.
        assert np.allclose(lin, J_int[0:3, i], atol=1e-6), f"linear column {i}"
        assert np.allclose(ang, J_int[3:6, i], atol=1e-6), f"angular column {i}"
        # the generated hand rotation is a rotation (orthonormal, det 1) at every sample
        assert np.abs(Rm @ Rm.T - np.eye(3)).max() < 1e-12 and abs(np.linalg.det(Rm) - 1.0) < 1e-12
