/* make bench-instr: instructions per pixel of each stage on the analytic frame (bench_frame.h),
 * counted by callgrind, a figure a loaded machine does not change. Run under
 *   valgrind --tool=callgrind --collect-atstart=no
 * each stage is collected alone and dumped under its name (CALLGRIND_DUMP_STATS_AT); the make
 * target divides each dump's total by the frame's pixels. Natively it runs each stage once. */
#include <stdio.h>
#include <valgrind/callgrind.h>
#include "bench_frame.h"
#include "pc.h"

static uint16_t frame[BF_W * BF_H], dark[BF_W * BF_H];
static pc_annuli annuli;
static pc_workspace ws;
static volatile int64_t sink;


#define STAGE(name, code) do { CALLGRIND_TOGGLE_COLLECT; code; CALLGRIND_TOGGLE_COLLECT; \
                               CALLGRIND_DUMP_STATS_AT(name); } while (0)

int main(void)
{
    bf_render(frame, dark);
    pc_frame f = {frame, PC_PIXFMT_U16, BF_W, BF_H, BF_W, 65535};
    pc_frame d = f;
    d.data = dark;
    pc_settings s;
    pc_settings_default(&s);
    pc_center c1, c2;
    pc_status st1 = PC_OK, st2 = PC_OK;
    double mean = 0, spread = 0;
    STAGE("plain_sum", sink = bf_plain_sum(frame, dark, (size_t)BF_W * BF_H));
    STAGE("dark_stats_reference", pc_dark_stats(&d, &mean, &spread));
    STAGE("dark_stats_u16", pc_dark_stats_u16(&d, &ws, &mean, &spread));
    STAGE("find_center_reference", st1 = pc_find_center_reference(&f, &d, &s, &ws, &c1));
    STAGE("find_center", st2 = pc_find_center(&f, &d, &s, &ws, &c2));
    STAGE("bin_annuli_256_reference_kernels", (pc_annuli_reset(&annuli, BF_R_MAX, 256), annuli.reference_kernel = 1,
                                               pc_bin_annuli_add(&f, &d, BF_CX, BF_CY, 6.0, 1.0, 2.5, &annuli)));
    STAGE("bin_robust_256_reference_kernels", (pc_annuli_reset(&annuli, BF_R_MAX, 256), annuli.reference_kernel = 1,
                                               pc_bin_annuli_robust_add(&f, &d, BF_CX, BF_CY, 6.0, 1.0, 2.5, &ws.hist, &annuli)));
    STAGE("bin_annuli_256", pc_bin_annuli(&f, &d, BF_CX, BF_CY, BF_R_MAX, 256, 6.0, 1.0, 2.5, &annuli));
    STAGE("bin_robust_256", (pc_annuli_reset(&annuli, BF_R_MAX, 256),
                             pc_bin_annuli_robust_add(&f, &d, BF_CX, BF_CY, 6.0, 1.0, 2.5, &ws.hist, &annuli)));
    static double area[PC_MAX_BINS], mean_r2[PC_MAX_BINS], flux[PC_MAX_BINS], flux_err[PC_MAX_BINS];
    STAGE("annulus_geometry_256", pc_annulus_geometry(BF_CX, BF_CY, BF_W, BF_H, BF_R_MAX / 256, 256, area, mean_r2));
    STAGE("annular_flux_256", pc_annular_flux(&annuli, area, mean_r2, flux, flux_err));
    if (st1 != PC_OK || st2 != PC_OK) {
        fprintf(stderr, "bench_instr: no centre found in the analytic frame\n");
        return 1;
    }
    printf("%ux%u frame, %u pixels; centre (%.4f, %.4f), true (%.4f, %.4f)\n", BF_W, BF_H,
           BF_W * BF_H, c2.x_px, c2.y_px, BF_CX, BF_CY);
    return 0;
}
