/* The smallest C user of the generated library: includes only the generated headers, links only
 * the library. It balances the robot at its nominal stance with zero velocity for one second of
 * steps (no plant: the state does not move), checks that every step is certified and the torque
 * finite, and prints the torques of the first joints
 * and the contact forces (the contacts from the generated HB_CONTACT_TABLE).
 *
 *   cc hb_example.c -I generated/talos -L build/talos -lhierbal_talos -lm
 *
 * hb_model.h names the model's symbols without their prefix (HB_SYM(hb_step) is talos_hb_step,
 * HB_STEP_TAU is TALOS_HB_STEP_TAU, ...), so this file builds for any model; a program for one
 * robot includes <model>_hierbal.h and uses the prefixed names directly. */
#include <math.h>
#include <stdio.h>

#include "hb_model.h"

/* One row of HB_CONTACT_TABLE (the generated initializer's fields, in its order). */
typedef struct {
  int type, dim, f0, n_rows, rc0, frame;
  int par_Q, par_f_min, par_f_max, par_mu, par_cop_x, par_cop_y, ref_F;
  double R_surface[9];
} contact_row;

int main(void) {
  static const contact_row contacts[HB_N_CONTACTS] = HB_CONTACT_TABLE;
  static const char* const contact_names[HB_N_CONTACTS] = HB_CONTACT_NAMES;
  double q[HB_NQ], v[HB_NV] = {0}, ref[HB_REF_SIZE], out[HB_STEP_SIZE];
  void* ctx = HB_SYM(hb_alloc)();
  if (!ctx) {
    fprintf(stderr, "hb_alloc failed\n");
    return 1;
  }
  HB_SYM(hb_q0)(q);
  if (HB_SYM(hb_set_variant)(ctx, 0) || HB_SYM(hb_references_at)(ctx, q, ref)) {  /* the first hierarchy */
    fprintf(stderr, "setup failed\n");
    return 1;
  }
  int bad = 0;
  for (int k = 0; k < 1000; ++k) {
    const int status = HB_SYM(hb_step)(ctx, q, v, ref, out);
    for (int j = 0; j < HB_NJ; ++j) bad += !isfinite(out[HB_STEP_TAU + j]);
    if (status != HB_STATUS_OK) {
      fprintf(stderr, "step %d: status %s\n", k, HB_SYM(hb_status_name)(status));
      bad += 1;
    }
  }
  printf("model %s (%s), hash %.12s..., 1000 steps, last step %.1f us\n", HB_MODEL_NAME, HB_SYM(hb_variant_name)(0),
         HB_SYM(hb_hash)(), out[HB_STEP_T_US + 4] /* t_us: terms, tasks, hierarchy, qp, total */);
  /* the normal forces (world z) of the contacts: F_bal stacks each contact's force first */
  double fz = 0.0;
  printf("contact forces f_z:");
  for (int i = 0; i < HB_N_CONTACTS; ++i) {
    const double f = out[HB_STEP_F_BAL + contacts[i].f0 + 2];
    printf(" %s %.2f N", contact_names[i], f);
    fz += f;
  }
  printf(" (sum %.2f N, weight %.2f N)\n", fz, HB_MASS * HB_CONST_GRAVITY);
  printf("first torques:");
  for (int j = 0; j < 6; ++j) printf(" %.3f", out[HB_STEP_TAU + j]);
  printf(" Nm\n");
  HB_SYM(hb_free)(ctx);
  return bad ? 1 : 0;
}
