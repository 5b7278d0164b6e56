/* Tight-loop timing of one CasADi-generated function f(q, qdot, R) -> y (n outputs).
 *
 * Compiled together with a model's <model>_casadi.c:
 *
 *   cc -O3 ... -DBENCH_FUNCTION=<model>_forward_dynamics loop.c <model>_casadi.c -lm
 *
 * Usage: loop STATES CALLS
 *   STATES  text file: "n K" then K lines of q (n) qdot (n) R (n)
 *   CALLS   number of timed calls; the K states are used in turn
 * Prints three lines:
 *   ns_per_call <x>      wall time of the timed loop (CLOCK_MONOTONIC) / CALLS
 *   checksum <x>         sum of y[0] over the calls (keeps the loop from being removed)
 *   first <y_0 ... y_n-1> f at the first state, for a check against the Python side
 */
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#ifndef BENCH_FUNCTION
#error "compile with -DBENCH_FUNCTION=<model>_forward_dynamics"
#endif
#define BENCH_CAT_(a, b) a##b
#define BENCH_CAT(a, b) BENCH_CAT_(a, b)
#define BENCH_WORK BENCH_CAT(BENCH_FUNCTION, _work)

typedef long long int casadi_int;
int BENCH_FUNCTION(const double **arg, double **res, casadi_int *iw, double *w, int mem);
int BENCH_WORK(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w);

static double now_ns(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return 1e9 * (double)ts.tv_sec + (double)ts.tv_nsec;
}

int main(int argc, char **argv) {
  if (argc != 3) {
    fprintf(stderr, "usage: %s STATES CALLS\n", argv[0]);
    return 2;
  }
  FILE *in = fopen(argv[1], "r");
  long long calls = atoll(argv[2]);
  int n = 0, K = 0;
  if (!in || fscanf(in, "%d %d", &n, &K) != 2 || n < 1 || K < 1 || calls < 1) {
    fprintf(stderr, "bad input\n");
    return 2;
  }
  double *x = malloc(sizeof(double) * 3 * n * K), *y = malloc(sizeof(double) * n);
  for (int i = 0; i < 3 * n * K; ++i) {
    if (fscanf(in, "%lf", &x[i]) != 1) {
      fprintf(stderr, "bad state %d\n", i);
      return 2;
    }
  }
  fclose(in);
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  BENCH_WORK(&sz_arg, &sz_res, &sz_iw, &sz_w);
  const double **arg = malloc(sizeof(double *) * (sz_arg > 3 ? sz_arg : 3));
  double **res = malloc(sizeof(double *) * (sz_res > 1 ? sz_res : 1));
  casadi_int *iw = malloc(sizeof(casadi_int) * (sz_iw > 0 ? sz_iw : 1));
  double *w = malloc(sizeof(double) * (sz_w > 0 ? sz_w : 1));
  res[0] = y;
  arg[0] = x, arg[1] = x + n, arg[2] = x + 2 * n;
  BENCH_FUNCTION(arg, res, iw, w, 0);
  printf("first");
  for (int i = 0; i < n; ++i) printf(" %.17g", y[i]);
  printf("\n");
  double checksum = 0.0;
  for (long long c = 0; c < calls / 10 + 1; ++c) BENCH_FUNCTION(arg, res, iw, w, 0); /* warm-up */
  double t0 = now_ns();
  int k = 0;
  for (long long c = 0; c < calls; ++c) {
    const double *s = x + 3 * n * k;
    if (++k == K) k = 0;
    arg[0] = s, arg[1] = s + n, arg[2] = s + 2 * n;
    BENCH_FUNCTION(arg, res, iw, w, 0);
    checksum += y[0];
  }
  double t1 = now_ns();
  printf("ns_per_call %.6g\n", (t1 - t0) / (double)calls);
  printf("checksum %.17g\n", checksum);
  return 0;
}
