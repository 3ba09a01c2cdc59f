"""Balance recovery: the wrench distribution when eqs. (11)-(16) are infeasible."""

from __future__ import annotations

import math
from dataclasses import dataclass

import clarabel
import daqp
import numpy as np
import scipy.sparse as sp

from ..arguments import instance, shown
from ..errors import QPError
from .backends.daqp_ import DAQP_EXIT, DAQP_STATUS, SENSE_EQ
from .params import _C, DAQP_SETTINGS, QP_SOLVERS, QPParams
from .problem import WrenchProblem
from .staging import StagedProblem


@dataclass(frozen=True)
class RecoveryResult:
    """The outcome of one recovery solve: ``ok`` (certified), ``F_bal`` (n_force,), ``s``
    (n_tasks,), ``tau`` (n,) clipped to the limits, ``miss`` = ``|e|_inf`` the miss of eq. (11)
    [N, Nm] (inf without an answer), and the reason when not ok."""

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
        s.t. Xi_bal[:6] F + W[:6] s + e = g[:6],  contact model (13)–(15) and f_max,
             |τ| ≤ τ_max,  0 ≤ s ≤ 1

    which is always feasible (F = F_d-like wrenches inside the contact set, s = 0) as long as
    gravity alone is within the torque limits. The contact wrenches stay inside the contact model
    and the torques inside their limits; the base wrench the controller wanted is missed by ``e``
    (reported). ``w_e`` and ``c`` (``recovery_w_e``, ``recovery_task_scale`` of the contract) make
    1 N of miss cost as much as giving up the CoM wrench while the weights span no more than 1e8
    over ``Q``: with ``w_e = 1e10`` DAQP failed or lost accuracy on most recovery problems of
    random hostile states. It runs only on the steps that need it, cold-started:

    - ``backend="clarabel"``: the exact friction cone, Clarabel set up anew on each call (the
      f_max rows left out first, as in the main QP's Clarabel backend: when the relaxation's
      optimum meets them it is the optimum; otherwise solved again with them);
    - ``backend="daqp"``: the friction pyramid, DAQP on the scaled variables of the main QP's
      :class:`~hierbal_cli.qp.staging.StagedProblem` plus ``e = S_e ê`` — the recovery of the
      embedded step (``csrc/hb_qp.cpp``), term by term.
    """

    def __init__(
        self,
        params: QPParams,
        w_e: float = _C["recovery_w_e"],
        backend: str = "clarabel",
        task_scale: float = _C["recovery_task_scale"],
    ):
        instance(params, QPParams, "params", QPError, "build them with QPParams.from_robot(robot)")
        if backend not in QP_SOLVERS:
            raise QPError(
                f"unknown recovery backend {shown(backend)}: use one of {', '.join(QP_SOLVERS)}"
            )
        self.params = params
        self.w_e = float(w_e)
        self.task_scale = float(task_scale)
        self.backend = backend
        self.staged = StagedProblem(params, "cone" if backend == "clarabel" else "pyramid")

    def solve(self, problem: WrenchProblem) -> RecoveryResult:
        """Solve the recovery QP of ``problem`` (cold) and certify its answer."""
        if self.backend == "daqp":
            return self._solve_daqp(problem)
        return self._solve_clarabel(problem)

    def _failed(self, F_d, message: str) -> RecoveryResult:
        p = self.params
        return RecoveryResult(False, F_d, np.zeros(p.n_tasks), np.zeros(p.n), math.inf, message)

    def _solve_daqp(self, problem: WrenchProblem) -> RecoveryResult:
        p, a = self.params, self.staged
        nv, nc, nt, nx = a.nv, a.nc, a.n_tasks, a.nx
        Xi, g, F_d = a.assemble(problem)
        F_d0 = np.array(F_d, dtype=float)
        S_e = 1.0 / math.sqrt(2.0 * self.w_e)
        c_d = 1.0 / math.sqrt(self.task_scale)  # δ̂ of the recovery = δ̂ of the main QP / c_d
        A = np.zeros((nv + nc, nx + 6))
        A[:, :nx] = a.Dv
        A[:, :nt] *= c_d
        A[:6, nx:] = np.eye(6) * S_e
        bu = np.empty(nt + nv + nc)
        bl = np.empty(nt + nv + nc)
        bu[:nt], bl[:nt] = a.inv_S_d / c_d, 0.0
        bu[nt : nt + nv] = a.h_E + a.tmax_ext
        bl[nt : nt + nv] = a.h_E - a.tmax_ext
        bu[nt + nv :] = a.c_rows - a.h_c
        bl[nt + nv :] = -np.inf
        sense = np.zeros(nt + nv + nc, dtype=np.int32)
        sense[nt : nt + 6] = SENSE_EQ
        try:
            x, _f, exitflag, _info = daqp.solve(
                np.eye(nx + 6), np.zeros(nx + 6), A, bu, bl, sense, **DAQP_SETTINGS
            )
        except Exception as exc:  # noqa: BLE001 - solver trouble is reported, never raised
            return self._failed(F_d0, f"recovery solver error: {exc}")
        if DAQP_STATUS.get(exitflag) != "solved":
            return self._failed(F_d0, f"recovery QP: DAQP {DAQP_EXIT.get(exitflag, exitflag)}")
        z = np.asarray(x[:nx], dtype=float)
        z[:nt] *= c_d
        z += a.x_ref
        s = np.clip(z[:nt] * a.neg_S_d, 0.0, 1.0)
        z[:nt] = s / a.neg_S_d
        F = z[nt:] * a.S_y
        r = a.Dv @ z
        u = g - r[:nv]
        rc = r[nv:]
        viol = max(
            float(np.max((rc - a.c_rows) / p.weight)),
            float(np.max((np.abs(u[6:]) - p.tau_max) / p.tau_max)),
        )
        if not viol <= _C["recovery_tol"]:
            return self._failed(F_d0, f"recovery answer violates the constraints by {viol:.2e}")
        return RecoveryResult(
            True, F, s, np.clip(u[6:], -p.tau_max, p.tau_max), float(np.abs(u[:6]).max())
        )

    def _solve_clarabel(self, problem: WrenchProblem) -> RecoveryResult:
        """The recovery with the exact cone on Clarabel, assembled anew (it runs only on the steps
        that need it) and certified; first without the f_max rows, then, if its answer breaks
        one, with them."""
        Xi, W, g, R, F_d = self.staged.inputs(problem)
        F_d = np.array(F_d, dtype=float)
        res = self._clarabel_once(Xi, W, g, R, F_d, f_max=False)
        if isinstance(res, RecoveryResult):
            return res
        return self._clarabel_once(Xi, W, g, R, F_d, f_max=True)

    def _clarabel_once(self, Xi, W, g, R, F_d, f_max: bool):
        """One recovery solve on Clarabel; None when the answer (without the f_max rows) breaks an
        f_max row. One function: the assembly of the cones and rows is one sequence whose row
        order the certificate below relies on."""
        p, a = self.params, self.staged
        n, nf, nt = p.n, p.n_force, p.n_tasks
        nx = nf + nt + 6
        Q = p.Q
        wts = p.task_weights * self.task_scale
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

        def rotated(k, C):
            """The rows C (contact frame) on the contact's force variables (world axes)."""
            sl = p.force_slices()[k]
            Rt = np.zeros((sl.stop - sl.start,) * 2)  # blockdiag(Rᵀ, ...)
            for i in range(0, Rt.shape[0], 3):
                Rt[i : i + 3, i : i + 3] = R[k].T
            blk = np.zeros((C.shape[0], nx))
            blk[:, sl] = C @ Rt
            return blk

        # linear inequalities: contact rows, torque limits, 0 <= s <= 1
        lin_A, lin_b = [], []
        for k, cr in enumerate(a.rows):
            keep = [i for i in range(cr.n_lin) if f_max or cr.names[i] != "f_max"]
            lin_A.append(rotated(k, cr.C[keep]))
            lin_b.append(cr.c[keep])
        T = np.hstack([Xi[6:], W[6:], np.zeros((n, 6))])  # τ = g_θ − T x
        lin_A += [-T, T]
        lin_b += [p.tau_max - g[6:], p.tau_max + g[6:]]
        S = np.zeros((2 * nt, nx))
        S[:nt, nf : nf + nt] = -np.eye(nt)
        S[nt:, nf : nf + nt] = np.eye(nt)
        lin_A.append(S)
        lin_b.append(np.concatenate([np.zeros(nt), np.ones(nt)]))
        A_lin = np.vstack(lin_A)
        rows_A.append(A_lin)
        rows_b.append(np.concatenate(lin_b))
        cones.append(clarabel.NonnegativeConeT(A_lin.shape[0]))
        for k, cr in enumerate(a.rows):
            rows_A.append(-rotated(k, cr.C[cr.n_lin :]))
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
        F, s = x[:nf], np.clip(x[nf : nf + nt], 0.0, 1.0)
        tau = g[6:] - Xi[6:] @ F - W[6:] @ s
        # certify: contact rows and torque limits (the equality is soft here)
        viol = 0.0
        for k, (c, cr) in enumerate(zip(p.contacts, a.rows)):
            w = rotated(k, np.eye(c.dim))[:, :nf] @ F  # contact-frame force (f̃, m̃)
            if not f_max and w[2] > c.f_max:
                return None
            viol = max(viol, float(np.max(cr.C[: cr.n_lin] @ w - cr.c[: cr.n_lin])) / p.weight)
            ft = np.hypot(w[0], w[1])
            viol = max(viol, (ft - c.mu * w[2]) / p.weight)
        viol = max(viol, float(np.max((np.abs(tau) - p.tau_max) / p.tau_max)))
        if viol > 1e-5:
            return self._failed(F_d, f"recovery answer violates the constraints by {viol:.2e}")
        e = g[:6] - Xi[:6] @ F - W[:6] @ s
        return RecoveryResult(
            True, F, s, np.clip(tau, -p.tau_max, p.tau_max), float(np.abs(e).max())
        )
