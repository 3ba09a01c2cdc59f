"""Symbolic whole-body model in CasADi, built from a Pinocchio model's data.

The PyPI ``pin`` wheel has no CasADi bindings, so the kinematics and dynamics are written here in
CasADi ``SX`` from the model's joint placements, axes, inertias and frames, and checked against
Pinocchio's numerical algorithms in ``tests/test_generated_model.py``.

Conventions (Pinocchio's):

* ``q = (p_base, quat_xyzw, θ) ∈ R^nq``, ``v = (v_base, ω_base, θ̇) ∈ R^nv``, base twist in the base
  frame. The quaternion is assumed to be of unit norm.
* Spatial quantities are kept in the world frame at the world origin: a motion is
  ``(v_O, ω)`` and a force ``(f, n_O)``, both with world axes.
* Frame Jacobians are ``LOCAL_WORLD_ALIGNED``: ``(ṗ_f, ω_f) = J q̇``, rows linear then angular.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from hierbal_cli.base.errors import BuildError

#: Gravity as Pinocchio's default (m/s²).
GRAVITY = np.array([0.0, 0.0, -9.81])


def _skew(a):
    return ca.vertcat(
        ca.horzcat(0, -a[2], a[1]),
        ca.horzcat(a[2], 0, -a[0]),
        ca.horzcat(-a[1], a[0], 0),
    )


def quat_to_rot(quat):
    """Rotation matrix of a unit quaternion ``(x, y, z, w)`` (Pinocchio's storage order)."""
    x, y, z, w = quat[0], quat[1], quat[2], quat[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        ca.horzcat(2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        ca.horzcat(2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
    )


def _axis_rotation(axis: np.ndarray, angle):
    """Rodrigues' formula, with the exact sparse forms for the coordinate axes."""
    c, s = ca.cos(angle), ca.sin(angle)
    a = np.asarray(axis, dtype=float)
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1.0
        if np.allclose(a, e):
            i, j = (k + 1) % 3, (k + 2) % 3
            R = ca.SX.eye(3)
            R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
            return R
    K = ca.DM(np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]]))
    return ca.SX.eye(3) + s * K + (1 - c) * ca.mtimes(K, K)


@dataclass
class JointInfo:
    """One 1-DoF joint of the tree: its kind and axis in the joint frame."""

    kind: str  # "revolute" | "prismatic"
    axis: np.ndarray


def joint_info(jmodel) -> JointInfo:
    """Kind and axis of a Pinocchio 1-DoF joint model."""
    sn = jmodel.shortname()
    table = {
        "JointModelRX": ("revolute", [1, 0, 0]),
        "JointModelRY": ("revolute", [0, 1, 0]),
        "JointModelRZ": ("revolute", [0, 0, 1]),
        "JointModelPX": ("prismatic", [1, 0, 0]),
        "JointModelPY": ("prismatic", [0, 1, 0]),
        "JointModelPZ": ("prismatic", [0, 0, 1]),
    }
    if sn in table:
        kind, axis = table[sn]
        return JointInfo(kind, np.asarray(axis, dtype=float))
    if sn == "JointModelRevoluteUnaligned":
        return JointInfo("revolute", np.asarray(jmodel.extract().axis, dtype=float))
    if sn == "JointModelPrismaticUnaligned":
        return JointInfo("prismatic", np.asarray(jmodel.extract().axis, dtype=float))
    raise BuildError(
        f"joint type {sn} is not supported by the symbolic model: lock it under [joints].locked"
    )


class SymbolicModel:
    """Kinematics and dynamics of a free-floating tree in CasADi SX.

    Build once from a Pinocchio model (free-flyer root, 1-DoF joints below); all expressions are
    functions of the symbols :attr:`q` (nq) and :attr:`v` (nv).
    """

    def __init__(self, model, armature: np.ndarray | None = None):
        self.model = model
        self.nq, self.nv = model.nq, model.nv
        if model.joints[1].shortname() != "JointModelFreeFlyer":
            raise BuildError(
                "the symbolic model needs a free-flyer root joint: check the model's [urdf]"
            )
        self.q = ca.SX.sym("q", self.nq)
        self.v = ca.SX.sym("v", self.nv)
        self.armature = np.zeros(self.nv) if armature is None else np.asarray(armature, float)
        self._info = {j: joint_info(model.joints[j]) for j in range(2, model.njoints)}
        self._forward_kinematics()
        self._composite_inertias()

    # ------------------------------------------------------------------ kinematics

    def _forward_kinematics(self):
        """World placements ``oMi = (R, p)`` of every joint and world motion subspaces ``S``."""
        m = self.model
        q = self.q
        R_b = quat_to_rot(q[3:7])
        p_b = q[0:3]
        self.R = {1: R_b}
        self.p = {1: p_b}
        # Free-flyer columns: local twist → world spatial motion at the origin, Ad(oMb).
        S_ff = ca.SX.zeros(6, 6)
        S_ff[0:3, 0:3] = R_b
        S_ff[0:3, 3:6] = ca.mtimes(_skew(p_b), R_b)
        S_ff[3:6, 3:6] = R_b
        self.S = {1: S_ff}
        for j in range(2, m.njoints):
            parent = m.parents[j]
            jp = m.jointPlacements[j]
            R_par, p_par = self.R[parent], self.p[parent]
            R0 = ca.mtimes(R_par, ca.DM(jp.rotation))
            p0 = p_par + ca.mtimes(R_par, ca.DM(jp.translation))
            info = self._info[j]
            qj = q[m.joints[j].idx_q]
            a_w = ca.mtimes(R0, ca.DM(info.axis))  # joint axis in world (unchanged by its motion)
            S = ca.SX.zeros(6, 1)
            if info.kind == "revolute":
                self.R[j] = ca.mtimes(R0, _axis_rotation(info.axis, qj))
                self.p[j] = p0
                S[0:3] = ca.cross(p0, a_w)
                S[3:6] = a_w
            else:
                self.R[j] = R0
                self.p[j] = p0 + a_w * qj
                S[0:3] = a_w
            self.S[j] = S
        self._support = {}
        for j in range(1, m.njoints):
            chain, k = [], j
            while k > 0:
                chain.append(k)
                k = m.parents[k]
            self._support[j] = chain[::-1]

    def _cols(self, j: int) -> slice:
        jm = self.model.joints[j]
        return slice(jm.idx_v, jm.idx_v + jm.nv)

    def _body_inertia(self, j: int):
        """Inertia of body j in world at the origin: (m, m c, I_O)."""
        Y = self.model.inertias[j]
        mass = float(Y.mass)
        c = self.p[j] + ca.mtimes(self.R[j], ca.DM(Y.lever))
        Ic = ca.mtimes(ca.mtimes(self.R[j], ca.DM(Y.inertia)), self.R[j].T)
        I_O = Ic + mass * (ca.dot(c, c) * ca.SX.eye(3) - ca.mtimes(c, c.T))
        return mass, mass * c, I_O

    def _composite_inertias(self):
        """Subtree (composite) inertias in world, the CRBA's backward pass."""
        m = self.model
        self.Y = {j: self._body_inertia(j) for j in range(1, m.njoints)}
        self.Yc = {j: list(self.Y[j]) for j in range(1, m.njoints)}
        for j in range(m.njoints - 1, 1, -1):
            par = m.parents[j]
            for k in range(3):
                self.Yc[par][k] = self.Yc[par][k] + self.Yc[j][k]
        self.total_mass = float(sum(Y.mass for Y in m.inertias))

    @staticmethod
    def _apply(Y, S):
        """Spatial force ``Y S`` (6×k) of inertia ``Y = (m, mc, I_O)`` moving with motions ``S``."""
        mass, mc, I_O = Y
        v, w = S[0:3, :], S[3:6, :]
        f = mass * v - ca.mtimes(_skew(mc), w)
        n = ca.mtimes(_skew(mc), v) + ca.mtimes(I_O, w)
        return ca.vertcat(f, n)

    # ------------------------------------------------------------------ dynamics

    def mass_matrix(self):
        """Joint-space inertia ``M(q) ∈ R^{nv×nv}`` (CRBA, plus the armature on the diagonal)."""
        m = self.model
        M = ca.SX.zeros(self.nv, self.nv)
        for j in range(1, m.njoints):
            F = self._apply(self.Yc[j], self.S[j])  # (6, nv_j)
            cj = self._cols(j)
            for k in self._support[j]:
                ck = self._cols(k)
                blk = ca.mtimes(self.S[k].T, F)
                M[ck, cj] = blk
                if k != j:
                    M[cj, ck] = blk.T
        for i in range(self.nv):
            if self.armature[i] != 0.0:
                M[i, i] = M[i, i] + float(self.armature[i])
        return M

    def gravity(self):
        """Generalized gravity ``g(q) = ∂V/∂q`` (Pinocchio's ``computeGeneralizedGravity``)."""
        m = self.model
        a0 = ca.SX.zeros(6, 1)
        a0[0:3] = -GRAVITY  # gravity as an upward acceleration of the world
        g = ca.SX.zeros(self.nv, 1)
        for j in range(1, m.njoints):
            g[self._cols(j)] = ca.mtimes(self.S[j].T, self._apply(self.Yc[j], a0))
        return g

    def nonlinear_effects(self):
        """``h(q, v) = C(q, v) v + g(q)`` by the recursive Newton–Euler algorithm in world frame."""
        m = self.model
        v = self.v
        a0 = ca.SX.zeros(6, 1)
        a0[0:3] = -GRAVITY
        ov, oa, of = {}, {}, {}
        for j in range(1, m.njoints):
            vj = ca.mtimes(self.S[j], v[self._cols(j)])
            if j == 1:
                ov[j] = vj
                oa[j] = a0
            else:
                par = m.parents[j]
                ov[j] = ov[par] + vj
                oa[j] = oa[par] + _motion_cross(ov[j], vj)
            Yj = self.Y[j]
            of[j] = self._apply(Yj, oa[j]) + _force_cross(ov[j], self._apply(Yj, ov[j]))
        h = ca.SX.zeros(self.nv, 1)
        for j in range(m.njoints - 1, 0, -1):
            h[self._cols(j)] = ca.mtimes(self.S[j].T, of[j])
            if j > 1:
                of[m.parents[j]] = of[m.parents[j]] + of[j]
        return h

    # ------------------------------------------------------------------ frames and CoM

    def frame_placement(self, fid: int):
        """World position ``p_f`` (3,) and rotation ``R_f`` (3, 3) of a Pinocchio frame."""
        fr = self.model.frames[fid]
        j = fr.parentJoint
        R = ca.mtimes(self.R[j], ca.DM(fr.placement.rotation))
        p = self.p[j] + ca.mtimes(self.R[j], ca.DM(fr.placement.translation))
        return p, R

    def frame_jacobian(self, fid: int):
        """``LOCAL_WORLD_ALIGNED`` Jacobian of a frame, (6, nv): rows (ṗ_f, ω_f)."""
        fr = self.model.frames[fid]
        p, _ = self.frame_placement(fid)
        J = ca.SX.zeros(6, self.nv)
        for k in self._support[fr.parentJoint]:
            S = self.S[k]
            ck = self._cols(k)
            J[0:3, ck] = S[0:3, :] - ca.mtimes(_skew(p), S[3:6, :])
            J[3:6, ck] = S[3:6, :]
        return J

    def com(self):
        """Centre of mass ``x_com`` (3,) and its Jacobian ``J_com`` (3, nv)."""
        mtot = self.total_mass
        x = self.Yc[1][1] / mtot
        J = ca.SX.zeros(3, self.nv)
        for j in range(1, self.model.njoints):
            mass, mc, _ = self.Yc[j]
            S = self.S[j]
            J[:, self._cols(j)] = (mass * S[0:3, :] - ca.mtimes(_skew(mc), S[3:6, :])) / mtot
        return x, J


def _motion_cross(a, b):
    """Spatial motion cross product ``a × b`` for (linear, angular) ordering."""
    va, wa = a[0:3], a[3:6]
    vb, wb = b[0:3], b[3:6]
    return ca.vertcat(ca.cross(wa, vb) + ca.cross(va, wb), ca.cross(wa, wb))


def _force_cross(a, f):
    """Spatial force cross product ``a ×* f``."""
    va, wa = a[0:3], a[3:6]
    fl, fn = f[0:3], f[3:6]
    return ca.vertcat(ca.cross(wa, fl), ca.cross(wa, fn) + ca.cross(va, fl))
