/* Issue 4 from files, end to end through build/phasecam: a simulated bracket (5 and 20000 us)
 * of milk with multiple scattering and of clear water, written as PGM files by `phasecam
 * simulate --exposure-us`, then `phasecam measure --frame F:US ... --reference W:US ...`.
 * Checked against the scene: p (truth.csv), st from the direct-spot ratio, absolute ss. */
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
#include "testutil.h"

static char dir[64];
static char text[1 << 20];

static void slurp(const char *path)
{
    if (tu_slurp(path, text, sizeof text) < 0) fail_msg("cannot open %s", path);
}

/* A number after "key": in the text following `after` */
static double json_num(const char *after, const char *key)
{
    const char *a = strstr(text, after);
    if (!a) fail_msg("no %s in the JSON", after);
    char k[64];
    snprintf(k, sizeof k, "\"%s\": ", key);
    const char *v = strstr(a, k);
    if (!v) fail_msg("no %s after %s in the JSON", key, after);
    return strtod(v + strlen(k), NULL);
}

#define MAX_ROWS 1100
static double truth_t[MAX_ROWS], truth_p[MAX_ROWS];
static int truth_n;

static double truth_at(double t)
{
    for (int i = 0; i + 1 < truth_n; i++)
        if (truth_t[i] <= t && t <= truth_t[i + 1]) {
            double f = (t - truth_t[i]) / (truth_t[i + 1] - truth_t[i]);
            return exp((1 - f) * log(truth_p[i]) + f * log(truth_p[i + 1]));
        }
    return NAN;
}

static void test_bracket_and_reference_from_files(void **state)
{
    (void)state;
    const char *bin = tu_phasecam();
    if (access(bin, X_OK) != 0) fail_msg("%s is not built (make first)", bin);
    const unsigned exposures[2] = {5, 20000};
    for (int i = 0; i < 2; i++) {
        assert_int_equal(tu_sh("%s simulate --scene tests/scenes/bench_ms_milk_hg09.scene --out %s/m%u "
                            "--exposure-us %u --seed %d >/dev/null", bin, dir, exposures[i], exposures[i], 1 + i), 0);
        assert_int_equal(tu_sh("%s simulate --scene tests/scenes/bench_clear_water.scene --out %s/w%u "
                            "--exposure-us %u --seed %d >/dev/null", bin, dir, exposures[i], exposures[i], 11 + i), 0);
    }
    /* the clear-water darks equal the milk's (light off, same sensor): one dark per exposure */
    int rc = tu_sh("%s measure --frame %s/m5/frame.pgm:5 --frame %s/m20000/frame.pgm:20000 "
                "--dark %s/m5/dark.pgm:5 --dark %s/m20000/dark.pgm:20000 "
                "--reference %s/w5/frame.pgm:5 --reference %s/w20000/frame.pgm:20000 "
                "--depth-mm 50 --pixel-mm 0.05 --csv %s/p.csv --json %s/p.json --tabphase %s/p.xml "
                "--beta-csv %s/beta.csv >%s/out.txt 2>&1",
                bin, dir, dir, dir, dir, dir, dir, dir, dir, dir, dir, dir);
    if (rc) {
        char p[128];
        snprintf(p, sizeof p, "%s/out.txt", dir);
        slurp(p);
        fail_msg("measure exit %d: %s", rc, text);
    }

    char path[128];
    snprintf(path, sizeof path, "%s/m5/truth.csv", dir);
    slurp(path);
    truth_n = 0;
    for (char *line = strchr(text, '\n'); line && truth_n < MAX_ROWS; line = strchr(line + 1, '\n'))
        if (sscanf(line + 1, "%lf,%lf", &truth_t[truth_n], &truth_p[truth_n]) == 2) truth_n++;
    assert_true(truth_n > 100);

    snprintf(path, sizeof path, "%s/p.csv", dir);
    slurp(path);
    assert_int_equal(strncmp(text, "theta_deg,p,p_err,valid,resolution_deg\n", 39), 0);
    static double lr[1024];
    int n = 0, rows = 0;
    double mean = 0;
    for (char *line = strchr(text, '\n'); line && line[1]; line = strchr(line + 1, '\n')) {
        double t, p, pe;
        int v;
        assert_int_equal(sscanf(line + 1, "%lf,%lf,%lf,%d", &t, &p, &pe, &v), 4);
        rows++;
        if (!v || t < 1.5 || t > 35) continue;
        lr[n] = log(p / truth_at(t));
        mean += lr[n++];
    }
    assert_int_equal(rows, 256);
    assert_true(n > 150);
    mean /= n;
    double rms = 0;
    for (int i = 0; i < n; i++) rms += (lr[i] - mean) * (lr[i] - mean);
    rms = sqrt(rms / n);
    print_message("  p against the scene's truth, 1.5-35 deg: RMS %.3f %% over %d bins\n", 100 * rms, n);
    /* the core issue's 12-bit tolerance; multiple scattering is corrected by default here */
    assert_true(rms < 0.03);

    snprintf(path, sizeof path, "%s/p.json", dir);
    slurp(path);
    double st = json_num("\"extinction\"", "st_per_mm"), st_err = json_num("\"extinction\"", "st_err_per_mm");
    double ss = json_num("\"absolute\"", "ss_per_mm");
    print_message("  st %.5f +- %.5f /mm (scene 0.0045 beyond water), ss %.5f /mm (scene 0.004)\n", st,
                  st_err, ss);
    /* st: the spot ratio of two 5 us frames (shot noise) after the halo inside the aperture is
     * taken out; over seeds 1-8 here: mean 0.00450, spread 0.00008, stated error 0.00015: 3 sigma */
    assert_true(st_err > 0 && st_err < 0.0003);
    assert_true(fabs(st - 0.0045) < 3 * st_err);
    /* ss: the second-order model leaves about 2 % (0.00389-0.00393 over seeds): 5 % */
    assert_true(fabs(ss / 0.004 - 1) < 0.05);
    assert_non_null(strstr(text, "ms_corrected"));

    snprintf(path, sizeof path, "%s/p.xml", dir);
    slurp(path);
    assert_non_null(strstr(text, "<phase type=\"tabphase\">"));
    snprintf(path, sizeof path, "%s/beta.csv", dir);
    slurp(path);
    assert_int_equal(strncmp(text, "theta_deg,beta_per_mm_sr,beta_err_per_mm_sr,valid\n", 50), 0);
}

/* A bracket whose exposures do not pair with the darks is refused before anything is measured. */
static void test_bracket_refusals(void **state)
{
    (void)state;
    const char *bin = tu_phasecam();
    assert_int_equal(tu_sh("%s measure --frame %s/m5/frame.pgm:5 --frame %s/m20000/frame.pgm:20000 "
                        "--dark %s/m5/dark.pgm:5 --depth-mm 50 --pixel-mm 0.05 >%s/out.txt 2>&1",
                        bin, dir, dir, dir, dir), 2);
    char path[128];
    snprintf(path, sizeof path, "%s/out.txt", dir);
    slurp(path);
    assert_non_null(strstr(text, "20000"));
    /* a reference frame of another size than the frames: a valid 16-bit PGM, 64 x 48 */
    char small[128];
    snprintf(small, sizeof small, "%s/small.pgm", dir);
    FILE *fp = fopen(small, "wb");
    assert_non_null(fp);
    fprintf(fp, "P5\n64 48\n4095\n");
    for (int i = 0; i < 64 * 48; i++) fputc(0, fp), fputc(1, fp);
    fclose(fp);
    int rc = tu_sh("%s measure --frame %s/m5/frame.pgm:5 --dark %s/m5/dark.pgm:5 --reference %s:5 "
                "--depth-mm 50 --pixel-mm 0.05 >%s/out.txt 2>&1", bin, dir, dir, small, dir);
    slurp(path);
    if (rc == 0) fail_msg("a mismatched reference was accepted: %s", text);
    assert_non_null(strstr(text, "small.pgm"));
}

static int setup(void **state)
{
    (void)state;
    return tu_mkdtemp(dir, sizeof dir, "/tmp/test_bracket.XXXXXX");
}

static int teardown(void **state)
{
    (void)state;
    return tu_rm_rf(dir);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_bracket_and_reference_from_files),
        cmocka_unit_test(test_bracket_refusals),
    };
    return cmocka_run_group_tests_name("bracket_files", tests, setup, teardown);
}
