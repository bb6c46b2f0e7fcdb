/* itogen's two-mode force filter (an interacting multiple model of a free and a contact mode)
 * over a record, in C: what runtime/force/imm.py's ImmFilter computes sample by sample, for the
 * modes' likelihood fit, whose every evaluation runs the record. C99. */
#ifndef ITOGEN_FORCE_IMM_H
#define ITOGEN_FORCE_IMM_H

#ifdef __cplusplus
extern "C" {
#endif

/* A generated CasADi function: int f(const double** arg, double** res, long long* iw,
 * double* w, int mem). */
typedef int (*itogen_casadi_fn)(const double** arg, double** res, long long* iw, double* w,
                                int mem);

/* The step's port indices, in this order: inputs z, tau, x_hat, P, sigma_f; outputs x_post,
 * P_post, x_next, P_next, Phi, nu, S. */
enum { ITOGEN_IMM_PORTS = 12 };

typedef struct itogen_imm itogen_imm;

/* The mixture after a sample (column-major, valid until the next sample): its posterior, and
 * its prediction as the smoother takes it (x_next and Phi the modes' weighted by the predicted
 * probabilities, P_next = Phi P_post Phi^T + the modes' mean noise). */
typedef struct {
  const double *x_post, *P_post, *x_next, *P_next, *Phi;
} itogen_imm_mixture;

/* The two-mode filter of state size m and n joints. `step`: the generated force step, with
 * work sizes sz_arg, sz_res, sz_iw, sz_w; nonzeros[o] and counts[o]: where its output o
 * (x_post ... S, in the ports' order) is stored sparse, the dense column-major positions of
 * its nonzeros and their number (NULL: dense); `fixed`: sz_arg pointers to its inputs that
 * every sample shares (those of the ports above are not read). sigma[j]: the step's sigma_f
 * in mode j (0 free, 1 contact); p: the 2 x 2 transition matrix (column-major; p[i + 2 j],
 * mode i to mode j), c0 the modes' probabilities at the first sample. NULL where memory runs
 * out. */
itogen_imm* itogen_imm_new(int n, int m, itogen_casadi_fn step,
                           const int ports[ITOGEN_IMM_PORTS],
                           const long long* const nonzeros[7], const long long counts[7],
                           long long sz_arg, long long sz_res, long long sz_iw, long long sz_w,
                           const double* const* fixed, const double* const sigma[2],
                           const double p[4], const double c0[2]);

/* Both modes at x0, P0 (m, m x m column-major), their probabilities c0: a record's start. */
void itogen_imm_start(itogen_imm* f, const double* x0, const double* P0);

/* The sample's encoders z and torque tau (n each): writes *nll (-log of z's likelihood; 0 at
 * the first sample and where it is not finite), *mu (the contact mode's probability) and, where
 * `out` is not NULL, the mixture. Returns 0, or the step's nonzero status negated. */
int itogen_imm_sample(itogen_imm* f, const double* z, const double* tau, double* nll,
                      double* mu, itogen_imm_mixture* out);

void itogen_imm_free(itogen_imm* f);

/* The step's update and prediction generated apart, in its place (force_observer_update:
 * ports z, x_hat, P, then outputs x_post, P_post, nu, S; force_observer_predict: x_post, tau,
 * sigma_f, then x_next, Phi, Q, the noise the prediction adds, P- = Phi P+ Phi^T + Q), each
 * with its work sizes (sz_arg, sz_res, sz_iw, sz_w) and its inputs that every sample shares
 * (sz_arg pointers; those of the ports above not read): the same numbers without the step's
 * products with a covariance of 0. 0, or -1 where memory runs out. */
int itogen_imm_halves(itogen_imm* f, itogen_casadi_fn update, const int update_ports[7],
                      const long long update_sizes[4], const double* const* update_fixed,
                      itogen_casadi_fn predict, const int predict_ports[6],
                      const long long predict_sizes[4], const double* const* predict_fixed);

/* The generated noise of a change of sigma_f^2 at a given Phi (force_observer_mode_noise:
 * ports Phi, variance, then the output Q_delta), with its work sizes and its inputs that every
 * sample shares: the contact mode's Q from the free mode's, with no second prediction.
 * 0, or -1 where memory runs out. */
int itogen_imm_mode_noise(itogen_imm* f, itogen_casadi_fn noise, const int ports[3],
                          const long long sizes[4], const double* const* fixed);

/* A record of `samples` samples from x0, P0 (m, m x m column-major): z and tau samples x n,
 * sample-major. Writes *nll, -log of the encoders' likelihood; mu (samples, or NULL), the
 * contact mode's probability; and, where not NULL, the mixture's record, sample-major with
 * each matrix row-major: x_post and x_next (samples x m), P_post, P_next and Phi (samples x m x
 * m). Returns 0, or the step's nonzero status negated. */
int itogen_imm_run(itogen_imm* f, const double* x0, const double* P0, long long samples,
                   const double* z, const double* tau, double* nll, double* mu, double* x_post,
                   double* P_post, double* x_next, double* P_next, double* Phi);

/* C (rows x cols, column-major, leading dimension ldc) = A B (sign 0), C + A B (sign 1) or
 * C - A B (sign -1): A rows x inner, column-major with leading dimension lda; B(l, c) at
 * B[l * rs + c * cs] (B^T of a column-major matrix: rs = its leading dimension, cs = 1). C must
 * not overlap A or B. In tiles of 8 rows and 4 columns held in registers, which the compiler
 * vectorises down the rows: what the lag's recursion and the covariances' congruences run on. */
void itogen_gemm(int rows, int cols, int inner, const double* A, int lda, const double* B,
                 int rs, int cs, double* C, int ldc, int sign);

#ifdef __cplusplus
}
#endif
#endif
