/* The C API under hostile calls: null and foreign contexts, null buffers (the hand-written API
 * and the generated CasADi-API wrappers), unknown variants, parameters with NaN/Inf or outside
 * their ranges or inconsistent (to hb_set_params and to the core), NaN and huge states. Nothing
 * may crash; every call answers with its refusal code, a refused parameter vector changes
 * nothing, the step holds the last torque (always finite) and names the reason. */
#define _GNU_SOURCE /* RTLD_DEFAULT */
#include <dlfcn.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "hb_model.h"

static int failures = 0;

#define EXPECT(cond, what)                        \
  do {                                            \
    if (!(cond)) {                                \
      fprintf(stderr, "FAILED: %s\n", what);      \
      ++failures;                                 \
    }                                             \
  } while (0)

typedef int (*api_fn)(const casadi_real**, casadi_real**, casadi_int*, casadi_real*, int);

/* Rows of the generated structure tables (the initializers' fields, in their order). */
typedef struct {
  int type, dim, f0, n_rows, rc0, frame;
  int par_Q, par_f_min, par_f_max, par_mu, par_cop_x, par_cop_y, ref_F;
  double R_surface[9];
} contact_row;
typedef struct {
  int projected, protect, n_levels;
  int level_of_task[HB_N_TASKS];
  int n_relax;
  int relax_order[HB_N_TASKS];
  int n_aug, n_hro;
} hierarchy_row;
static const contact_row contacts[HB_N_CONTACTS] = HB_CONTACT_TABLE;
static const hierarchy_row hierarchies[HB_N_HIERARCHIES] = HB_HIERARCHY_TABLE;
typedef struct {
  int offset, size;
  double lo, hi;
  int lo_open;
} param_range;
static const param_range ranges[] = HB_PARAM_RANGES;
#define N_FIELDS ((int)(sizeof(ranges) / sizeof(ranges[0])))

/* The field (HB_FIELD_*) holding the params entry at `offset`. */
static int field_at(int offset) {
  for (int f = 0; f < N_FIELDS; ++f)
    if (offset >= ranges[f].offset && offset < ranges[f].offset + ranges[f].size) return f;
  return -1;
}

static int all_finite(const double* x, int n) {
  for (int i = 0; i < n; ++i)
    if (!isfinite(x[i])) return 0;
  return 1;
}

/* The generated CasADi-API wrappers of every projected hierarchy, looked up by their names
 * <model>_projectors_<h>, <model>_lambda_<h>, <model>_hierarchy_<h> (h: the hierarchy's name from
 * HB_VARIANT_NAMES, dashes as underscores): n of them into `out`, a missing one is a failure. */
#define MAX_WRAPPERS (3 * HB_N_HIERARCHIES)
static int wrappers_of_model(api_fn out[MAX_WRAPPERS]) {
  static const char* const names[HB_N_VARIANTS] = HB_VARIANT_NAMES;
  static const char* const kinds[3] = {"projectors", "lambda", "hierarchy"};
  int n = 0;
  for (int h = 0; h < HB_N_HIERARCHIES; ++h) {
    if (!hierarchies[h].projected) continue;
    char c_name[64], sym[160];
    snprintf(c_name, sizeof(c_name), "%s", names[h]);
    for (char* c = c_name; *c; ++c)
      if (*c == '-') *c = '_';
    for (int k = 0; k < 3; ++k) {
      snprintf(sym, sizeof(sym), "%s_%s_%s", HB_MODEL_NAME, kinds[k], c_name);
      void* p = dlsym(RTLD_DEFAULT, sym);
      if (!p) {
        fprintf(stderr, "FAILED: the library exports no %s\n", sym);
        ++failures;
        continue;
      }
      memcpy(&out[n++], &p, sizeof(p)); /* POSIX: a function's address as void* */
    }
  }
  return n;
}

/* hb_set_params and hb_check_params on `p`: both give `why` (and `field` when a field is refused),
 * and a refusal leaves the context's parameters as `kept`. */
static void expect_params(void* ctx, const double* p, int why, int field, const double* kept, const char* what) {
  double got[HB_PARAMS_SIZE];
  int f = -2;
  const int code = HB_SYM(hb_check_params)(p, &f);
  const int set = HB_SYM(hb_set_params)(ctx, p);
  HB_SYM(hb_get_params)(ctx, got);
  if (code != why || set != why || (field >= -1 && f != field) ||
      (why && memcmp(got, kept, sizeof(got)) != 0)) {
    fprintf(stderr, "FAILED: %s (check %d, set %d, field %d; expected %d, field %d)\n", what, code, set, f, why,
            field);
    ++failures;
  }
}

static int torque_is(const double* out, const double* tau) {
  for (int j = 0; j < HB_NJ; ++j)
    if (!isfinite(out[HB_STEP_TAU + j]) || out[HB_STEP_TAU + j] != tau[j]) return 0;
  return 1;
}

int main(void) {
  double q[HB_NQ], v[HB_NV] = {0}, ref[HB_REF_SIZE], out[HB_STEP_SIZE], params[HB_PARAMS_SIZE];
  double core[HB_CORE_SIZE], tau[HB_NJ];
  int bad = -1;
  HB_SYM(hb_q0)(q);

  /* no context */
  EXPECT(HB_SYM(hb_step)(NULL, q, v, ref, out) == HB_STATUS_BAD_INPUT, "hb_step(NULL ctx)");
  EXPECT(HB_SYM(hb_set_variant)(NULL, 0) == 1, "hb_set_variant(NULL)");
  EXPECT(HB_SYM(hb_variant)(NULL) == -1, "hb_variant(NULL)");
  EXPECT(HB_SYM(hb_set_params)(NULL, params) == 1, "hb_set_params(NULL)");
  EXPECT(HB_SYM(hb_references_at)(NULL, q, ref) == HB_BAD_NULL_POINTER, "hb_references_at(NULL)");
  EXPECT(HB_SYM(hb_controller_core)(NULL, q, v, ref, params, 0, core, &bad) == HB_CODE_BAD_INPUT &&
             bad == HB_BAD_NULL_POINTER, "hb_controller_core(NULL)");
  EXPECT(HB_SYM(hb_hierarchy)(NULL, q, 0, NULL, NULL, NULL, NULL) == HB_CODE_NULL_POINTER, "hb_hierarchy(NULL)");
  EXPECT(HB_SYM(hb_check_params)(NULL, &bad) == HB_PARAMS_BAD_NULL_POINTER && bad == -1,
         "hb_check_params(NULL)");
  EXPECT(HB_SYM(hb_check_params)(NULL, NULL) == HB_PARAMS_BAD_NULL_POINTER, "hb_check_params(NULL, NULL)");

  /* the generated CasADi-API wrappers: NULL arg or res arrays and a NULL q are refused; NULL
   * output entries are not computed */
  api_fn wrappers[MAX_WRAPPERS];
  const int n_wrappers = wrappers_of_model(wrappers);
  EXPECT(n_wrappers > 0, "the library exports the CasADi-API wrappers of its projected hierarchies");
  {
    static double N[HB_NV * HB_NV];
    const double* arg[1] = {q};
    const double* arg_null[1] = {NULL};
    double* res[HB_MAX_LEVELS + 3] = {N};      /* the first output only */
    double* res_none[HB_MAX_LEVELS + 3] = {NULL};
    for (int k = 0; k < n_wrappers; ++k) {
      EXPECT(wrappers[k](NULL, res, NULL, NULL, 0) == HB_CODE_NULL_POINTER, "CasADi wrapper: arg NULL");
      EXPECT(wrappers[k](arg, NULL, NULL, NULL, 0) == HB_CODE_NULL_POINTER, "CasADi wrapper: res NULL");
      EXPECT(wrappers[k](NULL, NULL, NULL, NULL, 0) == HB_CODE_NULL_POINTER, "CasADi wrapper: both NULL");
      EXPECT(wrappers[k](arg_null, res, NULL, NULL, 0) == HB_CODE_NULL_POINTER, "CasADi wrapper: q NULL");
      EXPECT(wrappers[k](arg, res_none, NULL, NULL, 0) == HB_CODE_OK, "CasADi wrapper: no output wanted");
      N[0] = NAN;
      EXPECT(wrappers[k](arg, res, NULL, NULL, 0) == HB_CODE_OK && all_finite(N, HB_NV * HB_NV),
             "CasADi wrapper: first output only");
    }
  }

  /* a context of another model or build (another mark in its first 8 bytes) is refused */
  {
    unsigned long long other[64] = {HB_CTX_MAGIC ^ 2ULL};
    void* foreign = other;
    EXPECT(HB_SYM(hb_step)(foreign, q, v, ref, out) == HB_STATUS_BAD_INPUT, "hb_step(foreign ctx)");
    EXPECT(HB_SYM(hb_set_variant)(foreign, 0) == 1 && HB_SYM(hb_variant)(foreign) == -1, "variant(foreign ctx)");
    HB_SYM(hb_default_params)(params);
    EXPECT(HB_SYM(hb_set_params)(foreign, params) == HB_PARAMS_BAD_NULL_POINTER, "hb_set_params(foreign ctx)");
    EXPECT(HB_SYM(hb_controller_core)(foreign, q, v, ref, params, 0, core, &bad) == HB_CODE_BAD_INPUT &&
               bad == HB_BAD_NULL_POINTER, "hb_controller_core(foreign ctx)");
    EXPECT(HB_SYM(hb_hierarchy)(foreign, q, 0, NULL, NULL, NULL, NULL) == HB_CODE_NULL_POINTER,
           "hb_hierarchy(foreign ctx)");
    EXPECT(HB_SYM(hb_references_at)(foreign, q, ref) == HB_BAD_NULL_POINTER, "hb_references_at(foreign ctx)");
    HB_SYM(hb_reset)(foreign);
    HB_SYM(hb_free)(foreign);
    EXPECT(other[0] == (HB_CTX_MAGIC ^ 2ULL), "a foreign context is left alone");
  }
  HB_SYM(hb_reset)(NULL);
  HB_SYM(hb_get_params)(NULL, params);
  HB_SYM(hb_free)(NULL);
  HB_SYM(hb_default_params)(NULL);
  HB_SYM(hb_q0)(NULL);

  void* ctx = HB_SYM(hb_alloc)();
  EXPECT(ctx != NULL, "hb_alloc");
  if (!ctx) return 1;
  EXPECT(HB_SYM(hb_set_variant)(ctx, -1) == 1 && HB_SYM(hb_set_variant)(ctx, HB_N_VARIANTS) == 1,
         "unknown variants refused");
  EXPECT(HB_SYM(hb_references_at)(ctx, q, NULL) == HB_BAD_NULL_POINTER, "hb_references_at(ref NULL)");
  EXPECT(HB_SYM(hb_references_at)(ctx, q, ref) == 0, "hb_references_at");
  HB_SYM(hb_default_params)(params);
  EXPECT(HB_SYM(hb_set_params)(ctx, params) == 0, "the default parameters");
  EXPECT(HB_SYM(hb_set_params)(ctx, NULL) == HB_PARAMS_BAD_NULL_POINTER, "hb_set_params(NULL params)");

  /* every field: NaN, +-Inf, just outside each end of its range (and at an open end) */
  {
    const int n_fields = N_FIELDS;
    double good[HB_PARAMS_SIZE], p[HB_PARAMS_SIZE];
    memcpy(good, params, sizeof(good));
    for (int f = 0; f < n_fields; ++f) {
      const int entries[2] = {ranges[f].offset, ranges[f].offset + ranges[f].size - 1};
      const double lo = ranges[f].lo, hi = ranges[f].hi;
      for (int e = 0; e < 2; ++e) {
        const double bad_values[6] = {NAN, INFINITY, -INFINITY, lo - 1e-9 * fmax(1.0, fabs(lo)),
                                      hi + 1e-9 * fmax(1.0, fabs(hi)), ranges[f].lo_open ? lo : -1e300};
        const int why[6] = {HB_PARAMS_BAD_NONFINITE, HB_PARAMS_BAD_NONFINITE, HB_PARAMS_BAD_NONFINITE,
                            HB_PARAMS_BAD_RANGE, HB_PARAMS_BAD_RANGE, HB_PARAMS_BAD_RANGE};
        for (int k = 0; k < 6; ++k) {
          memcpy(p, good, sizeof(p));
          p[entries[e]] = bad_values[k];
          expect_params(ctx, p, why[k], f, good, "a parameter NaN/Inf or outside its range");
          /* the core refuses it too: bad input, the block zeroed */
          for (int i = 0; i < HB_CORE_SIZE; ++i) core[i] = NAN;
          EXPECT(HB_SYM(hb_controller_core)(ctx, q, v, ref, p, 0, core, &bad) == HB_CODE_BAD_INPUT &&
                     bad == HB_BAD_PARAMS && all_finite(core, HB_CORE_SIZE),
                 "hb_controller_core: refused parameters are bad input");
        }
        /* the closed ends and a value just inside are not range refusals */
        const double inside[3] = {ranges[f].lo_open ? lo + 1e-9 * fmax(1.0, fabs(lo)) : lo, hi,
                                  hi - 1e-9 * fmax(1.0, fabs(hi))};
        for (int k = 0; k < 3; ++k) {
          memcpy(p, good, sizeof(p));
          p[entries[e]] = inside[k];
          int fld;
          const int code = HB_SYM(hb_check_params)(p, &fld);
          EXPECT(code != HB_PARAMS_BAD_RANGE && code != HB_PARAMS_BAD_NONFINITE, "a value in range");
        }
      }
    }
    /* the cross-checks, through the contact and hierarchy tables: every sole's CoP intervals */
    for (int c = 0; c < HB_N_CONTACTS; ++c) {
      const contact_row* ct = &contacts[c];
      if (ct->par_cop_x < 0) continue;
      memcpy(p, good, sizeof(p));
      p[ct->par_cop_x] = good[ct->par_cop_x + 1];
      p[ct->par_cop_x + 1] = good[ct->par_cop_x];
      expect_params(ctx, p, HB_PARAMS_BAD_COP_INTERVAL, field_at(ct->par_cop_x), good, "cop_x min > max");
      memcpy(p, good, sizeof(p));
      p[ct->par_cop_y + 1] = p[ct->par_cop_y];
      expect_params(ctx, p, HB_PARAMS_BAD_COP_INTERVAL, field_at(ct->par_cop_y), good, "cop_y min == max");
    }
    /* f_min below f_max, per contact */
    for (int c = 0; c < HB_N_CONTACTS; ++c) {
      memcpy(p, good, sizeof(p));
      p[contacts[c].par_f_min] = p[contacts[c].par_f_max];
      expect_params(ctx, p, HB_PARAMS_BAD_F_BOUNDS, field_at(contacts[c].par_f_min), good, "f_min == f_max");
    }
    /* the f_min add up to at most m g: all of it on the first contact (its f_max above it) */
    {
      const double mg = HB_MASS * HB_CONST_GRAVITY;
      memcpy(p, good, sizeof(p));
      for (int c = 0; c < HB_N_CONTACTS; ++c) p[contacts[c].par_f_min] = 0.0;
      p[contacts[0].par_f_max] = fmax(p[contacts[0].par_f_max], 2.0 * mg);
      p[contacts[0].par_f_min] = mg;
      expect_params(ctx, p, 0, -1, good, "f_min = m g in sum");
      double kept[HB_PARAMS_SIZE];
      memcpy(kept, p, sizeof(kept));  /* the context's parameters now */
      p[contacts[0].par_f_min] = mg * (1.0 + 1e-9);
      expect_params(ctx, p, HB_PARAMS_BAD_F_MIN_WEIGHT, field_at(contacts[0].par_f_min), kept, "f_min above m g in sum");
      EXPECT(HB_SYM(hb_set_params)(ctx, good) == 0, "the default parameters again");
    }
    /* per hierarchy: the weights strictly increasing along relax_order, each above every Q */
    double q_max = 0.0;
    for (int c = 0; c < HB_N_CONTACTS; ++c)
      for (int i = 0; i < contacts[c].dim; ++i) q_max = fmax(q_max, good[contacts[c].par_Q + i]);
    for (int h = 0; h < HB_N_HIERARCHIES; ++h) {
      const hierarchy_row* hr = &hierarchies[h];
      double* w = p + HB_PARAMS_RELAX_W + h * HB_N_TASKS;
      if (hr->n_relax >= 2) {
        memcpy(p, good, sizeof(p));
        w[hr->relax_order[1]] = w[hr->relax_order[0]];
        expect_params(ctx, p, HB_PARAMS_BAD_RELAX_WEIGHTS, HB_FIELD_RELAX_W, good, "two equal relax weights");
        memcpy(p, good, sizeof(p));
        w[hr->relax_order[0]] = w[hr->relax_order[1]] * 2.0;
        expect_params(ctx, p, HB_PARAMS_BAD_RELAX_WEIGHTS, HB_FIELD_RELAX_W, good, "relax weights decreasing");
      }
      memcpy(p, good, sizeof(p));
      w[hr->relax_order[0]] = 0.5 * q_max; /* below the largest Q entry */
      expect_params(ctx, p, HB_PARAMS_BAD_RELAX_WEIGHTS, HB_FIELD_RELAX_W, good, "a relax weight below Q");
    }
    for (int i = 0; i < HB_CORE_SIZE; ++i) core[i] = NAN;
    EXPECT(HB_SYM(hb_controller_core)(ctx, q, v, ref, p, 0, core, &bad) == HB_CODE_BAD_INPUT && bad == HB_BAD_PARAMS &&
               all_finite(core, HB_CORE_SIZE), "hb_controller_core: inconsistent parameters are bad input");
    EXPECT(HB_SYM(hb_set_params)(ctx, good) == 0, "the default parameters again");
    EXPECT(HB_SYM(hb_controller_core)(ctx, q, v, ref, good, 0, core, &bad) == HB_CODE_OK && bad == 0 &&
               all_finite(core, HB_CORE_SIZE), "hb_controller_core with good parameters");
  }

  EXPECT(HB_SYM(hb_step)(ctx, q, v, ref, out) == HB_STATUS_OK, "a good step");
  memcpy(tau, out + HB_STEP_TAU, sizeof(tau));
  const double* nulls[3][3] = {{NULL, v, ref}, {q, NULL, ref}, {q, v, NULL}};
  for (int k = 0; k < 3; ++k) {
    EXPECT(HB_SYM(hb_step)(ctx, nulls[k][0], nulls[k][1], nulls[k][2], out) == HB_STATUS_BAD_INPUT &&
               (int)out[HB_STEP_BAD_INPUT] == HB_BAD_NULL_POINTER && torque_is(out, tau),
           "null q, v or ref: refused, last torque held");
  }
  EXPECT(HB_SYM(hb_step)(ctx, q, v, ref, NULL) == HB_STATUS_BAD_INPUT, "hb_step(out NULL)");
  double qh[HB_NQ];
  memcpy(qh, q, sizeof(qh));
  qh[0] = NAN;
  EXPECT(HB_SYM(hb_step)(ctx, qh, v, ref, out) == HB_STATUS_BAD_INPUT && torque_is(out, tau), "NaN q");
  qh[0] = 1e300;
  EXPECT(HB_SYM(hb_step)(ctx, qh, v, ref, out) == HB_STATUS_BAD_INPUT && torque_is(out, tau), "huge q");
  EXPECT(HB_SYM(hb_controller_core)(ctx, q, v, ref, NULL, 0, core, &bad) == HB_CODE_BAD_INPUT,
         "hb_controller_core(params NULL)");
  EXPECT(HB_SYM(hb_controller_core)(ctx, q, v, ref, params, 99, core, NULL) == HB_CODE_BAD_INPUT,
         "hb_controller_core(unknown variant)");
  EXPECT(HB_SYM(hb_hierarchy)(ctx, NULL, 0, NULL, NULL, NULL, NULL) == HB_CODE_NULL_POINTER, "hb_hierarchy(q NULL)");
  /* the analysis entry points refuse the q the step refuses; a unit quaternion within the
   * tolerance gives the answer of the normalised one */
  {
    static double N_ref[HB_NV * HB_NV], N_q[HB_NV * HB_NV];
    double* N_ref_l[HB_MAX_LEVELS] = {N_ref};  /* N_2 only */
    double* N_q_l[HB_MAX_LEVELS] = {N_q};
    EXPECT(HB_SYM(hb_hierarchy)(ctx, q, 0, N_ref_l, NULL, NULL, NULL) == HB_CODE_OK, "hb_hierarchy(q)");
    memcpy(qh, q, sizeof(qh));
    for (int i = 3; i < 7; ++i) qh[i] *= 2.0;
    EXPECT(HB_SYM(hb_hierarchy)(ctx, qh, 0, N_q_l, NULL, NULL, NULL) == HB_CODE_BAD_INPUT,
           "hb_hierarchy(quaternion x2)");
    for (int i = 3; i < 7; ++i) qh[i] = 0.0;
    EXPECT(HB_SYM(hb_hierarchy)(ctx, qh, 0, N_q_l, NULL, NULL, NULL) == HB_CODE_BAD_INPUT,
           "hb_hierarchy(zero quaternion)");
    memcpy(qh, q, sizeof(qh));
    qh[7] = 1e300;
    EXPECT(HB_SYM(hb_hierarchy)(ctx, qh, 0, N_q_l, NULL, NULL, NULL) == HB_CODE_BAD_INPUT,
           "hb_hierarchy(joint angle 1e300)");
    memcpy(qh, q, sizeof(qh));
    for (int i = 3; i < 7; ++i) qh[i] *= 1.0 + 1e-9;
    double worst = 0.0;
    EXPECT(HB_SYM(hb_hierarchy)(ctx, qh, 0, N_q_l, NULL, NULL, NULL) == HB_CODE_OK, "hb_hierarchy(q, norm 1+1e-9)");
    for (int i = 0; i < HB_NV * HB_NV; ++i) worst = fmax(worst, fabs(N_q[i] - N_ref[i]));
    EXPECT(worst <= 1e-12, "hb_hierarchy: a nearly unit quaternion is normalised");
    const double* arg[1] = {qh};
    double* res[HB_MAX_LEVELS + 3] = {N_q};
    for (int i = 3; i < 7; ++i) qh[i] = 0.0;
    EXPECT(n_wrappers > 0 && wrappers[0](arg, res, NULL, NULL, 0) == HB_CODE_BAD_INPUT, "CasADi wrapper: zero quaternion");
  }

  /* the name of every code of every enum: the contract's names, "unknown" for any other value */
  {
    static const char* const variant_names[HB_N_VARIANTS] = HB_VARIANT_NAMES;
    typedef const char* (*name_fn)(int);
    const struct {
      name_fn fn;
      int n, code;
      const char* name;
    } named[] = {
        {HB_SYM(hb_status_name), HB_N_STATUSES, HB_STATUS_QP_FALLBACK, "qp_fallback"},
        {HB_SYM(hb_variant_name), HB_N_VARIANTS, 0, variant_names[0]},
        {HB_SYM(hb_bad_input_name), HB_BAD_PARAMS + 1, HB_BAD_REF_QUAT_NORM, "ref_quat_norm"},
        {HB_SYM(hb_core_code_name), HB_CODE_NO_MEMORY + 1, HB_CODE_SINGULAR, "singular"},
        {HB_SYM(hb_qp_status_name), HB_QP_NOT_RUN + 1, HB_QP_INFEASIBLE, "infeasible"},
        {HB_SYM(hb_params_refusal_name), HB_PARAMS_BAD_RELAX_WEIGHTS + 1, HB_PARAMS_BAD_F_BOUNDS, "f_bounds"},
        {HB_SYM(hb_param_field_name), HB_FIELD_WATCHDOG_STEPS + 1, HB_FIELD_TAU_MAX, "tau_max"},
    };
    for (size_t e = 0; e < sizeof(named) / sizeof(named[0]); ++e) {
      EXPECT(strcmp(named[e].fn(named[e].code), named[e].name) == 0, named[e].name);
      EXPECT(strcmp(named[e].fn(-1), "unknown") == 0 && strcmp(named[e].fn(named[e].n), "unknown") == 0 &&
                 strcmp(named[e].fn(1 << 30), "unknown") == 0,
             "name of a code out of range");
      for (int i = 0; i < named[e].n; ++i) {
        EXPECT(strcmp(named[e].fn(i), "unknown") != 0, "every code has a name");
        for (int j = 0; j < i; ++j) EXPECT(strcmp(named[e].fn(i), named[e].fn(j)) != 0, "names are distinct");
      }
    }
    EXPECT(strcmp(HB_SYM(hb_version)(), HB_VERSION) == 0 && HB_SYM(hb_version_number)() == HB_VERSION_NUMBER &&
               HB_VERSION_NUMBER == HB_VERSION_MAJOR * 10000 + HB_VERSION_MINOR * 100 + HB_VERSION_PATCH,
           "version of the library is its header's");
  }

  HB_SYM(hb_free)(ctx);
  printf("hostile C API calls: %d failures\n", failures);
  return failures ? 1 : 0;
}
