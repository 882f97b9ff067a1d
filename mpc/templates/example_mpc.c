/* example_mpc: the exported controller in closed loop on the exported plant.
 *
 * Plant: pam_step of pam_model.c (RK4, dt = 0.1 ms, the model with its smooth-free force
 * limit, the same parameters as the controller), readings by pam_outputs plus Gaussian
 * noise from the fixed-seed PRNG below (0.05 deg, 1 kPa by default, like `pam mpc`).
 * Reference: -10, -25, -5 deg, 2 s each; the controller runs every PAM_MPC_DT s.
 *
 *   example_mpc [--noise-deg S] [--noise-kpa S] [--seed N] [--trace FILE.csv]
 *               [--plant NAME=VALUE ...] [--delay S]
 *
 * --plant sets a parameter of the plant only (names and units: pam_model.h), to try the
 * controller on a plant unlike its model, e.g. --plant load_torque_nm=0.5
 * --plant C_m3_per_s_pa=3e-8 --plant valve_delay_s=0.01 (the plant's valves act
 * valve_delay_s after each command, to the plant's 0.1 ms step); --delay the valve delay
 * the controller is told (pam_mpc_set_delay; default the exported set's).
 *
 * Prints per reference step: target_deg=... steady_error_deg=... switches=...
 * (steady error: |mean(theta) - target| over the step's last quarter, noise-free angle;
 * switches: valve code changes of both valves within the step), then
 * switches_valve1=... switches_valve2=... fallbacks=... deadband_holds=...
 * then the wall-clock step times, and last: median_step_us=... max_step_us=... ram_bytes=...
 * (the step's thread CPU time, CLOCK_THREAD_CPUTIME_ID: time the OS gives other processes
 * is not counted; ram_bytes = sizeof(pam_mpc_mem), all the controller's static memory;
 * the stack comes on top).
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "pam_mpc.h"
#include "pam_model.h"

#define N_TARGETS 3
#define DWELL_S 2.0
#define PLANT_DT 1e-4

static uint64_t rng_state;
static double rng_uniform(void) { /* xorshift64*, 53-bit uniform in (0, 1) */
  rng_state ^= rng_state >> 12;
  rng_state ^= rng_state << 25;
  rng_state ^= rng_state >> 27;
  return ((rng_state * 2685821657736338717ULL >> 11) + 0.5) * (1.0 / 9007199254740992.0);
}
static double rng_normal(void) { /* Box-Muller */
  double a = rng_uniform(), b = rng_uniform();
  return sqrt(-2.0 * log(a)) * cos(2.0 * 3.14159265358979323846 * b);
}
static double now_s(clockid_t clock) {
  struct timespec ts;
  clock_gettime(clock, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}
static int cmp(const void* a, const void* b) {
  double x = *(const double*)a, y = *(const double*)b;
  return (x > y) - (x < y);
}

static pam_mpc_mem mem;  /* static: the controller's whole memory */

int main(int argc, char** argv) {
  const double targets[N_TARGETS] = {-10.0, -25.0, -5.0};
  double noise_deg = 0.05, noise_kpa = 1.0;
  const char* trace = NULL;
  double x[PAM_NX] = PAM_X0_INIT, xn[PAM_NX], p[PAM_NP] = PAM_PARAMS_INIT, out[7];
  double u[2], y[3], dt_plant = PLANT_DT;
  const int per_step = (int)lround(DWELL_S / PAM_MPC_DT), n_sub = (int)lround(PAM_MPC_DT / PLANT_DT);
  int n_samples = N_TARGETS * per_step, k, j, i, sw1 = 0, sw2 = 0;
  double *times, *wall, *theta, *c1, *c2;
  const casadi_real* arg[8];
  casadi_real* res[4];
  static casadi_int iw[64];
  static casadi_real w[4096];
  FILE* ft = NULL;
  casadi_int n_arg, n_res, n_iw, n_w;
  static const char* const names[PAM_NP] = PAM_PARAM_NAMES;
  double delay = 0.0, ua[2], ctrl_delay = -1.0;
  int q_delay = -1;
  rng_state = 0x9E3779B97F4A7C15ULL;
  for (i = 1; i < argc; ++i) {
    if (!strcmp(argv[i], "--noise-deg") && i + 1 < argc) noise_deg = atof(argv[++i]);
    else if (!strcmp(argv[i], "--noise-kpa") && i + 1 < argc) noise_kpa = atof(argv[++i]);
    else if (!strcmp(argv[i], "--seed") && i + 1 < argc) rng_state += 0x2545F4914F6CDD1DULL * (uint64_t)atol(argv[++i]);
    else if (!strcmp(argv[i], "--trace") && i + 1 < argc) trace = argv[++i];
    else if (!strcmp(argv[i], "--delay") && i + 1 < argc) ctrl_delay = atof(argv[++i]);
    else if (!strcmp(argv[i], "--plant") && i + 1 < argc) {
      const char* arg_i = argv[++i];
      const char* eq = strchr(arg_i, '=');
      int q, found = -1;
      for (q = 0; eq && q < PAM_NP; ++q)
        if ((size_t)(eq - arg_i) == strlen(names[q]) && !strncmp(arg_i, names[q], eq - arg_i)) found = q;
      if (found < 0) { fprintf(stderr, "--plant %s: not NAME=VALUE of a parameter in pam_model.h\n", arg_i); return 2; }
      p[found] = atof(eq + 1);
    }
    else { fprintf(stderr, "usage: %s [--noise-deg S] [--noise-kpa S] [--seed N] [--trace FILE] [--plant NAME=VALUE] [--delay S]\n", argv[0]); return 2; }
  }
  for (i = 0; i < PAM_NP; ++i) if (!strcmp(names[i], "valve_delay_s")) q_delay = i;
  if (q_delay >= 0) delay = p[q_delay];
  pam_step_work(&n_arg, &n_res, &n_iw, &n_w);
  if (n_iw > 64 || n_w > 4096) { fprintf(stderr, "plant work too large\n"); return 1; }
  pam_outputs_work(&n_arg, &n_res, &n_iw, &n_w);
  if (n_iw > 64 || n_w > 4096) { fprintf(stderr, "plant work too large\n"); return 1; }
  times = malloc(sizeof(double) * n_samples);   /* the example's log, not the controller */
  wall = malloc(sizeof(double) * n_samples);
  theta = malloc(sizeof(double) * n_samples);
  c1 = malloc(sizeof(double) * n_samples);
  c2 = malloc(sizeof(double) * n_samples);
  if (trace && !(ft = fopen(trace, "w"))) { fprintf(stderr, "cannot write %s\n", trace); return 1; }
  if (ft) fprintf(ft, "t_s,valve1,valve2,theta_deg,p1_kpa,p2_kpa,status,step_us,qp_iter\n");
  pam_mpc_init(&mem);
  if (ctrl_delay >= 0 && pam_mpc_set_delay(&mem, ctrl_delay)) {
    fprintf(stderr, "--delay %g: outside [0, %g] s\n", ctrl_delay, PAM_MPC_DELAY_MAX_S);
    return 2;
  }
  for (k = 0; k < n_samples; ++k) {
    double t0, tw, ref = targets[k / per_step];
    int status;
    arg[0] = x; arg[1] = p; res[0] = out;
    pam_outputs(arg, res, iw, w, 0);
    y[0] = out[0] + noise_deg * rng_normal();
    y[1] = out[1] + noise_kpa * rng_normal();
    y[2] = out[2] + noise_kpa * rng_normal();
    t0 = now_s(CLOCK_THREAD_CPUTIME_ID);
    tw = now_s(CLOCK_MONOTONIC);
    status = pam_mpc_step(&mem, y, ref, u);
    wall[k] = 1e6 * (now_s(CLOCK_MONOTONIC) - tw);
    times[k] = 1e6 * (now_s(CLOCK_THREAD_CPUTIME_ID) - t0);
    theta[k] = out[0];
    c1[k] = u[0];
    c2[k] = u[1];
    if (ft) fprintf(ft, "%.4f,%d,%d,%.10f,%.10f,%.10f,%d,%.2f,%d\n", k * PAM_MPC_DT, (int)u[0],
                    (int)u[1], out[0], out[1], out[2], status, times[k], mem.qp_iterations);
    for (j = 0; j < n_sub; ++j) { /* the plant over one sample, the valves delay commands */
      long c = (long)floor((k * PAM_MPC_DT + (j + 0.5) * PLANT_DT - delay) / PAM_MPC_DT);
      ua[0] = c < 0 ? 0.0 : c1[c];
      ua[1] = c < 0 ? 0.0 : c2[c];
      arg[0] = x; arg[1] = ua; arg[2] = p; arg[3] = &dt_plant; res[0] = xn;
      if (pam_step(arg, res, iw, w, 0)) { fprintf(stderr, "pam_step failed\n"); return 1; }
      memcpy(x, xn, sizeof x);
    }
  }
  for (i = 0; i < N_TARGETS; ++i) {
    int a = i * per_step, b = a + per_step, tail = a + (3 * per_step + 3) / 4, sw = 0;
    double mean = 0;
    for (k = tail; k < b; ++k) mean += theta[k];
    mean /= (b - tail);
    for (k = (a > 0 ? a : 1); k < b; ++k) {
      sw += (c1[k] != c1[k - 1]) + (c2[k] != c2[k - 1]);
      sw1 += c1[k] != c1[k - 1];
      sw2 += c2[k] != c2[k - 1];
    }
    printf("target_deg=%.3f steady_error_deg=%.6f switches=%d\n", targets[i],
           fabs(mean - targets[i]), sw);
  }
  printf("switches_valve1=%d switches_valve2=%d fallbacks=%ld deadband_holds=%ld "
         "full_qps=%ld cold_retries=%ld\n", sw1, sw2, mem.n_fallbacks, mem.n_deadband_holds,
         mem.n_full_qp, mem.n_cold_retries);
  qsort(wall, n_samples, sizeof(double), cmp);
  printf("wall_clock: median_step_us=%.2f max_step_us=%.2f\n",
         0.5 * (wall[(n_samples - 1) / 2] + wall[n_samples / 2]), wall[n_samples - 1]);
  qsort(times, n_samples, sizeof(double), cmp);
  printf("median_step_us=%.2f max_step_us=%.2f ram_bytes=%ld\n",
         0.5 * (times[(n_samples - 1) / 2] + times[n_samples / 2]), times[n_samples - 1],
         pam_mpc_mem_size());
  if (ft) fclose(ft);
  free(times); free(wall); free(theta); free(c1); free(c2);
  return 0;
}
