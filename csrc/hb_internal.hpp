// hierbal core, internal declarations shared by its translation units.
//
// Model-agnostic: the dimensions, the symbol prefix, the buffer layouts, the contract (status
// codes, constants), the structure tables (contacts, tasks, hierarchies) and the parameter
// defaults come from the generated header `hb_model.h` of one model (emitted by
// codegen/c_headers.py from hierbal_cli/base/contract.py and structure.py). One model per build;
// every size below is a compile-time constant or maximum (Eigen's bounded dynamic sizes), so the
// step allocates nothing. The core loops over the tables: one kernel per task type, one row
// kernel per contact type, the projectors over any number of levels; no code path names a
// hierarchy.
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

#include <ctime>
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

// ---------------------------------------------------------------- sizes (hb_model.h)

constexpr int NQ = HB_NQ;
constexpr int NV = HB_NV;
constexpr int NJ = HB_NV - 6;              // actuated joints
constexpr int NCT = HB_N_CONTACTS;         // contacts
constexpr int NT = HB_N_TASKS;             // tasks (posture included): columns of W, entries of s
constexpr int NH = HB_N_HIERARCHIES;       // hierarchies (= variants)
constexpr int NFR = HB_N_FRAMES;           // operational frames: contacts', then tasks'
constexpr int NF = HB_N_FORCE;             // force variables F_bal (rows of J_bal)
constexpr int NCR = HB_N_CONTACT_ROWS;     // QP contact rows, every contact
constexpr int NTR = HB_N_TASK_ROWS;        // rows of J_t (the non-posture tasks)
constexpr int MAXA = HB_MAX_AUG;           // largest rows of J_aug over the hierarchies
constexpr int MAXL = HB_MAX_LEVELS;        // largest number of levels below the contacts
constexpr int MAXCR = HB_MAX_CONTACT_ROWS; // largest rows of one contact
static_assert(MAXA < NV, "J_aug must have fewer rows than nv: the posture needs a null space");
static_assert(NF >= 6 && MAXA >= NF, "the contacts must span the base wrench of eq. (11)");
static_assert(HB_N_VARIANTS == NH, "one variant per hierarchy");

using MatV = Eigen::Matrix<double, NV, NV>;
using VecV = Eigen::Matrix<double, NV, 1>;
using VecJ = Eigen::Matrix<double, NJ, 1>;
using Mat3 = Eigen::Matrix3d;
using Vec3 = Eigen::Vector3d;
using Vec6 = Eigen::Matrix<double, 6, 1>;
using VecF = Eigen::Matrix<double, NF, 1>;
// Heap-free dynamic sizes, bounded at compile time: no allocation in the control loop.
using VecK = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, MAXA, 1>;                        // <= MAXA
using MatKV = Eigen::Matrix<double, Eigen::Dynamic, NV, 0, MAXA, NV>;                     // J_aug
using MatVK = Eigen::Matrix<double, NV, Eigen::Dynamic, 0, NV, MAXA>;                     // J_aug^T
using MatK = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, MAXA, MAXA>;        // G
using MatKJ = Eigen::Matrix<double, Eigen::Dynamic, NJ, 0, MAXA, NJ>;                     // eq. (21)

// ---------------------------------------------------------------- the structure tables

// One contact (HB_CONTACT_TABLE): its type (HB_CONTACT_*), force variables and their offset f0
// in F_bal, its QP rows and their offset rc0 in the contact rows, its operational frame, the
// params offsets of its fields (-1: none), the offset of its part of F_bal^d in ref, and the
// world-from-surface rotation of a point contact (column-major; identity for a sole).
struct ContactRow {
  int type, dim, f0, n_rows, rc0, frame;
  int par_Q, par_f_min, par_f_max, par_mu, par_cop_x, par_cop_y;
  int ref_F;
  double R_surface[9];
};
// One task (HB_TASK_TABLE), in declaration order: its type (HB_TASK_*), its frames (frame0 the
// first; com_frame: the hip), its rows in J_t (row0 -1 for the posture), the ref offsets of its
// reference fields and the params offsets of its gains in the order of their kind (-1 padded),
// the params offset of e_max (-1: none).
struct TaskRow {
  int type, n_frames, frame0, n_rows, row0;
  int ref[4];
  int par[4];
  int par_e_max;
};
// One hierarchy (HB_HIERARCHY_TABLE): projected (0: HRO, Sec. II-F), the task the ladder
// protects, its levels below the contacts (level_of_task: 0-based, -1 not in it; the posture
// last), relax_order (first given up first), the rows of J_aug and the rows of the contacts and
// the first level (the HRO posture of eq. 21 is projected w.r.t. them).
struct HierarchyRow {
  int projected, protect, n_levels;
  int level_of_task[NT];
  int n_relax;
  int relax_order[NT];
  int n_aug, n_hro;
};
inline constexpr ContactRow kContacts[NCT] = HB_CONTACT_TABLE;
inline constexpr TaskRow kTasks[NT] = HB_TASK_TABLE;
inline constexpr HierarchyRow kHierarchies[NH] = HB_HIERARCHY_TABLE;

// The tables against the sizes, at compile time: every loop of the core relies on these (a
// contact's variables and rows contiguous in declaration order, a task's rows of J_t likewise,
// each hierarchy's J_aug within MAXA rows, its levels within MAXL, the posture alone last), so a
// header whose tables and sizes disagree does not build.
constexpr bool contacts_consistent() {
  int f = 0, rc = 0;
  for (const ContactRow& c : kContacts) {
    const bool sole = c.type == HB_CONTACT_SURFACE6D;
    if (c.f0 != f || c.rc0 != rc || c.dim != (sole ? 6 : 3) || c.n_rows != (sole ? 10 : 6) ||
        c.n_rows > MAXCR || c.frame < 0 || c.frame >= NFR || (sole && (c.par_cop_x < 0 || c.par_cop_y < 0)))
      return false;
    f += c.dim;
    rc += c.n_rows;
  }
  return f == NF && rc == NCR;
}
constexpr bool tasks_consistent() {
  int row = 0, postures = 0;
  for (const TaskRow& t : kTasks) {
    if (t.type == HB_TASK_POSTURE) {
      postures += 1;
      continue;
    }
    const int per_frame = (t.type == HB_TASK_FRAME6D || t.type == HB_TASK_COM_FRAME) ? 6 : 3;
    if (t.row0 != row || t.n_rows != per_frame * t.n_frames || t.frame0 < 0 || t.frame0 + t.n_frames > NFR)
      return false;
    row += t.n_rows;
  }
  return row == NTR && postures == 1;
}
constexpr bool hierarchies_consistent() {
  for (const HierarchyRow& h : kHierarchies) {
    if (h.n_levels < 1 || h.n_levels > MAXL || h.protect < 0 || h.protect >= NT || h.n_relax > NT) return false;
    int rows = NF, first = NF;
    for (int i = 0; i < NT; ++i) {
      const int l = h.level_of_task[i];
      if (l >= h.n_levels || (kTasks[i].type == HB_TASK_POSTURE) != (l == h.n_levels - 1)) return false;
      if (l >= 0 && kTasks[i].type != HB_TASK_POSTURE) rows += kTasks[i].n_rows;
      if (l == 0 && kTasks[i].type != HB_TASK_POSTURE) first += kTasks[i].n_rows;
    }
    if (rows != h.n_aug || rows > MAXA || h.n_hro != first) return false;
    for (int k = 0; k < h.n_relax; ++k)
      if (h.relax_order[k] < 0 || h.relax_order[k] >= NT) return false;
  }
  return true;
}
static_assert(contacts_consistent(), "HB_CONTACT_TABLE disagrees with HB_N_FORCE / HB_N_CONTACT_ROWS: regenerate");
static_assert(tasks_consistent(), "HB_TASK_TABLE disagrees with HB_N_TASK_ROWS (or not one posture): regenerate");
static_assert(hierarchies_consistent(), "HB_HIERARCHY_TABLE disagrees with the tasks or HB_MAX_*: regenerate");

// ---------------------------------------------------------------- model terms, hierarchy

// Generated model terms (CasADi): M, g, p_frames, R_frames, x_com, J_bal, J_t.
struct Terms {
  MatV M;
  VecV g;
  Eigen::Matrix<double, 3, NFR> p;
  Eigen::Matrix<double, 3, 3 * NFR> R;
  Vec3 com;
  Eigen::Matrix<double, NF, NV> J_bal;  // a sole 6 rows (LOCAL_WORLD_ALIGNED), a point 3 linear
  Eigen::Matrix<double, NTR, NV> J_t;   // the non-posture tasks' rows, stacked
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

// Factorisations of one hierarchy (hb_linalg.cpp): J_aug = [J_bal; level 1; level 2; ...] (n_aug
// rows; inside a level, its tasks in declaration order).
struct Hierarchy {
  TreeFactor fM;
  MatKV A;   // J_aug, rows by level
  MatVK Bt;  // L^-T A^T, so that G = Bt^T Bt = A M^-1 A^T
  MatVK P;   // M^-1 A^T (analysis functions only)
  MatK G;    // A M^-1 A^T (lower triangle)
  MatK C;    // lower Cholesky factor of G
  int n_aug = 0;
  int level_row0[MAXL + 1] = {};  // first row of each level in J_aug (the posture's: n_aug)
  int level_rows[MAXL + 1] = {};  // rows of each level (the posture's: nv - n_aug)
  double cond_G = 0.0;            // reciprocal condition number estimate of G (1-norm)
};

// Workspace of the model terms and the hierarchy (one per context).
struct Core {
  Terms t;
  Hierarchy h;
  casadi_real w[HB_MODEL_TERMS_SZ_W + 1];
  casadi_int iw[HB_MODEL_TERMS_SZ_IW + 1];
};

// The stages of a step timed in t_us (TIMING_STAGES of the contract).
enum Stage { kStageTerms = 0, kStageTasks = 1, kStageHierarchy = 2, kStageQp = 3, kStageTotal = 4, kStages = 5 };

inline double now_us() {
  timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return 1e6 * static_cast<double>(t.tv_sec) + 1e-3 * static_cast<double>(t.tv_nsec);
}

int eval_terms(Core& c, const double* q);
// Factorise M and G for the level order of hierarchy `hi`: 0, 1 (M not PD), 2 (singular).
int factor(Core& c, int hi, double cond_min);
// y <- N_k y, eq. (3), N_k the projector of the first k rows of J_aug.
void project(const Core& c, int k, VecV& y);
// Explicit N_2..N_r (N[l]: level l below the contacts, nv x nv), Z, Jbar, Lambda (analysis); N,
// any entry of it and any other pointer may be null. Returns a core code.
int hierarchy_explicit(Core& c, const double* q, int hi, double* const* N, double* Z, double* Jbar,
                       double* Lambda);
// The controller core (eqs. 7, 10, 21 and the consistent F_bal^d) on checked input; writes the
// HB_CORE_* block `out` and returns a core code (0, 1 or 2). `t_us` (may be null): the time of
// the terms, the tasks and the hierarchy (kStageTerms, kStageTasks, kStageHierarchy).
int run_core(Core& c, const double* q, const double* v, const double* ref, const double* params, int hi,
             double* out, double* t_us);

// ---------------------------------------------------------------- the wrench-distribution QP

// Variables: delta (one per task: 1 - s), y = F_bal - F_bal^d (NF); the recovery adds e (6).
constexpr int NQP = NT + NF;
constexpr int NQPMAX = NQP + 6;
constexpr int NROW = NV + NCR;     // general rows: eq. (11) (6), torques (NJ), contact rows (NCR)
constexpr int NCON = NT + NROW;    // + the simple bounds on delta

// One DAQP problem and workspace with room for up to NQPMAX variables.
struct Daqp {
  int nx = NQP;
  DAQPProblem prob{};
  DAQPWorkspace work{};
  DAQPSettings settings{};
  DAQPResult res{};
  double H[NQPMAX * NQPMAX];
  double f[NQPMAX];
  double A[NROW * NQPMAX];  // row-major (DAQP's layout)
  double bu[NCON], bl[NCON];
  int sense[NCON];
  double x[NQPMAX];
  bool ready = false;
  bool cold = true;
  int setup(int n_x);
  void release();
  // Solve with the data in A/bu/bl; hot-started unless `cold`. Returns DAQP's exit flag.
  int solve(int& iterations);
};

// Constant data of the QP derived from the parameters and the hierarchy (set by configure_qp).
struct QpSetup {
  double S[NQP];          // x = S x_hat, S = diag(P)^(-1/2), P = 2 diag(w, Q_1, ..., Q_nc)
  double P_hat[NQP];      // Hessian in x_hat (1 up to round-off)
  double S_signed[NQP];   // x_hat of (-s, F_bal) -> (s, F_bal)
  double x_ref_d[NT];    // -1 / S_delta
  double inv_S_d[NT];    // 1 / S_delta
  double q_lin[NT];      // linear cost in delta_hat
  bool iso[NCT];         // Q isotropic per part of a contact: the column scaling folds into its rows
  double Cfm[NCT][MAXCR][6];  // contact rows (row, part * 3 + axis), scaled when iso
  double S_fm[NCT][2][3];     // column scaling per (contact, part, axis)
  double c_row[NCR];     // right-hand sides of the contact rows
  double scale_c[NCR];   // certificate scales of the contact rows
  double lim_E[NV];      // certificate limits of |u|
  double tau_max[NJ];
  double tmax_ext[NV];   // (0, tau_max)
  double mg;
};

// The answer of one QP instance (the last certified one is held on failure).
struct QpAnswer {
  double F[NF], s[NT], tau[NJ];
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
  double D[NROW][NQP];  // staging matrix in the scaled variables
  double h[NROW];      // h_E = g - W 1 - Xi F_d (NV), h_c = C_R F_d (NCR)
  double x_ref[NQP];
  const double* g;
  const double* Xi;    // (NV x NF) column-major
  const double* F_d;   // (NF)
};

// Outcome of one solve.
struct QpOut {
  bool ok = false;
  int status = 0;      // index into HB_QP_STATUS_*
  int iterations = 0;
  double F[NF], s[NT], tau[NJ];
  double u[NV], rc[NCR];
  bool has_residuals = false;
  double max_violation = 0.0;
};

void configure_qp(QpSetup& k, const double* params, int hi, bool released);
void assemble(const QpSetup& k, const double* core_out, Problem& p);
void solve_qp(Wdqp& q, const Problem& p, QpOut& out);
// Balance recovery: eq. (11) soft with a slack, contact model and torque limits kept.
// Returns true if certified; F, s, tau and the miss of eq. (11) in `out` / `miss`.
bool solve_recovery(Daqp& d, const QpSetup& k, const Problem& p, QpOut& out, double& miss);

}  // namespace HB_NS

namespace hb = HB_NS;

#endif  // HB_INTERNAL_HPP
