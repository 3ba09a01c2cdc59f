/* An application with functions of its own named like DAQP's (get_time, add_constraint), with
 * signatures of its own, linked with the static library: it must link (the archive's DAQP is
 * local to it) and both the application's functions and the controller must work. */
#include <math.h>
#include <stdio.h>

#include "hb_model.h"

double get_time(void) { return 42.0; }
int add_constraint(int a, int b) { return a + b; }

int main(void) {
  double q[HB_NQ], v[HB_NV] = {0}, ref[HB_REF_SIZE], out[HB_STEP_SIZE];
  void* ctx = HB_SYM(hb_alloc)();
  if (!ctx) return 1;
  HB_SYM(hb_q0)(q);
  HB_SYM(hb_references_at)(ctx, q, ref);
  int bad = 0;
  for (int k = 0; k < 10; ++k) bad += HB_SYM(hb_step)(ctx, q, v, ref, out) != HB_STATUS_OK;
  for (int j = 0; j < HB_NJ; ++j) bad += !isfinite(out[HB_STEP_TAU + j]);
  bad += get_time() != 42.0 || add_constraint(2, 3) != 5;
  HB_SYM(hb_free)(ctx);
  printf("own get_time %.1f, add_constraint %d; controller %s\n", get_time(), add_constraint(2, 3),
         bad ? "FAILED" : "ok");
  return bad ? 1 : 0;
}
