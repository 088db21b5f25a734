/* make bench, pipeline part: time of each stage on a 2028x1520 frame of the simulated bench,
 * as ratios against baselines run in the same process (medians of interleaved runs), since
 * the machines are shared and noisy. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "hal.h"
#include "pc.h"
#include "sim/sim.h"
#include "bench_util.h"
#include "testutil.h"
static pc_annuli tu_annuli; /* the binning stage on its own */

#define RUNS 9
static uint16_t frame[2028 * 1520], dark[2028 * 1520];
static pc_workspace ws;
static pc_result res;
static pc_annuli naive;

/* The obvious binning: a sqrt and a division per pixel, no neighbour test. */
static void bin_naive(const pc_frame *f, const pc_frame *d, double cx, double cy, double r_max,
                      uint32_t bins, pc_annuli *a)
{
    memset(a, 0, sizeof *a);
    a->bins = bins;
    a->dr_px = r_max / bins;
    const uint16_t *fp = f->data, *dp = d->data;
    for (uint32_t y = 0; y < f->height; y++)
        for (uint32_t x = 0; x < f->width; x++) {
            double dx = x + 0.5 - cx, dy = y + 0.5 - cy, r = sqrt(dx * dx + dy * dy);
            if (r >= r_max) continue;
            size_t i = (size_t)y * f->stride + x;
            if (fp[i] >= f->saturation_dn) { a->saturated[(uint32_t)(r / a->dr_px)]++; continue; }
            uint32_t k = (uint32_t)(r / a->dr_px);
            double v = (double)fp[i] - dp[i];
            a->sum[k] += v;
            a->sum_sq[k] += v * v;
            a->count[k]++;
        }
}

/* This process's CPU time, s: on a shared machine steadier than the wall clock. */
static double cpu_s(void)
{
    struct timespec t;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* RMS of log p over the valid bins in 1.5-35 degrees, the scale removed. */
static double rms_error(struct sim_bench *b)
{
    static double truth[PC_MAX_BINS];
    static uint8_t use[PC_MAX_BINS];
    for (uint32_t k = 0; k < res.bins; k++) {
        use[k] = (uint8_t)(res.valid[k] && res.theta_deg[k] >= 1.5 && res.theta_deg[k] <= 35.0);
        truth[k] = sim_bench_truth_p(b, res.theta_deg[k]);
    }
    size_t used;
    return tu_rms_log_error(res.p, truth, use, res.bins, &used);
}

/* Robust annular statistics against the old binning (neighbour test alone), on the clean frame
 * and with 5 % defects (all four kinds, half in 3x3 clusters, frame only): RMS error through
 * pc_measure, binning time and pc_measure time as ratios against the old in the same process. */
static int robust_rows(struct sim_bench *b, const struct sim_scene *sc, const pc_frame *f,
                       const pc_frame *d, const pc_settings *s0)
{
    static uint16_t defective[2028 * 1520];
    memcpy(defective, frame, sizeof defective);
    tu_defects def = {0.05, 0.5, 3, 1, (uint16_t)f->saturation_dn, (uint16_t)sc->black_level_dn, 0};
    tu_defect_counts n;
    if (tu_add_defects(defective, sc->width_px, sc->height_px, &def, &n) != 0) return 1;
    pc_frame fd = *f;
    fd.data = defective;
    printf("\nrobust annular statistics against the old binning (neighbour test alone), CPU time, "
           "medians of %d interleaved runs; RMS of log p over 1.5-35 deg, scale removed\n", RUNS);
    printf("| frame | binning | RMS error | bins valid in range | binning ms | ratio | pc_measure ms | ratio |\n"
           "|---|---|---|---|---|---|---|---|\n");
    const double cx = sc->beam_x_px, cy = sc->beam_y_px, r_max = 747.0;
    for (int which = 0; which < 2; which++) {
        const pc_frame *fr = which ? &fd : f;
        double tb[2][RUNS], tm[2][RUNS], rms[2] = {0, 0};
        uint32_t valid[2] = {0, 0}, in_range = 0;
        for (int r = 0; r < RUNS; r++) {
            bu_progress("bench_pipeline: robust binning, %s frame, run %d of %d", which ? "defective" : "clean",
                        r + 1, RUNS);
            for (int robust = 0; robust < 2; robust++) {
                pc_settings s = *s0;
                s.robust_annuli = robust;
                double t0 = cpu_s();
                pc_annuli_reset(&tu_annuli, r_max, 256);
                if (robust) pc_bin_annuli_robust_add(fr, d, cx, cy, 6.0, 1.0, 2.5, &ws.hist, &tu_annuli);
                else pc_bin_annuli_add(fr, d, cx, cy, 6.0, 1.0, 2.5, &tu_annuli);
                double t1 = cpu_s();
                pc_status st = pc_measure(tu_measurement(), fr, d, &s, &ws, &res);
                double t2 = cpu_s();
                tb[robust][r] = t1 - t0;
                tm[robust][r] = t2 - t1;
                if (r == 0) {
                    rms[robust] = st == PC_OK ? rms_error(b) : INFINITY;
                    valid[robust] = 0;
                    in_range = 0;
                    for (uint32_t k = 0; k < res.bins; k++) {
                        int in = res.theta_deg[k] >= 1.5 && res.theta_deg[k] <= 35.0;
                        in_range += (uint32_t)in;
                        valid[robust] += (uint32_t)(in && res.valid[k] && st == PC_OK);
                    }
                }
            }
        }
        const double b0 = bu_median(tb[0], RUNS), m0 = bu_median(tm[0], RUNS);
        for (int robust = 0; robust < 2; robust++) {
            const double bb = bu_median(tb[robust], RUNS), mm = bu_median(tm[robust], RUNS);
            char err[32];
            if (isfinite(rms[robust])) snprintf(err, sizeof err, "%.3f %%", 100 * rms[robust]);
            else snprintf(err, sizeof err, "none (no valid bin)");
            printf("| %s | %s | %s | %u of %u | %.1f | %.2f | %.1f | %.2f |\n",
                   which ? "5 % defects (stuck, hot, dead at black and 0; half in 3x3 clusters)" : "clean",
                   robust ? "robust (default)" : "old: neighbour test alone", err,
                   valid[robust], in_range, 1e3 * bb, bb / b0, 1e3 * mm, mm / m0);
        }
    }
    printf("(%u defective pixels; the robust run rejected %u)\n", n.total, res.pixels_outlier);
    return 0;
}

/* The colour pass (issue 11) against mono on one Bayer frame (bayer_white_led_12bit, RGGB):
 * the robust binning into three channels' annuli in one pass against the mono robust binning,
 * and the whole measurement (three inversions and fits) against a mono one, CPU time, medians
 * of interleaved runs in this process. */
static pc_annuli colour_annuli[PC_MAX_CHANNELS];
static pc_result colour_res[PC_MAX_CHANNELS];
static int colour_rows(void)
{
    char err[512];
    static struct sim_scene sc;
    static uint16_t cf[2028 * 1520], cd[2028 * 1520];
    if (sim_scene_load("tests/scenes/bayer_white_led_12bit.scene", &sc, err, sizeof err)) {
        fprintf(stderr, "%s\n", err);
        return 1;
    }
    struct sim_bench *b;
    if (sim_bench_create(&sc, &b, err, sizeof err)) { fprintf(stderr, "%s\n", err); return 1; }
    struct hal_camera cam;
    struct hal_light light;
    struct hal_frame_info fi;
    sim_camera_init(&cam, b);
    sim_light_init(&light, b);
    if (hal_camera_configure(&cam, sc.width_px, sc.height_px, HAL_PIXFMT_MONO16) ||
        hal_camera_set_exposure_us(&cam, sc.exposure_us) || hal_light_set(&light, 0) ||
        hal_camera_capture(&cam, cd, sizeof cd, 0, &fi) || hal_light_set(&light, 1) ||
        hal_camera_capture(&cam, cf, sizeof cf, 0, &fi)) {
        fprintf(stderr, "bench: simulated capture failed\n");
        return 1;
    }
    sim_bench_destroy(b);
    pc_frame f = {cf, PC_PIXFMT_U16, sc.width_px, sc.height_px, sc.width_px, fi.saturation_dn};
    pc_frame d = f;
    d.data = cd;
    pc_settings mono, colour;
    pc_settings_default(&mono);
    mono.st_per_mm = sc.st_per_mm;
    mono.read_noise_dn = 2.5;
    colour = mono;
    colour.cfa = PC_CFA_RGGB;
    pc_annulus_hist *const hist[PC_MAX_CHANNELS] = {&ws.hist, &ws.hist_gb[0], &ws.hist_gb[1]};
    pc_annuli *const out[PC_MAX_CHANNELS] = {&colour_annuli[0], &colour_annuli[1], &colour_annuli[2]};
    const double cx = sc.beam_x_px, cy = sc.beam_y_px, r_max = 747.0;
    double t_mb[RUNS], t_cb[RUNS], t_mm[RUNS], t_cm[RUNS];
    pc_bracket br;
    pc_bracket_single(&br, 1);
    br.ms_correction = 0;
    for (int r = 0; r < RUNS; r++) {
        double t0 = cpu_s();
        pc_annuli_reset(&tu_annuli, r_max, 256);
        pc_bin_annuli_robust_add(&f, &d, cx, cy, 6.0, 1.0, 2.5, &ws.hist, &tu_annuli);
        double t1 = cpu_s();
        for (int ch = 0; ch < PC_MAX_CHANNELS; ch++) pc_annuli_reset(out[ch], r_max, 256);
        pc_bin_annuli_cfa_add(&f, &d, PC_CFA_RGGB, cx, cy, 6.0, 1.0, 2.5, 1, hist, out);
        double t2 = cpu_s();
        /* the mosaic as mono: a result it may not fit well; its cost is what is compared */
        const pc_status mono_st = pc_measure(tu_measurement(), &f, &d, &mono, &ws, &res);
        if (mono_st != PC_OK && mono_st != PC_ERR_NO_DATA) return 1;
        double t3 = cpu_s();
        pc_measurement *m = tu_measurement();
        if (pc_measurement_init(m, &colour, &br, NULL, &ws, NULL, 0) != PC_OK ||
            pc_measurement_add_pair(m, &f, &d, 1) != PC_OK)
            return 1;
        for (uint32_t ch = 0; ch < PC_MAX_CHANNELS; ch++)
            if (pc_measurement_finish_channel(m, ch, &colour_res[ch]) != PC_OK) return 1;
        double t4 = cpu_s();
        t_mb[r] = t1 - t0; t_cb[r] = t2 - t1; t_mm[r] = t3 - t2; t_cm[r] = t4 - t3;
    }
    double mb = bu_median(t_mb, RUNS), cb = bu_median(t_cb, RUNS);
    double mm = bu_median(t_mm, RUNS), cm = bu_median(t_cm, RUNS);
    printf("\ncolour pass against mono on one %ux%u RGGB frame (bayer_white_led_12bit), CPU time, "
           "medians of %d interleaved runs\n", sc.width_px, sc.height_px, RUNS);
    printf("| stage | mono ms | colour ms | ratio |\n|---|---|---|---|\n");
    printf("| robust binning (histogram pass + binning pass) | %.1f | %.1f | %.2f |\n", 1e3 * mb,
           1e3 * cb, cb / mb);
    printf("| one pair, whole (colour: three inversions and fits) | %.1f | %.1f | %.2f |\n", 1e3 * mm,
           1e3 * cm, cm / mm);
    printf("(colour: g r %.4f, g %.4f, b %.4f; mono on the mosaic: g %.4f, chi2_red %.3g)\n",
           colour_res[0].fit.g, colour_res[1].fit.g, colour_res[2].fit.g, res.fit.g, res.fit.chi2_red);
    return 0;
}

int main(void)
{
    bu_line_buffered();
    char err[512];
    static struct sim_scene scene;
    if (sim_scene_load("tests/scenes/milk_hg09.scene", &scene, err, sizeof err)) { fprintf(stderr, "%s\n", err); return 1; }
    struct sim_bench *b;
    if (sim_bench_create(&scene, &b, err, sizeof err)) { fprintf(stderr, "%s\n", err); return 1; }
    struct hal_camera cam;
    struct hal_light light;
    struct hal_frame_info fi;
    sim_camera_init(&cam, b);
    sim_light_init(&light, b);
    if (hal_camera_configure(&cam, scene.width_px, scene.height_px, HAL_PIXFMT_MONO16) ||
        hal_camera_set_exposure_us(&cam, scene.exposure_us) || hal_light_set(&light, 0) ||
        hal_camera_capture(&cam, dark, sizeof dark, 0, &fi) || hal_light_set(&light, 1) ||
        hal_camera_capture(&cam, frame, sizeof frame, 0, &fi)) {
        fprintf(stderr, "bench: simulated capture failed\n");
        return 1;
    }
    pc_frame f = {frame, PC_PIXFMT_U16, scene.width_px, scene.height_px, scene.width_px, fi.saturation_dn};
    pc_frame d = f;
    d.data = dark;
    pc_settings s;
    pc_settings_default(&s);
    s.st_per_mm = scene.st_per_mm;
    s.read_noise_dn = 2.5;
    const double cx = scene.beam_x_px, cy = scene.beam_y_px, r_max = 747.0;

    double t_naive[RUNS], t_bin[RUNS], t_bin_noout[RUNS], t_center[RUNS], t_center_ref[RUNS], t_measure[RUNS];
    for (int r = 0; r < RUNS; r++) {
        bu_progress("bench_pipeline: stages, run %d of %d", r + 1, RUNS);
        double t0 = bu_now_s();
        bin_naive(&f, &d, cx, cy, r_max, 256, &naive);
        double t1 = bu_now_s();
        pc_bin_annuli(&f, &d, cx, cy, r_max, 256, 6.0, 1.0, 2.5, &tu_annuli);
        double t2 = bu_now_s();
        pc_bin_annuli(&f, &d, cx, cy, r_max, 256, 0.0, 1.0, 2.5, &tu_annuli);
        double t3 = bu_now_s();
        pc_center c;
        if (pc_find_center(&f, &d, &s, &ws, &c) != PC_OK) return 1;
        double t4 = bu_now_s();
        if (pc_measure(tu_measurement(), &f, &d, &s, &ws, &res) != PC_OK) return 1;
        double t5 = bu_now_s();
        pc_center cr;
        if (pc_find_center_reference(&f, &d, &s, &ws, &cr) != PC_OK) return 1;
        double t6 = bu_now_s();
        t_naive[r] = t1 - t0; t_bin[r] = t2 - t1; t_bin_noout[r] = t3 - t2;
        t_center[r] = t4 - t3; t_measure[r] = t5 - t4; t_center_ref[r] = t6 - t5;
    }
    double mn = bu_median(t_naive, RUNS), mb = bu_median(t_bin, RUNS), mo = bu_median(t_bin_noout, RUNS);
    double mc = bu_median(t_center, RUNS), mm = bu_median(t_measure, RUNS);
    printf("pipeline on a %ux%u frame (milk_hg09), medians of %d interleaved runs\n",
           scene.width_px, scene.height_px, RUNS);
    printf("| stage | median ms | ratio to the naive binning |\n|---|---|---|\n");
    printf("| naive binning (sqrt + division per pixel, no outlier test): baseline | %.1f | 1.00 |\n", 1e3 * mn);
    printf("| pc_bin_annuli, outlier test off | %.1f | %.2f |\n", 1e3 * mo, mo / mn);
    printf("| pc_bin_annuli, hot/dead neighbour test on (the single pass; robust rows below) | %.1f | %.2f |\n", 1e3 * mb, mb / mn);
    double mcr = bu_median(t_center_ref, RUNS);
    printf("| pc_find_center_reference (the scalar search through the per-sample accessor) | %.1f | %.2f |\n", 1e3 * mcr, mcr / mn);
    printf("| pc_find_center (16-bit fast path; %.2f of the scalar one) | %.1f | %.2f |\n", mc / mcr, 1e3 * mc, mc / mn);
    printf("| pc_measure (pc_measurement, one pair), whole | %.1f | %.2f |\n", 1e3 * mm, mm / mn);
    printf("(result: g = %.4f +- %.4f, %u valid bins)\n", res.fit.g, res.fit.g_err, res.n_valid);
    if (robust_rows(b, &scene, &f, &d, &s) != 0) return 1;
    sim_bench_destroy(b);
    if (colour_rows() != 0) return 1;
    return 0;
}
