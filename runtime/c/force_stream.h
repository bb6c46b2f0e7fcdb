/* itogen's force observer, one sample at a time: the generated force_observer_step (the EKF
 * over [q; qdot; tau_ext]), then the fixed-lag smoother as the filter of the state augmented
 * by the last `lag` samples' tau_ext (Moore 1973; Sarkka 2013, sec. 12.2). The estimate of
 * each sample comes `lag` samples after it, from the data up to then: what `itogen force`
 * writes in force.csv's online columns. C99, no allocation after itogen_force_stream_init.
 *
 * Matrices are column-major, as CasADi's dense ports are. */
#ifndef ITOGEN_FORCE_STREAM_H
#define ITOGEN_FORCE_STREAM_H

#ifdef __cplusplus
extern "C" {
#endif

/* A generated CasADi function: int f(const double** arg, double** res, long long* iw,
 * double* w, int mem). */
typedef int (*itogen_casadi_fn)(const double** arg, double** res, long long* iw, double* w,
                                int mem);

/* The step's port indices, in this order: inputs z, tau, x_hat, P; outputs x_post, P_post,
 * x_next, P_next, Phi, nu, S, skipped. */
enum { ITOGEN_FORCE_PORTS = 12 };

/* The most joints a stream takes. */
enum { ITOGEN_FORCE_MAX_JOINTS = 64 };

typedef struct itogen_force_stream itogen_force_stream;

/* A stream of n joints at `lag` samples (>= 0) over the generated `step`, whose work sizes
 * are sz_arg, sz_res, sz_iw, sz_w (its _work function's). `fixed`: sz_arg pointers to the
 * step's inputs that every sample shares (those of z, tau, x_hat and P are not read; the
 * arrays must outlive the stream). `floor`: the model-error floor [N m] added to each
 * estimate's variance, n values; `threshold`: the chi-square test's (chi2_n quantile
 * 1 - alpha); sigma_q and sigma_f0: the start's sigmas of q and tau_ext. NULL where memory
 * runs out or an argument is out of range (n from 1 to ITOGEN_FORCE_MAX_JOINTS). */
itogen_force_stream* itogen_force_stream_new(int n, int lag, itogen_casadi_fn step,
                                             const int ports[ITOGEN_FORCE_PORTS],
                                             long long sz_arg, long long sz_res,
                                             long long sz_iw, long long sz_w,
                                             const double* const* fixed, const double* floor,
                                             double threshold, double sigma_q,
                                             double sigma_f0);

/* Feed sample k (encoders z, commanded tau: n each). Returns 1 and writes the estimate of
 * sample k - lag (*sample; tau_ext and sigma, n each; *chi2; *contact 0/1), 0 while fewer than
 * lag + 1 samples have come, or the step's nonzero status negated. */
int itogen_force_stream_step(itogen_force_stream* s, const double* z, const double* tau,
                             long long* sample, double* tau_ext, double* sigma, double* chi2,
                             int* contact);

/* At a record's end: the estimate of the oldest sample not yet given (1), from the data up to
 * the last one; 0 when none is left (the stream is then ready for a new record). */
int itogen_force_stream_drain(itogen_force_stream* s, long long* sample, double* tau_ext,
                              double* sigma, double* chi2, int* contact);

/* The chi-square test on tau_ext beyond `dead_zone` (n values [N m]; NULL: none, as a new
 * stream starts): each entry moved towards 0 by its dead zone, 0 within it. The dry friction a
 * joint can hold when it sticks is not a contact. */
void itogen_force_stream_dead_zone(itogen_force_stream* s, const double* dead_zone);

/* Each sigma given scaled by `scale` (n values; NULL: 1, as a new stream starts): below 1
 * where the record showed the band to be wider than the error in free motion. The
 * chi-square test keeps the covariance with the floor. */
void itogen_force_stream_band_scale(itogen_force_stream* s, const double* scale);

/* Two modes from here on (a new record's first sample): the step's sigma_f input (port
 * sigma_port) is sigma_free (free mode) or sigma_contact (contact mode), p the 2 x 2 transition
 * matrix (column-major, p[i + 2 j]: mode i to mode j), c0 the modes' probabilities at the
 * first sample: the interacting multiple model of runtime/c/force_imm.h, and the lag as the
 * RTS smoother over its mixture (the arrays must outlive the stream). 0, or -1 where memory
 * runs out (the stream is then as it was). */
int itogen_force_stream_modes(itogen_force_stream* s, int sigma_port,
                              const double* sigma_free, const double* sigma_contact,
                              const double p[4], const double c0[2]);

/* The two-mode filter the stream runs (itogen_force_stream_modes; NULL with one mode), for
 * itogen_imm_halves. */
struct itogen_imm* itogen_force_stream_imm(itogen_force_stream* s);

/* Forget every sample: the next step is a record's first. */
void itogen_force_stream_reset(itogen_force_stream* s);

void itogen_force_stream_free(itogen_force_stream* s);

#ifdef __cplusplus
}
#endif
#endif
