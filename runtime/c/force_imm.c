/* itogen's two-mode force filter over a record (runtime/force/imm.py says what it computes;
 * this is its loop in C, for the modes' likelihood fit). Hand-written: the generated force
 * step is called through its pointer, four times a sample (each mode's update, then each
 * mode's prediction from its mixed start, the update skipped by non-finite encoders).
 *
 * Matrices of the step are column-major; the record's arrays are sample-major, each sample's
 * matrix row-major (numpy's C order). */
#include "force_imm.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* 2 pi (C99's math.h need not define M_PI). */
#define TWO_PI 6.283185307179586476925286766559

enum { IN_Z, IN_TAU, IN_X, IN_P, IN_SIGMA, OUT_X_POST, OUT_P_POST, OUT_X_NEXT, OUT_P_NEXT,
       OUT_PHI, OUT_NU, OUT_S };

/* log N(nu; 0, S) (n x n, column-major), -inf where nu is not finite or S not positive. */
static double log_gaussian(int n, const double* nu, const double* S, double* L, double* y) {
  for (int i = 0; i < n; ++i)
    if (!isfinite(nu[i])) return -INFINITY;
  double log_det = 0, quad = 0;
  for (int j = 0; j < n; ++j) {
    double d = S[j + j * n];
    for (int k = 0; k < j; ++k) d -= L[j + k * n] * L[j + k * n];
    if (!(d > 0)) return -INFINITY;
    L[j + j * n] = sqrt(d);
    for (int i = j + 1; i < n; ++i) {
      double v = S[i + j * n];
      for (int k = 0; k < j; ++k) v -= L[i + k * n] * L[j + k * n];
      L[i + j * n] = v / L[j + j * n];
    }
  }
  for (int i = 0; i < n; ++i) {
    double v = nu[i];
    for (int k = 0; k < i; ++k) v -= L[i + k * n] * y[k];
    y[i] = v / L[i + i * n];
    quad += y[i] * y[i];
    log_det += log(L[i + i * n]);
  }
  return -(log_det + 0.5 * quad + 0.5 * n * log(TWO_PI));
}

/* mean = w0 a + w1 b; cov = w0 A + w1 B + w0 w1 d d^T, d = a - b (m, m x m). */
static void mixture(int m, double w0, double w1, const double* a, const double* A,
                    const double* b, const double* B, double* mean, double* cov, double* d) {
  for (int i = 0; i < m; ++i) {
    mean[i] = w0 * a[i] + w1 * b[i];
    d[i] = a[i] - b[i];
  }
  double w = w0 * w1;
  for (int j = 0; j < m; ++j)
    for (int i = 0; i < m; ++i)
      cov[i + j * m] = w0 * A[i + j * m] + w1 * B[i + j * m] + w * d[i] * d[j];
}

/* out = F A F^T (m x m, column-major; A symmetric), by rows of F A; row: m scratch. */
static void congruence(int m, const double* F, const double* A, double* out, double* row) {
  for (int i = 0; i < m; ++i) {
    for (int c = 0; c < m; ++c) {                      /* row = (F A)(i, :) */
      double v = 0;
      for (int k = 0; k < m; ++k) v += F[i + k * m] * A[k + c * m];
      row[c] = v;
    }
    for (int j = 0; j < m; ++j) {                      /* out(i, j) = row . F(j, :) */
      double v = 0;
      for (int c = 0; c < m; ++c) v += row[c] * F[j + c * m];
      out[i + j * m] = v;
    }
  }
}

/* out = (A + A^T) / 2 (m x m). */
static void symmetric(int m, const double* A, double* out) {
  for (int j = 0; j < m; ++j)
    for (int i = 0; i < m; ++i) out[i + j * m] = (A[i + j * m] + A[j + i * m]) / 2;
}

/* A column-major m x m matrix into a row-major one. */
static void store(int m, const double* from, double* to) {
  for (int i = 0; i < m; ++i)
    for (int j = 0; j < m; ++j) to[i * m + j] = from[i + j * m];
}

/* The step's outputs x_post ... S (OUT_X_POST + o, o < 7) into the dense column-major
 * target[o] (NULL: not wanted) of size[o] entries; an output stored sparse (nonzeros[o] its
 * nonzeros' dense positions, counts[o] of them) through raw, then scattered. */
static int call(itogen_casadi_fn step, const double** arg, double** res, long long* iw,
                double* w, const int* ports, long long sz_res, double* const target[7],
                const long long size[7], const long long* const nonzeros[7],
                const long long counts[7], double* raw) {
  for (long long i = 0; i < sz_res; ++i) res[i] = NULL;
  double* r = raw;
  for (int o = 0; o < 7; ++o) {
    if (!target[o]) continue;
    if (nonzeros[o]) {
      res[ports[OUT_X_POST + o]] = r;
      r += counts[o];
    } else {
      res[ports[OUT_X_POST + o]] = target[o];
    }
  }
  int status = step(arg, res, iw, w, 0);
  r = raw;
  for (int o = 0; o < 7; ++o) {
    if (!target[o] || !nonzeros[o]) continue;
    for (long long i = 0; i < size[o]; ++i) target[o][i] = 0;
    for (long long i = 0; i < counts[o]; ++i) target[o][nonzeros[o][i]] = r[i];
    r += counts[o];
  }
  return status;
}

int itogen_force_imm_run(int n, int m, itogen_casadi_fn step,
                         const int ports[ITOGEN_IMM_PORTS],
                         const long long* const nonzeros[7], const long long counts[7],
                         long long sz_arg, long long sz_res,
                         long long sz_iw, long long sz_w, const double* const* fixed,
                         const double* const sigma[2], const double p[4], const double c0[2],
                         const double* x0, const double* P0, long long samples,
                         const double* z, const double* tau, double* nll, double* mu,
                         double* x_post, double* P_post, double* x_next, double* P_next,
                         double* Phi) {
  size_t mm = (size_t)m * m;
  /* per mode: prior x, P; posterior x, P; Phi; nu, S. Then the mixtures and scratch. */
  size_t doubles = 2 * (2 * m + 3 * mm + n + (size_t)n * n) + 3 * m + 2 * mm + n + n * n + n
                   + 6 * mm + 7 * mm + (size_t)(sz_w > 0 ? sz_w : 1);
  double* d = calloc(doubles, sizeof(double));
  const double** arg = calloc((size_t)(sz_arg > 0 ? sz_arg : 1), sizeof *arg);
  double** res = calloc((size_t)(sz_res > 0 ? sz_res : 1), sizeof *res);
  long long* iw = calloc((size_t)(sz_iw > 0 ? sz_iw : 1), sizeof *iw);
  if (!d || !arg || !res || !iw) {
    free(d); free(arg); free(res); free(iw);
    return -1;
  }
  double* block = d;
  double *x[2], *P[2], *xp[2], *Pp[2], *F[2], *nu[2], *S[2];
  for (int j = 0; j < 2; ++j) {
    x[j] = d; d += m; P[j] = d; d += mm; xp[j] = d; d += m; Pp[j] = d; d += mm;
    F[j] = d; d += mm; nu[j] = d; d += n;
    S[j] = d; d += (size_t)n * n;
  }
  double *xm = d, *Pm = d + m, *diff = d + m + mm, *xs = d + 2 * m + mm;
  double *Ps = d + 3 * m + mm, *L = d + 3 * m + 2 * mm, *y = L + n * n, *nan_z = y + n;
  double *T = nan_z + n, *Q = T + mm, *Fm = Q + mm, *Pn_mix = Fm + mm, *Qj = Pn_mix + mm;
  double* zero = Qj + mm;                               /* m x m zeros: calloc'd */
  double* raw = zero + mm;                              /* the sparse outputs, 7 m x m */
  double* w = raw + 7 * mm;
  const long long size[7] = {m, (long long)mm, m, (long long)mm, (long long)mm, n,
                             (long long)n * n};
  for (int i = 0; i < n; ++i) nan_z[i] = NAN;
  for (long long i = 0; i < sz_arg; ++i) arg[i] = fixed[i];
  for (int j = 0; j < 2; ++j) {
    memcpy(x[j], x0, (size_t)m * sizeof(double));
    memcpy(P[j], P0, mm * sizeof(double));
  }
  double c[2] = {c0[0], c0[1]}, total = 0;
  int status = 0;
  for (long long k = 0; k < samples && !status; ++k) {
    double log_l[2];
    for (int j = 0; j < 2 && !status; ++j) {           /* each mode's update with z_k */
      arg[ports[IN_Z]] = z + k * n; arg[ports[IN_TAU]] = tau + k * n;
      arg[ports[IN_X]] = x[j]; arg[ports[IN_P]] = P[j]; arg[ports[IN_SIGMA]] = sigma[j];
      double* const update[7] = {xp[j], Pp[j], NULL, NULL, NULL, nu[j], S[j]};
      status = call(step, arg, res, iw, w, ports, sz_res, update, size, nonzeros, counts, raw);
      log_l[j] = log_gaussian(n, nu[j], S[j], L, y);
    }
    if (status) break;
    double u[2] = {c[0], c[1]};
    if (k > 0 && isfinite(log_l[0]) && isfinite(log_l[1])) {
      double top = log_l[0] > log_l[1] ? log_l[0] : log_l[1];
      double a = c[0] * exp(log_l[0] - top), b = c[1] * exp(log_l[1] - top);
      total -= top + log(a + b);
      u[0] = a / (a + b); u[1] = b / (a + b);
    }
    if (mu) mu[k] = u[1];
    mixture(m, u[0], u[1], xp[0], Pp[0], xp[1], Pp[1], xm, Pm, diff);
    if (x_post) memcpy(x_post + k * m, xm, (size_t)m * sizeof(double));
    if (P_post) store(m, Pm, P_post + k * mm);
    c[0] = u[0] * p[0] + u[1] * p[1];        /* p column-major: p[i + 2 j], i -> j */
    c[1] = u[0] * p[2] + u[1] * p[3];
    for (size_t i = 0; i < mm; ++i) Q[i] = 0;
    for (int j = 0; j < 2 && !status; ++j) {           /* each mode's prediction */
      double w0 = p[0 + 2 * j] * u[0] / c[j], w1 = p[1 + 2 * j] * u[1] / c[j];
      mixture(m, w0, w1, xp[0], Pp[0], xp[1], Pp[1], xs, Ps, diff);
      /* from P = 0: the mean, Phi and the noise Qj the prediction adds */
      arg[ports[IN_Z]] = nan_z; arg[ports[IN_TAU]] = tau + k * n;
      arg[ports[IN_X]] = xs; arg[ports[IN_P]] = zero; arg[ports[IN_SIGMA]] = sigma[j];
      double* const predict[7] = {NULL, NULL, x[j], Qj, F[j], NULL, NULL};
      status = call(step, arg, res, iw, w, ports, sz_res, predict, size, nonzeros, counts, raw);
      if (status) break;
      congruence(m, F[j], Ps, T, diff);              /* P- = F Ps F^T + Qj */
      for (size_t i = 0; i < mm; ++i) {
        T[i] += Qj[i];
        Q[i] += c[j] * Qj[i];
      }
      symmetric(m, T, P[j]);
    }
    if (status) break;
    for (size_t i = 0; i < mm; ++i) Fm[i] = c[0] * F[0][i] + c[1] * F[1][i];
    congruence(m, Fm, Pm, T, diff);
    for (size_t i = 0; i < mm; ++i) T[i] += Q[i];
    symmetric(m, T, Pn_mix);
    if (x_next)
      for (int i = 0; i < m; ++i) x_next[k * m + i] = c[0] * x[0][i] + c[1] * x[1][i];
    if (P_next) store(m, Pn_mix, P_next + k * mm);
    if (Phi) store(m, Fm, Phi + k * mm);
  }
  *nll = total;
  free(block); free(arg); free(res); free(iw);
  return status ? -abs(status) : 0;
}
