/*
 * itogen example: run a generated control_step_<law> in a real-time-style loop.
 *
 * Hand-written (not generated). law.h, written by `itogen c-example`, includes the generated
 * header and names the function and its sizes: CONTROL_STEP, CONTROL_STEP_work, N (joints),
 * CONTROL_N_CTRL, CONTROL_N_THETA and the work sizes CONTROL_SZ_ARG/RES/IW/W, so every
 * buffer below is static and exactly as large as this law needs.
 *
 * usage: control_loop params.txt inputs.txt outputs.txt [period_us]
 *        control_loop --bench STEPS params.txt inputs.txt   (time STEPS steps, cycling the
 *        inputs and the initial observer state held in memory: no file is read while the
 *        clock runs; prints {"steps": ..., "ns_per_step": ...} on stdout)
 *   params.txt   lines "key count v1 ... v_count" for ctrl, theta, x_hat, P, aux, tau_prev,
 *                K_prev (the initial observer state, column-major)
 *   inputs.txt   one sample per line: z (N), x_d (2N), qddot_d (N)
 *   outputs.txt  one sample per line: x_hat at t_k (2N), tau (N), Kp (N*N), Kd (N*N), status
 *   period_us    if given and > 0, wait for each period on CLOCK_MONOTONIC (a 1 kHz servo
 *                loop is 1000); otherwise run as fast as possible.
 * Statistics of the step time go to stderr. Nothing is allocated on the heap.
 */
#define _POSIX_C_SOURCE 200112L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "law.h"

#define N2 (2 * N)
static casadi_real ctrl[CONTROL_N_CTRL], theta[CONTROL_N_THETA];
static casadi_real x_hat[N2], P[N2 * N2], aux[N2], tau_prev[N], K_prev[N * N2];
static casadi_real z[N], x_d[N2], qddot_d[N];
static casadi_real x_post[N2], x_next[N2], P_next[N2 * N2], aux_next[N2], tau[N];
static casadi_real Kp[N * N], Kd[N * N], status;
static casadi_int iw[CONTROL_SZ_IW > 0 ? CONTROL_SZ_IW : 1];
static casadi_real w[CONTROL_SZ_W > 0 ? CONTROL_SZ_W : 1];

static int read_vector(FILE *f, const char *key, casadi_real *dst, long count) {
  char name[64];
  long k, got;
  rewind(f);
  while (fscanf(f, "%63s %ld", name, &got) == 2) {
    int match = strcmp(name, key) == 0;
    if (match && got != count) {
      fprintf(stderr, "control_loop: params: %s has %ld values, expected %ld\n", key, got, count);
      return -1;
    }
    for (k = 0; k < got; ++k) {
      double v;
      if (fscanf(f, "%lf", &v) != 1) {
        fprintf(stderr, "control_loop: params: short line for %s\n", name);
        return -1;
      }
      if (match) dst[k] = v;
    }
    if (match) return 0;
  }
  fprintf(stderr, "control_loop: params: no line for %s\n", key);
  return -1;
}

static double now_ns(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return 1e9 * (double)ts.tv_sec + (double)ts.tv_nsec;
}

#define MAX_BENCH 4096
static casadi_real bench_in[MAX_BENCH][4 * N];

static int read_sample(FILE *f) {
  int k;
  for (k = 0; k < N; ++k) if (fscanf(f, "%lf", &z[k]) != 1) return 0;
  for (k = 0; k < N2; ++k) if (fscanf(f, "%lf", &x_d[k]) != 1) return 0;
  for (k = 0; k < N; ++k) if (fscanf(f, "%lf", &qddot_d[k]) != 1) return 0;
  return 1;
}

static void write_row(FILE *f) {
  int k;
  for (k = 0; k < N2; ++k) fprintf(f, "%.17g ", x_post[k]);
  for (k = 0; k < N; ++k) fprintf(f, "%.17g ", tau[k]);
  for (k = 0; k < N * N; ++k) fprintf(f, "%.17g ", Kp[k]);
  for (k = 0; k < N * N; ++k) fprintf(f, "%.17g ", Kd[k]);
  fprintf(f, "%.17g\n", status);
}

static void bind(const casadi_real **arg, casadi_real **res) {
  /* Inputs and outputs in the order of the generated signature. */
  arg[0] = z; arg[1] = x_hat; arg[2] = P; arg[3] = aux; arg[4] = x_d; arg[5] = qddot_d;
  arg[6] = tau_prev; arg[7] = K_prev; arg[8] = ctrl; arg[9] = theta;
  res[0] = x_post; res[1] = x_next; res[2] = P_next; res[3] = aux_next; res[4] = tau;
  res[5] = Kp; res[6] = Kd; res[7] = &status;
}

static void feed_back(void) {
  /* The observer state for t_{k+1}, the torque and the gain feed the next step. */
  int k;
  memcpy(x_hat, x_next, sizeof x_hat);
  memcpy(P, P_next, sizeof P);
  memcpy(aux, aux_next, sizeof aux);
  memcpy(tau_prev, tau, sizeof tau_prev);
  for (k = 0; k < N * N; ++k) { K_prev[k] = Kp[k]; K_prev[N * N + k] = Kd[k]; }
}

static int read_params(const char *path) {
  FILE *fp = fopen(path, "r");
  int bad;
  if (!fp) { perror(path); return -1; }
  bad = read_vector(fp, "ctrl", ctrl, CONTROL_N_CTRL) ||
        read_vector(fp, "theta", theta, CONTROL_N_THETA) ||
        read_vector(fp, "x_hat", x_hat, N2) || read_vector(fp, "P", P, N2 * N2) ||
        read_vector(fp, "aux", aux, N2) || read_vector(fp, "tau_prev", tau_prev, N) ||
        read_vector(fp, "K_prev", K_prev, N * N2);
  fclose(fp);
  return bad ? -1 : 0;
}

/* The generated step's own work sizes must fit the buffers law.h sized. */
static int check_work(void) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  CONTROL_STEP_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  if (sz_arg > CONTROL_SZ_ARG || sz_res > CONTROL_SZ_RES || sz_iw > CONTROL_SZ_IW ||
      sz_w > CONTROL_SZ_W) {
    fprintf(stderr, "control_loop: the step needs work arrays larger than law.h says "
                    "(re-run itogen c-example)\n");
    return -1;
  }
  return 0;
}

/* The initial observer state, kept to restart the replay from (the bench's timed loop). */
static casadi_real x_hat0[N2], P0[N2 * N2], aux0[N2], tau_prev0[N], K_prev0[N * N2];

static void keep_initial(void) {
  memcpy(x_hat0, x_hat, sizeof x_hat);
  memcpy(P0, P, sizeof P);
  memcpy(aux0, aux, sizeof aux);
  memcpy(tau_prev0, tau_prev, sizeof tau_prev);
  memcpy(K_prev0, K_prev, sizeof K_prev);
}

static void restore_initial(void) {
  memcpy(x_hat, x_hat0, sizeof x_hat);
  memcpy(P, P0, sizeof P);
  memcpy(aux, aux0, sizeof aux);
  memcpy(tau_prev, tau_prev0, sizeof tau_prev);
  memcpy(K_prev, K_prev0, sizeof K_prev);
}

static int bench(long steps, const char *params, const char *inputs) {
  const casadi_real *arg[CONTROL_SZ_ARG];
  casadi_real *res[CONTROL_SZ_RES];
  FILE *fin;
  long count = 0, k;
  double t0, t1;
  if (check_work() || read_params(params)) return 2;
  if (!(fin = fopen(inputs, "r"))) { perror(inputs); return 2; }
  while (count < MAX_BENCH && read_sample(fin)) {
    memcpy(bench_in[count], z, sizeof z);
    memcpy(bench_in[count] + N, x_d, sizeof x_d);
    memcpy(bench_in[count] + 3 * N, qddot_d, sizeof qddot_d);
    count++;
  }
  fclose(fin);
  if (count == 0) { fprintf(stderr, "control_loop: no inputs\n"); return 2; }
  bind(arg, res);
  keep_initial();
  t0 = now_ns();
  for (k = 0; k < steps; ++k) {
    const casadi_real *row = bench_in[k % count];
    memcpy(z, row, sizeof z);
    memcpy(x_d, row + N, sizeof x_d);
    memcpy(qddot_d, row + 3 * N, sizeof qddot_d);
    if (CONTROL_STEP(arg, res, iw, w, 0)) return 1;
    feed_back();
    /* Restart the replay. Re-reading params.txt here cost ~1 µs a step at 200 samples. */
    if (k % count == count - 1) restore_initial();
  }
  t1 = now_ns();
  printf("{\"steps\": %ld, \"ns_per_step\": %.3f}\n", steps, (t1 - t0) / (double)steps);
  return 0;
}

int main(int argc, char **argv) {
  FILE *fin, *fout;
  const casadi_real *arg[CONTROL_SZ_ARG];
  casadi_real *res[CONTROL_SZ_RES];
  long period_us = argc > 4 ? atol(argv[4]) : 0, samples = 0;
  double t_min = 1e300, t_max = 0, t_sum = 0, late = 0;
  struct timespec next;

  if (argc == 5 && strcmp(argv[1], "--bench") == 0) return bench(atol(argv[2]), argv[3], argv[4]);
  if (argc < 4) {
    fprintf(stderr, "usage: %s params.txt inputs.txt outputs.txt [period_us]\n"
                    "       %s --bench STEPS params.txt inputs.txt\n", argv[0], argv[0]);
    return 2;
  }
  if (check_work() || read_params(argv[1])) return 2;
  if (!(fin = fopen(argv[2], "r"))) { perror(argv[2]); return 2; }
  if (!(fout = fopen(argv[3], "w"))) { perror(argv[3]); fclose(fin); return 2; }

  bind(arg, res);
  clock_gettime(CLOCK_MONOTONIC, &next);
  while (read_sample(fin)) {
    double t0, dt_ns;
    if (period_us > 0) {
      next.tv_nsec += period_us * 1000L;
      while (next.tv_nsec >= 1000000000L) { next.tv_nsec -= 1000000000L; next.tv_sec++; }
      clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL);
    }
    t0 = now_ns();
    if (CONTROL_STEP(arg, res, iw, w, 0)) {
      fprintf(stderr, "control_loop: step %ld failed\n", samples);
      fclose(fin); fclose(fout);
      return 1;
    }
    dt_ns = now_ns() - t0;
    t_sum += dt_ns;
    if (dt_ns < t_min) t_min = dt_ns;
    if (dt_ns > t_max) t_max = dt_ns;
    if (period_us > 0 && dt_ns > 1e3 * (double)period_us) late += 1;
    feed_back();
    write_row(fout);
    samples++;
  }
  fclose(fin);
  fclose(fout);
  if (samples > 0)
    fprintf(stderr, "control_loop: %ld steps, step time min %.0f ns, mean %.0f ns, max %.0f ns"
                    ", %.0f overruns\n", samples, t_min, t_sum / (double)samples, t_max, late);
  return 0;
}
