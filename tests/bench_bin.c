/* make bench-pyfai, our half: the analytic frame (bench_frame.h) binned at 64, 256 and 1024 bins
 * by pc_bin_annuli (neighbour test) and the robust binning `measure` uses, each timed against a
 * plain sum of the same two buffers in the same process (medians of interleaved runs, wall
 * clock, one thread), the robust binning through the scalar reference kernels (the code before
 * the fast 16-bit kernels, pc_annuli.reference_kernel), and the robust binning followed by the exact annular flux (pc_flux.c; its
 * geometry once per geometry, the setup). Writes DIR/frame.u16 and DIR/dark.u16 (raw, native order) for pyFAI and
 * DIR/ours.tsv: one line per method and bins with the times and the per-bin sums and counts;
 * tests/bench_pyfai.py prints the table. Usage: bench_bin DIR */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "bench_frame.h"
#include "bench_util.h"
#include "pc.h"

#define RUNS 9
static uint16_t frame[BF_W * BF_H], dark[BF_W * BF_H];
static pc_annuli annuli;
static pc_workspace ws;
static volatile int64_t sink;


static int write_raw(const char *dir, const char *name, const uint16_t *b, size_t n)
{
    char path[4096];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    FILE *fp = fopen(path, "wb");
    if (!fp || fwrite(b, sizeof b[0], n, fp) != n || fclose(fp) != 0) {
        fprintf(stderr, "bench_bin: cannot write %s\n", path);
        return 1;
    }
    return 0;
}

/* One line of ours.tsv: sums and what they are the sums of (counts, or for the exact flux the
 * exact areas), so that the table's means are sums / areas. */
static void print_line(FILE *out, const char *method, uint32_t bins, double setup_s, double frame_s,
                       double plain_s, const double *sums, const double *areas)
{
    fprintf(out, "ours\t%s\t%u\t1\t%.9g\t%.9g\t%.9g\t", method, bins, setup_s, frame_s, plain_s);
    for (uint32_t k = 0; k < bins; k++) fprintf(out, "%s%.17g", k ? "," : "", sums[k]);
    fputc('\t', out);
    for (uint32_t k = 0; k < bins; k++) fprintf(out, "%s%.17g", k ? "," : "", areas[k]);
    fputc('\n', out);
}

static void print_row(FILE *out, const char *method, uint32_t bins, double frame_s, double plain_s)
{
    static double counts[PC_MAX_BINS];
    for (uint32_t k = 0; k < bins; k++) counts[k] = annuli.count[k];
    print_line(out, method, bins, 0, frame_s, plain_s, annuli.sum, counts);
}

int main(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: bench_bin DIR\n");
        return 2;
    }
    bu_line_buffered();
    bf_render(frame, dark);
    const size_t n = (size_t)BF_W * BF_H;
    if (write_raw(argv[1], "frame.u16", frame, n) || write_raw(argv[1], "dark.u16", dark, n)) return 1;
    char path[4096];
    snprintf(path, sizeof path, "%s/ours.tsv", argv[1]);
    FILE *out = fopen(path, "w");
    if (!out) {
        fprintf(stderr, "bench_bin: cannot write %s\n", path);
        return 1;
    }
    pc_frame f = {frame, PC_PIXFMT_U16, BF_W, BF_H, BF_W, 65535};
    pc_frame d = f;
    d.data = dark;
    const uint32_t bin_counts[3] = {64, 256, 1024};
    for (int b = 0; b < 3; b++) {
        const uint32_t bins = bin_counts[b];
        double t_plain[RUNS], t_bin[RUNS], t_robust[RUNS], t_flux[RUNS], t_ref[RUNS];
        static double area[PC_MAX_BINS], mean_r2[PC_MAX_BINS], flux[PC_MAX_BINS], flux_err[PC_MAX_BINS];
        const double g0 = bu_now_s();
        pc_annulus_geometry(BF_CX, BF_CY, BF_W, BF_H, BF_R_MAX / bins, bins, area, mean_r2);
        const double setup_s = bu_now_s() - g0;
        for (int r = 0; r < RUNS; r++) {
            bu_progress("bench_bin: %u bins, run %d of %d", bins, r + 1, RUNS);
            double t0 = bu_now_s();
            sink = bf_plain_sum(frame, dark, n);
            double t1 = bu_now_s();
            pc_bin_annuli(&f, &d, BF_CX, BF_CY, BF_R_MAX, bins, 6.0, 1.0, 2.5, &annuli);
            double t2 = bu_now_s();
            pc_annuli_reset(&annuli, BF_R_MAX, bins);
            pc_bin_annuli_robust_add(&f, &d, BF_CX, BF_CY, 6.0, 1.0, 2.5, &ws.hist, &annuli);
            double t3 = bu_now_s();
            pc_annular_flux(&annuli, area, mean_r2, flux, flux_err);
            double t4 = bu_now_s();
            pc_annuli_reset(&annuli, BF_R_MAX, bins);
            annuli.reference_kernel = 1;
            pc_bin_annuli_robust_add(&f, &d, BF_CX, BF_CY, 6.0, 1.0, 2.5, &ws.hist, &annuli);
            double t5 = bu_now_s();
            t_plain[r] = t1 - t0; t_bin[r] = t2 - t1; t_robust[r] = t3 - t2; t_flux[r] = t4 - t2;
            t_ref[r] = t5 - t4;
        }
        double mp = bu_median(t_plain, RUNS);
        print_row(out, "robust binning, the scalar reference kernels", bins, bu_median(t_ref, RUNS), mp);
        pc_annuli_reset(&annuli, BF_R_MAX, bins);
        pc_bin_annuli_robust_add(&f, &d, BF_CX, BF_CY, 6.0, 1.0, 2.5, &ws.hist, &annuli);
        pc_annular_flux(&annuli, area, mean_r2, flux, flux_err);
        print_row(out, "robust binning (measure's), pixel centres", bins, bu_median(t_robust, RUNS), mp);
        print_line(out, "robust binning + exact annular flux (pc_annular_flux)", bins, setup_s,
                   bu_median(t_flux, RUNS), mp, flux, area);
        pc_bin_annuli(&f, &d, BF_CX, BF_CY, BF_R_MAX, bins, 6.0, 1.0, 2.5, &annuli);
        print_row(out, "pc_bin_annuli, neighbour test, pixel centres", bins, bu_median(t_bin, RUNS), mp);
    }
    if (fclose(out) != 0) {
        fprintf(stderr, "bench_bin: cannot write %s\n", path);
        return 1;
    }
    return 0;
}
