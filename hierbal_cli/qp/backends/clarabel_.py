"""Clarabel backend of the wrench-distribution QP: interior point, exact friction cone (or the
pyramid), a fixed CSC pattern updated in place."""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Mapping
from typing import Any

import clarabel
import numpy as np
import scipy.sparse

from ...arguments import shown
from ...errors import QPError
from ..staging import StagedProblem
from .base import BackendAnswer

# =========================================================================== backend: Clarabel


CLARABEL_STATUS = {
    "Solved": "solved",
    "AlmostSolved": "almost_solved",
    "PrimalInfeasible": "infeasible",
    "AlmostPrimalInfeasible": "infeasible",
    "MaxIterations": "max_iter",
    "MaxTime": "max_iter",
}


class ClarabelRows:
    """One row set of the Clarabel problem: its CSC pattern, the gather maps and the solver.

    ``jt``: the joints whose torque rows are in it; ``f_max``: whether the contacts' f_max rows
    are. Rows, in the order of ``b``: zero cone (6, eq. 11); nonnegative cone: −δ ≤ 0, δ ≤ 1,
    τ upper (jt), τ lower (jt), the linear contact rows (contact by contact); then one 3-D
    second-order cone per contact (friction; cone model only). Every step,
    ``A.data = sign · D[idx]`` and ``b = b0 + b_sign · h[b_idx]`` (``h = (h_E, h_c)``, the
    assembly's right-hand sides).
    """

    # set by ClarabelBackend._setup: the gather maps, the CSC data and b, the cones
    idx: np.ndarray  # entries of D (flat) gathered into A.data
    sign: np.ndarray
    b0: np.ndarray
    b_sign: np.ndarray
    b_idx: np.ndarray  # rows of h gathered into b
    b: np.ndarray
    Adata: np.ndarray
    A: Any  # scipy.sparse.csc_matrix (no type information)
    cones: list[Any]

    def __init__(self, jt: np.ndarray, f_max: bool):
        self.jt = jt
        self.f_max = f_max
        self.solver: Any = None  # clarabel.DefaultSolver (no type information), None before _setup
        self.can_update = False
        self.cost_dirty = False


class ClarabelBackend:
    """Interior point: ``min ½ x̂ᵀ(cI)x̂ + qᵀx̂  s.t.  A x̂ + z = b, z ∈ K``, a fixed CSC pattern.

    Rows (:class:`ClarabelRows`): zero cone (6, eq. 11); nonnegative cone: −δ ≤ 0, δ ≤ 1,
    τ upper, τ lower, the linear contact rows; then a 3-D second-order cone per contact
    (friction; cone model only).

    The pattern is dense where data change, except the joint rows of ``Xi_bal``: a joint outside
    a contact's kinematic chain has an exactly zero Jacobian column. That support is read per
    (joint, contact) block from the first problem. A later nonzero outside it is not looked for
    every step: the certificate is computed from the full data, so such an entry matters only if
    the step fails — then the pattern is checked, the solver set up again with the union (counted
    in ``n_setups``) and the step solved once more.

    Passive joints (outside every contact's chain: arms, torso) have torques
    ``τ_j = rE_j + W_j δ`` that depend on ``δ = 1 − s`` only. When none of them can reach its limit
    anywhere in the box ``0 ≤ δ ≤ 1`` (``|τ_j| ≤ τ_max,j`` at its ``2^n_tasks`` corners, checked
    every step; not tried beyond 10 tasks), their rows are implied by the bounds on δ and the step
    is solved without them (a second solver on the reduced rows: Talos 52 instead of 84 rows, 13
    iterations either way, ~25 % less solve time); otherwise with all rows.

    The f_max rows (the largest normal force of each contact) are left out first: the problem
    without them is a relaxation, so when its optimum meets every f_max row it is the optimum of
    the whole problem. Only when it does not is the step solved again with them (a row set of its
    own). On Talos (f_max 10 kN) they are never needed, and the problem Clarabel sees is the one
    of the two-sole controller, row for row. The certificate checks every row either way. Each
    row set gets its workspace at its first use (``n_setups`` counts patterns, not row-set
    workspaces).

    Each step gathers ``A.data`` from the staging matrix and calls ``solver.update`` (passing
    Python lists: Clarabel 0.11 converts a list ~4× faster than a NumPy array). Setting
    ``rebuild=True`` creates a fresh solver every step instead (measured ~100 µs slower).

    Settings: presolve and chordal decomposition off (they would change the row structure), one
    thread, equilibration off (on the scaled variables it *doubles* the iterations), static
    regularization off (see below), iterative refinement off (see below), and the cost multiplied
    by ``objective_scale``: ``"auto"`` (default) picks ``c`` from the previous step's optimal cost
    ``J`` so that ``c·J ≈ 2000``, within [1e-3, 1e4] — measured on Talos, a nominal step (J ≈ 20)
    needs 12 iterations at c = 1 and 7–8 at c = 100, while a heavily relaxed one (J ≈ 1e5..1e6)
    needs 13 at c = 1, 11 at c = 0.01 and up to 65 (some inaccurate) at c = 100. In closed loop
    the controller's ``F_bal^d`` is nearly optimal already (J ≈ 1e-9): 15 iterations at c = 1, 13
    at 100, 11 at 1e4 (9 for HRO; all five experiments × three hierarchies, no failure, the same
    metrics). A jump of J within one step (a step input that makes the QP give up a task) can
    leave ``c`` far too large — on strongly relaxed states 22 % of the solves fail at c = 100,
    83 % at c = 1e4 (early stop or a false infeasibility) — so a failed step is solved once more
    at c = 1, which solved every measured case (:meth:`retry`). A number fixes ``c`` (no retry).
    """

    AUTO_COST, AUTO_MIN, AUTO_MAX = 2000.0, 1e-3, 1e4
    MAX_BOX_TASKS = 10  # the passive-row test visits 2^n_tasks corners

    def __init__(self, staged: StagedProblem, settings: Mapping[str, object]):
        self.clarabel, self.sparse = clarabel, scipy.sparse
        self.st = staged
        self.n_setups = 0
        user = dict(settings)
        self.rebuild = bool(user.pop("rebuild", False))
        scale = user.pop("objective_scale", "auto")
        self.auto_scale = scale == "auto"
        self.objective_scale = 1.0
        if not self.auto_scale:
            try:
                self.objective_scale = (
                    float(scale) if isinstance(scale, (int, float, str)) else -1.0
                )
            except ValueError:  # a string that is not a number
                self.objective_scale = -1.0
        if not (math.isfinite(self.objective_scale) and self.objective_scale > 0):
            raise QPError(f"Clarabel objective_scale must be 'auto' or > 0, got {shown(scale)}")
        st = clarabel.DefaultSettings()
        st.verbose = False
        st.presolve_enable = False
        st.chordal_decomposition_enable = False
        st.equilibrate_enable = False
        # P̂ = c·I is positive definite, so the KKT matrix is quasi-definite and factorizes stably
        # without the static ε-shift (measured: same iterations, ~35 % less solve time). Without
        # the shift the factorization is of the exact KKT matrix, and the iterative refinement of
        # each direction only polishes round-off: off, it gives the same iterations and the same
        # answers to ~1e-12 (Talos, hand-sine run) for ~20 % less solve time.
        st.static_regularization_enable = False
        st.iterative_refinement_enable = False
        st.max_threads = 1
        st.direct_solve_method = "qdldl"
        for k, v in user.items():
            if not isinstance(k, str) or not hasattr(st, k):
                raise QPError(f"unknown Clarabel setting {shown(k)}: see clarabel.DefaultSettings")
            try:
                setattr(st, k, v)
            except (TypeError, ValueError, OverflowError):
                raise QPError(
                    f"Clarabel setting {k} = {shown(v)} has the wrong type: see "
                    f"clarabel.DefaultSettings().{k}"
                ) from None
        self.settings = st
        self.support: np.ndarray | None = (
            None  # (n, n_contacts) bool: joint j is in contact k's chain
        )
        self.sets: dict[tuple[bool, bool], ClarabelRows] = {}  # (reduced, f_max) → row set
        self.active: ClarabelRows | None = None
        self.unused = np.zeros(staged.n_tasks, dtype=bool)
        # this step's all-zero columns of W (list of n_tasks bools)
        self.unused_columns: list[bool] | None = None
        self.cost_changed()

    @property
    def solver(self):
        """The solver of the row set used in the last step (None before the first)."""
        return None if self.active is None else self.active.solver

    def cost_changed(self):
        st, c = self.st, self.objective_scale
        nx = st.nx
        self.P = self.sparse.csc_matrix(
            (c * st.P_hat, np.arange(nx), np.arange(nx + 1)), shape=(nx, nx)
        )
        self.q = np.zeros(nx)
        self.q[: st.n_tasks] = c * st.q_lin_hat
        for rows in self.sets.values():
            rows.cost_dirty = rows.solver is not None
        if getattr(self, "reducible", False):  # the weights moved the box of δ̂
            self._box_corners()

    def reset(self):
        pass  # interior point: nothing carried over between steps

    def after_failure(self):
        pass

    # ------------------------------------------------------------------ patterns

    def _grow_support(self):
        st = self.st
        n, nx = st.n, st.nx
        rows = st.D[6 : st.nv]
        support = np.stack([np.any(rows[:, fc] != 0, axis=1) for fc in st.force_cols], axis=1)
        self.support = support if self.support is None else (self.support | support)
        passive = np.flatnonzero(~self.support.any(axis=1))
        self.sets = {}
        self.reducible = bool(passive.size) and st.n_tasks <= self.MAX_BOX_TASKS
        self.active_joints = np.flatnonzero(self.support.any(axis=1))
        # the box test of the passive rows (_passive_rows_implied): their rows of D and rE, τ_max
        self.p_rows: np.ndarray | slice = 6 + passive
        if passive.size and np.array_equal(passive, np.arange(passive[0], passive[-1] + 1)):
            self.p_rows = slice(6 + passive[0], 7 + passive[-1])  # contiguous (Talos: torso, arms)
        self.p_tmax = st.params.tau_max[passive][:, None]
        # the corners of the box 0 ≤ δ ≤ 1, as columns (n_tasks, 2^n_tasks); in δ̂ they scale
        # with the cost (_box_corners)
        if self.reducible:
            self.corners = np.array(list(itertools.product((0.0, 1.0), repeat=st.n_tasks))).T
            self._box_corners()
        out = [
            (6 + j) * nx + col
            for j in range(n)
            for k, fc in enumerate(st.force_cols)
            if not self.support[j, k]
            for col in range(fc.start, fc.stop)
        ]
        self.out_idx = np.array(out, dtype=np.intp)  # entries of D that must stay zero
        self.n_setups += 1

    def _box_corners(self):
        """The corners of the box in the scaled variables, ``0 ≤ δ̂ ≤ 1/S_δ`` (set with the cost)."""
        self.box_corners = self.corners * self.st.inv_S_d[:, None]

    def _row_set(self, reduced: bool, f_max: bool) -> ClarabelRows:
        key = (reduced, f_max)
        rs = self.sets.get(key)
        if rs is None:
            jt = self.active_joints if reduced else np.arange(self.st.n)
            rs = self.sets[key] = ClarabelRows(jt, f_max)
        return rs

    def _row_list(self, rs: ClarabelRows):
        """Clarabel rows as (staging row of D, sign, column mask, b0, b_sign, h row), in b's order."""
        st, support = self.st, self.support
        if support is None:  # _grow_support sets it before any row set exists
            raise QPError("Clarabel backend: row list asked for before the pattern set-up")
        nv, nc, nt, nx = st.nv, st.nc, st.n_tasks, st.nx
        tau_max = st.params.tau_max

        def mask(cols):
            m = np.zeros(nx, dtype=bool)
            m[cols] = True
            return m

        rows = [(r, 1.0, mask(slice(0, nx)), 0.0, 1.0, r) for r in range(6)]  # eq. (11): b = rE
        # −δ ≤ 0 (b set per step: 1 for an all-zero column of W), δ ≤ 1: the rows are S_δ δ̂, i.e.
        # written in δ (12 → 7 iterations against δ̂ ≤ 1/S_δ)
        rows += [
            (nv + nc + k, sign, mask(k), b0, 0.0, 0)
            for sign, b0 in ((-1.0, 0.0), (1.0, 1.0))
            for k in range(nt)
        ]
        for sign in (1.0, -1.0):  # τ upper: b = τ_max + rE;  τ lower: b = τ_max − rE
            for j in rs.jt:
                m = mask(slice(0, nt))
                for k, fc in enumerate(st.force_cols):
                    m[fc] = support[j, k]
                rows.append((6 + j, sign, m, float(tau_max[j]), sign, 6 + j))
        for cone in (False, True):  # linear: b = c − h_c; SOC: b = h_c
            sign = -1.0 if cone else 1.0
            for cr, sl, fc in zip(st.rows, st.row_slices, st.force_cols):
                rng = range(cr.n_lin, cr.n_rows) if cone else range(cr.n_lin)
                for r in rng:
                    if not cone and not rs.f_max and cr.names[r] == "f_max":
                        continue
                    m = np.zeros(nx, dtype=bool)
                    for p in range((fc.stop - fc.start) // 3):
                        m[fc.start + 3 * p : fc.start + 3 * p + 3] = bool(
                            np.any(cr.C[r, 3 * p : 3 * p + 3])
                        )
                    b0 = 0.0 if cone else float(cr.c[r])
                    rows.append((nv + sl.start + r, sign, m, b0, -sign, nv + sl.start + r))
        return rows

    def _setup(self, rs: ClarabelRows):
        st = self.st
        nx = st.nx
        rows = self._row_list(rs)
        m = len(rows)
        pattern = np.array([r[2] for r in rows])  # (m, nx)
        cols, rws = np.nonzero(pattern.T)  # column-major order, rows sorted within a column
        rs.idx = np.array([rows[r][0] * nx + c for r, c in zip(rws, cols)], dtype=np.intp)
        rs.sign = np.array([rows[r][1] for r in rws])
        indptr = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=nx))])
        rs.b0 = np.array([r[3] for r in rows])
        rs.b_sign = np.array([r[4] for r in rows])
        rs.b_idx = np.array([r[5] for r in rows], dtype=np.intp)
        rs.b = np.empty(m)
        rs.Adata = np.empty(rs.idx.size)
        self._fill(rs)
        rs.A = self.sparse.csc_matrix((rs.Adata.copy(), rws, indptr), shape=(m, nx))
        n_cones = st.cone_rows.shape[0]
        n_lin_rows = m - 6 - 3 * n_cones
        rs.cones = [self.clarabel.ZeroConeT(6), self.clarabel.NonnegativeConeT(n_lin_rows)]
        rs.cones += [self.clarabel.SecondOrderConeT(3)] * n_cones
        rs.solver = self.clarabel.DefaultSolver(self.P, self.q, rs.A, rs.b, rs.cones, self.settings)
        rs.can_update = bool(rs.solver.is_data_update_allowed())
        rs.cost_dirty = False

    def retry(self, status: str) -> bool:  # noqa: ARG002 (the backends' one signature)
        """After a failed step (``status``): is another attempt worth it? Then prepare it (→ re-solve once).

        - ``Xi_bal`` left the pattern: set up again with the grown pattern. Checked only here, not
          every step: an entry outside the pattern makes the solver see a different problem, which
          the certificate (computed from the full staging matrix) catches.
        - The automatic cost scale was not 1 (it is chosen from the previous step, so a sudden
          jump of the optimal cost leaves it far off: 2000× too large makes Clarabel stop early
          or report infeasibility): retry at ``c = 1``, which solves every measured case.
        """
        again = False
        if self.support is not None and np.count_nonzero(self.st.D_flat.take(self.out_idx)):
            self._grow_support()
            again = True
        if self.auto_scale and self.objective_scale != 1.0:
            self.objective_scale = 1.0
            self.cost_changed()
            again = True
        return again

    def _fill(self, rs: ClarabelRows):
        """The step's ``A.data`` and ``b`` of the row set (b rows 6..6+n_tasks: −δ ≤ 0, see solve)."""
        st = self.st
        np.take(st.D_flat, rs.idx, out=rs.Adata, mode="clip")  # "clip": no buffering of out
        rs.Adata *= rs.sign
        b = np.take(st.h, rs.b_idx, out=rs.b, mode="clip")
        b *= rs.b_sign
        b += rs.b0
        b[6 : 6 + st.n_tasks] = self.unused

    def _passive_rows_implied(self) -> bool:
        """No passive joint can reach its torque limit for any 0 ≤ δ ≤ 1 (see the class doc)."""
        # τ_j = rE_j − Wp δ̂ with Wp = −W S_δ (staging): linear in δ̂, so |τ_j| peaks at a corner
        rE = self.st.h_E
        tau = self.st.D_W[self.p_rows].dot(self.box_corners)  # (np, 2^n_tasks)
        np.subtract(rE[self.p_rows, None], tau, out=tau)
        np.abs(tau, out=tau)
        tau -= self.p_tmax
        return np.maximum.reduce(tau, axis=None) <= 0.0  # False on NaN

    def _f_max_met(self, x) -> bool:
        """The answer ``x`` of the problem without the f_max rows meets every one of them."""
        st = self.st
        rows = st.nv + st.f_max_rows
        return bool(np.all(st.D[rows].dot(x) + st.h[rows] <= st.c_rows[st.f_max_rows]))

    def _solve_rows(self, rs: ClarabelRows):
        """One solve on the row set ``rs``: (solution, set-up time, solve time)."""
        t_setup = 0.0
        if rs.solver is None or self.rebuild or not rs.can_update:
            ts = time.perf_counter()
            if rs.solver is None:
                self._setup(rs)
            else:
                self._fill(rs)
                rs.A.data[:] = rs.Adata
                rs.solver = self.clarabel.DefaultSolver(
                    self.P, self.q, rs.A, rs.b, rs.cones, self.settings
                )
            t_setup = time.perf_counter() - ts
        else:
            self._fill(rs)
            if rs.cost_dirty:
                rs.solver.update(
                    P=self.P.data.tolist(), q=self.q.tolist(), A=rs.Adata.tolist(), b=rs.b.tolist()
                )
                rs.cost_dirty = False
            else:
                rs.solver.update(A=rs.Adata.tolist(), b=rs.b.tolist())
        solver: Any = rs.solver  # set up above
        t1 = time.perf_counter()
        sol = solver.solve()
        return sol, t_setup, time.perf_counter() - t1

    def solve(self):
        st = self.st
        # An all-zero column of W leaves its δ_k decoupled at the bound δ_k ≥ 0 with a zero
        # multiplier — degenerate, slow for an interior point (9 vs 7 iterations for HRO, which has
        # no posture column). Relaxing that bound to δ_k ≥ −1 puts the optimum δ_k = 0 inside.
        np.logical_not(st.D_W.T.any(axis=1), out=self.unused)
        self.unused_columns = self.unused.tolist()

        t_setup = 0.0
        if self.support is None:
            ts = time.perf_counter()
            self._grow_support()
            t_setup = time.perf_counter() - ts
        reduced = self.reducible and self._passive_rows_implied()
        rs = self._row_set(reduced, False)
        self.active = rs
        sol, t_s, t_solve = self._solve_rows(rs)
        t_setup += t_s
        iterations = sol.iterations
        name = str(sol.status)
        status = CLARABEL_STATUS.get(name, "failed")
        x = np.array(sol.x) if status in ("solved", "almost_solved") else None
        if x is not None and not self._f_max_met(x):
            rs = self.active = self._row_set(reduced, True)
            sol, t_s, t_solve2 = self._solve_rows(rs)
            t_setup, t_solve, iterations = (
                t_setup + t_s,
                t_solve + t_solve2,
                iterations + sol.iterations,
            )
            name = str(sol.status)
            status = CLARABEL_STATUS.get(name, "failed")
            x = np.array(sol.x) if status in ("solved", "almost_solved") else None
        if self.auto_scale and x is not None:
            # Next step's cost scale from this step's optimal cost J (the loop moves slowly): aim at
            # c·J ≈ AUTO_COST, change only by factors > 2 (each change is a P update).
            J = sol.obj_val / self.objective_scale
            c = min(self.AUTO_MAX, max(self.AUTO_MIN, self.AUTO_COST / max(J, 1e-12)))
            if not 0.5 < c / self.objective_scale < 2.0:
                self.objective_scale = c
                self.cost_changed()
        return BackendAnswer(
            x,
            status,
            iterations,
            t_setup,
            t_solve,
            "" if status == "solved" else f"Clarabel: {name}",
        )
