/* itogen's two-mode force filter (runtime/force/imm.py says what it computes; this is its
 * sample in C, for the modes' likelihood fit and the stream). Hand-written: the generated
 * force step is called through its pointer, four times a sample (each mode's update, then
 * the prediction from the mixture's mean with each mode's sigma_f, the update skipped by
 * non-finite encoders), or its update and prediction generated apart (itogen_imm_halves),
 * which do the same without the step's products with a covariance of 0, the contact mode's
 * noise then from the free mode's (itogen_imm_mode_noise) in place of a second prediction.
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

/* A tile of itogen_gemm, R rows by K columns (constants): K x R sums held in registers. */
#define ITOGEN_TILE(R, K)                                                                  \
  static void tile_##R##x##K(int inner, const double* restrict A, int lda,                 \
                             const double* restrict B, int rs, int cs, double* restrict C, \
                             int ldc, int sign) {                                          \
    double acc[K][R];                                                                      \
    for (int c = 0; c < K; ++c)                                                            \
      for (int r = 0; r < R; ++r) acc[c][r] = 0;                                           \
    for (int l = 0; l < inner; ++l) {                                                      \
      const double* a = A + (size_t)l * lda;                                               \
      const double* b = B + (size_t)l * rs;                                                \
      for (int c = 0; c < K; ++c) {                                                        \
        double v = b[(size_t)c * cs];                                                      \
        for (int r = 0; r < R; ++r) acc[c][r] += v * a[r];                                 \
      }                                                                                    \
    }                                                                                      \
    for (int c = 0; c < K; ++c) {                                                          \
      double* o = C + (size_t)c * ldc;                                                     \
      for (int r = 0; r < R; ++r) o[r] = sign == 0 ? acc[c][r] : o[r] + sign * acc[c][r];  \
    }                                                                                      \
  }

#if defined(__GNUC__) || defined(__clang__)
/* Where the compiler has GNU C's vector types, the tiles of 8 and 4 rows hold their sums in
 * vectors of four doubles (two AVX registers a column of 8, or four SSE ones): left to itself,
 * GCC vectorises the plain loops above along `inner` instead, and spills the sums to memory
 * (3x the instructions). Each sum still adds its products in the order of `inner`. */
typedef double itogen_v4 __attribute__((vector_size(32)));

/* A vector from four doubles at p, and back (unaligned; macros, not functions, so that no
 * vector crosses a call: without AVX that would change the ABI, which GCC warns of). */
#define LOAD4(v, p) memcpy(&(v), (p), sizeof(itogen_v4))
#define STORE4(p, v) memcpy((p), &(v), sizeof(itogen_v4))

#define ITOGEN_VTILE(V, K)                                                                 \
  static void tile_##V##x##K(int inner, const double* restrict A, int lda,                 \
                             const double* restrict B, int rs, int cs, double* restrict C, \
                             int ldc, int sign) {                                          \
    itogen_v4 acc[K][V / 4];                                                               \
    for (int c = 0; c < K; ++c)                                                            \
      for (int r = 0; r < V / 4; ++r) acc[c][r] = (itogen_v4){0, 0, 0, 0};                 \
    for (int l = 0; l < inner; ++l) {                                                      \
      const double* a = A + (size_t)l * lda;                                               \
      const double* b = B + (size_t)l * rs;                                                \
      itogen_v4 x[V / 4];                                                                  \
      for (int r = 0; r < V / 4; ++r) LOAD4(x[r], a + 4 * r);                              \
      for (int c = 0; c < K; ++c) {                                                        \
        double v = b[(size_t)c * cs];                                                      \
        for (int r = 0; r < V / 4; ++r) acc[c][r] += v * x[r];                             \
      }                                                                                    \
    }                                                                                      \
    for (int c = 0; c < K; ++c) {                                                          \
      double* o = C + (size_t)c * ldc;                                                     \
      for (int r = 0; r < V / 4; ++r) {                                                    \
        itogen_v4 t = acc[c][r];                                                           \
        if (sign != 0) {                                                                   \
          itogen_v4 old;                                                                   \
          LOAD4(old, o + 4 * r);                                                           \
          t = old + sign * t;                                                              \
        }                                                                                  \
        STORE4(o + 4 * r, t);                                                              \
      }                                                                                    \
    }                                                                                      \
  }
ITOGEN_VTILE(8, 4)
ITOGEN_VTILE(8, 2)
ITOGEN_VTILE(8, 1)
ITOGEN_VTILE(4, 4)
ITOGEN_VTILE(4, 2)
ITOGEN_VTILE(4, 1)
#else
ITOGEN_TILE(8, 4)
ITOGEN_TILE(8, 2)
ITOGEN_TILE(8, 1)
ITOGEN_TILE(4, 4)
ITOGEN_TILE(4, 2)
ITOGEN_TILE(4, 1)
#endif
ITOGEN_TILE(2, 4)
ITOGEN_TILE(2, 2)
ITOGEN_TILE(2, 1)
ITOGEN_TILE(1, 4)
ITOGEN_TILE(1, 2)
ITOGEN_TILE(1, 1)

typedef void (*tile_fn)(int, const double*, int, const double*, int, int, double*, int, int);

/* The tiles by their rows (8, 4, 2, 1) and columns (4, 2, 1). */
static const tile_fn TILES[4][3] = {{tile_8x4, tile_8x2, tile_8x1}, {tile_4x4, tile_4x2, tile_4x1},
                                    {tile_2x4, tile_2x2, tile_2x1}, {tile_1x4, tile_1x2, tile_1x1}};

void itogen_gemm(int rows, int cols, int inner, const double* A, int lda, const double* B,
                 int rs, int cs, double* C, int ldc, int sign) {
  for (int c = 0; c < cols;) {               /* four columns a pass, then two, then one */
    int K = cols - c >= 4 ? 4 : cols - c >= 2 ? 2 : 1, col = K == 4 ? 0 : K == 2 ? 1 : 2;
    const double* b = B + (size_t)c * cs;
    double* o = C + (size_t)c * ldc;
    int r = 0;
    for (; r + 8 <= rows; r += 8) TILES[0][col](inner, A + r, lda, b, rs, cs, o + r, ldc, sign);
    for (; r + 4 <= rows; r += 4) TILES[1][col](inner, A + r, lda, b, rs, cs, o + r, ldc, sign);
    for (; r + 2 <= rows; r += 2) TILES[2][col](inner, A + r, lda, b, rs, cs, o + r, ldc, sign);
    for (; r < rows; ++r) TILES[3][col](inner, A + r, lda, b, rs, cs, o + r, ldc, sign);
    c += K;
  }
}

/* The first row of F (m x m, column-major) from which each row holds its diagonal entry alone
 * (Phi's tau_ext rows: the unknown's random walk, damped), m where none does. */
static int diagonal_tail(int m, const double* F) {
  int k = m;
  for (; k > 0; --k) {
    int r = k - 1;
    for (int c = 0; c < m; ++c)
      if (c != r && F[r + (size_t)c * m] != 0) return k;
  }
  return 0;
}

/* out = F A F^T (m x m, column-major; A symmetric), F's rows from k = diagonal_tail(F) on
 * diagonal: FA = F(0:k, :) A (k x m), out's top-left block FA F(0:k, :)^T, its top-right
 * FA(:, j) F(j, j), its bottom-right F(i, i) A(i, j) F(j, j); the upper triangle mirrored. FA:
 * m x m scratch. */
static void congruence(int m, const double* F, const double* A, double* out, double* FA) {
  int k = diagonal_tail(m, F);
  itogen_gemm(k, m, m, F, m, A, 1, m, FA, k, 0);                  /* FA = F(0:k, :) A */
  itogen_gemm(k, k, m, FA, k, F, m, 1, out, m, 0);                /* FA F(0:k, :)^T */
  for (int j = 0; j < m; ++j) {
    double* o = out + (size_t)j * m;
    if (j >= k) {
      double v = F[j + (size_t)j * m];
      const double* t = FA + (size_t)j * k;
      for (int i = 0; i < k; ++i) o[i] = v * t[i];
      for (int i = k; i <= j; ++i) o[i] = v * (A[i + (size_t)j * m] * F[i + (size_t)i * m]);
    }
    for (int i = 0; i < j; ++i) out[j + (size_t)i * m] = o[i];   /* the upper triangle's */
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
  double *x[2], *P[2], *xp[2], *Pp[2], *Qmode[2], *nu[2], *S[2];
  double *xm, *Pm, *diff, *xs, *g, *var, *L, *y, *nan_z, *T, *Q, *Fm, *Pn, *xn, *T1, *zero;
  double *FA, *scratch;
  double *raw, *w;
  long long count;
  /* the halves (itogen_imm_halves), or NULL */
  itogen_casadi_fn update, predict;
  int uports[7], pports[6];
  const double **uarg, **parg;
  double **ures, **pres;
  long long* hiw;
  double* hw;
  /* the noise of a change of sigma_f (itogen_imm_mode_noise), or NULL */
  itogen_casadi_fn noise;
  int nports[3];
  const double** narg;
  double** nres;
  long long* niw;
  double* nw;
};

itogen_imm* itogen_imm_new(int n, int m, itogen_casadi_fn step,
                           const int ports[ITOGEN_IMM_PORTS],
                           const long long* const nonzeros[7], const long long counts[7],
                           long long sz_arg, long long sz_res, long long sz_iw, long long sz_w,
                           const double* const* fixed, const double* const sigma[2],
                           const double p[4], const double c0[2]) {
  size_t mm = (size_t)m * m;
  /* per mode: prior x, P; posterior x, P; Phi; nu, S. Then the mixtures and scratch. */
  size_t doubles = 2 * (2 * m + 3 * mm + n + (size_t)n * n) + 7 * m + mm + n + n * n + n
                   + 8 * mm + 7 * mm + (size_t)(sz_w > 0 ? sz_w : 1);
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
    f->Qmode[j] = d; d += mm; f->nu[j] = d; d += n;
    f->S[j] = d; d += (size_t)n * n;
  }
  f->xm = d; d += m; f->Pm = d; d += mm; f->diff = d; d += m; f->xs = d; d += m;
  f->xn = d; d += m; f->g = d; d += m; f->var = d; d += m; f->scratch = d; d += m;
  f->L = d; d += (size_t)n * n; f->y = d; d += n; f->nan_z = d; d += n;
  f->T = d; d += mm; f->Q = d; d += mm; f->Fm = d; d += mm; f->Pn = d; d += mm;
  f->T1 = d; d += mm; f->zero = d; d += mm;           /* m x m zeros: calloc'd */
  f->FA = d; d += mm; d += mm;                        /* and one m x m spare */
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
  free(f->narg); free(f->nres); free(f->niw); free(f->nw);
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

int itogen_imm_mode_noise(itogen_imm* f, itogen_casadi_fn noise, const int ports[3],
                          const long long sizes[4], const double* const* fixed) {
  const double** arg = calloc((size_t)(sizes[0] > 0 ? sizes[0] : 1), sizeof *arg);
  double** res = calloc((size_t)(sizes[1] > 0 ? sizes[1] : 1), sizeof *res);
  long long* iw = calloc((size_t)(sizes[2] > 0 ? sizes[2] : 1), sizeof *iw);
  double* w = calloc((size_t)(sizes[3] > 0 ? sizes[3] : 1), sizeof *w);
  if (!arg || !res || !iw || !w) {
    free(arg); free(res); free(iw); free(w);
    return -1;
  }
  free(f->narg); free(f->nres); free(f->niw); free(f->nw);
  for (long long i = 0; i < sizes[0]; ++i) arg[i] = fixed[i];
  f->narg = arg; f->nres = res; f->niw = iw; f->nw = w;
  f->noise = noise;
  memcpy(f->nports, ports, sizeof f->nports);
  return 0;
}

/* The prediction from the mixture's mean xm with mode j's sigma_f: x_next, Phi and the noise
 * Q it adds (by the prediction half, or by the step from P = 0, its update skipped). */
static int predict_at(itogen_imm* f, int j, const double* tau, double* x_next, double* Phi,
                      double* Q) {
  if (f->predict) {
    const int* q = f->pports;
    f->parg[q[0]] = f->xm; f->parg[q[1]] = tau; f->parg[q[2]] = f->sigma[j];
    f->pres[q[3]] = x_next; f->pres[q[4]] = Phi; f->pres[q[5]] = Q;
    return f->predict(f->parg, f->pres, f->hiw, f->hw, 0);
  }
  const int* ports = f->ports;
  const double** arg = f->arg;
  arg[ports[IN_Z]] = f->nan_z; arg[ports[IN_TAU]] = tau;
  arg[ports[IN_X]] = f->xm; arg[ports[IN_P]] = f->zero; arg[ports[IN_SIGMA]] = f->sigma[j];
  double* const predict[7] = {NULL, NULL, x_next, Q, Phi, NULL, NULL};
  return call(f->step, arg, f->res, f->iw, f->w, ports, f->sz_res, predict, f->size,
              f->nonzeros, f->counts, f->raw);
}

/* The contact mode's Q: the free mode's plus the noise of the change of sigma_f^2
 * (itogen_imm_mode_noise), or its own prediction's. */
static int contact_noise(itogen_imm* f, const double* tau) {
  int m = f->m, k = m - 2 * f->n;
  size_t mm = (size_t)m * m;
  if (!f->noise) return predict_at(f, 1, tau, f->scratch, f->T, f->Qmode[1]);
  for (int i = 0; i < k; ++i)
    f->var[i] = f->sigma[1][i] * f->sigma[1][i] - f->sigma[0][i] * f->sigma[0][i];
  const int* q = f->nports;
  f->narg[q[0]] = f->Fm; f->narg[q[1]] = f->var; f->nres[q[2]] = f->T;
  int status = f->noise(f->narg, f->nres, f->niw, f->nw, 0);
  for (size_t i = 0; i < mm; ++i) f->Qmode[1][i] = f->Qmode[0][i] + f->T[i];
  return status;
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
  /* Both modes predict from one linearisation, at the mixture's mean xm (their dynamics are
   * one; their sigma_f differs): x-, Phi and the free mode's Q there, then the contact
   * mode's Q. */
  status = predict_at(f, 0, tau, f->xn, f->Fm, f->Qmode[0]);
  if (!status) status = contact_noise(f, tau);
  if (status) return -abs(status);
  /* Each mode's mixed start is w0 Pp0 + w1 Pp1 + w0 w1 d d^T (d = xp0 - xp1), as is the
   * posterior mixture: so Phi Pp0 Phi^T, Phi Pp1 Phi^T and g = Phi d give all three
   * predictions. */
  const double* F = f->Fm;
  congruence(m, F, f->Pp[0], f->T, f->FA);
  congruence(m, F, f->Pp[1], f->T1, f->FA);
  itogen_gemm(m, 1, m, F, m, f->diff, 1, m, f->g, m, 0);         /* g = Phi d */
  for (size_t i = 0; i < mm; ++i) f->Q[i] = c[0] * f->Qmode[0][i] + c[1] * f->Qmode[1][i];
  for (int j = 0; j < 3; ++j) {        /* mode 0, mode 1, then the mixture's own prediction */
    double w0 = j < 2 ? p[0 + 2 * j] * u[0] / c[j] : u[0];
    double w1 = j < 2 ? p[1 + 2 * j] * u[1] / c[j] : u[1], w = w0 * w1;
    const double* Qj = j < 2 ? f->Qmode[j] : f->Q;
    double* out_P = j < 2 ? f->P[j] : f->Pn;
    for (int col = 0; col < m; ++col)
      for (int i = 0; i < m; ++i) {
        size_t at = i + (size_t)col * m;
        f->FA[at] = w0 * f->T[at] + w1 * f->T1[at] + w * f->g[i] * f->g[col] + Qj[at];
      }
    symmetric(m, f->FA, out_P);
    if (j == 2) break;
    for (int i = 0; i < m; ++i) f->xs[i] = w0 * f->xp[0][i] + w1 * f->xp[1][i] - f->xm[i];
    memcpy(f->x[j], f->xn, sizeof(double) * (size_t)m);        /* x_j = x- + Phi (xs_j - xm) */
    itogen_gemm(m, 1, m, F, m, f->xs, 1, m, f->x[j], m, 1);
  }
  for (int i = 0; i < m; ++i) f->xn[i] = c[0] * f->x[0][i] + c[1] * f->x[1][i];
  f->count += 1;
  if (!out) return 0;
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
