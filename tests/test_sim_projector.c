/* The simulated light as a projector (sim_light_set_pattern; tests/scenes/README.md "The light
 * as a projector"): colour per primary on a bayer and a mono sensor, the projector's black in
 * the dark, its latency, and `phasecam light-latency` recovering that latency within one frame;
 * a red light on a mono camera measuring the red channel's medium end to end; a light_colors
 * sequence measuring each colour's medium end to end. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "commands.h"
#include "drm/light_pattern.h"
#include "hal.h"
#include "measurement.h"
#include "modbus/harness.h"
#include "regmap.h"
#include "sim/sim.h"
#include "testutil.h"

static char dir[64];

/* A small bench (200 x 150) of the bayer scene's three media; bayer or mono. */
static void scene_rgb(struct sim_scene *s, int bayer)
{
    char err[512];
    assert_int_equal(sim_scene_load(tu_path("tests/scenes/bayer_rggb_12bit.scene"), s, err,
                                    sizeof err), 0);
    s->width_px = 200;
    s->height_px = 150;
    s->beam_x_px = 100.3;
    s->beam_y_px = 75.6;
    s->effects = (1u << SIM_FX_SINGLE_SCATTERING) | (1u << SIM_FX_DIRECT_SPOT);
    if (bayer)
        s->effects |= 1u << SIM_FX_BAYER;
}

static struct sim_bench *bench(const struct sim_scene *s, const char *color, struct hal_light *l)
{
    struct sim_bench *b = NULL;
    char err[512];
    assert_int_equal(sim_bench_create(s, &b, err, sizeof err), 0);
    assert_int_equal(sim_light_init(l, b), 0);
    struct hal_light_pattern p;
    hal_light_pattern_default(&p);
    assert_int_equal(hal_light_color_parse(color, &p, err, sizeof err), 0);
    assert_int_equal(sim_light_set_pattern(l, &p), 0);
    return b;
}

static double *expected(struct sim_bench *b, int on)
{
    const struct sim_scene *s = sim_bench_scene(b);
    size_t n = (size_t)s->width_px * s->height_px;
    double *e = malloc(n * sizeof *e);
    assert_non_null(e);
    assert_int_equal(sim_bench_expected_e(b, on, e, n), 0);
    return e;
}

/* Bayer: red lights only the red pixels, each as under white; #FF8000 the green ones at
 * 128/255 of white's; the blue ones stay dark. */
static void test_bayer_colour(void **state)
{
    (void)state;
    struct sim_scene s;
    scene_rgb(&s, 1);
    struct hal_light lw, lr, lo;
    struct sim_bench *w = bench(&s, "white", &lw), *r = bench(&s, "red", &lr),
                     *o = bench(&s, "#FF8000", &lo);
    double *ew = expected(w, 1), *er = expected(r, 1), *eo = expected(o, 1);
    size_t lit[3] = {0};
    for (uint32_t j = 0; j < s.height_px; j++)
        for (uint32_t i = 0; i < s.width_px; i++) {
            size_t k = (size_t)j * s.width_px + i;
            int ch = (i & 1) + (j & 1); /* RGGB: 0 R, 1 G, 2 B */
            assert_true(ew[k] > 0.0);
            double want_r = ch == 0 ? ew[k] : 0.0;
            double want_o = ch == 0 ? ew[k] : ch == 1 ? ew[k] * (128.0 / 255.0) : 0.0;
            if (er[k] != want_r || fabs(eo[k] - want_o) > 1e-12 * ew[k])
                fail_msg("pixel %u,%u (channel %d): red %g orange %g, white %g", i, j, ch, er[k],
                         eo[k], ew[k]);
            lit[ch] += er[k] > 0.0;
        }
    assert_int_equal(lit[0], (size_t)s.width_px * s.height_px / 4);
    assert_int_equal(lit[1] + lit[2], 0);
    free(ew), free(er), free(eo);
    sim_bench_destroy(w), sim_bench_destroy(r), sim_bench_destroy(o);
}

/* Mono with per-channel media: red is exactly a mono bench whose medium is the red channel's;
 * white the three channels' sum. Mono without them: the main medium at (r + g + b) / 765. */
static void test_mono_colour(void **state)
{
    (void)state;
    struct sim_scene s, red_alone;
    scene_rgb(&s, 0);
    assert_true(s.channel_media);
    red_alone = s;
    red_alone.phase = s.chan[0].phase;
    red_alone.ss_per_mm = s.chan[0].ss_per_mm;
    red_alone.st_per_mm = s.chan[0].st_per_mm;
    red_alone.beam_power_e_per_us = s.chan[0].beam_power_e_per_us;
    red_alone.channel_media = 0;
    struct sim_scene green_alone = red_alone, blue_alone = red_alone;
    green_alone.phase = s.chan[1].phase;
    green_alone.ss_per_mm = s.chan[1].ss_per_mm;
    green_alone.st_per_mm = s.chan[1].st_per_mm;
    green_alone.beam_power_e_per_us = s.chan[1].beam_power_e_per_us;
    blue_alone.phase = s.chan[2].phase;
    blue_alone.ss_per_mm = s.chan[2].ss_per_mm;
    blue_alone.st_per_mm = s.chan[2].st_per_mm;
    blue_alone.beam_power_e_per_us = s.chan[2].beam_power_e_per_us;
    struct hal_light l[6];
    struct sim_bench *r = bench(&s, "red", &l[0]), *w = bench(&s, "white", &l[1]);
    struct sim_bench *ra = bench(&red_alone, "white", &l[2]), *ga = bench(&green_alone, "white", &l[3]);
    struct sim_bench *ba = bench(&blue_alone, "white", &l[4]), *half = bench(&red_alone, "#FF8000", &l[5]);
    double *er = expected(r, 1), *ew = expected(w, 1), *era = expected(ra, 1);
    double *ega = expected(ga, 1), *eba = expected(ba, 1), *eh = expected(half, 1);
    size_t n = (size_t)s.width_px * s.height_px;
    for (size_t k = 0; k < n; k++) {
        double sum = era[k] + ega[k] + eba[k];
        if (er[k] != era[k] || fabs(ew[k] - sum) > 1e-12 * sum ||
            fabs(eh[k] - era[k] * (383.0 / 765.0)) > 1e-12 * era[k])
            fail_msg("pixel %zu: red %g (alone %g), white %g (sum %g), #FF8000 %g", k, er[k],
                     era[k], ew[k], sum, eh[k]);
    }
    /* the media differ, so a swap would show */
    assert_true(era[n / 2 + 20] != ega[n / 2 + 20] && ega[n / 2 + 20] != eba[n / 2 + 20]);
    free(er), free(ew), free(era), free(ega), free(eba), free(eh);
    sim_bench_destroy(r), sim_bench_destroy(w), sim_bench_destroy(ra), sim_bench_destroy(ga);
    sim_bench_destroy(ba), sim_bench_destroy(half);
}

/* hal_light_set_color after the first frame (serve's light_color register): the bench then
 * renders exactly what a bench opened with that colour renders, lit and dark (a projector black
 * of 0.1 shows the dark too); refused while the light is on, and black is refused. Mono with
 * per-channel media (the mix made again from the channels' maps) and bayer. */
static void test_colour_changes_after_the_first_frame(void **state)
{
    (void)state;
    for (int bayer = 0; bayer < 2; bayer++) {
        struct sim_scene s;
        scene_rgb(&s, bayer);
        s.projector_black = 0.1;
        struct hal_light lw, lr;
        struct sim_bench *w = bench(&s, "white", &lw), *r = bench(&s, "#FF8000", &lr);
        double *white_on = expected(w, 1), *white_off = expected(w, 0); /* the maps exist now */
        const uint8_t orange[3] = {0xFF, 0x80, 0x00}, white[3] = {0xFF, 0xFF, 0xFF};
        assert_int_equal(hal_light_set_color(&lw, orange), 0);
        double *now_on = expected(w, 1), *now_off = expected(w, 0);
        double *want_on = expected(r, 1), *want_off = expected(r, 0);
        size_t n = (size_t)s.width_px * s.height_px, differ = 0;
        for (size_t k = 0; k < n; k++) {
            if (now_on[k] != want_on[k] || now_off[k] != want_off[k])
                fail_msg("%s pixel %zu: after the change %g / %g, a bench opened orange %g / %g",
                         bayer ? "bayer" : "mono", k, now_on[k], now_off[k], want_on[k], want_off[k]);
            differ += now_on[k] != white_on[k];
        }
        assert_true(differ > n / 4); /* the colour did change what is seen */
        free(now_on), free(now_off);
        assert_int_equal(hal_light_set_color(&lw, white), 0);
        now_on = expected(w, 1);
        now_off = expected(w, 0);
        for (size_t k = 0; k < n; k++)
            if (now_on[k] != white_on[k] || now_off[k] != white_off[k])
                fail_msg("%s pixel %zu: back to white %g / %g, first %g / %g", bayer ? "bayer" : "mono",
                         k, now_on[k], now_off[k], white_on[k], white_off[k]);
        /* while on: refused, nothing changed; black: refused */
        assert_int_equal(hal_light_set(&lw, 1), 0);
        assert_int_equal(hal_light_set_color(&lw, orange), -EBUSY);
        assert_int_equal(hal_light_set(&lw, 0), 0);
        assert_int_equal(hal_light_set_color(&lw, (const uint8_t[3]){0, 0, 0}), -EINVAL);
        double *still = expected(w, 1);
        assert_memory_equal(still, white_on, n * sizeof *still);
        free(white_on), free(white_off), free(now_on), free(now_off), free(want_on), free(want_off);
        free(still);
        sim_bench_destroy(w), sim_bench_destroy(r);
    }
}

/* The projector's black: the light off shows projector_black of white through the same
 * optics; 0 (the default) shows nothing. The pattern is fixed before the first frame. */
static void test_black_level(void **state)
{
    (void)state;
    struct sim_scene s;
    scene_rgb(&s, 1);
    s.projector_black = 0.002;
    struct hal_light l, l0;
    struct sim_bench *b = bench(&s, "green", &l);
    double *on = expected(b, 1), *off = expected(b, 0);
    s.projector_black = 0.0;
    struct sim_bench *b0 = bench(&s, "white", &l0);
    double *white = expected(b0, 1), *off0 = expected(b0, 0);
    size_t n = (size_t)s.width_px * s.height_px;
    for (size_t k = 0; k < n; k++) {
        if (fabs(off[k] - 0.002 * white[k]) > 1e-12 * white[k] || off0[k] != 0.0)
            fail_msg("pixel %zu: off %g, expected 0.002 x %g; without black %g", k, off[k],
                     white[k], off0[k]);
        assert_true(on[k] >= off[k]);
    }
    struct hal_light_pattern p;
    hal_light_pattern_default(&p);
    /* the first frame has been rendered: too late to change the colour */
    assert_int_equal(sim_light_set_pattern(&l, &p), -EINVAL);
    free(on), free(off), free(white), free(off0);
    sim_bench_destroy(b), sim_bench_destroy(b0);
}

/* A switch shows projector_latency_us later; the light reads back the state switched to at
 * once. Frames are seen as at their exposure's middle. */
static void test_latency_in_the_bench(void **state)
{
    (void)state;
    char err[512];
    struct sim_scene s;
    assert_int_equal(sim_scene_load(tu_path("tests/scenes/projector_latency.scene"), &s, err,
                                    sizeof err), 0);
    assert_true(s.projector_latency_us == 47000.0);
    struct sim_bench *b = NULL;
    assert_int_equal(sim_bench_create(&s, &b, err, sizeof err), 0);
    struct hal_camera cam;
    struct hal_light light;
    assert_int_equal(sim_camera_init(&cam, b), 0);
    assert_int_equal(sim_light_init(&light, b), 0);
    size_t n = (size_t)s.width_px * s.height_px;
    uint16_t *f = malloc(n * sizeof *f);
    assert_int_equal(hal_camera_configure(&cam, s.width_px, s.height_px, HAL_PIXFMT_MONO16), 0);
    assert_int_equal(hal_camera_set_exposure_us(&cam, 2000), 0);
    struct hal_frame_info info;
    assert_int_equal(hal_light_set(&light, 1), 0);
    int on = 0;
    assert_int_equal(hal_light_get(&light, &on), 0);
    assert_int_equal(on, 1);
    /* frames of 2 ms: the middles at 1, 3, 5, ... ms; the light shows from 47 ms: frame 24
     * (middle 47 ms) is the first lit */
    int first_lit = -1;
    double dark_mean = -1.0;
    for (int k = 0; k < 30 && first_lit < 0; k++) {
        assert_int_equal(hal_camera_capture(&cam, f, n * sizeof *f, 0, &info), 0);
        double sum = 0;
        for (size_t i = 0; i < n; i++)
            sum += f[i];
        if (k == 0)
            dark_mean = sum / (double)n;
        else if (sum / (double)n > dark_mean + 100.0)
            first_lit = k;
    }
    assert_int_equal(first_lit, 23); /* 0-based: middle (2 k + 1) ms >= 47 */
    free(f);
    sim_bench_destroy(b);
}

/* phasecam light-latency on the simulated bench recovers the scene's latency within one frame
 * (the bound it prints is a frame middle, the first at or after the latency). */
static void test_light_latency_command(void **state)
{
    (void)state;
    const double latency_us[] = {0.0, 9999.0, 47000.0, 73400.0, 250000.0};
    const uint32_t exposure_us[] = {10000, 10000, 10000, 4000, 20000};
    for (size_t i = 0; i < sizeof latency_us / sizeof latency_us[0]; i++) {
        char text[1024], scene[256], board[256], outs[2048], errs[2048], e_arg[32];
        snprintf(text, sizeof text, "medium = hg 0.9\nss_per_mm = 0.004\nst_per_mm = 0.0045\n"
                 "depth_mm = 50\npixel_mm = 0.05\nsensor_width_px = 120\nsensor_height_px = 90\n"
                 "beam_radius_mm = 0.2\nbeam_power_e_per_us = 3.503e+05\nexposure_us = 1000\n"
                 "gain_dn_per_e = 1\nblack_level_dn = 256\nread_noise_e = 2.5\nbit_depth = 12\n"
                 "seed = %zu\nprojector_latency_us = %.0f\nprojector_black = 0.001\neffects = "
                 "single_scattering direct_spot shot_noise read_noise black_level quantisation "
                 "clipping\n", i + 1, latency_us[i]);
        snprintf(scene, sizeof scene, "%s", tu_write_file(dir, "l.scene", text, strlen(text)));
        snprintf(text, sizeof text, "name = sim\ncamera = sim\nlight = sim\nclock = sim\n"
                 "sensor_width_px = 120\nsensor_height_px = 90\nbit_depth = 12\ndepth_mm = 50\n"
                 "pixel_mm = 0.05\nexposure_us = 1000\n");
        snprintf(board, sizeof board, "%s", tu_write_file(dir, "l.conf", text, strlen(text)));
        snprintf(e_arg, sizeof e_arg, "--exposure-us=%u", exposure_us[i]);
        char *const argv[] = {"phasecam", "light-latency", "--board", board, "--scene", scene,
                              e_arg, NULL};
        assert_int_equal(tu_fw_main_out(argv, outs, errs, sizeof outs), 0);
        assert_string_equal(errs, "");
        const char *at = strstr(outs, "light_settle_us = ");
        assert_non_null(at);
        double lo_ms = -1, hi_ms = -1;
        const char *between = strstr(outs, "between ");
        assert_non_null(between);
        assert_int_equal(sscanf(between, "between %lf and %lf ms", &lo_ms, &hi_ms), 2);
        unsigned long settle = strtoul(at + 18, NULL, 10);
        double frame_us = exposure_us[i];
        if (!(settle >= latency_us[i] && settle < latency_us[i] + frame_us) ||
            !(lo_ms * 1e3 < latency_us[i] || latency_us[i] == 0.0) || hi_ms * 1e3 < latency_us[i])
            fail_msg("latency %.0f us, frames of %u us: settle %lu, between %g and %g ms:\n%s",
                     latency_us[i], exposure_us[i], settle, lo_ms, hi_ms, outs);
    }
    /* a light that never brightens the frame within the frames allowed */
    char text[512], board[256], scene[256], outs[2048], errs[2048];
    snprintf(scene, sizeof scene, "%s/l.scene", dir);
    snprintf(board, sizeof board, "%s/l.conf", dir);
    snprintf(text, sizeof text, "--frames=3");
    char *const few[] = {"phasecam", "light-latency", "--board", board, "--scene", scene, text,
                         NULL};
    assert_int_equal(tu_fw_main_out(few, outs, errs, sizeof outs), 1);
    assert_non_null(strstr(errs, "phasecam: light 'sim': no frame brightened past halfway ("));
    assert_non_null(strstr(errs, "within 3 frames of 1000 us after the switch"));
    char *const bad[] = {"phasecam", "light-latency", "--board", board, "--frames", "0", NULL};
    assert_int_equal(tu_fw_main_out(bad, outs, errs, sizeof outs), 2);
    assert_string_equal(errs, "phasecam light-latency: --frames '0', expected a whole number 1 to "
                              "100000\n(phasecam light-latency --help for its usage)\n");
}

/* A red projector on a mono camera measures the red channel's medium: the same result, bin for
 * bin, as a mono bench whose only medium is the red one (the render is the same map and the
 * same noise), and its HG g is the red medium's (0.85), not green's (0.9). */
static int read_p(const char *set_dir, double *p, int cap)
{
    char path[512];
    snprintf(path, sizeof path, "%s/latest/result.csv", set_dir);
    FILE *f = fopen(path, "r");
    if (!f)
        return -1;
    char line[256];
    int n = 0;
    while (fgets(line, sizeof line, f) && n < cap) {
        double t, v;
        if (sscanf(line, "%lf,%lf", &t, &v) == 2)
            p[n++] = v;
    }
    fclose(f);
    return n;
}

static double json_g(const char *set_dir)
{
    char path[512], text[200000];
    snprintf(path, sizeof path, "%s/latest/result.json", set_dir);
    if (tu_slurp(path, text, sizeof text) < 0)
        return NAN;
    const char *at = strstr(text, "\"g\":");
    return at ? strtod(at + 4, NULL) : NAN;
}

static void test_red_light_measures_the_red_medium(void **state)
{
    (void)state;
    char text[2048], scene_rgb_path[256], scene_red[256], board_red[256], board_white[256];
    const char *common = "depth_mm = 50\npixel_mm = 0.1\nsensor_width_px = 600\n"
                         "sensor_height_px = 450\nbeam_radius_mm = 0.2\nexposure_us = 1000\n"
                         "gain_dn_per_e = 1\nblack_level_dn = 256\nread_noise_e = 2.5\n"
                         "bit_depth = 12\nseed = 5\neffects = single_scattering direct_spot "
                         "shot_noise read_noise black_level quantisation clipping\n";
    snprintf(text, sizeof text, "%smedium = hg 0.9\nss_per_mm = 0.004\nst_per_mm = 0.0045\n"
             "beam_power_e_per_us = 3.503e+05\nmedium_r = hg 0.85\nss_r_per_mm = 0.003\n"
             "st_r_per_mm = 0.0035\nbeam_power_r_e_per_us = 6.176e+05\n", common);
    snprintf(scene_rgb_path, sizeof scene_rgb_path, "%s", tu_write_file(dir, "rgb.scene", text, strlen(text)));
    snprintf(text, sizeof text, "%smedium = hg 0.85\nss_per_mm = 0.003\nst_per_mm = 0.0035\n"
             "beam_power_e_per_us = 6.176e+05\n", common);
    snprintf(scene_red, sizeof scene_red, "%s", tu_write_file(dir, "red.scene", text, strlen(text)));
    const char *board = "name = sim\ncamera = sim\nlight = sim\nclock = sim\nsensor_width_px = 600\n"
                        "sensor_height_px = 450\nbit_depth = 12\ndepth_mm = 50\npixel_mm = 0.1\n"
                        "exposure_us = 1000\nbins = 96\n";
    snprintf(text, sizeof text, "%slight_color = red\n", board);
    snprintf(board_red, sizeof board_red, "%s", tu_write_file(dir, "red.conf", text, strlen(text)));
    snprintf(board_white, sizeof board_white, "%s", tu_write_file(dir, "white.conf", board, strlen(board)));
    char out_a[128], out_b[128], outs[8192], errs[4096];
    snprintf(out_a, sizeof out_a, "%s/a", dir);
    snprintf(out_b, sizeof out_b, "%s/b", dir);
    char *const red_run[] = {"phasecam", "run", "--board", board_red, "--scene", scene_rgb_path,
                             "--out", out_a, NULL};
    char *const mono_run[] = {"phasecam", "run", "--board", board_white, "--scene", scene_red,
                              "--out", out_b, NULL};
    int code = tu_fw_main_out(red_run, outs, errs, sizeof outs);
    if (code)
        fail_msg("red run: %d %s", code, errs);
    code = tu_fw_main_out(mono_run, outs, errs, sizeof outs);
    if (code)
        fail_msg("mono run: %d %s", code, errs);
    double pa[200], pb[200];
    int na = read_p(out_a, pa, 200), nb = read_p(out_b, pb, 200);
    assert_int_equal(na, 96);
    assert_int_equal(nb, 96);
    for (int k = 0; k < na; k++)
        if (pa[k] != pb[k])
            fail_msg("bin %d: red light %g, red medium alone %g", k, pa[k], pb[k]);
    double g = json_g(out_a);
    if (!(fabs(g - 0.85) < 0.01))
        fail_msg("red light: HG g %g, expected the red medium's 0.85 (green's is 0.9)", g);
}

/* A result.csv's rows: mono (theta_deg,p,p_err,valid,...) or per channel (channel,theta_deg,...);
 * ch_out the channel's letter per row (0 for mono). Returns the rows, -1 if unreadable. */
static int read_rows(const char *set_dir, char *ch_out, double *theta, double *p, int *valid,
                     int cap, char *header, size_t header_len)
{
    char path[512];
    snprintf(path, sizeof path, "%s/latest/result.csv", set_dir);
    FILE *f = fopen(path, "r");
    if (!f)
        return -1;
    char line[256];
    int n = 0;
    header[0] = '\0';
    while (fgets(line, sizeof line, f) && n < cap) {
        if (line[0] == '#')
            continue;
        if (!header[0]) {
            size_t len = strlen(line) < header_len ? strlen(line) : header_len - 1;
            memcpy(header, line, len);
            header[len] = '\0';
            continue;
        }
        double t, v, e;
        int ok;
        char c = 0;
        if (line[0] >= 'a' && line[0] <= 'z' && line[1] == ',') {
            c = line[0];
            if (sscanf(line + 2, "%lf,%lf,%lf,%d", &t, &v, &e, &ok) != 4) break;
        } else if (sscanf(line, "%lf,%lf,%lf,%d", &t, &v, &e, &ok) != 4) {
            break;
        }
        ch_out[n] = c, theta[n] = t, p[n] = v, valid[n] = ok;
        n++;
    }
    fclose(f);
    return n;
}

/* phasecam run of one channel's medium alone on a mono board into out = dir/PREFIX_LETTER: its
 * 96 rows. */
static void run_medium_alone(const char *board, const char *scene, const char *prefix, char letter,
                             char *out, size_t out_len, char *ch, double *theta, double *p,
                             int *valid, char *header, size_t header_len)
{
    static char outs[65536], errs[4096];
    snprintf(out, out_len, "%s/%s_%c", dir, prefix, letter);
    char *const run[] = {"phasecam", "run", "--board", (char *)board, "--scene", (char *)scene,
                         "--out", out, NULL};
    int code = tu_fw_main_out(run, outs, errs, sizeof outs);
    if (code)
        fail_msg("mono run of %c's medium: %d %s", letter, code, errs);
    assert_int_equal(read_rows(out, ch, theta, p, valid, 200, header, header_len), 96);
}

/* Henyey-Greenstein p(theta), per steradian: the scenes' media (hg G). */
static double hg(double g, double theta_deg)
{
    const double c = cos(theta_deg * M_PI / 180.0);
    return (1.0 - g * g) / (4.0 * M_PI * pow(1.0 + g * g - 2.0 * g * c, 1.5));
}

/* RMS log error of the valid bins against HG(g) (the common scale removed), bins from..to-1. */
static double rms_against_hg(const double *theta, const double *p, const int *valid, int from,
                             int to, double g)
{
    double pp[1024], truth[1024];
    uint8_t use[1024];
    int n = 0;
    for (int k = from; k < to && n < 1024; k++, n++) {
        pp[n] = p[k];
        truth[n] = hg(g, theta[k]);
        use[n] = (uint8_t)(valid[k] != 0);
    }
    size_t used = 0;
    double rms = tu_rms_log_error(pp, truth, use, (size_t)n, &used);
    assert_true(used > 40);
    return rms;
}

/* The JSON's fitted g of channel name (a light_colors result), or the mono one (name NULL). */
static double json_channel_g(const char *set_dir, const char *name, double *g_err)
{
    static char text[400000];
    char path[512], key[32];
    snprintf(path, sizeof path, "%s/latest/result.json", set_dir);
    if (tu_slurp(path, text, sizeof text) < 0)
        return NAN;
    const char *at = text;
    if (name) {
        snprintf(key, sizeof key, "\"%s\": {", name);
        const char *ch = strstr(text, "\"channels\"");
        at = ch ? strstr(ch, key) : NULL;
        if (!at) return NAN;
        at += strlen(key);
    }
    const char *g = strstr(at, "\"g\":"), *e = strstr(at, "\"g_err\":");
    if (!g || !e) return NAN;
    *g_err = strtod(e + 8, NULL);
    return strtod(g + 4, NULL);
}

/* light_colors = red,green,blue on a mono camera, the scene's three media: three channels r, g, b,
 * each the medium of its colour. Channel r is bin for bin a mono bench of the red medium alone
 * (the first colour: the same map, the noise from the same start); every channel's HG g within
 * 0.005 of its medium's (the fit's stated error is 2 to 3e-4 here; 0.005 leaves room for the
 * model's systematic, half the 0.01 of the red-light test) and within 5 of its stated errors
 * plus 0.002; each channel's RMS log error against HG within 1.3 times a mono run of the same
 * medium alone (the bound). Without light_colors the same scene gives a mono result. */
/* The sequence tests' bench: 600x450, 12 bit, 50 mm; per colour hg g, ss, st, beam power (each
 * channel's spot similar in DN). */
static const double seq_media[3][4] = {{0.85, 0.003, 0.0035, 6.176e5}, {0.9, 0.004, 0.0045, 3.503e5},
                                       {0.93, 0.005, 0.0055, 2.8e5}};
static const char letters[3] = {'r', 'g', 'b'};
static const char *const seq_board = "name = sim\ncamera = sim\nlight = sim\nclock = sim\n"
                                     "sensor_width_px = 600\nsensor_height_px = 450\nbit_depth = 12\n"
                                     "depth_mm = 50\npixel_mm = 0.1\nexposure_us = 1000\nbins = 96\n";

/* The scene of the three media (bayer: an RGGB sensor, each channel seeing its primary) into
 * scene, and, when alone is not NULL, a mono scene of each medium alone. */
static void seq_scenes(int bayer, char scene[256], char alone[3][256])
{
    char common[1024], text[4096];
    snprintf(common, sizeof common, "depth_mm = 50\npixel_mm = 0.1\nsensor_width_px = 600\n"
             "sensor_height_px = 450\nbeam_radius_mm = 0.2\nexposure_us = 1000\n"
             "gain_dn_per_e = 1\nblack_level_dn = 256\nread_noise_e = 2.5\n"
             "bit_depth = 12\nseed = 5\n%seffects = single_scattering direct_spot "
             "shot_noise read_noise black_level quantisation clipping%s\n",
             bayer ? "bayer_order = RGGB\n" : "", bayer ? " bayer" : "");
    int at = snprintf(text, sizeof text, "%smedium = hg 0.9\nss_per_mm = 0.004\nst_per_mm = 0.0045\n"
                      "beam_power_e_per_us = 3.503e+05\n", common);
    for (int c = 0; c < 3; c++)
        at += snprintf(text + at, sizeof text - (size_t)at, "medium_%c = hg %g\nss_%c_per_mm = %g\n"
                       "st_%c_per_mm = %g\nbeam_power_%c_e_per_us = %g\n", letters[c], seq_media[c][0],
                       letters[c], seq_media[c][1], letters[c], seq_media[c][2], letters[c],
                       seq_media[c][3]);
    snprintf(scene, 256, "%s", tu_write_file(dir, bayer ? "seq_bayer.scene" : "seq.scene", text,
                                             strlen(text)));
    for (int c = 0; alone && c < 3; c++) {
        char name[32];
        snprintf(text, sizeof text, "%smedium = hg %g\nss_per_mm = %g\nst_per_mm = %g\n"
                 "beam_power_e_per_us = %g\n", common, seq_media[c][0], seq_media[c][1],
                 seq_media[c][2], seq_media[c][3]);
        snprintf(name, sizeof name, "alone_%c.scene", letters[c]);
        snprintf(alone[c], 256, "%s", tu_write_file(dir, name, text, strlen(text)));
    }
}

static void test_light_colors_sequence(void **state)
{
    (void)state;
    const double (*const media)[4] = seq_media;
    const char *const board = seq_board;
    char text[4096], scene[256], alone[3][256];
    seq_scenes(0, scene, alone);
    char board_seq[256], board_mono[256];
    snprintf(text, sizeof text, "%slight_colors = red,green,blue\n", board);
    snprintf(board_seq, sizeof board_seq, "%s", tu_write_file(dir, "seq.conf", text, strlen(text)));
    snprintf(board_mono, sizeof board_mono, "%s", tu_write_file(dir, "mono.conf", board, strlen(board)));

    static char outs[65536], errs[4096];
    char out_seq[320], out_mono[320];
    snprintf(out_seq, sizeof out_seq, "%s/seq", dir);
    char *const seq_run[] = {"phasecam", "run", "--board", board_seq, "--scene", scene, "--out",
                             out_seq, NULL};
    int code = tu_fw_main_out(seq_run, outs, errs, sizeof outs);
    if (code)
        fail_msg("light_colors run: %d %s", code, errs);
    assert_non_null(strstr(outs, "one measurement per light colour (light_colors, mono camera)"));
    for (int c = 0; c < 3; c++) {
        char line[16];
        snprintf(line, sizeof line, "channel %c: g = ", letters[c]);
        assert_non_null(strstr(outs, line));
    }
    static char chs[400], header[128];
    static double theta[400], p[400];
    static int valid[400];
    int n = read_rows(out_seq, chs, theta, p, valid, 400, header, sizeof header);
    assert_int_equal(n, 3 * 96);
    assert_string_equal(header, "channel,theta_deg,p,p_err,valid,resolution_deg\n");
    for (int k = 0; k < n; k++)
        assert_int_equal(chs[k], letters[k / 96]);
    static char json[400000];
    snprintf(text, sizeof text, "%s/latest/result.json", out_seq);
    assert_true(tu_slurp(text, json, sizeof json) > 0);
    assert_non_null(strstr(json, "\"light_colors\": \"red,green,blue\""));
    assert_non_null(strstr(json, "\"n_channels\": 3"));
    /* the plot and the Mitsuba export per colour, through the colour sensors' writers */
    snprintf(text, sizeof text, "%s/latest/result.svg", out_seq);
    assert_true(tu_slurp(text, json, sizeof json) > 0);
    assert_non_null(strstr(json, "phase function p(θ) per light colour (mono camera)"));
    assert_non_null(strstr(json, "class=\"channel-b\" stroke=\"#1f77b4\""));
    snprintf(text, sizeof text, "%s/latest/result.tabphase.xml", out_seq);
    assert_true(tu_slurp(text, json, sizeof json) > 0);
    assert_true(strstr(json, "id=\"phase_r\"") && strstr(json, "id=\"phase_g\"") &&
                strstr(json, "id=\"phase_b\""));

    for (int c = 0; c < 3; c++) {
        char mono_ch[200], mono_header[128];
        double mono_theta[200], mono_p[200];
        int mono_valid[200];
        run_medium_alone(board_mono, alone[c], "alone", letters[c], out_mono, sizeof out_mono,
                         mono_ch, mono_theta, mono_p, mono_valid, mono_header, sizeof mono_header);
        assert_string_equal(mono_header, "theta_deg,p,p_err,valid,resolution_deg\n");
        if (c == 0)
            for (int k = 0; k < 96; k++)
                if (p[k] != mono_p[k])
                    fail_msg("bin %d: channel r %g, the red medium alone %g", k, p[k], mono_p[k]);
        double rms_seq = rms_against_hg(theta, p, valid, 96 * c, 96 * (c + 1), media[c][0]);
        double rms_mono = rms_against_hg(mono_theta, mono_p, mono_valid, 0, 96, media[c][0]);
        char name[2] = {letters[c], 0};
        double g_err = NAN, g = json_channel_g(out_seq, name, &g_err);
        double mono_err = NAN, mono_g = json_channel_g(out_mono, NULL, &mono_err);
        print_message("channel %c: RMS log error %.4g (mono of its medium %.4g), g %.4f +- %.4f "
                      "(mono %.4f), truth %g\n", letters[c], rms_seq, rms_mono, g, g_err, mono_g,
                      media[c][0]);
        if (!(rms_seq <= 1.3 * rms_mono) || !(fabs(g - media[c][0]) < 0.005) ||
            !(fabs(g - media[c][0]) < 5.0 * g_err + 0.002) || !(g_err > 0))
            fail_msg("channel %c: RMS log error %g (mono of its medium %g), g %g +- %g (mono %g +- "
                     "%g), expected %g", letters[c], rms_seq, rms_mono, g, g_err, mono_g, mono_err,
                     media[c][0]);
    }

    /* without light_colors: the mono result of the white light (the three media mixed) */
    snprintf(out_mono, sizeof out_mono, "%s/white", dir);
    char *const white_run[] = {"phasecam", "run", "--board", board_mono, "--scene", scene, "--out",
                               out_mono, NULL};
    code = tu_fw_main_out(white_run, outs, errs, sizeof outs);
    if (code)
        fail_msg("white run: %d %s", code, errs);
    n = read_rows(out_mono, chs, theta, p, valid, 400, header, sizeof header);
    assert_int_equal(n, 96);
    assert_string_equal(header, "theta_deg,p,p_err,valid,resolution_deg\n");
    assert_null(strstr(outs, "light_colors"));
    snprintf(text, sizeof text, "%s/latest/result.json", out_mono);
    assert_true(tu_slurp(text, json, sizeof json) > 0);
    assert_null(strstr(json, "\"channels\""));
    assert_null(strstr(json, "light_colors"));
}

/* A colour (RGGB) camera under light_colors = red,green,blue, the scene's three media, each
 * channel's pixels seeing its primary alone: each colour measured in its matching channel, its
 * centre searched in that channel's pixels (pc_settings.lit_channels). Each channel's RMS log
 * error against HG within 1.3 times a mono run of its medium alone times 1/sqrt(share): under a
 * red light only the red quarter of the pixels sees any, so noise alone makes r and b up to 2
 * (g 1.41) times the mono error, the bound test_colour.c uses. HG g within 0.01 of its medium's
 * and within 5 stated errors plus 0.002. Then light_color = red alone: a mono-format result of
 * channel r, within the same bound. */
static void test_bayer_light_colors_sequence(void **state)
{
    (void)state;
    char text[4096], scene[256], alone[3][256];
    seq_scenes(1, scene, alone);
    seq_scenes(0, text, alone); /* the mono scenes of each medium (text: not needed) */
    char board_seq[256], board_red[256], board_mono[256];
    snprintf(text, sizeof text, "%slight_colors = red,green,blue\n", seq_board);
    snprintf(board_seq, sizeof board_seq, "%s", tu_write_file(dir, "bseq.conf", text, strlen(text)));
    snprintf(text, sizeof text, "%slight_color = red\n", seq_board);
    snprintf(board_red, sizeof board_red, "%s", tu_write_file(dir, "bred.conf", text, strlen(text)));
    snprintf(board_mono, sizeof board_mono, "%s", tu_write_file(dir, "bmono.conf", seq_board,
                                                                 strlen(seq_board)));
    static char outs[65536], errs[4096], chs[400], header[128];
    static double theta[400], p[400];
    static int valid[400];
    char out_seq[320], out_red[320], out_mono[320];
    snprintf(out_seq, sizeof out_seq, "%s/bseq", dir);
    char *const seq_run[] = {"phasecam", "run", "--board", board_seq, "--scene", scene, "--out",
                             out_seq, NULL};
    int code = tu_fw_main_out(seq_run, outs, errs, sizeof outs);
    if (code)
        fail_msg("bayer camera, light_colors run: %d %s", code, errs);
    int n = read_rows(out_seq, chs, theta, p, valid, 400, header, sizeof header);
    assert_int_equal(n, 3 * 96);
    assert_string_equal(header, "channel,theta_deg,p,p_err,valid,resolution_deg\n");
    for (int k = 0; k < n; k++)
        assert_int_equal(chs[k], letters[k / 96]);
    snprintf(out_red, sizeof out_red, "%s/bred", dir);
    char *const red_run[] = {"phasecam", "run", "--board", board_red, "--scene", scene, "--out",
                             out_red, NULL};
    code = tu_fw_main_out(red_run, outs, errs, sizeof outs);
    if (code)
        fail_msg("bayer camera, light_color = red: %d %s", code, errs);
    static char rch[200], rheader[128];
    static double rtheta[200], rp[200];
    static int rvalid[200];
    assert_int_equal(read_rows(out_red, rch, rtheta, rp, rvalid, 200, rheader, sizeof rheader), 96);
    assert_string_equal(rheader, "theta_deg,p,p_err,valid,resolution_deg\n");

    static const double share[3] = {0.25, 0.5, 0.25};
    for (int c = 0; c < 3; c++) {
        char mono_ch[200], mono_header[128], name[2] = {letters[c], 0};
        double mono_theta[200], mono_p[200];
        int mono_valid[200];
        run_medium_alone(board_mono, alone[c], "balone", letters[c], out_mono, sizeof out_mono,
                         mono_ch, mono_theta, mono_p, mono_valid, mono_header, sizeof mono_header);
        const double truth = seq_media[c][0], bound = 1.3 / sqrt(share[c]);
        double rms_seq = rms_against_hg(theta, p, valid, 96 * c, 96 * (c + 1), truth);
        double rms_mono = rms_against_hg(mono_theta, mono_p, mono_valid, 0, 96, truth);
        double g_err = NAN, g = json_channel_g(out_seq, name, &g_err);
        print_message("bayer, light_colors, channel %c: RMS log error %.4g, mono of its medium "
                      "%.4g (ratio %.3g, bound %.3g), g %.4f +- %.4f, truth %g\n", letters[c],
                      rms_seq, rms_mono, rms_seq / rms_mono, bound, g, g_err, truth);
        if (!(rms_seq <= bound * rms_mono) || !(fabs(g - truth) < 0.01) ||
            !(fabs(g - truth) < 5.0 * g_err + 0.002) || !(g_err > 0))
            fail_msg("bayer, channel %c: RMS log error %g (mono of its medium %g, bound %g x), g %g "
                     "+- %g, expected %g", letters[c], rms_seq, rms_mono, bound, g, g_err, truth);
        if (c == 0) {
            double rms_red = rms_against_hg(rtheta, rp, rvalid, 0, 96, truth);
            double red_err = NAN, red_g = json_channel_g(out_red, NULL, &red_err);
            print_message("bayer, light_color = red: RMS log error %.4g (ratio %.3g), g %.4f +- "
                          "%.4f\n", rms_red, rms_red / rms_mono, red_g, red_err);
            if (!(rms_red <= bound * rms_mono) || !(fabs(red_g - truth) < 0.01) ||
                !(fabs(red_g - truth) < 5.0 * red_err + 0.002))
                fail_msg("bayer, light_color = red: RMS log error %g (mono %g, bound %g x), g %g "
                         "+- %g, expected %g", rms_red, rms_mono, bound, red_g, red_err, truth);
        }
    }
}

/* The first number after key in a result set's JSON (NaN if none). */
static double json_key(const char *set_dir, const char *key)
{
    static char text[400000];
    char path[512], k[64];
    snprintf(path, sizeof path, "%s/latest/result.json", set_dir);
    snprintf(k, sizeof k, "\"%s\":", key);
    if (tu_slurp(path, text, sizeof text) < 0) return NAN;
    const char *at = strstr(text, k);
    return at ? strtod(at + strlen(k), NULL) : NAN;
}

/* A clear-water reference under light_color = red on a colour (RGGB) camera: the red channel's
 * alone, a one-channel reference (the others saw no light: their spots would be noise), which a
 * measurement under the same light takes. A 16-bit sensor and a bracket of 1 and 1000 us (the
 * spot unsaturated at 1 us). ss within 5 % of a mono camera's on the same bench (both read the
 * medium's 0.004 about 9 % low here, the small bench's multiple scattering); st within 25 % of
 * the truth 0.0045: the colour path's spot in a quarter of the pixels reads it low on this
 * 2-px beam (white light, channel r: 0.0040; red light: 0.0037 +- 0.00014; mono 0.00451). */
static void test_bayer_red_light_reference(void **state)
{
    (void)state;
    const char *bench = "depth_mm = 50\npixel_mm = 0.1\nsensor_width_px = 300\n"
                        "sensor_height_px = 240\nbeam_radius_mm = 0.2\n"
                        "beam_power_e_per_us = 3.503e+05\nexposure_us = 1000\ngain_dn_per_e = 1\n"
                        "black_level_dn = 256\nread_noise_e = 2.5\nbit_depth = 16\nseed = 3\n"
                        "effects = single_scattering direct_spot shot_noise read_noise black_level "
                        "quantisation clipping";
    char text[2048], path[6][256];
    const char *names[4] = {"ref_bayer.scene", "ref_clear.scene", "ref_mono.scene",
                            "ref_clear_mono.scene"};
    for (int k = 0; k < 4; k++) {
        snprintf(text, sizeof text, "%s%s\n%s%s", bench, k < 2 ? " bayer\nbayer_order = RGGB" : "",
                 k % 2 ? "medium = none\nss_per_mm = 0\nst_per_mm = 0\n"
                       : "medium = hg 0.9\nss_per_mm = 0.004\nst_per_mm = 0.0045\n", "");
        snprintf(path[k], sizeof path[k], "%s", tu_write_file(dir, names[k], text, strlen(text)));
    }
    const char *board = "name = sim\ncamera = sim\nlight = sim\nclock = sim\nsensor_width_px = 300\n"
                        "sensor_height_px = 240\nbit_depth = 16\ndepth_mm = 50\npixel_mm = 0.1\n"
                        "exposures_us = 1,1000\nbins = 64\n";
    snprintf(text, sizeof text, "%slight_color = red\n", board);
    snprintf(path[4], sizeof path[4], "%s", tu_write_file(dir, "ref_red.conf", text, strlen(text)));
    snprintf(path[5], sizeof path[5], "%s", tu_write_file(dir, "ref_white.conf", board, strlen(board)));
    static char outs[65536], errs[4096], ref_text[65536];
    char ref[2][320], out[2][320];
    for (int k = 0; k < 2; k++) { /* 0: the colour camera under red, 1: a mono camera */
        snprintf(ref[k], sizeof ref[k], "%s/red%d.ref", dir, k);
        snprintf(out[k], sizeof out[k], "%s/red_ref%d", dir, k);
        char *const take[] = {"phasecam", "reference", "--board", path[4 + k], "--scene",
                              path[1 + 2 * k], "--out", ref[k], NULL};
        int code = tu_fw_main_out(take, outs, errs, sizeof outs);
        if (code) fail_msg("reference %d: %d %s", k, code, errs);
        char *const run[] = {"phasecam", "run", "--board", path[4 + k], "--scene", path[2 * k],
                             "--reference", ref[k], "--out", out[k], NULL};
        code = tu_fw_main_out(run, outs, errs, sizeof outs);
        if (code) fail_msg("run %d with its reference: %d %s", k, code, errs);
    }
    assert_true(tu_slurp(ref[0], ref_text, sizeof ref_text) > 0);
    assert_null(strstr(ref_text, "channels = 3")); /* one channel: the red one */
    assert_null(strstr(ref_text, "channel = g"));
    const double st = json_key(out[0], "st_per_mm"), st_err = json_key(out[0], "st_err_per_mm");
    const double ss = json_key(out[0], "ss_per_mm"), ss_mono = json_key(out[1], "ss_per_mm");
    print_message("bayer, red light with its reference: st %.5f +- %.5f (truth 0.0045, mono %.5f), "
                  "ss %.5f (mono %.5f)\n", st, st_err, json_key(out[1], "st_per_mm"), ss, ss_mono);
    if (!(fabs(st - 0.0045) < 0.25 * 0.0045) || !(st_err > 0) || !(fabs(ss / ss_mono - 1) < 0.05))
        fail_msg("bayer, red light: st %g +- %g, ss %g (mono %g)", st, st_err, ss, ss_mono);
}

/* light_colors refuses a reference (one clear-water reference cannot serve several colours):
 * phasecam reference on such a board, nothing written. A colour camera measures each colour in
 * its matching channel alone: green (half the pixels) and blue (a quarter, the others dark; its
 * centre from the blue pixels alone) each give the medium's g within 0.01 (as the red-light
 * test). */
static void test_light_colors_refusals(void **state)
{
    (void)state;
    char text[2048], scene[256], board_path[256], ref_out[256], out_dir[256];
    static char outs[65536], errs[4096];
    snprintf(text, sizeof text, "%s", tu_bayer_scene_300x240);
    snprintf(scene, sizeof scene, "%s", tu_write_file(dir, "bayer.scene", text, strlen(text)));
    snprintf(text, sizeof text, "%slight_colors = green,blue\n", tu_sim_board_300x240);
    snprintf(board_path, sizeof board_path, "%s", tu_write_file(dir, "gb.conf", text, strlen(text)));
    snprintf(ref_out, sizeof ref_out, "%s/gb.ref", dir);
    char *const ref_run[] = {"phasecam", "reference", "--board", board_path, "--scene", scene,
                             "--out", ref_out, NULL};
    int code = tu_fw_main_out(ref_run, outs, errs, sizeof outs);
    assert_int_not_equal(code, 0);
    if (!strstr(errs, "light_colors (2 colours) with a reference: one clear-water reference "
                      "cannot serve several colours"))
        fail_msg("reference with light_colors: %d '%s'", code, errs);
    FILE *f = fopen(ref_out, "r");
    assert_null(f);
    /* a measurement given a reference (run --reference, serve's loaded one): refused before any
     * device is touched (none here) */
    static struct fw_devices none;
    static pc_reference ref;
    static pc_result res;
    ref.valid = 1;
    struct fw_capture_plan plan = {0};
    plan.n_light_colors = 3;
    pc_settings settings;
    pc_settings_default(&settings);
    char why[1024];
    assert_int_equal(fw_measure_devices(&none, &plan, &settings, &ref, &res, why, sizeof why),
                     -EINVAL);
    assert_non_null(strstr(why, "light_colors (3 colours) with a reference: one clear-water "
                                "reference cannot serve several colours, expected no reference"));
    snprintf(out_dir, sizeof out_dir, "%s/gb", dir);
    char *const run[] = {"phasecam", "run", "--board", board_path, "--scene", scene, "--out",
                         out_dir, NULL};
    code = tu_fw_main_out(run, outs, errs, sizeof outs);
    if (code)
        fail_msg("bayer camera, light_colors = green,blue: %d '%s'", code, errs);
    for (int c = 0; c < 2; c++) {
        const char *name = c ? "b" : "g";
        double g_err = NAN, g = json_channel_g(out_dir, name, &g_err);
        if (!(fabs(g - 0.9) < 0.01))
            fail_msg("bayer camera, %s light: g %g +- %g, expected the medium's 0.9", name, g, g_err);
    }
}

/* Measure command `seq` over fd and its end: done, or the server's log and a failure. */
static void measure_over_modbus(struct mh_server *srv, int fd, int seq)
{
    assert_int_equal(mh_command(fd, MB_CMD_MEASURE, (uint16_t)seq), 0);
    int st = mh_wait_status(fd, MB_STATUS_DONE | MB_STATUS_FAULT, 60000);
    if (!(st >= 0 && (st & MB_STATUS_DONE))) {
        mh_dump_log(srv);
        fail_msg("measure %d: status %d", seq, st);
    }
}

/* Over Modbus (serve on a board with light_colors = red,green,blue): a measure gives channels 3
 * (input 122), result_channel (holding 67) selects each, its HG g (input 106) its medium's
 * within 0.01 (as test_colour's Bayer one); measured twice, the same colours (the light shown
 * again after the sequence left it blue). */
static void test_modbus_light_colors(void **state)
{
    (void)state;
    char text[4096], scene_path[256], board_path[256];
    snprintf(text, sizeof text, "depth_mm = 50\npixel_mm = 0.1\nsensor_width_px = 600\n"
             "sensor_height_px = 450\nbeam_radius_mm = 0.2\nexposure_us = 1000\n"
             "gain_dn_per_e = 1\nblack_level_dn = 256\nread_noise_e = 2.5\nbit_depth = 12\n"
             "seed = 7\neffects = single_scattering direct_spot shot_noise read_noise black_level "
             "quantisation clipping\nmedium = hg 0.9\nss_per_mm = 0.004\nst_per_mm = 0.0045\n"
             "beam_power_e_per_us = 3.503e+05\nmedium_r = hg 0.85\nss_r_per_mm = 0.003\n"
             "st_r_per_mm = 0.0035\nbeam_power_r_e_per_us = 6.176e+05\nmedium_g = hg 0.9\n"
             "ss_g_per_mm = 0.004\nst_g_per_mm = 0.0045\nbeam_power_g_e_per_us = 3.503e+05\n"
             "medium_b = hg 0.93\nss_b_per_mm = 0.005\nst_b_per_mm = 0.0055\n"
             "beam_power_b_e_per_us = 2.8e+05\n");
    snprintf(scene_path, sizeof scene_path, "%s", tu_write_file(dir, "mb.scene", text, strlen(text)));
    snprintf(text, sizeof text, "name = sim\ncamera = sim\nlight = sim\nclock = sim\n"
             "sensor_width_px = 600\nsensor_height_px = 450\nbit_depth = 12\ndepth_mm = 50\n"
             "pixel_mm = 0.1\nexposure_us = 1000\nbins = 96\nlight_colors = red,green,blue\n");
    snprintf(board_path, sizeof board_path, "%s", tu_write_file(dir, "mb.conf", text, strlen(text)));
    static struct mh_server srv;
    const char *const args[] = {"--board", board_path, "--scene", scene_path, NULL};
    if (mh_start(&srv, args) != 0) fail_msg("server did not start");
    int fd = mh_connect(srv.port);
    static const double g_truth[3] = {0.85, 0.90, 0.93};
    for (int round = 0; round < 2; round++) {
        uint16_t v[4];
        assert_int_equal(mh_write1(fd, 67, 0), 0);
        measure_over_modbus(&srv, fd, round + 1);
        for (uint16_t ch = 0; ch < 3; ch++) {
            double g = NAN;
            assert_int_equal(mh_channel_g(fd, ch, v, &g), 0);
            assert_int_equal(v[0], 3);
            assert_int_equal(v[1], ch);
            if (!(fabs(g - g_truth[ch]) < 0.01))
                fail_msg("measure %d, channel %u: hg_g %g, expected %g", round + 1, ch, g,
                         g_truth[ch]);
        }
    }
    close(fd);
    mh_cleanup(&srv);
}

/* Over Modbus on a colour camera (cfa auto): light_color (holding 33-34) red makes a measure
 * of the red channel alone (channels 1, input 122; its HG g the medium's within 0.01); white
 * again gives the three channels. */
static void test_modbus_red_light_colour_camera(void **state)
{
    (void)state;
    char text[2048], scene_path[256], board_path[256];
    snprintf(text, sizeof text, "%s", tu_bayer_scene_300x240);
    snprintf(scene_path, sizeof scene_path, "%s", tu_write_file(dir, "mbred.scene", text, strlen(text)));
    snprintf(text, sizeof text, "%s", tu_sim_board_300x240);
    snprintf(board_path, sizeof board_path, "%s", tu_write_file(dir, "mbred.conf", text, strlen(text)));
    static struct mh_server srv;
    const char *const args[] = {"--board", board_path, "--scene", scene_path, NULL};
    if (mh_start(&srv, args) != 0) fail_msg("server did not start");
    int fd = mh_connect(srv.port);
    static const uint16_t colours[2][2] = {{0x00FF, 0x0000}, {0x00FF, 0xFFFF}}; /* red, white */
    static const uint16_t want_channels[2] = {1, 3};
    for (int round = 0; round < 2; round++) {
        assert_int_equal(mh_write(fd, 33, 2, colours[round]), 0);
        measure_over_modbus(&srv, fd, round + 1);
        uint16_t v[2];
        assert_int_equal(mh_read(fd, 4, 122, 1, v), 0);
        assert_int_equal(v[0], want_channels[round]);
        assert_int_equal(mh_read(fd, 4, 106, 2, v), 0);
        double g = mh_f32(v);
        if (!(fabs(g - 0.9) < 0.01))
            fail_msg("measure %d: hg_g %g, expected the medium's 0.9", round + 1, g);
    }
    close(fd);
    mh_cleanup(&srv);
}

static int setup(void **state)
{
    (void)state;
    return tu_mkdtemp(dir, sizeof dir, "/tmp/phasecam-projector-XXXXXX");
}

static int teardown(void **state)
{
    (void)state;
    return tu_rm_rf(dir);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_bayer_colour),
        cmocka_unit_test(test_mono_colour),
        cmocka_unit_test(test_colour_changes_after_the_first_frame),
        cmocka_unit_test(test_black_level),
        cmocka_unit_test(test_latency_in_the_bench),
        cmocka_unit_test(test_light_latency_command),
        cmocka_unit_test(test_red_light_measures_the_red_medium),
        cmocka_unit_test(test_light_colors_sequence),
        cmocka_unit_test(test_bayer_light_colors_sequence),
        cmocka_unit_test(test_bayer_red_light_reference),
        cmocka_unit_test(test_light_colors_refusals),
        cmocka_unit_test(test_modbus_light_colors),
        cmocka_unit_test(test_modbus_red_light_colour_camera),
    };
    return cmocka_run_group_tests_name("sim_projector", tests, setup, teardown);
}
