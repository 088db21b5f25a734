/* make bench, simulator part: what each effect of the simulated bench (hal/sim/) adds to a
 * 2028x1520 frame, as a ratio to the single-scattering baseline (the seven classic stages of
 * hg09_12bit.scene) measured in the same process, medians of interleaved runs since the
 * machines are shared and noisy; and the Monte Carlo's error against its photon count. */
#include <malloc.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include "hal.h"
#include "sim/sim.h"
#include "bench_util.h"

#define RUNS 5
#define W 2028
#define H 1520
static uint16_t frame[3 * W * H];

/* One bench from scratch: creation (tables, fixed patterns) and the first light-on frame
 * (optics map, Monte Carlo), then three more frames (the sensor stages alone: the optics are
 * computed once per bench), their median. */
static int time_scene(const struct sim_scene *s, double *t_first, double *t_next)
{
    char err[256];
    struct sim_bench *b;
    struct hal_camera cam;
    struct hal_light light;
    double t0 = bu_now_s();
    if (sim_bench_create(s, &b, err, sizeof err) != 0) {
        fprintf(stderr, "bench_sim: %s\n", err);
        return -1;
    }
    hal_pixfmt fmt = sim_scene_has(s, SIM_FX_BAYER) ? HAL_PIXFMT_RGB16_PLANAR : HAL_PIXFMT_MONO16;
    if (sim_camera_init(&cam, b) || sim_light_init(&light, b) || hal_camera_configure(&cam, W, H, fmt) ||
        hal_light_set(&light, 1) || hal_camera_capture(&cam, frame, sizeof frame, 0, NULL)) {
        fprintf(stderr, "bench_sim: capture failed\n");
        sim_bench_destroy(b);
        return -1;
    }
    double t1 = bu_now_s(), t_n[3];
    for (int k = 0; k < 3; k++) {
        double a = bu_now_s();
        if (hal_camera_capture(&cam, frame, sizeof frame, 0, NULL)) {
            sim_bench_destroy(b);
            return -1;
        }
        t_n[k] = bu_now_s() - a;
    }
    sim_bench_destroy(b);
    *t_first = t1 - t0;
    *t_next = bu_median(t_n, 3);
    return 0;
}

struct variant {
    const char *name, *what;
    void (*edit)(struct sim_scene *);
};

static void e_none(struct sim_scene *s) { (void)s; }
static void e_ms(struct sim_scene *s)
{
    s->effects |= 1u << SIM_FX_MULTIPLE_SCATTERING;
    s->ms_photons = 1000000;
}
static void e_glare(struct sim_scene *s) { s->effects |= 1u << SIM_FX_GLARE; }
static void e_vig(struct sim_scene *s) { s->effects |= 1u << SIM_FX_VIGNETTING; }
static void e_fpn(struct sim_scene *s) { s->effects |= 1u << SIM_FX_FIXED_PATTERN; }
static void e_hot(struct sim_scene *s) { s->effects |= 1u << SIM_FX_HOT_PIXELS; }
static void e_dead(struct sim_scene *s) { s->effects |= 1u << SIM_FX_DEAD_PIXELS; }
static void e_prnu(struct sim_scene *s) { s->effects |= 1u << SIM_FX_PRNU; }
static void e_dark(struct sim_scene *s) { s->effects |= 1u << SIM_FX_DARK_CURRENT; }
static void e_bayer(struct sim_scene *s) { s->effects |= 1u << SIM_FX_BAYER; }
static void e_tilt(struct sim_scene *s)
{
    s->effects |= 1u << SIM_FX_BEAM_TILT;
    s->beam_tilt_deg = 3.0;
    s->beam_tilt_azimuth_deg = 30.0;
}
static void e_glass(struct sim_scene *s) { s->effects |= 1u << SIM_FX_GLASS_BOTTOM; }
static void e_rot(struct sim_scene *s)
{
    s->effects |= 1u << SIM_FX_CAMERA_ROTATION;
    s->camera_rotation_deg = 7.0;
}
static void e_water(struct sim_scene *s)
{
    s->medium_none = 1;
    s->ss_per_mm = 0.0;
    s->st_per_mm = 0.0005;
    for (int c = 0; c < SIM_CHANNELS; c++) {
        s->chan[c].medium_none = 1;
        s->chan[c].ss_per_mm = 0.0;
        s->chan[c].st_per_mm = 0.0005;
    }
}
static void e_all(struct sim_scene *s)
{
    e_ms(s);
    e_glare(s);
    e_vig(s);
    e_fpn(s);
    e_hot(s);
    e_dead(s);
    e_prnu(s);
    e_dark(s);
    e_tilt(s);
    e_rot(s);
}

static const struct variant variants[] = {
    {"single scattering (baseline)", "hg09_12bit: halo, spot, shot and read noise, black, 12 bit", e_none},
    {"+ multiple_scattering", "1e6 photons, orders 2 and up", e_ms},
    {"+ glare", "PSF of the spot: grid profile", e_glare},
    {"+ vignetting", "cos^4 per pixel", e_vig},
    {"+ fixed_pattern", "per-pixel offsets", e_fpn},
    {"+ hot_pixels", "defect map", e_hot},
    {"+ dead_pixels", "defect map", e_dead},
    {"+ prnu", "per-pixel gain", e_prnu},
    {"+ dark_current", "per pixel, with its shot noise", e_dark},
    {"+ bayer", "three media, RGB16_PLANAR out", e_bayer},
    {"+ beam_tilt", "3 deg: azimuthal harmonics", e_tilt},
    {"+ glass_bottom", "3 mm, n 1.5", e_glass},
    {"+ camera_rotation", "7 deg", e_rot},
    {"medium none (clear water)", "spot only", e_water},
    {"all but bayer and glass", "MS 1e6, glare, vignetting, patterns, tilt, rotation", e_all},
};
#define NV (sizeof variants / sizeof variants[0])

/* ---- the Monte Carlo's error against its photon count ---- */
static void ms_accuracy(const struct sim_scene *base)
{
    static const uint64_t counts[] = {10000, 30000, 100000, 300000, 1000000, 3000000};
    const int nc = (int)(sizeof counts / sizeof counts[0]);
    const uint64_t ref_photons = 10000000;
    static struct sim_scene s;
    s = *base;
    s.effects = (1u << SIM_FX_SINGLE_SCATTERING) | (1u << SIM_FX_MULTIPLE_SCATTERING);
    s.ss_per_mm = 0.002; /* ms_hg09_moderate: ss Z = 0.1 */
    s.st_per_mm = 0.0025;
    s.ms_min_order = 2;
    char err[256];
    /* the reference tally, another seed, 10^7 photons */
    struct sim_bench *ref;
    s.ms_photons = ref_photons;
    s.seed = 777;
    if (sim_bench_create(&s, &ref, err, sizeof err) != 0) {
        fprintf(stderr, "bench_sim: %s\n", err);
        return;
    }
    static struct sim_ms_stats rs;
    bu_progress("bench_sim: multiple scattering, the %.0e-photon reference", (double)ref_photons);
    double t0 = bu_now_s();
    sim_bench_ms_stats(ref, 0, &rs);
    double t_ref = bu_now_s() - t0;
    /* bins from 1.5 to 35 degrees, the pipeline's range */
    uint32_t k0 = (uint32_t)(s.depth_mm * tan(1.5 * M_PI / 180.0) / rs.bin_mm);
    uint32_t k1 = (uint32_t)(s.depth_mm * tan(35.0 * M_PI / 180.0) / rs.bin_mm);
    if (k1 > rs.n_bins)
        k1 = rs.n_bins;
    printf("\nmultiple scattering (ss Z = 0.1, HG 0.9, orders >= 2), tally in %.2f mm bins over 1.5-35 deg (%u bins);\n"
           "error of the tally = its standard error from the photons' spread (median over the bins), checked\n"
           "against a %.0e-photon reference run with another seed (RMS of the relative difference); the\n"
           "multiply scattered light is ~5 %% of the halo here, so its error in the pixels is ~20x smaller.\n",
           rs.bin_mm, k1 - k0, (double)ref_photons);
    printf("| photons | time s | median rel. std. error per bin | RMS rel. difference to the reference | "
           "error of all orders >= 2 |\n|---|---|---|---|---|\n");
    double a_fit = 0.0; /* median error ~ a / sqrt(N) */
    for (int c = 0; c < nc; c++) {
        struct sim_bench *b;
        bu_progress("bench_sim: multiple scattering, %.0e photons (%d of %d)", (double)counts[c], c + 1, nc);
        s.ms_photons = counts[c];
        s.seed = 1 + (uint64_t)c;
        if (sim_bench_create(&s, &b, err, sizeof err) != 0)
            break;
        static struct sim_ms_stats st;
        double t = bu_now_s();
        sim_bench_ms_stats(b, 0, &st);
        t = bu_now_s() - t;
        static double rel[4096];
        double d2 = 0.0, tot = 0.0, tot_sd = 0.0; /* orders correlate: their sds add */
        uint32_t n = 0;
        for (uint32_t k = k0; k < k1 && n < 4096; k++) {
            if (st.bin_e_per_us[k] <= 0.0)
                continue;
            rel[n++] = st.bin_err_e_per_us[k] / st.bin_e_per_us[k];
            double diff = (st.bin_e_per_us[k] - rs.bin_e_per_us[k]) / rs.bin_e_per_us[k];
            /* the reference's own variance, subtracted (it is 1 / (10^7 / N) of this run's) */
            d2 += diff * diff - pow(rs.bin_err_e_per_us[k] / rs.bin_e_per_us[k], 2.0);
        }
        for (int k = 2; k < SIM_MS_ORDERS; k++) {
            tot += st.order_e_per_us[k];
            tot_sd += st.order_err_e_per_us[k];
        }
        qsort(rel, n, sizeof *rel, bu_cmp_double);
        double med = n ? rel[n / 2] : NAN; /* no bin with light: nan, not a stale read */
        a_fit += med * sqrt((double)counts[c]) / nc;
        printf("| %.0e | %.3f | %.2f %% | %.2f %% | %.3f %% |\n", (double)counts[c], t, 100.0 * med,
               100.0 * sqrt(fmax(d2, 0.0) / (k1 - k0)), 100.0 * tot_sd / tot);
        sim_bench_destroy(b);
    }
    double n1 = pow(a_fit / 0.01, 2.0), n01 = pow(a_fit / 0.001, 2.0);
    double per_photon = t_ref / (double)ref_photons;
    printf("\nmedian bin error ~ %.2f / sqrt(photons): 1 %% takes %.1e photons (%.2f s), 0.1 %% takes %.1e photons "
           "(%.0f s); %.0f ns per photon\n",
           a_fit, n1, n1 * per_photon, n01, n01 * per_photon, 1e9 * per_photon);
    sim_bench_destroy(ref);
}

int main(void)
{
    bu_line_buffered();
    /* keep freed memory in the heap: every bench after the first gets warm pages, so the runs
     * compare computation, not the order in which the kernel hands out fresh pages (glibc) */
    mallopt(M_MMAP_THRESHOLD, 512 << 20);
    mallopt(M_TRIM_THRESHOLD, 1 << 30);
    static struct sim_scene base; /* about 330 KB */
    char err[256];
    if (sim_scene_load("tests/scenes/hg09_12bit.scene", &base, err, sizeof err) != 0) {
        fprintf(stderr, "bench_sim: %s\n", err);
        return 1;
    }
    /* each variant right after its own baseline run, the ratio taken pair by pair: the noise
     * of a shared machine (and of a fresh process's page faults) cancels in the ratio; a
     * variant's runs in a row, so its row prints when it is done (stdout line-buffered) */
    static double first[NV][RUNS], next[NV][RUNS], r_first[NV][RUNS], r_next[NV][RUNS];
    double warm_f, warm_n;
    if (time_scene(&base, &warm_f, &warm_n) != 0)
        return 1;
    printf("simulated bench, one %dx%d scene (hg09_12bit), medians of %d runs, each right after a baseline run\n", W,
           H, RUNS);
    printf("first frame = bench creation + first light-on capture (the optics are computed then, once);\n"
           "next frame = a further capture, median of 3 (the sensor stages: noise, patterns,\n"
           "quantisation); ratios are medians of each run's ratio to the baseline run just before it\n\n");
    printf("| scene | first frame ms | ratio | added ms | next frame ms | ratio | what |\n"
           "|---|---|---|---|---|---|---|\n");
    for (size_t v = 0; v < NV; v++) {
        for (int r = 0; r < RUNS; r++) {
            bu_progress("bench_sim: %s (%zu of %zu), run %d of %d", variants[v].name, v + 1, (size_t)NV, r + 1,
                        RUNS);
            static struct sim_scene s;
            s = base;
            variants[v].edit(&s);
            double bf, bn;
            if (time_scene(&base, &bf, &bn) != 0 || time_scene(&s, &first[v][r], &next[v][r]) != 0)
                return 1;
            r_first[v][r] = first[v][r] / bf;
            r_next[v][r] = next[v][r] / bn;
        }
        double b1 = bu_median(first[0], RUNS);
        double f = bu_median(first[v], RUNS), n = bu_median(next[v], RUNS);
        double rf = bu_median(r_first[v], RUNS), rn = bu_median(r_next[v], RUNS);
        printf("| %s | %.0f | %.2f | %+.0f | %.0f | %.2f | %s |\n", variants[v].name, 1e3 * f, rf,
               1e3 * b1 * (rf - 1.0), 1e3 * n, rn, variants[v].what);
    }
    double b1 = bu_median(first[0], RUNS), b2 = bu_median(next[0], RUNS);
    printf("\nsingle scattering alone: %.0f ms for the first 2028x1520 frame, %.0f ms for each further one\n",
           1e3 * b1, 1e3 * b2);
    ms_accuracy(&base);
    return 0;
}
