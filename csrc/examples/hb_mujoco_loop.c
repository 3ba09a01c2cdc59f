/* The closed loop in C: the embedded step (<m>_hb_step) at 1 kHz on MuJoCo's C API, no Python.
 *
 *   hb_mujoco_loop MODEL.mjb SCENARIO.bin [TOL]
 *
 * MODEL.mjb is the Python plant's compiled MuJoCo model (hierbal_cli.sim.c_loop.write_scenario:
 * elliptic cones, Newton to 1e-10, Euler, island discovery off — the options travel in the MJB).
 * SCENARIO.bin holds the state mapping, the initial state, the references at the stance, the
 * controller's parameters and variant, the experiment (com-step: a vertical CoM step; hand-load:
 * a weight at each hand), and the metrics of the same run in Python. Each step repeats the Python
 * plant's calls: the state is mapped to Pinocchio's coordinates (quaternion wxyz -> xyzw, base
 * linear velocity world -> base frame, hinges by name), the controller runs, ctrl = tau, then
 * mj_step — or, with loads, mj_step1, the loads into xfrc_applied at the current kinematics,
 * mj_step2. Prints one JSON object (metrics, the Python run's, their relative differences, the
 * real-time factor, the controller and plant time per step); exit 1 if a metric differs from the
 * Python run's by more than TOL (default 0.01, relative). */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <mujoco/mujoco.h>

#include "hb_model.h"

#define MAX_EXT 8

static double now_s(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static int rd(FILE* f, void* p, size_t size, size_t n) { return fread(p, size, n, f) == n; }

typedef struct {
  int64_t variant, experiment, steps, substeps, n_ext;
  double dt, t_start, amplitude, gravity;
  int64_t idx_q[HB_NJ], idx_v[HB_NJ], ext_body[MAX_EXT];
  double ext_point[MAX_EXT][3];
  double qpos0[HB_NQ], qvel0[HB_NV], ref0[HB_REF_SIZE], params[HB_PARAMS_SIZE];
  double expected[4];  /* hand_pos_err_max, com_pos_err_max, com_pos_err_steady, python wall/sim */
} Scenario;

static int read_scenario(const char* path, Scenario* s) {
  FILE* f = fopen(path, "rb");
  int64_t h[11];
  if (!f || !rd(f, h, 8, 11) || h[0] != 0x484D4A53 || h[1] != HB_NQ || h[2] != HB_NV || h[3] != HB_NJ ||
      h[4] != HB_REF_SIZE || h[5] != HB_PARAMS_SIZE || h[10] > MAX_EXT) {
    fprintf(stderr, "%s is not a C-loop scenario of this model (write it with write_scenario)\n", path);
    return 0;
  }
  s->variant = h[6], s->experiment = h[7], s->steps = h[8], s->substeps = h[9], s->n_ext = h[10];
  double t[4];
  int ok = rd(f, t, 8, 4) && rd(f, s->idx_q, 8, HB_NJ) && rd(f, s->idx_v, 8, HB_NJ) &&
           rd(f, s->ext_body, 8, (size_t)s->n_ext) && rd(f, s->ext_point, 8, 3 * (size_t)s->n_ext) &&
           rd(f, s->qpos0, 8, HB_NQ) && rd(f, s->qvel0, 8, HB_NV) && rd(f, s->ref0, 8, HB_REF_SIZE) &&
           rd(f, s->params, 8, HB_PARAMS_SIZE) && rd(f, s->expected, 8, 4);
  fclose(f);
  s->dt = t[0], s->t_start = t[1], s->amplitude = t[2], s->gravity = t[3];
  if (!ok) fprintf(stderr, "truncated scenario %s\n", path);
  return ok;
}

/* MuJoCo (qpos, qvel) -> Pinocchio (q, v): v_B = R^T v_world, omega in the base frame in both. */
static void state_of(const Scenario* s, const mjData* d, double* q, double* v) {
  double R[9];
  mju_quat2Mat(R, d->qpos + 3);
  q[0] = d->qpos[0], q[1] = d->qpos[1], q[2] = d->qpos[2];
  q[3] = d->qpos[4], q[4] = d->qpos[5], q[5] = d->qpos[6], q[6] = d->qpos[3];
  for (int i = 0; i < 3; ++i) v[i] = R[i] * d->qvel[0] + R[3 + i] * d->qvel[1] + R[6 + i] * d->qvel[2];
  v[3] = d->qvel[3], v[4] = d->qvel[4], v[5] = d->qvel[5];
  for (int k = 0; k < HB_NJ; ++k) {
    q[7 + k] = d->qpos[s->idx_q[k]];
    v[6 + k] = d->qvel[s->idx_v[k]];
  }
}

/* The loads at the current kinematics: a force f at the point p of body b acts at the body's CoM
 * c as (f, (x_p - c) x f), x_p = xpos_b + xmat_b p, summed in the Python plant's order. */
static void apply_loads(const Scenario* s, const mjModel* m, mjData* d, double fz) {
  mju_zero(d->xfrc_applied, 6 * m->nbody);
  for (int64_t e = 0; e < s->n_ext; ++e) {
    const int b = (int)s->ext_body[e];
    const double* p = s->ext_point[e];
    const mjtNum* X = d->xmat + 9 * b;
    double r[3];
    for (int i = 0; i < 3; ++i) {
      const double xp = d->xpos[3 * b + i] + (X[3 * i] * p[0] + X[3 * i + 1] * p[1] + X[3 * i + 2] * p[2]);
      r[i] = xp - d->xipos[3 * b + i];
    }
    double* w = d->xfrc_applied + 6 * b;
    w[2] += fz;
    w[3] += r[1] * fz - r[2] * 0.0;
    w[4] += r[2] * 0.0 - r[0] * fz;
    w[5] += r[0] * 0.0 - r[1] * 0.0;
  }
}

/* MuJoCo's warnings on stderr, not in MUJOCO_LOG.TXT of the working folder (its default). */
static void on_mujoco_warning(const char* msg) { fprintf(stderr, "MuJoCo warning: %s\n", msg); }

static double norm3(const double* x) { return sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]); }

/* One row of HB_TASK_TABLE / HB_HIERARCHY_TABLE (the generated initializers' fields, in order). */
typedef struct {
  int type, n_frames, frame0, n_rows, row0;
  int ref[4];
  int par[4];
  int par_e_max;
} task_row;
typedef struct {
  int projected, protect, n_levels;
  int level_of_task[HB_N_TASKS];
  int n_relax;
  int relax_order[HB_N_TASKS];
  int n_aug, n_hro;
} hierarchy_row;
static const task_row tasks[HB_N_TASKS] = HB_TASK_TABLE;
static const hierarchy_row hierarchies[HB_N_HIERARCHIES] = HB_HIERARCHY_TABLE;

int main(int argc, char** argv) {
  if (argc < 3) {
    fprintf(stderr, "usage: hb_mujoco_loop MODEL.mjb SCENARIO.bin [TOL]\n");
    return 2;
  }
  const double tol = argc > 3 ? atof(argv[3]) : 0.01;
  static Scenario s;
  if (!read_scenario(argv[2], &s)) return 2;
  char err[1000] = "";
  mju_user_warning = on_mujoco_warning;
  mjModel* m = mj_loadModel(argv[1], NULL);
  if (!m || m->nq != HB_NQ || m->nv != HB_NV || m->nu != HB_NJ) {
    fprintf(stderr, "cannot load %s as this model's plant (MuJoCo %s)\n", argv[1], mj_versionString());
    return 2;
  }
  mjData* d = mj_makeData(m);
  void* ctx = HB_SYM(hb_alloc)();
  if (!d || !ctx || HB_SYM(hb_set_variant)(ctx, (int)s.variant) || HB_SYM(hb_set_params)(ctx, s.params)) {
    fprintf(stderr, "setup failed %s\n", err);
    return 2;
  }
  mj_resetData(m, d);
  mju_copy(d->qpos, s.qpos0, HB_NQ);
  mju_copy(d->qvel, s.qvel0, HB_NV);
  mj_forward(m, d);

  static double ref[HB_REF_SIZE], out[HB_STEP_SIZE];
  double q[HB_NQ], v[HB_NV];
  memcpy(ref, s.ref0, sizeof(ref));
  const double fz = -s.amplitude * s.gravity;  /* hand-load: the weight of the load at each hand */
  /* The metrics' tasks, from the tables: the CoM is the task the hierarchy protects (its error's
   * first 3 rows: the position); the hand is the last frame of the first frame6d task. */
  if (s.variant < 0 || s.variant >= HB_N_HIERARCHIES) return 2;
  const task_row* com = &tasks[hierarchies[s.variant].protect];
  const task_row* hand = NULL;
  for (int i = 0; i < HB_N_TASKS && !hand; ++i)
    if (tasks[i].type == HB_TASK_FRAME6D) hand = &tasks[i];
  if (!hand || com->type == HB_TASK_POSTURE || com->type == HB_TASK_ORIENTATION3D) {
    fprintf(stderr, "the model has no frame6d task or its protected task has no position\n");
    return 2;
  }
  const int e_com_row = com->row0, e_hand_row = hand->row0 + 6 * (hand->n_frames - 1);
  const int com_z = com->ref[0] + 2;  /* com-step: the protected task's desired z */
  double hand_max = 0.0, com_max = 0.0, steady_sum = 0.0, t_ctrl = 0.0, t_plant = 0.0;
  long steady_n = 0, statuses[HB_N_STATUSES] = {0};
  const double t_end = (double)(s.steps - 1) * s.dt;
  const double w0 = now_s();
  for (int64_t k = 0; k < s.steps; ++k) {
    const double t = (double)k * s.dt;
    const int active = t >= s.t_start;
    if (s.experiment == 0) ref[com_z] = s.ref0[com_z] + (active ? s.amplitude : 0.0);
    state_of(&s, d, q, v);
    const double c0 = now_s();
    const int st = HB_SYM(hb_step)(ctx, q, v, ref, out);
    const double c1 = now_s();
    statuses[st] += 1;
    const double* core = out + HB_STEP_CORE;
    const double e_hand = norm3(core + HB_CORE_E_T + e_hand_row), e_com = norm3(core + HB_CORE_E_T + e_com_row);
    if (active) {
      hand_max = fmax(hand_max, e_hand);
      com_max = fmax(com_max, e_com);
    }
    if (t >= t_end - 1.0) {
      steady_sum += e_com;
      steady_n += 1;
    }
    mju_copy(d->ctrl, out + HB_STEP_TAU, HB_NJ);
    const int loads = s.experiment == 1 && active && s.n_ext > 0;
    for (int64_t sub = 0; sub < s.substeps; ++sub) {
      if (loads) {
        mj_step1(m, d);
        apply_loads(&s, m, d, fz);
        mj_step2(m, d);
      } else {
        mj_step(m, d);
      }
    }
    if (loads) mju_zero(d->xfrc_applied, 6 * m->nbody);
    t_plant += now_s() - c1;
    t_ctrl += c1 - c0;
  }
  const double wall = now_s() - w0, sim = (double)s.steps * s.dt;
  const double got[3] = {hand_max, com_max, steady_n ? steady_sum / (double)steady_n : 0.0};
  const char* names[3] = {"hand_pos_err_max", "com_pos_err_max", "com_pos_err_steady"};
  int bad = 0;
  printf("{\"steps\": %ld, \"realtime_factor\": %.3f, \"controller_us_per_step\": %.3f, "
         "\"plant_us_per_step\": %.3f, \"python_realtime_factor\": %.3f, \"mujoco\": \"%s\", \"statuses\": {",
         (long)s.steps, sim / wall, 1e6 * t_ctrl / (double)s.steps, 1e6 * t_plant / (double)s.steps,
         1.0 / s.expected[3], mj_versionString());
  for (int i = 0; i < HB_N_STATUSES; ++i) printf("%s\"%s\": %ld", i ? ", " : "", HB_SYM(hb_status_name)(i), statuses[i]);
  printf("}, \"metrics\": {");
  for (int i = 0; i < 3; ++i) {
    const double rel = fabs(got[i] - s.expected[i]) / fmax(fabs(s.expected[i]), 1e-12);
    bad += !(rel <= tol);
    printf("%s\"%s\": {\"c\": %.9g, \"python\": %.9g, \"relative_difference\": %.3g}", i ? ", " : "", names[i],
           got[i], s.expected[i], rel);
  }
  printf("}, \"within_tolerance\": %s, \"tolerance\": %g}\n", bad ? "false" : "true", tol);
  HB_SYM(hb_free)(ctx);
  mj_deleteData(d);
  mj_deleteModel(m);
  return bad ? 1 : 0;
}
