"""Clarabel backend of the wrench-distribution QP: interior point, exact friction cone (or the
pyramid), a fixed CSC pattern updated in place."""

from __future__ import annotations

import itertools
import math
import time
from typing import TYPE_CHECKING, Any

import clarabel
import numpy as np
import scipy.sparse

from ...arguments import shown
from ...errors import QPError
from .base import BackendAnswer

if TYPE_CHECKING:
    from ..distribution import WrenchDistributionQP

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

    ``jt``: the joints whose torque rows are in it. Rows, in the order of ``b``: zero cone (6,
    eq. 11); nonnegative cone: −δ ≤ 0, δ ≤ 1, τ upper (jt), τ lower (jt), the linear sole rows
    (2 n_lin); then two 3-D second-order cones (friction; cone model only). Every step,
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

    def __init__(self, jt: np.ndarray):
        self.jt = jt
        self.solver: Any = None  # clarabel.DefaultSolver (no type information), None before _setup
        self.can_update = False
        self.cost_dirty = False


class ClarabelBackend:
    """Interior point: ``min ½ x̂ᵀ(cI)x̂ + qᵀx̂  s.t.  A x̂ + z = b, z ∈ K``, a fixed CSC pattern.

    Rows (:class:`ClarabelRows`): zero cone (6, eq. 11); nonnegative cone: −δ ≤ 0, δ ≤ 1,
    τ upper, τ lower, the linear sole rows (2 n_lin); then two 3-D second-order cones (friction;
    cone model only).

    The pattern is dense where data change, except the joint rows of ``Xi_bal``: a joint outside
    a sole's kinematic chain has an exactly zero Jacobian column. That support is read per
    (joint, sole) 6-block from the first problem. A later nonzero outside it is not looked for
    every step: the certificate is computed from the full data, so such an entry matters only if
    the step fails — then the pattern is checked, the solver set up again with the union (counted
    in ``WrenchDistributionQP.n_setups``) and the step solved once more.

    Passive joints (outside both soles' chains: arms, torso) have torques ``τ_j = rE_j + W_j δ``
    that depend on ``δ = 1 − s`` only. When none of them can reach its limit anywhere in the box
    ``0 ≤ δ ≤ 1`` (``|τ_j| ≤ τ_max,j`` at its 8 corners, checked every step), their rows are
    implied by the bounds on δ and the step is solved without them (a second solver on the
    reduced rows: Talos 52 instead of 84 rows, 13 iterations either way, ~25 % less solve time);
    otherwise with all rows. The certificate checks every row either way. Each row set gets its
    workspace at its first use (``n_setups`` counts patterns, not row-set workspaces).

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

    def __init__(self, qp: WrenchDistributionQP):
        self.clarabel, self.sparse = clarabel, scipy.sparse
        self.qp = qp
        user = dict(qp._settings)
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
        self.support: np.ndarray | None = None  # (n, 2) bool: joint j is in the chain of sole i
        self.rows_full: ClarabelRows | None = None
        self.rows_reduced: ClarabelRows | None = None
        self.active: ClarabelRows | None = None
        self.unused = np.zeros(3, dtype=bool)
        # this step's all-zero columns of W (list of 3 bools)
        self.unused_columns: list[bool] | None = None
        self.cost_changed()

    @property
    def solver(self):
        """The solver of the row set used in the last step (None before the first)."""
        return None if self.active is None else self.active.solver

    def cost_changed(self):
        c = self.objective_scale
        self.P = self.sparse.csc_matrix(
            (c * self.qp._P_hat, np.arange(15), np.arange(16)), shape=(15, 15)
        )
        self.q = np.zeros(15)
        self.q[:3] = c * self.qp._q_lin_hat
        for rows in (self.rows_full, self.rows_reduced):
            if rows is not None:
                rows.cost_dirty = rows.solver is not None

    def reset(self):
        pass  # interior point: nothing carried over between steps

    def after_failure(self):
        pass

    # ------------------------------------------------------------------ patterns

    def _grow_support(self):
        qp = self.qp
        support = np.any(qp._D[6 : qp.nv, 3:15].reshape(qp.n, 2, 6) != 0, axis=2)
        self.support = support if self.support is None else (self.support | support)
        n = qp.n
        passive = np.flatnonzero(~self.support.any(axis=1))
        self.rows_full = ClarabelRows(np.arange(n))
        self.rows_reduced = None
        if passive.size:
            self.rows_reduced = ClarabelRows(np.flatnonzero(self.support.any(axis=1)))
        # the box test of the passive rows (_passive_rows_implied): their rows of D and rE, τ_max
        self.p_rows: np.ndarray | slice = 6 + passive
        if passive.size and np.array_equal(passive, np.arange(passive[0], passive[-1] + 1)):
            self.p_rows = slice(6 + passive[0], 7 + passive[-1])  # contiguous (Talos: torso, arms)
        self.p_tmax = qp.params.tau_max[passive][:, None]
        # the 8 corners of the box 0 ≤ δ̂ ≤ 1/S_δ, as columns (3, 8)
        corners = np.array(list(itertools.product((0.0, 1.0), repeat=3))).T
        self.box_corners = corners * qp._inv_S_d[:, None]
        out = [
            (6 + j) * 15 + 3 + 6 * i + k
            for j in range(n)
            for i in range(2)
            if not self.support[j, i]
            for k in range(6)
        ]
        self.out_idx = np.array(out, dtype=np.intp)  # entries of D that must stay zero
        qp.n_setups += 1

    def _row_list(self, jt):
        """Clarabel rows as (staging row of D, sign, column mask, b0, b_sign, h row), in b's order."""
        qp = self.qp
        nv, nl, ns, npr = qp.nv, qp.n_lin, qp.n_soc, qp.npr
        tau_max = qp.params.tau_max

        def mask(cols):
            m = np.zeros(15, dtype=bool)
            m[cols] = True
            return m

        rows = [(r, 1.0, mask(slice(0, 15)), 0.0, 1.0, r) for r in range(6)]  # eq. (11): b = rE
        # −δ ≤ 0 (b set per step: 1 for an all-zero column of W), δ ≤ 1: the rows are S_δ δ̂, i.e.
        # written in δ (12 → 7 iterations against δ̂ ≤ 1/S_δ)
        rows += [
            (nv + qp.nc + k, sign, mask(k), b0, 0.0, 0)
            for sign, b0 in ((-1.0, 0.0), (1.0, 1.0))
            for k in range(3)
        ]
        for sign in (1.0, -1.0):  # τ upper: b = τ_max + rE;  τ lower: b = τ_max − rE
            for j in jt:
                m = mask(slice(0, 3))
                for i in range(2):
                    m[3 + 6 * i : 9 + 6 * i] = self.support[j, i]
                rows.append((6 + j, sign, m, float(tau_max[j]), sign, 6 + j))
        Cfm, c = qp._Cfm, qp._spec.c_sole
        for sign, rng in (
            (1.0, range(nl)),
            (-1.0, range(nl, nl + ns)),
        ):  # linear: b = c − h_c; SOC: b = h_c
            for i in range(2):
                for r in rng:
                    m = np.zeros(15, dtype=bool)
                    m[3 + 6 * i : 6 + 6 * i] = bool(np.any(Cfm[0, r]))
                    m[6 + 6 * i : 9 + 6 * i] = bool(np.any(Cfm[1, r]))
                    b0 = float(c[r]) if r < nl else 0.0
                    rows.append((nv + i * npr + r, sign, m, b0, -sign, nv + i * npr + r))
        return rows

    def _setup(self, rs: ClarabelRows):
        qp = self.qp
        rows = self._row_list(rs.jt)
        m = len(rows)
        pattern = np.array([r[2] for r in rows])  # (m, 15)
        cols, rws = np.nonzero(pattern.T)  # column-major order, rows sorted within a column
        rs.idx = np.array([rows[r][0] * 15 + c for r, c in zip(rws, cols)], dtype=np.intp)
        rs.sign = np.array([rows[r][1] for r in rws])
        indptr = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=15))])
        rs.b0 = np.array([r[3] for r in rows])
        rs.b_sign = np.array([r[4] for r in rows])
        rs.b_idx = np.array([r[5] for r in rows], dtype=np.intp)
        rs.b = np.empty(m)
        rs.Adata = np.empty(rs.idx.size)
        self._fill(rs)
        rs.A = self.sparse.csc_matrix((rs.Adata.copy(), rws, indptr), shape=(m, 15))
        n_lin_rows = 6 + 2 * rs.jt.size + 2 * qp.n_lin
        rs.cones = [self.clarabel.ZeroConeT(6), self.clarabel.NonnegativeConeT(n_lin_rows)]
        rs.cones += [self.clarabel.SecondOrderConeT(3)] * (2 if qp.n_soc else 0)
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
        if self.support is not None and np.count_nonzero(self.qp._Dflat.take(self.out_idx)):
            self._grow_support()
            again = True
        if self.auto_scale and self.objective_scale != 1.0:
            self.objective_scale = 1.0
            self.cost_changed()
            again = True
        return again

    def _fill(self, rs: ClarabelRows):
        """The step's ``A.data`` and ``b`` of the row set (b rows 6..8: −δ ≤ 0, see solve)."""
        qp = self.qp
        np.take(qp._Dflat, rs.idx, out=rs.Adata, mode="clip")  # "clip": no buffering of out
        rs.Adata *= rs.sign
        b = np.take(qp._h, rs.b_idx, out=rs.b, mode="clip")
        b *= rs.b_sign
        b += rs.b0
        b[6:9] = self.unused

    def _passive_rows_implied(self, rE) -> bool:
        """No passive joint can reach its torque limit for any 0 ≤ δ ≤ 1 (see the class doc)."""
        # τ_j = rE_j − Wp δ̂ with Wp = −W S_δ (staging): linear in δ̂, so |τ_j| peaks at a corner
        tau = self.qp._D_W[self.p_rows].dot(self.box_corners)  # (np, 8)
        np.subtract(rE[self.p_rows, None], tau, out=tau)
        np.abs(tau, out=tau)
        tau -= self.p_tmax
        return np.maximum.reduce(tau, axis=None) <= 0.0  # False on NaN

    def solve(self, rE, h_c):  # noqa: ARG002 (the backends' one signature)
        qp = self.qp
        # An all-zero column of W leaves its δ_k decoupled at the bound δ_k ≥ 0 with a zero
        # multiplier — degenerate, slow for an interior point (9 vs 7 iterations for HRO, which has
        # no posture column). Relaxing that bound to δ_k ≥ −1 puts the optimum δ_k = 0 inside.
        np.logical_not(qp._D_W.T.any(axis=1), out=self.unused)
        self.unused_columns = self.unused.tolist()

        t_setup = 0.0
        if self.support is None:
            ts = time.perf_counter()
            self._grow_support()
            t_setup = time.perf_counter() - ts
        rs = self.rows_reduced
        if rs is None or not self._passive_rows_implied(rE):
            rs = self.rows_full
        if rs is None:  # _grow_support sets it
            raise QPError("Clarabel backend: no row set after the pattern set-up")
        self.active = rs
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
            t_setup += time.perf_counter() - ts
        else:
            self._fill(rs)
            if rs.cost_dirty:
                rs.solver.update(
                    P=self.P.data.tolist(), q=self.q.tolist(), A=rs.Adata.tolist(), b=rs.b.tolist()
                )
                rs.cost_dirty = False
            else:
                rs.solver.update(A=rs.Adata.tolist(), b=rs.b.tolist())
        t1 = time.perf_counter()
        sol = rs.solver.solve()
        t_solve = time.perf_counter() - t1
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
            sol.iterations,
            t_setup,
            t_solve,
            "" if status == "solved" else f"Clarabel: {name}",
        )
