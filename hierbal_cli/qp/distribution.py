"""Wrench-distribution QP of the balancing level: eqs. (11)-(16) with the soft constraints of Sec. II-E.

The control input is eq. (10), ``u = g − Ξ F``. The lower task wrenches reach this module already
mapped to generalized forces (the columns of ``W``), so only ``F_bal`` and one scale factor
``s_k ∈ [0, 1]`` per task wrench ("clipped without changing its orientation", Sec. II-E) are
decided here::

    min   (F_bal − F_bal^d)ᵀ Q (F_bal − F_bal^d) + Σ_k w_k (1 − s_k)²                  eq. (12)
    s.t.  Xi_bal[:6] F_bal + W[:6] s = g[:6]                                            eq. (11)
          per sole, in the sole frame (f̃, m̃) = (R_wsᵀ f, R_wsᵀ m):
            f̃_z ≥ f_min                                                                eq. (13)
            ‖(f̃_x, f̃_y)‖ ≤ μ f̃_z  (cone)   or   |f̃_x|, |f̃_y| ≤ μ f̃_z  (pyramid)       eq. (14)
            px_min f̃_z ≤ −m̃_y ≤ px_max f̃_z,  py_min f̃_z ≤ m̃_x ≤ py_max f̃_z           eq. (15)
          |τ| ≤ τ_max,   τ = g[6:] − Xi_bal[6:] F_bal − W[6:] s                         eqs. (16), (17)
          0 ≤ s ≤ 1

(eq. 15 is the CoP ``p_x = −m̃_y/f̃_z``, ``p_y = m̃_x/f̃_z`` in the sole rectangle, multiplied out by
``f̃_z > 0``.) Shapes and frames, ``nv = 6 + n``:

- ``Xi_bal ∈ R^{nv×12}`` is ``J_balᵀ``; ``F_bal = (f_l, m_l, f_r, m_r)`` is the wrench the ground
  applies to each sole at the sole frame origin in world axes (``LOCAL_WORLD_ALIGNED``) [N, Nm].
- ``W ∈ R^{nv×3}``: the generalized force of each lower task wrench, already projected
  (``N_k J_kᵀ F_k``), columns in the order :data:`TASKS`. A column may be zero (HRO has no posture).
- ``g ∈ R^nv`` the gravity vector; ``R_ws ∈ R^{2×3×3}`` the world-from-sole rotations (left, right).

Formulation choices (each measured on Talos with the QP alone):

- The variables are deviations, ``δ = 1 − s`` and ``y = F_bal − F_bal^d``, so the cost has no
  linear term and no large constant (``Σ w_k`` ≈ 1e8 would make Clarabel's relative gap
  tolerance worth newtons of ``F_bal``).
- They are scaled, ``x = S x̂`` with ``S = diag(P)^(-1/2)``, so that the Hessian is the identity:
  the weights span 1e-3..1e8, and unscaled, DAQP's absolute tolerances make it wander among the
  nearly degenerate bounds of ``s`` (~55 iterations hot-started instead of 1); Clarabel, scaled
  and with its own equilibration off, needs 12 iterations instead of 22 (its cost scale and
  settings, see :class:`~hierbal_cli.qp.backends.clarabel_.ClarabelBackend`, bring that to 7–8).
- The constant part of the contact rows (sole frame) is built once; per step only the rotation
  ``R_ws`` and the data blocks are written into a preallocated staging matrix ``D``, which is
  DAQP's constraint matrix as is; Clarabel's is a fixed CSC pattern whose values are gathered
  from ``D`` and updated in place (``solver.update``: ~10 µs against ~100 µs for a new solver).
- An all-zero column of ``W`` (HRO has no posture wrench) reports ``s_k = 1``: its scale has no
  effect, and the interior point would otherwise return an arbitrary ~1e-6 relaxation.
- The torque rows of the joints outside both soles' chains (arms, torso) depend on ``s`` only;
  while no ``s ∈ [0, 1]³`` can take them to their limits, Clarabel solves without them (52 instead
  of 84 rows on Talos, see :class:`~hierbal_cli.qp.backends.clarabel_.ClarabelBackend`). The certificate always checks every row.
- The certificate is one product of ``D`` with the answer and one max over the stacked residuals
  (:meth:`WrenchDistributionQP._solve_assembled`); the detailed numbers are derived when read.

Backends (one section each behind one signature): ``"clarabel"`` (default; the exact
second-order friction cone, or the pyramid with ``friction="pyramid"``) and ``"daqp"`` (dual
active set, pyramid only, hot-started from the previous working set).

Every answer is certified by this module — not by the solver — and a failure never yields NaN:
see :meth:`WrenchDistributionQP.solve`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping

import numpy as np
from numpy.lib.stride_tricks import as_strided

from ..arguments import NotNumbers, float_array, instance, shown
from ..errors import QPError
from .backends import make_backend
from .params import (
    CERT_REL_TOL,
    FRICTION_MODELS,
    QP_SOLVERS,
    RELAXED_TOL,
    S_CLIP_TOL,
    TASKS,
    QPParams,
    default_F_bal_d,
)
from .problem import WrenchProblem, sole_rows
from .result import QPResult, _describe, _readonly, certificate_spec

# =========================================================================== the QP


class WrenchDistributionQP:
    """Solves eqs. (11)-(16) once per control step with a preallocated workspace.

    ``backend``: one of :data:`QP_SOLVERS`. ``friction``: ``"cone"`` (Clarabel's default) or
    ``"pyramid"`` (the only choice of DAQP). ``settings``: solver settings — Clarabel
    ``DefaultSettings`` attributes plus ``objective_scale`` and ``rebuild`` (see
    :class:`~hierbal_cli.qp.backends.clarabel_.ClarabelBackend`), or DAQP ``Model.settings`` keys. The solver workspace is created
    at the first :meth:`solve` and then only updated. One instance per control loop: it holds
    the hot-start working set and the last certified solution.
    """

    def __init__(
        self,
        params: QPParams,
        backend: str = "clarabel",
        friction: str | None = None,
        settings: Mapping[str, object] | None = None,
    ):
        """Build the constant rows, the staging matrix and its strided views, the certificate's limits
        and the backend. One function on purpose: the views alias one preallocated matrix, and
        building them in one place keeps their shapes and strides next to each other."""
        instance(params, QPParams, "params", QPError, "build them with QPParams.from_robot(robot)")
        if settings is not None:
            instance(settings, Mapping, "settings", QPError, "a dict of the backend's settings")
        if not isinstance(backend, str) or backend not in QP_SOLVERS:
            raise QPError(
                f"unknown QP backend {shown(backend)}: use one of {', '.join(QP_SOLVERS)}"
            )
        if friction is None:
            friction = "cone" if backend == "clarabel" else "pyramid"
        if not isinstance(friction, str) or friction not in FRICTION_MODELS:
            raise QPError(
                f"unknown friction model {shown(friction)}: use one of {', '.join(FRICTION_MODELS)}"
            )
        if backend == "daqp" and friction == "cone":
            raise QPError(
                "backend 'daqp' solves only friction='pyramid': use backend='clarabel' for the cone"
            )
        self.backend, self.friction = backend, friction
        self.n, self.nv = params.n, params.nv
        nv = self.nv

        C, c, is_moment, K = sole_rows(params.contact, friction)
        nl = C.shape[0]
        ns = 0 if K is None else 3
        npr = nl + ns  # staging rows per sole
        self.n_lin, self.n_soc, self.npr, self.nc = nl, ns, npr, 2 * npr
        nc = self.nc
        C_all = C if K is None else np.vstack([C, K])
        self._C_fm = np.stack([C_all[:, :3], C_all[:, 3:]])  # (part f|m, npr, 3), sole frame
        self._c_lin2 = np.concatenate([c, c])  # (2 nl,)

        # Staging matrix D, in the scaled variables x̂ = (δ̂, ŷ), C order; rows
        #   [0, nv)         [−W S_δ, Xi_bal S_y]                        eqs. (11) and (16)
        #   [nv, nv + nc)   per sole: [C̃; K] blockdiag(Rᵀ, Rᵀ) S_y      contact rows, sole frame
        #   [nv + nc, +3)   [diag(S_δ), 0]                               δ = S_δ δ̂ (set with the cost)
        D = np.zeros((nv + nc + 3, 15))
        self._D, self._Dflat, self._Dv = D, D.reshape(-1), D[: nv + nc]
        self._D_W, self._D_Xi = D[:nv, :3], D[:nv, 3:]
        rs, cs = D.strides
        self._D_contact = as_strided(  # (sole, part f|m, row, col) window on the sole blocks of D
            D[nv:, 3:],
            shape=(2, 2, npr, 3),
            strides=(npr * rs + 6 * cs, 3 * cs, rs, cs),
            writeable=True,
        )
        self._Rt_s = np.empty((2, 2, 3, 3))  # R_wsᵀ with the column scaling of f and m
        self._x_ref = np.zeros(15)  # x̂ of (s = 0, F_bal^d): D x̂_ref = (W 1 + Xi F_d, C_R F_d)
        self._x_ref_F = self._x_ref[3:]
        self._h = np.zeros(nv + nc)
        self._h_E, self._h_c = (
            self._h[:nv],
            self._h[nv:],
        )  # after assembly: rE = g − W 1 − Xi F_d, C_R F_d
        self._tmax_ext = np.concatenate([np.zeros(6), params.tau_max])  # (nv,)
        self._F_d_default = _readonly(default_F_bal_d(params.mass))
        self._shapes = ((nv, 12), (nv, 3), (nv,), (2, 3, 3), (12,))  # Xi_bal, W, g, R_ws, F_bal_d

        # Certification (see CERT_REL_TOL): a row passes when its residual is ≤ its limit, i.e.
        # v = (|u| − lim_E, C̃ w̃ − c_tol, ‖f̃_t‖ − μ f̃_z − tol_f) ≤ 0 everywhere.
        mg = params.weight
        cop_len = max(
            abs(v)
            for v in (*params.contact.px, *params.contact.py, params.contact.mu_torsion or 0.0)
        )
        self._scale_E = np.concatenate(
            [np.full(6, mg), params.tau_max]
        )  # eq. (11) N | Nm·(1 m); τ_max
        self._lim_E = np.concatenate(
            [CERT_REL_TOL * self._scale_E[:6], (1.0 + CERT_REL_TOL) * params.tau_max]
        )
        scale_c = np.where(is_moment, mg * cop_len, mg)
        if ns:
            scale_c = np.concatenate([scale_c, np.full(3, np.inf)])  # SOC rows: checked as a cone
        c_all = np.concatenate([c, np.zeros(ns)])
        self._scale_c = np.concatenate([scale_c, scale_c])
        self._c_tol = (
            np.concatenate([c_all, c_all]) + CERT_REL_TOL * self._scale_c
        )  # inf on SOC rows
        self._tol_f = CERT_REL_TOL * mg
        # One residual vector v, one max: v = ([|u|; C̃ w̃] − [lim_E; c_tol], cone rows) ≤ 0.
        self._lim_all = np.concatenate([self._lim_E, self._c_tol])  # (nv + nc,)
        self._viol = np.empty(nv + nc + (2 if ns else 0))
        self._viol_lin, self._viol_s = self._viol[: nv + nc], self._viol[nv + nc :]
        self._spec = certificate_spec(params, friction)

        self._settings = dict(settings or {})
        self.params = params
        self._set_cost(params)
        self._impl = make_backend(backend, self)
        self._last_valid: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._failures = 0
        # solver set-ups: DAQP workspaces; Clarabel patterns (each with up to two row-set
        # workspaces, see ClarabelBackend) — 1 unless the Clarabel pattern had to grow
        self.n_setups = 0

    # ------------------------------------------------------------------ configuration

    def _set_cost(self, p: QPParams):
        """P = 2 diag(w, Q, Q) over (δ, y); the scaling S = diag(P)^(-1/2) makes it the identity."""
        self._w = np.array([p.relax_weights[t] for t in TASKS])
        self._P_diag = 2.0 * np.concatenate([self._w, p.Q_sole, p.Q_sole])
        self._S = 1.0 / np.sqrt(self._P_diag)
        self._P_hat = self._P_diag * self._S**2  # Hessian in x̂ (= 1 up to round-off)
        self._neg_S_d = -self._S[:3]
        self._S_signed = np.concatenate(
            [self._neg_S_d, self._S[3:]]
        )  # x̂ of (−s, F_bal) → (s, F_bal)
        self._S_y = self._S[3:]
        self._inv_S_d = 1.0 / self._S[:3]  # bound δ ≤ 1 → δ̂ ≤ 1/S_δ
        self._D[self.nv + self.nc :, :3] = np.diag(
            self._S[:3]
        )  # Clarabel's rows 0 ≤ δ ≤ 1, in units of δ
        S_fm = self._S_y[:6].reshape(2, 3)  # (part f|m, world axis), both soles alike
        # If each part is isotropic (the usual Q), the column scaling commutes with R: fold it into C̃.
        self._iso = bool(np.all(S_fm == S_fm[:, :1]))
        self._Cfm = np.ascontiguousarray(
            self._C_fm * S_fm[:, :1, None] if self._iso else self._C_fm
        )
        self._S_fm = S_fm[None, :, None, :]  # broadcast over (sole, part, row, col)
        self._x_ref[:3] = -1.0 / self._S[:3]
        self._q_lin_hat = p.relax_linear * self._w * self._S[:3]  # linear cost in δ̂

    def set_relax_weights(self, weights: Mapping[str, float]) -> None:
        """Change the soft-constraint weights (task → w_k); takes effect at the next solve."""
        p = self.params
        self.params = QPParams(p.contact, p.tau_max, p.mass, p.Q_sole, weights, p.relax_linear)
        self._set_cost(self.params)
        self._impl.cost_changed()

    def reset(self) -> None:
        """Forget the last certified solution and the working set (e.g. after a contact switch)."""
        self._last_valid = None
        self._failures = 0
        self._impl.reset()

    # ------------------------------------------------------------------ input checks

    def _inputs(self, p: WrenchProblem):
        instance(p, WrenchProblem, "problem", QPError, "WrenchProblem(Xi_bal, W, g, R_ws, F_bal_d)")
        try:
            Xi, W, g, R = (float_array(a) for a in (p.Xi_bal, p.W, p.g, p.R_ws))
            F_d = self._F_d_default if p.F_bal_d is None else float_array(p.F_bal_d)
        except NotNumbers as why:
            raise QPError(f"WrenchProblem fields must be arrays of numbers, got {why}") from None
        if (Xi.shape, W.shape, g.shape, R.shape, F_d.shape) != self._shapes:
            nv = self.nv
            for name, a, shape, what in (
                ("Xi_bal", Xi, (nv, 12), "J_balᵀ"),
                ("W", W, (nv, 3), "projected task forces, columns " + "/".join(TASKS)),
                ("g", g, (nv,), "gravity vector"),
                ("R_ws", R, (2, 3, 3), "world-from-sole rotations, left/right"),
                ("F_bal_d", F_d, (12,), "desired sole wrenches"),
            ):
                if a.shape != shape:
                    raise QPError(
                        f"WrenchProblem.{name} has shape {a.shape}, expected {shape} ({what}; nv = {nv})"
                    )
        return Xi, W, g, R, F_d

    @staticmethod
    def _raise_non_finite(Xi, W, g, R, F_d):
        for name, a in (("Xi_bal", Xi), ("W", W), ("g", g), ("R_ws", R), ("F_bal_d", F_d)):
            bad = int(np.count_nonzero(~np.isfinite(a)))
            if bad:
                raise QPError(
                    f"WrenchProblem.{name} has {bad} NaN/Inf entries: the controller state or a task "
                    f"wrench is not finite; check the state and the references"
                )
        raise QPError(
            "WrenchProblem entries overflow when combined (|values| ~1e300): check units and state"
        )

    # ------------------------------------------------------------------ the step

    def solve(self, problem: WrenchProblem) -> QPResult:
        """Solve one step and certify the answer.

        Bad input — wrong shapes, NaN/Inf anywhere — raises :class:`QPError` and nothing
        is solved. Solver trouble never raises and never gives NaN: when the solver fails, reports
        infeasibility or its answer fails the certification (:data:`CERT_REL_TOL`), the result has
        ``ok=False``, ``fallback=True``, the reason in ``status``/``message``, and its ``F_bal``,
        ``s``, ``tau`` are **this instance's last certified solution, unchanged** (hold the last
        command through the missed step). Before any certified solution they are ``F_bal^d``,
        ``s = 0`` and ``τ = clip(g[6:] − Xi_bal[6:] F_bal^d, ±τ_max)``. ``consecutive_failures``
        counts the failed steps in a row, for the caller to decide when to stop. ``relaxed``
        always describes the returned ``s``.

        The certificate is computed from the staging matrix, i.e. from this step's data as
        assembled here — never from the solver's internal (scaled, equilibrated) copy or its own
        residuals. (The tests check the assembly against the raw inputs.)
        """
        t0 = time.perf_counter()
        Xi, g, F_d = self.assemble(problem)
        return self._solve_assembled(t0, Xi, g, F_d, retry=True)

    def assemble(self, problem: WrenchProblem):
        """Write the step's data into the staging matrix ``D`` and the right-hand sides ``h``
        (in place, in the scaled variables; see the module docstring). Returns the raw
        ``(Xi_bal, g, F_bal^d)``. Raises :class:`QPError` on bad shapes or NaN/Inf."""
        Xi, W, g, R, F_d = self._inputs(problem)
        Dv = self._Dv
        # ---- assemble into D (in place); h = D x̂_ref, then h_E = g − W 1 − Xi F_d
        np.multiply(W, self._neg_S_d, out=self._D_W)
        np.multiply(Xi, self._S_y, out=self._D_Xi)
        Rt = R.transpose(0, 2, 1)[:, None]
        if not self._iso:
            Rt = np.multiply(Rt, self._S_fm, out=self._Rt_s)
        np.matmul(self._Cfm, Rt, out=self._D_contact)
        np.divide(F_d, self._S_y, out=self._x_ref_F)
        h = Dv.dot(self._x_ref, out=self._h)
        np.subtract(g, self._h_E, out=self._h_E)
        if not math.isfinite(h.dot(h)) and not np.isfinite(h).all():
            # h carries every entry of Xi, W, g, R_ws and F_bal^d (NaN·0 = NaN): one dot product
            # checks them all (when it overflows, the entries are looked at one by one).
            self._raise_non_finite(Xi, W, g, R, F_d)
        return Xi, g, F_d

    def _solve_assembled(self, t0, Xi, g, F_d, retry):
        """Solve the assembled step, certify the answer from the staging data and return the result (or
        the fallback). One function on purpose: it runs at 1 kHz and its steps share a dozen arrays;
        split, the calls and the passing of those arrays cost microseconds per step."""
        nv = self.nv
        # ---- solve
        try:
            a = self._impl.solve(self._h_E, self._h_c)
            x, status, iters, t_setup, t_solve, msg = (
                a.x,
                a.status,
                a.iterations,
                a.setup_time_s,
                a.solve_time_s,
                a.message,
            )
        except QPError:
            raise
        except Exception as exc:  # noqa: BLE001 — extension modules raise assorted types; reported below
            x, status, iters, t_setup, t_solve = None, "failed", 0, 0.0, 0.0
            msg = f"{type(exc).__name__}: {exc}".splitlines()[0]
        t_build = time.perf_counter() - t0 - t_setup - t_solve

        # ---- certify the answer: residuals from the staging data, independent of the solver
        u = rc = None
        passed = False
        s_viol = math.inf
        relaxed: dict[str, float] = {}
        if x is not None:
            z = x + self._x_ref  # x̂ of (−s, F_bal)
            sF = z * self._S_signed  # (s, F_bal)
            s_raw = sF[:3].tolist()
            fix = False
            unused = self._impl.unused_columns
            if unused is not None and True in unused:
                # s_k of an all-zero column of W has no effect and is 1 by definition (Clarabel's
                # value there is arbitrary within the loosened bound; reporting it would be noise).
                s_raw = [1.0 if uk else sk for sk, uk in zip(s_raw, unused)]
                fix = True
            s_lo, s_hi = min(s_raw), max(s_raw)
            s_viol = max(0.0, -s_lo, s_hi - 1.0)
            s_list = s_raw
            if s_viol > 0.0:  # clip into [0, 1]; the clipped answer is what gets certified
                s_list = [min(1.0, max(0.0, sk)) for sk in s_raw]
                fix = True
            if fix:
                np.divide(s_list, self._neg_S_d, out=z[:3])
            r = self._Dv.dot(z)  # (W s + Xi F, C̃ w̃ per sole), a new array
            u = np.subtract(g, r[:nv])  # eq. (10): u[:6] must vanish (11), u[6:] = τ (17)
            rc = r[nv:].reshape(2, self.npr)
            np.abs(u, out=r[:nv])  # r = [|u|; C̃ w̃]
            v = self._viol
            np.subtract(r, self._lim_all, out=self._viol_lin)
            if self.n_soc:
                nl = self.n_lin
                vs = np.hypot(rc[:, nl + 1], rc[:, nl + 2], out=self._viol_s)
                vs -= rc[:, nl]
                vs -= self._tol_f
            passed = np.maximum.reduce(v) <= 0.0 and s_viol <= S_CLIP_TOL  # False on NaN
            if not passed and not (
                math.isfinite(np.add.reduce(x)) and math.isfinite(np.add.reduce(r))
            ):
                status, msg, u, rc, s_viol, relaxed = (
                    "failed",
                    msg or "solver returned non-finite values",
                    None,
                    None,
                    math.inf,
                    {},
                )
            elif s_lo < 1.0 - RELAXED_TOL:
                relaxed = {t: 1.0 - sk for t, sk in zip(TASKS, s_list) if sk < 1.0 - RELAXED_TOL}
            if not passed and u is not None and status in ("solved", "almost_solved"):
                status = "inaccurate"
                msg = "certification failed: " + _describe(u, rc, s_viol, self._spec)

        ok = passed and (status == "solved" or status == "almost_solved")
        if not ok and retry and self._impl.retry(status):
            return self._solve_assembled(t0, Xi, g, F_d, retry=False)
        if ok:
            F_out = sF[3:]
            F_out.setflags(write=False)
            s_out = np.array(s_list)
            s_out.setflags(write=False)
            tau_out = u[6:]
            tau_out.setflags(write=False)
            self._last_valid = (F_out, s_out, tau_out)
            self._failures = 0
        else:
            self._failures += 1
            self._impl.after_failure()
            if self._last_valid is not None:
                F_out, s_out, tau_out = self._last_valid
            else:
                F_out, s_out = _readonly(F_d.copy()), _readonly(np.zeros(3))
                tau_max = self.params.tau_max
                tau_out = _readonly(np.clip(g[6:] - Xi[6:] @ F_d, -tau_max, tau_max))
            relaxed = {
                t: 1.0 - sk for t, sk in zip(TASKS, s_out.tolist()) if sk < 1.0 - RELAXED_TOL
            }
        # Positional, in QPResult's field order (keyword arguments cost 1 µs more per step).
        return QPResult(
            F_out,
            s_out,
            tau_out,
            status,
            ok,
            not ok,
            self.backend,
            self.friction,
            int(iters),
            t_setup,
            t_build,
            t_solve,
            time.perf_counter() - t0,
            s_viol,
            relaxed,
            self._failures,
            msg,
            u,
            rc,
            self._spec,
        )
