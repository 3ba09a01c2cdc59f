// The controller core: task wrenches (eq. 7), the projected columns of eq. (10), the HRO posture
// term of eq. (21) and the desired distribution made consistent with eq. (11).
//
// Sign convention: F_i = (dV_i/dx_i)^T + D_i xdot_i is the restoring wrench and the control input
// is u = g - sum_i N_i J_i^T F_i, eqs. (6), (7), (10).
#include <cmath>
#include <cstring>

#include "hb_internal.hpp"

namespace hb {

namespace {

// Orientation potential V = 2 eps^T L eps of the relative rotation R_d^T R (unit quaternion
// (eta, eps)); returns the world-frame moment dV/dphi = R * 2 (eta I - [eps]x) L eps and the
// rotation-error vector (angle * axis, world).
double orientation_potential(const Mat3& R, const Eigen::Quaterniond& qd, const Vec3& L, Vec3& m_w,
                             Vec3& err_w) {
  const Mat3 Rde = qd.toRotationMatrix().transpose() * R;
  const Eigen::Quaterniond qe(Rde);
  const double eta = qe.w();
  const Vec3 eps = qe.vec();
  const Vec3 Le = L.cwiseProduct(eps);
  const Vec3 m_b = 2.0 * (eta * Le - eps.cross(Le));
  m_w = R * m_b;
  const double s = eps.norm();
  const double angle = 2.0 * std::atan2(s, std::fabs(eta));
  err_w = (s > 1e-15) ? Vec3(R * eps * (angle / s) * (eta < 0 ? -1.0 : 1.0)) : Vec3::Zero();
  return 2.0 * eps.dot(Le);
}

// Translational spring with a saturated potential (eq. 7): with ||e||_K = sqrt(e^T K e) and
// rho = e_max sqrt(max K), V = 1/2 ||e||_K^2 for ||e||_K <= rho and rho (||e||_K - rho/2) beyond,
// whose exact gradient K e min(1, rho/||e||_K) keeps the direction and bounds the force. C^1, so
// the closed loop stays passive; e_max <= 0 disables the saturation.
double spring(const Vec3& K, const Vec3& e, double e_max, Vec3& f) {
  const Vec3 Ke = K.cwiseProduct(e);
  const double n2 = e.dot(Ke);
  const double rho = e_max * std::sqrt(K.maxCoeff());
  if (!(e_max > 0.0) || n2 <= rho * rho) {
    f = Ke;
    return 0.5 * n2;
  }
  const double n = std::sqrt(n2);
  f = Ke * (rho / n);
  return rho * (n - 0.5 * rho);
}

Eigen::Quaterniond unit_quat(const double* xyzw) {
  Eigen::Quaterniond q(xyzw[3], xyzw[0], xyzw[1], xyzw[2]);
  q.normalize();
  return q;
}

// Cartesian impedance of one frame: spring (saturated at e_max), orientation potential, damping
// against the desired twist. Returns the potential; F (force, moment) and e (pos, rot) out.
double impedance(const Vec3& p, const Mat3& R, const double* pd, const double* qd, const Vec6& xd,
                 const double* twist_d, const Vec3& K, const Vec3& D, const Vec3& L, const Vec3& B,
                 double e_max, Vec6& F, Vec6& e) {
  const Vec3 ep = p - Vec3(pd);
  Vec3 fK, m_w, er;
  const double V = spring(K, ep, e_max, fK) + orientation_potential(R, unit_quat(qd), L, m_w, er);
  F.head<3>() = fK + D.cwiseProduct(xd.head<3>() - Vec3(twist_d));
  F.tail<3>() = m_w + B.cwiseProduct(xd.tail<3>() - Vec3(twist_d + 3));
  e.head<3>() = ep;
  e.tail<3>() = er;
  return V;
}

// F_bal^d made consistent with eq. (11) at s = 1: F = F_d + Q^-1 A^T (A Q^-1 A^T)^-1 (b - A F_d),
// A = J_bal^T base rows (6 x 12), b = g_base - sum_k W_k,base.
void desired_distribution(const Terms& t, const Eigen::Map<Eigen::Matrix<double, NV, 3>>& W,
                          const double* ref, const double* params, double* o) {
  const Eigen::Map<const Vec12> Fd(ref + HB_REF_F_BAL_D);
  Vec12 Qinv;
  for (int i = 0; i < 12; ++i) Qinv(i) = 1.0 / params[HB_PARAMS_Q_SOLE + (i % 6)];
  const Eigen::Matrix<double, 6, 12> A = t.J_bal.leftCols<6>().transpose();
  const Vec6 b = t.g.head<6>() - W.topRows<6>().rowwise().sum() - A * Fd;
  const Eigen::Matrix<double, 6, 6> S = A * Qinv.asDiagonal() * A.transpose();
  Eigen::Map<Vec12>{o + HB_CORE_F_BAL_D} = Fd + Qinv.asDiagonal() * A.transpose() * S.ldlt().solve(b);
}

// Eq. (21): tau_pose through a joint-space projector N_null (n x n) w.r.t. [J_bal; J_int]. With
// rigid contacts the joint torques reach the hands through Jh = J_int M^-1 N_2 S^T (12 x n),
// S = [0 I]; N_null = I - Jh^T (Jh Jh^T)^-1 Jh keeps the posture out of the hands (and out of the
// soles' accelerations), acting on the actuated joints only. Needs the factorisation with the
// interaction as level 2. Jh Jh^T is checked like G (its factor positive, the reciprocal
// condition number estimate above cond_min): false if it is singular (the hands cannot be moved by
// the joints, an arm stretched), then u_null is left zero.
bool hro_posture(const Hierarchy& h, const VecJ& tau_pose, double cond_min, VecJ& u) {
  Eigen::Matrix<double, NV, NJ> Y = Eigen::Matrix<double, NV, NJ>::Zero();
  Y.bottomRows<NJ>().setIdentity();
  for (int j = 0; j < NJ; ++j) h.fM.solve_Lt(Y.col(j).data());  // L^-T S^T
  const Eigen::Matrix<double, 24, NJ> AMS = h.Bt.leftCols<24>().transpose() * Y;  // A M^-1 S^T
  Eigen::Matrix<double, 12, NJ> X = AMS.topRows<12>();
  const auto C1 = h.C.topLeftCorner<12, 12>();
  C1.triangularView<Eigen::Lower>().solveInPlace(X);
  C1.transpose().triangularView<Eigen::Upper>().solveInPlace(X);  // G_11^-1 J_bal M^-1 S^T
  const Eigen::Matrix<double, 12, NJ> Jh = AMS.bottomRows<12>() - h.G.block<12, 12>(12, 0) * X;
  const Eigen::Matrix<double, 12, 12> JJt = Jh * Jh.transpose();
  const Eigen::LDLT<Eigen::Matrix<double, 12, 12>> ldlt(JJt);
  if (ldlt.info() != Eigen::Success || !ldlt.isPositive() || !(ldlt.rcond() > cond_min)) return false;
  u = tau_pose - Jh.transpose() * ldlt.solve(Jh * tau_pose);
  return true;
}

}  // namespace

int run_core(Core& c, const double* q, const double* v, const double* ref, const double* params,
             int variant, double* o) {
  if (eval_terms(c, q)) return HB_CODE_BAD_INPUT;
  const Terms& t = c.t;
  const VariantRow& var = kVariants[variant];
  const Eigen::Map<const VecV> vv(v);

  // --- task velocities and wrenches, eq. (7)
  const Vec12 xd_int = t.J_int * vv;  // LOCAL_WORLD_ALIGNED twists, left then right
  const Vec6 xd_c = t.J_c * vv;       // (xdot_com, omega_hip)
  Vec12 F_int, e_int;
  double V_int = 0.0;
  for (int s = 0; s < 2; ++s) {
    const int fk = 2 + s;  // frame column: hand_l = 2, hand_r = 3
    Vec6 F, e;
    V_int += impedance(t.p.col(fk), t.R.middleCols<3>(3 * fk), ref + HB_REF_HAND_POS + 3 * s,
                       ref + HB_REF_HAND_QUAT + 4 * s, xd_int.segment<6>(6 * s),
                       ref + HB_REF_HAND_TWIST + 6 * s, Vec3(params + HB_PARAMS_K_H + 3 * s),
                       Vec3(params + HB_PARAMS_D_H + 3 * s), Vec3(params + HB_PARAMS_L_H + 3 * s),
                       Vec3(params + HB_PARAMS_B_H + 3 * s), params[HB_PARAMS_E_MAX + 0], F, e);
    F_int.segment<6>(6 * s) = F;
    e_int.segment<6>(6 * s) = e;
  }
  F_int += Eigen::Map<const Vec12>(ref + HB_REF_FF_INT);

  Vec6 F_c, e_c;
  const double hip_omega_d[6] = {ref[HB_REF_COM_VEL], ref[HB_REF_COM_VEL + 1], ref[HB_REF_COM_VEL + 2],
                                 ref[HB_REF_HIP_OMEGA], ref[HB_REF_HIP_OMEGA + 1], ref[HB_REF_HIP_OMEGA + 2]};
  const double V_c = impedance(t.com, t.R.middleCols<3>(3 * 4), ref + HB_REF_COM_POS, ref + HB_REF_HIP_QUAT,
                               xd_c, hip_omega_d, Vec3(params + HB_PARAMS_K_C), Vec3(params + HB_PARAMS_D_C),
                               Vec3(params + HB_PARAMS_L_C), Vec3(params + HB_PARAMS_B_C),
                               params[HB_PARAMS_E_MAX + 1], F_c, e_c);
  F_c += Eigen::Map<const Vec6>(ref + HB_REF_FF_C);

  const Eigen::Map<const VecJ> th(q + 7), thd(ref + HB_REF_THETA_D);
  const Eigen::Map<const VecJ> Kp(params + HB_PARAMS_K_POSE), Dp(params + HB_PARAMS_D_POSE);
  const VecJ e_pose = th - thd;
  const VecJ tau_pose = Kp.cwiseProduct(e_pose) + Dp.cwiseProduct(vv.tail<NJ>());
  const double V_pose = 0.5 * e_pose.dot(Kp.cwiseProduct(e_pose));

  // --- factorisation for the variant's level order (HRO: interaction as level 2, for eq. 21)
  int st = factor(c, variant, params[HB_PARAMS_COND_MIN]);
  Eigen::Map<Eigen::Matrix<double, NV, 12>>{o + HB_CORE_XI_BAL} = t.J_bal.transpose();
  Eigen::Map<VecV>{o + HB_CORE_G} = t.g;
  std::memcpy(o + HB_CORE_P_FRAMES, t.p.data(), sizeof(double) * 15);
  std::memcpy(o + HB_CORE_R_FRAMES, t.R.data(), sizeof(double) * 45);
  std::memcpy(o + HB_CORE_X_COM, t.com.data(), sizeof(double) * 3);
  Eigen::Map<Vec12>{o + HB_CORE_XDOT_INT} = xd_int;
  Eigen::Map<Vec6>{o + HB_CORE_XDOT_C} = xd_c;
  Eigen::Map<Vec12>{o + HB_CORE_F_INT} = F_int;
  Eigen::Map<Vec6>{o + HB_CORE_F_C} = F_c;
  Eigen::Map<VecJ>{o + HB_CORE_TAU_POSE} = tau_pose;
  Eigen::Map<Vec12>{o + HB_CORE_E_INT} = e_int;
  Eigen::Map<Vec6>{o + HB_CORE_E_C} = e_c;
  o[HB_CORE_V + 0] = V_int;
  o[HB_CORE_V + 1] = V_c;
  o[HB_CORE_V + 2] = V_pose;
  o[HB_CORE_COND + 0] = c.h.cond_G;
  Eigen::Map<Eigen::Matrix<double, NV, 3>> W(o + HB_CORE_W);
  Eigen::Map<VecJ> u_null(o + HB_CORE_U_NULL);

  // --- projections, eq. (10). HRO (Sec. II-F): N_2 = N_3 = I, N_4 = 0; the posture goes through
  // the null space of [J_bal; J_int] after the optimisation, eq. (21). A singular hierarchy uses
  // the non-projected mapping of the interaction and CoM wrenches and no posture (its projector
  // needs the factorisation that failed), so the QP can still balance.
  VecV w_int = t.J_int.transpose() * F_int;
  VecV w_c = t.J_c.transpose() * F_c;
  VecV w_pose = VecV::Zero();
  u_null.setZero();
  if (st == 0 && var.projected) {
    const int above_int = 12 + (var.interaction_first ? 0 : 6);   // rows of J_aug above the level
    const int above_c = 12 + (var.interaction_first ? 12 : 0);
    project(c, above_int, w_int);
    project(c, above_c, w_c);
    w_pose.tail<NJ>() = tau_pose;
    project(c, NA, w_pose);
  } else if (st == 0) {
    VecJ u;
    if (hro_posture(c.h, tau_pose, params[HB_PARAMS_COND_MIN], u))
      u_null = u;
    else
      st = HB_CODE_SINGULAR;  // no posture this step: the QP still balances
  }
  o[HB_CORE_COND + 1] = (st == 0) ? 1.0 : 0.0;
  W.col(0) = w_int;
  W.col(1) = w_c;
  W.col(2) = w_pose;
  desired_distribution(t, W, ref, params, o);
  return st;
}

}  // namespace hb
