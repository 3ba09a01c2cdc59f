// The wrench-distribution QP of the balancing level, eqs. (11)-(16) with the soft constraints of
// Sec. II-E, on DAQP (dual active set, hot-started), and the balance-recovery QP.
//
// The formulation is the one of the Python reference (hierbal_cli.qp, its DAQP backend), term by
// term, so that both give the same answers:
//
//   min   (F_bal - F_bal^d)^T Q (F_bal - F_bal^d) + sum_k w_k (1 - s_k)^2              eq. (12)
//   s.t.  Xi_bal[:6] F_bal + W[:6] s = g[:6]                                           eq. (11)
//         per contact, its rows C w_tilde <= c in its own frame (the sole's; a point's surface
//         frame): f_z >= f_min (13), |f_x|, |f_y| <= mu f_z (14, the pyramid), for a sole the
//         CoP in its rectangle multiplied out by f_z (15), and f_z <= f_max (the last row)
//         |tau| <= tau_max, tau = g[6:] - Xi_bal[6:] F_bal - W[6:] s                   eqs. (16), (17)
//         0 <= s <= 1
//
// with one scale s_k per task (a column of W; the weights w_k of the hierarchy, Sec. II-E) and
// the force variables of every contact in F_bal.
//
// in the deviations delta = 1 - s, y = F_bal - F_bal^d, scaled x = S x_hat with S = diag(P)^-1/2
// so that the Hessian is the identity (the weights span 1e-3..1e8). The staging matrix D holds
// the general rows in x_hat; it is DAQP's constraint matrix as is. Every answer is certified by
// its own residuals recomputed from D, never by the solver's.
#include <cmath>
#include <cstring>

#include "hb_internal.hpp"

namespace HB_NS {

namespace {

constexpr double kTol = HB_CONST_CERT_REL_TOL;
constexpr double kInf = DAQP_INF;

// One contact's rows C w_tilde <= c in its frame, in the order of its type's rows. A sole,
// w_tilde = (f, m): f_min (13); CoP x max, x min, y max, y min (15); pyramid +x, -x, +y, -y (14);
// f_max. A point, w_tilde = f in the surface frame: f_min; pyramid +t1, -t1, +t2, -t2; f_max.
// is_moment marks the CoP rows.
void contact_rows(const double* params, const ContactRow& ct, double C[MAXCR][6], double c[MAXCR],
                  bool is_moment[MAXCR]) {
  const double f_min = params[ct.par_f_min], f_max = params[ct.par_f_max], mu = params[ct.par_mu];
  for (int r = 0; r < ct.n_rows; ++r) {
    for (int j = 0; j < 6; ++j) C[r][j] = 0.0;
    c[r] = 0.0;
    is_moment[r] = false;
  }
  if (ct.type == HB_CONTACT_SURFACE6D) {
    const double px_min = params[ct.par_cop_x], px_max = params[ct.par_cop_x + 1];
    const double py_min = params[ct.par_cop_y], py_max = params[ct.par_cop_y + 1];
    const double rows[10][6] = {
        {0, 0, -1, 0, 0, 0},       {0, 0, -px_max, 0, -1, 0}, {0, 0, px_min, 0, 1, 0},
        {0, 0, -py_max, 1, 0, 0},  {0, 0, py_min, -1, 0, 0},  {1, 0, -mu, 0, 0, 0},
        {-1, 0, -mu, 0, 0, 0},     {0, 1, -mu, 0, 0, 0},      {0, -1, -mu, 0, 0, 0},
        {0, 0, 1, 0, 0, 0},
    };
    for (int r = 0; r < 10; ++r) {
      for (int j = 0; j < 6; ++j) C[r][j] = rows[r][j];
      is_moment[r] = (r >= 1 && r <= 4);
    }
  } else {
    const double rows[6][3] = {
        {0, 0, -1}, {1, 0, -mu}, {-1, 0, -mu}, {0, 1, -mu}, {0, -1, -mu}, {0, 0, 1},
    };
    for (int r = 0; r < 6; ++r)
      for (int j = 0; j < 3; ++j) C[r][j] = rows[r][j];
  }
  c[0] = -f_min;
  c[ct.n_rows - 1] = f_max;
}

int qp_status_of(int exitflag) {
  if (exitflag == EXIT_OPTIMAL || exitflag == EXIT_SOFT_OPTIMAL) return HB_QP_SOLVED;
  if (exitflag == EXIT_INFEASIBLE) return HB_QP_INFEASIBLE;
  if (exitflag == EXIT_ITERLIMIT) return HB_QP_MAX_ITER;
  return HB_QP_FAILED;
}

}  // namespace

// ---------------------------------------------------------------- DAQP workspace

int Daqp::setup(int n_x) {
  nx = n_x;
  daqp_default_settings(&settings);
  settings.primal_tol = HB_DAQP_PRIMAL_TOL;
  settings.dual_tol = HB_DAQP_DUAL_TOL;
  settings.zero_tol = HB_DAQP_ZERO_TOL;
  settings.pivot_tol = HB_DAQP_PIVOT_TOL;
  settings.progress_tol = HB_DAQP_PROGRESS_TOL;
  settings.cycle_tol = HB_DAQP_CYCLE_TOL;
  settings.iter_limit = HB_DAQP_ITER_LIMIT;
  // The Hessian in the scaled variables is the identity (P_hat = P S^2 = 1 up to round-off); DAQP
  // factors it once here.
  std::memset(H, 0, sizeof(H));
  for (int i = 0; i < nx; ++i) H[i * nx + i] = 1.0;
  std::memset(f, 0, sizeof(f));
  // A placeholder problem that DAQP accepts at setup (every row nonzero, wide bounds); the real
  // data are written before each solve.
  for (int r = 0; r < NROW; ++r)
    for (int j = 0; j < nx; ++j) A[r * nx + j] = (j == r % nx) ? 1.0 : 0.0;
  for (int i = 0; i < NCON; ++i) {
    bu[i] = 1.0;
    bl[i] = -1.0;
    sense[i] = 0;
  }
  for (int i = NT; i < NT + 6; ++i) sense[i] = ACTIVE + IMMUTABLE;  // eq. (11): equalities
  prob.n = nx;
  prob.m = NCON;
  prob.ms = NT;
  prob.H = H;
  prob.f = f;
  prob.A = A;
  prob.bupper = bu;
  prob.blower = bl;
  prob.sense = sense;
  work = DAQPWorkspace{};
  work.settings = &settings;
  double t_setup = 0.0;
  const int flag = setup_daqp(&prob, &work, &t_setup);
  if (flag < 0) {
    work.settings = nullptr;
    return flag;
  }
  res = DAQPResult{};
  res.x = x;
  res.lam = nullptr;
  ready = true;
  cold = true;
  return 0;
}

void Daqp::release() {
  if (!ready) return;
  free_daqp_ldp(&work);
  work.settings = nullptr;  // ours, not DAQP's to free
  free_daqp_workspace(&work);
  ready = false;
}

int Daqp::solve(int& iterations) {
  const int mask = UPDATE_M + UPDATE_v + UPDATE_d;
  iterations = 0;
  if (!cold) {
    // DAQP v0.5 marks a row that was all zero once (|row|^2 < zero_tol, e.g. the arm torque rows
    // at rest, when W = 0) IMMUTABLE and ignores it on every later hot start: give it back.
    for (int i = 0; i < NCON; ++i)
      if (!(sense[i] & IMMUTABLE)) work.sense[i] &= ~IMMUTABLE;
  }
  // update_ldp resets DAQP's factorisation; activate_constraints re-adds the working set kept in
  // work.sense: the hot start. Cold (after a failure, or an overdetermined working set): from
  // the equalities of eq. (11).
  bool ok = update_ldp(cold ? mask + UPDATE_sense : mask, &work) >= 0;
  if (ok && activate_constraints(&work) < 0)
    ok = update_ldp(mask + UPDATE_sense, &work) >= 0 && activate_constraints(&work) >= 0;
  if (!ok) {
    cold = true;
    return EXIT_INFEASIBLE;
  }
  cold = false;
  daqp_solve(&res, &work);
  iterations = res.iter;
  if (res.exitflag < 0) cold = true;
  return res.exitflag;
}

// ---------------------------------------------------------------- configuration

void configure_qp(QpSetup& k, const double* params, int hi, bool released) {
  const double* w = params + HB_PARAMS_RELAX_W + hi * NT;  // this hierarchy's weights, per task
  double P_diag[NQP];
  for (int i = 0; i < NT; ++i) P_diag[i] = 2.0 * w[i];
  for (const ContactRow& ct : kContacts)
    for (int i = 0; i < ct.dim; ++i) P_diag[NT + ct.f0 + i] = 2.0 * params[ct.par_Q + i];
  for (int i = 0; i < NQP; ++i) {
    k.S[i] = 1.0 / std::sqrt(P_diag[i]);
    k.P_hat[i] = P_diag[i] * (k.S[i] * k.S[i]);
    k.S_signed[i] = (i < NT) ? -k.S[i] : k.S[i];
  }
  for (int i = 0; i < NT; ++i) {
    k.inv_S_d[i] = 1.0 / k.S[i];
    k.x_ref_d[i] = -1.0 / k.S[i];
    k.q_lin[i] = params[HB_PARAMS_RELAX_LINEAR] * w[i] * k.S[i];
  }
  const double mg = HB_MASS * HB_CONST_GRAVITY;
  k.mg = mg;
  for (int n = 0; n < NCT; ++n) {
    const ContactRow& ct = kContacts[n];
    double C[MAXCR][6], c[MAXCR];
    bool is_moment[MAXCR];
    contact_rows(params, ct, C, c, is_moment);
    const int parts = ct.dim / 3;  // (f, m) for a sole, f for a point
    for (int p = 0; p < 2; ++p)
      for (int a = 0; a < 3; ++a) k.S_fm[n][p][a] = (p < parts) ? k.S[NT + ct.f0 + 3 * p + a] : 1.0;
    bool iso = true;
    for (int p = 0; p < parts; ++p)
      for (int a = 1; a < 3; ++a) iso = iso && (k.S_fm[n][p][a] == k.S_fm[n][p][0]);
    k.iso[n] = iso;
    for (int r = 0; r < ct.n_rows; ++r)
      for (int p = 0; p < 2; ++p)
        for (int a = 0; a < 3; ++a) k.Cfm[n][r][3 * p + a] = C[r][3 * p + a] * (iso ? k.S_fm[n][p][0] : 1.0);
    double cop_len = 0.0;
    if (ct.par_cop_x >= 0)
      for (int i = 0; i < 2; ++i) {
        cop_len = std::fmax(cop_len, std::fabs(params[ct.par_cop_x + i]));
        cop_len = std::fmax(cop_len, std::fabs(params[ct.par_cop_y + i]));
      }
    for (int r = 0; r < ct.n_rows; ++r) {
      k.c_row[ct.rc0 + r] = c[r];
      k.scale_c[ct.rc0 + r] = is_moment[r] ? mg * cop_len : mg;
    }
  }
  static const int passive[NJ] = HB_PASSIVE_JOINTS;
  for (int j = 0; j < NJ; ++j)
    k.tau_max[j] = (released && passive[j]) ? HB_CONST_RELEASED_TAU : params[HB_PARAMS_TAU_MAX + j];
  for (int i = 0; i < 6; ++i) {
    k.lim_E[i] = kTol * mg;
    k.tmax_ext[i] = 0.0;
  }
  for (int j = 0; j < NJ; ++j) {
    k.lim_E[6 + j] = (1.0 + kTol) * k.tau_max[j];
    k.tmax_ext[6 + j] = k.tau_max[j];
  }
}

// ---------------------------------------------------------------- assembly

void assemble(const QpSetup& k, const double* core, Problem& p) {
  const double* W = core + HB_CORE_W;         // (NV x NT) column-major
  const double* Xi = core + HB_CORE_XI_BAL;   // (NV x NF) column-major
  const double* R = core + HB_CORE_R_FRAMES;  // (3 x 3 NFR) column-major
  p.g = core + HB_CORE_G;
  p.Xi = Xi;
  p.F_d = core + HB_CORE_F_BAL_D;
  for (int r = 0; r < NV; ++r) {
    for (int c = 0; c < NT; ++c) p.D[r][c] = W[c * NV + r] * k.S_signed[c];
    for (int j = 0; j < NF; ++j) p.D[r][NT + j] = Xi[j * NV + r] * k.S[NT + j];
  }
  // Contact rows of contact n: (C_part R_n^T) with the column scaling, R_n world-from-contact: a
  // sole's frame rotation, a point's fixed surface frame.
  for (int n = 0; n < NCT; ++n) {
    const ContactRow& ct = kContacts[n];
    const double* Rn = (ct.type == HB_CONTACT_SURFACE6D) ? R + 9 * ct.frame : ct.R_surface;  // Rn[col * 3 + row]
    for (int r = 0; r < ct.n_rows; ++r) {
      double* row = p.D[NV + ct.rc0 + r];
      for (int j = 0; j < NQP; ++j) row[j] = 0.0;
      for (int part = 0; part < ct.dim / 3; ++part) {
        for (int c = 0; c < 3; ++c) {
          // R_n^T(a, c) = R_n(c, a)
          double acc = 0.0;
          for (int a = 0; a < 3; ++a) {
            const double rt = Rn[a * 3 + c] * (k.iso[n] ? 1.0 : k.S_fm[n][part][c]);
            acc += k.Cfm[n][r][3 * part + a] * rt;
          }
          row[NT + ct.f0 + 3 * part + c] = acc;
        }
      }
    }
  }
  // x_ref = x_hat of (s = 0, F_bal^d); h = D x_ref, then h_E = g - W 1 - Xi F_d, h_c = C_R F_d.
  for (int c = 0; c < NT; ++c) p.x_ref[c] = k.x_ref_d[c];
  for (int j = 0; j < NF; ++j) p.x_ref[NT + j] = p.F_d[j] / k.S[NT + j];
  for (int r = 0; r < NROW; ++r) {
    double acc = 0.0;
    for (int j = 0; j < NQP; ++j) acc += p.D[r][j] * p.x_ref[j];
    p.h[r] = (r < NV) ? p.g[r] - acc : acc;
  }
}

// ---------------------------------------------------------------- certificate

namespace {

// Residuals of the answer z (x_hat of (-s, F_bal)): r = D z, u = g - r_E (eq. 10: u[:6] must
// vanish (11), u[6:] = tau (17)), rc = r_c the contact rows. Returns the worst violation (<= 0
// passes) over |u| - lim_E and rc - (c + tol scale_c), and the scaled worst (max_violation).
double residuals(const QpSetup& k, const Problem& p, const double z[NQP], double u[NV], double rc[NCR],
                 double& max_violation) {
  double worst = -kInf, rel = -kInf;
  for (int r = 0; r < NROW; ++r) {
    double acc = 0.0;
    for (int j = 0; j < NQP; ++j) acc += p.D[r][j] * z[j];
    if (r < NV) {
      u[r] = p.g[r] - acc;
      const double a = std::fabs(u[r]);
      worst = std::fmax(worst, a - k.lim_E[r]);
      rel = std::fmax(rel, (r < 6) ? a / k.mg : a / k.tau_max[r - 6] - 1.0);
    } else {
      const int i = r - NV;
      rc[i] = acc;
      worst = std::fmax(worst, acc - (k.c_row[i] + kTol * k.scale_c[i]));
      rel = std::fmax(rel, (acc - k.c_row[i]) / k.scale_c[i]);
    }
  }
  max_violation = rel;
  return worst;
}

}  // namespace

void solve_qp(Wdqp& q, const Problem& p, QpOut& out) {
  const QpSetup& k = q.k;
  Daqp& d = q.d;
  // Bounds of this instance: 0 <= delta_hat <= 1/S_delta, eq. (11) (equal), torques, contact rows.
  for (int c = 0; c < NT; ++c) {
    d.bu[c] = k.inv_S_d[c];
    d.bl[c] = 0.0;
    d.f[c] = k.q_lin[c];
  }
  for (int r = 0; r < NV; ++r) {
    d.bu[NT + r] = p.h[r] + k.tmax_ext[r];
    d.bl[NT + r] = p.h[r] - k.tmax_ext[r];
  }
  for (int i = 0; i < NCR; ++i) {
    d.bu[NT + NV + i] = k.c_row[i] - p.h[NV + i];
    d.bl[NT + NV + i] = -kInf;
  }
  d.prob.A = const_cast<double*>(&p.D[0][0]);  // shared by the main and released instances

  const int flag = d.solve(out.iterations);
  out.status = qp_status_of(flag);
  out.has_residuals = false;
  bool passed = false;
  double z[NQP], s[NT];
  if (out.status == HB_QP_SOLVED) {
    for (int j = 0; j < NQP; ++j) z[j] = d.x[j] + p.x_ref[j];
    double s_viol = 0.0;
    for (int c = 0; c < NT; ++c) {
      s[c] = z[c] * k.S_signed[c];
      s_viol = std::fmax(s_viol, std::fmax(-s[c], s[c] - 1.0));
    }
    if (s_viol > 0.0)  // clip into [0, 1]; the clipped answer is what gets certified
      for (int c = 0; c < NT; ++c) {
        s[c] = std::fmin(1.0, std::fmax(0.0, s[c]));
        z[c] = s[c] / k.S_signed[c];
      }
    const double worst = residuals(k, p, z, out.u, out.rc, out.max_violation);
    out.has_residuals = std::isfinite(worst);
    passed = (worst <= 0.0) && (s_viol <= HB_CONST_S_CLIP_TOL);
    if (!passed) out.status = out.has_residuals ? HB_QP_INACCURATE : HB_QP_FAILED;
  }
  out.ok = passed;
  if (passed) {
    for (int c = 0; c < NT; ++c) out.s[c] = s[c];
    for (int j = 0; j < NF; ++j) out.F[j] = z[NT + j] * k.S[NT + j];
    for (int j = 0; j < NJ; ++j) out.tau[j] = out.u[6 + j];
    std::memcpy(q.last.F, out.F, sizeof(out.F));
    std::memcpy(q.last.s, out.s, sizeof(out.s));
    std::memcpy(q.last.tau, out.tau, sizeof(out.tau));
    q.has_last = true;
    q.failures = 0;
    return;
  }
  // Failed: this instance's last certified answer, unchanged; before any, F_bal^d, s = 0 and
  // the clipped torque of F_bal^d. The next solve starts cold.
  q.failures += 1;
  d.cold = true;
  if (q.has_last) {
    std::memcpy(out.F, q.last.F, sizeof(out.F));
    std::memcpy(out.s, q.last.s, sizeof(out.s));
    std::memcpy(out.tau, q.last.tau, sizeof(out.tau));
  } else {
    for (int j = 0; j < NF; ++j) out.F[j] = p.F_d[j];
    for (int c = 0; c < NT; ++c) out.s[c] = 0.0;
    for (int j = 0; j < NJ; ++j) {
      double t = p.g[6 + j];
      for (int i = 0; i < NF; ++i) t -= p.Xi[i * NV + 6 + j] * p.F_d[i];
      out.tau[j] = std::fmin(k.tau_max[j], std::fmax(-k.tau_max[j], t));
    }
  }
}

// ---------------------------------------------------------------- recovery

// Last resort when eqs. (11)-(16) are infeasible even with every task wrench given up:
//   min  w_e ||e||^2 + (F - F_d)^T Q (F - F_d) + c sum_k w_k (1 - s_k)^2  (c: recovery_task_scale)
//   s.t. Xi_bal[:6] F + W[:6] s + e = g[:6], the contact model, |tau| <= tau_max, 0 <= s <= 1,
// always feasible while gravity alone is within the torque limits. The same scaled variables as
// the main QP plus e = S_e e_hat; cold-started (it runs only on the steps that need it).
bool solve_recovery(Daqp& d, const QpSetup& k, const Problem& p, QpOut& out, double& miss) {
  constexpr int nx = NQPMAX;
  const double S_e = 1.0 / std::sqrt(2.0 * HB_CONST_RECOVERY_W_E);
  // The task weights times recovery_task_scale: delta_hat_rec = delta_hat / c in the main units.
  const double c_d = 1.0 / std::sqrt(HB_CONST_RECOVERY_TASK_SCALE);
  for (int r = 0; r < NROW; ++r) {
    for (int j = 0; j < NQP; ++j) d.A[r * nx + j] = p.D[r][j] * (j < NT ? c_d : 1.0);
    for (int j = 0; j < 6; ++j) d.A[r * nx + NQP + j] = (r == j) ? S_e : 0.0;
  }
  for (int i = 0; i < nx; ++i) d.f[i] = 0.0;
  for (int c = 0; c < NT; ++c) {
    d.bu[c] = k.inv_S_d[c] / c_d;
    d.bl[c] = 0.0;
  }
  for (int r = 0; r < NV; ++r) {
    d.bu[NT + r] = p.h[r] + k.tmax_ext[r];
    d.bl[NT + r] = p.h[r] - k.tmax_ext[r];
  }
  for (int i = 0; i < NCR; ++i) {
    d.bu[NT + NV + i] = k.c_row[i] - p.h[NV + i];
    d.bl[NT + NV + i] = -kInf;
  }
  d.cold = true;
  int iters = 0;
  const int st = qp_status_of(d.solve(iters));
  out.iterations = iters;
  if (st != HB_QP_SOLVED) return false;
  double z[NQP], s[NT];
  for (int j = 0; j < NQP; ++j) z[j] = d.x[j] * (j < NT ? c_d : 1.0) + p.x_ref[j];
  for (int c = 0; c < NT; ++c) {
    s[c] = std::fmin(1.0, std::fmax(0.0, z[c] * k.S_signed[c]));
    z[c] = s[c] / k.S_signed[c];
  }
  double mv = 0.0;
  residuals(k, p, z, out.u, out.rc, mv);
  // Certificate: the contact rows (all over m g) and the torque limits; eq. (11) is soft here.
  double viol = 0.0;
  for (int i = 0; i < NCR; ++i) viol = std::fmax(viol, (out.rc[i] - k.c_row[i]) / k.mg);
  for (int j = 0; j < NJ; ++j) viol = std::fmax(viol, (std::fabs(out.u[6 + j]) - k.tau_max[j]) / k.tau_max[j]);
  if (!(viol <= HB_CONST_RECOVERY_TOL)) return false;
  miss = 0.0;
  for (int r = 0; r < 6; ++r) miss = std::fmax(miss, std::fabs(out.u[r]));
  for (int c = 0; c < NT; ++c) out.s[c] = s[c];
  for (int j = 0; j < NF; ++j) out.F[j] = z[NT + j] * k.S[NT + j];
  for (int j = 0; j < NJ; ++j) out.tau[j] = std::fmin(k.tau_max[j], std::fmax(-k.tau_max[j], out.u[6 + j]));
  out.has_residuals = true;
  out.max_violation = viol;
  return true;
}

}  // namespace HB_NS
