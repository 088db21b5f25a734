/* make bench, the whole `measure` of a 4056x3040 pair: milk_hg09 rendered at twice the sensor's
 * resolution (half the pixel size, the same angles), written as two PGM files, then each stage
 * timed on its own and the whole command (fw_cmd_measure: read, dark, centre, bin, invert, fits,
 * write) against the time to read and parse the two files, in one process, medians of
 * interleaved runs, wall clock. */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>
#include "bench_util.h"
#include "cli.h"
#include "commands.h"
#include "hal.h"
#include "pc.h"
#include "pgm.h"
#include "report.h"
#include "sha256.h"
#include "sim/sim.h"

#define RUNS 7
#define W 4056
#define H 3040
static uint16_t frame[W * H], dark[W * H];
static pc_workspace ws;
static pc_annuli annuli;
static pc_result res, fitted;
static pc_profile profile;
static struct fw_measure_args args;

/* a file's SHA-256 by the portable compression, as fw_sha256_file reads it */
static int hash_file_portable(const char *path, char hex[FW_SHA256_HEX_LEN])
{
    FILE *fp = fopen(path, "rb");
    if (!fp) return -1;
    struct fw_sha256 c;
    static unsigned char buf[16384];
    size_t n;
    fw_sha256_init_portable(&c);
    while ((n = fread(buf, 1, sizeof buf, fp)) > 0) fw_sha256_update(&c, buf, n);
    int bad = ferror(fp);
    fclose(fp);
    fw_sha256_final_hex(&c, hex);
    return bad ? -1 : 0;
}

static int capture(const char *dir, char *fpath, char *dpath, size_t n, struct sim_scene *sc)
{
    char err[512];
    if (sim_scene_load("tests/scenes/milk_hg09.scene", sc, err, sizeof err)) goto fail;
    sc->width_px = W;
    sc->height_px = H;
    sc->beam_x_px *= 2.0;
    sc->beam_y_px *= 2.0;
    sc->pixel_mm *= 0.5;
    struct sim_bench *b;
    if (sim_bench_create(sc, &b, err, sizeof err)) goto fail;
    struct hal_camera cam;
    struct hal_light light;
    struct hal_frame_info fi;
    sim_camera_init(&cam, b);
    sim_light_init(&light, b);
    if (hal_camera_configure(&cam, W, H, HAL_PIXFMT_MONO16) ||
        hal_camera_set_exposure_us(&cam, sc->exposure_us) || hal_light_set(&light, 0) ||
        hal_camera_capture(&cam, dark, sizeof dark, 0, &fi) || hal_light_set(&light, 1) ||
        hal_camera_capture(&cam, frame, sizeof frame, 0, &fi)) {
        fprintf(stderr, "bench_measure: simulated capture failed\n");
        return 1;
    }
    sim_bench_destroy(b);
    snprintf(fpath, n, "%s/measure_frame.pgm", dir);
    snprintf(dpath, n, "%s/measure_dark.pgm", dir);
    if (fw_pgm_write(fpath, frame, W, H, W, (uint32_t)fi.saturation_dn, NULL, err, sizeof err) ||
        fw_pgm_write(dpath, dark, W, H, W, (uint32_t)fi.saturation_dn, NULL, err, sizeof err))
        goto fail;
    return 0;
fail:
    fprintf(stderr, "bench_measure: %s\n", err);
    return 1;
}

int main(int argc, char **argv)
{
    bu_line_buffered();
    /* its files go in DIR (argument) or beside the build's tests: BUILD/bench */
    static char dir_buf[2048];
    const char *slash = strrchr(argv[0], '/');
    snprintf(dir_buf, sizeof dir_buf, "%.*s/../bench", slash ? (int)(slash - argv[0]) : 1,
             slash ? argv[0] : ".");
    const char *dir = argc > 1 ? argv[1] : dir_buf;
    if (mkdir(dir, 0777) != 0 && errno != EEXIST) {
        fprintf(stderr, "bench_measure: cannot create %s: %s\n", dir, strerror(errno));
        return 1;
    }
    static char fpath[4096], dpath[4096], csv[4096], json[4096], svg[4096], depth[32], pixel[32];
    static struct sim_scene sc;
    if (capture(dir, fpath, dpath, sizeof fpath, &sc)) return 1;
    snprintf(csv, sizeof csv, "%s/measure.csv", dir);
    snprintf(json, sizeof json, "%s/measure.json", dir);
    snprintf(svg, sizeof svg, "%s/measure.svg", dir);
    snprintf(depth, sizeof depth, "%g", sc.depth_mm);
    snprintf(pixel, sizeof pixel, "%g", sc.pixel_mm);
    char *av[] = {"--frame", fpath, "--dark", dpath, "--depth-mm", depth, "--pixel-mm", pixel,
                  "--csv", csv, "--json", json, "--svg", svg};
    char err[512];
    if (fw_cli_parse_measure((int)(sizeof av / sizeof av[0]), av, &args, err, sizeof err)) {
        fprintf(stderr, "bench_measure: %s\n", err);
        return 1;
    }
    FILE *null = fopen("/dev/null", "w");
    if (!null) return 1;
    pc_settings s;
    pc_settings_default(&s);
    s.depth_mm = sc.depth_mm;
    s.pixel_mm = sc.pixel_mm;
    enum { READ, DARK, CENTRE, BIN, INVERT, FITS, MS, WRITE, HASH, HASH_PORTABLE, WHOLE, N_STAGES };
    static const char *name[N_STAGES] = {
        "read and parse the two PGM files (fw_pgm_read x 2): baseline",
        "dark statistics (pc_dark_stats_u16, one pass)",
        "centre (pc_find_center)",
        "bin (pc_bin_annuli_robust_add, measure's default)",
        "invert (pc_invert: Phi, derivative, p, both fits)",
        "fits alone (pc_fit_hg + pc_fit_tthg, also inside invert)",
        "multiple-scattering correction (pc_ms_correct)",
        "write CSV + JSON + SVG (fw_report_*)",
        "SHA-256 of the two input files (the report's provenance, fw_sha256_file)",
        "the same SHA-256 by the portable C compression (the reference; not in the whole)",
        "whole measure (fw_cmd_measure: all but the MS correction, which a single pair does not "
        "run; its spot aperture finds the centre again)"};
    double t[N_STAGES][RUNS];
    struct fw_pgm_info info;
    for (int r = 0; r < RUNS; r++) {
        bu_progress("bench_measure: run %d of %d", r + 1, RUNS);
        double t0 = bu_now_s();
        if (fw_pgm_read(fpath, frame, W * H, &info, err, sizeof err) ||
            fw_pgm_read(dpath, dark, W * H, &info, err, sizeof err)) {
            fprintf(stderr, "bench_measure: %s\n", err);
            return 1;
        }
        double t1 = bu_now_s();
        pc_frame f = {frame, PC_PIXFMT_U16, W, H, W, info.maxval}, d = f;
        d.data = dark;
        double mean, spread;
        pc_dark_stats_u16(&d, &ws, &mean, &spread);
        double t2 = bu_now_s();
        pc_center c;
        if (pc_find_center(&f, &d, &s, &ws, &c) != PC_OK) { fprintf(stderr, "bench_measure: no centre\n"); return 1; }
        double t3 = bu_now_s();
        pc_annuli_reset(&annuli, pc_full_circle_px(c.x_px, c.y_px, W, H), s.bins);
        pc_bin_annuli_robust_add(&f, &d, c.x_px, c.y_px, s.outlier_sigma, s.gain_dn_per_e, spread,
                                 &ws.hist, &annuli);
        double t4 = bu_now_s();
        pc_profile_from_annuli(&annuli, sc.exposure_us, &profile);
        const double r_full = pc_full_circle_px(c.x_px, c.y_px, W, H);
        if (pc_invert(&profile, &s, &c, r_full, &ws, &res) != PC_OK) { fprintf(stderr, "bench_measure: invert failed\n"); return 1; }
        double t5 = bu_now_s();
        pc_fit_hg(res.theta_deg, res.p, res.p_err, res.valid, res.bins, &fitted.fit);
        pc_fit_tthg(res.theta_deg, res.p, res.p_err, res.valid, res.bins, &fitted.fit2);
        double t6 = bu_now_s();
        /* the correction needs the absolute scale: the direct spot's DN per us from the scene
         * (its spot is saturated at this exposure), as a bracket's short exposure would give */
        double d_us = sc.beam_power_e_per_us * exp(-sc.st_per_mm * sc.depth_mm) * sc.analogue_gain;
        pc_absolute(&s, d_us, 0.01 * d_us, &res);
        pc_status ms = pc_ms_correct(&profile, &s, &c, r_full, d_us, &ws, &res);
        double t7 = bu_now_s();
        struct fw_report_meta meta = {"measure", fpath, dpath, NULL, NULL, W, H, (double)info.maxval,
                                      NULL, NULL, NULL, NULL, 0, NULL};
        if (fw_report_csv(csv, &res, err, sizeof err) ||
            fw_report_json(json, &res, &s, &meta, err, sizeof err) ||
            fw_report_svg(svg, &res, &meta, err, sizeof err)) {
            fprintf(stderr, "bench_measure: %s\n", err);
            return 1;
        }
        double t8 = bu_now_s();
        char hash[FW_SHA256_HEX_LEN];
        if (fw_sha256_file(fpath, hash, err, sizeof err) || fw_sha256_file(dpath, hash, err, sizeof err)) {
            fprintf(stderr, "bench_measure: %s\n", err);
            return 1;
        }
        double t8b = bu_now_s();
        if (hash_file_portable(fpath, hash) || hash_file_portable(dpath, hash)) {
            fprintf(stderr, "bench_measure: cannot read %s or %s\n", fpath, dpath);
            return 1;
        }
        double t8c = bu_now_s();
        if (fw_cmd_measure(&args, null, stderr) != 0) { fprintf(stderr, "bench_measure: measure failed\n"); return 1; }
        double t9 = bu_now_s();
        if (ms != PC_OK && r == 0) printf("(pc_ms_correct returned %s: its time is of a failed correction)\n", pc_status_str(ms));
        double ts[N_STAGES + 1] = {t0, t1, t2, t3, t4, t5, t6, t7, t8, t8b, t8c, t9};
        for (int k = 0; k < N_STAGES; k++) t[k][r] = ts[k + 1] - ts[k];
    }
    double base = bu_median(t[READ], RUNS);
    printf("the whole measure of a %ux%u pair (milk_hg09 at half the pixel size), wall clock, "
           "medians of %d interleaved runs, one thread\n", W, H, RUNS);
    printf("| stage | median ms | ratio to reading the two files |\n|---|---|---|\n");
    for (int k = 0; k < N_STAGES; k++) {
        double m = bu_median(t[k], RUNS);
        printf("| %s | %.1f | %.2f |\n", name[k], 1e3 * m, m / base);
    }
    fclose(null);
    return 0;
}
