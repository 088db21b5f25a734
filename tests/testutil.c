#include "testutil.h"
#include <math.h>
#include <stdarg.h>
#include <sys/wait.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "commands.h"

int tu_read_csv(const char *path, int ncols, double **cols, int cap)
{
    FILE *f = fopen(path, "r");
    if (!f)
        return -1;
    char line[4096];
    int rows = 0;
    do { /* comment lines (a result set's "# measurement_id=...") before the header */
        if (!fgets(line, sizeof line, f)) {
            fclose(f);
            return -1;
        }
    } while (line[0] == '#');
    while (rows < cap && fgets(line, sizeof line, f)) {
        char *s = line;
        if (*s == '\n' || *s == '#')
            continue;
        for (int c = 0; c < ncols; c++) {
            char *end;
            double v = strtod(s, &end);
            if (end == s) {
                fclose(f);
                return -1;
            }
            cols[c][rows] = v;
            s = end;
            if (*s == ',')
                s++;
        }
        rows++;
    }
    fclose(f);
    return rows;
}

double tu_rms_log_error(const double *p, const double *truth, const uint8_t *use, size_t n, size_t *used)
{
    double mean = 0.0;
    size_t k = 0;
    for (size_t i = 0; i < n; i++)
        if (use[i] && p[i] > 0 && truth[i] > 0) {
            mean += log(p[i] / truth[i]);
            k++;
        }
    if (used)
        *used = k;
    if (k == 0)
        return INFINITY;
    mean /= (double)k;
    double ss = 0.0;
    for (size_t i = 0; i < n; i++)
        if (use[i] && p[i] > 0 && truth[i] > 0) {
            double d = log(p[i] / truth[i]) - mean;
            ss += d * d;
        }
    return sqrt(ss / (double)k);
}

uint16_t tu_crc16(const uint8_t *p, size_t n)
{
    uint16_t c = 0xFFFF;
    for (size_t i = 0; i < n; i++) {
        c ^= p[i];
        for (int b = 0; b < 8; b++)
            c = (c & 1u) ? (uint16_t)((c >> 1) ^ 0xA001u) : (uint16_t)(c >> 1);
    }
    return c;
}

const char *tu_path(const char *rel)
{
    return rel;
}

const char *tu_build_dir(void)
{
    const char *b = getenv("BUILD");
    return b && *b ? b : "build";
}

const char *tu_phasecam(void)
{
    static char path[512];
    const char *env = getenv("PHASECAM");
    if (env && *env) return env;
    snprintf(path, sizeof path, "%s/phasecam", tu_build_dir());
    return path;
}

long tu_slurp(const char *path, char *buf, size_t cap)
{
    if (cap) buf[0] = '\0';
    FILE *fp = fopen(path, "rb");
    if (!fp || !cap) {
        if (fp) fclose(fp);
        return -1;
    }
    size_t n = fread(buf, 1, cap - 1, fp);
    fclose(fp);
    buf[n] = '\0';
    return (long)n;
}

int tu_fw_main_out(char *const argv[], char *outs, char *errs, size_t n)
{
    FILE *out = tmpfile(), *e = tmpfile();
    int argc = 0, code = 127;
    while (argv[argc]) argc++;
    if (outs && n) outs[0] = '\0';
    if (out && e) {
        code = fw_main(argc, argv, out, e);
        rewind(e);
        rewind(out);
        size_t got = n ? fread(errs, 1, n - 1, e) : 0;
        if (n) errs[got] = '\0';
        if (outs && n) {
            got = fread(outs, 1, n - 1, out);
            outs[got] = '\0';
        }
    } else if (n) {
        snprintf(errs, n, "tu_fw_main: no temporary file");
    }
    if (out) fclose(out);
    if (e) fclose(e);
    return code;
}

int tu_fw_main(char *const argv[], char *errs, size_t n) { return tu_fw_main_out(argv, NULL, errs, n); }

int tu_mkdtemp(char *dir, size_t n, const char *template_path)
{
    int len = snprintf(dir, n, "%s", template_path);
    return len > 0 && (size_t)len < n && mkdtemp(dir) ? 0 : -1;
}

const char *tu_write_file(const char *dir, const char *name, const void *data, size_t len)
{
    static char path[512];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    FILE *f = fopen(path, "wb");
    if (!f) return NULL;
    int ok = fwrite(data, 1, len, f) == len;
    return fclose(f) == 0 && ok ? path : NULL;
}

int tu_rm_rf(const char *dir) { return tu_sh("rm -rf '%s'", dir) == 0 ? 0 : -1; }

int tu_sh(const char *fmt, ...)
{
    char cmd[8192];
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(cmd, sizeof cmd, fmt, ap);
    va_end(ap);
    if (n < 0 || (size_t)n >= sizeof cmd) return 127;
    int st = system(cmd);
    if (st == -1) return 127;
    return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

/* ---- tu_run_scene ---- */
#include <string.h>
#include <time.h>
#include "hal.h"
#include "measurement.h"
#include "reference_file.h"
#include "sim/sim.h"
#include "bench_util.h"

pc_measurement *tu_measurement(void)
{
    static pc_measurement m;
    return &m;
}

void tu_run_default(tu_run *run, const char *scene)
{
    memset(run, 0, sizeof *run);
    run->scene = scene;
    pc_settings_default(&run->settings);
    run->st_from_scene = 1;
    run->reference_subtraction = 1;
    run->ms_correction = 0; /* scenes without multiple scattering: the correction would add it */
}

static struct sim_scene tu_scene, tu_ref_scene;
static float tu_f32[2][4056 * 3040 / 4];

/* A reference is taken at another time: its noise must not be the sample's. Sample and
 * reference scenes given the same seed (as the run's edit does) would draw the same numbers,
 * and subtracting the reference would cancel part of the sample's noise (the spread of g over
 * seeds on make run's protocol came out 0.68 of its stated statistical error). */
static int open_bench(const char *path, struct sim_scene *sc, void (*edit)(struct sim_scene *),
                      int float_frames, int reference, struct sim_bench **b, struct fw_devices *dev)
{
    char err[512];
    if (sim_scene_load(path, sc, err, sizeof err)) { fprintf(stderr, "%s\n", err); return -EINVAL; }
    if (edit) edit(sc);
    if (reference) sc->seed = sc->seed * 0x9e3779b97f4a7c15ull + 0x7265666572656e63ull;
    if (float_frames) sc->effects &= ~(1u << SIM_FX_QUANTISATION);
    if (sim_bench_create(sc, b, err, sizeof err)) { fprintf(stderr, "%s\n", err); return -EINVAL; }
    memset(dev, 0, sizeof *dev);
    sim_camera_init(&dev->camera, *b);
    sim_light_init(&dev->light, *b);
    sim_clock_init(&dev->clock, *b);
    return 0;
}

static void plan_for(const tu_run *run, const struct sim_scene *sc, struct fw_capture_plan *plan)
{
    memset(plan, 0, sizeof *plan);
    plan->width_px = sc->width_px;
    plan->height_px = sc->height_px;
    plan->bit_depth = sc->bit_depth;
    plan->exposure_us = sc->exposure_us;
    plan->n_exposures = run->n_exposures;
    memcpy(plan->exposures_us, run->exposures_us, sizeof run->exposures_us);
    plan->frames_per_exposure = run->frames ? run->frames : 1;
    plan->analogue_gain = sc->analogue_gain;
    plan->timeout_ms = 0;
}

struct hal_source_ctx { const struct fw_devices *dev; const struct fw_capture_plan *plan; };
static double tu_render_s; /* time the simulator spends rendering: not the instrument's */
static int tu_pair(void *ctx, uint32_t exposure_us, uint32_t index, pc_frame *frame, pc_frame *dark,
                   char *err, size_t err_len)
{
    (void)index;
    const struct hal_source_ctx *h = ctx;
    struct fw_capture_plan p = *h->plan;
    p.exposure_us = exposure_us;
    struct fw_capture cap;
    double t0 = bu_now_s();
    int rc = fw_capture_pair(h->dev, &p, &cap, err, err_len);
    tu_render_s += bu_now_s() - t0;
    if (rc) return rc;
    *frame = cap.frame;
    *dark = cap.dark;
    return 0;
}

/* The ideal camera: noise-free float frames rendered at the exposure asked for. */
struct float_source_ctx { const struct fw_devices *dev; const struct sim_scene *sc; };
static int tu_float_pair(void *ctx, uint32_t exposure_us, uint32_t index, pc_frame *frame,
                         pc_frame *dark, char *err, size_t err_len)
{
    (void)index;
    const struct float_source_ctx *h = ctx;
    const struct sim_scene *sc = h->sc;
    struct hal_frame_info fi;
    size_t bytes = (size_t)sc->width_px * sc->height_px * sizeof(float);
    double t0 = bu_now_s();
    if (bytes > sizeof tu_f32[0] || hal_camera_configure(&h->dev->camera, sc->width_px, sc->height_px, HAL_PIXFMT_F32) ||
        hal_camera_set_exposure_us(&h->dev->camera, exposure_us) || hal_light_set(&h->dev->light, 0) ||
        hal_camera_capture(&h->dev->camera, tu_f32[1], bytes, 0, &fi) || hal_light_set(&h->dev->light, 1) ||
        hal_camera_capture(&h->dev->camera, tu_f32[0], bytes, 0, &fi) || hal_light_set(&h->dev->light, 0)) {
        snprintf(err, err_len, "float capture of %ux%u at %u us failed", sc->width_px, sc->height_px, exposure_us);
        return -EIO;
    }
    tu_render_s += bu_now_s() - t0;
    *frame = (pc_frame){tu_f32[0], PC_PIXFMT_F32, sc->width_px, sc->height_px, sc->width_px, fi.saturation_dn};
    *dark = *frame;
    dark->data = tu_f32[1];
    return 0;
}

/* The shipped measurement loop (fw_measure_pairs) on the simulated bench, with the run's knobs. */
static int measure_on(const tu_run *run, const struct fw_devices *dev, const struct fw_capture_plan *plan,
                       const pc_settings *s, const pc_reference *ref, pc_reference *ref_out,
                       pc_result *res, const struct sim_scene *float_scene)
{
    struct hal_source_ctx h = {dev, plan};
    struct float_source_ctx fh = {dev, float_scene};
    struct fw_pair_source src = {tu_pair, &h, NULL};
    if (float_scene) src = (struct fw_pair_source){tu_float_pair, &fh, NULL};
    pc_bracket b;
    fw_bracket_from_plan(plan, &b);
    b.reference_subtraction = run->reference_subtraction;
    b.ms_correction = run->ms_correction;
    char err[512];
    int rc = fw_measure_pairs(&src, plan, &b, s, ref, ref_out, res, err, sizeof err);
    if (rc && rc != -ENODATA) fprintf(stderr, "tu_run_scene: %s\n", err);
    return rc;
}

int tu_run_scene(const tu_run *run, pc_result *res, tu_outcome *o)
{
    memset(o, 0, sizeof *o);
    struct sim_bench *b = NULL;
    struct fw_devices dev;
    int rc = open_bench(run->scene, &tu_scene, run->edit, run->float_frames, 0, &b, &dev);
    if (rc) return o->rc = rc;
    pc_settings s = run->settings;
    s.depth_mm = tu_scene.depth_mm;
    s.pixel_mm = tu_scene.pixel_mm;
    s.gain_dn_per_e = tu_scene.gain_dn_per_e * tu_scene.analogue_gain;
    if (run->st_from_scene && !run->reference_scene) s.st_per_mm = tu_scene.st_per_mm;
    const int ideal = run->float_frames || !sim_scene_has(&tu_scene, SIM_FX_QUANTISATION);
    struct fw_capture_plan plan;
    plan_for(run, &tu_scene, &plan);
    uint32_t n_exp = plan.n_exposures ? plan.n_exposures : 1;
    double capture_us = 0;
    for (uint32_t i = 0; i < n_exp; i++)
        capture_us += 2.0 * plan.frames_per_exposure * (plan.n_exposures ? plan.exposures_us[i] : plan.exposure_us);
    static pc_reference ref;
    memset(&ref, 0, sizeof ref);
    tu_render_s = 0;
    double t0 = bu_now_s(), t_ref = 0;
    if (run->reference_scene && !ideal) {
        struct sim_bench *rb = NULL;
        struct fw_devices rdev;
        if ((rc = open_bench(run->reference_scene, &tu_ref_scene, run->edit, 0, 1, &rb, &rdev))) {
            sim_bench_destroy(b);
            return o->rc = rc;
        }
        rc = measure_on(run, &rdev, &plan, &s, NULL, &ref, res, NULL);
        sim_bench_destroy(rb);
        capture_us *= 2;
        if (rc) { sim_bench_destroy(b); return o->rc = rc; }
    }
    t_ref = bu_now_s() - t0;
    double t1 = bu_now_s();
    if (ideal) { /* one noise-free float pair at the scene's exposure, as a bench never sees */
        struct fw_capture_plan one = plan;
        one.n_exposures = 0;
        one.exposure_us = tu_scene.exposure_us;
        one.frames_per_exposure = 1;
        rc = measure_on(run, &dev, &one, &s, NULL, NULL, res, &tu_scene);
        o->compute_s = bu_now_s() - t1 - tu_render_s;
    } else {
        rc = measure_on(run, &dev, &plan, &s, ref.valid ? &ref : NULL, NULL, res, NULL);
        /* the simulator's render time is not the instrument's: count compute only */
        o->compute_s = bu_now_s() - t1 + t_ref - tu_render_s;
    }
    o->capture_s = capture_us * 1e-6;
    o->rc = rc;
    static double truth[PC_MAX_BINS];
    static uint8_t use[PC_MAX_BINS];
    double lo = run->lo_deg > 0 ? run->lo_deg : 1.5, hi = run->hi_deg > 0 ? run->hi_deg : 35.0;
    size_t in = 0, valid = 0;
    o->theta_min_deg = 90;
    for (uint32_t k = 0; k < res->bins; k++) {
        double th = res->theta_deg[k];
        int want = th >= lo && th <= hi;
        in += want;
        use[k] = want && res->valid[k];
        valid += use[k];
        truth[k] = sim_bench_truth_p(b, th);
        if (res->valid[k] && th < o->theta_min_deg) o->theta_min_deg = th;
    }
    size_t used;
    o->rms = tu_rms_log_error(res->p, truth, use, res->bins, &used);
    /* the common scale tu_rms_log_error removes, then the innermost accurate angle: 3 % is the
     * 12-bit tolerance of the core issue, widened to 3 sigma where a bin's own error is larger */
    double mean_log = 0;
    for (uint32_t k = 0; k < res->bins; k++)
        if (use[k]) mean_log += log(res->p[k] / truth[k]);
    mean_log = used ? mean_log / (double)used : 0;
    o->theta_accurate_deg = 90;
    for (uint32_t k = res->bins; k-- > 0;) {
        if (!res->valid[k] || res->theta_deg[k] > 10.0) continue;
        double tol = log(1.03) + 3.0 * res->p_err[k] / res->p[k]; /* 3 %, or 3 sigma if more */
        if (!(truth[k] > 0) || fabs(log(res->p[k] / truth[k]) - mean_log) > tol) break;
        o->theta_accurate_deg = res->theta_deg[k];
    }
    o->coverage = in ? (double)valid / (double)in : 0;
    o->center_err_px = hypot(res->center.x_px - tu_scene.beam_x_px, res->center.y_px - tu_scene.beam_y_px);
    o->g = res->fit.g;
    o->g_err = res->fit.g_err;
    o->ss_per_mm = res->absolute_ok ? res->ss_per_mm : NAN;
    o->st_per_mm = res->st_measured ? res->st_per_mm : NAN;
    sim_bench_destroy(b);
    return rc;
}

/* ---- tu_add_defects ---- */
static uint64_t tu_rand(uint64_t *x)
{
    *x = *x * 6364136223846793005ull + 1442695040888963407ull;
    return *x >> 11;
}

int tu_add_defects(uint16_t *frame, uint32_t w, uint32_t h, const tu_defects *d, tu_defect_counts *n)
{
    memset(n, 0, sizeof *n);
    if (!frame || w == 0 || h == 0 || !(d->fraction >= 0 && d->fraction <= 0.5) ||
        !(d->cluster_share >= 0 && d->cluster_share <= 1) || d->cluster_px < 1 ||
        d->cluster_px > w || d->cluster_px > h)
        return -1;
    const unsigned kinds = d->kinds ? d->kinds & 15u : 15u;
    unsigned n_kinds = 0;
    for (unsigned b = 0; b < 4; b++) n_kinds += kinds >> b & 1u;
    if (n_kinds == 0) return -1;
    const size_t px = (size_t)w * h;
    uint8_t *mark = calloc(px, 1);
    if (!mark) return -1;
    const uint64_t target = (uint64_t)(d->fraction * (double)px + 0.5);
    const uint64_t clustered = (uint64_t)(d->cluster_share * (double)target + 0.5);
    uint64_t x = d->seed * 0x9E3779B97F4A7C15ull + 1, done = 0;
    while (done < target) {
        const uint32_t side = done < clustered ? d->cluster_px : 1;
        const uint32_t x0 = (uint32_t)(tu_rand(&x) % (w - side + 1));
        const uint32_t y0 = (uint32_t)(tu_rand(&x) % (h - side + 1));
        unsigned kind = 0, pick = (unsigned)(tu_rand(&x) % (uint64_t)n_kinds);
        for (unsigned b = 0; b < 4; b++)
            if ((kinds >> b & 1u) && pick-- == 0) { kind = b; break; }
        for (uint32_t j = y0; j < y0 + side; j++)
            for (uint32_t i = x0; i < x0 + side && done < target; i++) {
                size_t p = (size_t)j * w + i;
                if (mark[p]) continue;
                mark[p] = 1;
                done++;
                switch (kind) {
                case 0: frame[p] = d->maxval; n->stuck++; break;
                case 1: {
                    uint32_t v = frame[p] + 300u + (uint32_t)(tu_rand(&x) % 2701);
                    frame[p] = (uint16_t)(v < d->maxval ? v : d->maxval);
                    n->hot++;
                    break;
                }
                case 2: frame[p] = d->black_dn; n->dead_black++; break;
                default: frame[p] = 0; n->dead_zero++; break;
                }
            }
    }
    n->total = (uint32_t)done;
    free(mark);
    return 0;
}

const char tu_bayer_scene_300x240[] =
    "medium = hg 0.9\nss_per_mm = 0.004\nst_per_mm = 0.0045\n"
    "depth_mm = 50\npixel_mm = 0.1\nsensor_width_px = 300\nsensor_height_px = 240\n"
    "beam_radius_mm = 0.2\nbeam_power_e_per_us = 3.503e+05\nexposure_us = 1000\n"
    "gain_dn_per_e = 1\nblack_level_dn = 256\nread_noise_e = 2.5\nbit_depth = 12\n"
    "seed = 3\nbayer_order = RGGB\neffects = single_scattering direct_spot shot_noise "
    "read_noise black_level quantisation clipping bayer\n";

const char tu_sim_board_300x240[] =
    "name = sim\ncamera = sim\nlight = sim\nclock = sim\n"
    "sensor_width_px = 300\nsensor_height_px = 240\nbit_depth = 12\ndepth_mm = 50\n"
    "pixel_mm = 0.1\nexposure_us = 1000\nbins = 64\n";
