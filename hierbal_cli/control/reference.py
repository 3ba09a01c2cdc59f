"""The controller step written with Pinocchio + NumPy: the reference implementation.

Independent of the generated code (Pinocchio's numerical algorithms, NumPy linear algebra,
explicit projectors of eq. 3). Used to check the generated core in the tests and as the
"reference" column of ``hierbal bench``. Not meant for the control loop.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..qp import QPParams, WrenchDistributionQP, WrenchProblem, default_F_bal_d
from .hierarchy import get_hierarchy
from .references import References
from .rotations import quat_to_rot


def orientation_wrench(R, R_d, L):
    """Moment (world) of the potential V = 2 εᵀ L ε of the relative rotation R_dᵀ R, and V."""
    quat = pin.Quaternion(R_d.T @ R)
    eta, eps = quat.w, np.array([quat.x, quat.y, quat.z])
    Le = L * eps
    m_b = 2.0 * (eta * Le - np.cross(eps, Le))
    return R @ m_b, 2.0 * eps @ Le


def saturated_spring(K, e, e_max):
    """Force of the translational spring with the saturated potential (see the core): K e, scaled
    down to ‖e‖_K = e_max sqrt(max K) beyond it."""
    Ke = K * e
    n = np.sqrt(e @ Ke)
    rho = e_max * np.sqrt(np.max(K))
    return Ke if (e_max <= 0 or n <= rho) else Ke * (rho / n)


def hro_null_projector(M, J_bal, J_int) -> np.ndarray:
    """Joint-space projector N_null (n×n) of eq. (21) w.r.t. [J_bal; J_int]: with rigid contacts a
    joint torque u reaches the hands through Jh = J_int M⁻¹ N_2 Sᵀ (S = [0 I]); N_null = I − Jh⁺ Jh."""
    nv = M.shape[0]
    Mi = np.linalg.inv(M)
    P = Mi - Mi @ J_bal.T @ np.linalg.solve(J_bal @ Mi @ J_bal.T, J_bal @ Mi)  # M⁻¹ N_2
    Jh = (J_int @ P)[:, 6:]
    return np.eye(nv - 6) - np.linalg.pinv(Jh) @ Jh


class ReferenceController:
    """The controller step in Pinocchio + NumPy: an independent reference for the generated core."""

    def __init__(self, robot, hierarchy: str = "int-over-com", backend: str = "clarabel"):
        self.robot = robot
        self.h = get_hierarchy(hierarchy)
        self.model = robot.model
        self.data = robot.model.createData()
        self.qp = WrenchDistributionQP(QPParams.from_robot(robot), backend=backend)
        self.F_bal_d = default_F_bal_d(robot.mass)
        cfg = robot.config
        self.hg, self.cg = cfg.hand_gains, cfg.com_gains
        self.K_pose, self.D_pose = cfg.K_pose, cfg.D_pose

    def core(self, q, v, refs: References) -> dict:
        m, d, fid = self.model, self.data, self.robot.frame_ids
        nv = m.nv
        M = pin.crba(m, d, q)
        M = np.triu(M) + np.triu(M, 1).T
        g = pin.computeGeneralizedGravity(m, d, q)
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        J = {k: pin.getFrameJacobian(m, d, fid[k], pin.LOCAL_WORLD_ALIGNED) for k in fid}
        com = pin.centerOfMass(m, d, q)
        J_com = pin.jacobianCenterOfMass(m, d, q, False)
        J_bal = np.vstack([J["sole_l"], J["sole_r"]])
        J_int = np.vstack([J["hand_l"], J["hand_r"]])
        J_c = np.vstack([J_com, J["hip"][3:6]])
        # task wrenches, eq. (7)
        F_int = np.zeros(12)
        for h, key in enumerate(("hand_l", "hand_r")):
            oMf = d.oMf[fid[key]]
            xd = J[key] @ v
            e = oMf.translation - refs.hand_pos[h]
            m_w, _ = orientation_wrench(oMf.rotation, quat_to_rot(refs.hand_quat[h]), self.hg.L)
            F_int[6 * h : 6 * h + 3] = saturated_spring(self.hg.K, e, self.hg.e_max) + self.hg.D * (
                xd[:3] - refs.hand_twist[h][:3]
            )
            F_int[6 * h + 3 : 6 * h + 6] = m_w + self.hg.B * (xd[3:] - refs.hand_twist[h][3:])
        F_int += refs.ff_int
        xd_c = J_c @ v
        m_w, _ = orientation_wrench(
            d.oMf[fid["hip"]].rotation, quat_to_rot(refs.hip_quat), self.cg.L
        )
        F_c = (
            np.concatenate(
                [
                    saturated_spring(self.cg.K, com - refs.com_pos, self.cg.e_max)
                    + self.cg.D * (xd_c[:3] - refs.com_vel),
                    m_w + self.cg.B * (xd_c[3:] - refs.hip_omega),
                ]
            )
            + refs.ff_c
        )
        tau_pose = self.K_pose * (q[7:] - refs.theta_d) + self.D_pose * v[6:]
        J_pose = np.hstack([np.zeros((nv - 6, 6)), np.eye(nv - 6)])
        # projectors, eq. (3)
        Mi = np.linalg.inv(M)

        def N(*Js):
            A = np.vstack(Js)
            return np.eye(nv) - A.T @ np.linalg.solve(A @ Mi @ A.T, A @ Mi)

        w_int, w_c, w_pose = J_int.T @ F_int, J_c.T @ F_c, J_pose.T @ tau_pose
        u_null = np.zeros(nv - 6)
        if self.h.name == "int-over-com":
            w_int, w_c, w_pose = (
                N(J_bal) @ w_int,
                N(J_bal, J_int) @ w_c,
                N(J_bal, J_int, J_c) @ w_pose,
            )
        elif self.h.name == "com-over-int":
            w_c, w_int, w_pose = (
                N(J_bal) @ w_c,
                N(J_bal, J_c) @ w_int,
                N(J_bal, J_c, J_int) @ w_pose,
            )
        else:
            u_null = hro_null_projector(M, J_bal, J_int) @ tau_pose
            w_pose = np.zeros(nv)
        # F_bal^d made consistent with eq. (11) at s = 1 (Q^-1-weighted projection)
        F_d = self.F_bal_d if refs.F_bal_d is None else refs.F_bal_d
        Qinv = 1.0 / np.tile(self.robot.config.contact.Q, 2)
        A = J_bal.T[:6]
        b = g[:6] - (w_int + w_c + w_pose)[:6] - A @ F_d
        F_d = F_d + Qinv * (A.T @ np.linalg.solve((A * Qinv) @ A.T, b))
        return dict(
            F_bal_d=F_d,
            Xi_bal=J_bal.T,
            W=np.column_stack([w_int, w_c, w_pose]),
            g=g,
            F_int=F_int,
            F_c=F_c,
            tau_pose=tau_pose,
            u_null=u_null,
            R_ws=np.array([d.oMf[fid["sole_l"]].rotation, d.oMf[fid["sole_r"]].rotation]),
        )

    def step(self, q, v, refs: References, qp=None):
        c = self.core(q, v, refs)
        qp = qp or self.qp
        res = qp.solve(WrenchProblem(c["Xi_bal"], c["W"], c["g"], c["R_ws"], c["F_bal_d"]))
        return res.tau - c["u_null"], res
