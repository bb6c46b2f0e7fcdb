/* Hand-written (not generated): call one generated function REPS times on inputs of 0.01,
 * for counting its machine instructions with valgrind (`itogen bench`). Built with
 * -DFN=<function> and -include <group>.h. The generated code has no data-dependent branches
 * (SX if_else evaluates both sides), so the count depends on the code, not on the inputs.
 *
 *   call_count REPS [time]     (with "time": print the mean ns per call instead)
 */
#define _POSIX_C_SOURCE 200112L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define CAT(a, b) a##b
#define XCAT(a, b) CAT(a, b)

static casadi_int nnz(const casadi_int *sp) {
  /* CasADi's compressed column form; {nrow, ncol, 1} is the compact dense form. */
  if (sp[2] != 0) return sp[0] * sp[1];
  return sp[2 + sp[1]];
}

int main(int argc, char **argv) {
  long reps = argc > 1 ? atol(argv[1]) : 1;
  casadi_int sz_arg, sz_res, sz_iw, sz_w, i, k;
  if (reps < 1) reps = 1;
  XCAT(FN, _work)(&sz_arg, &sz_res, &sz_iw, &sz_w);
  const casadi_real **arg = calloc((size_t)sz_arg + 1, sizeof *arg);
  casadi_real **res = calloc((size_t)sz_res + 1, sizeof *res);
  casadi_int *iw = calloc((size_t)sz_iw + 1, sizeof *iw);
  casadi_real *w = calloc((size_t)sz_w + 1, sizeof *w);
  for (i = 0; i < XCAT(FN, _n_in)(); ++i) {
    casadi_int m = nnz(XCAT(FN, _sparsity_in)(i));
    casadi_real *v = malloc(((size_t)m + 1) * sizeof *v);
    for (k = 0; k < m; ++k) v[k] = 0.01;
    arg[i] = v;
  }
  for (i = 0; i < XCAT(FN, _n_out)(); ++i)
    res[i] = malloc(((size_t)nnz(XCAT(FN, _sparsity_out)(i)) + 1) * sizeof(casadi_real));
  struct timespec t0, t1;
  clock_gettime(CLOCK_MONOTONIC, &t0);
  for (long r = 0; r < reps; ++r)
    if (FN(arg, res, iw, w, 0)) return 1;
  clock_gettime(CLOCK_MONOTONIC, &t1);
  if (argc > 2 && strcmp(argv[2], "time") == 0)
    printf("%.1f\n", ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / reps);
  else
    printf("%g\n", res[0][0]);
  return 0;
}
