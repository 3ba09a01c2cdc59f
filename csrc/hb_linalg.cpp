// Linear algebra of the hierarchy: eqs. (3)-(8), (22)-(24).
//
// One factorisation of M and one Cholesky of the augmented G = J_aug M^-1 J_aug^T (30 x 30). The
// factor of a leading block of G is the leading block of the factor, so one factorisation serves
// every level. M = L^T L is factorised along the kinematic tree (no fill-in: a Jacobian row stays
// supported on its frame's path to the root through L^-T). The control law applies the projectors
// only to vectors (project); N_i, Z_i, Jbar and Lambda are formed explicitly only for the
// analysis functions (hierarchy_explicit).
#include <cmath>

#include "hb_internal.hpp"

namespace hb {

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
  // CasADi writes column-major dense matrices; J_bal etc. are (rows x NV) column-major too.
  casadi_real* res[8] = {c.t.M.data(), c.t.g.data(), c.t.p.data(), c.t.R.data(), c.t.com.data(),
                         c.t.J_bal.data(), c.t.J_int.data(), c.t.J_c.data()};
  return HB_SYM(model_terms)(arg, res, c.iw, c.w, 0);
}

int factor(Core& c, int variant, double cond_min) {
  const Terms& t = c.t;
  Hierarchy& h = c.h;
  if (!h.fM.compute(t.M)) return HB_CODE_MASS_MATRIX;
  h.A.template topRows<12>() = t.J_bal;
  if (kVariants[variant].interaction_first) {
    h.m2 = 12;
    h.m3 = 6;
    h.A.template middleRows<12>(12) = t.J_int;
    h.A.template middleRows<6>(24) = t.J_c;
  } else {
    h.m2 = 6;
    h.m3 = 12;
    h.A.template middleRows<6>(12) = t.J_c;
    h.A.template middleRows<12>(18) = t.J_int;
  }
  h.Bt = h.A.transpose();
  for (int r = 0; r < NA; ++r) h.fM.solve_Lt(h.Bt.col(r).data());
  h.G.template triangularView<Eigen::Lower>() = h.Bt.transpose() * h.Bt;
  Eigen::LLT<MatA> llt_G(h.G);  // reads the lower triangle only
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

// Explicit N_2, N_3, N_4 at once. With G = C C^T and V = C^-1 A, W = C^-1 A M^-1 (the first k
// rows of each depend only on the first k rows of A, C being lower triangular):
// N_k = I - A_k^T G_k^-1 A_k M^-1 = I - V_k^T W_k, so each level adds the outer products of its
// own rows to the level above. Also computes P = M^-1 A^T (needed by Z and Jbar).
void projectors(Hierarchy& h, MatV& N2, MatV& N3, MatV& N4, MatAV& W) {
  h.P = h.Bt;
  for (int r = 0; r < NA; ++r) h.fM.solve_L(h.P.col(r).data());  // M^-1 A^T = L^-1 L^-T A^T
  MatAV V = h.A;
  W = h.P.transpose();
  const auto Cl = h.C.triangularView<Eigen::Lower>();
  Cl.solveInPlace(V);
  Cl.solveInPlace(W);
  const int k2 = 12;
  N2.setIdentity();
  N2.noalias() -= V.topRows(k2).transpose() * W.topRows(k2);
  N3 = N2;
  N3.noalias() -= V.middleRows(k2, h.m2).transpose() * W.middleRows(k2, h.m2);
  N4 = N3;
  N4.noalias() -= V.bottomRows(h.m3).transpose() * W.bottomRows(h.m3);
}

}  // namespace

int hierarchy_explicit(Core& c, const double* q, int variant, double* N2, double* N3, double* N4,
                       double* Z, double* Jbar, double* Lambda) {
  if (eval_terms(c, q)) return HB_CODE_BAD_INPUT;
  const int st = factor(c, variant, 1e-14);
  if (st) return st;
  Hierarchy& h = c.h;
  MatV Nk2, Nk3, Nk4;
  MatAV Wm;  // C^-1 A M^-1
  projectors(h, Nk2, Nk3, Nk4, Wm);
  if (N2) Eigen::Map<MatV>{N2} = Nk2;
  if (N3) Eigen::Map<MatV>{N3} = Nk3;
  if (N4) Eigen::Map<MatV>{N4} = Nk4;
  if (!Z && !Jbar && !Lambda) return HB_CODE_OK;

  // Null-space basis Y of J_aug (rows span null(J_aug)) from the fixed column partition chosen
  // at codegen: J_aug = [A_P A_F] (permuted), Y^T = [-A_P^-1 A_F; I].
  static const int piv[NA] = HB_BASIS_PIVOTS;
  static const int fre[NP] = HB_BASIS_FREE;
  Eigen::Matrix<double, NA, NA> AP;
  Eigen::Matrix<double, NA, NP> AF;
  for (int i = 0; i < NA; ++i) AP.col(i) = h.A.col(piv[i]);
  for (int i = 0; i < NP; ++i) AF.col(i) = h.A.col(fre[i]);
  Eigen::PartialPivLU<Eigen::Matrix<double, NA, NA>> lu(AP);
  if (!(lu.rcond() > 1e-12)) return HB_CODE_BASIS;
  const Eigen::Matrix<double, NA, NP> S = lu.solve(AF);
  Eigen::Matrix<double, NP, NV> Y = Eigen::Matrix<double, NP, NV>::Zero();
  for (int i = 0; i < NP; ++i) {
    Y(i, fre[i]) = 1.0;
    for (int r = 0; r < NA; ++r) Y(i, piv[r]) = -S(r, i);
  }

  // Z_i, eq. (22): Z_1 = G_1^-1 J_1 M^-1; Z_i = J_i M^-1 N_i (1 < i < r); Z_r = Y_{r-1}.
  MatV Zm;
  {
    MatKV X = Wm.topRows(12);  // C_1^-1 J_1 M^-1
    h.C.topLeftCorner(12, 12).transpose().triangularView<Eigen::Upper>().solveInPlace(X);
    Zm.topRows(12) = X;
  }
  Zm.middleRows(12, h.m2).noalias() = h.P.middleCols(12, h.m2).transpose() * Nk2;
  Zm.middleRows(12 + h.m2, h.m3).noalias() = h.P.middleCols(12 + h.m2, h.m3).transpose() * Nk3;
  Zm.bottomRows(NP) = Y;
  if (Z) Eigen::Map<MatV>{Z} = Zm;

  // Jbar, eqs. (23)-(24): Jbar_1 = J_1; Jbar_i = (Z_i M Z_i^T)^-1 Z_i M.
  MatV Jb;
  Jb.topRows(12) = c.t.J_bal;
  const int starts[3] = {12, 12 + h.m2, NA};
  const int sizes[3] = {h.m2, h.m3, NP};
  for (int l = 0; l < 3; ++l) {
    const Eigen::MatrixXd ZM = Zm.middleRows(starts[l], sizes[l]) * c.t.M;
    const Eigen::MatrixXd ZMZ = ZM * Zm.middleRows(starts[l], sizes[l]).transpose();
    Eigen::LLT<Eigen::MatrixXd> llt(ZMZ);
    if (llt.info() != Eigen::Success) return HB_CODE_SINGULAR;
    Jb.middleRows(starts[l], sizes[l]) = llt.solve(ZM);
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

}  // namespace hb
