// The whole 1 kHz step and the exported C API.
//
// m_hb_step(ctx, q, v, ref, out): input checks -> model terms -> task wrenches (eq. 7) ->
// hierarchy -> projected columns (eq. 10) -> wrench-distribution QP (eqs. 11-16) -> torque
// (eq. 17) -> HRO posture (eq. 21) -> the degradation ladder -> the final torque check, each
// stage timed in t_us (terms, tasks, hierarchy, qp, total). The structure (contacts, tasks, the
// variant's hierarchy) is the generated tables'. In order:
//
//   bad_input    the input is refused (NaN/Inf, out of range, zero or non-unit quaternion): the
//                last torque is held;
//   singular     the hierarchy is singular: the core maps the task wrenches without projection
//                and the step goes on with that;
//   relaxed      the QP scaled lower task wrenches down (Sec. II-E, order and weights from params);
//   saturated    the torque limits of joints F_bal cannot reach (arms, torso) would make the QP give
//                up the wrench of the hierarchy's `protect` task (the CoM): solved again with those
//                limits released, the actuators saturate;
//   recovered    eqs. (11)-(16) infeasible: the recovery QP misses eq. (11) by the least amount;
//   qp_fallback  that failed too: the last torque is held.
//   watchdog     more than params[watchdog_steps] steps in a row were held (bad_input or
//                qp_fallback): pure joint damping -D_pose theta_dot within tau_max instead.
//
// Memory: everything is sized at compile time from the model's dimensions; m_hb_alloc is the only
// allocation (the context and DAQP's workspaces). Contexts are independent: no static state, one
// context per thread.
#include <cmath>
#include <cstring>
#include <new>

#include "hb_internal.hpp"

namespace HB_NS {


namespace {

struct RefRange {
  int offset, size;
  double max_abs;  // 0: a quaternion field (checked by its norm)
};
const RefRange kRefRanges[] = HB_REF_RANGES;
struct ParamRange {
  int offset, size;
  double lo, hi;
  int lo_open;  // 1: lo < x, 0: lo <= x
};
const ParamRange kParamRanges[] = HB_PARAM_RANGES;
constexpr int kParamFields = static_cast<int>(sizeof(kParamRanges) / sizeof(kParamRanges[0]));
const double kParamsDefault[HB_PARAMS_SIZE] = HB_PARAMS_DEFAULT;
const double kQ0[NQ] = HB_Q0;

// The params offset of the posture's damping D_pose (the watchdog's safe output), -1 if none.
int d_pose_offset() {
  for (const TaskRow& t : kTasks)
    if (t.type == HB_TASK_POSTURE) return t.par[1];
  return -1;
}

// Marks a live context of this build (from its formulation hash): NULL and a context of another
// model or build are refused. A freed, foreign or uninitialised pointer is undefined behaviour
// (like free()): reading its first 8 bytes may crash or even match.
constexpr unsigned long long kCtxMagic = HB_CTX_MAGIC;

struct Ctx {
  unsigned long long magic = kCtxMagic;
  Core core;
  double params[HB_PARAMS_SIZE];
  int variant = 0;
  Wdqp main, released;
  Daqp recovery;
  QpSetup k_recovery;
  Problem prob;
  double q[NQ];  // the configuration with its base quaternion normalised
  double last_tau[NJ];
  long long held = 0;  // steps in a row that held the last torque (the watchdog's count)
  bool has_passive = false;
  QpOut r_main, r_rel, r_rec;
};

bool all_finite(const double* x, int n) {
  for (int i = 0; i < n; ++i)
    if (!std::isfinite(x[i])) return false;
  return true;
}

bool within(const double* x, int n, double m) {
  for (int i = 0; i < n; ++i)
    if (!(std::fabs(x[i]) <= m)) return false;
  return true;
}

// 0: unit within the tolerance (normalised into out); else the zero / norm reason.
int check_quat(const double* qx, double* out, int zero_code, int norm_code) {
  if (!within(qx, 4, 2.0)) return norm_code;  // no overflow below; such a quaternion is not unit
  const double n = std::sqrt(qx[0] * qx[0] + qx[1] * qx[1] + qx[2] * qx[2] + qx[3] * qx[3]);
  if (!(n > HB_CONST_QUAT_ZERO_NORM)) return zero_code;
  if (!(std::fabs(n - 1.0) <= HB_CONST_QUAT_NORM_TOL)) return norm_code;
  if (out)
    for (int i = 0; i < 4; ++i) out[i] = qx[i] / n;
  return 0;
}

// The input checks of a step (and of the checked core): a HB_BAD_* reason, 0 if accepted. `qn`
// receives q with its base quaternion normalised.
int check_input(const double* q, const double* v, const double* ref, double* qn) {
  if (!q || !v || !ref) return HB_BAD_NULL_POINTER;
  if (!all_finite(q, NQ)) return HB_BAD_Q_NONFINITE;
  if (!all_finite(v, NV)) return HB_BAD_V_NONFINITE;
  if (!all_finite(ref, HB_REF_SIZE)) return HB_BAD_REF_NONFINITE;
  if (!within(q, 3, HB_CONST_MAX_POSITION) || !within(q + 7, NJ, HB_CONST_MAX_ANGLE)) return HB_BAD_Q_RANGE;
  if (!within(v, NV, HB_CONST_MAX_VELOCITY)) return HB_BAD_V_RANGE;
  for (const RefRange& r : kRefRanges)
    if (r.max_abs > 0.0 && !within(ref + r.offset, r.size, r.max_abs)) return HB_BAD_REF_RANGE;
  std::memcpy(qn, q, sizeof(double) * NQ);
  if (int c = check_quat(q + 3, qn + 3, HB_BAD_BASE_QUAT_ZERO, HB_BAD_BASE_QUAT_NORM)) return c;
  for (const RefRange& r : kRefRanges)
    if (r.max_abs == 0.0)
      for (int i = 0; i < r.size; i += 4)
        if (int c = check_quat(ref + r.offset + i, nullptr, HB_BAD_REF_QUAT_ZERO, HB_BAD_REF_QUAT_NORM)) return c;
  return 0;
}

// The field (HB_FIELD_*) of the params entry at `offset`, -1 if none.
int field_at(int offset) {
  for (int f = 0; f < kParamFields; ++f)
    if (offset >= kParamRanges[f].offset && offset < kParamRanges[f].offset + kParamRanges[f].size) return f;
  return -1;
}

// The checks of a params vector, in the order of the contract's PARAMS_REFUSALS: every entry
// finite and in its field's range (the TOML schema's), field by field; then per sole its CoP
// intervals min < max (eq. 15), per contact f_min < f_max, the contacts' f_min at most m g in sum
// (eq. 13), and per hierarchy its soft-constraint weights strictly increasing along its
// relax_order and each above every contact's Q entry (Sec. II-E). Returns 0 or a
// HB_PARAMS_BAD_* reason, the HB_FIELD_* refused into `field` (-1 if none).
int check_params(const double* p, int& field) {
  field = -1;
  for (int f = 0; f < kParamFields; ++f) {
    const ParamRange& r = kParamRanges[f];
    for (int i = 0; i < r.size; ++i) {
      const double x = p[r.offset + i];
      field = f;
      if (!std::isfinite(x)) return HB_PARAMS_BAD_NONFINITE;
      if (!((r.lo_open ? x > r.lo : x >= r.lo) && x <= r.hi)) return HB_PARAMS_BAD_RANGE;
    }
  }
  for (const ContactRow& ct : kContacts) {
    if (ct.par_cop_x < 0) continue;
    field = field_at(ct.par_cop_x);
    if (!(p[ct.par_cop_x] < p[ct.par_cop_x + 1])) return HB_PARAMS_BAD_COP_INTERVAL;
    field = field_at(ct.par_cop_y);
    if (!(p[ct.par_cop_y] < p[ct.par_cop_y + 1])) return HB_PARAMS_BAD_COP_INTERVAL;
  }
  for (const ContactRow& ct : kContacts) {
    field = field_at(ct.par_f_min);
    if (!(p[ct.par_f_min] < p[ct.par_f_max])) return HB_PARAMS_BAD_F_BOUNDS;
  }
  double f_min_sum = 0.0;
  for (const ContactRow& ct : kContacts) f_min_sum += p[ct.par_f_min];
  field = field_at(kContacts[0].par_f_min);
  if (!(f_min_sum <= HB_MASS * HB_CONST_GRAVITY)) return HB_PARAMS_BAD_F_MIN_WEIGHT;
  field = field_at(HB_PARAMS_RELAX_W);
  double q_max = 0.0;
  for (const ContactRow& ct : kContacts)
    for (int i = 0; i < ct.dim; ++i) q_max = std::fmax(q_max, p[ct.par_Q + i]);
  for (int h = 0; h < NH; ++h) {
    const HierarchyRow& hr = kHierarchies[h];
    const double* w = p + HB_PARAMS_RELAX_W + h * NT;
    for (int k = 0; k < hr.n_relax; ++k) {
      const double wk = w[hr.relax_order[k]];
      if (!(wk > q_max)) return HB_PARAMS_BAD_RELAX_WEIGHTS;
      if (k > 0 && !(w[hr.relax_order[k - 1]] < wk)) return HB_PARAMS_BAD_RELAX_WEIGHTS;
    }
  }
  field = -1;
  return 0;
}

// The QP's constant data for the context's parameters and hierarchy.
void configure(Ctx& c) {
  configure_qp(c.main.k, c.params, c.variant, false);
  configure_qp(c.released.k, c.params, c.variant, true);
}

void write_answer(const QpOut& r, double* out) {
  std::memcpy(out + HB_STEP_U, r.u, sizeof(double) * NV);
  std::memcpy(out + HB_STEP_RC, r.rc, sizeof(double) * NCR);
}

int ladder(Ctx& c, const double* q, const double* v, const double* ref, double* out) {
  const double t0 = now_us();
  double* core = out + HB_STEP_CORE;
  double* tau = out + HB_STEP_TAU;
  double* t_us = out + HB_STEP_T_US;
  for (int k = 0; k < kStages; ++k) t_us[k] = 0.0;
  out[HB_STEP_RELEASED] = 0.0;
  out[HB_STEP_SATURATED] = 0.0;
  out[HB_STEP_RECOVERY_MISS] = 0.0;
  out[HB_STEP_QP_ITERATIONS] = 0.0;
  out[HB_STEP_QP_STATUS] = HB_QP_NOT_RUN;
  const int bad = check_input(q, v, ref, c.q);
  out[HB_STEP_BAD_INPUT] = bad;
  if (bad) {
    std::memcpy(tau, c.last_tau, sizeof(double) * NJ);
    std::memset(out + HB_STEP_F_BAL, 0, sizeof(double) * NF);
    std::memset(out + HB_STEP_S, 0, sizeof(double) * NT);
    std::memset(out + HB_STEP_U, 0, sizeof(double) * NV);
    std::memset(out + HB_STEP_RC, 0, sizeof(double) * NCR);
    std::memset(core, 0, sizeof(double) * HB_CORE_SIZE);
    out[HB_STEP_STATUS] = HB_STATUS_BAD_INPUT;
    out[HB_STEP_CORE_STATUS] = HB_CODE_BAD_INPUT;
    t_us[kStageTotal] = now_us() - t0;
    return HB_STATUS_BAD_INPUT;
  }
  const HierarchyRow& hr = kHierarchies[c.variant];
  const int st = run_core(c.core, c.q, v, ref, c.params, c.variant, core, t_us);
  out[HB_STEP_CORE_STATUS] = st;
  const double t1 = now_us();
  int status = (st != HB_CODE_OK) ? HB_STATUS_SINGULAR : HB_STATUS_OK;

  // The ladder protects the hierarchy's `protect` task (the CoM): a lower scale of it than
  // release_s_com tries the released torque limits.
  const int pr = hr.protect;
  assemble(c.main.k, core, c.prob);
  solve_qp(c.main, c.prob, c.r_main);
  const QpOut* use = &c.r_main;
  bool released = false;
  if ((!c.r_main.ok || c.r_main.s[pr] < 1.0 - HB_CONST_RELEASE_S_COM) && c.has_passive) {
    solve_qp(c.released, c.prob, c.r_rel);
    if (c.r_rel.ok && (!c.r_main.ok || c.r_rel.s[pr] > c.r_main.s[pr] + HB_CONST_RELEASE_GAIN)) {
      use = &c.r_rel;
      released = true;
    }
  }
  out[HB_STEP_QP_STATUS] = use->status;
  out[HB_STEP_QP_ITERATIONS] = use->iterations;
  const QpOut* answer = use;
  if (use->ok) {
    std::memcpy(tau, use->tau, sizeof(double) * NJ);
  } else {
    double miss = 0.0;
    if (solve_recovery(c.recovery, c.main.k, c.prob, c.r_rec, miss)) {
      status = HB_STATUS_RECOVERED;
      std::memcpy(tau, c.r_rec.tau, sizeof(double) * NJ);
      out[HB_STEP_RECOVERY_MISS] = miss;
      answer = &c.r_rec;
    } else {
      status = HB_STATUS_QP_FALLBACK;
      std::memcpy(tau, c.last_tau, sizeof(double) * NJ);
    }
  }
  std::memcpy(out + HB_STEP_F_BAL, answer->F, sizeof(double) * NF);
  std::memcpy(out + HB_STEP_S, answer->s, sizeof(double) * NT);
  if (answer->has_residuals) {
    write_answer(*answer, out);
  } else {
    std::memset(out + HB_STEP_U, 0, sizeof(double) * NV);
    std::memset(out + HB_STEP_RC, 0, sizeof(double) * NCR);
  }
  // Eq. (21): the HRO posture term is added after the optimisation.
  if (!hr.projected && st == HB_CODE_OK && status != HB_STATUS_QP_FALLBACK)
    for (int j = 0; j < NJ; ++j) tau[j] -= core[HB_CORE_U_NULL + j];
  // Actuator saturation (the HRO term and a released solve leave the limits to the actuators).
  bool saturated = false;
  const double* tau_max = c.params + HB_PARAMS_TAU_MAX;
  for (int j = 0; j < NJ; ++j) {
    if (std::fabs(tau[j]) > tau_max[j]) {
      saturated = true;
      tau[j] = std::fmin(tau_max[j], std::fmax(-tau_max[j], tau[j]));
    }
  }
  if (status == HB_STATUS_OK) {
    if (released) {
      status = HB_STATUS_SATURATED;
    } else {
      for (int k = 0; k < NT; ++k)
        if (answer->s[k] < 1.0 - HB_CONST_RELAXED_TOL) status = HB_STATUS_RELAXED;
    }
  }
  if (!all_finite(tau, NJ)) {  // defensive: certified answers are finite
    std::memcpy(tau, c.last_tau, sizeof(double) * NJ);
    status = HB_STATUS_QP_FALLBACK;
  }
  std::memcpy(c.last_tau, tau, sizeof(double) * NJ);
  out[HB_STEP_STATUS] = status;
  out[HB_STEP_RELEASED] = released ? 1.0 : 0.0;
  out[HB_STEP_SATURATED] = saturated ? 1.0 : 0.0;
  const double t2 = now_us();
  t_us[kStageQp] = t2 - t1;
  t_us[kStageTotal] = t2 - t0;
  return status;
}

// The watchdog. A step that holds the last torque (bad_input, qp_fallback) counts; any other
// resets the count. Once more than params[watchdog_steps] steps in a row were held (0: never),
// the held torque is replaced by the safe output, pure joint damping tau = -D_pose theta_dot
// clipped to tau_max (zero torque where v itself is refused: NULL, NaN/Inf or out of range), and
// the status is watchdog; out's other fields (the reason in bad_input, the QP's status) stay.
// The held torque itself is kept: a later fault holds the last torque a step really returned.
int step(Ctx& c, const double* q, const double* v, const double* ref, double* out) {
  const int status = ladder(c, q, v, ref, out);
  const bool held = status == HB_STATUS_BAD_INPUT || status == HB_STATUS_QP_FALLBACK;
  c.held = held ? (c.held < (1LL << 62) ? c.held + 1 : c.held) : 0;
  const double limit = c.params[HB_PARAMS_WATCHDOG_STEPS];
  if (!held || limit <= 0.0 || static_cast<double>(c.held) <= limit) return status;
  double* tau = out + HB_STEP_TAU;
  const bool v_ok = v && all_finite(v, NV) && within(v, NV, HB_CONST_MAX_VELOCITY);
  const int d_off = d_pose_offset();
  const double* tau_max = c.params + HB_PARAMS_TAU_MAX;
  for (int j = 0; j < NJ; ++j) {
    const double t = (v_ok && d_off >= 0) ? -c.params[d_off + j] * v[6 + j] : 0.0;
    tau[j] = std::fmin(tau_max[j], std::fmax(-tau_max[j], t));
  }
  out[HB_STEP_STATUS] = HB_STATUS_WATCHDOG;
  return HB_STATUS_WATCHDOG;
}

Ctx* ctx_of(HB_CTX* p) {
  Ctx* c = reinterpret_cast<Ctx*>(p);
  return c && c->magic == kCtxMagic ? c : nullptr;
}

}  // namespace
}  // namespace HB_NS

using hb::Ctx;
using hb::ctx_of;

extern "C" {

HB_EXPORT int HB_SYM(hb_nv)(void) { return hb::NV; }
HB_EXPORT int HB_SYM(hb_nq)(void) { return hb::NQ; }
HB_EXPORT int HB_SYM(hb_casadi_int_size)(void) { return (int)sizeof(casadi_int); }
HB_EXPORT const char* HB_SYM(hb_hash)(void) { return HB_HASH; }
HB_EXPORT const char* HB_SYM(hb_version)(void) { return HB_VERSION; }
HB_EXPORT int HB_SYM(hb_version_number)(void) { return HB_VERSION_NUMBER; }

// Sizes of the buffers: 0 ref, 1 params, 2 core, 3 step; -1 otherwise.
HB_EXPORT int HB_SYM(hb_layout_size)(int which) {
  switch (which) {
    case 0: return HB_REF_SIZE;
    case 1: return HB_PARAMS_SIZE;
    case 2: return HB_CORE_SIZE;
    case 3: return HB_STEP_SIZE;
    default: return -1;
  }
}

// The contract's name of every code of every enum (tables generated from the contract).
#define HB_NAME_FUNCTION(fn, ...)                                               \
  HB_EXPORT const char* HB_SYM(fn)(int code) {                                  \
    static const char* const names[] = __VA_ARGS__;                             \
    constexpr int n = static_cast<int>(sizeof(names) / sizeof(names[0]));       \
    return (code >= 0 && code < n) ? names[code] : "unknown";                   \
  }
HB_NAME_FUNCTION(hb_status_name, HB_STATUS_NAMES)
HB_NAME_FUNCTION(hb_variant_name, HB_VARIANT_NAMES)
HB_NAME_FUNCTION(hb_bad_input_name, HB_BAD_INPUT_NAMES)
HB_NAME_FUNCTION(hb_core_code_name, HB_CORE_CODE_NAMES)
HB_NAME_FUNCTION(hb_qp_status_name, HB_QP_STATUS_NAMES)
HB_NAME_FUNCTION(hb_params_refusal_name, HB_PARAMS_REFUSAL_NAMES)
HB_NAME_FUNCTION(hb_param_field_name, HB_PARAM_FIELD_NAMES)
#undef HB_NAME_FUNCTION

HB_EXPORT void HB_SYM(hb_free)(HB_CTX* p) {
  Ctx* c = ctx_of(p);
  if (!c) return;
  c->magic = 0;  // a stale copy of the pointer is then likely refused (its use is still undefined)
  c->main.d.release();
  c->released.d.release();
  c->recovery.release();
  delete c;
}

HB_EXPORT HB_CTX* HB_SYM(hb_alloc)(void) {
  Ctx* c = new (std::nothrow) Ctx();
  if (!c) return nullptr;
  std::memcpy(c->params, hb::kParamsDefault, sizeof(c->params));
  std::memset(c->last_tau, 0, sizeof(c->last_tau));
  static const int passive[hb::NJ] = HB_PASSIVE_JOINTS;
  for (int j = 0; j < hb::NJ; ++j) c->has_passive = c->has_passive || passive[j];
  hb::configure(*c);
  if (c->main.d.setup(hb::NQP) || c->released.d.setup(hb::NQP) || c->recovery.setup(hb::NQPMAX)) {
    HB_SYM(hb_free)(reinterpret_cast<HB_CTX*>(c));
    return nullptr;
  }
  return reinterpret_cast<HB_CTX*>(c);
}

HB_EXPORT int HB_SYM(hb_set_variant)(HB_CTX* p, int variant) {
  if (!ctx_of(p) || variant < 0 || variant >= HB_N_VARIANTS) return 1;
  Ctx& c = *ctx_of(p);
  c.variant = variant;
  hb::configure(c);  // the soft-constraint weights are the hierarchy's
  return 0;
}

HB_EXPORT int HB_SYM(hb_variant)(HB_CTX* p) { return ctx_of(p) ? ctx_of(p)->variant : -1; }

// Returns 0, or the HB_PARAMS_BAD_* reason of the refusal (nothing changes then).
HB_EXPORT int HB_SYM(hb_set_params)(HB_CTX* p, const double* params) {
  if (!ctx_of(p) || !params) return HB_PARAMS_BAD_NULL_POINTER;
  int field;
  if (const int why = hb::check_params(params, field)) return why;
  Ctx& c = *ctx_of(p);
  std::memcpy(c.params, params, sizeof(c.params));
  hb::configure(c);
  return 0;
}

// The checks of hb_set_params alone: 0 or a HB_PARAMS_BAD_* reason; the HB_FIELD_* refused into
// *field if not null (-1 if none).
HB_EXPORT int HB_SYM(hb_check_params)(const double* params, int* field) {
  int f = -1;
  const int why = params ? hb::check_params(params, f) : HB_PARAMS_BAD_NULL_POINTER;
  if (field) *field = f;
  return why;
}

HB_EXPORT void HB_SYM(hb_get_params)(HB_CTX* p, double* params) {
  if (ctx_of(p) && params) std::memcpy(params, ctx_of(p)->params, sizeof(ctx_of(p)->params));
}

HB_EXPORT void HB_SYM(hb_default_params)(double* params) {
  if (params) std::memcpy(params, hb::kParamsDefault, sizeof(hb::kParamsDefault));
}

HB_EXPORT void HB_SYM(hb_q0)(double* q) {
  if (q) std::memcpy(q, hb::kQ0, sizeof(hb::kQ0));
}

// Forget the held torque and the QP's working sets and last answers.
HB_EXPORT void HB_SYM(hb_reset)(HB_CTX* p) {
  if (!ctx_of(p)) return;
  Ctx& c = *ctx_of(p);
  std::memset(c.last_tau, 0, sizeof(c.last_tau));
  c.held = 0;
  for (hb::Wdqp* w : {&c.main, &c.released}) {
    w->has_last = false;
    w->failures = 0;
    w->d.cold = true;
  }
}

// One whole step (see the top of this file). Never fails: returns the HB_STATUS_* of the step,
// the torque is always finite. Layout of `out`: HB_STEP_*. A null q, v or ref is refused like a
// NaN (HB_BAD_NULL_POINTER, the last torque held); with no context or no `out` there is nothing
// to hold or write: HB_STATUS_BAD_INPUT is returned and nothing is written.
HB_EXPORT int HB_SYM(hb_step)(HB_CTX* p, const double* q, const double* v, const double* ref, double* out) {
  Ctx* c = ctx_of(p);
  if (!c || !out) return HB_STATUS_BAD_INPUT;
  return hb::step(*c, q, v, ref, out);
}

// References equal to the pose at q with zero velocities: every task's frames where they are
// (com_frame: the CoM and its frame's orientation), theta_d = q's joints, no feed-forward,
// F_bal^d the weight shared equally by the soles' normal forces (by every contact's if there is
// no sole). Returns 0, or a HB_BAD_* reason for q.
HB_EXPORT int HB_SYM(hb_references_at)(HB_CTX* p, const double* q, double* ref) {
  if (!ctx_of(p) || !q || !ref) return HB_BAD_NULL_POINTER;
  Ctx& c = *ctx_of(p);
  std::memset(ref, 0, sizeof(double) * HB_REF_SIZE);
  static const double zero_v[hb::NV] = {0};
  double probe[HB_REF_SIZE] = {0};  // a valid reference buffer: only q is checked here
  for (const hb::RefRange& r : hb::kRefRanges)
    if (r.max_abs == 0.0)
      for (int i = 0; i < r.size; i += 4) probe[r.offset + i + 3] = 1.0;
  const int bad = hb::check_input(q, zero_v, probe, c.q);
  if (bad) return bad;
  hb::eval_terms(c.core, c.q);
  const hb::Terms& t = c.core.t;
  auto quat_of = [](const hb::Mat3& R, double* xyzw) {
    const Eigen::Quaterniond qq(R);
    xyzw[0] = qq.x(), xyzw[1] = qq.y(), xyzw[2] = qq.z(), xyzw[3] = qq.w();
  };
  for (const hb::TaskRow& tk : hb::kTasks) {
    if (tk.type == HB_TASK_POSTURE) {
      for (int j = 0; j < hb::NJ; ++j) ref[tk.ref[0] + j] = c.q[7 + j];
      continue;
    }
    // the pose's fields: pos (frame6d, com_frame, position3d: ref[0]), quat (orientation3d:
    // ref[0]; frame6d, com_frame: ref[1])
    const bool has_pos = tk.type != HB_TASK_ORIENTATION3D, has_quat = tk.type != HB_TASK_POSITION3D;
    const int quat = (tk.type == HB_TASK_ORIENTATION3D) ? tk.ref[0] : tk.ref[1];
    for (int f = 0; f < tk.n_frames; ++f) {
      const int fi = tk.frame0 + f;
      if (has_pos)
        for (int i = 0; i < 3; ++i) ref[tk.ref[0] + 3 * f + i] = (tk.type == HB_TASK_COM_FRAME) ? t.com(i) : t.p(i, fi);
      if (has_quat) quat_of(t.R.middleCols<3>(3 * fi), ref + quat + 4 * f);
    }
  }
  int n_soles = 0;
  for (const hb::ContactRow& ct : hb::kContacts) n_soles += ct.type == HB_CONTACT_SURFACE6D;
  for (const hb::ContactRow& ct : hb::kContacts)
    if (n_soles == 0 || ct.type == HB_CONTACT_SURFACE6D)
      ref[ct.ref_F + 2] = HB_MASS * HB_CONST_GRAVITY / (n_soles ? n_soles : hb::NCT);
  return 0;
}

// The checked controller core alone (the Python QP backends and the analysis): the same input
// checks as the step and the checks of hb_set_params on `params` (reason into *bad if not null:
// HB_BAD_PARAMS for refused parameters), then the HB_CORE_* block. Returns a core code; on a
// refusal the block (if `out` is not null) is zeroed.
HB_EXPORT int HB_SYM(hb_controller_core)(HB_CTX* p, const double* q, const double* v, const double* ref,
                                         const double* params, int variant, double* out, int* bad) {
  if (!ctx_of(p) || !params || !out) {
    if (out) std::memset(out, 0, sizeof(double) * HB_CORE_SIZE);
    if (bad) *bad = HB_BAD_NULL_POINTER;
    return HB_CODE_BAD_INPUT;
  }
  Ctx& c = *ctx_of(p);
  int reason = hb::check_input(q, v, ref, c.q);
  int field;
  if (!reason && hb::check_params(params, field)) reason = HB_BAD_PARAMS;
  if (bad) *bad = reason;
  if (reason || variant < 0 || variant >= HB_N_VARIANTS) {
    std::memset(out, 0, sizeof(double) * HB_CORE_SIZE);
    return HB_CODE_BAD_INPUT;
  }
  return hb::run_core(c.core, c.q, v, ref, params, variant, out, nullptr);
}

// Explicit hierarchy quantities for a projected variant: N (one pointer per level below the
// contacts, N_2..N_r in level order, nv x nv each), Z (stacked Z_1..Z_r), Jbar (stacked),
// Lambda. N, any entry of N and any other output pointer may be null. Returns a core code: bad input for a q the step refuses
// (non-finite, out of range, a zero or non-unit base quaternion).
HB_EXPORT int HB_SYM(hb_hierarchy)(HB_CTX* p, const double* q, int variant, double* const* N, double* Z,
                                   double* Jbar, double* Lambda) {
  if (!ctx_of(p) || !q) return HB_CODE_NULL_POINTER;
  Ctx& c = *ctx_of(p);
  if (variant < 0 || variant >= HB_N_VARIANTS || !hb::kHierarchies[variant].projected) return HB_CODE_BAD_INPUT;
  // The step's checks of q: finite, within range, a unit base quaternion (normalised, as there).
  if (!hb::all_finite(q, hb::NQ) || !hb::within(q, 3, HB_CONST_MAX_POSITION) ||
      !hb::within(q + 7, hb::NJ, HB_CONST_MAX_ANGLE))
    return HB_CODE_BAD_INPUT;
  std::memcpy(c.q, q, sizeof(double) * hb::NQ);
  if (hb::check_quat(q + 3, c.q + 3, 1, 1)) return HB_CODE_BAD_INPUT;
  return hb::hierarchy_explicit(c.core, c.q, variant, N, Z, Jbar, Lambda);
}

}  // extern "C"
