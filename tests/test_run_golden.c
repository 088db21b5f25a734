/* make run's result against a recorded golden: the measurement moved from firmware/ into the
 * pipeline (pc_measurement) without changing a number. tests/golden/make_run_result*.csv are the
 * files `make run` wrote at commit e0a16a9, before the move (same scene, board and reference).
 * Tolerance: the files print 9 significant digits; 1e-7 relative (plus 1e-12 absolute for the
 * zeros of invalid bins) leaves room for libm's last-bit differences on another architecture
 * (the qemu cross run) and nothing else: on x86-64 the files are byte for byte the same. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include "testutil.h"

#define ROWS 256
static char dir[256];

static int setup(void **state)
{
    (void)state;
    if (tu_mkdtemp(dir, sizeof dir, "/tmp/phasecam-golden-XXXXXX")) return -1;
    return tu_sh("%s run --board %s --scene %s --reference-scene %s --out %s >%s/log 2>&1",
                 tu_phasecam(), tu_path("board/sim.conf"),
                 tu_path("tests/scenes/bench_ms_milk_hg09.scene"),
                 tu_path("tests/scenes/bench_clear_water.scene"), dir, dir);
}

static int teardown(void **state)
{
    (void)state;
    return tu_rm_rf(dir);
}

static void same_as_golden(const char *golden_rel, const char *name)
{
    static double g[4][ROWS + 1], n[4][ROWS + 1];
    double *gc[4] = {g[0], g[1], g[2], g[3]}, *nc[4] = {n[0], n[1], n[2], n[3]};
    char path[300];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    int rows_golden = tu_read_csv(tu_path(golden_rel), 4, gc, ROWS + 1);
    int rows_now = tu_read_csv(path, 4, nc, ROWS + 1);
    assert_int_equal(rows_golden, ROWS);
    assert_int_equal(rows_now, ROWS);
    int differ = 0, valid = 0;
    for (int k = 0; k < ROWS; k++) {
        for (int c = 0; c < 3; c++) {
            double a = g[c][k], b = n[c][k];
            if (fabs(a - b) > 1e-7 * fabs(a) + 1e-12) {
                if (differ++ < 5)
                    print_error("%s row %d column %d: %.9g now, %.9g in the golden\n", name, k, c, b, a);
            }
        }
        if (g[3][k] != n[3][k] && differ++ < 5)
            print_error("%s row %d: valid %g now, %g in the golden\n", name, k, n[3][k], g[3][k]);
        valid += g[3][k] == 1;
    }
    print_message("  %s: %d rows, %d valid, %d values differ\n", name, ROWS, valid, differ);
    assert_true(valid > 100); /* the golden is a real measurement, not an empty table */
    assert_int_equal(differ, 0);
}

static void test_phase_function_unchanged(void **state)
{
    (void)state;
    same_as_golden("tests/golden/make_run_result.csv", "result.csv");
}

static void test_absolute_scattering_unchanged(void **state)
{
    (void)state;
    same_as_golden("tests/golden/make_run_result_beta.csv", "result_beta.csv");
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_phase_function_unchanged),
        cmocka_unit_test(test_absolute_scattering_unchanged),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
