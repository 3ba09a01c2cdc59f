"""The staged wrench-distribution QP: one problem object of fixed shape that the backends solve.

:class:`StagedProblem` holds everything a backend needs, built once from the parameters and
updated in place each step (qpsolvers' ``Problem``, in the scaled variables of
:mod:`hierbal_cli.qp.distribution`): the staging matrix ``D``, the right-hand sides ``h``, the
bounds of ``δ``, the cost, the torque limits and the certificate's limits. Variables
``x̂ = (δ̂, ŷ)`` with ``δ = 1 − s = S_δ δ̂`` (one per task) and ``y = F_bal − F_bal^d = S_y ŷ``
(one per force variable, contacts in declaration order). Rows of ``D``::

    [0, nv)              [−W S_δ, Xi_bal S_y]                       eqs. (11) and (16)
    [nv, nv + nc)        per contact: C̃ blockdiag(R_cᵀ, ...) S_y    contact rows, contact frame
    [nv + nc, + n_tasks) [diag(S_δ), 0]                              δ = S_δ δ̂ (set with the cost)

so that ``D (x̂ + x̂_ref)`` is ``(W s + Xi F, C̃ w̃)`` with ``x̂_ref`` the point ``(s = 0, F_bal^d)``
and ``h = D x̂_ref`` with ``h_E = g − W 1 − Xi F_d`` in place (the right-hand sides of eq. 11 and
of the torques in ``x̂``), ``h_c`` the contact rows at ``F_bal^d``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.lib.stride_tricks import as_strided

from ..arguments import NotNumbers, float_array, instance
from ..errors import QPError
from .params import CERT_REL_TOL, QPParams, default_F_bal_d
from .problem import ContactRows, WrenchProblem, contact_rows


class StagedProblem:
    """The assembled QP of one step, shape fixed by ``params`` and ``friction`` (see the module).

    Attributes read by the backends: ``nv``, ``n``, ``n_tasks``, ``n_force``, ``nx``, ``nc``;
    ``D`` (nv + nc + n_tasks, nx) and its views ``Dv`` (the first nv + nc rows), ``D_W``
    (nv, n_tasks), ``D_flat``; ``h`` (nv + nc) = ``(h_E, h_c)``; ``c_rows`` (nc,) the contact
    rows' right-hand sides (0 on cone rows), ``lin`` (nc,) True on the linear contact rows,
    ``cone_rows`` (cones, 3) the rows of each cone ``(μ f̃_z, f̃_x, f̃_y)``, ``f_max_rows`` the
    f_max row of each contact; ``rows`` the :class:`ContactRows` of each contact, ``row_slices``
    their slices of the contact rows, ``force_cols`` their columns of ``D``; ``tmax_ext`` (nv,)
    ``(0, τ_max)``; the cost ``P_hat`` (nx,) (the Hessian's diagonal, 1 up to round-off),
    ``q_lin_hat`` (n_tasks,), ``inv_S_d`` (the bound ``δ̂ ≤ 1/S_δ``); ``x_ref``.
    """

    def __init__(self, params: QPParams, friction: str):
        instance(params, QPParams, "params", QPError, "build them with QPParams.from_robot(robot)")
        self.params, self.friction = params, friction
        self.n, self.nv = params.n, params.nv
        self.n_tasks, self.n_force = params.n_tasks, params.n_force
        nv, nt, nf = self.nv, self.n_tasks, self.n_force
        self.nx = nx = nt + nf
        self.rows: tuple[ContactRows, ...] = tuple(
            contact_rows(c, friction) for c in params.contacts
        )
        self.row_slices: list[slice] = []
        off = 0
        for r in self.rows:
            self.row_slices.append(slice(off, off + r.n_rows))
            off += r.n_rows
        self.nc = nc = off
        self.force_cols = [slice(nt + s.start, nt + s.stop) for s in params.force_slices()]
        self.c_rows = np.concatenate([r.c for r in self.rows])
        self.lin = np.concatenate([np.arange(r.n_rows) < r.n_lin for r in self.rows])
        self.cone_rows = np.array(
            [
                [sl.start + r.n_lin + k for k in range(3)]
                for r, sl in zip(self.rows, self.row_slices)
                if r.cone
            ],
            dtype=np.intp,
        ).reshape(-1, 3)
        self.f_max_rows = np.array(
            [sl.start + r.index("f_max") for r, sl in zip(self.rows, self.row_slices)],
            dtype=np.intp,
        )

        self.D = D = np.zeros((nv + nc + nt, nx))
        self.D_flat, self.Dv = D.reshape(-1), D[: nv + nc]
        self.D_W, self.D_Xi = D[:nv, :nt], D[:nv, nt:]
        rs, cs = D.strides
        # per contact: its (part f|m, row, col) window on D and its rows split by part
        self._windows, self._C_parts = [], []
        for r, sl, fc in zip(self.rows, self.row_slices, self.force_cols):
            parts = (fc.stop - fc.start) // 3
            self._windows.append(
                as_strided(
                    D[nv + sl.start :, fc.start :],
                    shape=(parts, r.n_rows, 3),
                    strides=(3 * cs, rs, cs),
                    writeable=True,
                )
            )
            self._C_parts.append(np.stack([r.C[:, 3 * p : 3 * p + 3] for p in range(parts)]))
        self.x_ref = np.zeros(nx)
        self._x_ref_F = self.x_ref[nt:]
        self.h = np.zeros(nv + nc)
        self.h_E, self.h_c = self.h[:nv], self.h[nv:]
        self.tmax_ext = np.concatenate([np.zeros(6), params.tau_max])
        self.F_d_default = default_F_bal_d(params)
        self.F_d_default.setflags(write=False)
        self._shapes = ((nv, nf), (nv, nt), (nv,), (len(self.rows), 3, 3), (nf,))

        # Certification (see CERT_REL_TOL): a row passes when its residual is ≤ its limit, i.e.
        # v = (|u| − lim_E, C̃ w̃ − c_tol, ‖f̃_t‖ − μ f̃_z − tol_f) ≤ 0 everywhere.
        mg = params.weight
        self.scale_E = np.concatenate([np.full(6, mg), params.tau_max])  # N | Nm·(1 m); τ_max
        lim_E = np.concatenate(
            [CERT_REL_TOL * self.scale_E[:6], (1.0 + CERT_REL_TOL) * params.tau_max]
        )
        scale_c = []
        for c, r in zip(params.contacts, self.rows):
            sc = np.where(r.moment, mg * c.cop_length, mg)
            sc[r.n_lin :] = np.inf  # cone rows: checked as a cone
            scale_c.append(sc)
        self.scale_c = np.concatenate(scale_c)
        self.tol_f = CERT_REL_TOL * mg
        self.lim_all = np.concatenate([lim_E, self.c_rows + CERT_REL_TOL * self.scale_c])
        self.set_cost(params)

    # ------------------------------------------------------------------ the cost

    def set_cost(self, p: QPParams) -> None:
        """P = 2 diag(w, Q) over (δ, y); the scaling S = diag(P)^(-1/2) makes it the identity."""
        nt, nv, nc = self.n_tasks, self.nv, self.nc
        self.params = p
        self.w = p.task_weights
        P_diag = 2.0 * np.concatenate([self.w, p.Q])
        S = 1.0 / np.sqrt(P_diag)
        self.P_hat = P_diag * S**2  # Hessian in x̂ (= 1 up to round-off)
        self.neg_S_d = -S[:nt]
        self.S_signed = np.concatenate([self.neg_S_d, S[nt:]])  # x̂ of (−s, F_bal) → (s, F_bal)
        self.S_y = S[nt:]
        self.inv_S_d = 1.0 / S[:nt]  # bound δ ≤ 1 → δ̂ ≤ 1/S_δ
        self.D[nv + nc :, :nt] = np.diag(S[:nt])  # Clarabel's rows 0 ≤ δ ≤ 1, in units of δ
        # per contact: if each part (f, m) is isotropic (the usual Q), the column scaling commutes
        # with R: fold it into C̃; otherwise scale Rᵀ's columns every step
        self._C_fm, self._S_fm = [], []
        for C_parts, fc in zip(self._C_parts, self.force_cols):
            S_fm = S[fc].reshape(-1, 3)  # (part, axis)
            iso = bool(np.all(S_fm == S_fm[:, :1]))
            self._C_fm.append(np.ascontiguousarray(C_parts * S_fm[:, :1, None]) if iso else C_parts)
            self._S_fm.append(None if iso else S_fm[:, None, :])
        self.x_ref[:nt] = -1.0 / S[:nt]
        self.q_lin_hat = p.relax_linear * self.w * S[:nt]  # linear cost in δ̂

    # ------------------------------------------------------------------ one step

    def inputs(self, p: WrenchProblem):
        """The step's arrays ``(Xi_bal, W, g, R_c, F_bal_d)``, shapes checked."""
        instance(p, WrenchProblem, "problem", QPError, "WrenchProblem(Xi_bal, W, g, R_c, F_bal_d)")
        try:
            Xi, W, g, R = (float_array(a) for a in (p.Xi_bal, p.W, p.g, p.R_c))
            F_d = self.F_d_default if p.F_bal_d is None else float_array(p.F_bal_d)
        except NotNumbers as why:
            raise QPError(f"WrenchProblem fields must be arrays of numbers, got {why}") from None
        if (Xi.shape, W.shape, g.shape, R.shape, F_d.shape) != self._shapes:
            tasks = "/".join(self.params.tasks)
            contacts = "/".join(c.name for c in self.params.contacts)
            for name, a, shape, what in zip(
                ("Xi_bal", "W", "g", "R_c", "F_bal_d"),
                (Xi, W, g, R, F_d),
                self._shapes,
                (
                    f"J_balᵀ, contacts {contacts}",
                    f"projected task forces, columns {tasks}",
                    "gravity vector",
                    f"world-from-contact rotations, {contacts}",
                    "desired contact forces",
                ),
            ):
                if a.shape != shape:
                    raise QPError(
                        f"WrenchProblem.{name} has shape {a.shape}, expected {shape} ({what}; nv = {self.nv})"
                    )
        return Xi, W, g, R, F_d

    def assemble(self, problem: WrenchProblem):
        """Write the step's data into ``D`` and ``h`` (in place, in the scaled variables). Returns the
        raw ``(Xi_bal, g, F_bal^d)``. Raises :class:`QPError` on bad shapes or NaN/Inf."""
        Xi, W, g, R, F_d = self.inputs(problem)
        np.multiply(W, self.neg_S_d, out=self.D_W)
        np.multiply(Xi, self.S_y, out=self.D_Xi)
        for k, (C_fm, S_fm, win) in enumerate(zip(self._C_fm, self._S_fm, self._windows)):
            Rt = R[k].T
            np.matmul(C_fm, Rt if S_fm is None else Rt * S_fm, out=win)
        np.divide(F_d, self.S_y, out=self._x_ref_F)
        h = self.Dv.dot(self.x_ref, out=self.h)
        np.subtract(g, self.h_E, out=self.h_E)
        if not math.isfinite(h.dot(h)) and not np.isfinite(h).all():
            # h carries every entry of Xi, W, g, R_c and F_bal^d (NaN·0 = NaN): one dot product
            # checks them all (when it overflows, the entries are looked at one by one).
            _raise_non_finite(Xi, W, g, R, F_d)
        return Xi, g, F_d


def _raise_non_finite(Xi, W, g, R, F_d):
    for name, a in (("Xi_bal", Xi), ("W", W), ("g", g), ("R_c", R), ("F_bal_d", F_d)):
        bad = int(np.count_nonzero(~np.isfinite(a)))
        if bad:
            raise QPError(
                f"WrenchProblem.{name} has {bad} NaN/Inf entries: the controller state or a task "
                f"wrench is not finite; check the state and the references"
            )
    raise QPError(
        "WrenchProblem entries overflow when combined (|values| ~1e300): check units and state"
    )
