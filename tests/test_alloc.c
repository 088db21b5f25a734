/* The steady state allocates nothing: malloc and friends are wrapped at link time
 * (-Wl,--wrap) and counted while the whole firmware measures again and again through the
 * simulated HAL (bracket, frames averaged, reference, pipeline). Initialisation may allocate
 * (the simulator's tables, inside hal/); the second and later measurements must not. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>
#include <stdlib.h>
#include <string.h>
#include "measurement.h"
#include "pc.h"
#include "sim/sim.h"
#include "testutil.h"

static volatile long allocations;
void *__real_malloc(size_t n);
void *__real_calloc(size_t a, size_t b);
void *__real_realloc(void *p, size_t n);
void *__wrap_malloc(size_t n) { allocations++; return __real_malloc(n); }
void *__wrap_calloc(size_t a, size_t b) { allocations++; return __real_calloc(a, b); }
void *__wrap_realloc(void *p, size_t n) { allocations++; return __real_realloc(p, n); }

static struct sim_scene scene, water;
static pc_result res;

/* The counter itself counts: one malloc through the wrapper is seen. */
static void test_counter_counts(void **state)
{
    (void)state;
    long before = allocations;
    void *volatile p = malloc(32);
    assert_non_null(p);
    free(p);
    assert_int_equal(allocations, before + 1);
}

static void test_no_allocation_in_steady_state(void **state)
{
    (void)state;
    char err[512];
    assert_int_equal(sim_scene_load("tests/scenes/bench_milk_hg09.scene", &scene, err, sizeof err), 0);
    struct sim_bench *b;
    assert_int_equal(sim_bench_create(&scene, &b, err, sizeof err), 0);
    struct fw_devices dev, wdev;
    memset(&dev, 0, sizeof dev);
    sim_camera_init(&dev.camera, b);
    sim_light_init(&dev.light, b);
    sim_clock_init(&dev.clock, b);
    /* the clear-water tank: a second bench, as the operator swaps the tank */
    assert_int_equal(sim_scene_load("tests/scenes/bench_clear_water.scene", &water, err, sizeof err), 0);
    struct sim_bench *wb;
    assert_int_equal(sim_bench_create(&water, &wb, err, sizeof err), 0);
    memset(&wdev, 0, sizeof wdev);
    sim_camera_init(&wdev.camera, wb);
    sim_light_init(&wdev.light, wb);
    sim_clock_init(&wdev.clock, wb);
    struct fw_capture_plan plan;
    memset(&plan, 0, sizeof plan);
    plan.width_px = scene.width_px;
    plan.height_px = scene.height_px;
    plan.bit_depth = scene.bit_depth;
    plan.exposure_us = 20000;
    plan.n_exposures = 3;
    plan.exposures_us[0] = 5;
    plan.exposures_us[1] = 1000;
    plan.exposures_us[2] = 20000;
    plan.frames_per_exposure = 2;
    plan.analogue_gain = 1;
    pc_settings s;
    pc_settings_default(&s);
    s.depth_mm = scene.depth_mm;
    s.pixel_mm = scene.pixel_mm;
    static pc_reference ref;
    assert_int_equal(fw_reference_devices(&wdev, &plan, &s, &ref, err, sizeof err), 0);
    assert_int_equal(fw_measure_devices(&dev, &plan, &s, &ref, &res, err, sizeof err), 0);
    long warm = allocations;
    for (int i = 0; i < 3; i++) {
        assert_int_equal(fw_reference_devices(&wdev, &plan, &s, &ref, err, sizeof err), 0);
        assert_int_equal(fw_measure_devices(&dev, &plan, &s, &ref, &res, err, sizeof err), 0);
        /* and the single-frame pipeline on the last frame in the firmware's buffers */
        pc_frame f = {fw_frame_buffer(), PC_PIXFMT_U16, scene.width_px, scene.height_px, scene.width_px, 4095};
        pc_frame d = f;
        d.data = fw_dark_buffer();
        pc_status st = pc_measure(tu_measurement(), &f, &d, &s, fw_workspace(), &res); /* the 5 us frame: faint */
        assert_true(st == PC_OK || st == PC_ERR_NO_DATA);
    }
    print_message("  allocations: %ld during initialisation and the first measurement, %ld in the next three\n",
                  warm, allocations - warm);
    assert_int_equal(allocations - warm, 0);
    sim_bench_destroy(b);
    sim_bench_destroy(wb);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_counter_counts),
        cmocka_unit_test(test_no_allocation_in_steady_state),
    };
    return cmocka_run_group_tests_name("alloc", tests, NULL, NULL);
}
