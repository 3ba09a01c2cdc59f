"""Balance recovery: the wrench distribution when eqs. (11)-(16) are infeasible."""

from __future__ import annotations

import math
from dataclasses import dataclass

import clarabel
import daqp
import numpy as np
import scipy.sparse as sp

from ..arguments import shown
from ..errors import QPError
from .backends.daqp_ import DAQP_EXIT, DAQP_STATUS, SENSE_EQ
from .distribution import WrenchDistributionQP
from .params import _C, DAQP_SETTINGS, QP_SOLVERS, TASKS, QPParams, default_F_bal_d
from .problem import WrenchProblem, sole_rows


@dataclass(frozen=True)
class RecoveryResult:
    """The outcome of one recovery solve: ``ok`` (certified), ``F_bal`` (12,), ``s`` (3,), ``tau``
    (n,) clipped to the limits, ``miss`` = ``|e|_inf`` the miss of eq. (11) [N, Nm] (inf without an
    answer), and the reason when not ok."""

    ok: bool
    F_bal: np.ndarray
    s: np.ndarray
    tau: np.ndarray
    miss: float
    message: str = ""


class RecoveryQP:
    """Last-resort distribution when eqs. (11)–(16) are infeasible even with every task given up
    (e.g. the model CoM outside the support polygon, an unmodelled load).

    Eq. (11) becomes a soft constraint with a slack ``e`` on the base wrench::

        min  w_e ‖e‖² + (F − F_d)ᵀ Q (F − F_d) + c Σ_k w_k (1 − s_k)²
        s.t. Xi_bal[:6] F + W[:6] s + e = g[:6],  contact model (13)–(15),
             |τ| ≤ τ_max,  0 ≤ s ≤ 1

    which is always feasible (F = F_d-like wrenches inside the contact set, s = 0) as long as
    gravity alone is within the torque limits. The contact wrenches stay inside the contact model
    and the torques inside their limits; the base wrench the controller wanted is missed by ``e``
    (reported). ``w_e`` and ``c`` (``recovery_w_e``, ``recovery_task_scale`` of the contract) make
    1 N of miss cost as much as giving up the CoM wrench while the weights span no more than 1e8
    over ``Q``: with ``w_e = 1e10`` DAQP failed or lost accuracy on most recovery problems of
    random hostile states. It runs only on the steps that need it, cold-started:

    - ``backend="clarabel"``: the exact friction cone, Clarabel set up anew on each call;
    - ``backend="daqp"``: the friction pyramid, DAQP on the scaled variables of the main QP plus
      ``e = S_e ê`` — the recovery of the embedded step (``csrc/hb_qp.cpp``), term by term.
    """

    def __init__(
        self,
        params: QPParams,
        w_e: float = _C["recovery_w_e"],
        backend: str = "clarabel",
        task_scale: float = _C["recovery_task_scale"],
    ):
        if backend not in QP_SOLVERS:
            raise QPError(
                f"unknown recovery backend {shown(backend)}: use one of {', '.join(QP_SOLVERS)}"
            )
        self.params = params
        self.w_e = float(w_e)
        self.task_scale = float(task_scale)
        self.backend = backend
        self.C, self.c, _, self.K = sole_rows(
            params.contact, "cone" if backend == "clarabel" else "pyramid"
        )
        self._asm = WrenchDistributionQP(params, backend="daqp") if backend == "daqp" else None

    def solve(self, problem: WrenchProblem) -> RecoveryResult:
        """Solve the recovery QP of ``problem`` (cold) and certify its answer."""
        if self.backend == "daqp":
            return self._solve_daqp(problem)
        return self._solve_clarabel(problem)

    def _failed(self, F_d, message: str) -> RecoveryResult:
        return RecoveryResult(False, F_d, np.zeros(3), np.zeros(self.params.n), math.inf, message)

    def _solve_daqp(self, problem: WrenchProblem) -> RecoveryResult:
        p, a = self.params, self._asm
        if a is None:  # built for the DAQP backend only
            raise QPError(f"the recovery QP uses backend {self.backend!r}, not 'daqp'")
        nv, nc = a.nv, a.nc
        F_d0 = (
            default_F_bal_d(p.mass)
            if problem.F_bal_d is None
            else np.asarray(problem.F_bal_d, dtype=float)
        )
        Xi, g, F_d = a.assemble(problem)
        S_e = 1.0 / math.sqrt(2.0 * self.w_e)
        c_d = 1.0 / math.sqrt(self.task_scale)  # δ̂ of the recovery = δ̂ of the main QP / c_d
        A = np.zeros((nv + nc, 21))
        A[:, :15] = a._Dv
        A[:, :3] *= c_d
        A[:6, 15:] = np.eye(6) * S_e
        bu = np.empty(3 + nv + nc)
        bl = np.empty(3 + nv + nc)
        bu[:3], bl[:3] = a._inv_S_d / c_d, 0.0
        bu[3 : 3 + nv] = a._h_E + a._tmax_ext
        bl[3 : 3 + nv] = a._h_E - a._tmax_ext
        bu[3 + nv :] = a._c_lin2 - a._h_c
        bl[3 + nv :] = -np.inf
        sense = np.zeros(3 + nv + nc, dtype=np.int32)
        sense[3:9] = SENSE_EQ
        try:
            x, _f, exitflag, _info = daqp.solve(
                np.eye(21), np.zeros(21), A, bu, bl, sense, **DAQP_SETTINGS
            )
        except Exception as exc:  # noqa: BLE001 - solver trouble is reported, never raised
            return self._failed(F_d0, f"recovery solver error: {exc}")
        if DAQP_STATUS.get(exitflag) != "solved":
            return self._failed(F_d0, f"recovery QP: DAQP {DAQP_EXIT.get(exitflag, exitflag)}")
        z = np.asarray(x[:15], dtype=float)
        z[:3] *= c_d
        z += a._x_ref
        s = np.clip(z[:3] * a._neg_S_d, 0.0, 1.0)
        z[:3] = s / a._neg_S_d
        F = z[3:] * a._S_y
        r = a._Dv @ z
        u = g - r[:nv]
        rc = r[nv:]
        viol = max(
            float(np.max((rc - a._c_lin2) / p.weight)),
            float(np.max((np.abs(u[6:]) - p.tau_max) / p.tau_max)),
        )
        if not viol <= _C["recovery_tol"]:
            return self._failed(F_d0, f"recovery answer violates the constraints by {viol:.2e}")
        return RecoveryResult(
            True, F, s, np.clip(u[6:], -p.tau_max, p.tau_max), float(np.abs(u[:6]).max())
        )

    def _solve_clarabel(self, problem: WrenchProblem) -> RecoveryResult:
        """The recovery with the exact cone on Clarabel, assembled anew (it runs only on the steps that
        need it) and certified. One function: the assembly of the cones and rows is one sequence whose
        row order the certificate below relies on."""
        p = self.params
        n = p.n
        Xi, W, g, R = (
            np.asarray(a, dtype=float) for a in (problem.Xi_bal, problem.W, problem.g, problem.R_ws)
        )
        F_d = (
            default_F_bal_d(p.mass)
            if problem.F_bal_d is None
            else np.asarray(problem.F_bal_d, dtype=float)
        )
        nx = 12 + 3 + 6
        Q = np.tile(p.Q_sole, 2)
        wts = np.array([p.relax_weights[t] for t in TASKS]) * self.task_scale
        scale = 1.0 / max(wts.max(), self.w_e)  # keep the cost O(1)
        P = sp.diags(
            np.concatenate([2 * Q, 2 * wts, np.full(6, 2 * self.w_e)]) * scale, format="csc"
        )
        qv = np.concatenate([-2 * Q * F_d, -2 * wts, np.zeros(6)]) * scale
        rows_A, rows_b, cones = [], [], []
        # equality (11) with slack
        Aeq = np.hstack([Xi[:6], W[:6], np.eye(6)])
        rows_A.append(Aeq)
        rows_b.append(g[:6])
        cones.append(clarabel.ZeroConeT(6))
        # linear inequalities: contact rows, torque limits, 0 <= s <= 1
        lin_A, lin_b = [], []
        for k in range(2):
            Rt = np.zeros((6, 6))
            Rt[:3, :3] = R[k].T
            Rt[3:, 3:] = R[k].T
            blk = np.zeros((self.C.shape[0], nx))
            blk[:, 6 * k : 6 * k + 6] = self.C @ Rt
            lin_A.append(blk)
            lin_b.append(self.c)
        T = np.hstack([Xi[6:], W[6:], np.zeros((n, 6))])  # τ = g_θ − T x
        lin_A += [-T, T]
        lin_b += [p.tau_max - g[6:], p.tau_max + g[6:]]
        S = np.zeros((6, nx))
        S[0:3, 12:15] = -np.eye(3)
        S[3:6, 12:15] = np.eye(3)
        lin_A.append(S)
        lin_b.append(np.concatenate([np.zeros(3), np.ones(3)]))
        A_lin = np.vstack(lin_A)
        rows_A.append(A_lin)
        rows_b.append(np.concatenate(lin_b))
        cones.append(clarabel.NonnegativeConeT(A_lin.shape[0]))
        for k in range(2):
            Rt = np.zeros((6, 6))
            Rt[:3, :3] = R[k].T
            Rt[3:, 3:] = R[k].T
            blk = np.zeros((3, nx))
            blk[:, 6 * k : 6 * k + 6] = -self.K @ Rt
            rows_A.append(blk)
            rows_b.append(np.zeros(3))
            cones.append(clarabel.SecondOrderConeT(3))
        A = sp.csc_matrix(np.vstack(rows_A))
        b = np.concatenate(rows_b)
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        try:
            sol = clarabel.DefaultSolver(P, qv, A, b, cones, settings).solve()
        except Exception as exc:  # noqa: BLE001 - solver trouble is reported, never raised
            return self._failed(F_d, f"recovery solver error: {exc}")
        x = np.asarray(sol.x, dtype=float)
        if str(sol.status) not in ("Solved", "AlmostSolved") or not np.all(np.isfinite(x)):
            return self._failed(F_d, f"recovery QP {sol.status}")
        F, s = x[:12], np.clip(x[12:15], 0.0, 1.0)
        tau = g[6:] - Xi[6:] @ F - W[6:] @ s
        # certify: contact rows and torque limits (the equality is soft here)
        viol = 0.0
        for k in range(2):
            w = np.concatenate([R[k].T @ F[6 * k : 6 * k + 3], R[k].T @ F[6 * k + 3 : 6 * k + 6]])
            viol = max(viol, float(np.max(self.C @ w - self.c)) / p.weight)
            ft = np.hypot(w[0], w[1])
            viol = max(viol, (ft - p.contact.mu * w[2]) / p.weight)
        viol = max(viol, float(np.max((np.abs(tau) - p.tau_max) / p.tau_max)))
        if viol > 1e-5:
            return self._failed(F_d, f"recovery answer violates the constraints by {viol:.2e}")
        e = g[:6] - Xi[:6] @ F - W[:6] @ s
        return RecoveryResult(
            True, F, s, np.clip(tau, -p.tau_max, p.tau_max), float(np.abs(e).max())
        )
