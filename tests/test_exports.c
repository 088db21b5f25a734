/* Issue 4's results on disk and their flags: extinction against the reference (range flags and
 * error propagation), Mitsuba 3 tabphase (node count, measured range, model fill, the comment
 * that marks it) and the beta CSV. Expected values are computed here from the formulas of
 * docs/PHYSICS.md, not with the pipeline's own helpers. */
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
#include "pc.h"
#include "report.h"
#include "testutil.h"

static pc_result res;

static double hg(double g, double mu) /* normalised to 4 pi over the sphere */
{
    return (1 - g * g) / pow(1 + g * g - 2 * g * mu, 1.5);
}

static void test_extinction(void **state)
{
    (void)state;
    /* T = 0.8 over 50 mm: st = -ln 0.8 / 50; relative errors 0.3 % and 0.4 % add in quadrature */
    memset(&res, 0, sizeof res);
    pc_extinction(800.0, 2.4, 1000.0, 4.0, 50.0, &res);
    assert_true(res.st_measured);
    assert_true(fabs(res.transmission - 0.8) < 1e-12);
    assert_true(fabs(res.st_per_mm - (-log(0.8) / 50.0)) < 1e-12);
    assert_true(fabs(res.st_err_per_mm - 0.005 / 50.0) < 1e-12);
    assert_true(fabs(res.transmission_err - 0.8 * 0.005) < 1e-12);
    assert_int_equal(res.global_flags, 0);

    /* outside 0.10 .. 0.97 the number is flagged and not used */
    const struct { double d, dref; uint32_t flag; } bad[] = {
        {990, 1000, PC_GFLAG_TOO_CLEAR},  {1200, 1000, PC_GFLAG_TOO_CLEAR},
        {50, 1000, PC_GFLAG_TOO_TURBID},  {0, 1000, PC_GFLAG_TOO_TURBID},
        {-5, 1000, PC_GFLAG_TOO_TURBID},  {NAN, 1000, PC_GFLAG_TOO_TURBID},
        {500, 0, PC_GFLAG_TOO_TURBID},    {500, INFINITY, PC_GFLAG_TOO_TURBID},
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        memset(&res, 0, sizeof res);
        pc_extinction(bad[i].d, 1, bad[i].dref, 1, 50.0, &res);
        assert_false(res.st_measured);
        assert_true(res.global_flags & bad[i].flag);
        assert_true(isfinite(res.st_per_mm) && isfinite(res.st_err_per_mm) && isfinite(res.transmission));
    }
}

/* A measured HG 0.9 from 2 to 30 deg (1 % above the model there, so the two are told apart),
 * bins from 0.5 to 40 deg, the HG fit g = 0.9. */
static void synthetic_result(void)
{
    memset(&res, 0, sizeof res);
    res.bins = 80;
    for (uint32_t k = 0; k < res.bins; k++) {
        double t = 0.5 + 0.5 * k;
        res.theta_deg[k] = t;
        res.p[k] = 1.01 * hg(0.9, cos(t * M_PI / 180));
        res.p_err[k] = 0.01 * res.p[k];
        res.valid[k] = t >= 2.0 && t <= 30.0;
        res.n_valid += res.valid[k];
    }
    res.fit.ok = 1;
    res.fit.g = 0.9;
    res.fit.scale = 1;
}

static void test_tabphase(void **state)
{
    (void)state;
    synthetic_result();
    char dir[] = "/tmp/phasecam-exports-XXXXXX", path[128], err[256];
    assert_non_null(mkdtemp(dir));
    snprintf(path, sizeof path, "%s/p.tabphase.xml", dir);
    assert_int_equal(fw_report_tabphase(path, &res, err, sizeof err), 0);
    static char xml[1 << 20];
    assert_true(tu_slurp(path, xml, sizeof xml) > 0);

    /* node count: 8 nodes across the forward peak's half-width 0.587 (1-g)^2 / (2g) in cos */
    double half = 0.587 * 0.1 * 0.1 / 1.8;
    uint32_t want = (uint32_t)(2.0 / (half / 8.0) + 1.0);
    assert_int_equal(fw_tabphase_nodes(&res), want);
    assert_non_null(strstr(xml, "<phase type=\"tabphase\">"));
    assert_non_null(strstr(xml, "EXTRAPOLATED outside that range from the fitted HG"));
    assert_non_null(strstr(xml, "Measured: 2.000 to 30.000 deg"));

    const char *v = strstr(xml, "name=\"values\" value=\"");
    assert_non_null(v);
    v += strlen("name=\"values\" value=\"");
    uint32_t n = 0, inside = 0, outside = 0;
    const double dmu = 2.0 / (want - 1);
    while (*v && *v != '"') {
        char *end;
        double x = strtod(v, &end);
        assert_true(end > v);
        double mu = -1.0 + dmu * n, t = acos(mu > 1 ? 1 : mu) * 180 / M_PI;
        double model = hg(0.9, mu);
        if (t > 2.0 + 1e-9 && t < 30.0 - 1e-9) {
            /* measured, interpolated linearly in log p over 0.5 deg: within 0.5 % of 1.01 HG */
            assert_true(fabs(x / (1.01 * model) - 1) < 5e-3);
            inside++;
        } else if (t < 2.0 - 1e-9 || t > 30.0 + 1e-9) {
            assert_true(fabs(x / model - 1) < 1e-5); /* printed with 6 significant digits */
            outside++;
        }
        n++;
        v = end;
        while (*v == ',' || *v == ' ') v++;
    }
    assert_int_equal(n, want);
    assert_true(inside > 100 && outside > inside);

    /* without a fit nothing fills the unmeasured angles: refused, and no file is left */
    res.fit.ok = 0;
    snprintf(path, sizeof path, "%s/none.xml", dir);
    assert_int_not_equal(fw_report_tabphase(path, &res, err, sizeof err), 0);
    assert_non_null(strstr(err, "fit failed"));
    assert_int_not_equal(access(path, F_OK), 0);
    unlink(path);
    snprintf(path, sizeof path, "%s/p.tabphase.xml", dir);
    unlink(path);
    rmdir(dir);
}

static void test_beta_csv(void **state)
{
    (void)state;
    synthetic_result();
    char dir[] = "/tmp/phasecam-exports-XXXXXX", path[128], err[256];
    assert_non_null(mkdtemp(dir));
    snprintf(path, sizeof path, "%s/beta.csv", dir);
    /* no absolute scale: refused, nothing written */
    assert_int_not_equal(fw_report_beta_csv(path, &res, err, sizeof err), 0);
    assert_non_null(strstr(err, "no absolute scattering"));
    assert_int_not_equal(access(path, F_OK), 0);
    res.absolute_ok = 1;
    for (uint32_t k = 0; k < res.bins; k++) {
        res.beta_per_mm_sr[k] = 0.004 * res.p[k] / (4 * M_PI);
        res.beta_err_per_mm_sr[k] = 0.01 * res.beta_per_mm_sr[k];
    }
    assert_int_equal(fw_report_beta_csv(path, &res, err, sizeof err), 0);
    FILE *fp = fopen(path, "r");
    assert_non_null(fp);
    char line[256];
    assert_non_null(fgets(line, sizeof line, fp));
    assert_string_equal(line, "theta_deg,beta_per_mm_sr,beta_err_per_mm_sr,valid\n");
    uint32_t rows = 0;
    double t, b, be;
    int valid;
    while (fscanf(fp, "%lf,%lf,%lf,%d\n", &t, &b, &be, &valid) == 4) {
        assert_true(fabs(t - res.theta_deg[rows]) < 1e-9);
        /* 9 significant digits in the file: 1e-8 relative */
        assert_true(fabs(b / (0.004 * 1.01 * hg(0.9, cos(t * M_PI / 180)) / (4 * M_PI)) - 1) < 1e-8);
        assert_int_equal(valid, res.valid[rows]);
        rows++;
    }
    fclose(fp);
    assert_int_equal(rows, res.bins);
    unlink(path);
    rmdir(dir);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_extinction),
        cmocka_unit_test(test_tabphase),
        cmocka_unit_test(test_beta_csv),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
