/* C test: replay states recorded by the Python reference controller (tests/c/fixtures.py
 * replay) through <m>_hb_step and compare tau, F_bal (HB_N_FORCE), s (HB_N_TASKS) and the status
 * with the Python answers.
 * One fresh context per segment (variant and parameters from the fixture). Differences are
 * relative: tau to tau_max of each joint, F_bal to the weight m g, s absolute; each segment
 * carries two tolerances: for steps without and with a soft constraint or the recovery active
 * (relaxed, saturated, recovered; see tests/c/fixtures.py).
 *
 *   hb_replay FIXTURE.bin          exit 0 when every step matches */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "hb_model.h"

static int read_exact(FILE* f, void* p, size_t n, size_t size) { return fread(p, size, n, f) == n; }

int main(int argc, char** argv) {
  if (argc != 2) {
    fprintf(stderr, "usage: hb_replay FIXTURE.bin\n");
    return 2;
  }
  FILE* f = fopen(argv[1], "rb");
  if (!f) {
    fprintf(stderr, "cannot open %s\n", argv[1]);
    return 2;
  }
  int64_t hdr[6];
  if (!read_exact(f, hdr, 6, 8) || hdr[0] != 0x48425250 || hdr[1] != HB_NQ || hdr[2] != HB_NV ||
      hdr[3] != HB_REF_SIZE || hdr[4] != HB_PARAMS_SIZE) {
    fprintf(stderr, "%s is not a replay fixture of this model (regenerate it)\n", argv[1]);
    return 2;
  }
  const double mg = HB_MASS * HB_CONST_GRAVITY;
  double q[HB_NQ], v[HB_NV], ref[HB_REF_SIZE], params[HB_PARAMS_SIZE], out[HB_STEP_SIZE];
  double tau[HB_NJ], F[HB_N_FORCE], s[HB_N_TASKS], st;
  long total = 0, failed = 0;
  for (int64_t seg = 0; seg < hdr[5]; ++seg) {
    char name[64];
    int64_t sh[2];
    double tols[2];
    if (!read_exact(f, name, 64, 1) || !read_exact(f, sh, 2, 8) || !read_exact(f, tols, 2, 8) ||
        !read_exact(f, params, HB_PARAMS_SIZE, 8)) {
      fprintf(stderr, "truncated fixture\n");
      return 2;
    }
    void* ctx = HB_SYM(hb_alloc)();
    if (!ctx || HB_SYM(hb_set_variant)(ctx, (int)sh[0]) || HB_SYM(hb_set_params)(ctx, params)) {
      fprintf(stderr, "%s: context setup refused\n", name);
      return 2;
    }
    double worst_tau = 0, worst_F = 0, worst_s = 0;
    long mism = 0;
    for (int64_t k = 0; k < sh[1]; ++k) {
      if (!read_exact(f, q, HB_NQ, 8) || !read_exact(f, v, HB_NV, 8) || !read_exact(f, ref, HB_REF_SIZE, 8) ||
          !read_exact(f, tau, HB_NJ, 8) || !read_exact(f, F, HB_N_FORCE, 8) || !read_exact(f, s, HB_N_TASKS, 8) ||
          !read_exact(f, &st, 1, 8)) {
        fprintf(stderr, "truncated fixture\n");
        return 2;
      }
      const int status = HB_SYM(hb_step)(ctx, q, v, ref, out);
      double dt = 0, dF = 0, ds = 0;
      for (int j = 0; j < HB_NJ; ++j)
        dt = fmax(dt, fabs(out[HB_STEP_TAU + j] - tau[j]) / params[HB_PARAMS_TAU_MAX + j]);
      for (int j = 0; j < HB_N_FORCE; ++j) dF = fmax(dF, fabs(out[HB_STEP_F_BAL + j] - F[j]) / mg);
      for (int j = 0; j < HB_N_TASKS; ++j) ds = fmax(ds, fabs(out[HB_STEP_S + j] - s[j]));
      worst_tau = fmax(worst_tau, dt);
      worst_F = fmax(worst_F, dF);
      worst_s = fmax(worst_s, ds);
      const int active = (int)st == HB_STATUS_RELAXED || (int)st == HB_STATUS_SATURATED || (int)st == HB_STATUS_RECOVERED;
      const double tol = tols[active];
      const int bad = status != (int)st || !(dt <= tol) || !(dF <= tol) || !(ds <= tol);
      if (bad && mism < 3)
        fprintf(stderr, "  %s step %ld: status %s (python %s), dtau %.2e, dF %.2e, ds %.2e\n", name, (long)k,
                HB_SYM(hb_status_name)(status), HB_SYM(hb_status_name)((int)st), dt, dF, ds);
      mism += bad;
    }
    printf("%-56s %5ld steps  tol %.0e/%.0e  max dtau/tau_max %.1e  dF/mg %.1e  ds %.1e  %s\n", name, (long)sh[1],
           tols[0], tols[1],
           worst_tau, worst_F, worst_s, mism ? "MISMATCH" : "ok");
    total += sh[1];
    failed += mism;
    HB_SYM(hb_free)(ctx);
  }
  fclose(f);
  printf("%ld steps, %ld mismatches\n", total, failed);
  return failed ? 1 : 0;
}
