/* itogen's two-mode force filter (runtime/force/imm.py says what it computes; this is its
 * sample in C, for the modes' likelihood fit and the stream). Hand-written: the generated
 * force step is called through its pointer, four times a sample (each mode's update, then
 * each mode's prediction from its mixed start, the update skipped by non-finite encoders), or
 * its update and prediction generated apart (itogen_imm_halves), which do the same without
 * the step's products with a covariance of 0.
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

/* out = F A F^T (m x m, column-major; A symmetric): FA = F A column by column (FA(:, c) =
 * sum_k A(k, c) F(:, k)), then out(:, j) = sum_k F(j, k) FA(:, k) over F's nonzeros (Phi's
 * tau_ext rows are diagonal), its upper triangle: inner loops down columns, which the
 * compiler vectorises. FA: m x m scratch. */
static void congruence(int m, const double* F, const double* A, double* out, double* FA) {
  for (int c = 0; c < m; ++c) {
    double* t = FA + (size_t)c * m;
    for (int i = 0; i < m; ++i) t[i] = 0;
    for (int k = 0; k < m; ++k) {
      double a = A[k + (size_t)c * m];
      const double* f = F + (size_t)k * m;
      for (int i = 0; i < m; ++i) t[i] += a * f[i];
    }
  }
  for (int j = 0; j < m; ++j) {                       /* the upper triangle, then mirrored */
    double* o = out + (size_t)j * m;
    for (int i = 0; i <= j; ++i) o[i] = 0;
    for (int k = 0; k < m; ++k) {
      double v = F[j + (size_t)k * m];
      if (v == 0) continue;
      const double* t = FA + (size_t)k * m;
      for (int i = 0; i <= j; ++i) o[i] += v * t[i];
    }
    for (int i = 0; i < j; ++i) out[j + (size_t)i * m] = o[i];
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

struct itogen_imm {
  int n, m;
  itogen_casadi_fn step;
  int ports[ITOGEN_IMM_PORTS];
  const long long* nonzeros[7];
  long long counts[7], size[7], sz_res;
  const double** arg;
  double** res;
  long long* iw;
  double* block;              /* the one allocation of doubles, below */
  const double* sigma[2];
  double p[4], c0[2], c[2];
  double *x[2], *P[2], *xp[2], *Pp[2], *F[2], *nu[2], *S[2];
  double *xm, *Pm, *diff, *xs, *Ps, *L, *y, *nan_z, *T, *Q, *Fm, *Pn, *xn, *Qj, *zero, *FA;
  double *raw, *w;
  long long count;
  /* the halves (itogen_imm_halves), or NULL */
  itogen_casadi_fn update, predict;
  int uports[7], pports[6];
  const double **uarg, **parg;
  double **ures, **pres;
  long long* hiw;
  double* hw;
};

itogen_imm* itogen_imm_new(int n, int m, itogen_casadi_fn step,
                           const int ports[ITOGEN_IMM_PORTS],
                           const long long* const nonzeros[7], const long long counts[7],
                           long long sz_arg, long long sz_res, long long sz_iw, long long sz_w,
                           const double* const* fixed, const double* const sigma[2],
                           const double p[4], const double c0[2]) {
  size_t mm = (size_t)m * m;
  /* per mode: prior x, P; posterior x, P; Phi; nu, S. Then the mixtures and scratch. */
  size_t doubles = 2 * (2 * m + 3 * mm + n + (size_t)n * n) + 4 * m + 2 * mm + n + n * n + n
                   + 7 * mm + 7 * mm + (size_t)(sz_w > 0 ? sz_w : 1);
  itogen_imm* f = calloc(1, sizeof *f);
  double* d = f ? calloc(doubles, sizeof(double)) : NULL;
  const double** arg = f ? calloc((size_t)(sz_arg > 0 ? sz_arg : 1), sizeof *arg) : NULL;
  double** res = f ? calloc((size_t)(sz_res > 0 ? sz_res : 1), sizeof *res) : NULL;
  long long* iw = f ? calloc((size_t)(sz_iw > 0 ? sz_iw : 1), sizeof *iw) : NULL;
  if (!f || !d || !arg || !res || !iw) {
    free(d); free(arg); free(res); free(iw); free(f);
    return NULL;
  }
  f->n = n; f->m = m; f->step = step; f->sz_res = sz_res;
  memcpy(f->ports, ports, sizeof f->ports);
  for (int o = 0; o < 7; ++o) {
    f->nonzeros[o] = nonzeros ? nonzeros[o] : NULL;
    f->counts[o] = counts ? counts[o] : 0;
  }
  f->size[0] = m; f->size[1] = (long long)mm; f->size[2] = m; f->size[3] = (long long)mm;
  f->size[4] = (long long)mm; f->size[5] = n; f->size[6] = (long long)n * n;
  f->arg = arg; f->res = res; f->iw = iw; f->block = d;
  for (long long i = 0; i < sz_arg; ++i) arg[i] = fixed[i];
  f->sigma[0] = sigma[0]; f->sigma[1] = sigma[1];
  memcpy(f->p, p, sizeof f->p);
  f->c0[0] = c0[0]; f->c0[1] = c0[1];
  for (int j = 0; j < 2; ++j) {
    f->x[j] = d; d += m; f->P[j] = d; d += mm; f->xp[j] = d; d += m; f->Pp[j] = d; d += mm;
    f->F[j] = d; d += mm; f->nu[j] = d; d += n;
    f->S[j] = d; d += (size_t)n * n;
  }
  f->xm = d; d += m; f->Pm = d; d += mm; f->diff = d; d += m; f->xs = d; d += m;
  f->xn = d; d += m; f->Ps = d; d += mm;
  f->L = d; d += (size_t)n * n; f->y = d; d += n; f->nan_z = d; d += n;
  f->T = d; d += mm; f->Q = d; d += mm; f->Fm = d; d += mm; f->Pn = d; d += mm;
  f->Qj = d; d += mm; f->zero = d; d += mm;           /* m x m zeros: calloc'd */
  f->FA = d; d += mm;
  f->raw = d; d += 7 * mm;                            /* the sparse outputs */
  f->w = d;
  for (int i = 0; i < n; ++i) f->nan_z[i] = NAN;
  return f;
}

void itogen_imm_start(itogen_imm* f, const double* x0, const double* P0) {
  for (int j = 0; j < 2; ++j) {
    memcpy(f->x[j], x0, (size_t)f->m * sizeof(double));
    memcpy(f->P[j], P0, (size_t)f->m * f->m * sizeof(double));
  }
  f->c[0] = f->c0[0]; f->c[1] = f->c0[1];
  f->count = 0;
}

void itogen_imm_free(itogen_imm* f) {
  if (!f) return;
  free(f->uarg); free(f->parg); free(f->ures); free(f->pres); free(f->hiw); free(f->hw);
  free(f->block); free(f->arg); free(f->res); free(f->iw); free(f);
}

int itogen_imm_halves(itogen_imm* f, itogen_casadi_fn update, const int update_ports[7],
                      const long long update_sizes[4], const double* const* update_fixed,
                      itogen_casadi_fn predict, const int predict_ports[6],
                      const long long predict_sizes[4], const double* const* predict_fixed) {
  long long u_arg = update_sizes[0], p_arg = predict_sizes[0];
  long long u_res = update_sizes[1], p_res = predict_sizes[1];
  long long iw = update_sizes[2] > predict_sizes[2] ? update_sizes[2] : predict_sizes[2];
  long long w = update_sizes[3] > predict_sizes[3] ? update_sizes[3] : predict_sizes[3];
  const double** uarg = calloc((size_t)(u_arg > 0 ? u_arg : 1), sizeof *uarg);
  const double** parg = calloc((size_t)(p_arg > 0 ? p_arg : 1), sizeof *parg);
  double** ures = calloc((size_t)(u_res > 0 ? u_res : 1), sizeof *ures);
  double** pres = calloc((size_t)(p_res > 0 ? p_res : 1), sizeof *pres);
  long long* hiw = calloc((size_t)(iw > 0 ? iw : 1), sizeof *hiw);
  double* hw = calloc((size_t)(w > 0 ? w : 1), sizeof *hw);
  if (!uarg || !parg || !ures || !pres || !hiw || !hw) {
    free(uarg); free(parg); free(ures); free(pres); free(hiw); free(hw);
    return -1;
  }
  free(f->uarg); free(f->parg); free(f->ures); free(f->pres); free(f->hiw); free(f->hw);
  for (long long i = 0; i < u_arg; ++i) uarg[i] = update_fixed[i];
  for (long long i = 0; i < p_arg; ++i) parg[i] = predict_fixed[i];
  f->uarg = uarg; f->parg = parg; f->ures = ures; f->pres = pres; f->hiw = hiw; f->hw = hw;
  f->update = update; f->predict = predict;
  memcpy(f->uports, update_ports, sizeof f->uports);
  memcpy(f->pports, predict_ports, sizeof f->pports);
  return 0;
}

/* Mode j's update with z by the update half: xp, Pp, nu, S. */
static int half_update(itogen_imm* f, int j, const double* z) {
  const int* q = f->uports;
  f->uarg[q[0]] = z; f->uarg[q[1]] = f->x[j]; f->uarg[q[2]] = f->P[j];
  f->ures[q[3]] = f->xp[j]; f->ures[q[4]] = f->Pp[j];
  f->ures[q[5]] = f->nu[j]; f->ures[q[6]] = f->S[j];
  return f->update(f->uarg, f->ures, f->hiw, f->hw, 0);
}

/* Mode j's prediction from xs by the prediction half: x, F, Qj. */
static int half_predict(itogen_imm* f, int j, const double* tau) {
  const int* q = f->pports;
  f->parg[q[0]] = f->xs; f->parg[q[1]] = tau; f->parg[q[2]] = f->sigma[j];
  f->pres[q[3]] = f->x[j]; f->pres[q[4]] = f->F[j]; f->pres[q[5]] = f->Qj;
  return f->predict(f->parg, f->pres, f->hiw, f->hw, 0);
}

int itogen_imm_sample(itogen_imm* f, const double* z, const double* tau, double* nll,
                      double* mu, itogen_imm_mixture* out) {
  int n = f->n, m = f->m, status = 0;
  size_t mm = (size_t)m * m;
  const int* ports = f->ports;
  const double** arg = f->arg;
  double log_l[2];
  for (int j = 0; j < 2 && !status; ++j) {           /* each mode's update with z */
    if (f->update) {
      status = half_update(f, j, z);
      log_l[j] = log_gaussian(n, f->nu[j], f->S[j], f->L, f->y);
      continue;
    }
    arg[ports[IN_Z]] = z; arg[ports[IN_TAU]] = tau;
    arg[ports[IN_X]] = f->x[j]; arg[ports[IN_P]] = f->P[j]; arg[ports[IN_SIGMA]] = f->sigma[j];
    double* const update[7] = {f->xp[j], f->Pp[j], NULL, NULL, NULL, f->nu[j], f->S[j]};
    status = call(f->step, arg, f->res, f->iw, f->w, ports, f->sz_res, update, f->size,
                  f->nonzeros, f->counts, f->raw);
    log_l[j] = log_gaussian(n, f->nu[j], f->S[j], f->L, f->y);
  }
  if (status) return -abs(status);
  double *c = f->c, u[2] = {c[0], c[1]};
  *nll = 0;
  if (f->count > 0 && isfinite(log_l[0]) && isfinite(log_l[1])) {
    double top = log_l[0] > log_l[1] ? log_l[0] : log_l[1];
    double a = c[0] * exp(log_l[0] - top), b = c[1] * exp(log_l[1] - top);
    *nll = -(top + log(a + b));
    u[0] = a / (a + b); u[1] = b / (a + b);
  }
  *mu = u[1];
  mixture(m, u[0], u[1], f->xp[0], f->Pp[0], f->xp[1], f->Pp[1], f->xm, f->Pm, f->diff);
  const double* p = f->p;                             /* column-major: p[i + 2 j], i -> j */
  c[0] = u[0] * p[0] + u[1] * p[1];
  c[1] = u[0] * p[2] + u[1] * p[3];
  for (size_t i = 0; i < mm; ++i) f->Q[i] = 0;
  for (int j = 0; j < 2 && !status; ++j) {           /* each mode's prediction */
    double w0 = p[0 + 2 * j] * u[0] / c[j], w1 = p[1 + 2 * j] * u[1] / c[j];
    mixture(m, w0, w1, f->xp[0], f->Pp[0], f->xp[1], f->Pp[1], f->xs, f->Ps, f->diff);
    if (f->predict) {
      status = half_predict(f, j, tau);
    } else {  /* the step from P = 0: the mean, Phi and the noise Qj the prediction adds */
      arg[ports[IN_Z]] = f->nan_z; arg[ports[IN_TAU]] = tau;
      arg[ports[IN_X]] = f->xs; arg[ports[IN_P]] = f->zero; arg[ports[IN_SIGMA]] = f->sigma[j];
      double* const predict[7] = {NULL, NULL, f->x[j], f->Qj, f->F[j], NULL, NULL};
      status = call(f->step, arg, f->res, f->iw, f->w, ports, f->sz_res, predict, f->size,
                    f->nonzeros, f->counts, f->raw);
    }
    if (status) break;
    congruence(m, f->F[j], f->Ps, f->T, f->FA);       /* P- = F Ps F^T + Qj */
    for (size_t i = 0; i < mm; ++i) {
      f->T[i] += f->Qj[i];
      f->Q[i] += c[j] * f->Qj[i];
    }
    symmetric(m, f->T, f->P[j]);
  }
  if (status) return -abs(status);
  f->count += 1;
  if (!out) return 0;
  for (size_t i = 0; i < mm; ++i) f->Fm[i] = c[0] * f->F[0][i] + c[1] * f->F[1][i];
  congruence(m, f->Fm, f->Pm, f->T, f->FA);
  for (size_t i = 0; i < mm; ++i) f->T[i] += f->Q[i];
  symmetric(m, f->T, f->Pn);
  for (int i = 0; i < m; ++i) f->xn[i] = c[0] * f->x[0][i] + c[1] * f->x[1][i];
  out->x_post = f->xm; out->P_post = f->Pm; out->x_next = f->xn; out->P_next = f->Pn;
  out->Phi = f->Fm;
  return 0;
}

int itogen_imm_run(itogen_imm* f, const double* x0, const double* P0, long long samples,
                   const double* z, const double* tau, double* nll, double* mu, double* x_post,
                   double* P_post, double* x_next, double* P_next, double* Phi) {
  int n = f->n, m = f->m, status = 0;
  size_t mm = (size_t)m * m;
  int wanted = x_post || P_post || x_next || P_next || Phi;
  double total = 0, one, prob;
  itogen_imm_mixture out;
  itogen_imm_start(f, x0, P0);
  for (long long k = 0; k < samples && !status; ++k) {
    status = itogen_imm_sample(f, z + k * n, tau + k * n, &one, &prob, wanted ? &out : NULL);
    if (status) break;
    total += one;
    if (mu) mu[k] = prob;
    if (x_post) memcpy(x_post + k * m, out.x_post, (size_t)m * sizeof(double));
    if (P_post) store(m, out.P_post, P_post + k * mm);
    if (x_next) memcpy(x_next + k * m, out.x_next, (size_t)m * sizeof(double));
    if (P_next) store(m, out.P_next, P_next + k * mm);
    if (Phi) store(m, out.Phi, Phi + k * mm);
  }
  *nll = total;
  return status;
}
