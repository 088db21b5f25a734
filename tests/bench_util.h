/* Timing helpers shared by the benchmarks and tu_run_scene: a monotonic clock in seconds and
 * the median of a few runs. Header-only, so that bench_sim links without the firmware. */
#ifndef BENCH_UTIL_H
#define BENCH_UTIL_H
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

static inline double bu_now_s(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static inline int bu_cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* The median of v[0..n) (n <= 64), v left as it was. */
static inline double bu_median(const double *v, int n)
{
    double c[64];
    if (n < 1) return 0;
    if (n > 64) n = 64;
    memcpy(c, v, (size_t)n * sizeof *c);
    qsort(c, (size_t)n, sizeof *c, bu_cmp_double);
    return c[n / 2];
}

/* `make bench` pipes the tables: stdout line-buffered, so each row shows as it is printed. */
static inline void bu_line_buffered(void) { setvbuf(stdout, NULL, _IOLBF, 0); }

/* A progress line on stderr ("bench_x: step k of n ..."), only when stderr is a terminal. */
__attribute__((format(printf, 1, 2))) static inline void bu_progress(const char *fmt, ...)
{
    if (!isatty(STDERR_FILENO))
        return;
    va_list ap;
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
}
#endif
