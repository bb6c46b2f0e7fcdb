/* Written by `itogen c-example --force`: the force observer over a record, in C.
 *
 *   force_observer RECORD.csv > out.csv      (or: force_observer RECORD.csv out.csv)
 *
 * RECORD.csv is a force record as `itogen force` reads it: a header naming t, q_1..q_n and
 * tau_1..tau_n (or q_<joint>, tau_<joint>), then one row per sample. out.csv gets
 * t, online_tau_j and online_sigma_j for each joint j, and contact: force.csv's online columns
 * (same names), each sample's tau_ext from the data up to t + lag. On stderr: the step's time
 * per sample [us] and its overruns of a 1 kHz period. Exit 0, or 2 with one line on stderr.
 *
 * force_levels.h (written by itogen) holds the model's step and the levels, the lag, the
 * floor and the test's threshold that `itogen force --json` estimated. */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "force_levels.h"
#include "force_stream.h"

enum { LINE = 1 << 16 };

static void trim(char* s) {
  char* a = s;
  while (*a == ' ' || *a == '"' || *a == '\t') ++a;
  size_t k = strlen(a);
  while (k && (a[k - 1] == ' ' || a[k - 1] == '"' || a[k - 1] == '\n' || a[k - 1] == '\r' ||
               a[k - 1] == '\t'))
    a[--k] = '\0';
  memmove(s, a, k + 1);
}

/* The column of `name`, or -1. */
static int column(char names[][128], int count, const char* name) {
  for (int c = 0; c < count; ++c)
    if (strcmp(names[c], name) == 0) return c;
  return -1;
}

/* The column of q_<j+1> (or q_<joint>), for prefix "q" or "tau"; -1 where neither is. */
static int joint_column(char names[][128], int count, const char* prefix, int j) {
  char want[160];
  snprintf(want, sizeof want, "%s_%d", prefix, j + 1);
  int c = column(names, count, want);
  if (c >= 0) return c;
  snprintf(want, sizeof want, "%s_%s", prefix, FORCE_JOINTS[j]);
  return column(names, count, want);
}

static double now_us(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return 1e6 * (double)ts.tv_sec + 1e-3 * (double)ts.tv_nsec;
}

static void write_row(FILE* out, double t, const double* tau_ext, const double* sigma,
                      int contact) {
  fprintf(out, "%.17g", t);
  for (int j = 0; j < N; ++j) fprintf(out, ",%.17g,%.17g", tau_ext[j], sigma[j]);
  fprintf(out, ",%d\n", contact);
}

int main(int argc, char** argv) {
  if (argc != 2 && argc != 3) {
    fprintf(stderr, "usage: %s RECORD.csv [OUT.csv] (default: stdout)\n", argv[0]);
    return 2;
  }
  FILE* out = argc == 3 ? fopen(argv[2], "w") : stdout;
  if (!out) {
    fprintf(stderr, "force_observer: cannot write %s\n", argv[2]);
    return 2;
  }
  FILE* f = fopen(argv[1], "r");
  if (!f) {
    fprintf(stderr, "force_observer: cannot open %s\n", argv[1]);
    return 2;
  }
  static char line[LINE];
  static char names[1024][128];
  int count = 0;
  if (!fgets(line, sizeof line, f)) {
    fprintf(stderr, "force_observer: %s is empty\n", argv[1]);
    return 2;
  }
  for (char* tok = strtok(line, ","); tok && count < 1024; tok = strtok(NULL, ",")) {
    strncpy(names[count], tok, 127);
    names[count][127] = '\0';
    trim(names[count++]);
  }
  int ct = column(names, count, "t"), cq[N], ctau[N];
  for (int j = 0; j < N; ++j) {
    cq[j] = joint_column(names, count, "q", j);
    ctau[j] = joint_column(names, count, "tau", j);
    if (ct < 0 || cq[j] < 0 || ctau[j] < 0) {
      fprintf(stderr, "force_observer: %s has no column %s for joint %d (%s): a header t, "
              "q_1..q_%d, tau_1..tau_%d (or q_<joint>, tau_<joint>) is needed\n", argv[1],
              ct < 0 ? "t" : cq[j] < 0 ? "q" : "tau", j + 1, FORCE_JOINTS[j], N, N);
      return 2;
    }
  }
  itogen_force_stream* s = force_stream_new();
  if (!s) {
    fprintf(stderr, "force_observer: out of memory\n");
    return 2;
  }
  static double times[FORCE_LAG + 1];      /* the held samples' times, by sample % (lag+1) */
  static double values[1024];
  double z[N], tau[N], tau_ext[N], sigma[N], chi2, spent = 0, worst = 0, t_prev = NAN;
  long long samples = 0, sample, overruns = 0;
  int contact;
  fprintf(out, "t");
  for (int j = 0; j < N; ++j) fprintf(out, ",online_tau_%d,online_sigma_%d", j + 1, j + 1);
  fprintf(out, ",contact\n");
  while (fgets(line, sizeof line, f)) {
    int fields = 0;
    char* p = line;
    while (fields < count) {
      char* end;
      values[fields++] = strtod(p, &end);
      p = strchr(end, ',');
      if (!p) break;
      ++p;
    }
    if (fields == 1 && line[0] == '\n') continue;   /* a blank line */
    if (fields != count) {
      fprintf(stderr, "force_observer: row %lld of %s has %d fields, the header %d\n",
              samples + 1, argv[1], fields, count);
      return 2;
    }
    double t = values[ct];
    if (samples > 0 && fabs(t - t_prev - FORCE_DT) > 1e-3 * FORCE_DT) {
      fprintf(stderr, "force_observer: row %lld of %s is %.6g s after the one before, not the "
              "levels' dt = %.6g s\n", samples + 1, argv[1], t - t_prev, FORCE_DT);
      return 2;
    }
    t_prev = t;
    times[samples % (FORCE_LAG + 1)] = t;
    for (int j = 0; j < N; ++j) {
      z[j] = values[cq[j]];
      tau[j] = values[ctau[j]];
    }
    double begin = now_us();
    int found = itogen_force_stream_step(s, z, tau, &sample, tau_ext, sigma, &chi2, &contact);
    double took = now_us() - begin;
    if (found < 0) {
      fprintf(stderr, "force_observer: the step returned %d at row %lld\n", -found,
              samples + 1);
      return 2;
    }
    spent += took;
    worst = took > worst ? took : worst;
    overruns += took > 1000.0;
    ++samples;
    if (found) write_row(out, times[sample % (FORCE_LAG + 1)], tau_ext, sigma, contact);
  }
  while (itogen_force_stream_drain(s, &sample, tau_ext, sigma, &chi2, &contact))
    write_row(out, times[sample % (FORCE_LAG + 1)], tau_ext, sigma, contact);
  itogen_force_stream_free(s);
  fclose(f);
  if (out != stdout && fclose(out) != 0) {
    fprintf(stderr, "force_observer: cannot write %s\n", argv[2]);
    return 2;
  }
  if (samples == 0) {
    fprintf(stderr, "force_observer: %s has no samples\n", argv[1]);
    return 2;
  }
  fprintf(stderr, "force_observer: %lld samples, %d joints, lag %d: %.2f us per step (max "
          "%.1f), %lld overruns of the 1 kHz period\n", samples, N, FORCE_LAG,
          spent / (double)samples, worst, overruns);
  return 0;
}
