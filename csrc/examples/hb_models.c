/* One or two models' controllers in one program, each through its own prefixed C API. Built with
 * -DHB_A=<model> -DHB_A_UP=<MODEL> (and -DHB_B=... -DHB_B_UP=... for a second model) and linked
 * with their libraries, static or shared. For each model it runs 300 steps of a moving state and
 * moving references and prints one line: the model, its hash and version (each checked against its
 * own header), the count of each status and an FNV-1a digest of every torque, F_bal and s bit for
 * bit. The two-model test (two_models_test.cmake) compares the lines of a two-model program with
 * those of each model's program alone: the same bits, so neither model runs the other's core. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#define HB_CAT_(a, b) a##b
#define HB_CAT(a, b) HB_CAT_(a, b)
#define HB_STR_(a) #a
#define HB_STR(a) HB_STR_(a)

static uint64_t fnv1a(uint64_t h, const double* x, int n) {
  const unsigned char* b = (const unsigned char*)x;
  for (size_t i = 0; i < sizeof(double) * (size_t)n; ++i) h = (h ^ b[i]) * 1099511628211ULL;
  return h;
}

/* One row of a model's <M>_HB_TASK_TABLE (the generated initializer's fields, in its order). */
typedef struct {
  int type, n_frames, frame0, n_rows, row0;
  int ref[4];
  int par[4];
  int par_e_max;
} task_row;

/* run_<m>(): the 300 steps of model m (prefix m, macro prefix M) and its line; 0 if all went well. */
#define HB_DEFINE_RUN(m, M) HB_DEFINE_RUN_(m, M)
#define HB_DEFINE_RUN_(m, M)                                                                            \
  static int run_##m(void) {                                                                            \
    double q0[M##_HB_NQ], q[M##_HB_NQ], v[M##_HB_NV], ref0[M##_HB_REF_SIZE], ref[M##_HB_REF_SIZE];      \
    static double out[M##_HB_STEP_SIZE];                                                                \
    int counts[M##_HB_N_STATUSES] = {0}, bad = 0;                                                       \
    uint64_t h = 1469598103934665603ULL;                                                                \
    static const task_row tasks[M##_HB_N_TASKS] = M##_HB_TASK_TABLE;                                    \
    m##_hb_ctx* ctx = m##_hb_alloc();                                                                   \
    if (!ctx) return 1;                                                                                 \
    m##_hb_q0(q0);                                                                                      \
    if (m##_hb_references_at(ctx, q0, ref0)) return 1;                                                  \
    for (int k = 0; k < 300; ++k) {                                                                     \
      memcpy(q, q0, sizeof(q));                                                                         \
      memcpy(ref, ref0, sizeof(ref));                                                                   \
      for (int j = 0; j < M##_HB_NJ; ++j) q[7 + j] += 0.01 * sin(0.05 * k + j);                         \
      for (int i = 0; i < M##_HB_NV; ++i) v[i] = 0.05 * cos(0.03 * k + i);                              \
      for (int i = 0; i < M##_HB_N_TASKS; ++i) /* the first frame's height of every task with one */    \
        if (tasks[i].type != M##_HB_TASK_POSTURE && tasks[i].type != M##_HB_TASK_ORIENTATION3D)          \
          ref[tasks[i].ref[0] + 2] += 0.03 * sin(0.02 * (i + 1) * k);                                   \
      const int st = m##_hb_step(ctx, q, v, ref, out);                                                  \
      if (st < 0 || st >= M##_HB_N_STATUSES) return 1;                                                  \
      counts[st] += 1;                                                                                  \
      for (int j = 0; j < M##_HB_NJ; ++j) bad += !isfinite(out[M##_HB_STEP_TAU + j]);                   \
      h = fnv1a(h, out + M##_HB_STEP_TAU, M##_HB_NJ);                                                   \
      h = fnv1a(h, out + M##_HB_STEP_F_BAL, M##_HB_N_FORCE);                                            \
      h = fnv1a(h, out + M##_HB_STEP_S, M##_HB_N_TASKS);                                                \
    }                                                                                                   \
    bad += strcmp(m##_hb_hash(), M##_HB_HASH) != 0;                                                     \
    bad += strcmp(m##_hb_version(), M##_HB_VERSION) != 0;                                               \
    bad += m##_hb_nv() != M##_HB_NV;                                                                    \
    printf("%s hash %.12s version %s statuses", #m, m##_hb_hash(), m##_hb_version());                  \
    for (int s = 0; s < M##_HB_N_STATUSES; ++s) printf(" %s=%d", m##_hb_status_name(s), counts[s]);    \
    printf(" digest %016llx\n", (unsigned long long)h);                                                 \
    m##_hb_free(ctx);                                                                                   \
    return bad != 0;                                                                                    \
  }

#include HB_STR(HB_CAT(HB_A, _hierbal.h))
HB_DEFINE_RUN(HB_A, HB_A_UP)
#ifdef HB_B
#include HB_STR(HB_CAT(HB_B, _hierbal.h))
HB_DEFINE_RUN(HB_B, HB_B_UP)
#endif

int main(void) {
  int bad = HB_CAT(run_, HB_A)();
#ifdef HB_B
  bad += HB_CAT(run_, HB_B)();
#endif
  return bad ? 1 : 0;
}
