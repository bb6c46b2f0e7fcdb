/* `itogen bench`: the force observer's stream (force_stream.c: the generated EKF step and the
 * lag's recursion) over SAMPLES synthetic samples, with the levels of force_levels.h.
 *
 *   stream_count SAMPLES          prints the ns per sample, the whole stream timed
 *
 * The encoders follow a slow sine around 0.3 rad and the commanded torque is 0, so that the
 * estimate does some work; the numbers are not looked at. Under valgrind, the difference of
 * two sample counts gives the machine instructions of a sample. */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "force_levels.h"
#include "force_stream.h"

int main(int argc, char** argv) {
  long long samples = argc > 1 ? atoll(argv[1]) : 1000;
  itogen_force_stream* s = force_stream_new();
  if (!s) return 2;
  double z[N], tau[N] = {0}, est[N], sigma[N], chi2, sum = 0;
  long long sample;
  int contact;
  struct timespec a, b;
  clock_gettime(CLOCK_MONOTONIC, &a);
  for (long long k = 0; k < samples; ++k) {
    for (int j = 0; j < N; ++j) z[j] = 0.3 + 0.2 * sin(1e-3 * (double)k * (j + 1));
    if (itogen_force_stream_step(s, z, tau, &sample, est, sigma, &chi2, &contact) == 1)
      sum += est[0];
  }
  clock_gettime(CLOCK_MONOTONIC, &b);
  itogen_force_stream_free(s);
  double ns = 1e9 * (double)(b.tv_sec - a.tv_sec) + (double)(b.tv_nsec - a.tv_nsec);
  printf("%.1f\n", ns / (double)samples);
  return sum == sum ? 0 : 1;              /* the sum is used, and not NaN */
}
