/* triad.c: sustained memory bandwidth, STREAM-triad style (a = b + s*c).
 * Usage: triad [MiB per array (default 512)] [repeats (default 10)]
 * Threads: OMP_NUM_THREADS. Counts 24 bytes per element (STREAM's
 * convention: read b and c, write a; the write-allocate read of a is not
 * counted). Prints the best repeat: "TRIAD bytes=... seconds=... GBps=...". */
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>

int main(int argc, char** argv) {
  size_t mib = argc > 1 ? (size_t)atol(argv[1]) : 512;
  int reps = argc > 2 ? atoi(argv[2]) : 10;
  size_t n = mib * 1024 * 1024 / sizeof(double);
  double *a = malloc(n * sizeof(double)), *b = malloc(n * sizeof(double)), *c = malloc(n * sizeof(double));
  if (!a || !b || !c) { fprintf(stderr, "out of memory\n"); return 1; }
#pragma omp parallel for schedule(static)
  for (size_t i = 0; i < n; ++i) { a[i] = 0.0; b[i] = 1.0; c[i] = 2.0; }
  double best = 1e30, s = 3.0;
  for (int r = 0; r < reps; ++r) {
    double t = omp_get_wtime();
#pragma omp parallel for schedule(static)
    for (size_t i = 0; i < n; ++i) a[i] = b[i] + s * c[i];
    t = omp_get_wtime() - t;
    if (t < best) best = t;
  }
  double check = 0.0;
  for (size_t i = 0; i < n; i += 4096) check += a[i];
  double bytes = 3.0 * sizeof(double) * (double)n;
  printf("TRIAD threads=%d bytes=%.0f seconds=%.6f GBps=%.3f check=%g\n", omp_get_max_threads(), bytes, best,
         bytes / best / 1e9, check);
  free(a); free(b); free(c);
  return 0;
}
