// hierbal core, internal declarations shared by its translation units.
//
// Model-agnostic: the dimensions, the symbol prefix, the buffer layouts, the contract (status
// codes, variant table, constants) and the parameter defaults come from the generated header
// `hb_model.h` of one model (emitted by codegen/c_headers.py from hierbal_cli/base/contract.py). One model
// per build; every size below is a compile-time constant, so the step allocates nothing.
//
// Per model: the internals live in the namespace HB_NS of `hb_model.h` (`hb_<model>`), aliased
// `hb` here, so that the cores of two models linked statically into one program never share a
// symbol (each model's sizes differ). The static archive goes further: its objects and DAQP are
// linked into one relocatable object whose only global symbols are the model's `<model>_*`
// (CMakeLists.txt), so neither the core nor DAQP can clash with another library or model.
//
// Stages, one file each:
//   hb_linalg.cpp  M and J_aug M^-1 J_aug^T factorisations, projections (eq. 3), the explicit
//                  hierarchy of eqs. (3)-(8), (22)-(24) for the analysis functions
//   hb_tasks.cpp   task wrenches (eq. 7), projected columns (eq. 10), HRO posture (eq. 21),
//                  the consistent F_bal^d: the controller core
//   hb_qp.cpp      the wrench-distribution QP (eqs. 11-16, soft constraints of Sec. II-E) on
//                  DAQP, its certificate, the balance-recovery QP
//   hb_step.cpp    input checks, the degradation ladder and the exported C API
#ifndef HB_INTERNAL_HPP
#define HB_INTERNAL_HPP

#include <Eigen/Dense>

extern "C" {
#include <daqp/api.h>
#include <daqp/auxiliary.h>
#include <daqp/utils.h>
}

#include "hb_model.h"

#include <type_traits>

// The core relies on DAQP v0.5's internals (the casadi wheel's): its workspace, the hot start
// through update_ldp / activate_constraints and the UPDATE_* / IMMUTABLE flags. DAQP declares no
// version macro, so the signatures the core calls are its version check: another DAQP fails here,
// at compile time, rather than at run time.
static_assert(std::is_same<decltype(&setup_daqp), int (*)(DAQPProblem*, DAQPWorkspace*, double*)>::value &&
                  std::is_same<decltype(&update_ldp), int (*)(const int, DAQPWorkspace*)>::value &&
                  std::is_same<decltype(&activate_constraints), int (*)(DAQPWorkspace*)>::value &&
                  std::is_same<decltype(&daqp_solve), void (*)(DAQPResult*, DAQPWorkspace*)>::value &&
                  std::is_same<decltype(&free_daqp_ldp), void (*)(DAQPWorkspace*)>::value &&
                  std::is_same<decltype(&free_daqp_workspace), void (*)(DAQPWorkspace*)>::value &&
                  std::is_same<decltype(DAQPWorkspace::sense), int*>::value && UPDATE_sense > 0 && IMMUTABLE > 0,
              "DAQP is not v0.5 (the casadi wheel's): the core uses its internals; pass "
              "-DHB_DAQP_INCLUDE_DIR/-DHB_DAQP_LIBRARY of DAQP v0.5");

namespace HB_NS {

constexpr int NQ = HB_NQ;
constexpr int NV = HB_NV;
constexpr int NJ = HB_NV - 6;   // actuated joints
constexpr int NA = 30;          // rows of J_aug = [J_bal; J_2; J_3]
constexpr int NP = HB_NV - NA;  // posture level dimension after projection (Z_4 rows)
static_assert(NP > 0, "the model needs more than 30 DoF for the four-level hierarchy");
constexpr int NL = HB_SOLE_ROWS;  // QP rows per sole (pyramid)
constexpr int NC = 2 * NL;        // QP contact rows

using MatV = Eigen::Matrix<double, NV, NV>;
using VecV = Eigen::Matrix<double, NV, 1>;
using VecJ = Eigen::Matrix<double, NJ, 1>;
using MatAV = Eigen::Matrix<double, NA, NV>;
using MatVA = Eigen::Matrix<double, NV, NA>;
using MatA = Eigen::Matrix<double, NA, NA>;
using Mat3 = Eigen::Matrix3d;
using Vec3 = Eigen::Vector3d;
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Vec12 = Eigen::Matrix<double, 12, 1>;
// Heap-free dynamic sizes (at most NA rows): no allocation in the control loop.
using VecK = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, NA, 1>;
using MatKV = Eigen::Matrix<double, Eigen::Dynamic, NV, 0, NA, NV>;

// One row of the variant table (generated from hierbal_cli/base/contract.py): rows of level 2 and 3 in
// J_aug, whether the lower levels are projected (false: HRO, Sec. II-F).
struct VariantRow {
  int interaction_first;  // 1: level 2 = interaction (12 rows), level 3 = CoM frame (6 rows)
  int projected;
};
extern const VariantRow kVariants[HB_N_VARIANTS];

// Generated model terms (CasADi): M, g, p_frames, R_frames, x_com, J_bal, J_int, J_c.
struct Terms {
  MatV M;
  VecV g;
  Eigen::Matrix<double, 3, 5> p;
  Eigen::Matrix<double, 3, 15> R;
  Vec3 com;
  Eigen::Matrix<double, 12, NV> J_bal, J_int;
  Eigen::Matrix<double, 6, NV> J_c;
};

// M = L^T L, Featherstone's factorisation for a kinematic tree: L is lower triangular with the
// sparsity of M (L(k, j) != 0 only if j is k or an ancestor of k), so there is no fill-in and
// every solve walks the tree (hb_linalg.cpp).
struct TreeFactor {
  MatV L;  // lower triangle only
  bool compute(const MatV& M);
  void solve_Lt(double* x) const;  // x <- L^-T x
  void solve_L(double* x) const;   // x <- L^-1 x
};

// Factorisations of the hierarchy (hb_linalg.cpp).
struct Hierarchy {
  TreeFactor fM;
  MatAV A;     // J_aug, rows by level
  MatVA Bt;    // L^-T A^T, so that G = Bt^T Bt = A M^-1 A^T
  MatVA P;     // M^-1 A^T (analysis functions only)
  MatA G;      // A M^-1 A^T
  MatA C;      // lower Cholesky factor of G
  int m2 = 12, m3 = 6;  // sizes of levels 2 and 3
  double cond_G = 0.0;  // reciprocal condition number estimate of G (1-norm)
};

// Workspace of the model terms and the hierarchy (one per context).
struct Core {
  Terms t;
  Hierarchy h;
  casadi_real w[HB_MODEL_TERMS_SZ_W + 1];
  casadi_int iw[HB_MODEL_TERMS_SZ_IW + 1];
};

int eval_terms(Core& c, const double* q);
// Factorise M and G for the level order of `variant`: 0, 1 (M not PD), 2 (singular).
int factor(Core& c, int variant, double cond_min);
// y <- N_k y, eq. (3), N_k the projector of the first k rows of J_aug.
void project(const Core& c, int k, VecV& y);
// Explicit N_2..N_4, Z, Jbar, Lambda (analysis); any pointer may be null. Returns a core code.
int hierarchy_explicit(Core& c, const double* q, int variant, double* N2, double* N3, double* N4,
                       double* Z, double* Jbar, double* Lambda);
// The controller core (eqs. 7, 10, 21 and the consistent F_bal^d) on checked input; writes the
// HB_CORE_* block `out` and returns a core code (0, 1 or 2).
int run_core(Core& c, const double* q, const double* v, const double* ref, const double* params,
             int variant, double* out);

// ---------------------------------------------------------------- the wrench-distribution QP

// One DAQP problem and workspace with room for up to NXMAX variables.
constexpr int NXMAX = 21;          // recovery: delta (3), y (12), e (6)
constexpr int NROW = NV + NC;      // general rows: eq. (11) (6), torques (NJ), contact (NC)
constexpr int NCON = 3 + NROW;     // + the simple bounds on delta

struct Daqp {
  int nx = 15;
  DAQPProblem prob{};
  DAQPWorkspace work{};
  DAQPSettings settings{};
  DAQPResult res{};
  double H[NXMAX * NXMAX];
  double f[NXMAX];
  double A[NROW * NXMAX];  // row-major (DAQP's layout)
  double bu[NCON], bl[NCON];
  int sense[NCON];
  double x[NXMAX];
  bool ready = false;
  bool cold = true;
  int setup(int n_x);
  void release();
  // Solve with the data in A/bu/bl; hot-started unless `cold`. Returns DAQP's exit flag.
  int solve(int& iterations);
};

// Constant data of the QP derived from the parameters (set by configure()).
struct QpSetup {
  double S[15];          // x = S x_hat, S = diag(P)^(-1/2), P = 2 diag(w, Q, Q)
  double P_hat[15];      // Hessian in x_hat (1 up to round-off)
  double S_signed[15];   // x_hat of (-s, F_bal) -> (s, F_bal)
  double x_ref_d[3];     // -1 / S_delta
  double inv_S_d[3];     // 1 / S_delta
  double q_lin[3];       // linear cost in delta_hat
  bool iso;              // Q isotropic per part: the column scaling folds into the sole rows
  double Cfm[2][NL][3];  // sole rows (part f|m, row, axis), scaled when iso
  double S_fm[2][3];     // column scaling per (part, axis)
  double c_sole[NL];     // right-hand sides of one sole's rows
  double scale_c[NL];    // certificate scales of the sole rows
  double lim_E[NV];      // certificate limits of |u|
  double tau_max[NJ];
  double tmax_ext[NV];   // (0, tau_max)
  double mg;
};

// The answer of one QP instance (the last certified one is held on failure).
struct QpAnswer {
  double F[12], s[3], tau[NJ];
};

// One wrench-distribution QP instance: its DAQP workspace, its limits, its last valid answer.
struct Wdqp {
  Daqp d;
  QpSetup k;
  bool has_last = false;
  QpAnswer last;
  int failures = 0;
};

// Assembled data of one step's problem (shared by the main, released and recovery QPs).
struct Problem {
  double D[NROW][15];  // staging matrix in the scaled variables
  double h[NROW];      // h_E = g - W 1 - Xi F_d (NV), h_c = C_R F_d (NC)
  double x_ref[15];
  const double* g;
  const double* Xi;    // (NV x 12) column-major
  const double* F_d;   // (12)
};

// Outcome of one solve.
struct QpOut {
  bool ok = false;
  int status = 0;      // index into HB_QP_STATUS_*
  int iterations = 0;
  double F[12], s[3], tau[NJ];
  double u[NV], rc[NC];
  bool has_residuals = false;
  double max_violation = 0.0;
};

void configure_qp(QpSetup& k, const double* params, bool released);
void assemble(const QpSetup& k, const double* core_out, Problem& p);
void solve_qp(Wdqp& q, const Problem& p, QpOut& out);
// Balance recovery: eq. (11) soft with a slack, contact model and torque limits kept.
// Returns true if certified; F, s, tau and the miss of eq. (11) in `out` / `miss`.
bool solve_recovery(Daqp& d, const QpSetup& k, const double* params, const Problem& p, QpOut& out,
                    double& miss);

}  // namespace HB_NS

namespace hb = HB_NS;

#endif  // HB_INTERNAL_HPP
