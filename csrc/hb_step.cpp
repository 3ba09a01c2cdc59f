// The whole 1 kHz step and the exported C API.
//
// m_hb_step(ctx, q, v, ref, out): input checks -> model terms -> hierarchy -> task wrenches
// (eq. 7) -> projected columns (eq. 10) -> wrench-distribution QP (eqs. 11-16) -> torque (eq. 17)
// -> HRO posture (eq. 21) -> the degradation ladder -> the final torque check. In order:
//
//   bad_input    the input is refused (NaN/Inf, out of range, zero or non-unit quaternion): the
//                last torque is held;
//   singular     the hierarchy is singular: the core maps the task wrenches without projection
//                and the step goes on with that;
//   relaxed      the QP scaled lower task wrenches down (Sec. II-E, order and weights from params);
//   saturated    the torque limits of joints F_bal cannot reach (arms, torso) would make the QP give
//                up the CoM wrench: solved again with those limits released, the actuators saturate;
//   recovered    eqs. (11)-(16) infeasible: the recovery QP misses eq. (11) by the least amount;
//   qp_fallback  that failed too: the last torque is held.
//
// Memory: everything is sized at compile time from the model's dimensions; m_hb_alloc is the only
// allocation (the context and DAQP's workspaces). Contexts are independent: no static state, one
// context per thread.
#include <cmath>
#include <cstring>
#include <ctime>
#include <new>

#include "hb_internal.hpp"

namespace hb {

const VariantRow kVariants[HB_N_VARIANTS] = HB_VARIANT_TABLE;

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
  bool has_passive = false;
  QpOut r_main, r_rel, r_rec;
};

double now_us() {
  timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return 1e6 * static_cast<double>(t.tv_sec) + 1e-3 * static_cast<double>(t.tv_nsec);
}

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

// The checks of a params vector, in the order of the contract's PARAMS_REFUSALS: every entry
// finite and in its field's range (the TOML schema's), field by field; then the CoP intervals
// min < max (eq. 15), f_min at most m g / N_SOLES (eq. 13), the soft-constraint weights distinct
// and each above every Q_sole entry (Sec. II-E). Returns 0 or a HB_PARAMS_BAD_* reason, the
// HB_FIELD_* refused into `field` (-1 if none).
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
  field = HB_FIELD_PX;
  if (!(p[HB_PARAMS_PX] < p[HB_PARAMS_PX + 1])) return HB_PARAMS_BAD_COP_INTERVAL;
  field = HB_FIELD_PY;
  if (!(p[HB_PARAMS_PY] < p[HB_PARAMS_PY + 1])) return HB_PARAMS_BAD_COP_INTERVAL;
  field = HB_FIELD_F_MIN;
  if (!(p[HB_PARAMS_F_MIN] <= HB_F_MIN_MAX)) return HB_PARAMS_BAD_F_MIN_WEIGHT;
  field = HB_FIELD_RELAX_W;
  const double* w = p + HB_PARAMS_RELAX_W;
  double q_max = 0.0;
  for (int i = 0; i < 6; ++i) q_max = std::fmax(q_max, p[HB_PARAMS_Q_SOLE + i]);
  for (int k = 0; k < 3; ++k) {
    if (!(w[k] > q_max)) return HB_PARAMS_BAD_RELAX_WEIGHTS;
    for (int l = k + 1; l < 3; ++l)
      if (w[k] == w[l]) return HB_PARAMS_BAD_RELAX_WEIGHTS;
  }
  field = -1;
  return 0;
}

void configure(Ctx& c) {
  configure_qp(c.main.k, c.params, false);
  configure_qp(c.released.k, c.params, true);
}

void write_answer(const QpOut& r, double* out) {
  std::memcpy(out + HB_STEP_U, r.u, sizeof(double) * NV);
  std::memcpy(out + HB_STEP_RC, r.rc, sizeof(double) * NC);
}

int step(Ctx& c, const double* q, const double* v, const double* ref, double* out) {
  const double t0 = now_us();
  double* core = out + HB_STEP_CORE;
  double* tau = out + HB_STEP_TAU;
  out[HB_STEP_RELEASED] = 0.0;
  out[HB_STEP_SATURATED] = 0.0;
  out[HB_STEP_RECOVERY_MISS] = 0.0;
  out[HB_STEP_QP_ITERATIONS] = 0.0;
  out[HB_STEP_QP_STATUS] = HB_QP_NOT_RUN;
  const int bad = check_input(q, v, ref, c.q);
  out[HB_STEP_BAD_INPUT] = bad;
  if (bad) {
    std::memcpy(tau, c.last_tau, sizeof(double) * NJ);
    std::memset(out + HB_STEP_F_BAL, 0, sizeof(double) * 15);  // F_bal and s
    std::memset(out + HB_STEP_U, 0, sizeof(double) * (NV + NC));
    std::memset(core, 0, sizeof(double) * HB_CORE_SIZE);
    out[HB_STEP_STATUS] = HB_STATUS_BAD_INPUT;
    out[HB_STEP_CORE_STATUS] = HB_CODE_BAD_INPUT;
    const double t1 = now_us();
    out[HB_STEP_T_US + 0] = t1 - t0;
    out[HB_STEP_T_US + 1] = 0.0;
    out[HB_STEP_T_US + 2] = t1 - t0;
    return HB_STATUS_BAD_INPUT;
  }
  const int st = run_core(c.core, c.q, v, ref, c.params, c.variant, core);
  out[HB_STEP_CORE_STATUS] = st;
  const double t1 = now_us();
  int status = (st != HB_CODE_OK) ? HB_STATUS_SINGULAR : HB_STATUS_OK;

  assemble(c.main.k, core, c.prob);
  solve_qp(c.main, c.prob, c.r_main);
  const QpOut* use = &c.r_main;
  bool released = false;
  if ((!c.r_main.ok || c.r_main.s[1] < 1.0 - HB_CONST_RELEASE_S_COM) && c.has_passive) {
    solve_qp(c.released, c.prob, c.r_rel);
    if (c.r_rel.ok && (!c.r_main.ok || c.r_rel.s[1] > c.r_main.s[1] + HB_CONST_RELEASE_GAIN)) {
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
    if (solve_recovery(c.recovery, c.main.k, c.params, c.prob, c.r_rec, miss)) {
      status = HB_STATUS_RECOVERED;
      std::memcpy(tau, c.r_rec.tau, sizeof(double) * NJ);
      out[HB_STEP_RECOVERY_MISS] = miss;
      answer = &c.r_rec;
    } else {
      status = HB_STATUS_QP_FALLBACK;
      std::memcpy(tau, c.last_tau, sizeof(double) * NJ);
    }
  }
  std::memcpy(out + HB_STEP_F_BAL, answer->F, sizeof(double) * 12);
  std::memcpy(out + HB_STEP_S, answer->s, sizeof(double) * 3);
  if (answer->has_residuals) {
    write_answer(*answer, out);
  } else {
    std::memset(out + HB_STEP_U, 0, sizeof(double) * (NV + NC));
  }
  // Eq. (21): the HRO posture term is added after the optimisation.
  if (!kVariants[c.variant].projected && st == HB_CODE_OK && status != HB_STATUS_QP_FALLBACK)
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
      for (int k = 0; k < 3; ++k)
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
  out[HB_STEP_T_US + 0] = t1 - t0;
  out[HB_STEP_T_US + 1] = t2 - t1;
  out[HB_STEP_T_US + 2] = t2 - t0;
  return status;
}

Ctx* ctx_of(void* p) {
  Ctx* c = static_cast<Ctx*>(p);
  return c && c->magic == kCtxMagic ? c : nullptr;
}

}  // namespace
}  // namespace hb

using hb::Ctx;
using hb::ctx_of;

extern "C" {

HB_EXPORT int HB_SYM(hb_nv)(void) { return hb::NV; }
HB_EXPORT int HB_SYM(hb_nq)(void) { return hb::NQ; }
HB_EXPORT int HB_SYM(hb_casadi_int_size)(void) { return (int)sizeof(casadi_int); }
HB_EXPORT const char* HB_SYM(hb_hash)(void) { return HB_HASH; }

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

HB_EXPORT const char* HB_SYM(hb_status_name)(int status) {
  static const char* const names[] = HB_STATUS_NAMES;
  return (status >= 0 && status < HB_N_STATUSES) ? names[status] : "unknown";
}

HB_EXPORT void HB_SYM(hb_free)(void* p) {
  Ctx* c = ctx_of(p);
  if (!c) return;
  c->magic = 0;  // a stale copy of the pointer is then likely refused (its use is still undefined)
  c->main.d.release();
  c->released.d.release();
  c->recovery.release();
  delete c;
}

HB_EXPORT void* HB_SYM(hb_alloc)(void) {
  Ctx* c = new (std::nothrow) Ctx();
  if (!c) return nullptr;
  std::memcpy(c->params, hb::kParamsDefault, sizeof(c->params));
  std::memset(c->last_tau, 0, sizeof(c->last_tau));
  static const int passive[hb::NJ] = HB_PASSIVE_JOINTS;
  for (int j = 0; j < hb::NJ; ++j) c->has_passive = c->has_passive || passive[j];
  hb::configure(*c);
  if (c->main.d.setup(15) || c->released.d.setup(15) || c->recovery.setup(21)) {
    HB_SYM(hb_free)(c);
    return nullptr;
  }
  return c;
}

HB_EXPORT int HB_SYM(hb_set_variant)(void* p, int variant) {
  if (!ctx_of(p) || variant < 0 || variant >= HB_N_VARIANTS) return 1;
  ctx_of(p)->variant = variant;
  return 0;
}

HB_EXPORT int HB_SYM(hb_variant)(void* p) { return ctx_of(p) ? ctx_of(p)->variant : -1; }

// Returns 0, or the HB_PARAMS_BAD_* reason of the refusal (nothing changes then).
HB_EXPORT int HB_SYM(hb_set_params)(void* p, const double* params) {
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

HB_EXPORT void HB_SYM(hb_get_params)(void* p, double* params) {
  if (ctx_of(p) && params) std::memcpy(params, ctx_of(p)->params, sizeof(ctx_of(p)->params));
}

HB_EXPORT void HB_SYM(hb_default_params)(double* params) {
  if (params) std::memcpy(params, hb::kParamsDefault, sizeof(hb::kParamsDefault));
}

HB_EXPORT void HB_SYM(hb_q0)(double* q) {
  if (q) std::memcpy(q, hb::kQ0, sizeof(hb::kQ0));
}

// Forget the held torque and the QP's working sets and last answers.
HB_EXPORT void HB_SYM(hb_reset)(void* p) {
  if (!ctx_of(p)) return;
  Ctx& c = *ctx_of(p);
  std::memset(c.last_tau, 0, sizeof(c.last_tau));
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
HB_EXPORT int HB_SYM(hb_step)(void* p, const double* q, const double* v, const double* ref, double* out) {
  Ctx* c = ctx_of(p);
  if (!c || !out) return HB_STATUS_BAD_INPUT;
  return hb::step(*c, q, v, ref, out);
}

// References equal to the pose at q with zero velocities: hands and CoM frame where they are,
// theta_d = q's joints, no feed-forward, F_bal^d the weight shared equally by the soles.
// Returns 0, or a HB_BAD_* reason for q.
HB_EXPORT int HB_SYM(hb_references_at)(void* p, const double* q, double* ref) {
  if (!ctx_of(p) || !q || !ref) return HB_BAD_NULL_POINTER;
  Ctx& c = *ctx_of(p);
  std::memset(ref, 0, sizeof(double) * HB_REF_SIZE);
  static const double zero_v[hb::NV] = {0};
  double probe[HB_REF_SIZE] = {0};  // a valid reference buffer: only q is checked here
  probe[HB_REF_HAND_QUAT + 3] = probe[HB_REF_HAND_QUAT + 7] = probe[HB_REF_HIP_QUAT + 3] = 1.0;
  const int bad = hb::check_input(q, zero_v, probe, c.q);
  if (bad) return bad;
  hb::eval_terms(c.core, c.q);
  const hb::Terms& t = c.core.t;
  auto quat_of = [](const hb::Mat3& R, double* xyzw) {
    const Eigen::Quaterniond qq(R);
    xyzw[0] = qq.x(), xyzw[1] = qq.y(), xyzw[2] = qq.z(), xyzw[3] = qq.w();
  };
  for (int s = 0; s < 2; ++s) {
    for (int i = 0; i < 3; ++i) ref[HB_REF_HAND_POS + 3 * s + i] = t.p(i, 2 + s);
    quat_of(t.R.middleCols<3>(3 * (2 + s)), ref + HB_REF_HAND_QUAT + 4 * s);
  }
  for (int i = 0; i < 3; ++i) ref[HB_REF_COM_POS + i] = t.com(i);
  quat_of(t.R.middleCols<3>(12), ref + HB_REF_HIP_QUAT);
  for (int j = 0; j < hb::NJ; ++j) ref[HB_REF_THETA_D + j] = c.q[7 + j];
  ref[HB_REF_F_BAL_D + 2] = ref[HB_REF_F_BAL_D + 8] = 0.5 * HB_MASS * HB_CONST_GRAVITY;
  return 0;
}

// The checked controller core alone (the Python QP backends and the analysis): the same input
// checks as the step and the checks of hb_set_params on `params` (reason into *bad if not null:
// HB_BAD_PARAMS for refused parameters), then the HB_CORE_* block. Returns a core code; on a
// refusal the block (if `out` is not null) is zeroed.
HB_EXPORT int HB_SYM(hb_controller_core)(void* p, const double* q, const double* v, const double* ref,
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
  return hb::run_core(c.core, c.q, v, ref, params, variant, out);
}

// Explicit hierarchy quantities for a projected variant: N2, N3, N4 (nv x nv), Z (stacked Z_1..Z_4),
// Jbar (stacked), Lambda. Any output pointer may be null. Returns a core code: bad input for a q the
// step refuses (non-finite, out of range, a zero or non-unit base quaternion).
HB_EXPORT int HB_SYM(hb_hierarchy)(void* p, const double* q, int variant, double* N2, double* N3,
                                   double* N4, double* Z, double* Jbar, double* Lambda) {
  if (!ctx_of(p) || !q) return HB_CODE_NULL_POINTER;
  Ctx& c = *ctx_of(p);
  if (variant < 0 || variant >= HB_N_VARIANTS || !hb::kVariants[variant].projected) return HB_CODE_BAD_INPUT;
  // The step's checks of q: finite, within range, a unit base quaternion (normalised, as there).
  if (!hb::all_finite(q, hb::NQ) || !hb::within(q, 3, HB_CONST_MAX_POSITION) ||
      !hb::within(q + 7, hb::NJ, HB_CONST_MAX_ANGLE))
    return HB_CODE_BAD_INPUT;
  std::memcpy(c.q, q, sizeof(double) * hb::NQ);
  if (hb::check_quat(q + 3, c.q + 3, 1, 1)) return HB_CODE_BAD_INPUT;
  return hb::hierarchy_explicit(c.core, c.q, variant, N2, N3, N4, Z, Jbar, Lambda);
}

}  // extern "C"
