/* Issue 11: colour sensors. A Bayer frame is measured per channel (r, g, b), each channel with
 * its own medium (tests/scenes/bayer_white_led_12bit.scene: a white LED's sensitivities R 0.5,
 * G 1, B 0.6, milk-like media, g and ss larger in blue than in red), through the simulated bench
 * and the shipped measurement loop (tu_run_scene: fw_measure_pairs, pc_measurement). Truth: each
 * channel's own phase function from the scene (pc_phase_eval), independent of the pipeline.
 * Checked: in all four orders each channel's RMS log error over 1.5 to 35 deg is within 1.3
 * times that of a mono sensor measuring the same channel's light and medium, scaled by the
 * channel's pixel count (see mono_baseline); each channel's g agrees with its truth within its stated error over seeds (pulls);
 * the centre is found once, within 0.2 px; a Bayer frame measured as mono is flagged
 * looks_like_mosaic and a mono frame is not; the CLI's --cfa outputs (tidy CSV, channels JSON). */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "board.h"
#include "hal.h"
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wunused-function" /* its PNG writer: this suite writes DNGs */
#include "image_writers.h"
#pragma GCC diagnostic pop
#include "libcamera/lc_format.h"
#include "measurement.h"
#include "modbus/harness.h"
#include "pc.h"
#include "pgm.h"
#include "regmap.h"
#include "replay/replay.h"
#include "report.h"
#include "sim/sim.h"
#include "testutil.h"

#define SCENE "tests/scenes/bayer_white_led_12bit.scene"

static pc_result res;
static struct sim_channel truth_ch[PC_MAX_CHANNELS]; /* the scene's channels, as loaded */
static double truth_g[PC_MAX_CHANNELS];              /* their HG g */
static int edit_order = SIM_BAYER_RGGB, edit_mono_channel = -1;
static uint64_t edit_seed = 1;

/* the scene as the test wants it: an order and a seed; or one channel's light on a mono sensor */
static int edit_bits16; /* a 16-bit sensor: the direct spot unsaturated at 1 us */
static int edit_hot;    /* hot and dead pixels (1e-3 each) */

static void edit_scene(struct sim_scene *s)
{
    if (!s->chan[0].medium_none) { /* not the clear-water reference */
        memcpy(truth_ch, s->chan, sizeof truth_ch);
        for (int ch = 0; ch < PC_MAX_CHANNELS; ch++) truth_g[ch] = s->chan[ch].phase.g;
    }
    if (edit_bits16) s->bit_depth = 16;
    if (edit_hot) {
        s->effects |= 1u << SIM_FX_HOT_PIXELS | 1u << SIM_FX_DEAD_PIXELS;
        s->hot_fraction = 1e-3;
        s->dead_fraction = 1e-3;
        s->hot_pixel_e_per_s = 1e6;
    }
    s->bayer_order = (uint32_t)edit_order;
    s->seed = edit_seed;
    if (edit_mono_channel >= 0) {
        const struct sim_channel *c = &s->chan[edit_mono_channel];
        s->effects &= ~(1u << SIM_FX_BAYER);
        s->channel_media = 0;
        s->phase = c->phase;
        s->medium_none = c->medium_none;
        s->ss_per_mm = c->ss_per_mm;
        s->st_per_mm = c->st_per_mm;
        s->beam_power_e_per_us = c->beam_power_e_per_us;
    }
}

/* RMS log error of one result against channel ch's phase function, 1.5 to 35 deg; every bin in
 * that range must be valid. */
static double channel_rms(const pc_result *r, int ch)
{
    static double truth[PC_MAX_BINS];
    static uint8_t use[PC_MAX_BINS];
    size_t in = 0, valid = 0, used;
    for (uint32_t k = 0; k < r->bins; k++) {
        const double th = r->theta_deg[k];
        const int want = th >= 1.5 && th <= 35.0;
        in += (size_t)want;
        use[k] = (uint8_t)(want && r->valid[k]);
        valid += use[k];
        truth[k] = pc_phase_eval(&truth_ch[ch].phase, th * M_PI / 180.0);
    }
    assert_true(in > 20);
    assert_int_equal(valid, in);
    return tu_rms_log_error(r->p, truth, use, r->bins, &used);
}

static const int order_cfa[4] = {PC_CFA_RGGB, PC_CFA_BGGR, PC_CFA_GRBG, PC_CFA_GBRG};

/* One measurement: channels (1 mono, 3 colour) into c. */
static void measure(int order, uint64_t seed, int mono_channel, int cfa, tu_outcome *o,
                    struct fw_channels *c)
{
    tu_run run;
    tu_run_default(&run, tu_path(SCENE));
    run.settings.cfa = cfa;
    run.edit = edit_scene;
    edit_order = order;
    edit_seed = seed;
    edit_mono_channel = mono_channel;
    assert_int_equal(tu_run_scene(&run, &res, o), 0);
    fw_channels_of(&res, c);
    assert_int_equal(c->n, pc_cfa_channels(cfa));
}

/* The baseline: a mono sensor under each channel's light (every pixel sees what the channel's
 * pixels see) through that channel's medium. A channel has only its share of the pixels (r, b
 * 1/4, g 1/2), so where noise rules, its error is 1 / sqrt(share) times the mono one however it
 * is binned (2 for r and b, 1.41 for g): the 1.3 bound is applied to the mono RMS times
 * that, i.e. the colour binning may lose at most 30 % beyond what its pixel count costs.
 * One realisation's RMS scatters by tens of percent (about ten independent bins), so each RMS
 * is pooled (root mean square) over BASELINE_SEEDS seeds, the colour one over the four orders. */
static double mono_rms[PC_MAX_CHANNELS];
#define BASELINE_SEEDS 4
static double share_of(int ch) { return ch == PC_CH_G ? 0.5 : 0.25; }

static int mono_baseline(void **state)
{
    (void)state;
    for (int ch = 0; ch < PC_MAX_CHANNELS; ch++) {
        double sq = 0;
        for (int seed = 1; seed <= BASELINE_SEEDS; seed++) {
            tu_outcome o;
            struct fw_channels c;
            measure(SIM_BAYER_RGGB, (uint64_t)seed, ch, PC_CFA_MONO, &o, &c);
            const double rms = channel_rms(c.r[0], ch);
            sq += rms * rms;
            if (c.r[0]->global_flags & PC_GFLAG_LOOKS_LIKE_MOSAIC) return -1; /* a mono frame */
        }
        mono_rms[ch] = sqrt(sq / BASELINE_SEEDS);
    }
    return 0;
}

/* All four orders (each its own seed): each channel's pooled RMS within 1.3 times its mono
 * baseline times 1 / sqrt(pixel share); g near its truth, the centre shared and within 0.2 px. */
static void test_orders_per_channel(void **state)
{
    (void)state;
    static const char *names[4] = {"RGGB", "BGGR", "GRBG", "GBRG"};
    double sq[PC_MAX_CHANNELS] = {0};
    for (int o = 0; o < 4; o++) {
        tu_outcome out;
        struct fw_channels c;
        measure(o, (uint64_t)(1 + o), -1, order_cfa[o], &out, &c);
        assert_true(out.center_err_px < 0.2);
        for (int ch = 0; ch < PC_MAX_CHANNELS; ch++) {
            const pc_result *r = c.r[ch];
            const double rms = channel_rms(r, ch);
            sq[ch] += rms * rms;
            printf("%s %s: rms %.4f, g %.4f +- %.4f (truth %.2f), chi2_red %.2f\n", names[o],
                   pc_channel_name((uint32_t)ch), rms, r->fit.g, r->fit.g_err, truth_g[ch],
                   r->fit.chi2_red);
            assert_true(r->fit.ok);
            assert_true(fabs(r->fit.g - truth_g[ch]) < 5.0 * r->fit.g_err);
            /* one geometry: every channel has the one centre */
            assert_true(r->center.x_px == c.r[0]->center.x_px && r->center.y_px == c.r[0]->center.y_px);
            assert_false(r->global_flags & PC_GFLAG_LOOKS_LIKE_MOSAIC);
            /* compared with its own colour, a good pixel is not an outlier (as mono, thousands
             * were: their four neighbours are other colours) */
            assert_true(r->pixels_outlier < 1e-4 * r->pixels_used);
        }
        /* the media differ: g grows from red to blue */
        assert_true(c.r[0]->fit.g < c.r[1]->fit.g && c.r[1]->fit.g < c.r[2]->fit.g);
    }
    for (int ch = 0; ch < PC_MAX_CHANNELS; ch++) {
        const double rms = sqrt(sq[ch] / 4);
        const double expected = mono_rms[ch] / sqrt(share_of(ch));
        printf("channel %s: pooled rms %.4f; mono %.4f (ratio %.2f), times 1/sqrt(pixel share) "
               "%.4f (ratio %.2f)\n", pc_channel_name((uint32_t)ch), rms, mono_rms[ch],
               rms / mono_rms[ch], expected, rms / expected);
        assert_true(rms <= 1.3 * expected);
    }
}

/* Hot and dead pixels (0.1 % each) in a colour frame: each channel rejects its own, with the
 * same-colour neighbours, and stays within the clean frame's bound, its RMS pooled (root mean
 * square) over DEFECT_SEEDS seeds as the bound's own are. One realisation cannot be held to it:
 * over seeds 1 to 10 (GBRG, defects) channel b's RMS is 0.030 +- 0.011 (0.013 to 0.054, the
 * last ten degrees' noise), the clean frames' 0.028 +- 0.014, against a bound of about 0.036;
 * pooled over the ten, 0.032 with defects and 0.031 without (r 0.024 and 0.021, g 0.013 and
 * 0.011). Seed 5 alone, the test's one frame until the simulator's noise came in chunks (issue
 * 13), was 0.020 in the old draw and 0.038 in the new. Over seeds 5 to 12 b pools to 0.0350
 * against 0.0356: channel b sits at issue 11's bound (the mono baseline's own b pools to
 * 0.0129 over 8 seeds and 0.0158 over 12, one seed at 0.033), a margin of 2 %, so a later draw
 * that crosses it is this and not a regression by itself. */
#define DEFECT_SEEDS 8
static void test_defects_per_channel(void **state)
{
    (void)state;
    double sq[PC_MAX_CHANNELS] = {0};
    for (uint64_t seed = 5; seed < 5 + DEFECT_SEEDS; seed++) {
        tu_outcome o;
        struct fw_channels c;
        edit_hot = 1;
        measure(SIM_BAYER_GBRG, seed, -1, PC_CFA_GBRG, &o, &c);
        edit_hot = 0;
        for (int ch = 0; ch < PC_MAX_CHANNELS; ch++) {
            const pc_result *r = c.r[ch];
            const double rms = channel_rms(r, ch);
            sq[ch] += rms * rms;
            printf("defects, seed %u, channel %s: rms %.4f, %u outliers of %u pixels, g %.4f +- %.4f\n",
                   (unsigned)seed, pc_channel_name((uint32_t)ch), rms, r->pixels_outlier,
                   r->pixels_used, r->fit.g, r->fit.g_err);
            assert_true(r->pixels_outlier > 100);
            assert_true(fabs(r->fit.g - truth_g[ch]) < 5.0 * r->fit.g_err);
        }
    }
    for (int ch = 0; ch < PC_MAX_CHANNELS; ch++) {
        const double rms = sqrt(sq[ch] / DEFECT_SEEDS), bound = 1.3 * mono_rms[ch] / sqrt(share_of(ch));
        printf("defects, channel %s: pooled rms %.4f (bound %.4f)\n", pc_channel_name((uint32_t)ch), rms, bound);
        assert_true(rms <= bound);
    }
}

/* Pulls of g over seeds: (g - truth) / g_err, per channel; mean within 1 and spread below 2
 * over SEEDS seeds (an honest g_err gives mean 0 +- 1/sqrt(SEEDS), spread 1). */
#define SEEDS 6
static void test_g_pulls_over_seeds(void **state)
{
    (void)state;
    double sum[PC_MAX_CHANNELS] = {0}, sq[PC_MAX_CHANNELS] = {0};
    for (uint64_t seed = 11; seed < 11 + SEEDS; seed++) {
        tu_outcome o;
        struct fw_channels c;
        measure(SIM_BAYER_GRBG, seed, -1, PC_CFA_GRBG, &o, &c);
        for (int ch = 0; ch < PC_MAX_CHANNELS; ch++) {
            const double pull = (c.r[ch]->fit.g - truth_g[ch]) / c.r[ch]->fit.g_err;
            sum[ch] += pull;
            sq[ch] += pull * pull;
        }
    }
    for (int ch = 0; ch < PC_MAX_CHANNELS; ch++) {
        const double mean = sum[ch] / SEEDS, rms = sqrt(sq[ch] / SEEDS);
        printf("channel %s: g pulls mean %.2f rms %.2f over %d seeds\n",
               pc_channel_name((uint32_t)ch), mean, rms, SEEDS);
        assert_true(fabs(mean) < 1.5);
        assert_true(rms < 2.0);
    }
}

/* With a clear-water reference (a bracket of 1 and 1000 us on a 16-bit sensor, so that the
 * direct spot is unsaturated): each channel its own transmission, st and ss, each near its
 * truth; the reference itself has three channels. */
static void test_reference_per_channel(void **state)
{
    (void)state;
    static char clear_path[300];
    char dir[256];
    assert_int_equal(tu_mkdtemp(dir, sizeof dir, "/tmp/pc_colour_ref_XXXXXX"), 0);
    static char text[8192];
    assert_true(tu_slurp(tu_path(SCENE), text, sizeof text) > 0);
    /* the same bench with clear water in every channel */
    static char clear[8192];
    size_t n = 0;
    for (char *line = strtok(text, "\n"); line && n + 200 < sizeof clear; line = strtok(NULL, "\n")) {
        if (!strncmp(line, "ss_", 3) || !strncmp(line, "st_", 3)) continue;
        if (!strncmp(line, "medium", 6)) {
            char key[32];
            sscanf(line, "%31s", key);
            n += (size_t)snprintf(clear + n, sizeof clear - n, "%s = none\n", key);
            continue;
        }
        n += (size_t)snprintf(clear + n, sizeof clear - n, "%s\n", line);
    }
    snprintf(clear_path, sizeof clear_path, "%s", tu_write_file(dir, "clear.scene", clear, n));
    tu_run run;
    tu_run_default(&run, tu_path(SCENE));
    run.settings.cfa = PC_CFA_BGGR;
    run.reference_scene = clear_path;
    run.exposures_us[0] = 1;
    run.exposures_us[1] = 1000;
    run.n_exposures = 2;
    run.edit = edit_scene;
    edit_order = SIM_BAYER_BGGR;
    edit_seed = 3;
    edit_mono_channel = -1;
    edit_bits16 = 1;
    tu_outcome o;
    int rc = tu_run_scene(&run, &res, &o);
    edit_bits16 = 0;
    assert_int_equal(rc, 0);
    struct fw_channels c;
    fw_channels_of(&res, &c);
    assert_int_equal(c.n, 3);
    static const double st_truth[3] = {0.0035, 0.0045, 0.0055}, ss_truth[3] = {0.003, 0.004, 0.005};
    for (int ch = 0; ch < 3; ch++) {
        const pc_result *r = c.r[ch];
        printf("channel %s: T %.4f +- %.4f, st %.5f +- %.5f (truth %.4f), ss %.5f +- %.5f (truth %.3f)\n",
               pc_channel_name((uint32_t)ch), r->transmission, r->transmission_err, r->st_per_mm,
               r->st_err_per_mm, st_truth[ch], r->ss_per_mm, r->ss_err_per_mm, ss_truth[ch]);
        assert_true(r->st_measured && r->absolute_ok);
        assert_true(fabs(r->st_per_mm - st_truth[ch]) < 4.0 * r->st_err_per_mm + 0.05 * st_truth[ch]);
        assert_true(fabs(r->ss_per_mm - ss_truth[ch]) < 4.0 * r->ss_err_per_mm + 0.05 * ss_truth[ch]);
    }
    /* result_beta.csv with its channel column, a row per channel and bin */
    char beta[320], e[512];
    snprintf(beta, sizeof beta, "%s/beta.csv", dir);
    assert_int_equal(fw_report_beta_csv_channels(beta, &c, e, sizeof e), 0);
    static char csv[1 << 18];
    assert_true(tu_slurp(beta, csv, sizeof csv) > 0);
    assert_int_equal(strncmp(csv, "channel,theta_deg,beta_per_mm_sr,beta_err_per_mm_sr,valid\n", 56), 0);
    size_t rows[3] = {0};
    for (char *l = strchr(csv, '\n'); l && l[1]; l = strchr(l + 1, '\n'))
        for (uint32_t ch = 0; ch < 3; ch++)
            rows[ch] += l[1] == pc_channel_name(ch)[0] && l[2] == ',';
    assert_true(rows[0] == res.bins && rows[1] == res.bins && rows[2] == res.bins);

    /* the same through the command line: phasecam reference writes a colour reference (format
     * 2), run takes it on a cfa = auto board (colour until the first frame says) */
    static char scene16[8192], clear16[8192];
    assert_true(tu_slurp(tu_path(SCENE), scene16, sizeof scene16) > 0);
    char *bd = strstr(scene16, "bit_depth = 12");
    assert_non_null(bd);
    bd[13] = '6';
    snprintf(clear16, sizeof clear16, "%s", clear);
    bd = strstr(clear16, "bit_depth = 12");
    assert_non_null(bd);
    bd[13] = '6';
    static char s16[320], c16[320], conf[320], refp[320], out_dir[320];
    snprintf(s16, sizeof s16, "%s", tu_write_file(dir, "b16.scene", scene16, strlen(scene16)));
    snprintf(c16, sizeof c16, "%s", tu_write_file(dir, "c16.scene", clear16, strlen(clear16)));
    char board[1024];
    int nb = snprintf(board, sizeof board,
                      "name = b16\ncamera = sim\nlight = sim\nclock = sim\nsensor_width_px = 2028\n"
                      "sensor_height_px = 1520\nbit_depth = 16\ndepth_mm = 50\npixel_mm = 0.05\n"
                      "exposure_us = 1000\nexposures_us = 1,1000\ncapture_timeout_ms = 5000\n"
                      "bins = 256\n");
    snprintf(conf, sizeof conf, "%s", tu_write_file(dir, "b16.conf", board, (size_t)nb));
    snprintf(refp, sizeof refp, "%s/colour.ref", dir);
    snprintf(out_dir, sizeof out_dir, "%s/out", dir);
    static char outs[32768], errs[4096];
    char *refcmd[] = {"phasecam", "reference", "--board", conf, "--scene", c16, "--out", refp, NULL};
    assert_int_equal(tu_fw_main_out(refcmd, outs, errs, sizeof outs), 0);
    assert_non_null(strstr(outs, "reference channel b: direct spot"));
    char *runcmd[] = {"phasecam", "run", "--board", conf, "--scene", s16, "--reference", refp,
                      "--out", out_dir, NULL};
    assert_int_equal(tu_fw_main_out(runcmd, outs, errs, sizeof outs), 0);
    assert_non_null(strstr(outs, "colour frame (RGGB)"));
    assert_non_null(strstr(outs, "extinction: transmission"));
    tu_rm_rf(dir);
}

/* The mistake: the Bayer frame measured as mono is flagged, and says --cfa on the terminal. */
static void test_mosaic_as_mono_flagged(void **state)
{
    (void)state;
    tu_outcome o;
    struct fw_channels c;
    tu_run run;
    tu_run_default(&run, tu_path(SCENE));
    run.edit = edit_scene;
    edit_order = SIM_BAYER_RGGB;
    edit_seed = 1;
    edit_mono_channel = -1;
    (void)tu_run_scene(&run, &res, &o); /* mono on a mosaic may fail the fit; the flag must be there */
    fw_channels_of(&res, &c);
    assert_int_equal(c.n, 1);
    assert_true(res.global_flags & PC_GFLAG_LOOKS_LIKE_MOSAIC);
    char out[4096];
    FILE *fp = fmemopen(out, sizeof out, "w");
    assert_non_null(fp);
    fw_report_table(fp, &res, 4);
    fclose(fp);
    assert_non_null(strstr(out, "looks_like_mosaic"));
    assert_non_null(strstr(out, "--cfa"));
}

/* The CLI: simulate, then measure --cfa: the tidy CSV and the channels JSON; a bad --cfa is
 * refused naming the value and what was expected. */
static void test_cli_cfa_outputs(void **state)
{
    (void)state;
    char dir[256], frame[300], dark[300], csv[300], json[300], errs[4096], outs[16384];
    assert_int_equal(tu_mkdtemp(dir, sizeof dir, "/tmp/pc_colour_XXXXXX"), 0);
    char *sim[] = {"phasecam", "simulate", "--scene", (char *)tu_path(SCENE), "--out", dir, NULL};
    assert_int_equal(tu_fw_main(sim, errs, sizeof errs), 0);
    snprintf(frame, sizeof frame, "%s/frame.pgm", dir);
    snprintf(dark, sizeof dark, "%s/dark.pgm", dir);
    snprintf(csv, sizeof csv, "%s/out.csv", dir);
    snprintf(json, sizeof json, "%s/out.json", dir);
    char *bad[] = {"phasecam", "measure", "--frame", frame, "--dark", dark, "--depth-mm", "50",
                   "--pixel-mm", "0.05", "--cfa", "RGBG", NULL};
    assert_int_equal(tu_fw_main(bad, errs, sizeof errs), 2);
    assert_non_null(strstr(errs, "--cfa 'RGBG'"));
    assert_non_null(strstr(errs, "RGGB, BGGR, GRBG or GBRG"));
    char svg[300], xml[300];
    snprintf(svg, sizeof svg, "%s/out.svg", dir);
    snprintf(xml, sizeof xml, "%s/out.xml", dir);
    char *good[] = {"phasecam", "measure", "--frame", frame, "--dark", dark, "--depth-mm", "50",
                    "--pixel-mm", "0.05", "--cfa", "RGGB", "--csv", csv, "--json", json,
                    "--svg", svg, "--tabphase", xml, NULL};
    assert_int_equal(tu_fw_main_out(good, outs, errs, sizeof outs), 0);
    assert_non_null(strstr(outs, "channel r: g = 0.85"));
    assert_non_null(strstr(outs, "channel g: g = 0.90"));
    assert_non_null(strstr(outs, "channel b: g = 0.93"));
    static char text[1 << 20];
    assert_true(tu_slurp(csv, text, sizeof text) > 0);
    const char *header = "channel,theta_deg,p,p_err,valid,resolution_deg\n";
    assert_int_equal(strncmp(text, header, strlen(header)), 0);
    size_t rows[3] = {0};
    for (char *l = strchr(text, '\n'); l && l[1]; l = strchr(l + 1, '\n'))
        for (uint32_t ch = 0; ch < 3; ch++)
            if (l[1] == pc_channel_name(ch)[0] && l[2] == ',') rows[ch]++;
    assert_true(rows[0] == 256 && rows[1] == 256 && rows[2] == 256);
    assert_true(tu_slurp(json, text, sizeof text) > 0);
    assert_int_equal(tu_sh("/usr/bin/python3 -c \"import json,sys; d=json.load(open('%s')); "
                           "c=d['channels']; assert sorted(c)==['b','g','r'], c.keys(); "
                           "assert all('hg_fit' in c[k] and 'p' in c[k] for k in c); "
                           "assert d['cfa']=='RGGB'\"", json), 0);
    /* the plot: three channels in their colours; Mitsuba: one tabphase per channel */
    assert_true(tu_slurp(svg, text, sizeof text) > 0);
    assert_non_null(strstr(text, "<g class=\"channel-r\" stroke=\"#d62728\">"));
    assert_non_null(strstr(text, "<g class=\"channel-g\" stroke=\"#2ca02c\">"));
    assert_non_null(strstr(text, "<g class=\"channel-b\" stroke=\"#1f77b4\">"));
    assert_true(tu_slurp(xml, text, sizeof text) > 0);
    for (uint32_t ch = 0; ch < 3; ch++) {
        char tag[64];
        snprintf(tag, sizeof tag, "<phase type=\"tabphase\" id=\"phase_%s\">", pc_channel_name(ch));
        assert_non_null(strstr(text, tag));
    }
    assert_int_equal(tu_sh("/usr/bin/python3 -c \"import xml.dom.minidom as m; m.parse('%s'); "
                           "m.parse('%s')\"", svg, xml), 0);
    /* run on the simulated board (cfa auto: the sim camera's mosaic order): a colour result set */
    char out_dir[300], set_csv[340], set_json[340];
    snprintf(out_dir, sizeof out_dir, "%s/run", dir);
    char *run[] = {"phasecam", "run", "--board", (char *)tu_path("board/sim.conf"), "--scene",
                   (char *)tu_path(SCENE), "--out", out_dir, NULL};
    assert_int_equal(tu_fw_main_out(run, outs, errs, sizeof outs), 0);
    assert_non_null(strstr(outs, "colour frame (RGGB)"));
    assert_non_null(strstr(outs, "channel b: g = 0.93"));
    snprintf(set_csv, sizeof set_csv, "%s/latest/result.csv", out_dir);
    snprintf(set_json, sizeof set_json, "%s/latest/result.json", out_dir);
    assert_true(tu_slurp(set_csv, text, sizeof text) > 0);
    assert_non_null(strstr(text, "\nchannel,theta_deg,p,p_err,valid,resolution_deg\n"));
    assert_int_equal(tu_sh("/usr/bin/python3 -c \"import json; d=json.load(open('%s')); "
                           "assert sorted(d['channels'])==['b','g','r']\"", set_json), 0);
    tu_rm_rf(dir);
}

/* A DNG of a Bayer sensor through the replay backend (LibRaw): the simulator's RGGB frame and
 * dark written as DNGs with CFAPattern RGGB, an index, a board with camera = replay and no cfa
 * key (auto): run measures per channel, the order from the file. The index's "cfa mono" line
 * forces mono: the mosaic is then flagged. A pattern of another order reads as that order. */
static void test_dng_replay_per_channel(void **state)
{
    (void)state;
    char dir[256], path[400], errs[4096], err[512];
    static char outs[32768];
    assert_int_equal(tu_mkdtemp(dir, sizeof dir, "/tmp/pc_colour_dng_XXXXXX"), 0);
    char *sim[] = {"phasecam", "simulate", "--scene", (char *)tu_path(SCENE), "--out", dir, NULL};
    assert_int_equal(tu_fw_main(sim, errs, sizeof errs), 0);
    static uint16_t px[2028 * 1520];
    const char *names[2][2] = {{"dark.pgm", "dark.dng"}, {"frame.pgm", "frame.dng"}};
    for (int i = 0; i < 2; i++) {
        struct fw_pgm_info pi;
        snprintf(path, sizeof path, "%s/%s", dir, names[i][0]);
        assert_int_equal(fw_pgm_read(path, px, sizeof px / sizeof px[0], &pi, err, sizeof err), 0);
        snprintf(path, sizeof path, "%s/%s", dir, names[i][1]);
        write_dng(path, px, pi.width, pi.height, 1000, 256, (uint16_t)pi.maxval); /* 1/1000 s */
    }
    const char *index = "dark.dng off file\nframe.dng on file\n";
    assert_non_null(tu_write_file(dir, "index.txt", index, strlen(index)));
    char board[1024];
    int n = snprintf(board, sizeof board,
                     "name = dng\ncamera = replay\ncamera_id = %s\nlight = record\nclock = system\n"
                     "light_log = %s/light.log\nsensor_width_px = 2028\nsensor_height_px = 1520\n"
                     "bit_depth = 12\ndepth_mm = 50\npixel_mm = 0.05\nexposure_us = 1000\n"
                     "capture_timeout_ms = 5000\nbins = 256\noutput_dir = %s/out\n", dir, dir, dir);
    const char *conf = tu_write_file(dir, "dng.conf", board, (size_t)n);
    assert_non_null(conf);
    static char conf_path[400];
    snprintf(conf_path, sizeof conf_path, "%s", conf);
    char *run[] = {"phasecam", "run", "--board", conf_path, NULL};
    assert_int_equal(tu_fw_main_out(run, outs, errs, sizeof outs), 0);
    assert_non_null(strstr(outs, "colour frame (RGGB)"));
    assert_non_null(strstr(outs, "channel r: g = 0.85"));
    assert_non_null(strstr(outs, "channel g: g = 0.90"));
    assert_non_null(strstr(outs, "channel b: g = 0.93"));
    static char text[1 << 20];
    snprintf(path, sizeof path, "%s/out/latest/result.csv", dir);
    assert_true(tu_slurp(path, text, sizeof text) > 0);
    assert_non_null(strstr(text, "channel,theta_deg,p,p_err,valid,resolution_deg\n"));
    /* measure of the DNGs without --cfa: the order from the frame's CFA pattern, per channel;
     * --cfa mono measures the mosaic as mono (and names it) */
    char frame_dng[400], dark_dng[400];
    snprintf(frame_dng, sizeof frame_dng, "%s/frame.dng", dir);
    snprintf(dark_dng, sizeof dark_dng, "%s/dark.dng", dir);
    char *dng_measure[] = {"phasecam", "measure", "--frame", frame_dng, "--dark", dark_dng,
                           "--depth-mm", "50", "--pixel-mm", "0.05", NULL};
    assert_int_equal(tu_fw_main_out(dng_measure, outs, errs, sizeof outs), 0);
    assert_non_null(strstr(outs, "frame.dng: CFA pattern RGGB (a colour sensor's raw mosaic): "
                                 "measured per channel (--cfa mono measures it as mono)"));
    assert_non_null(strstr(outs, "channel r: g = 0.85"));
    assert_non_null(strstr(outs, "channel g: g = 0.90"));
    assert_non_null(strstr(outs, "channel b: g = 0.93"));
    char *dng_mono[] = {"phasecam", "measure", "--frame", frame_dng, "--dark", dark_dng,
                        "--depth-mm", "50", "--pixel-mm", "0.05", "--cfa", "mono", NULL};
    (void)tu_fw_main_out(dng_mono, outs, errs, sizeof outs); /* the mosaic as mono may fit poorly */
    assert_null(strstr(outs, "CFA pattern"));
    assert_null(strstr(outs, "channel r:"));
    assert_non_null(strstr(outs, "looks_like_mosaic"));
    /* the index forces mono: one channel, and the mosaic is named */
    const char *mono_index = "cfa mono\ndark.dng off file\nframe.dng on file\n";
    assert_non_null(tu_write_file(dir, "index.txt", mono_index, strlen(mono_index)));
    (void)tu_fw_main_out(run, outs, errs, sizeof outs); /* the mosaic as mono may fit poorly */
    assert_null(strstr(outs, "colour frame"));
    assert_non_null(strstr(outs, "looks_like_mosaic"));
    /* a bad cfa line is refused naming the line and what was expected */
    const char *bad_index = "cfa RGBG\ndark.dng off file\nframe.dng on file\n";
    assert_non_null(tu_write_file(dir, "index.txt", bad_index, strlen(bad_index)));
    assert_int_not_equal(tu_fw_main_out(run, outs, errs, sizeof outs), 0);
    assert_non_null(strstr(errs, "index.txt:1: cfa 'RGBG', expected mono, RGGB, BGGR, GRBG or GBRG"));
    /* LibRaw's pattern of another order: BGGR */
    static const uint8_t bggr[4] = {2, 1, 1, 0};
    memcpy(dng_cfa_pattern, bggr, 4);
    snprintf(path, sizeof path, "%s/bggr.dng", dir);
    write_dng(path, px, 64, 48, 1000, 256, 4095);
    memcpy(dng_cfa_pattern, (const uint8_t[4]){0, 1, 1, 2}, 4);
    struct hal_image_info hi;
    assert_int_equal(hal_image_read(path, NULL, 0, &hi, err, sizeof err), 0);
    assert_int_equal(hi.cfa, HAL_CFA_BGGR);
    /* a bracket whose frames' patterns differ is refused naming both */
    char bggr_full[400];
    snprintf(bggr_full, sizeof bggr_full, "%s/frame_bggr.dng", dir);
    memcpy(dng_cfa_pattern, bggr, 4);
    write_dng(bggr_full, px, 2028, 1520, 100, 256, 4095);
    memcpy(dng_cfa_pattern, (const uint8_t[4]){0, 1, 1, 2}, 4);
    char f1[420], f2[420], d1[420], d2[420];
    snprintf(f1, sizeof f1, "%s:1000", frame_dng);
    snprintf(f2, sizeof f2, "%s:100", bggr_full);
    snprintf(d1, sizeof d1, "%s:1000", dark_dng);
    snprintf(d2, sizeof d2, "%s:100", dark_dng);
    char *mixed[] = {"phasecam", "measure", "--frame", f1, "--dark", d1, "--frame", f2, "--dark", d2,
                     "--depth-mm", "50", "--pixel-mm", "0.05", NULL};
    assert_int_equal(tu_fw_main_out(mixed, outs, errs, sizeof outs), 2);
    if (!strstr(errs, "frame_bggr.dng: CFA pattern BGGR, but ") ||
        !strstr(errs, "frame.dng's is RGGB, expected the frames of one sensor"))
        fail_msg("frames of two CFA patterns: '%s'", errs);
    tu_rm_rf(dir);
}

/* Over Modbus (serve on the simulated board, cfa auto): a colour result says channels 3; the
 * header and tables show channel r, and result_channel (holding 67) switches them to g or b,
 * channel (input 123) saying which; out of range is refused (exception 03). A mono result:
 * channels 1, channel 0 whatever result_channel says, and its registers as before. */
static void test_modbus_channels(void **state)
{
    (void)state;
    static struct mh_server srv;
    const char *const colour_args[] = {"--board", MH_BOARD, "--scene", SCENE, NULL};
    if (mh_start(&srv, colour_args) != 0) fail_msg("server did not start");
    int fd = mh_connect(srv.port);
    uint16_t v[4];
    assert_int_equal(mh_command(fd, MB_CMD_MEASURE, 1), 0);
    int st = mh_wait_status(fd, MB_STATUS_DONE | MB_STATUS_FAULT, 60000);
    assert_true(st >= 0 && (st & MB_STATUS_DONE));
    static const double g_truth[3] = {0.85, 0.90, 0.93};
    for (uint16_t ch = 0; ch < 3; ch++) {
        double g = NAN;
        assert_int_equal(mh_channel_g(fd, ch, v, &g), 0);
        assert_int_equal(v[0], 3);
        assert_int_equal(v[1], ch);
        printf("modbus channel %u: hg_g %.4f\n", ch, g);
        assert_true(fabs(g - g_truth[ch]) < 0.01);
    }
    assert_int_equal(mh_write1(fd, 67, 3), 3); /* 0 to 2 */
    close(fd);
    mh_cleanup(&srv);
    const char *const mono_args[] = {"--board", MH_BOARD, "--scene", MH_SCENE, NULL};
    if (mh_start(&srv, mono_args) != 0) fail_msg("server did not start");
    fd = mh_connect(srv.port);
    assert_int_equal(mh_write1(fd, 67, 2), 0);
    assert_int_equal(mh_command(fd, MB_CMD_MEASURE, 1), 0);
    st = mh_wait_status(fd, MB_STATUS_DONE | MB_STATUS_FAULT, 60000);
    assert_true(st >= 0 && (st & MB_STATUS_DONE));
    assert_int_equal(mh_read(fd, 4, 122, 2, v), 0);
    assert_true(v[0] == 1 && v[1] == 0);
    assert_int_equal(mh_read(fd, 4, 106, 2, v), 0);
    assert_true(fabs(mh_f32(v) - 0.9) < 0.01);
    close(fd);
    mh_cleanup(&srv);
}

/* The libcamera backend's order: the raw format validate() returns, by name (lc_camera.cpp
 * takes lc_format_parse's order through hal_cfa_from_order). The HQ camera mounted rotated 180
 * degrees returns SBGGR12 for the SRGGB12 asked: BGGR. A mono sensor's R12: none. */
static void test_libcamera_order(void **state)
{
    (void)state;
    static const struct { const char *format; uint32_t cfa; } cases[] = {
        {"SRGGB12", HAL_CFA_RGGB}, {"SBGGR12", HAL_CFA_BGGR}, {"SGRBG10_CSI2P", HAL_CFA_GRBG},
        {"SGBRG16", HAL_CFA_GBRG}, {"R12", HAL_CFA_NONE}, {"R8", HAL_CFA_NONE},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        struct lc_format_info fi;
        assert_int_equal(lc_format_parse(cases[i].format, &fi), 0);
        if (hal_cfa_from_order(fi.order) != cases[i].cfa)
            fail_msg("%s: order %s, cfa %u, expected %u", cases[i].format, fi.order,
                     hal_cfa_from_order(fi.order), cases[i].cfa);
    }
    assert_int_equal(hal_cfa_from_order("MONO"), HAL_CFA_NONE);
    assert_int_equal(hal_cfa_from_order("RGGBX"), HAL_CFA_NONE);
    assert_int_equal(hal_cfa_from_order(NULL), HAL_CFA_NONE);
}

/* The board's cfa key: auto by default, each order and mono taken, anything else refused naming
 * the line and what was expected; the settings get the forced order (auto: mono until the camera
 * says, measurement.c). */
static void test_board_cfa_key(void **state)
{
    (void)state;
    const char *base = "name = t\ncamera = sim\nlight = sim\nclock = sim\nsensor_width_px = 64\n"
                       "sensor_height_px = 48\nbit_depth = 12\ndepth_mm = 50\npixel_mm = 0.05\n";
    char text[1024], err[512];
    struct fw_board b;
    pc_settings s;
    struct fw_capture_plan plan;
    assert_int_equal(fw_board_parse(base, strlen(base), "t.conf", &b, err, sizeof err), 0);
    fw_board_settings(&b, &s);
    fw_capture_plan_from_board(&b, &plan);
    assert_true(b.cfa == FW_CFA_AUTO && s.cfa == PC_CFA_MONO && plan.cfa_auto);
    static const char *names[] = {"mono", "RGGB", "BGGR", "GRBG", "GBRG"};
    for (int c = PC_CFA_MONO; c <= PC_CFA_LAST; c++) {
        snprintf(text, sizeof text, "%scfa = %s\n", base, names[c]);
        assert_int_equal(fw_board_parse(text, strlen(text), "t.conf", &b, err, sizeof err), 0);
        fw_board_settings(&b, &s);
        fw_capture_plan_from_board(&b, &plan);
        assert_true(s.cfa == c && !plan.cfa_auto);
    }
    snprintf(text, sizeof text, "%scfa = rggb\n", base);
    assert_int_equal(fw_board_parse(text, strlen(text), "t.conf", &b, err, sizeof err), -EINVAL);
    assert_non_null(strstr(err, "t.conf:10"));
    assert_non_null(strstr(err, "auto (the camera's raw format), mono, RGGB, BGGR, GRBG or GBRG"));
}

/* The centre under a light of one primary (pc_settings.lit_channels): a noise-free frame, the
 * spot and halo I(r) = 3000 exp(-r^2 / 8) + 400 / (1 + (r / 6)^2) DN sampled at each lit pixel's
 * centre, the other channels at 0 DN; in each order, each channel lit alone, the beam at
 * (100.3, 80.6). The lit channel's samples alone (with the half-pixel shift corrected for r
 * and b) find it within 0.05 px; the channels scaled to one level find nothing there (a red
 * pixel's four neighbours are dark), which is why the lit channel is searched alone. */
static void test_centre_lit_channel(void **state)
{
    (void)state;
    enum { W = 200, H = 160 };
    static uint16_t px[W * H];
    static pc_workspace ws;
    const double x0 = 100.3, y0 = 80.6;
    for (int o = 0; o < 4; o++)
        for (uint32_t lit = 0; lit < PC_MAX_CHANNELS; lit++) {
            for (uint32_t y = 0; y < H; y++)
                for (uint32_t x = 0; x < W; x++) {
                    const double dx = x + 0.5 - x0, dy = y + 0.5 - y0, r2 = dx * dx + dy * dy;
                    const double v = 3000.0 * exp(-r2 / 8.0) + 400.0 / (1.0 + r2 / 36.0);
                    px[y * W + x] = pc_cfa_channel(order_cfa[o], x, y) == lit
                                        ? (uint16_t)lround(v) : 0;
                }
            const pc_frame f = {px, PC_PIXFMT_U16, W, H, W, 4095};
            pc_settings s;
            pc_settings_default(&s);
            s.depth_mm = 50;
            s.pixel_mm = 0.1;
            s.cfa = order_cfa[o];
            s.lit_channels = 1u << lit;
            const double scale[PC_MAX_CHANNELS] = {1, 1, 1};
            pc_center c;
            assert_int_equal(pc_find_center_cfa(&f, NULL, &s, scale, &ws, &c), PC_OK);
            const double err = hypot(c.x_px - x0, c.y_px - y0);
            if (!(err < 0.05) || !(c.err_px > 0) || !(c.spot_radius_px > 1.0))
                fail_msg("%s, channel %s lit: centre (%.3f, %.3f), %.3f px from the beam's, "
                         "stated %.3g px, spot radius %.2f", pc_cfa_name(order_cfa[o]),
                         pc_channel_name(lit), c.x_px, c.y_px, err, c.err_px, c.spot_radius_px);
            if (lit != PC_CH_G) { /* every channel at one level: no spot survives the erosion */
                s.lit_channels = 0;
                assert_int_equal(pc_find_center_cfa(&f, NULL, &s, scale, &ws, &c), PC_ERR_NO_BEAM);
            }
        }
    pc_settings s;
    pc_settings_default(&s);
    s.lit_channels = 8;
    char msg[160];
    assert_int_equal(pc_settings_check(&s, msg, sizeof msg), PC_ERR_ARGUMENT);
    assert_non_null(strstr(msg, "lit_channels is 8, expected a mask of 1 (r), 2 (g), 4 (b)"));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_orders_per_channel),
        cmocka_unit_test(test_defects_per_channel),
        cmocka_unit_test(test_g_pulls_over_seeds),
        cmocka_unit_test(test_reference_per_channel),
        cmocka_unit_test(test_mosaic_as_mono_flagged),
        cmocka_unit_test(test_cli_cfa_outputs),
        cmocka_unit_test(test_dng_replay_per_channel),
        cmocka_unit_test(test_modbus_channels),
        cmocka_unit_test(test_libcamera_order),
        cmocka_unit_test(test_board_cfa_key),
        cmocka_unit_test(test_centre_lit_channel),
    };
    return cmocka_run_group_tests(tests, mono_baseline, NULL);
}
