/* Written by `itogen c-example`: does OUTPUTS equal EXPECTED (computed by itogen in Python)?
 *
 *   compare_outputs OUTPUTS EXPECTED [TOLERANCE]
 *
 * Both files hold rows of whitespace-separated numbers. They must have the same rows and
 * columns; in each column the largest |output - expected| over the rows, divided by the
 * column's largest |expected|, must not exceed TOLERANCE (default 1e-12), and the last column
 * (the step's status flags) must be equal. Exit 0 and one line when they agree, 1 and one
 * line naming the worst column when they do not, 2 when a file cannot be read. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
  double *v;
  long rows, cols;
} Table;

/* Numbers in the first line of f (then rewinds). */
static long count_columns(FILE *f) {
  char line[1 << 16];
  long cols = 0;
  char *p, *end;
  if (!fgets(line, sizeof line, f)) return 0;
  for (p = line;; p = end) {
    strtod(p, &end);
    if (end == p) break;
    cols++;
  }
  rewind(f);
  return cols;
}

static int read_table(const char *path, Table *t) {
  FILE *f = fopen(path, "r");
  long cap = 1024, n = 0;
  double x;
  if (!f) {
    fprintf(stderr, "compare_outputs: cannot open %s\n", path);
    return 0;
  }
  t->cols = count_columns(f);
  t->v = malloc(cap * sizeof *t->v);
  if (!t->v || t->cols == 0) {
    fprintf(stderr, "compare_outputs: %s: no numbers in its first line\n", path);
    fclose(f);
    return 0;
  }
  while (fscanf(f, "%lf", &x) == 1) {
    if (n == cap) {
      double *grown = realloc(t->v, 2 * cap * sizeof *t->v);
      if (!grown) {
        fprintf(stderr, "compare_outputs: out of memory reading %s\n", path);
        fclose(f);
        return 0;
      }
      t->v = grown;
      cap *= 2;
    }
    t->v[n++] = x;
  }
  if (!feof(f) || n % t->cols != 0) {
    fprintf(stderr, "compare_outputs: %s: not rows of %ld numbers (after %ld numbers)\n",
            path, t->cols, n);
    fclose(f);
    return 0;
  }
  fclose(f);
  t->rows = n / t->cols;
  return 1;
}

int main(int argc, char **argv) {
  Table got, want;
  double tol = argc > 3 ? atof(argv[3]) : 1e-12, worst = 0.0;
  long i, j, worst_col = 0, status = 0;
  if (argc < 3 || argc > 4) {
    fprintf(stderr, "usage: compare_outputs OUTPUTS EXPECTED [TOLERANCE]\n");
    return 2;
  }
  if (!read_table(argv[1], &got) || !read_table(argv[2], &want)) return 2;
  if (got.rows != want.rows || got.cols != want.cols) {
    printf("%s differs from %s: %ld rows of %ld numbers, expected %ld rows of %ld\n", argv[1],
           argv[2], got.rows, got.cols, want.rows, want.cols);
    return 1;
  }
  for (j = 0; j < want.cols; j++) {
    double scale = 0.0, err = 0.0;
    for (i = 0; i < want.rows; i++) {
      double e = want.v[i * want.cols + j], g = got.v[i * want.cols + j];
      if (fabs(e) > scale) scale = fabs(e);
      if (!(fabs(g - e) <= err)) err = fabs(g - e); /* NaN counts as the worst */
      if (j == want.cols - 1 && g != e && status == 0) status = i + 1;
    }
    err = scale > 0.0 ? err / scale : err;
    if (!(err <= worst)) {
      worst = err;
      worst_col = j;
    }
  }
  if (status) {
    printf("%s differs from %s: the status flags (last column) differ from row %ld\n", argv[1],
           argv[2], status);
    return 1;
  }
  if (!(worst <= tol)) {
    printf("%s differs from %s: column %ld is off by %.3g of its largest value (tolerance "
           "%.3g)\n", argv[1], argv[2], worst_col + 1, worst, tol);
    return 1;
  }
  printf("%s equals %s to %.3g of each column's largest value (tolerance %.3g), %ld rows\n",
         argv[1], argv[2], worst, tol, want.rows);
  free(got.v);
  free(want.v);
  return 0;
}
