"""Wrench-distribution QP of the balancing level: eqs. (11)-(16) with the soft constraints of Sec. II-E.

The control input is eq. (10), ``u = g − Ξ F``. The lower task wrenches reach this module already
mapped to generalized forces (the columns of ``W``), so only ``F_bal`` and one scale factor
``s_k ∈ [0, 1]`` per task wrench ("clipped without changing its orientation", Sec. II-E) are
decided here::

    min   (F_bal − F_bal^d)ᵀ Q (F_bal − F_bal^d) + Σ_k w_k (1 − s_k)²                  eq. (12)
    s.t.  Xi_bal[:6] F_bal + W[:6] s = g[:6]                                            eq. (11)
          per contact, in its frame (f̃, m̃) = (R_cᵀ f, R_cᵀ m) (a point: f̃ = R_cᵀ f):
            f_min ≤ f̃_z ≤ f_max                                                        eq. (13)
            ‖(f̃_x, f̃_y)‖ ≤ μ f̃_z  (cone)   or   |f̃_x|, |f̃_y| ≤ μ f̃_z  (pyramid)       eq. (14)
            a sole: px_min f̃_z ≤ −m̃_y ≤ px_max f̃_z,  py_min f̃_z ≤ m̃_x ≤ py_max f̃_z    eq. (15)
          |τ| ≤ τ_max,   τ = g[6:] − Xi_bal[6:] F_bal − W[6:] s                         eqs. (16), (17)
          0 ≤ s ≤ 1

(eq. 15 is the CoP ``p_x = −m̃_y/f̃_z``, ``p_y = m̃_x/f̃_z`` in the sole rectangle, multiplied out by
``f̃_z > 0``.) Shapes and frames, ``nv = 6 + n``:

- ``Xi_bal ∈ R^{nv×n_force}`` is ``J_balᵀ``; ``F_bal`` stacks, per contact in declaration order,
  the wrench ``(f, m)`` the ground applies to a sole at its frame origin, or the force ``f`` at a
  point contact, in world axes (``LOCAL_WORLD_ALIGNED``) [N, Nm].
- ``W ∈ R^{nv×n_tasks}``: the generalized force of each lower task wrench, already projected
  (``N_k J_kᵀ F_k``), a column per task in declaration order (``QPParams.tasks``). A column may be
  zero (HRO has no posture; a task outside the hierarchy).
- ``g ∈ R^nv`` the gravity vector; ``R_c ∈ R^{n_contacts×3×3}`` the world-from-contact rotations
  (a point contact: its constant surface rotation).

Formulation choices (each measured on Talos with the QP alone):

- The variables are deviations, ``δ = 1 − s`` and ``y = F_bal − F_bal^d``, so the cost has no
  linear term and no large constant (``Σ w_k`` ≈ 1e8 would make Clarabel's relative gap
  tolerance worth newtons of ``F_bal``).
- They are scaled, ``x = S x̂`` with ``S = diag(P)^(-1/2)``, so that the Hessian is the identity:
  the weights span 1e-3..1e8, and unscaled, DAQP's absolute tolerances make it wander among the
  nearly degenerate bounds of ``s`` (~55 iterations hot-started instead of 1); Clarabel, scaled
  and with its own equilibration off, needs 12 iterations instead of 22 (its cost scale and
  settings, see :class:`~hierbal_cli.qp.backends.clarabel_.ClarabelBackend`, bring that to 7–8).
- The constant part of the contact rows (contact frame) is built once; per step only the rotations
  ``R_c`` and the data blocks are written into the preallocated staging matrix ``D`` of a
  :class:`~hierbal_cli.qp.staging.StagedProblem`, which is DAQP's constraint matrix as is; Clarabel's is a fixed CSC pattern whose values are gathered
  from ``D`` and updated in place (``solver.update``: ~10 µs against ~100 µs for a new solver).
- An all-zero column of ``W`` (HRO has no posture wrench) reports ``s_k = 1``: its scale has no
  effect, and the interior point would otherwise return an arbitrary ~1e-6 relaxation.
- The torque rows of the joints outside every contact's chain (arms, torso) depend on ``s`` only;
  while no ``s ∈ [0, 1]^n_tasks`` can take them to their limits, Clarabel solves without them (52 instead
  of 84 rows on Talos, see :class:`~hierbal_cli.qp.backends.clarabel_.ClarabelBackend`). The certificate always checks every row.
- Each contact's f_max row (its largest normal force) is a row of ``D`` and of DAQP's problem;
  Clarabel solves without them first and again with them only when its answer breaks one (the
  problem without them is a relaxation, so an answer that meets them is the optimum).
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

from ..arguments import instance, shown
from ..errors import QPError
from .backends import make_backend
from .params import FRICTION_MODELS, QP_SOLVERS, RELAXED_TOL, S_CLIP_TOL, QPParams
from .problem import WrenchProblem
from .result import QPResult, _describe, _readonly, certificate_spec
from .staging import StagedProblem

# =========================================================================== the QP


class WrenchDistributionQP:
    """Solves eqs. (11)-(16) once per control step with a preallocated workspace.

    ``backend``: one of :data:`QP_SOLVERS`. ``friction``: ``"cone"`` (Clarabel's default) or
    ``"pyramid"`` (the only choice of DAQP). ``settings``: solver settings — Clarabel
    ``DefaultSettings`` attributes plus ``objective_scale`` and ``rebuild`` (see
    :class:`~hierbal_cli.qp.backends.clarabel_.ClarabelBackend`), or DAQP ``Model.settings`` keys.
    The problem is staged once (:class:`~hierbal_cli.qp.staging.StagedProblem`, ``self.staged``)
    and the backend receives it; the solver workspace is created at the first :meth:`solve` and
    then only updated. One instance per control loop: it holds the hot-start working set and the
    last certified solution.
    """

    def __init__(
        self,
        params: QPParams,
        backend: str = "clarabel",
        friction: str | None = None,
        settings: Mapping[str, object] | None = None,
    ):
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
        self.params = params
        self.staged = st = StagedProblem(params, friction)
        self.n, self.nv = st.n, st.nv
        self._tasks = params.tasks
        # one residual vector v, one max: v = ([|u|; C̃ w̃] − lim_all, cone rows) ≤ 0
        self._viol = np.empty(st.nv + st.nc + st.cone_rows.shape[0])
        self._viol_lin, self._viol_s = self._viol[: st.nv + st.nc], self._viol[st.nv + st.nc :]
        self._cone = st.cone_rows.T + st.nv  # (3, cones): rows of r
        self._spec = certificate_spec(st)
        self._impl = make_backend(backend, st, dict(settings or {}))
        self._last_valid: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._failures = 0

    @property
    def n_setups(self) -> int:
        """Solver set-ups so far: DAQP workspaces; Clarabel patterns (each with its row-set
        workspaces, see ClarabelBackend) — 1 unless the Clarabel pattern had to grow."""
        return self._impl.n_setups

    # ------------------------------------------------------------------ configuration

    def set_relax_weights(self, weights: Mapping[str, float]) -> None:
        """Change the soft-constraint weights (task → w_k, in relax order); takes effect at the next solve."""
        self.params = self.params.with_relax_weights(weights)
        self.staged.set_cost(self.params)
        self._impl.cost_changed()

    def reset(self) -> None:
        """Forget the last certified solution and the working set (e.g. after a contact switch)."""
        self._last_valid = None
        self._failures = 0
        self._impl.reset()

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
        Xi, g, F_d = self.staged.assemble(problem)
        return self._solve_assembled(t0, Xi, g, F_d, retry=True)

    def assemble(self, problem: WrenchProblem):
        """Stage ``problem`` (:meth:`StagedProblem.assemble`); returns the raw ``(Xi_bal, g, F_bal^d)``."""
        return self.staged.assemble(problem)

    def _solve_assembled(self, t0, Xi, g, F_d, retry):
        """Solve the assembled step, certify the answer from the staging data and return the result (or
        the fallback). One function on purpose: it runs at 1 kHz and its steps share a dozen arrays;
        split, the calls and the passing of those arrays cost microseconds per step."""
        st = self.staged
        nv, nt = st.nv, st.n_tasks
        # ---- solve
        try:
            a = self._impl.solve()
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
            z = x + st.x_ref  # x̂ of (−s, F_bal)
            sF = z * st.S_signed  # (s, F_bal)
            s_raw = sF[:nt].tolist()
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
                np.divide(s_list, st.neg_S_d, out=z[:nt])
            r = st.Dv.dot(z)  # (W s + Xi F, C̃ w̃ per contact), a new array
            u = np.subtract(g, r[:nv])  # eq. (10): u[:6] must vanish (11), u[6:] = τ (17)
            rc = r[nv:]
            np.abs(u, out=r[:nv])  # r = [|u|; C̃ w̃]
            v = self._viol
            np.subtract(r, st.lim_all, out=self._viol_lin)
            if self._cone.size:
                k = self._cone
                vs = np.hypot(r[k[1]], r[k[2]], out=self._viol_s)
                vs -= r[k[0]]
                vs -= st.tol_f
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
                relaxed = {
                    t: 1.0 - sk for t, sk in zip(self._tasks, s_list) if sk < 1.0 - RELAXED_TOL
                }
            if not passed and u is not None and status in ("solved", "almost_solved"):
                status = "inaccurate"
                msg = "certification failed: " + _describe(u, rc, s_viol, self._spec)

        ok = passed and (status == "solved" or status == "almost_solved")
        if not ok and retry and self._impl.retry(status):
            return self._solve_assembled(t0, Xi, g, F_d, retry=False)
        if ok:
            F_out = sF[nt:]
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
                F_out, s_out = _readonly(F_d.copy()), _readonly(np.zeros(nt))
                tau_max = self.params.tau_max
                tau_out = _readonly(np.clip(g[6:] - Xi[6:] @ F_d, -tau_max, tau_max))
            relaxed = {
                t: 1.0 - sk for t, sk in zip(self._tasks, s_out.tolist()) if sk < 1.0 - RELAXED_TOL
            }
        return QPResult(
            F_bal=F_out,
            s=s_out,
            tau=tau_out,
            status=status,
            ok=ok,
            fallback=not ok,
            backend=self.backend,
            friction=self.friction,
            iterations=int(iters),
            setup_time_s=t_setup,
            build_time_s=t_build,
            solve_time_s=t_solve,
            total_time_s=time.perf_counter() - t0,
            s_violation=s_viol,
            relaxed=relaxed,
            consecutive_failures=self._failures,
            message=msg,
            _u=u,
            _rc=rc,
            _spec=self._spec,
        )
