/* The watchdog of the step: with params[watchdog_steps] = N > 0, the first N steps in a row that
 * hold the last torque (here bad_input) hold it; from step N + 1 the status is watchdog and the
 * torque is pure joint damping -D_pose theta_dot clipped to tau_max (zero torque where v is
 * refused), computed here independently; a step that is not held, hb_reset and N = 0 (the
 * default: never) each end it. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "hb_model.h"

static int failures = 0;
#define EXPECT(cond, what)                                 \
  do {                                                     \
    if (!(cond)) {                                         \
      fprintf(stderr, "FAILED: %s\n", what);               \
      ++failures;                                          \
    }                                                      \
  } while (0)

static double q[HB_NQ], q_nan[HB_NQ], v[HB_NV], v_nan[HB_NV], ref[HB_REF_SIZE], out[HB_STEP_SIZE];
static double params[HB_PARAMS_SIZE];

/* One row of HB_TASK_TABLE (the generated initializer's fields, in its order). */
typedef struct {
  int type, n_frames, frame0, n_rows, row0;
  int ref[4];
  int par[4];
  int par_e_max;
} task_row;
static const task_row tasks[HB_N_TASKS] = HB_TASK_TABLE;
static int d_pose = -1; /* params offset of the posture's D (its gains: K, D) */

/* -D_pose theta_dot within tau_max, or zero when v is refused */
static int is_damping(const double* tau, const double* vel, int v_ok) {
  for (int j = 0; j < HB_NJ; ++j) {
    const double tmax = params[HB_PARAMS_TAU_MAX + j];
    double t = v_ok ? -params[d_pose + j] * vel[6 + j] : 0.0;
    t = t > tmax ? tmax : (t < -tmax ? -tmax : t);
    if (tau[j] != t) return 0;
  }
  return 1;
}

static int equal(const double* a, const double* b) { return memcmp(a, b, sizeof(double) * HB_NJ) == 0; }

/* A step that does not hold the last torque (what ends the watchdog's count): any status but
 * bad_input, qp_fallback and watchdog (ok, or relaxed where a model's contacts limit its tasks). */
static int not_held(int status) {
  return status != HB_STATUS_BAD_INPUT && status != HB_STATUS_QP_FALLBACK && status != HB_STATUS_WATCHDOG;
}

int main(void) {
  for (int i = 0; i < HB_N_TASKS; ++i)
    if (tasks[i].type == HB_TASK_POSTURE) d_pose = tasks[i].par[1];
  if (d_pose < 0) {
    fprintf(stderr, "the model has no posture task\n");
    return 1;
  }
  void* ctx = HB_SYM(hb_alloc)();
  if (!ctx) return 1;
  HB_SYM(hb_q0)(q);
  memcpy(q_nan, q, sizeof(q));
  q_nan[7] = NAN;
  for (int i = 0; i < HB_NV; ++i) v[i] = 0.02 * sin(1.0 + i), v_nan[i] = v[i];
  v_nan[HB_NV - 1] = NAN;
  HB_SYM(hb_references_at)(ctx, q, ref);
  HB_SYM(hb_get_params)(ctx, params);
  EXPECT(params[HB_PARAMS_WATCHDOG_STEPS] == 0.0, "the watchdog is off by default");

  /* off: a fresh context holds zero torque for ever */
  int all_held = 1;
  for (int k = 0; k < 200; ++k) {
    all_held &= HB_SYM(hb_step)(ctx, q_nan, v, ref, out) == HB_STATUS_BAD_INPUT;
    for (int j = 0; j < HB_NJ; ++j) all_held &= out[HB_STEP_TAU + j] == 0.0;
  }
  EXPECT(all_held, "watchdog off: 200 refused steps hold zero torque");

  /* on, N = 5 */
  params[HB_PARAMS_WATCHDOG_STEPS] = 5;
  EXPECT(HB_SYM(hb_set_params)(ctx, params) == HB_PARAMS_BAD_NONE, "watchdog_steps = 5 accepted");
  double good[HB_NJ];
  for (int round = 0; round < 2; ++round) {
    EXPECT(not_held(HB_SYM(hb_step)(ctx, q, v, ref, out)), "a good step");
    memcpy(good, out + HB_STEP_TAU, sizeof(good));
    for (int k = 1; k <= 5; ++k) {
      EXPECT(HB_SYM(hb_step)(ctx, q_nan, v, ref, out) == HB_STATUS_BAD_INPUT, "held steps 1..N");
      EXPECT(equal(out + HB_STEP_TAU, good), "held steps 1..N hold the last torque");
    }
    for (int k = 6; k <= 20; ++k) {
      EXPECT(HB_SYM(hb_step)(ctx, q_nan, v, ref, out) == HB_STATUS_WATCHDOG, "step N+1 on: watchdog");
      EXPECT(out[HB_STEP_STATUS] == HB_STATUS_WATCHDOG && out[HB_STEP_BAD_INPUT] == HB_BAD_Q_NONFINITE,
             "watchdog: status in out, the refusal's reason kept");
      EXPECT(is_damping(out + HB_STEP_TAU, v, 1), "watchdog: -D_pose theta_dot within tau_max");
    }
    EXPECT(HB_SYM(hb_step)(ctx, q, v_nan, ref, out) == HB_STATUS_WATCHDOG, "watchdog with v refused");
    EXPECT(is_damping(out + HB_STEP_TAU, v_nan, 0), "watchdog with v refused: zero torque");
    EXPECT(HB_SYM(hb_step)(ctx, NULL, NULL, ref, out) == HB_STATUS_WATCHDOG, "watchdog with NULL q, v");
    EXPECT(is_damping(out + HB_STEP_TAU, v_nan, 0), "watchdog with NULL v: zero torque");
  }
  /* a good step ends it; the count starts again (round 2 above passed through the same) */
  EXPECT(not_held(HB_SYM(hb_step)(ctx, q, v, ref, out)), "a good step ends the watchdog");
  memcpy(good, out + HB_STEP_TAU, sizeof(good));
  for (int k = 0; k < 3; ++k) HB_SYM(hb_step)(ctx, q_nan, v, ref, out);
  HB_SYM(hb_reset)(ctx);
  for (int k = 1; k <= 5; ++k)
    EXPECT(HB_SYM(hb_step)(ctx, q_nan, v, ref, out) == HB_STATUS_BAD_INPUT, "hb_reset restarts the count");
  EXPECT(HB_SYM(hb_step)(ctx, q_nan, v, ref, out) == HB_STATUS_WATCHDOG, "after the reset, step N+1: watchdog");

  /* the damping saturates at tau_max */
  params[HB_PARAMS_WATCHDOG_STEPS] = 1;
  for (int j = 0; j < HB_NJ; ++j) params[d_pose + j] = 1e6;
  EXPECT(HB_SYM(hb_set_params)(ctx, params) == HB_PARAMS_BAD_NONE, "D_pose 1e6 accepted");
  double v_fast[HB_NV];
  for (int i = 0; i < HB_NV; ++i) v_fast[i] = (i % 2 ? 50.0 : -50.0);
  HB_SYM(hb_step)(ctx, q_nan, v_fast, ref, out);
  EXPECT(HB_SYM(hb_step)(ctx, q_nan, v_fast, ref, out) == HB_STATUS_WATCHDOG, "N = 1: the second held step");
  EXPECT(is_damping(out + HB_STEP_TAU, v_fast, 1), "watchdog: damping clipped to tau_max");
  int at_limit = 1;
  for (int j = 0; j < HB_NJ; ++j) at_limit &= fabs(out[HB_STEP_TAU + j]) == params[HB_PARAMS_TAU_MAX + j];
  EXPECT(at_limit, "watchdog: every joint at its limit");

  /* off again: held for ever */
  params[HB_PARAMS_WATCHDOG_STEPS] = 0;
  HB_SYM(hb_set_params)(ctx, params);
  int held = 1;
  for (int k = 0; k < 50; ++k) held &= HB_SYM(hb_step)(ctx, q_nan, v, ref, out) == HB_STATUS_BAD_INPUT;
  EXPECT(held, "watchdog_steps = 0: off");
  /* its range */
  int field = -2;
  params[HB_PARAMS_WATCHDOG_STEPS] = -1;
  EXPECT(HB_SYM(hb_check_params)(params, &field) == HB_PARAMS_BAD_RANGE && field == HB_FIELD_WATCHDOG_STEPS,
         "watchdog_steps -1 refused, field named");
  EXPECT(strcmp(HB_SYM(hb_param_field_name)(HB_FIELD_WATCHDOG_STEPS), "watchdog_steps") == 0 &&
             strcmp(HB_SYM(hb_status_name)(HB_STATUS_WATCHDOG), "watchdog") == 0,
         "names of the watchdog's field and status");
  HB_SYM(hb_free)(ctx);
  printf("watchdog: %d failures\n", failures);
  return failures ? 1 : 0;
}
