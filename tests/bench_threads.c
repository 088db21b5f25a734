/* make bench, threads: the binning (the robust binning `measure` uses, and the neighbour test
 * alone) and the centre search on 1 and on 2 threads (firmware's pool, thread_pool.c), on a
 * 4056x3040 16-bit pair built here (a saturated spot, a halo, shot and read noise), 256 bins.
 * Each stage's runs interleave the thread counts, RUNS of each; the table gives wall-clock
 * medians, the speed-up (1-thread median over 2-thread median) and the process's CPU time per
 * run beside it (on a shared machine wall time is what the other processes leave: a session
 * whose neighbours are busy may get one core for both threads). So the last column gives the
 * speed-up two free cores would give by the CPU times alone: the 1-thread CPU time over the
 * 2-thread run's critical path (its longest band, by the thread's own CPU clock, plus what ran
 * outside the bands: splitting and merging); memory bandwidth is not in it. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "test_noise.h"
#include "bench_util.h"
#include "pc.h"
#include "thread_pool.h"

#define W 4056
#define H 3040
#define CX 2011.4
#define CY 1533.8
#define RUNS 9
static uint16_t frame[W * H], dark[W * H];
static pc_annuli annuli;
static pc_workspace ws;
static pc_parallel par;

static double clock_s(clockid_t id)
{
    struct timespec t;
    clock_gettime(id, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}
static double cpu_s(void) { return clock_s(CLOCK_PROCESS_CPUTIME_ID); }

/* The pool's run with each band's CPU time (its thread's clock): the longest and the sum. */
typedef struct {
    pc_task task;
    void *arg;
    double part_s[PC_MAX_THREADS];
} timed_run;
static double band_max_s, band_sum_s; /* summed over the runs of one stage */

static void timed_task(void *arg, uint32_t part, uint32_t parts)
{
    timed_run *t = arg;
    const double t0 = clock_s(CLOCK_THREAD_CPUTIME_ID);
    t->task(t->arg, part, parts);
    t->part_s[part] = clock_s(CLOCK_THREAD_CPUTIME_ID) - t0;
}

static void run_timed(void *ctx, pc_task task, void *arg, uint32_t parts)
{
    timed_run t = {task, arg, {0}};
    fw_pool_run(ctx, timed_task, &t, parts);
    double mx = 0;
    for (uint32_t i = 0; i < parts; i++) {
        band_sum_s += t.part_s[i];
        mx = t.part_s[i] > mx ? t.part_s[i] : mx;
    }
    band_max_s += mx;
}

static uint64_t rng = 0x853c49e6748fea9bull;
static double urand(void) { return tn_uniform(&rng); }

static void render(void)
{
    for (uint32_t y = 0; y < H; y++)
        for (uint32_t x = 0; x < W; x++) {
            double dx = x + 0.5 - CX, dy = y + 0.5 - CY, r2 = dx * dx + dy * dy;
            double v = r2 < 12.0 * 12.0 ? 70000 : 20000.0 / (1.0 + r2 / (40.0 * 40.0));
            /* noise: a sum of uniforms, sd sqrt(v + 16) */
            double n = (urand() + urand() + urand() - 1.5) * 2.0 * sqrt(v + 16.0);
            v += 256 + n;
            frame[(size_t)y * W + x] = (uint16_t)(v < 0 ? 0 : v > 65535 ? 65535 : v);
            dark[(size_t)y * W + x] = (uint16_t)(256 + (urand() - 0.5) * 8);
        }
}

typedef enum { BIN_ROBUST, BIN_PLAIN, BIN_CFA, CENTER, CENTER_CFA, STAGES } stage;
static const char *const stage_name[STAGES] = {
    "binning, robust (measure's)", "binning, neighbour test", "binning, colour (RGGB, robust)",
    "centre search (16-bit mono)", "centre search (colour: the generic path)"};
static pc_annuli cfa_annuli[PC_MAX_CHANNELS];

static void run_stage(stage s, uint32_t threads, const pc_frame *f, const pc_frame *d)
{
    par.threads = threads;
    pc_parallel *p = threads > 1 ? &par : NULL;
    if (s == CENTER || s == CENTER_CFA) {
        pc_settings set;
        pc_settings_default(&set);
        set.cfa = s == CENTER_CFA ? PC_CFA_RGGB : PC_CFA_MONO;
        const double scale[PC_MAX_CHANNELS] = {1, 1, 1};
        pc_center c;
        ws.parallel = p;
        if (pc_find_center_cfa(f, d, &set, scale, &ws, &c) != PC_OK || fabs(c.x_px - CX) > 0.5) {
            fprintf(stderr, "bench_threads: the centre search missed the spot\n");
            exit(1);
        }
        ws.parallel = NULL;
        return;
    }
    if (s == BIN_CFA) {
        pc_annulus_hist *const h[PC_MAX_CHANNELS] = {&ws.hist, &ws.hist_gb[0], &ws.hist_gb[1]};
        pc_annuli *const a[PC_MAX_CHANNELS] = {&cfa_annuli[0], &cfa_annuli[1], &cfa_annuli[2]};
        for (int ch = 0; ch < PC_MAX_CHANNELS; ch++) pc_annuli_reset(a[ch], 1500, 256);
        pc_bin_annuli_cfa_add_parallel(f, d, PC_CFA_RGGB, CX, CY, 5, 1, 3, 1, h, a, p);
        return;
    }
    pc_annuli_reset(&annuli, 1500, 256);
    pc_bin_annuli_add_parallel(f, d, CX, CY, 5, 1, 3, s == BIN_ROBUST, &ws.hist, &annuli, p);
}

int main(void)
{
    bu_line_buffered();
    char err[256];
    if (fw_pool_start(2, err, sizeof err)) {
        fprintf(stderr, "bench_threads: %s\n", err);
        return 1;
    }
    par.run = run_timed;
    render();
    const pc_frame f = {frame, PC_PIXFMT_U16, W, H, W, 65535}, d = {dark, PC_PIXFMT_U16, W, H, W, 65535};
    printf("threads: %dx%d 16-bit pair, 256 bins, %d interleaved runs each, wall-clock medians "
           "(CPU time per run beside them)\n", W, H, RUNS);
    printf("| stage | 1 thread, ms | 2 threads, ms | speed-up | CPU 1 thread, ms | CPU 2 threads, ms | "
           "speed-up on 2 free cores, by CPU time |\n");
    printf("|---|---|---|---|---|---|---|\n");
    for (stage s = 0; s < STAGES; s++) {
        double t[2][RUNS], c[2][RUNS], path[RUNS];
        run_stage(s, 1, &f, &d); /* warm: the accumulators' pages */
        run_stage(s, 2, &f, &d);
        for (int r = 0; r < RUNS; r++)
            for (int k = 0; k < 2; k++) {
                const uint32_t threads = (r & 1) ? 2u - (uint32_t)k : 1u + (uint32_t)k;
                band_max_s = band_sum_s = 0;
                const double c0 = cpu_s(), t0 = bu_now_s();
                run_stage(s, threads, &f, &d);
                t[threads - 1][r] = bu_now_s() - t0;
                c[threads - 1][r] = cpu_s() - c0;
                if (threads == 2) path[r] = c[1][r] - band_sum_s + band_max_s;
            }
        const double m1 = bu_median(t[0], RUNS), m2 = bu_median(t[1], RUNS);
        const double c1 = bu_median(c[0], RUNS);
        printf("| %s | %.1f | %.1f | %.2f | %.1f | %.1f | %.2f |\n", stage_name[s], 1e3 * m1,
               1e3 * m2, m1 / m2, 1e3 * c1, 1e3 * bu_median(c[1], RUNS), c1 / bu_median(path, RUNS));
    }
    fw_pool_stop();
    return 0;
}
