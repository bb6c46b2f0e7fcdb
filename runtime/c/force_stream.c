/* itogen's force observer, one sample at a time (force_stream.h). Hand-written: the generated
 * EKF step is called through its pointer; the lag's recursion is dense loops over the lagged
 * samples, written so that the compiler vectorises their inner loops. */
#include "force_stream.h"

#include "force_imm.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

enum { IN_Z, IN_TAU, IN_X, IN_P, OUT_X_POST, OUT_P_POST, OUT_X_NEXT, OUT_P_NEXT, OUT_PHI,
       OUT_NU, OUT_S, OUT_SKIPPED };

struct itogen_force_stream {
  int n, m, lag;
  itogen_casadi_fn step;
  long long sz_arg, sz_res, sz_iw, sz_w;     /* the step's work sizes */
  int ports[ITOGEN_FORCE_PORTS];
  const double** arg;
  double** res;
  long long* iw;
  double* w;
  double threshold, sigma_q, sigma_f0;
  double* floor2;             /* n: the floor's squares */
  double* dead;               /* n: the chi-square test's dead zone (0: none) */
  double* scale;              /* n: each sigma's scale in the band (1: the filter's) */
  double *x[2], *P[2];        /* the prior of the next sample, and the step's next one */
  double* Phi[2];             /* the last prediction's transition, and the step's next one */
  int cur, phi;
  double *x_post, *P_post, *nu, *S, *skipped;
  long long count;            /* samples fed */
  /* The lag's slots, slot-minor so that every loop runs over all of them at once: row
   * r = i * lag + slot of a (n * lag), of Pa ((i * n + j) * lag + slot) and of each of X's m
   * columns (column c at X + c * n * lag: cov(a_i, x_c)). */
  double *a, *Pa, *X;
  long long* index;           /* each slot's sample, -1 where empty */
  double *Y, *G, *Sinv, *chol, *cov, *y;   /* scratch: Y m x (n lag), G n x (n lag) */
  double *held_a, *held_Pa;                /* a slot's estimate, gathered */
  /* Two modes (itogen_force_stream_modes): the filter, and the lag in the RTS smoother's
   * terms: each slot's estimate a and covariance Pa (as above) from the data up to the newest
   * sample, and R, the product of the RTS gains since the slot's sample (its tau_ext rows:
   * n x m, column-major, slot-minor as X). */
  itogen_imm* imm;
  double* imm_block;          /* the two modes' one allocation of doubles */
  double* R;
  double *last_x, *last_P, *last_xn, *last_Pn, *last_Phi;   /* the newest sample's mixture */
  double *C, *Gm, *D, *cholm, *b, *RD, *Rn;                  /* scratch */
};

/* L with L L^T = A (n x n, column-major; L's lower triangle, column-major); 0 where A is not
 * positive definite. */
static int cholesky(int n, const double* A, double* L) {
  for (int j = 0; j < n; ++j) {           /* column j from the columns before it */
    double* l = L + (size_t)j * n;
    for (int i = 0; i < j; ++i) l[i] = 0;
    for (int i = j; i < n; ++i) l[i] = A[i + (size_t)j * n];
    for (int k = 0; k < j; ++k) {
      double v = L[j + (size_t)k * n];
      const double* lk = L + (size_t)k * n;
      for (int i = j; i < n; ++i) l[i] -= v * lk[i];
    }
    if (!(l[j] > 0)) return 0;
    double d = sqrt(l[j]);
    l[j] = d;
    for (int i = j + 1; i < n; ++i) l[i] /= d;
  }
  return 1;
}

/* y = L^-1 b, in place. */
static void forward(int n, const double* L, double* y) {
  for (int i = 0; i < n; ++i) {
    double v = y[i];
    for (int k = 0; k < i; ++k) v -= L[i + k * n] * y[k];
    y[i] = v / L[i + i * n];
  }
}

/* y = L^-T y, in place. */
static void backward(int n, const double* L, double* y) {
  for (int i = n - 1; i >= 0; --i) {
    double v = y[i];
    for (int k = i + 1; k < n; ++k) v -= L[k + i * n] * y[k];
    y[i] = v / L[i + i * n];
  }
}

itogen_force_stream* itogen_force_stream_new(int n, int lag, itogen_casadi_fn step,
                                             const int ports[ITOGEN_FORCE_PORTS],
                                             long long sz_arg, long long sz_res,
                                             long long sz_iw, long long sz_w,
                                             const double* const* fixed, const double* floor,
                                             double threshold, double sigma_q,
                                             double sigma_f0) {
  if (n < 1 || n > ITOGEN_FORCE_MAX_JOINTS || lag < 0 || !step || sz_arg < 4 || sz_res < 8)
    return NULL;
  int m = 3 * n, slots = lag > 0 ? lag : 1;
  size_t doubles = 3u * n + 2u * m + 2u * m * m + 2u * m * m + m + m * m + n + n * n + 1
                   + (size_t)slots * (n + n * n + n * m) + (size_t)slots * n * (m + n)
                   + 3u * n * n + n + n + n * n + (size_t)sz_w + m + n * n;
  itogen_force_stream* s = calloc(1, sizeof *s);
  double* d = s ? calloc(doubles, sizeof(double)) : NULL;
  const double** arg = s ? calloc((size_t)sz_arg, sizeof *arg) : NULL;
  double** res = s ? calloc((size_t)sz_res, sizeof *res) : NULL;
  long long* iw = s ? calloc((size_t)(sz_iw > 0 ? sz_iw : 1), sizeof *iw) : NULL;
  long long* index = s ? calloc((size_t)slots, sizeof *index) : NULL;
  if (!s || !d || !arg || !res || !iw || !index) {
    free(d); free(arg); free(res); free(iw); free(index); free(s);
    return NULL;
  }
  s->n = n; s->m = m; s->lag = lag; s->step = step;
  s->sz_arg = sz_arg; s->sz_res = sz_res; s->sz_iw = sz_iw; s->sz_w = sz_w;
  memcpy(s->ports, ports, sizeof s->ports);
  s->arg = arg; s->res = res; s->iw = iw; s->index = index;
  for (long long i = 0; i < sz_arg; ++i) arg[i] = fixed[i];
  s->threshold = threshold; s->sigma_q = sigma_q; s->sigma_f0 = sigma_f0;
  s->floor2 = d; d += n;
  for (int i = 0; i < n; ++i) s->floor2[i] = floor[i] * floor[i];
  s->dead = d; d += n;                                  /* zeros: calloc'd */
  s->scale = d; d += n;
  for (int i = 0; i < n; ++i) s->scale[i] = 1;
  s->x[0] = d; d += m; s->x[1] = d; d += m;
  s->P[0] = d; d += m * m; s->P[1] = d; d += m * m;
  s->Phi[0] = d; d += m * m; s->Phi[1] = d; d += m * m;
  s->x_post = d; d += m; s->P_post = d; d += m * m;
  s->nu = d; d += n; s->S = d; d += n * n; s->skipped = d; d += 1;
  s->a = d; d += (size_t)slots * n;
  s->Pa = d; d += (size_t)slots * n * n;
  s->X = d; d += (size_t)slots * n * m;
  s->Y = d; d += (size_t)slots * n * m + m; s->G = d; d += (size_t)slots * n * n + n * n;
  s->Sinv = d; d += n * n; s->chol = d; d += n * n; s->cov = d; d += n * n; s->y = d; d += n;
  s->held_a = d; d += n; s->held_Pa = d; d += n * n;
  s->w = d;
  itogen_force_stream_reset(s);
  return s;
}

void itogen_force_stream_reset(itogen_force_stream* s) {
  s->count = 0; s->cur = 0; s->phi = 0;
  for (int k = 0; k < (s->lag > 0 ? s->lag : 1); ++k) s->index[k] = -1;
}

void itogen_force_stream_dead_zone(itogen_force_stream* s, const double* dead_zone) {
  for (int i = 0; i < s->n; ++i) s->dead[i] = dead_zone ? dead_zone[i] : 0;
}

void itogen_force_stream_band_scale(itogen_force_stream* s, const double* scale) {
  for (int i = 0; i < s->n; ++i) s->scale[i] = scale ? scale[i] : 1;
}

void itogen_force_stream_free(itogen_force_stream* s) {
  if (!s) return;
  free(s->floor2);            /* the start of the one block of doubles */
  free(s->imm_block);
  itogen_imm_free(s->imm);
  free(s->arg); free(s->res); free(s->iw); free(s->index); free(s);
}

/* The estimate of tau_ext with covariance Pa (n x n) + diag(floor^2): sigma (scaled by the
 * band's scale), and the chi-square test of tau_ext beyond the dead zone (each entry moved
 * towards 0 by it) on that covariance. */
static void estimate(itogen_force_stream* s, const double* a, const double* Pa,
                     double* tau_ext, double* sigma, double* chi2, int* contact) {
  int n = s->n;
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) s->cov[i + j * n] = Pa[i * n + j] + (i == j ? s->floor2[i] : 0);
  double d = NAN;
  for (int i = 0; i < n; ++i) {
    tau_ext[i] = a[i];
    sigma[i] = s->scale[i] * sqrt(s->cov[i + i * n]);
    double z = s->dead[i];
    s->y[i] = a[i] > z ? a[i] - z : (a[i] < -z ? a[i] + z : 0);
  }
  if (cholesky(n, s->cov, s->chol)) {
    forward(n, s->chol, s->y);
    d = 0;
    for (int i = 0; i < n; ++i) d += s->y[i] * s->y[i];
  }
  *chi2 = d;
  *contact = d > s->threshold;
}

/* y[r] += sum_k coef[k] * col[k][r] over r < rows, four columns a pass (a quarter of the loads
 * and stores of one at a time). */
static void accumulate(double* y, int rows, const double* coef, const double* const* col,
                       int count) {
  int k = 0;
  for (; k + 4 <= count; k += 4) {
    double p0 = coef[k], p1 = coef[k + 1], p2 = coef[k + 2], p3 = coef[k + 3];
    const double *x0 = col[k], *x1 = col[k + 1], *x2 = col[k + 2], *x3 = col[k + 3];
    for (int r = 0; r < rows; ++r)
      y[r] += ((p0 * x0[r] + p1 * x1[r]) + p2 * x2[r]) + p3 * x3[r];
  }
  if (count - k == 3) {
    double p0 = coef[k], p1 = coef[k + 1], p2 = coef[k + 2];
    const double *x0 = col[k], *x1 = col[k + 1], *x2 = col[k + 2];
    for (int r = 0; r < rows; ++r) y[r] += (p0 * x0[r] + p1 * x1[r]) + p2 * x2[r];
  } else if (count - k == 2) {
    double p0 = coef[k], p1 = coef[k + 1];
    const double *x0 = col[k], *x1 = col[k + 1];
    for (int r = 0; r < rows; ++r) y[r] += p0 * x0[r] + p1 * x1[r];
  } else if (count - k == 1) {
    double p0 = coef[k];
    const double* x0 = col[k];
    for (int r = 0; r < rows; ++r) y[r] += p0 * x0[r];
  }
}

/* Every slot, by the update of the new sample: Y = X Phi^T; unless skipped, G = Y H^T S^-1,
 * a += G nu, Pa -= G (Y H^T)^T, X = Y - G H P-. Phi's and P-'s exact zeros are skipped (Phi's
 * tau_ext rows are diagonal). */
static void lag_update(itogen_force_stream* s, const double* Phi, const double* P_prior,
                       int skipped) {
  int n = s->n, m = s->m, L = s->lag, R = n * L;
  if (!skipped) {             /* S^-1, column by column from S's Cholesky factor */
    if (!cholesky(n, s->S, s->chol)) skipped = 1;
    else
      for (int j = 0; j < n; ++j) {
        double* col = s->Sinv + j * n;
        for (int i = 0; i < n; ++i) col[i] = i == j;
        forward(n, s->chol, col);
        backward(n, s->chol, col);
      }
  }
  double *X = s->X, *Y = s->Y, *G = s->G;
  double coef[3 * ITOGEN_FORCE_MAX_JOINTS];
  const double* col[3 * ITOGEN_FORCE_MAX_JOINTS];
  for (int c = 0; c < m; ++c) {            /* Y(:, c) = sum_d Phi(c, d) X(:, d) */
    int count = 0;                          /* over Phi's nonzeros in row c */
    for (int d = 0; d < m; ++d)
      if (Phi[c + d * m] != 0) {
        coef[count] = Phi[c + d * m];
        col[count++] = X + (size_t)d * R;
      }
    double* y = Y + (size_t)c * R;
    for (int r = 0; r < R; ++r) y[r] = 0;
    accumulate(y, R, coef, col, count);
  }
  s->X = Y;                                /* X = Y (less G H P- below, unless skipped): */
  s->Y = X;                                /* the two swap, Y's old block the next scratch */
  if (skipped) return;
  for (int k = 0; k < n; ++k) col[k] = Y + (size_t)k * R;
  for (int j = 0; j < n; ++j) {            /* G(:, j) = sum_k Y(:, k) Sinv(k, j) */
    double* g = G + (size_t)j * R;
    for (int r = 0; r < R; ++r) g[r] = 0;
    accumulate(g, R, s->Sinv + j * n, col, n);
  }
  for (int j = 0; j < n; ++j) {            /* a += G nu */
    const double* g = G + (size_t)j * R;
    for (int r = 0; r < R; ++r) s->a[r] += s->nu[j] * g[r];
  }
  for (int i = 0; i < n; ++i)              /* Pa(i, j) -= sum_k G(i, k) Y(j, k), every slot */
    for (int j = i; j < n; ++j) {           /* (its upper triangle, then mirrored) */
      double* p = s->Pa + (size_t)(i * n + j) * L;
      int k = 0;
      for (; k + 2 <= n; k += 2) {
        const double *g0 = G + (size_t)k * R + i * L, *g1 = g0 + R;
        const double *y0 = Y + (size_t)k * R + j * L, *y1 = y0 + R;
        for (int t = 0; t < L; ++t) p[t] -= g0[t] * y0[t] + g1[t] * y1[t];
      }
      for (; k < n; ++k) {
        const double *g0 = G + (size_t)k * R + i * L, *y0 = Y + (size_t)k * R + j * L;
        for (int t = 0; t < L; ++t) p[t] -= g0[t] * y0[t];
      }
      if (j > i) memcpy(s->Pa + (size_t)(j * n + i) * L, p, sizeof(double) * (size_t)L);
    }
  for (int k = 0; k < n; ++k) col[k] = G + (size_t)k * R;
  for (int c = 0; c < m; ++c) {            /* X(:, c) = Y(:, c) - sum_k G(:, k) P-(k, c) */
    for (int k = 0; k < n; ++k) coef[k] = -P_prior[k + c * m];
    accumulate(Y + (size_t)c * R, R, coef, col, n);
  }
}

/* Slot `slot`'s a and Pa (row-major) into out_a, out_Pa. */
static void slot_of(const itogen_force_stream* s, int slot, double* out_a, double* out_Pa) {
  int n = s->n, L = s->lag;
  for (int i = 0; i < n; ++i) {
    out_a[i] = s->a[i * L + slot];
    for (int j = 0; j < n; ++j) out_Pa[i * n + j] = s->Pa[(size_t)(i * n + j) * L + slot];
  }
}

/* The first sample's x and P (m, m x m): q from the encoders, qdot unknown, tau_ext 0. */
static void start(const itogen_force_stream* s, const double* z, double* x, double* P) {
  int n = s->n, m = s->m;
  memset(x, 0, sizeof(double) * (size_t)m);
  memset(P, 0, sizeof(double) * (size_t)(m * m));
  for (int i = 0; i < n; ++i) {
    x[i] = z[i];
    P[i + i * m] = s->sigma_q * s->sigma_q;
    P[(n + i) + (n + i) * m] = 1.0;
    P[(2 * n + i) + (2 * n + i) * m] = s->sigma_f0 * s->sigma_f0;
  }
}

int itogen_force_stream_modes(itogen_force_stream* s, int sigma_port,
                              const double* sigma_free, const double* sigma_contact,
                              const double p[4], const double c0[2]) {
  int n = s->n, m = s->m, slots = s->lag > 0 ? s->lag : 1;
  size_t mm = (size_t)m * m;
  const int* q = s->ports;
  const int ports[ITOGEN_IMM_PORTS] = {q[0], q[1], q[2], q[3], sigma_port, q[4], q[5], q[6],
                                       q[7], q[8], q[9], q[10]};
  const double* sigma[2] = {sigma_free, sigma_contact};
  itogen_imm* imm = itogen_imm_new(n, m, s->step, ports, NULL, NULL, s->sz_arg, s->sz_res,
                                   s->sz_iw, s->sz_w, s->arg, sigma, p, c0);
  size_t doubles = (size_t)slots * 3u * n * m + 2u * m + 3 * mm + 4 * mm + m;
  double* d = imm ? calloc(doubles, sizeof(double)) : NULL;
  if (!d) {
    itogen_imm_free(imm);
    return -1;
  }
  itogen_imm_free(s->imm);
  free(s->imm_block);
  s->imm = imm;
  s->imm_block = d;
  s->R = d; d += (size_t)slots * n * m;
  s->last_x = d; d += m; s->last_P = d; d += mm; s->last_xn = d; d += m;
  s->last_Pn = d; d += mm; s->last_Phi = d; d += mm;
  s->C = d; d += mm; s->Gm = d; d += mm; s->D = d; d += mm; s->cholm = d; d += mm;
  s->b = d; d += m; s->RD = d; d += (size_t)slots * n * m; s->Rn = d;
  itogen_force_stream_reset(s);
  return 0;
}

itogen_imm* itogen_force_stream_imm(itogen_force_stream* s) { return s->imm; }

/* The two modes' lag at a new sample: with the RTS gain C = P+ Phi^T (P-)^-1 of the sample
 * before it (last_*: that sample's posterior, and its prediction of this one), each slot's
 * R = R C, then a += R (x+ - x-) and Pa += R (P+ - P-) R^T with this sample's posterior
 * (x_post, P_post) and prediction (last_xn, last_Pn). The backward recursion of
 * runtime/force/smoother.py's fixed_lag, unrolled forwards: a slot's estimate is its
 * sample's posterior plus, for each sample since, the RTS product of the gains to it times
 * that sample's update. Every slot at once, slot-minor, so that the inner loops run over all
 * of them. 0 where P- is not positive. */
static int imm_lag_update(itogen_force_stream* s, const double* x_post, const double* P_post) {
  int n = s->n, m = s->m, L = s->lag, rows = n * L;
  const double *Pp = s->last_P, *Pn = s->last_Pn, *F = s->last_Phi;
  double *H = s->Gm, *C = s->C, *D = s->D, *Lc = s->cholm;
  itogen_gemm(m, m, m, Pp, m, F, m, 1, H, m, 0);          /* H = P+ Phi^T */
  if (!cholesky(m, Pn, Lc)) return 0;
  /* C = H (P-)^-1: C^T = (P-)^-1 H^T, whose rows are C's columns, solved a row at a time
   * (row i of C^T is column i of C: contiguous) by L, then by L^T, four rows a pass. */
  double coef[3 * ITOGEN_FORCE_MAX_JOINTS] = {0};
  const double* col[3 * ITOGEN_FORCE_MAX_JOINTS] = {NULL};
  memcpy(C, H, sizeof(double) * (size_t)m * m);
  for (int i = 0; i < m; ++i) {
    double* ci = C + (size_t)i * m;
    for (int k = 0; k < i; ++k) {
      coef[k] = -Lc[i + (size_t)k * m];
      col[k] = C + (size_t)k * m;
    }
    accumulate(ci, m, coef, col, i);
    double d = 1 / Lc[i + (size_t)i * m];
    for (int c = 0; c < m; ++c) ci[c] *= d;
  }
  for (int i = m - 1; i >= 0; --i) {
    double* ci = C + (size_t)i * m;
    for (int k = i + 1; k < m; ++k) {
      coef[k - i - 1] = -Lc[k + (size_t)i * m];
      col[k - i - 1] = C + (size_t)k * m;
    }
    accumulate(ci, m, coef, col, m - 1 - i);
    double d = 1 / Lc[i + (size_t)i * m];
    for (int c = 0; c < m; ++c) ci[c] *= d;
  }
  for (int i = 0; i < m; ++i) s->b[i] = x_post[i] - s->last_xn[i];   /* b = x+ - x- */
  for (int j = 0; j < m; ++j)                  /* D = P+ - P-, symmetrised */
    for (int i = 0; i <= j; ++i)
      D[i + j * m] = D[j + i * m] = ((P_post[i + j * m] + P_post[j + i * m])
                                     - (Pn[i + j * m] + Pn[j + i * m])) / 2;
  double *R = s->Rn, *RD = s->RD;
  itogen_gemm(rows, m, m, s->R, rows, C, 1, m, R, rows, 0);        /* R = R C */
  s->Rn = s->R;
  s->R = R;
  itogen_gemm(rows, 1, m, R, rows, s->b, 1, m, s->a, rows, 1);     /* a += R b */
  itogen_gemm(rows, m, m, R, rows, D, 1, m, RD, rows, 0);          /* RD = R D */
  for (int i = 0; i < n; ++i)                  /* Pa(i, j) += sum_c RD(i, c) R(j, c) */
    for (int j = i; j < n; ++j) {
      double* p = s->Pa + (size_t)(i * n + j) * L;
      for (int t0 = 0; t0 < L; t0 += 8) {      /* eight slots a pass, their sums in registers */
        int T = L - t0 < 8 ? L - t0 : 8;
        double acc[8] = {0};
        const double *x = RD + i * L + t0, *y = R + j * L + t0;
        if (T == 8)
          for (int c = 0; c < m; ++c, x += rows, y += rows)
            for (int t = 0; t < 8; ++t) acc[t] += x[t] * y[t];
        else
          for (int c = 0; c < m; ++c, x += rows, y += rows)
            for (int t = 0; t < T; ++t) acc[t] += x[t] * y[t];
        for (int t = 0; t < T; ++t) p[t0 + t] += acc[t];
      }
      if (j > i) memcpy(s->Pa + (size_t)(j * n + i) * L, p, sizeof(double) * (size_t)L);
    }
  return 1;
}

/* A sample of the two-mode stream (itogen_force_stream_step's contract). */
static int imm_step(itogen_force_stream* s, const double* z, const double* tau,
                    long long* sample, double* tau_ext, double* sigma, double* chi2,
                    int* contact) {
  int n = s->n, m = s->m, L = s->lag, found = 0;
  size_t mm = (size_t)m * m;
  if (s->count == 0) {
    start(s, z, s->x[0], s->P[0]);
    itogen_imm_start(s->imm, s->x[0], s->P[0]);
  }
  double nll, mu;
  itogen_imm_mixture out;
  int status = itogen_imm_sample(s->imm, z, tau, &nll, &mu, &out);
  if (status) return status;
  if (L > 0 && s->count > 0 && !imm_lag_update(s, out.x_post, out.P_post)) return -1;
  memcpy(s->last_x, out.x_post, sizeof(double) * (size_t)m);
  memcpy(s->last_P, out.P_post, sizeof(double) * mm);
  memcpy(s->last_xn, out.x_next, sizeof(double) * (size_t)m);
  memcpy(s->last_Pn, out.P_next, sizeof(double) * mm);
  memcpy(s->last_Phi, out.Phi, sizeof(double) * mm);
  if (L == 0) {               /* the filter's own: the posterior's tau_ext block */
    for (int i = 0; i < n; ++i) {
      s->held_a[i] = out.x_post[2 * n + i];
      for (int j = 0; j < n; ++j)
        s->held_Pa[i * n + j] = out.P_post[(2 * n + i) + (2 * n + j) * m];
    }
    *sample = s->count;
    estimate(s, s->held_a, s->held_Pa, tau_ext, sigma, chi2, contact);
    found = 1;
  } else {
    int slot = (int)(s->count % L);
    if (s->index[slot] >= 0) {
      *sample = s->index[slot];
      slot_of(s, slot, s->held_a, s->held_Pa);
      estimate(s, s->held_a, s->held_Pa, tau_ext, sigma, chi2, contact);
      found = 1;
    }
    for (int i = 0; i < n; ++i) {              /* the posterior's tau_ext block; R = E */
      int r = 2 * n + i;
      s->a[i * L + slot] = out.x_post[r];
      for (int j = 0; j < n; ++j)
        s->Pa[(size_t)(i * n + j) * L + slot] = out.P_post[r + (2 * n + j) * m];
      for (int c = 0; c < m; ++c) s->R[(size_t)c * n * L + i * L + slot] = c == r;
    }
    s->index[slot] = s->count;
  }
  s->count += 1;
  return found;
}

int itogen_force_stream_step(itogen_force_stream* s, const double* z, const double* tau,
                             long long* sample, double* tau_ext, double* sigma, double* chi2,
                             int* contact) {
  int n = s->n, m = s->m, cur = s->cur, next = 1 - cur;
  const int* p = s->ports;
  if (s->imm) return imm_step(s, z, tau, sample, tau_ext, sigma, chi2, contact);
  if (s->count == 0) start(s, z, s->x[cur], s->P[cur]);
  s->arg[p[IN_Z]] = z; s->arg[p[IN_TAU]] = tau;
  s->arg[p[IN_X]] = s->x[cur]; s->arg[p[IN_P]] = s->P[cur];
  s->res[p[OUT_X_POST]] = s->x_post; s->res[p[OUT_P_POST]] = s->P_post;
  s->res[p[OUT_X_NEXT]] = s->x[next]; s->res[p[OUT_P_NEXT]] = s->P[next];
  s->res[p[OUT_PHI]] = s->Phi[1 - s->phi]; s->res[p[OUT_NU]] = s->nu;
  s->res[p[OUT_S]] = s->S; s->res[p[OUT_SKIPPED]] = s->skipped;
  int status = s->step(s->arg, s->res, s->iw, s->w, 0);
  if (status) return status > 0 ? -status : status;
  int found = 0;
  if (s->lag == 0) {          /* the filter's own: the posterior's tau_ext block */
    for (int i = 0; i < n; ++i) {
      s->Y[i] = s->x_post[2 * n + i];
      for (int j = 0; j < n; ++j) s->G[i * n + j] = s->P_post[(2 * n + i) + (2 * n + j) * m];
    }
    *sample = s->count;
    estimate(s, s->Y, s->G, tau_ext, sigma, chi2, contact);
    found = 1;
  } else {
    if (s->count > 0) lag_update(s, s->Phi[s->phi], s->P[cur], s->skipped[0] != 0);
    int slot = (int)(s->count % s->lag), L = s->lag;
    if (s->index[slot] >= 0) {
      *sample = s->index[slot];
      slot_of(s, slot, s->held_a, s->held_Pa);
      estimate(s, s->held_a, s->held_Pa, tau_ext, sigma, chi2, contact);
      found = 1;
    }
    for (int i = 0; i < n; ++i) {
      int r = 2 * n + i;
      s->a[i * L + slot] = s->x_post[r];
      for (int j = 0; j < n; ++j)
        s->Pa[(size_t)(i * n + j) * L + slot] = s->P_post[r + (2 * n + j) * m];
      for (int c = 0; c < m; ++c) s->X[(size_t)c * n * L + i * L + slot] = s->P_post[r + c * m];
    }
    s->index[slot] = s->count;
  }
  s->cur = next;
  s->phi = 1 - s->phi;
  s->count += 1;
  return found;
}

int itogen_force_stream_drain(itogen_force_stream* s, long long* sample, double* tau_ext,
                              double* sigma, double* chi2, int* contact) {
  int best = -1;
  for (int k = 0; k < s->lag; ++k)
    if (s->index[k] >= 0 && (best < 0 || s->index[k] < s->index[best])) best = k;
  if (best < 0) {
    itogen_force_stream_reset(s);
    return 0;
  }
  *sample = s->index[best];
  slot_of(s, best, s->held_a, s->held_Pa);
  estimate(s, s->held_a, s->held_Pa, tau_ext, sigma, chi2, contact);
  s->index[best] = -1;
  return 1;
}
