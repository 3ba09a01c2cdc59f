// Linear algebra of the hierarchy: eqs. (3)-(8), (22)-(24).
//
// One factorisation of M and one Cholesky of the augmented G = J_aug M^-1 J_aug^T (n_aug x n_aug,
// J_aug the contacts' rows then each level's, in the hierarchy's order). The factor of a leading
// block of G is the leading block of the factor, so one factorisation serves every level. M = L^T L is factorised along the kinematic tree (no fill-in: a Jacobian row stays
// supported on its frame's path to the root through L^-T). The control law applies the projectors
// only to vectors (project); N_i, Z_i, Jbar and Lambda are formed explicitly only for the
// analysis functions (hierarchy_explicit).
#include <cmath>

#include "hb_internal.hpp"

namespace HB_NS {

namespace {
const int kParent[NV] = HB_PARENTS;
}

// Featherstone's L^T L factorisation (RBDA, sec. 6.5): from the leaves to the root, each row k is
// divided by its pivot and subtracted from the rows of its ancestors. False if M is not positive
// definite.
bool TreeFactor::compute(const MatV& M) {
  L.template triangularView<Eigen::Lower>() = M;
  for (int k = NV - 1; k >= 0; --k) {
    const double d = L(k, k);
    if (!(d > 0.0)) return false;
    const double a = std::sqrt(d);
    L(k, k) = a;
    for (int i = kParent[k]; i >= 0; i = kParent[i]) L(k, i) /= a;
    for (int i = kParent[k]; i >= 0; i = kParent[i]) {
      const double lki = L(k, i);
      for (int j = i; j >= 0; j = kParent[j]) L(i, j) -= lki * L(k, j);
    }
  }
  return true;
}

// x <- L^-T x: (L^T x)_j = sum over the descendants k of j of L(k, j) x_k, solved from the leaves.
void TreeFactor::solve_Lt(double* x) const {
  for (int k = NV - 1; k >= 0; --k) {
    if (x[k] == 0.0) continue;  // exact: a zero stays zero (rows supported on a path)
    x[k] /= L(k, k);
    const double xk = x[k];
    for (int i = kParent[k]; i >= 0; i = kParent[i]) x[i] -= L(k, i) * xk;
  }
}

// x <- L^-1 x: (L x)_i = sum over the ancestors j of i of L(i, j) x_j, solved from the root.
void TreeFactor::solve_L(double* x) const {
  for (int i = 0; i < NV; ++i) {
    double xi = x[i];
    for (int j = kParent[i]; j >= 0; j = kParent[j]) xi -= L(i, j) * x[j];
    x[i] = xi / L(i, i);
  }
}

int eval_terms(Core& c, const double* q) {
  const casadi_real* arg[1] = {q};
  // CasADi writes column-major dense matrices; J_bal and J_t are (rows x NV) column-major too.
  casadi_real* res[7] = {c.t.M.data(), c.t.g.data(), c.t.p.data(), c.t.R.data(), c.t.com.data(),
                         c.t.J_bal.data(), c.t.J_t.data()};
  return HB_SYM(model_terms)(arg, res, c.iw, c.w, 0);
}

int factor(Core& c, int hi, double cond_min) {
  const Terms& t = c.t;
  Hierarchy& h = c.h;
  const HierarchyRow& hr = kHierarchies[hi];
  if (!h.fM.compute(t.M)) return HB_CODE_MASS_MATRIX;
  // J_aug: the contacts (level 1), then each level below them in order, its tasks in declaration
  // order; the posture (the last level) has no rows: it is the null space of all of them.
  h.n_aug = hr.n_aug;
  h.A.resize(hr.n_aug, NV);
  h.A.template topRows<NF>() = t.J_bal;
  int row = NF;
  for (int l = 0; l < hr.n_levels; ++l) {
    h.level_row0[l] = row;
    for (int i = 0; i < NT; ++i) {
      const TaskRow& tk = kTasks[i];
      if (hr.level_of_task[i] != l || tk.type == HB_TASK_POSTURE) continue;
      h.A.middleRows(row, tk.n_rows) = t.J_t.middleRows(tk.row0, tk.n_rows);
      row += tk.n_rows;
    }
    h.level_rows[l] = row - h.level_row0[l];
  }
  h.level_rows[hr.n_levels - 1] = NV - row;  // the posture: Z_r has the null space's rows
  h.Bt = h.A.transpose();
  for (int r = 0; r < hr.n_aug; ++r) h.fM.solve_Lt(h.Bt.col(r).data());
  h.G.resize(hr.n_aug, hr.n_aug);
  h.G.template triangularView<Eigen::Lower>() = h.Bt.transpose() * h.Bt;
  Eigen::LLT<MatK> llt_G(h.G);  // reads the lower triangle only
  if (llt_G.info() != Eigen::Success) {
    h.cond_G = 0.0;
    return HB_CODE_SINGULAR;
  }
  h.C = llt_G.matrixL();
  // Conditioning of the hierarchy: the estimate of the reciprocal condition number of G in the
  // 1-norm, 1 / (|G|_1 |G^-1|_1), from the factor just computed (Eigen's LLT::rcond, the
  // Hager-Higham estimate of LAPACK's dpocon: a few triangular solves). G's leading blocks, the
  // levels above, can only be better conditioned (the eigenvalues of a principal block interlace
  // G's). The squared ratio of the smallest to the largest pivot is no estimate: it only bounds the
  // 2-norm reciprocal condition number from above.
  h.cond_G = llt_G.rcond();
  if (!(h.cond_G > cond_min)) return HB_CODE_SINGULAR;
  return HB_CODE_OK;
}

// y <- N_k y with N_k = I - A_k^T G_k^-1 A_k M^-1, A_k the first k rows of J_aug (eq. 3).
void project(const Core& c, int k, VecV& y) {
  const Hierarchy& h = c.h;
  VecV z = y;
  h.fM.solve_Lt(z.data());  // L^-T y
  VecK x = h.Bt.leftCols(k).transpose() * z;  // A_k M^-1 y = (L^-T A_k^T)^T L^-T y
  const auto Ck = h.C.topLeftCorner(k, k);
  Ck.triangularView<Eigen::Lower>().solveInPlace(x);
  Ck.transpose().triangularView<Eigen::Upper>().solveInPlace(x);
  y.noalias() -= h.A.topRows(k).transpose() * x;
}

namespace {

// Explicit N_2, ..., N_r at once (N_i of level i below the contacts: the projector w.r.t. the
// rows above it). With G = C C^T and V = C^-1 A, W = C^-1 A M^-1 (the first k rows of each depend
// only on the first k rows of A, C being lower triangular): N_k = I - A_k^T G_k^-1 A_k M^-1 =
// I - V_k^T W_k, so each level adds the outer products of the rows of the level above it. Also
// computes P = M^-1 A^T (needed by Z and Jbar).
void projectors(Hierarchy& h, int n_levels, MatV* N, MatKV& W) {
  h.P = h.Bt;
  for (int r = 0; r < h.n_aug; ++r) h.fM.solve_L(h.P.col(r).data());  // M^-1 A^T = L^-1 L^-T A^T
  MatKV V = h.A;
  W = h.P.transpose();
  const auto Cl = h.C.triangularView<Eigen::Lower>();
  Cl.solveInPlace(V);
  Cl.solveInPlace(W);
  MatV Nk = MatV::Identity();
  Nk.noalias() -= V.topRows(NF).transpose() * W.topRows(NF);
  for (int l = 0; l < n_levels; ++l) {
    if (l > 0) {
      const int r0 = h.level_row0[l - 1], m = h.level_rows[l - 1];
      Nk.noalias() -= V.middleRows(r0, m).transpose() * W.middleRows(r0, m);
    }
    N[l] = Nk;
  }
}

}  // namespace

int hierarchy_explicit(Core& c, const double* q, int hi, double* const* N, double* Z, double* Jbar,
                       double* Lambda) {
  if (eval_terms(c, q)) return HB_CODE_BAD_INPUT;
  const int st = factor(c, hi, 1e-14);
  if (st) return st;
  Hierarchy& h = c.h;
  const int nl = kHierarchies[hi].n_levels, na = h.n_aug, np = NV - na;
  MatV Nk[MAXL];
  MatKV Wm;  // C^-1 A M^-1
  projectors(h, nl, Nk, Wm);
  if (N)
    for (int l = 0; l < nl; ++l)
      if (N[l]) Eigen::Map<MatV>{N[l]} = Nk[l];
  if (!Z && !Jbar && !Lambda) return HB_CODE_OK;

  // Null-space basis Y of J_aug (rows span null(J_aug)) from the fixed column partition chosen
  // at codegen: J_aug = [A_P A_F] (permuted), Y^T = [-A_P^-1 A_F; I].
  static const int piv[NH][MAXA] = HB_BASIS_PIVOTS_TABLE;
  static const int fre[NH][NV] = HB_BASIS_FREE_TABLE;
  // Sizes bounded by nv at compile time: no heap here either (the analysis wrappers of the
  // CasADi API reuse a context and so allocate nothing per call).
  using MatB = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, NV, NV>;
  MatB AP(na, na), AF(na, np);
  for (int i = 0; i < na; ++i) AP.col(i) = h.A.col(piv[hi][i]);
  for (int i = 0; i < np; ++i) AF.col(i) = h.A.col(fre[hi][i]);
  Eigen::PartialPivLU<MatB> lu(AP);
  if (!(lu.rcond() > 1e-12)) return HB_CODE_BASIS;
  const MatB S = lu.solve(AF);
  MatB Y = MatB::Zero(np, NV);
  for (int i = 0; i < np; ++i) {
    Y(i, fre[hi][i]) = 1.0;
    for (int r = 0; r < na; ++r) Y(i, piv[hi][r]) = -S(r, i);
  }

  // Z_i, eq. (22): Z_1 = G_1^-1 J_1 M^-1; Z_i = J_i M^-1 N_i (1 < i < r); Z_r = Y_{r-1}.
  MatV Zm;
  {
    MatKV X = Wm.topRows(NF);  // C_1^-1 J_1 M^-1
    h.C.topLeftCorner(NF, NF).transpose().triangularView<Eigen::Upper>().solveInPlace(X);
    Zm.topRows(NF) = X;
  }
  for (int l = 0; l + 1 < nl; ++l)
    Zm.middleRows(h.level_row0[l], h.level_rows[l]).noalias() =
        h.P.middleCols(h.level_row0[l], h.level_rows[l]).transpose() * Nk[l];
  Zm.bottomRows(np) = Y;
  if (Z) Eigen::Map<MatV>{Z} = Zm;

  // Jbar, eqs. (23)-(24): Jbar_1 = J_1; Jbar_i = (Z_i M Z_i^T)^-1 Z_i M.
  MatV Jb;
  Jb.topRows(NF) = c.t.J_bal;
  for (int l = 0; l < nl; ++l) {
    const int r0 = h.level_row0[l], m = h.level_rows[l];
    const MatB ZM = Zm.middleRows(r0, m) * c.t.M;
    const MatB ZMZ = ZM * Zm.middleRows(r0, m).transpose();
    Eigen::LLT<MatB> llt(ZMZ);
    if (llt.info() != Eigen::Success) return HB_CODE_SINGULAR;
    Jb.middleRows(r0, m) = llt.solve(ZM);
  }
  if (Jbar) Eigen::Map<MatV>{Jbar} = Jb;
  if (Lambda) {
    // Lambda = Jbar^-T M Jbar^-1 (eq. 8).
    Eigen::PartialPivLU<MatV> luJ(Jb);
    const MatV Jinv = luJ.inverse();
    Eigen::Map<MatV>(Lambda).noalias() = Jinv.transpose() * c.t.M * Jinv;
  }
  return HB_CODE_OK;
}

}  // namespace HB_NS
