// The controller core: task wrenches (eq. 7), the projected columns of eq. (10), the HRO posture
// term of eq. (21) and the desired distribution made consistent with eq. (11).
//
// Sign convention: F_i = (dV_i/dx_i)^T + D_i xdot_i is the restoring wrench and the control input
// is u = g - sum_i N_i J_i^T F_i, eqs. (6), (7), (10).
#include <cmath>
#include <cstring>

#include "hb_internal.hpp"

namespace HB_NS {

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
double spring(const Vec3& K, const Vec3& e, double e_max, Vec3& f, bool& saturated) {
  const Vec3 Ke = K.cwiseProduct(e);
  const double n2 = e.dot(Ke);
  const double rho = e_max * std::sqrt(K.maxCoeff());
  if (!(e_max > 0.0) || n2 <= rho * rho) {
    f = Ke;
    return 0.5 * n2;
  }
  saturated = true;
  const double n = std::sqrt(n2);
  f = Ke * (rho / n);
  return rho * (n - 0.5 * rho);
}

Eigen::Quaterniond unit_quat(const double* xyzw) {
  Eigen::Quaterniond q(xyzw[3], xyzw[0], xyzw[1], xyzw[2]);
  q.normalize();
  return q;
}

// The gains of a task frame: 3 entries per frame of each gain field (-1: the kind has none).
Vec3 gain(const double* params, int offset, int frame) {
  return offset >= 0 ? Vec3(params + offset + 3 * frame) : Vec3::Zero();
}

// One task's kernel, eq. (7), by its type: the wrench F_i (restoring, world axes at the frame),
// the error e_i and the potential V_i of each of its frames from its twist xdot_i = J_i v.
// frame6d / com_frame: a translational spring (saturated at e_max) and the orientation potential,
// damped against the desired twist (com_frame: the CoM and the hip's orientation); position3d:
// the spring alone; orientation3d: the orientation potential alone. `sat` is set where the
// spring saturated. The feed-forward wrench of the task (ref field `ff`) is added.
double task_wrench(const Terms& t, const TaskRow& tk, const double* ref, const double* params,
                   const double* xd, double* F, double* e, bool& sat) {
  const double e_max = tk.par_e_max >= 0 ? params[tk.par_e_max] : 0.0;
  double V = 0.0;
  for (int f = 0; f < tk.n_frames; ++f) {
    const int fi = tk.frame0 + f;
    const Mat3 R = t.R.middleCols<3>(3 * fi);
    switch (tk.type) {
      case HB_TASK_FRAME6D:
      case HB_TASK_COM_FRAME: {
        // refs: pos, quat, twist, ff; gains: K, D, L, B
        const Vec3 p = (tk.type == HB_TASK_COM_FRAME) ? t.com : Vec3(t.p.col(fi));
        const Vec3 ep = p - Vec3(ref + tk.ref[0] + 3 * f);
        const double* twist_d = ref + tk.ref[2] + 6 * f;
        const Eigen::Map<const Vec6> xdf(xd + 6 * f);
        Vec3 fK, m_w, er;
        V += spring(gain(params, tk.par[0], f), ep, e_max, fK, sat) +
             orientation_potential(R, unit_quat(ref + tk.ref[1] + 4 * f), gain(params, tk.par[2], f), m_w, er);
        Eigen::Map<Vec6> Ff(F + 6 * f), ef(e + 6 * f);
        Ff.head<3>() = fK + gain(params, tk.par[1], f).cwiseProduct(xdf.head<3>() - Vec3(twist_d));
        Ff.tail<3>() = m_w + gain(params, tk.par[3], f).cwiseProduct(xdf.tail<3>() - Vec3(twist_d + 3));
        ef.head<3>() = ep;
        ef.tail<3>() = er;
        break;
      }
      case HB_TASK_POSITION3D: {
        // refs: pos, vel, ff; gains: K, D
        const Vec3 ep = Vec3(t.p.col(fi)) - Vec3(ref + tk.ref[0] + 3 * f);
        Vec3 fK;
        V += spring(gain(params, tk.par[0], f), ep, e_max, fK, sat);
        Eigen::Map<Vec3>{F + 3 * f} =
            fK + gain(params, tk.par[1], f).cwiseProduct(Vec3(xd + 3 * f) - Vec3(ref + tk.ref[1] + 3 * f));
        Eigen::Map<Vec3>{e + 3 * f} = ep;
        break;
      }
      case HB_TASK_ORIENTATION3D: {
        // refs: quat, omega, ff; gains: L, B
        Vec3 m_w, er;
        V += orientation_potential(R, unit_quat(ref + tk.ref[0] + 4 * f), gain(params, tk.par[0], f), m_w, er);
        Eigen::Map<Vec3>{F + 3 * f} =
            m_w + gain(params, tk.par[1], f).cwiseProduct(Vec3(xd + 3 * f) - Vec3(ref + tk.ref[1] + 3 * f));
        Eigen::Map<Vec3>{e + 3 * f} = er;
        break;
      }
      default:
        break;
    }
  }
  // the feed-forward wrench: the last reference field of every Cartesian kind
  const int ff = (tk.type == HB_TASK_FRAME6D || tk.type == HB_TASK_COM_FRAME) ? tk.ref[3] : tk.ref[2];
  for (int r = 0; r < tk.n_rows; ++r) F[r] += ref[ff + r];
  return V;
}

// F_bal^d made consistent with eq. (11) at s = 1: F = F_d + Q^-1 A^T (A Q^-1 A^T)^-1 (b - A F_d),
// A = J_bal^T base rows (6 x NF), b = g_base - sum_k W_k,base, Q per contact.
void desired_distribution(const Terms& t, const Eigen::Map<Eigen::Matrix<double, NV, NT>>& W,
                          const double* ref, const double* params, double* o) {
  const Eigen::Map<const VecF> Fd(ref + HB_REF_F_BAL_D);
  VecF Qinv;
  for (const ContactRow& ct : kContacts)
    for (int i = 0; i < ct.dim; ++i) Qinv(ct.f0 + i) = 1.0 / params[ct.par_Q + i];
  const Eigen::Matrix<double, 6, NF> A = t.J_bal.leftCols<6>().transpose();
  const Vec6 b = t.g.head<6>() - W.topRows<6>().rowwise().sum() - A * Fd;
  const Eigen::Matrix<double, 6, 6> S = A * Qinv.asDiagonal() * A.transpose();
  Eigen::Map<VecF>{o + HB_CORE_F_BAL_D} = Fd + Qinv.asDiagonal() * A.transpose() * S.ldlt().solve(b);
}

// Eq. (21): tau_pose through a joint-space projector N_null (n x n) w.r.t. [J_bal; J_1], J_1 the
// first level below the contacts (the hierarchy's first n_hro rows of J_aug). With rigid contacts
// the joint torques reach that level through Jh = J_1 M^-1 N_2 S^T (m x n), S = [0 I]; N_null =
// I - Jh^T (Jh Jh^T)^-1 Jh keeps the posture out of it (and out of the contacts' accelerations),
// acting on the actuated joints only. Jh Jh^T is checked like G (its factor positive, the
// reciprocal condition number estimate above cond_min): false if it is singular (the level
// cannot be moved by the joints, an arm stretched), then u_null is left zero.
bool hro_posture(const Hierarchy& h, int n_hro, const VecJ& tau_pose, double cond_min, VecJ& u) {
  const int m = n_hro - NF;
  Eigen::Matrix<double, NV, NJ> Y = Eigen::Matrix<double, NV, NJ>::Zero();
  Y.bottomRows<NJ>().setIdentity();
  for (int j = 0; j < NJ; ++j) h.fM.solve_Lt(Y.col(j).data());  // L^-T S^T
  const MatKJ AMS = h.Bt.leftCols(n_hro).transpose() * Y;        // A M^-1 S^T
  Eigen::Matrix<double, NF, NJ> X = AMS.topRows<NF>();
  const auto C1 = h.C.topLeftCorner<NF, NF>();
  C1.triangularView<Eigen::Lower>().solveInPlace(X);
  C1.transpose().triangularView<Eigen::Upper>().solveInPlace(X);  // G_11^-1 J_bal M^-1 S^T
  const MatKJ Jh = AMS.bottomRows(m) - h.G.block(NF, 0, m, NF) * X;
  const MatK JJt = Jh * Jh.transpose();
  const Eigen::LDLT<MatK> ldlt(JJt);
  if (ldlt.info() != Eigen::Success || !ldlt.isPositive() || !(ldlt.rcond() > cond_min)) return false;
  u = tau_pose - Jh.transpose() * ldlt.solve(Jh * tau_pose);
  return true;
}

// J_i^T F_i of one task (its n_rows rows of J_t from row0). A task of 3 or 6 rows (one frame)
// is multiplied at its fixed size: Eigen evaluates a product of so small a depth coefficient-wise
// and a larger one by GEMV, and the two round differently; the fixed sizes keep the answers of a
// one-frame task those of a fixed-size core (to the last bit).
template <int R>
VecV jt_times_fixed(const Terms& t, int row0, const double* F) {
  const Eigen::Matrix<double, R, NV> J = t.J_t.template middleRows<R>(row0);
  const Eigen::Matrix<double, R, 1> Fi(F);
  return J.transpose() * Fi;
}

VecV jt_times(const Terms& t, int row0, int n_rows, const double* F) {
  if (n_rows == 3) return jt_times_fixed<3>(t, row0, F);
  if (n_rows == 6) return jt_times_fixed<6>(t, row0, F);
  return t.J_t.middleRows(row0, n_rows).transpose() * Eigen::Map<const Eigen::VectorXd>(F, n_rows);
}

}  // namespace

int run_core(Core& c, const double* q, const double* v, const double* ref, const double* params, int hi,
             double* o, double* t_us) {
  const double t0 = now_us();
  if (eval_terms(c, q)) return HB_CODE_BAD_INPUT;
  const double t1 = now_us();
  const Terms& t = c.t;
  const HierarchyRow& hr = kHierarchies[hi];
  const Eigen::Map<const VecV> vv(v);

  // --- task velocities and wrenches, eq. (7), one kernel per task type
  Eigen::Map<Eigen::Matrix<double, NTR, 1>> xd_t(o + HB_CORE_XDOT_T);
  Eigen::Map<VecJ> tau_pose(o + HB_CORE_TAU_POSE);
  double* V = o + HB_CORE_V;
  double* sat = o + HB_CORE_SAT;
  tau_pose.setZero();
  for (int i = 0; i < NT; ++i) {
    const TaskRow& tk = kTasks[i];
    bool saturated = false;
    if (tk.type == HB_TASK_POSTURE) {
      // refs: theta_d; gains: K, D (per joint)
      const Eigen::Map<const VecJ> th(q + 7), thd(ref + tk.ref[0]);
      const Eigen::Map<const VecJ> Kp(params + tk.par[0]), Dp(params + tk.par[1]);
      const VecJ e_pose = th - thd;
      tau_pose = Kp.cwiseProduct(e_pose) + Dp.cwiseProduct(vv.tail<NJ>());
      V[i] = 0.5 * e_pose.dot(Kp.cwiseProduct(e_pose));
    } else {
      xd_t.segment(tk.row0, tk.n_rows) = t.J_t.middleRows(tk.row0, tk.n_rows) * vv;  // LOCAL_WORLD_ALIGNED
      V[i] = task_wrench(t, tk, ref, params, o + HB_CORE_XDOT_T + tk.row0, o + HB_CORE_F_T + tk.row0,
                         o + HB_CORE_E_T + tk.row0, saturated);
    }
    sat[i] = saturated ? 1.0 : 0.0;
  }
  const double t2 = now_us();

  // --- factorisation for the hierarchy's level order (HRO: its first level, for eq. 21)
  int st = factor(c, hi, params[HB_PARAMS_COND_MIN]);
  Eigen::Map<Eigen::Matrix<double, NV, NF>>{o + HB_CORE_XI_BAL} = t.J_bal.transpose();
  Eigen::Map<VecV>{o + HB_CORE_G} = t.g;
  std::memcpy(o + HB_CORE_P_FRAMES, t.p.data(), sizeof(double) * 3 * NFR);
  std::memcpy(o + HB_CORE_R_FRAMES, t.R.data(), sizeof(double) * 9 * NFR);
  std::memcpy(o + HB_CORE_X_COM, t.com.data(), sizeof(double) * 3);
  o[HB_CORE_COND + 0] = c.h.cond_G;
  Eigen::Map<Eigen::Matrix<double, NV, NT>> W(o + HB_CORE_W);
  Eigen::Map<VecJ> u_null(o + HB_CORE_U_NULL);

  // --- projections, eq. (10): column i of W is N_i J_i^T F_i, N_i the projector w.r.t. the rows
  // above task i's level; the posture's is N_r (0, tau_pose). HRO (Sec. II-F): every N_i = I and
  // no posture column; the posture goes through the null space of [J_bal; J_1] after the
  // optimisation, eq. (21). A singular hierarchy uses the non-projected mapping of the task
  // wrenches and no posture (its projector needs the factorisation that failed), so the QP can
  // still balance. A task outside the hierarchy has a zero column.
  const bool projected = st == 0 && hr.projected;
  u_null.setZero();
  for (int i = 0; i < NT; ++i) {
    const TaskRow& tk = kTasks[i];
    const int level = hr.level_of_task[i];
    VecV w = VecV::Zero();
    if (level >= 0 && tk.type == HB_TASK_POSTURE) {
      if (projected) {
        w.tail<NJ>() = tau_pose;
        project(c, c.h.n_aug, w);
      }
    } else if (level >= 0) {
      w = jt_times(t, tk.row0, tk.n_rows, o + HB_CORE_F_T + tk.row0);
      if (projected) project(c, c.h.level_row0[level], w);
    }
    W.col(i) = w;
  }
  if (st == 0 && !hr.projected) {
    VecJ u;
    if (hro_posture(c.h, hr.n_hro, tau_pose, params[HB_PARAMS_COND_MIN], u))
      u_null = u;
    else
      st = HB_CODE_SINGULAR;  // no posture this step: the QP still balances
  }
  o[HB_CORE_COND + 1] = (st == 0) ? 1.0 : 0.0;
  desired_distribution(t, W, ref, params, o);
  if (t_us) {
    t_us[kStageTerms] = t1 - t0;
    t_us[kStageTasks] = t2 - t1;
    t_us[kStageHierarchy] = now_us() - t2;
  }
  return st;
}

}  // namespace HB_NS
