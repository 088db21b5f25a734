/* The serve state machine (firmware/fw_state.c) against its spec written out here, pair by
 * pair, and the measurement's stage callback that drives capturing -> processing. No threads. */
#include <errno.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include <cmocka.h>
#include "fw_state.h"
#include "measurement.h"
#include "regmap.h"

/* The spec (proto/REGISTERS.md and serve.c's behaviour): every legal transition; any other
 * (state, event) pair is refused. */
static const struct {
    enum fw_state from;
    enum fw_event ev;
    enum fw_state to;
} legal[] = {
    {FW_STATE_IDLE, FW_EV_MEASURE, FW_STATE_CAPTURING},
    {FW_STATE_IDLE, FW_EV_CAPTURE_REFERENCE, FW_STATE_CAPTURING},
    {FW_STATE_IDLE, FW_EV_SETTINGS_REFUSED, FW_STATE_FAULT},
    {FW_STATE_IDLE, FW_EV_RESET, FW_STATE_IDLE},       /* clears an aborted job's error_code */
    {FW_STATE_DONE, FW_EV_MEASURE, FW_STATE_CAPTURING},
    {FW_STATE_DONE, FW_EV_CAPTURE_REFERENCE, FW_STATE_CAPTURING},
    {FW_STATE_DONE, FW_EV_SETTINGS_REFUSED, FW_STATE_FAULT},
    {FW_STATE_DONE, FW_EV_RESET, FW_STATE_IDLE},
    {FW_STATE_FAULT, FW_EV_MEASURE, FW_STATE_CAPTURING},
    {FW_STATE_FAULT, FW_EV_CAPTURE_REFERENCE, FW_STATE_CAPTURING},
    {FW_STATE_FAULT, FW_EV_SETTINGS_REFUSED, FW_STATE_FAULT},
    {FW_STATE_FAULT, FW_EV_RESET, FW_STATE_IDLE},
    {FW_STATE_CAPTURING, FW_EV_ABORT, FW_STATE_CAPTURING}, /* the job stops at its next capture */
    {FW_STATE_CAPTURING, FW_EV_CAPTURES_DONE, FW_STATE_PROCESSING},
    {FW_STATE_CAPTURING, FW_EV_JOB_SUCCEEDED, FW_STATE_DONE},
    {FW_STATE_CAPTURING, FW_EV_JOB_FAILED, FW_STATE_FAULT},
    {FW_STATE_CAPTURING, FW_EV_JOB_ABORTED, FW_STATE_IDLE},
    {FW_STATE_PROCESSING, FW_EV_ABORT, FW_STATE_PROCESSING},
    {FW_STATE_PROCESSING, FW_EV_JOB_SUCCEEDED, FW_STATE_DONE},
    {FW_STATE_PROCESSING, FW_EV_JOB_FAILED, FW_STATE_FAULT},
    {FW_STATE_PROCESSING, FW_EV_JOB_ABORTED, FW_STATE_IDLE},
};
#define N_LEGAL (sizeof legal / sizeof legal[0])

static int spec(enum fw_state from, enum fw_event ev, enum fw_state *to)
{
    int found = 0;
    for (size_t i = 0; i < N_LEGAL; i++)
        if (legal[i].from == from && legal[i].ev == ev) {
            *to = legal[i].to;
            found++;
        }
    if (found > 1)
        fail_msg("the spec lists (%s, %s) %d times, expected once", fw_state_name(from),
                 fw_event_name(ev), found);
    return found;
}

static void test_every_pair_follows_the_spec(void **state)
{
    (void)state;
    unsigned accepted = 0;
    for (int s = 0; s < FW_STATES; s++)
        for (int e = 0; e < FW_EVENTS; e++) {
            enum fw_state want = (enum fw_state)s;
            int is_legal = spec((enum fw_state)s, (enum fw_event)e, &want);
            int refused = -1;
            enum fw_state got = fw_state_next((enum fw_state)s, (enum fw_event)e, &refused);
            if (refused != !is_legal || got != want)
                fail_msg("(%s, %s): got %s, %s; expected %s, %s", fw_state_name((enum fw_state)s),
                         fw_event_name((enum fw_event)e), fw_state_name(got),
                         refused == 1 ? "refused" : refused == 0 ? "accepted" : "refused not set",
                         fw_state_name(want), is_legal ? "accepted" : "refused (state unchanged)");
            accepted += !refused;
        }
    assert_int_equal(accepted, N_LEGAL);
}

/* Commands the server answers busy: everything but abort while a job runs. */
static void test_busy_states_refuse_every_start(void **state)
{
    (void)state;
    const enum fw_state busy[] = {FW_STATE_CAPTURING, FW_STATE_PROCESSING};
    const enum fw_event starts[] = {FW_EV_MEASURE, FW_EV_CAPTURE_REFERENCE, FW_EV_RESET,
                                    FW_EV_SETTINGS_REFUSED};
    for (size_t i = 0; i < 2; i++)
        for (size_t j = 0; j < 4; j++) {
            int refused = 0;
            assert_int_equal(fw_state_next(busy[i], starts[j], &refused), busy[i]);
            assert_int_equal(refused, 1);
        }
}

static void test_out_of_range_is_refused(void **state)
{
    (void)state;
    int refused = 0;
    assert_int_equal(fw_state_next(FW_STATES, FW_EV_RESET, &refused), FW_STATES);
    assert_int_equal(refused, 1);
    refused = 0;
    assert_int_equal(fw_state_next(FW_STATE_DONE, FW_EVENTS, &refused), FW_STATE_DONE);
    assert_int_equal(refused, 1);
    refused = 0;
    assert_int_equal(fw_state_next(FW_STATE_DONE, (enum fw_event)-1, &refused), FW_STATE_DONE);
    assert_int_equal(refused, 1);
    /* refused may be NULL */
    assert_int_equal(fw_state_next(FW_STATE_DONE, FW_EV_RESET, NULL), FW_STATE_IDLE);
    assert_int_equal(fw_state_next(FW_STATE_DONE, FW_EV_ABORT, NULL), FW_STATE_DONE);
}

/* One measurement as the server drives it, aborted once, then run to the end. */
static void test_a_session(void **state)
{
    (void)state;
    const struct { enum fw_event ev; enum fw_state after; int refused; } walk[] = {
        {FW_EV_ABORT, FW_STATE_IDLE, 1},
        {FW_EV_MEASURE, FW_STATE_CAPTURING, 0},
        {FW_EV_ABORT, FW_STATE_CAPTURING, 0},
        {FW_EV_JOB_ABORTED, FW_STATE_IDLE, 0},
        {FW_EV_SETTINGS_REFUSED, FW_STATE_FAULT, 0},
        {FW_EV_CAPTURES_DONE, FW_STATE_FAULT, 1},
        {FW_EV_CAPTURE_REFERENCE, FW_STATE_CAPTURING, 0},
        {FW_EV_MEASURE, FW_STATE_CAPTURING, 1},
        {FW_EV_CAPTURES_DONE, FW_STATE_PROCESSING, 0},
        {FW_EV_CAPTURES_DONE, FW_STATE_PROCESSING, 1},
        {FW_EV_RESET, FW_STATE_PROCESSING, 1},
        {FW_EV_JOB_SUCCEEDED, FW_STATE_DONE, 0},
        {FW_EV_JOB_FAILED, FW_STATE_DONE, 1},
        {FW_EV_RESET, FW_STATE_IDLE, 0},
    };
    enum fw_state s = FW_STATE_IDLE;
    for (size_t i = 0; i < sizeof walk / sizeof walk[0]; i++) {
        int refused = -1;
        enum fw_state before = s;
        s = fw_state_next(s, walk[i].ev, &refused);
        if (s != walk[i].after || refused != walk[i].refused)
            fail_msg("step %zu, %s in %s: got %s (refused %d), expected %s (refused %d)", i,
                     fw_event_name(walk[i].ev), fw_state_name(before), fw_state_name(s), refused,
                     fw_state_name(walk[i].after), walk[i].refused);
    }
}

static void test_every_state_maps_to_its_register_state(void **state)
{
    (void)state;
    const enum mb_state want[FW_STATES] = {
        [FW_STATE_IDLE] = MB_STATE_IDLE, [FW_STATE_CAPTURING] = MB_STATE_CAPTURING,
        [FW_STATE_PROCESSING] = MB_STATE_PROCESSING, [FW_STATE_DONE] = MB_STATE_DONE,
        [FW_STATE_FAULT] = MB_STATE_FAULT,
    };
    int seen[MB_STATES] = {0};
    for (int s = 0; s < FW_STATES; s++) {
        enum mb_state m = fw_state_to_mb((enum fw_state)s);
        if (m != want[s] || (unsigned)m >= MB_STATES)
            fail_msg("%s maps to register state %d, expected %d", fw_state_name((enum fw_state)s),
                     (int)m, (int)want[s]);
        seen[m]++;
        /* the map's name for the published code is the firmware's name for the state */
        const char *name = NULL;
        for (size_t i = 0; i < mb_state_count; i++)
            if (mb_states[i].code == m)
                name = mb_states[i].name;
        assert_non_null(name);
        assert_string_equal(name, fw_state_name((enum fw_state)s));
    }
    for (int m = 0; m < MB_STATES; m++)
        if (seen[m] != 1)
            fail_msg("register state %d is published for %d firmware states, expected 1", m, seen[m]);
    assert_int_equal(fw_state_to_mb(FW_STATES), MB_STATES);
}

/* ---- the stage callback of fw_measure_pairs: after the last pair is binned, before 100 % ---- */
#define W 48
#define H 48
static uint16_t frame_px[W * H], dark_px[W * H];

struct trace {
    int gets, fail_at, abort_after;  /* fail_at: the get that fails (1-based); 0 never */
    atomic_int abort_flag;
    int stages, gets_at_stage, pct_at_stage, last_pct, hundred_before_stage;
    char log[256];
};

static void note(struct trace *t, const char *what)
{
    size_t n = strlen(t->log);
    snprintf(t->log + n, sizeof t->log - n, "%s ", what);
}

static int get_pair(void *ctx, uint32_t exposure_us, uint32_t index, pc_frame *f, pc_frame *d,
                    char *err, size_t err_len)
{
    (void)exposure_us;
    (void)index;
    struct trace *t = ctx;
    t->gets++;
    note(t, "get");
    if (t->gets == t->fail_at) {
        snprintf(err, err_len, "camera failed on purpose");
        return -EIO;
    }
    if (t->gets == t->abort_after)
        atomic_store(&t->abort_flag, 1);
    pc_frame v = {frame_px, PC_PIXFMT_U16, W, H, W, 65535};
    *f = v;
    v.data = dark_px;
    *d = v;
    return 0;
}

static void on_progress(void *ctx, int pct)
{
    struct trace *t = ctx;
    char s[16];
    snprintf(s, sizeof s, "%d%%", pct);
    note(t, s);
    t->last_pct = pct;
    if (pct == 100 && !t->stages)
        t->hundred_before_stage = 1;
}

static void on_stage(void *ctx, enum fw_measure_stage stage)
{
    struct trace *t = ctx;
    note(t, "stage");
    assert_int_equal(stage, FW_STAGE_PROCESSING);
    t->stages++;
    t->gets_at_stage = t->gets;
    t->pct_at_stage = t->last_pct;
}

static int run_measurement(struct trace *t, int reference)
{
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            int r2 = (x - W / 2) * (x - W / 2) + (y - H / 2) * (y - H / 2);
            frame_px[y * W + x] = (uint16_t)(100 + 20000 / (1 + r2));
            dark_px[y * W + x] = 100;
        }
    struct fw_capture_plan plan;
    memset(&plan, 0, sizeof plan);
    plan.n_exposures = 2;
    plan.exposures_us[0] = 1000;
    plan.exposures_us[1] = 100;
    plan.frames_per_exposure = 2;
    plan.progress = on_progress;
    plan.stage = on_stage;
    plan.progress_ctx = t;
    plan.abort_flag = &t->abort_flag;
    pc_bracket b;
    fw_bracket_from_plan(&plan, &b);
    pc_settings s;
    pc_settings_default(&s);
    s.bins = 16;
    s.center_given = 1; /* the synthetic spot need not be found */
    s.center_x_px = W / 2.0;
    s.center_y_px = H / 2.0;
    struct fw_pair_source src = {get_pair, t, NULL};
    static pc_reference ref;
    char err[256] = "";
    return fw_measure_pairs(&src, &plan, &b, &s, NULL, reference ? &ref : NULL, fw_result(), err,
                            sizeof err);
}

static void test_stage_after_the_last_pair(void **state)
{
    (void)state;
    for (int reference = 0; reference < 2; reference++) {
        struct trace t;
        memset(&t, 0, sizeof t);
        int rc = run_measurement(&t, reference);
        if (rc != 0 && rc != -ENODATA)
            fail_msg("%s: rc %d, expected 0 or -ENODATA", reference ? "reference" : "measure", rc);
        if (t.stages != 1 || t.gets_at_stage != 4 || t.pct_at_stage != 90 ||
            t.hundred_before_stage || t.last_pct != 100)
            fail_msg("%s: trace '%s'; expected 4 gets, 90%%, one stage, then 100%%",
                     reference ? "reference" : "measure", t.log);
    }
}

static void test_no_stage_when_capture_stops(void **state)
{
    (void)state;
    struct trace t;
    memset(&t, 0, sizeof t);
    t.fail_at = 4; /* the last pair */
    assert_int_equal(run_measurement(&t, 0), -EIO);
    if (t.stages != 0)
        fail_msg("a failed capture: trace '%s', expected no stage", t.log);
    memset(&t, 0, sizeof t);
    t.abort_after = 3; /* polled before the 4th */
    assert_int_equal(run_measurement(&t, 0), -ECANCELED);
    if (t.stages != 0 || t.gets != 3)
        fail_msg("an aborted capture: trace '%s', expected 3 gets and no stage", t.log);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_every_pair_follows_the_spec),
        cmocka_unit_test(test_busy_states_refuse_every_start),
        cmocka_unit_test(test_out_of_range_is_refused),
        cmocka_unit_test(test_a_session),
        cmocka_unit_test(test_every_state_maps_to_its_register_state),
        cmocka_unit_test(test_stage_after_the_last_pair),
        cmocka_unit_test(test_no_stage_when_capture_stops),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
