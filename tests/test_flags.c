/* Every global flag of README.md "Reading the output" (no_beam, center_outside, all_saturated,
 * no_halo, fit_failed, too_few_radii, too_clear, too_turbid, ms_thick, ms_corrected,
 * spot_saturated; the guard rails fit_at_bound, fit_poor, dark_above_frame, slant_uncorrected
 * through measure) fires through build/phasecam, where a user reads it:
 *   - `phasecam measure` on PGM files that `phasecam simulate --exposure-us` renders;
 *   - `phasecam run` on a simulated board and scene written here.
 * When a result is written the flag must be in result.json's "global_flags" and on the terminal
 * table's "global flags:" line (firmware/report.c). A flag that stops the measurement (no_beam,
 * no_halo, center_outside) is an error exit today: nothing is written, and the message on stderr
 * must say what is wrong; the exit status is 2 for `measure` (files are the user's input) and 1
 * for `run` (the measurement's errors count as the device's, fw_exit_status FW_ORIGIN_DEVICE).
 * Where it is cheap, the same setup without the trigger must not raise the flag.
 *
 * The bench is bench_milk_hg09.scene shrunk to 400x300 px (beam at (200.3, 150.6), so the full
 * circle about it is 149.4 px, 8.5 degrees at 50 mm and 0.05 mm/px) with the board's bracket cut
 * to 5 and 20000 us: at 5 us the spot is unsaturated (about 1400 e- a pixel, 12 bit), at 20000 us
 * it saturates and the halo at 23 px is 3000 e-. One measurement takes about 0.3 s of CPU. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include "report.h"
#include "testutil.h"

static char dir[64];
static char out_txt[1 << 16], err_txt[1 << 14], json[1 << 20];
static int have_json;

/* ---- scenes and boards ---- */
typedef struct {
    const char *medium;
    double ss_per_mm, st_per_mm;
    double beam_x_px, beam_y_px;
    double power_e_per_us;
} scene;

/* bench_milk_hg09 on 400x300: ss Z = 0.2, T = exp(-0.0045 * 50) = 0.80 against water */
static const scene MILK = {"hg 0.9", 0.004, 0.0047, 200.3, 150.6, 1.7515e4};
/* bench_clear_water on 400x300: no scatterer, water's own 0.0002/mm */
static const scene WATER = {"none", 0, 0.0002, 200.3, 150.6, 1.7515e4};

static void write_scene(const char *name, const scene *s)
{
    char text[2048], file[80];
    snprintf(text, sizeof text,
             "# test_flags.c: bench_milk_hg09.scene on a 400x300 sensor, edited per test\n"
             "medium = %s\nss_per_mm = %.9g\nst_per_mm = %.9g\ndepth_mm = 50\npixel_mm = 0.05\n"
             "sensor_width_px = 400\nsensor_height_px = 300\nbeam_x_px = %.9g\nbeam_y_px = %.9g\n"
             "beam_radius_mm = 0.2\nbeam_power_e_per_us = %.9g\nexposure_us = 20000\n"
             "analogue_gain = 1\ngain_dn_per_e = 1\nblack_level_dn = 256\nread_noise_e = 2.5\n"
             "bit_depth = 12\nseed = 1\n"
             "effects = single_scattering direct_spot shot_noise read_noise black_level "
             "quantisation clipping\n",
             s->medium, s->ss_per_mm, s->st_per_mm, s->beam_x_px, s->beam_y_px, s->power_e_per_us);
    snprintf(file, sizeof file, "%s.scene", name);
    assert_non_null(tu_write_file(dir, file, text, strlen(text)));
}

/* board/sim.conf on 400x300; `exposures` is a board line ("exposures_us = 5,20000" or
 * "exposure_us = 20000"), `extra` more lines or "". */
static void write_board(const char *name, const char *exposures, const char *extra)
{
    char text[1024], file[80];
    snprintf(text, sizeof text,
             "name = flags\ncamera = sim\nlight = sim\nclock = sim\n"
             "sensor_width_px = 400\nsensor_height_px = 300\nbit_depth = 12\n"
             "depth_mm = 50\npixel_mm = 0.05\n%s\nframes_per_exposure = 1\nanalogue_gain = 1\n"
             "capture_timeout_ms = 5000\n%s\n",
             exposures, extra);
    snprintf(file, sizeof file, "%s.conf", name);
    assert_non_null(tu_write_file(dir, file, text, strlen(text)));
}
#define BRACKET "exposures_us = 5,20000"
#define SINGLE "exposure_us = 20000"

/* ---- running phasecam ---- */
static void slurp_or_empty(const char *name, char *buf, size_t cap)
{
    char path[128];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    if (tu_slurp(path, buf, cap) < 0) buf[0] = '\0';
}

/* build/phasecam ARGS, stdout and stderr kept; its exit status. */
static int phasecam(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
static int phasecam(const char *fmt, ...)
{
    char args[4096];
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(args, sizeof args, fmt, ap);
    va_end(ap);
    assert_true(n > 0 && (size_t)n < sizeof args);
    const char *bin = tu_phasecam();
    if (access(bin, X_OK) != 0) fail_msg("%s is not built (make first)", bin);
    int rc = tu_sh("%s %s >%s/stdout.txt 2>%s/stderr.txt", bin, args, dir, dir);
    slurp_or_empty("stdout.txt", out_txt, sizeof out_txt);
    slurp_or_empty("stderr.txt", err_txt, sizeof err_txt);
    return rc;
}

static void load_json(const char *name)
{
    char path[128];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    have_json = tu_slurp(path, json, sizeof json) >= 0;
    if (!have_json) json[0] = '\0';
}

/* phasecam run on dir/BOARD.conf and dir/SCENE.scene (REF_SCENE.scene first when not NULL); the
 * result folder is emptied first, so a JSON left by an earlier call never counts. */
static int run(const char *board, const char *scene_name, const char *ref_scene, const char *extra)
{
    char ref[128] = "";
    if (ref_scene) snprintf(ref, sizeof ref, "--reference-scene %s/%s.scene", dir, ref_scene);
    assert_int_equal(tu_sh("rm -rf %s/run", dir), 0);
    int rc = phasecam("run --board %s/%s.conf --scene %s/%s.scene %s --out %s/run %s", dir, board,
                      dir, scene_name, ref, dir, extra);
    load_json("run/latest/result.json");
    return rc;
}

/* phasecam simulate of dir/SCENE.scene at US microseconds into dir/SCENE_US/ */
static void simulate(const char *scene_name, unsigned us, unsigned seed)
{
    assert_int_equal(phasecam("simulate --scene %s/%s.scene --out %s/%s_%u --exposure-us %u --seed %u",
                              dir, scene_name, dir, scene_name, us, us, seed), 0);
}

/* phasecam measure on SCENE's frames at the n exposures (rendered here, seeds 1, 2, ...), each
 * with its dark, and REF_SCENE's frames at the same exposures as --reference when not NULL (the
 * darks are the same sensor's: light off). */
static const char *geometry = "--depth-mm 50 --pixel-mm 0.05"; /* the scene's, unless a test lies */
static int measure(const char *scene_name, const unsigned *us, int n, const char *ref_scene,
                   const char *extra)
{
    char args[3072] = "", part[512];
    for (int i = 0; i < n; i++) {
        simulate(scene_name, us[i], 1 + (unsigned)i);
        snprintf(part, sizeof part, " --frame %s/%s_%u/frame.pgm:%u --dark %s/%s_%u/dark.pgm:%u", dir,
                 scene_name, us[i], us[i], dir, scene_name, us[i], us[i]);
        strncat(args, part, sizeof args - strlen(args) - 1);
        if (ref_scene) {
            simulate(ref_scene, us[i], 11 + (unsigned)i);
            snprintf(part, sizeof part, " --reference %s/%s_%u/frame.pgm:%u", dir, ref_scene, us[i],
                     us[i]);
            strncat(args, part, sizeof args - strlen(args) - 1);
        }
    }
    char path[128];
    snprintf(path, sizeof path, "%s/m.json", dir);
    unlink(path);
    int rc = phasecam("measure%s %s --json %s/m.json --csv %s/m.csv %s", args, geometry, dir, dir,
                      extra);
    load_json("m.json");
    return rc;
}
static const unsigned bracket_us[2] = {5, 20000}, single_us[1] = {20000};

/* ---- where the flags are read ---- */
/* The JSON's "global_flags": [...] list, as written. */
static const char *json_flags(void)
{
    static char list[512];
    list[0] = '\0';
    const char *a = strstr(json, "\"global_flags\": [");
    if (!a) return list;
    a += strlen("\"global_flags\": [");
    const char *b = strchr(a, ']');
    if (!b) return list;
    size_t n = (size_t)(b - a) < sizeof list - 1 ? (size_t)(b - a) : sizeof list - 1;
    memcpy(list, a, n);
    list[n] = '\0';
    return list;
}

/* The terminal table's "global flags: a,b" list. */
static const char *table_flags(void)
{
    static char list[512];
    list[0] = '\0';
    const char *a = strstr(out_txt, "\nglobal flags: ");
    if (!a) return list;
    a += strlen("\nglobal flags: ");
    size_t n = strcspn(a, "\n");
    if (n > sizeof list - 1) n = sizeof list - 1;
    memcpy(list, a, n);
    list[n] = '\0';
    return list;
}

static int in_json(const char *flag)
{
    char q[64];
    snprintf(q, sizeof q, "\"%s\"", flag);
    return strstr(json_flags(), q) != NULL;
}

static int in_table(const char *flag)
{
    char list[520];
    snprintf(list, sizeof list, ",%s,", table_flags());
    char q[64];
    snprintf(q, sizeof q, ",%s,", flag);
    return strstr(list, q) != NULL;
}

/* A number after "key": in the JSON text following `after` (NAN if absent). */
static double json_num(const char *after, const char *key)
{
    const char *a = strstr(json, after);
    if (!a) return NAN;
    char k[64];
    snprintf(k, sizeof k, "\"%s\": ", key);
    const char *v = strstr(a, k);
    return v ? strtod(v + strlen(k), NULL) : NAN;
}

/* A result was written and lists the flag in both places. */
static void expect_flag(const char *flag)
{
    if (!have_json) fail_msg("no result.json; stderr: %s", err_txt);
    if (!in_json(flag))
        fail_msg("%s not in the JSON's global_flags [%s] (table: %s); stderr: %s", flag, json_flags(),
                 table_flags(), err_txt);
    if (!in_table(flag))
        fail_msg("%s in the JSON but not on the table's line 'global flags: %s'", flag, table_flags());
}

static void expect_no_flag(const char *flag)
{
    if (!have_json) fail_msg("no result.json; stderr: %s", err_txt);
    if (in_json(flag) || in_table(flag))
        fail_msg("%s raised without its trigger: JSON [%s], table %s", flag, json_flags(), table_flags());
}

/* A flag that stops the measurement: the exit status, a message with what went wrong (any of
 * the words given, NULL-terminated), and no result file. */
static void expect_stop(int rc, int want_rc, const char *flag, ...)
{
    if (rc != want_rc)
        fail_msg("exit %d, expected %d for %s; stderr: %s; stdout: %.400s", rc, want_rc, flag, err_txt,
                 out_txt);
    if (have_json) fail_msg("a result was written although the measurement stopped (%s)", flag);
    if (!strstr(err_txt, "phasecam: ")) fail_msg("no 'phasecam: ' message on stderr: %s", err_txt);
    va_list ap;
    va_start(ap, flag);
    int found = 0;
    for (const char *w; (w = va_arg(ap, const char *));)
        found |= strstr(err_txt, w) != NULL;
    va_end(ap);
    if (!found) fail_msg("the message does not say what stopped the measurement (%s): %s", flag, err_txt);
    if (!strstr(err_txt, flag)) fail_msg("the message does not name the flag %s: %s", flag, err_txt);
}

static int setup(void **state)
{
    (void)state;
    return tu_mkdtemp(dir, sizeof dir, "/tmp/phasecam-flags-XXXXXX");
}

static int teardown(void **state)
{
    (void)state;
    return tu_rm_rf(dir);
}

/* ---- no_beam: no direct spot in the frame ----
 * beam_power_e_per_us = 0 renders a dark frame (dark_only.scene): light on looks like light off,
 * nothing stands 8 spreads above the eroded image's mean (pc_center.c), so no centre. */
static void test_no_beam_measure(void **state)
{
    (void)state;
    scene s = MILK;
    s.power_e_per_us = 0;
    write_scene("dark", &s);
    expect_stop(measure("dark", single_us, 1, NULL, ""), 2, "no_beam", "no beam", NULL);
}

static void test_no_beam_run(void **state)
{
    (void)state;
    scene s = MILK;
    s.power_e_per_us = 0;
    write_scene("dark", &s);
    write_board("b", BRACKET, "");
    expect_stop(run("b", "dark", NULL, ""), 1, "no_beam", "no beam", NULL);
    /* the same beam on the sensor is found */
    write_scene("milk", &MILK);
    assert_int_equal(run("b", "milk", NULL, ""), 0);
    expect_no_flag("no_beam");
}

/* ---- center_outside: the centre is outside the frame ----
 * A --center outside the frame is refused by measure before anything is measured (0 <= X <= W,
 * 0 <= Y <= H, cli.c and commands.c), and run has no --center. A found centre can be outside:
 * with the beam 2 px beyond the left edge (beam_x_px = -2) the saturated spot and halo spill
 * into the frame at 20000 us; the bright region's centroid is inside (x about 5), then the halo's
 * symmetry refinement moves it to x = -0.8 (-0.74 to -0.81 over seeds 1-3), out of the frame,
 * which raises center_outside (pipeline/pc_measurement.c). No annulus about such a centre lies inside the
 * frame, so no bin is valid and the measurement stops: the user must be told the centre is
 * outside the frame, not only that no bin is valid. */
static void test_center_outside_measure(void **state)
{
    (void)state;
    scene s = MILK;
    s.beam_x_px = -2;
    write_scene("edge", &s);
    expect_stop(measure("edge", single_us, 1, NULL, ""), 2, "center_outside", "center_outside",
                "outside the frame", NULL);
}

static void test_center_outside_run(void **state)
{
    (void)state;
    scene s = MILK;
    s.beam_x_px = -2;
    write_scene("edge", &s);
    write_board("b", SINGLE, "");
    expect_stop(run("b", "edge", NULL, ""), 1, "center_outside", "center_outside", "outside the frame",
                NULL);
}

/* A given --center outside the frame never reaches the measurement: usage error naming it. */
static void test_center_outside_given_is_refused(void **state)
{
    (void)state;
    write_scene("milk", &MILK);
    simulate("milk", 20000, 1);
    int rc = phasecam("measure --frame %s/milk_20000/frame.pgm --dark %s/milk_20000/dark.pgm "
                      "--depth-mm 50 --pixel-mm 0.05 --center 401,150 --json %s/m.json",
                      dir, dir, dir);
    load_json("m.json");
    expect_stop(rc, 2, "--center", "--center 401,150 is outside the 400x300 frame", NULL);
}

/* ---- all_saturated: most of the frame saturated ----
 * One 20000 us exposure of a beam 23 times the bench's (4e5 e-/us): the halo saturates out to
 * about 122 px, 67 % of the 70000 pixels binned inside the 149 px full circle (46750 saturated
 * against 23340 used, seeds 1-3): more than the half that pc_measurement.c calls "most". The beam is
 * still found (at 5.25e5 e-/us the bright region grows past half the frame and it is not), and
 * about 40 bins beyond 122 px stay valid, so a result is written. */
static void test_all_saturated_measure(void **state)
{
    (void)state;
    scene s = MILK;
    s.power_e_per_us = 4e5;
    write_scene("bright", &s);
    assert_int_equal(measure("bright", single_us, 1, NULL, ""), 0);
    double used = json_num("\"pixels\"", "used"), sat = json_num("\"pixels\"", "saturated");
    print_message("  pixels: %.0f used, %.0f saturated\n", used, sat);
    expect_flag("all_saturated");
}

static void test_all_saturated_run(void **state)
{
    (void)state;
    scene s = MILK;
    s.power_e_per_us = 4e5;
    write_scene("bright", &s);
    write_scene("milk", &MILK);
    write_board("b", SINGLE, "");
    /* the bench's own beam saturates 1.6 % of the binned pixels (the spot and the halo to 19 px) */
    assert_int_equal(run("b", "milk", NULL, ""), 0);
    expect_no_flag("all_saturated");
    assert_int_equal(run("b", "bright", NULL, ""), 0);
    expect_flag("all_saturated");
}

/* ---- no_halo: no bin with usable signal ----
 * Clear water (medium none, bench_clear_water.scene) measured as the sample, without a
 * reference: the spot is there, the halo is not (nothing scatters), so every bin outside the
 * spot is noise about zero: not_positive or low_snr, none valid. */
static void test_no_halo_measure(void **state)
{
    (void)state;
    write_scene("water", &WATER);
    expect_stop(measure("water", single_us, 1, NULL, ""), 2, "no_halo", "no valid bin", NULL);
}

static void test_no_halo_run(void **state)
{
    (void)state;
    write_scene("water", &WATER);
    write_board("b", BRACKET, "");
    expect_stop(run("b", "water", NULL, ""), 1, "no_halo", "no valid bin", NULL);
}

/* ---- fit_failed: the HG fit had too few bins or did not converge ----
 * The HG fit needs 3 valid bins (pc_fit.c). The beam 26.8 px from the frame's left edge leaves a
 * full circle of 26.8 px: 8 bins (the fewest allowed) of 3.35 px. Bins 0-1 are in the spot (its
 * 3.1 px radius plus the 3 px margin), bin 2 is at the edge of the derivative's window, and
 * inside about 19 px the halo saturates at 20000 us, so bins 3-5 have only the 5 us frame, 4000
 * times fainter: low_snr. That leaves bins 6-7: 1 or 2 valid over seeds 1-8, never 3 (with the
 * beam at 29.3 px some seeds give 3 and the fit works; at 24.3 px none is valid: no_halo). */
static void test_fit_failed_measure(void **state)
{
    (void)state;
    scene s = MILK;
    s.beam_x_px = 26.8;
    write_scene("edge", &s);
    /* no --tabphase: the renderer export is what needs the fit (run's exit status, below) */
    assert_int_equal(measure("edge", bracket_us, 2, NULL, "--bins 8"), 0);
    print_message("  %.0f valid bins\n", json_num("\"hg_fit\"", "n_bins"));
    expect_flag("fit_failed");
    assert_true(strstr(json, "\"hg_fit\": {") && json_num("\"hg_fit\"", "ok") == 0);
    /* the same bins about a beam in the middle of the frame: 6 of 8 valid, the fit works */
    write_scene("milk", &MILK);
    assert_int_equal(measure("milk", bracket_us, 2, NULL, "--bins 8"), 0);
    expect_no_flag("fit_failed");
}

static void test_fit_failed_run(void **state)
{
    (void)state;
    scene s = MILK;
    s.beam_x_px = 26.8;
    write_scene("edge", &s);
    write_board("b", BRACKET, "bins = 8");
    /* a flagged result is a result: run writes it and exits 0, leaving out the renderer export
     * (it needs the fit beyond the valid bins) with a note that says why */
    int rc = run("b", "edge", NULL, "");
    expect_flag("fit_failed");
    assert_int_equal(rc, 0);
    assert_non_null(strstr(err_txt, "HG fit failed"));
    char tab[300];
    snprintf(tab, sizeof tab, "%s/run/latest/result.tabphase.xml", dir);
    assert_int_not_equal(access(tab, F_OK), 0);
}

/* ---- too_few_radii: fewer pixels of radius than bins requested ----
 * 1024 bins (the most allowed) over the 149.4 px full circle of a 400x300 frame: a bin is 0.15 px
 * wide. 128 bins (1.17 px) are fewer than the radius's pixels. */
static void test_too_few_radii_measure(void **state)
{
    (void)state;
    write_scene("milk", &MILK);
    assert_int_equal(measure("milk", single_us, 1, NULL, "--bins 1024"), 0);
    expect_flag("too_few_radii");
}

static void test_too_few_radii_run(void **state)
{
    (void)state;
    write_scene("milk", &MILK);
    write_board("few", SINGLE, "bins = 128");
    assert_int_equal(run("few", "milk", NULL, ""), 0);
    expect_no_flag("too_few_radii");
    write_board("many", SINGLE, "bins = 1024");
    assert_int_equal(run("many", "milk", NULL, ""), 0);
    expect_flag("too_few_radii");
}

/* ---- too_clear: transmission against the reference above 0.97 (PC_T_MAX) ----
 * A medium 40 times thinner than milk, ss 0.0001/mm and 0.0001/mm of extinction beyond water's:
 * T = exp(-0.0001 * 50) = 0.995 against bench_clear_water. The two 5 us spot totals each carry
 * about 0.35 % shot noise (stated error 0.005): T came out 0.992 to 1.004 over 14 other seed
 * draws (run and measure), 0.996 in the run test here and 0.985 (2 sigma low) with measure's
 * seeds here: 3 to 5 sigma above 0.97 (with ss 0.0002/mm, T = 0.990, a draw gave 0.980). The halo
 * is faint (ss Z = 0.005) but about 240 of 256 bins stay valid, so a result is written. Milk
 * (T = 0.80) is neither too clear nor too turbid. */
static const scene THIN = {"hg 0.9", 0.0001, 0.0003, 200.3, 150.6, 1.7515e4};

static void test_too_clear_measure(void **state)
{
    (void)state;
    write_scene("thin", &THIN);
    write_scene("water", &WATER);
    assert_int_equal(measure("thin", bracket_us, 2, "water", ""), 0);
    print_message("  transmission %.4f\n", json_num("\"extinction\"", "transmission"));
    expect_flag("too_clear");
    expect_no_flag("too_turbid");
}

static void test_too_clear_run(void **state)
{
    (void)state;
    write_scene("thin", &THIN);
    write_scene("water", &WATER);
    write_scene("milk", &MILK);
    write_board("b", BRACKET, "");
    assert_int_equal(run("b", "thin", "water", ""), 0);
    print_message("  transmission %.4f\n", json_num("\"extinction\"", "transmission"));
    expect_flag("too_clear");
    assert_int_equal(run("b", "milk", "water", ""), 0);
    expect_no_flag("too_clear");
    expect_no_flag("too_turbid");
}

/* ---- too_turbid: transmission against the reference below 0.10 (PC_T_MIN) ----
 * Milk's scattering (ss 0.004/mm) in an absorbing liquid, st 0.06/mm: T = exp(-(0.06 - 0.0002) *
 * 50) = 0.050, half the limit; the spot at 5 us (about 70 e- a pixel) and the halo (6 % of
 * milk's) are still measured, so a result is written. */
static const scene INK = {"hg 0.9", 0.004, 0.06, 200.3, 150.6, 1.7515e4};

static void test_too_turbid_measure(void **state)
{
    (void)state;
    write_scene("ink", &INK);
    write_scene("water", &WATER);
    assert_int_equal(measure("ink", bracket_us, 2, "water", ""), 0);
    print_message("  transmission %.4f\n", json_num("\"extinction\"", "transmission"));
    expect_flag("too_turbid");
    expect_no_flag("too_clear");
}

static void test_too_turbid_run(void **state)
{
    (void)state;
    write_scene("ink", &INK);
    write_scene("water", &WATER);
    write_board("b", BRACKET, "");
    assert_int_equal(run("b", "ink", "water", ""), 0);
    print_message("  transmission %.4f\n", json_num("\"extinction\"", "transmission"));
    expect_flag("too_turbid");
}

/* A spot that saturates is no transmission at all (README: too_turbid is "below 0.10"): milk
 * (T = 0.80) measured at 20000 us alone against a stored reference must say spot_saturated,
 * not too_turbid. */
static void test_too_turbid_not_raised_by_saturated_spot(void **state)
{
    (void)state;
    write_scene("water", &WATER);
    write_scene("milk", &MILK);
    write_board("bracket", BRACKET, "");
    write_board("single", SINGLE, "");
    assert_int_equal(phasecam("reference --board %s/bracket.conf --scene %s/water.scene --out %s/ref.txt",
                              dir, dir, dir), 0);
    char extra[128];
    snprintf(extra, sizeof extra, "--reference %s/ref.txt", dir);
    assert_int_equal(run("single", "milk", NULL, extra), 0);
    expect_flag("spot_saturated");
    expect_no_flag("too_turbid");
}

/* ---- ms_thick: ss Z above 0.35 (PC_TAU_THICK) ----
 * bench_ms_milk_hg09_thick's medium, ss 0.01/mm, st 0.0107/mm: ss Z = 0.5, measured from the
 * absolute scale (the 5 us spot): tau_s 0.51. The flag is the thickness, so the Monte Carlo of
 * multiple scattering is not needed to raise it and is left out (cheap). Milk (ss Z = 0.2) is
 * below the limit. */
static const scene THICK = {"hg 0.9", 0.01, 0.0107, 200.3, 150.6, 1.7515e4};

static void test_ms_thick_measure(void **state)
{
    (void)state;
    write_scene("thick", &THICK);
    assert_int_equal(measure("thick", bracket_us, 2, NULL, ""), 0);
    print_message("  tau_s %.3f\n", json_num("\"tau_s\"", "tau_s"));
    expect_flag("ms_thick");
    expect_no_flag("ms_corrected");
}

static void test_ms_thick_run(void **state)
{
    (void)state;
    write_scene("thick", &THICK);
    write_scene("milk", &MILK);
    write_board("b", BRACKET, "");
    assert_int_equal(run("b", "thick", NULL, ""), 0);
    print_message("  tau_s %.3f\n", json_num("\"tau_s\"", "tau_s"));
    expect_flag("ms_thick");
    assert_int_equal(run("b", "milk", NULL, ""), 0);
    expect_no_flag("ms_thick");
}

/* ---- ms_corrected: ss Z between 0.02 and 0.35 with the spot measured ----
 * Milk, ss Z = 0.2, with the 5 us exposure for the spot: the second-order term is removed. The
 * thin medium (ss Z = 0.005) is below 0.02 and left alone; milk at 20000 us alone has no
 * absolute scale (spot saturated), so no correction either. */
static void test_ms_corrected_measure(void **state)
{
    (void)state;
    write_scene("milk", &MILK);
    assert_int_equal(measure("milk", bracket_us, 2, NULL, ""), 0);
    print_message("  tau_s %.3f\n", json_num("\"tau_s\"", "tau_s"));
    expect_flag("ms_corrected");
    assert_int_equal(measure("milk", single_us, 1, NULL, ""), 0);
    expect_no_flag("ms_corrected");
}

static void test_ms_corrected_run(void **state)
{
    (void)state;
    write_scene("milk", &MILK);
    write_scene("thin", &THIN);
    write_board("b", BRACKET, "");
    assert_int_equal(run("b", "milk", NULL, ""), 0);
    expect_flag("ms_corrected");
    assert_int_equal(run("b", "thin", NULL, ""), 0);
    print_message("  thin medium: tau_s %.4f\n", json_num("\"tau_s\"", "tau_s"));
    expect_no_flag("ms_corrected");
}

/* ---- spot_saturated: no exposure left the direct spot unsaturated ----
 * Milk at 20000 us alone: the spot holds 5.6e6 e- a pixel, far above the 12-bit 4095 DN. With
 * the 5 us exposure in the bracket (about 1400 e- a pixel) it is measured. */
static void test_spot_saturated_measure(void **state)
{
    (void)state;
    write_scene("milk", &MILK);
    assert_int_equal(measure("milk", single_us, 1, NULL, ""), 0);
    expect_flag("spot_saturated");
    assert_int_equal(measure("milk", bracket_us, 2, NULL, ""), 0);
    expect_no_flag("spot_saturated");
}

static void test_spot_saturated_run(void **state)
{
    (void)state;
    write_scene("milk", &MILK);
    write_board("single", SINGLE, "");
    write_board("bracket", BRACKET, "");
    assert_int_equal(run("single", "milk", NULL, ""), 0);
    expect_flag("spot_saturated");
    assert_int_equal(run("bracket", "milk", NULL, ""), 0);
    expect_no_flag("spot_saturated");
}

/* ---- the guard rails (issue 10): what a fit or an input cannot support ---- */
/* fit_at_bound: a table medium rising from 1 at 0 deg to 3 at 9 deg (log-linear, then down to
 * 0.01 by 20 deg): in the forward cone of 8.5 degrees it rises threefold, and no HG does more
 * than about 1 % there (g = -0.95, the lower search bound), so the fit runs to -0.95: a limit,
 * said so on the terminal. (HG -0.5, used before, is flat within 1 % in the cone: the fit fell on
 * either side by the noise's slope, at the bound in 7 of 16 seeds, g about 0.8 in the others;
 * this table: at the bound in 16 of 16.) */
static void test_fit_at_bound_measure(void **state)
{
    (void)state;
    const char *rise = "theta_deg,p\n0,1\n9,3\n20,0.01\n180,0.01\n";
    assert_non_null(tu_write_file(dir, "rise.csv", rise, strlen(rise)));
    scene back = MILK;
    back.medium = "table rise.csv";
    write_scene("back", &back);
    assert_int_equal(measure("back", bracket_us, 2, NULL, ""), 0);
    print_message("  rising table: g %.4f\n", json_num("\"hg_fit\"", "g"));
    expect_flag("fit_at_bound");
    assert_true(json_num("\"hg_fit\"", "at_bound") == 1);
    assert_non_null(strstr(out_txt, "at the search bound: a limit, not a measurement"));
    write_scene("milk", &MILK);
    assert_int_equal(measure("milk", bracket_us, 2, NULL, ""), 0);
    expect_no_flag("fit_at_bound");
    assert_true(json_num("\"hg_fit\"", "at_bound") == 0);
}

/* fit_poor: a table medium with lobes every 4 degrees (3, 1, 3, 1, ... from 0 to 10 deg,
 * log-linear): neither HG nor a determined two-term HG follows the bins, far beyond
 * 1 + 5 sqrt(2 / n_eff): fit_poor in 10 of 10 seeds. A colour sensor read as mono (the
 * simulator's bayer effect, RGGB, channel powers 0.5 : 1 : 0.6 as a white LED gives) was the
 * trigger before, but its outlier rejection leaves chi2_red 1.7 to 6.7 over 12 seeds (fit_poor
 * in 5): it is kept for what it shows every time, looks_like_mosaic, and --cfa RGGB measuring
 * each channel on its own without either flag. The same medium in mono: neither flag. */
static void test_fit_poor_measure(void **state)
{
    (void)state;
    char text[2048];
    snprintf(text, sizeof text,
             "# test_flags.c: the 800x600 milk bench behind an RGGB mosaic\n"
             "medium = hg 0.9\nss_per_mm = 0.004\nst_per_mm = 0.0047\ndepth_mm = 50\npixel_mm = 0.05\n"
             "sensor_width_px = 800\nsensor_height_px = 600\nbeam_x_px = 400.3\nbeam_y_px = 300.6\n"
             "beam_radius_mm = 0.2\nbeam_power_e_per_us = 1.7515e4\nexposure_us = 20000\n"
             "analogue_gain = 1\ngain_dn_per_e = 1\nblack_level_dn = 256\nread_noise_e = 2.5\n"
             "bit_depth = 12\nseed = 1\nbayer_order = RGGB\n"
             "medium_r = hg 0.9\nss_r_per_mm = 0.004\nst_r_per_mm = 0.0047\nbeam_power_r_e_per_us = 0.876e4\n"
             "medium_g = hg 0.9\nss_g_per_mm = 0.004\nst_g_per_mm = 0.0047\nbeam_power_g_e_per_us = 1.7515e4\n"
             "medium_b = hg 0.9\nss_b_per_mm = 0.004\nst_b_per_mm = 0.0047\nbeam_power_b_e_per_us = 1.05e4\n"
             "effects = single_scattering direct_spot shot_noise read_noise black_level quantisation "
             "clipping bayer\n");
    assert_non_null(tu_write_file(dir, "bayer.scene", text, strlen(text)));
    const char *lobes = "theta_deg,p\n0,3\n2,1\n4,3\n6,1\n8,3\n10,1\n20,0.01\n180,0.01\n";
    assert_non_null(tu_write_file(dir, "lobes.csv", lobes, strlen(lobes)));
    scene wavy = MILK;
    wavy.medium = "table lobes.csv";
    write_scene("wavy", &wavy);
    assert_int_equal(measure("wavy", bracket_us, 2, NULL, ""), 0);
    print_message("  lobes: chi2_red %.3g (two-term %.3g, determined %.0f) over about %.0f "
                  "independent bins\n", json_num("\"hg_fit\"", "chi2_red"), json_num("\"tthg_fit\"", "chi2_red"),
                  json_num("\"tthg_fit\"", "determined"), json_num("\"independent_bins\"", "independent_bins"));
    expect_flag("fit_poor");
    assert_int_equal(measure("bayer", bracket_us, 2, NULL, ""), 0);
    print_message("  RGGB read as mono: chi2_red %.3g\n", json_num("\"hg_fit\"", "chi2_red"));
    /* issue 11: the mistake is named (looks_like_mosaic, a line naming --cfa), and --cfa RGGB
     * measures each channel on its own: no flag, a fit within the noise */
    expect_flag("looks_like_mosaic");
    assert_non_null(strstr(out_txt, "give the order with --cfa RGGB|BGGR|GRBG|GBRG"));
    assert_int_equal(measure("bayer", bracket_us, 2, NULL, "--cfa RGGB"), 0);
    expect_no_flag("looks_like_mosaic");
    expect_no_flag("fit_poor");
    write_scene("milk", &MILK);
    assert_int_equal(measure("milk", bracket_us, 2, NULL, ""), 0);
    print_message("  mono: chi2_red %.3g\n", json_num("\"hg_fit\"", "chi2_red"));
    expect_no_flag("fit_poor");
    expect_no_flag("looks_like_mosaic");
}

/* A copy of a 16-bit PGM with offset added to every sample (clipped to maxval). */
static void pgm_offset(const char *in, const char *out, int offset)
{
    static unsigned char buf[1 << 20];
    FILE *f = fopen(in, "rb");
    assert_non_null(f);
    size_t n = fread(buf, 1, sizeof buf, f);
    fclose(f);
    unsigned w, h, maxval;
    int head = 0;
    char magic[3];
    /* simulate writes "P5\n# comment\nW H\nMAXVAL\n" */
    const char *nl = memchr(buf, '\n', n), *nl2 = nl ? memchr(nl + 1, '\n', n - (size_t)(nl + 1 - (char *)buf)) : NULL;
    assert_non_null(nl2);
    assert_int_equal(sscanf((const char *)buf, "%2s", magic), 1);
    assert_int_equal(sscanf(nl2 + 1, "%u %u %u%n", &w, &h, &maxval, &head), 3);
    size_t data = (size_t)(nl2 + 1 - (char *)buf) + (size_t)head + 1;
    assert_true(maxval > 255 && data + 2ull * w * h == n);
    for (size_t i = data; i + 1 < n; i += 2) {
        int v = buf[i] << 8 | buf[i + 1];
        v += offset;
        if (v > (int)maxval) v = (int)maxval;
        buf[i] = (unsigned char)(v >> 8);
        buf[i + 1] = (unsigned char)(v & 0xff);
    }
    f = fopen(out, "wb");
    assert_non_null(f);
    assert_int_equal(fwrite(buf, 1, n, f), n);
    fclose(f);
}

/* dark_above_frame: a dark 300 DN above the frame's own black level (light leaking in while it
 * was taken): the outer halo, about 150 DN at 8 degrees, goes below zero by many sigma. 100 DN
 * more is not above the frame there (the fit suffers: fit_poor) and is not flagged so. */
static void test_dark_above_frame_measure(void **state)
{
    (void)state;
    write_scene("milk", &MILK);
    simulate("milk", 20000, 1);
    char f[160], d[160], bright[160];
    snprintf(f, sizeof f, "%s/milk_20000/frame.pgm", dir);
    snprintf(d, sizeof d, "%s/milk_20000/dark.pgm", dir);
    snprintf(bright, sizeof bright, "%s/bright_dark.pgm", dir);
    pgm_offset(d, bright, 300);
    assert_int_equal(phasecam("measure --frame %s --dark %s %s --json %s/m.json", f, bright, geometry, dir), 0);
    load_json("m.json");
    expect_flag("dark_above_frame");
    assert_int_equal(phasecam("measure --frame %s --dark %s %s --json %s/m.json", f, d, geometry, dir), 0);
    load_json("m.json");
    expect_no_flag("dark_above_frame");
}

/* slant_uncorrected: without a reference or --st-per-mm, st is unknown and the slant attenuation
 * stays in p (README: g about +0.0004 high on bench_milk_hg09); given st, or measured against
 * clear water, it is removed. */
static void test_slant_uncorrected_measure(void **state)
{
    (void)state;
    write_scene("milk", &MILK);
    write_scene("water", &WATER);
    assert_int_equal(measure("milk", bracket_us, 2, NULL, ""), 0);
    expect_flag("slant_uncorrected");
    assert_int_equal(measure("milk", bracket_us, 2, NULL, "--st-per-mm 0.0047"), 0);
    expect_no_flag("slant_uncorrected");
    assert_int_equal(measure("milk", bracket_us, 2, "water", ""), 0);
    expect_no_flag("slant_uncorrected");
}

/* The docs keep up with the code: every flag pipeline/pc_result.h defines has a name in the
 * report (its enum's name in lower case), README.md names it in backquotes, and the register
 * map's description lists it with its bit value (REGISTERS.md and registers.csv are generated
 * from proto/regmap.c; tests/test_proto.c checks they are current, this reads both). */
static void test_docs_list_every_flag(void **state)
{
    (void)state;
    static char readme[1 << 18], regs[1 << 17], csv[1 << 17], header[1 << 16];
    assert_true(tu_slurp(tu_path("README.md"), readme, sizeof readme) > 0);
    assert_true(tu_slurp(tu_path("proto/REGISTERS.md"), regs, sizeof regs) > 0);
    assert_true(tu_slurp(tu_path("proto/registers.csv"), csv, sizeof csv) > 0);
    assert_true(tu_slurp(tu_path("pipeline/pc_result.h"), header, sizeof header) > 0);
    /* the flags the header defines: "PC_FLAG_NAME = 1u << N" and "PC_GFLAG_NAME = 1u << N" */
    int n_global = 0, n_bin = 0;
    for (const char *c = header; (c = strstr(c, "PC_")); c++) {
        int global = !strncmp(c, "PC_GFLAG_", 9);
        if (!global && strncmp(c, "PC_FLAG_", 8))
            continue;
        const char *name = c + (global ? 9 : 8);
        char upper[64] = "", lower[64];
        unsigned bit;
        if (sscanf(name, "%63[A-Z_0-9] = 1u << %u", upper, &bit) != 2 || bit > 31)
            continue;
        for (size_t i = 0; i <= strlen(upper); i++)
            lower[i] = (char)(upper[i] >= 'A' && upper[i] <= 'Z' ? upper[i] + 32 : upper[i]);
        const char *have = global ? fw_global_flag_name(1u << bit) : fw_bin_flag_name(1u << bit);
        if (!have || strcmp(have, lower))
            fail_msg("pc_result.h's %s flag %s (bit %u) is named '%s' in the report, expected '%s'",
                     global ? "global" : "bin", upper, bit, have ? have : "(none)", lower);
        char q[96];
        snprintf(q, sizeof q, "`%s`", lower);
        if (!strstr(readme, q))
            fail_msg("README.md does not name the %s flag %s", global ? "global" : "bin", q);
        snprintf(q, sizeof q, " %u %s,", 1u << bit, lower);
        char q2[96];
        snprintf(q2, sizeof q2, " %u %s;", 1u << bit, lower);
        char q3[96];
        snprintf(q3, sizeof q3, " %u %s\"", 1u << bit, lower);
        char q4[96];
        snprintf(q4, sizeof q4, " %u %s |", 1u << bit, lower);
        if (!strstr(regs, q) && !strstr(regs, q2) && !strstr(regs, q4))
            fail_msg("proto/REGISTERS.md does not list '%u %s'", 1u << bit, lower);
        if (!strstr(csv, q) && !strstr(csv, q2) && !strstr(csv, q3))
            fail_msg("proto/registers.csv does not list '%u %s'", 1u << bit, lower);
        n_global += global;
        n_bin += !global;
    }
    assert_int_equal(n_global, 17);
    assert_int_equal(n_bin, 9);
    /* and the report names no flag the header lacks */
    for (uint32_t i = 0; i < 32; i++) {
        const char *g = fw_global_flag_name(1u << i), *b = fw_bin_flag_name(1u << i);
        char q[96];
        if (g) {
            snprintf(q, sizeof q, "PC_GFLAG_");
            for (const char *k = g; *k && strlen(q) + 2 < sizeof q; k++)
                q[strlen(q) + 1] = '\0', q[strlen(q)] = (char)(*k >= 'a' && *k <= 'z' ? *k - 32 : *k);
            if (!strstr(header, q)) fail_msg("the report names global flag %s, pc_result.h has no %s", g, q);
        }
        if (b) {
            snprintf(q, sizeof q, "PC_FLAG_");
            for (const char *k = b; *k && strlen(q) + 2 < sizeof q; k++)
                q[strlen(q) + 1] = '\0', q[strlen(q)] = (char)(*k >= 'a' && *k <= 'z' ? *k - 32 : *k);
            if (!strstr(header, q)) fail_msg("the report names bin flag %s, pc_result.h has no %s", b, q);
        }
    }
}

#define T(f) cmocka_unit_test_setup_teardown(f, setup, teardown)
int main(void)
{
    const struct CMUnitTest tests[] = {
        T(test_no_beam_measure),          T(test_no_beam_run),
        T(test_center_outside_measure),   T(test_center_outside_run),
        T(test_center_outside_given_is_refused),
        T(test_all_saturated_measure),    T(test_all_saturated_run),
        T(test_no_halo_measure),          T(test_no_halo_run),
        T(test_fit_failed_measure),       T(test_fit_failed_run),
        T(test_too_few_radii_measure),    T(test_too_few_radii_run),
        T(test_too_clear_measure),        T(test_too_clear_run),
        T(test_too_turbid_measure),       T(test_too_turbid_run),
        T(test_too_turbid_not_raised_by_saturated_spot),
        T(test_ms_thick_measure),         T(test_ms_thick_run),
        T(test_ms_corrected_measure),     T(test_ms_corrected_run),
        T(test_spot_saturated_measure),   T(test_spot_saturated_run),
        T(test_fit_at_bound_measure),     T(test_fit_poor_measure),
        T(test_dark_above_frame_measure), T(test_slant_uncorrected_measure),
        T(test_docs_list_every_flag),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
