/* Written by `itogen c-example --force`: does the C observer's OUT.csv equal EXPECTED.csv,
 * the online columns itogen computed in Python?
 *
 *   compare_force OUT.csv EXPECTED.csv [TOLERANCE]
 *
 * Both have the same header and rows. Every column but t and contact must agree to TOLERANCE
 * (absolute, in the columns' units: N m; default 1e-6), t to 1e-9 s, and contact exactly.
 * Exit 0 and one line when they agree, 1 and one line naming the worst column and row when
 * they do not, 2 when a file cannot be read. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

enum { LINE = 1 << 16, COLUMNS = 512 };

static int split(char* line, double* v) {
  int k = 0;
  char* p = line;
  while (k < COLUMNS) {
    char* end;
    v[k++] = strtod(p, &end);
    p = strchr(end, ',');
    if (!p) break;
    ++p;
  }
  return k;
}

int main(int argc, char** argv) {
  if (argc != 3 && argc != 4) {
    fprintf(stderr, "usage: %s OUT.csv EXPECTED.csv [TOLERANCE]\n", argv[0]);
    return 2;
  }
  double tol = argc == 4 ? strtod(argv[3], NULL) : 1e-6;
  FILE* a = fopen(argv[1], "r");
  FILE* b = fopen(argv[2], "r");
  if (!a || !b) {
    fprintf(stderr, "compare_force: cannot open %s\n", !a ? argv[1] : argv[2]);
    return 2;
  }
  static char la[LINE], lb[LINE], header[LINE];
  if (!fgets(la, sizeof la, a) || !fgets(lb, sizeof lb, b) || strcmp(la, lb) != 0) {
    fprintf(stderr, "compare_force: the headers of %s and %s differ\n", argv[1], argv[2]);
    return 1;
  }
  strcpy(header, la);
  double va[COLUMNS], vb[COLUMNS], worst = 0;
  long row = 0, worst_row = 0;
  int worst_col = -1, cols = 0;
  for (;;) {
    char* ra = fgets(la, sizeof la, a);
    char* rb = fgets(lb, sizeof lb, b);
    if (!ra || !rb) {
      if (ra || rb) {
        fprintf(stderr, "compare_force: %s has %s rows than %s\n", argv[1],
                ra ? "more" : "fewer", argv[2]);
        return 1;
      }
      break;
    }
    ++row;
    int na = split(la, va), nb = split(lb, vb);
    if (na != nb) {
      fprintf(stderr, "compare_force: row %ld has %d columns in %s, %d in %s\n", row, na,
              argv[1], nb, argv[2]);
      return 1;
    }
    cols = na;
    for (int c = 0; c < na; ++c) {
      double d = fabs(va[c] - vb[c]);
      int last = c == na - 1;
      if (last && va[c] != vb[c]) {
        fprintf(stderr, "compare_force: contact differs at row %ld (%g, expected %g)\n", row,
                va[c], vb[c]);
        return 1;
      }
      double scaled = c == 0 ? d * tol / 1e-9 : d;   /* t to 1e-9 s */
      if (!(scaled <= worst) || isnan(d)) {
        worst = isnan(d) ? INFINITY : scaled;
        worst_row = row;
        worst_col = c;
      }
    }
  }
  char* name = strtok(header, ",\r\n");
  for (int c = 0; name && c < worst_col; ++c) name = strtok(NULL, ",\r\n");
  if (worst > tol) {
    fprintf(stderr, "compare_force: %s differs by %.3g at row %ld (tolerance %g)\n",
            name ? name : "?", worst_col == 0 ? worst * 1e-9 / tol : worst, worst_row, tol);
    return 1;
  }
  printf("compare_force: %ld rows of %d columns agree to %.3g (tolerance %g)\n", row, cols,
         worst, tol);
  return 0;
}
