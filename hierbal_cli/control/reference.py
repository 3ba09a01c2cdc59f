"""The controller step written with Pinocchio + NumPy: the reference implementation.

Independent of the generated code (Pinocchio's numerical algorithms, NumPy linear algebra,
explicit projectors of eq. 3). Used to check the generated core in the tests and as the
"reference" column of ``hierbal bench``. Not meant for the control loop.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from hierbal_cli.base.contract import default_F_bal_d
from hierbal_cli.base.structure import surface_frame
from hierbal_codegen.model_values import stacked_jacobians

from ..qp import QPParams, WrenchDistributionQP, WrenchProblem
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


def hro_null_projector(M, J_bal, J_first) -> np.ndarray:
    """Joint-space projector N_null (n×n) of eq. (21) w.r.t. the contacts and the first level below
    them: with rigid contacts a joint torque u reaches that level through
    Jh = J_first M⁻¹ N_2 Sᵀ (S = [0 I]); N_null = I − Jh⁺ Jh (I when the level is empty)."""
    nv = M.shape[0]
    if J_first.shape[0] == 0:
        return np.eye(nv - 6)
    Mi = np.linalg.inv(M)
    P = Mi - Mi @ J_bal.T @ np.linalg.solve(J_bal @ Mi @ J_bal.T, J_bal @ Mi)  # M⁻¹ N_2
    Jh = (J_first @ P)[:, 6:]
    return np.eye(nv - 6) - np.linalg.pinv(Jh) @ Jh


def task_wrench(t, frames, xd, refs: References, e_max: float) -> np.ndarray:
    """The wrench of eq. (7) of a non-posture task ``t`` (its rows of ``F_t``): ``frames`` the
    ``(position, rotation)`` of each of its frames (``com_frame``: the CoM and the hip's
    rotation), ``xd`` its rows of ``J_t v``."""
    g = {k: np.asarray(v, dtype=float) for k, v in t.gains.items()}
    out = []
    for i, (p, R) in enumerate(frames):
        if t.type in ("frame6d", "com_frame"):
            tw = refs.frames(t.name, "twist")[i]
            m_w, _ = orientation_wrench(R, quat_to_rot(refs.frames(t.name, "quat")[i]), g["L"])
            x = xd[6 * i : 6 * i + 6]
            F = np.concatenate(
                [
                    saturated_spring(g["K"], p - refs.frames(t.name, "pos")[i], e_max)
                    + g["D"] * (x[:3] - tw[:3]),
                    m_w + g["B"] * (x[3:] - tw[3:]),
                ]
            )
        elif t.type == "position3d":
            x = xd[3 * i : 3 * i + 3]
            F = saturated_spring(g["K"], p - refs.frames(t.name, "pos")[i], e_max) + g["D"] * (
                x - refs.frames(t.name, "vel")[i]
            )
        else:  # orientation3d
            x = xd[3 * i : 3 * i + 3]
            m_w, _ = orientation_wrench(R, quat_to_rot(refs.frames(t.name, "quat")[i]), g["L"])
            F = m_w + g["B"] * (x - refs.frames(t.name, "omega")[i])
        out.append(F + refs.frames(t.name, "ff")[i])
    return np.concatenate(out)


class ReferenceController:
    """The controller step in Pinocchio + NumPy: an independent reference for the generated core,
    written over the model's structure (every contact, task and level), with the TOML's gains."""

    def __init__(self, robot, hierarchy: str = "int-over-com", backend: str = "clarabel"):
        self.robot = robot
        self.st = robot.structure
        self.h = get_hierarchy(self.st, hierarchy)
        self.model = robot.model
        self.data = robot.model.createData()
        self.qp = WrenchDistributionQP(
            QPParams.from_robot(robot, hierarchy=self.h.name), backend=backend
        )
        self.F_bal_d = np.array(default_F_bal_d(self.st.contacts, robot.mass))

    def core(self, q, v, refs: References) -> dict:
        m, d, fid, st, h = self.model, self.data, self.robot.frame_ids, self.st, self.h
        nv = m.nv
        M = pin.crba(m, d, q)
        M = np.triu(M) + np.triu(M, 1).T
        g = pin.computeGeneralizedGravity(m, d, q)
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        com = pin.centerOfMass(m, d, q)
        J_bal, J_t = stacked_jacobians(self.robot, q)
        # task wrenches, eq. (7)
        F_t: dict[str, np.ndarray] = {}
        tau_pose = np.zeros(nv - 6)
        for t in st.tasks:
            if t.type == "posture":
                tau_pose = (
                    np.asarray(t.gains["K"]) * (q[7:] - refs.frames(t.name, "theta_d")[0])
                    + np.asarray(t.gains["D"]) * v[6:]
                )
                continue
            if t.type == "com_frame":
                frames = [(com, d.oMf[fid[t.keys[0]]].rotation)]
            else:
                frames = [(d.oMf[fid[k]].translation, d.oMf[fid[k]].rotation) for k in t.keys]
            F_t[t.name] = task_wrench(t, frames, J_t[t.name] @ v, refs, t.e_max)
        # projectors, eq. (3), over the hierarchy's levels
        Mi = np.linalg.inv(M)

        def N(A):
            return np.eye(nv) - A.T @ np.linalg.solve(A @ Mi @ A.T, A @ Mi)

        W = np.zeros((nv, st.n_tasks))
        u_null = np.zeros(nv - 6)
        above = [J_bal]
        for li, lvl in enumerate(h.levels):
            Nk = N(np.vstack(above)) if h.projected else np.eye(nv)
            for name in lvl:
                k = st.task_index(name)
                t = st.tasks[k]
                if t.type == "posture":
                    if h.projected:
                        W[:, k] = Nk @ np.concatenate([np.zeros(6), tau_pose])
                    else:
                        first = (
                            [J_t[x] for x in sorted(h.levels[0], key=st.task_index)]
                            if li > 0
                            else []
                        )
                        J_first = np.vstack(first) if first else np.zeros((0, nv))
                        u_null = hro_null_projector(M, J_bal, J_first) @ tau_pose
                else:
                    W[:, k] = Nk @ (J_t[name].T @ F_t[name])
            above += [
                J_t[x] for x in sorted(lvl, key=st.task_index) if st.task(x).type != "posture"
            ]
        # F_bal^d made consistent with eq. (11) at s = 1 (Q^-1-weighted projection)
        F_d = self.F_bal_d if refs.F_bal_d is None else refs.F_bal_d
        Qinv = 1.0 / np.concatenate([np.asarray(c.Q) for c in st.contacts])
        A = J_bal.T[:6]
        b = g[:6] - W.sum(axis=1)[:6] - A @ F_d
        F_d = F_d + Qinv * (A.T @ np.linalg.solve((A * Qinv) @ A.T, b))
        R_c = np.array(
            [
                d.oMf[fid[c.name]].rotation
                if c.type == "surface6d"
                else np.array(surface_frame(c.normal))
                for c in st.contacts
            ]
        )
        F_stack = (
            np.concatenate([F_t[t.name] for t in st.tasks if t.name in F_t]) if F_t else np.zeros(0)
        )
        return dict(
            F_bal_d=F_d,
            Xi_bal=J_bal.T,
            W=W,
            g=g,
            F_t=F_stack,
            tau_pose=tau_pose,
            u_null=u_null,
            R_c=R_c,
        )

    def step(self, q, v, refs: References, qp=None):
        c = self.core(q, v, refs)
        qp = qp or self.qp
        res = qp.solve(WrenchProblem(c["Xi_bal"], c["W"], c["g"], c["R_c"], c["F_bal_d"]))
        return res.tau - c["u_null"], res
