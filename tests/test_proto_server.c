/* build/phasecam serve as a process, driven over raw Modbus TCP: identity, each exception with
 * its exact code on the wire, framing attacks (MBAP length hiding a second request, bad
 * protocol id, oversize length), commands and the state machine, every limit (connections,
 * idle, byte timeout, FD_SETSIZE, allowlist, read-only), a good client answered while others
 * misbehave, no torn result, the latency under load, and a graceful stop.
 * Timing bounds are liveness bounds (answers within 1 s where an answer is immediate);
 * the latency figures are printed, not asserted. */
#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <cmocka.h>

#include "modbus/harness.h"
#include "regmap.h"

#define SIM_ARGS "--board", MH_BOARD, "--scene", MH_SCENE

static struct mh_server srv;

static int teardown(void **state)
{
    (void)state;
    if (getenv("MH_VERBOSE"))
        mh_dump_log(&srv);
    mh_cleanup(&srv);
    return 0;
}

static void start(const char *const *args)
{
    if (mh_start(&srv, args) != 0)
        fail_msg("server did not start");
}
#define START(...) start((const char *const[]){SIM_ARGS, __VA_ARGS__ NULL})

/* The exception code of an answer PDU, 0 if it is not an exception, -1 if none came. */
static int exception_of(int fd, const uint8_t *pdu, size_t n)
{
    uint8_t r[260];
    int len = mh_xfer(fd, 1, pdu, n, r, sizeof r);
    if (len < 0)
        return -1;
    return (r[0] & 0x80) && len == 2 ? r[1] : 0;
}
#define EXC(fd, ...) exception_of(fd, (const uint8_t[]){__VA_ARGS__}, \
                                  sizeof((const uint8_t[]){__VA_ARGS__}))

/* Is the peer gone? (recv returns 0 or reset within timeout_ms.) */
static int closed_within(int fd, unsigned timeout_ms)
{
    struct pollfd pf = {fd, POLLIN, 0};
    uint64_t end = mh_now_ms() + timeout_ms;
    while (mh_now_ms() < end) {
        if (poll(&pf, 1, 50) > 0) {
            uint8_t b[300];
            ssize_t r = recv(fd, b, sizeof b, MSG_DONTWAIT);
            if (r == 0 || (r < 0 && errno != EAGAIN))
                return 1;
        }
    }
    return 0;
}

/* One status read and its round trip in microseconds; -1 on failure. */
static long timed_status(int fd, uint16_t *status)
{
    uint64_t t0 = mh_now_us();
    if (mh_read(fd, 4, 10, 1, status) != 0)
        return -1;
    return (long)(mh_now_us() - t0);
}

/* ---- identity ---- */
static void test_identity(void **state)
{
    (void)state;
    START();
    int fd = mh_connect(srv.port);
    assert_true(fd >= 0);
    uint16_t id[6];
    assert_int_equal(mh_read(fd, 4, 0, 6, id), 0);
    assert_int_equal((uint32_t)id[0] << 16 | id[1], MB_MAGIC);
    assert_int_equal(id[2], MB_MAP_VERSION);
    assert_int_equal((uint32_t)id[3] << 16 | id[4], 0x000100); /* 0.1.0 */
    assert_int_equal(id[5], MB_MAX_BINS);

    uint8_t r[260];
    /* Report Server ID: ours, not "LMB3.1.6" */
    int len = mh_xfer(fd, 1, (const uint8_t[]){0x11}, 1, r, sizeof r);
    assert_true(len > 4 && r[0] == 0x11 && r[1] == len - 2);
    assert_int_equal(r[2], 1);
    assert_int_equal(r[3], 0xFF);
    assert_memory_equal(r + 4, "phasecam 0.1.0 map 1", 20);

    /* Read Device Identification, basic stream */
    len = mh_xfer(fd, 1, (const uint8_t[]){0x2B, 0x0E, 1, 0}, 4, r, sizeof r);
    const uint8_t expect[] = {0x2B, 0x0E, 1, 0x81, 0, 0, 3, 0, 8, 'p', 'h', 'a', 's', 'e', 'c',
                              'a', 'm', 1, 8, 'P', 'H', 'A', 'S', 'E', 'C', 'A', 'M', 2, 5, '0',
                              '.', '1', '.', '0'};
    assert_int_equal(len, sizeof expect);
    assert_memory_equal(r, expect, sizeof expect);
    /* individual access to object 2 */
    len = mh_xfer(fd, 1, (const uint8_t[]){0x2B, 0x0E, 4, 2}, 4, r, sizeof r);
    assert_int_equal(len, 7 + 2 + 5);
    assert_int_equal(r[6], 1);
    assert_memory_equal(r + 9, "0.1.0", 5);
    /* stream from an unknown object starts over at 0 */
    len = mh_xfer(fd, 1, (const uint8_t[]){0x2B, 0x0E, 1, 9}, 4, r, sizeof r);
    assert_int_equal(len, sizeof expect);
    assert_int_equal(EXC(fd, 0x2B, 0x0E, 4, 3), 2);
    assert_int_equal(EXC(fd, 0x2B, 0x0E, 3, 0), 3);
    assert_int_equal(EXC(fd, 0x2B, 0x0D, 0, 0), 1);
    close(fd);
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
}

/* ---- every exception, and the framing checks ---- */
static void test_exceptions(void **state)
{
    (void)state;
    START();
    int fd = mh_connect(srv.port);
    assert_true(fd >= 0);
    /* 01 */
    assert_int_equal(EXC(fd, 0x01, 0, 0, 0, 1), 1);
    assert_int_equal(EXC(fd, 0x05, 0, 0, 0xFF, 0), 1);
    assert_int_equal(EXC(fd, 0x07), 1);           /* libmodbus would not answer at all */
    assert_int_equal(EXC(fd, 0x16, 0, 14, 0, 0, 0, 8), 1);
    assert_int_equal(EXC(fd, 0x41, 1, 2, 3), 1);
    /* a function with bit 7 set (an exception's code) is answered with that same byte: libmodbus
     * would add 0x80 and answer 0x01 (tests/fuzz/regressions/modbus_tcp) */
    {
        uint8_t r[16];
        assert_int_equal(mh_xfer(fd, 1, (const uint8_t[]){0x80, 0, 0, 0, 1}, 5, r, sizeof r), 2);
        assert_true(r[0] == 0x80 && r[1] == 1);
        assert_int_equal(mh_xfer(fd, 1, (const uint8_t[]){0xC4}, 1, r, sizeof r), 2);
        assert_true(r[0] == 0xC4 && r[1] == 1);
    }
    /* 02 */
    assert_int_equal(EXC(fd, 0x04, 0, 6, 0, 1), 2);
    assert_int_equal(EXC(fd, 0x04, 0, 100, 0, 125), 2); /* header runs into the gap */
    assert_int_equal(EXC(fd, 0x03, 0, 2, 0, 40), 2);
    assert_int_equal(EXC(fd, 0x06, 0, 2, 0, 1), 2);     /* command_ack_h is read-only */
    assert_int_equal(EXC(fd, 0x06, 0, 10, 0x42, 0x48), 2); /* half of depth_mm */
    assert_int_equal(EXC(fd, 0x06, 0, 100, 0, 1), 2);   /* an input address, not holding */
    /* 03: quantities, lengths, values */
    assert_int_equal(EXC(fd, 0x04, 0, 0, 0, 0), 3);
    assert_int_equal(EXC(fd, 0x04, 0, 0, 0, 126), 3);
    assert_int_equal(EXC(fd, 0x10, 0, 14, 0, 1, 3, 0, 7), 3);
    assert_int_equal(EXC(fd, 0x06, 0, 14, 0, 7), 3);    /* 7 bins */
    assert_int_equal(EXC(fd, 0x06, 0, 0, 0, 99), 3);    /* no command 99 */
    assert_int_equal(EXC(fd, 0x10, 0, 12, 0, 2, 4, 0x7F, 0xC0, 0, 0), 3); /* pixel_mm NaN */
    /* 0B: another unit on TCP; 255 is us */
    uint8_t r[260];
    int len = mh_xfer(fd, 2, (const uint8_t[]){0x04, 0, 0, 0, 1}, 5, r, sizeof r);
    assert_true(len == 2 && r[0] == 0x84 && r[1] == 0x0B);
    len = mh_xfer(fd, 0xFF, (const uint8_t[]){0x04, 0, 0, 0, 1}, 5, r, sizeof r);
    assert_true(len == 4 && r[0] == 0x04);

    /* the MBAP length covers a second request: one exception 03, the hidden write not done */
    uint16_t bins0;
    assert_int_equal(mh_read(fd, 3, 14, 1, &bins0), 0);
    const uint8_t smuggle[] = {0, 77, 0, 0, 0, 6 + 12, 1, 0x03, 0, 0, 0, 1,
                               0, 78, 0, 0, 0, 6, 1, 0x06, 0, 14, 0, 64};
    assert_int_equal(mh_send_all(fd, smuggle, sizeof smuggle), 0);
    uint16_t tid;
    len = mh_recv_answer(fd, &tid, NULL, r, sizeof r);
    assert_true(len == 2 && tid == 77 && r[0] == 0x83 && r[1] == 3);
    uint16_t bins1;
    assert_int_equal(mh_read(fd, 3, 14, 1, &bins1), 0);
    assert_int_equal(bins1, bins0);
    /* MBAP length one short of the request */
    const uint8_t shortlen[] = {0, 79, 0, 0, 0, 5, 1, 0x04, 0, 0, 0};
    assert_int_equal(mh_send_all(fd, shortlen, sizeof shortlen), 0);
    len = mh_recv_answer(fd, &tid, NULL, r, sizeof r);
    assert_true(len == 2 && tid == 79 && r[0] == 0x84 && r[1] == 3);

    /* libmodbus sleeps 0.5 s before answering a bad quantity, value or function: eight
     * pipelined bad requests (each kind twice) must all be answered well within that twice */
    static const uint8_t bad_rq[4][12] = {
        {0, 0, 0, 0, 0, 6, 1, 0x04, 0, 0, 0, 200},   /* quantity: 03 */
        {0, 0, 0, 0, 0, 6, 1, 0x41, 1, 2, 3, 4},     /* unknown function: 01 */
        {0, 0, 0, 0, 0, 6, 1, 0x06, 0, 14, 0, 7},    /* value out of range: 03 */
        {0, 0, 0, 0, 0, 6, 1, 0x03, 0x30, 0, 0, 1},  /* unmapped address: 02 */
    };
    static const uint8_t bad_ex[4] = {3, 1, 3, 2};
    uint8_t burst[8 * 12];
    for (int i = 0; i < 8; i++) {
        memcpy(burst + 12 * i, bad_rq[i % 4], 12);
        burst[12 * i + 1] = (uint8_t)(90 + i);
    }
    uint64_t t0 = mh_now_us();
    assert_int_equal(mh_send_all(fd, burst, sizeof burst), 0);
    for (int i = 0; i < 8; i++) {
        len = mh_recv_answer(fd, &tid, NULL, r, sizeof r);
        assert_true(len == 2 && tid == 90 + i && (r[0] & 0x80) && r[1] == bad_ex[i % 4]);
    }
    double ms = (double)(mh_now_us() - t0) / 1000.0;
    print_message("  8 bad requests (quantity, function, value, address) answered in %.2f ms\n",
                  ms);
    assert_true(ms < 1000.0);

    /* a bad protocol id and an oversize MBAP length close that connection only */
    int bad = mh_connect(srv.port);
    const uint8_t proto1[] = {0, 1, 0, 1, 0, 6, 1, 0x04, 0, 0, 0, 1};
    assert_int_equal(mh_send_all(bad, proto1, sizeof proto1), 0);
    assert_true(closed_within(bad, 2000));
    close(bad);
    bad = mh_connect(srv.port);
    const uint8_t huge[] = {0, 1, 0, 0, 0x03, 0xE8, 1, 0x10, 0, 0};
    assert_int_equal(mh_send_all(bad, huge, sizeof huge), 0);
    assert_true(closed_within(bad, 2000));
    close(bad);
    uint16_t st;
    assert_int_equal(mh_read(fd, 4, 10, 1, &st), 0);
    close(fd);
    assert_true(mh_log_contains(&srv, "MBAP protocol id 1, expected 0"));
    assert_true(mh_log_contains(&srv, "MBAP length 1000, expected 2 to 254"));
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
}

/* ---- commands and states ---- */
static void test_commands(void **state)
{
    (void)state;
    START();
    int fd = mh_connect(srv.port);
    uint16_t v[8];
    assert_int_equal(mh_read(fd, 4, 10, 4, v), 0);
    assert_int_equal(v[0] & MB_STATUS_STATE_MASK, MB_STATE_IDLE);
    /* settings are range-checked and read back */
    uint16_t set[2];
    mh_put_f32(42.5f, set);
    assert_int_equal(mh_write(fd, 10, 2, set), 0);
    assert_int_equal(mh_write1(fd, 14, 128), 0);
    assert_int_equal(mh_read(fd, 3, 10, 5, v), 0);
    assert_true(mh_f32(v) == 42.5f && v[4] == 128);
    mh_put_f32(50.0f, set);
    assert_int_equal(mh_write(fd, 10, 2, set), 0);

    /* measure: acked, busy, a second measure refused with 06, then done with result 1 */
    assert_int_equal(mh_command(fd, MB_CMD_MEASURE, 11), 0);
    assert_int_equal(mh_read(fd, 4, 10, 4, v), 0);
    assert_int_equal(v[3], 11);
    assert_true(v[0] & MB_STATUS_BUSY);
    assert_int_equal(mh_command(fd, MB_CMD_MEASURE, 12), 6);
    assert_int_equal(mh_command(fd, MB_CMD_RESET, 12), 6);
    assert_int_equal(mh_read(fd, 4, 13, 1, v), 0);
    assert_int_equal(v[0], 11); /* a refused command is not acked */
    assert_int_equal(mh_write1(fd, 14, 256), 0); /* settings may change while busy */
    int st = mh_wait_status(fd, MB_STATUS_DONE | MB_STATUS_FAULT, 30000);
    assert_true(st >= 0 && (st & MB_STATUS_DONE));
    assert_true(st & MB_STATUS_RESULT_VALID);
    assert_int_equal(mh_read(fd, 4, 100, 3, v), 0);
    assert_true(v[0] == 1 && v[1] == 128 && v[2] > 50);

    /* abort: frames averaged make it long enough to catch */
    assert_int_equal(mh_write1(fd, 15, 8), 0);
    assert_int_equal(mh_command(fd, MB_CMD_MEASURE, 13), 0);
    mh_sleep_ms(50);
    assert_int_equal(mh_command(fd, MB_CMD_ABORT, 14), 0);
    st = mh_wait_status(fd, 0xFFFF, 100);
    struct mh_deadline end = mh_deadline_ms(30000);
    while ((st & MB_STATUS_BUSY) && !mh_expired(&end)) {
        mh_sleep_ms(20);
        assert_int_equal(mh_read(fd, 4, 10, 1, v), 0);
        st = v[0];
    }
    assert_int_equal(mh_read(fd, 4, 10, 4, v), 0);
    assert_int_equal(v[0] & MB_STATUS_STATE_MASK, MB_STATE_IDLE);
    assert_int_equal(v[1], MB_ERR_ABORTED);
    assert_int_equal(v[3], 14);
    assert_int_equal(mh_read(fd, 4, 100, 1, v), 0);
    assert_int_equal(v[0], 1); /* no new result */

    /* a bracket with two equal exposures: taken, then fault with error_code settings */
    assert_int_equal(mh_write1(fd, 15, 1), 0);
    uint16_t br[5] = {2, 0, 1000, 0, 1000};
    assert_int_equal(mh_write(fd, 16, 5, br), 0);
    assert_int_equal(mh_command(fd, MB_CMD_MEASURE, 15), 0);
    assert_int_equal(mh_read(fd, 4, 10, 4, v), 0);
    assert_int_equal(v[0] & MB_STATUS_STATE_MASK, MB_STATE_FAULT);
    assert_true(v[0] & MB_STATUS_FAULT);
    assert_int_equal(v[1], MB_ERR_SETTINGS);
    assert_int_equal(v[3], 15);
    /* reset: idle, error 0, the result still there */
    assert_int_equal(mh_command(fd, MB_CMD_RESET, 16), 0);
    assert_int_equal(mh_read(fd, 4, 10, 4, v), 0);
    assert_true((v[0] & MB_STATUS_STATE_MASK) == MB_STATE_IDLE && v[1] == 0 && v[3] == 16);
    assert_true(v[0] & MB_STATUS_RESULT_VALID);
    /* capture_reference on a milky scene: the direct spot saturates even at the board's 5 us,
     * so no reference: fault with no_reference */
    uint16_t board_bracket[9] = {4, 0, 5, 0, 100, 0, 1000, 0, 20000};
    assert_int_equal(mh_write(fd, 16, 9, board_bracket), 0);
    assert_int_equal(mh_command(fd, MB_CMD_CAPTURE_REFERENCE, 17), 0);
    st = mh_wait_status(fd, MB_STATUS_DONE | MB_STATUS_FAULT, 30000);
    assert_true(st >= 0 && (st & MB_STATUS_FAULT) && !(st & MB_STATUS_REFERENCE_VALID));
    assert_int_equal(mh_read(fd, 4, 11, 1, v), 0);
    assert_int_equal(v[0], MB_ERR_NO_REFERENCE);
    close(fd);
    assert_int_equal(mh_stop(&srv, SIGINT), 0);
    assert_true(mh_log_contains(&srv, "stopped by SIGINT: light off"));
}

/* fault_text (input 20-83) as a client decodes it: two characters per register, high byte first. */
static void read_fault_text(int fd, char *text)
{
    uint16_t w[MB_FAULT_TEXT_REGS];
    assert_int_equal(mh_read(fd, 4, MB_FAULT_TEXT_ADDR, MB_FAULT_TEXT_REGS, w), 0);
    for (unsigned i = 0; i < MB_FAULT_TEXT_REGS; i++) {
        text[2 * i] = (char)(w[i] >> 8);
        text[2 * i + 1] = (char)(w[i] & 0xFF);
    }
    text[MB_FAULT_TEXT_CHARS] = '\0';
    for (unsigned i = 0; i < MB_FAULT_TEXT_CHARS; i++) /* NUL-padded: nothing after the first NUL */
        if (!text[i])
            for (unsigned k = i; k < MB_FAULT_TEXT_CHARS; k++)
                assert_int_equal(text[k], 0);
}

/* progress_pct over one measurement of the board's bracket (4 pairs: 12 steps up to 90 %),
 * polled as fast as the server answers: never down, only the steps' values, and every value
 * that lasts a capture (dark captured: the frame's capture follows; pair binned: the next dark's
 * capture follows) seen; 100 with done. Then fault_text: empty, the settings refusal's reason,
 * the worker's reason (no reference on milk), empty again after reset. */
static void test_progress_and_fault_text(void **state)
{
    (void)state;
    START();
    int fd = mh_connect(srv.port);
    char text[MB_FAULT_TEXT_CHARS + 1];
    read_fault_text(fd, text);
    assert_string_equal(text, "");
    enum { STEPS = 12 };
    int seen[101] = {0}, last = 0, polls = 0, st = 0;
    assert_int_equal(mh_command(fd, MB_CMD_MEASURE, 1), 0);
    struct mh_deadline end = mh_deadline_ms(60000);
    uint16_t v[3];
    while (!mh_expired(&end)) {
        assert_int_equal(mh_read(fd, 4, 10, 3, v), 0);
        polls++;
        st = v[0];
        if (v[2] < last)
            fail_msg("progress_pct went down from %d to %u", last, v[2]);
        assert_true(v[2] <= 100);
        last = v[2];
        seen[v[2]] = 1;
        if (st & (MB_STATUS_DONE | MB_STATUS_FAULT))
            break;
        mh_sleep_ms(1);
    }
    assert_true(st & MB_STATUS_DONE);
    assert_int_equal(last, 100);
    char list[512] = "";
    int distinct = 0;
    for (int p = 0; p <= 100; p++) {
        if (!seen[p])
            continue;
        distinct++;
        size_t n = strlen(list);
        snprintf(list + n, sizeof list - n, " %d", p);
        int step_value = p == 99 || p == 100;
        for (int k = 0; k <= STEPS; k++)
            step_value |= p == 90 * k / STEPS;
        if (!step_value)
            fail_msg("progress_pct %d is no step's value (seen:%s)", p, list);
    }
    print_message("  progress_pct seen in %d polls:%s\n", polls, list);
    for (int pair = 0; pair < STEPS / 3; pair++) {
        int dark = 90 * (3 * pair + 1) / STEPS, binned = 90 * (3 * pair + 3) / STEPS;
        if (!seen[dark] || !seen[binned])
            fail_msg("pair %d: progress_pct %d (dark captured) or %d (binned) never seen (seen:%s)",
                     pair, dark, binned, list);
    }
    assert_true(distinct >= 2 * STEPS / 3 + 1);
    read_fault_text(fd, text);
    assert_string_equal(text, "");

    /* refused settings: the reason in words */
    uint16_t br[5] = {2, 0, 1000, 0, 1000};
    assert_int_equal(mh_write(fd, 16, 5, br), 0);
    assert_int_equal(mh_command(fd, MB_CMD_MEASURE, 2), 0);
    assert_int_equal(mh_read(fd, 4, 11, 1, v), 0);
    assert_int_equal(v[0], MB_ERR_SETTINGS);
    read_fault_text(fd, text);
    if (!strstr(text, "exposures_us[0] and [1] are both 1000 us"))
        fail_msg("fault_text '%s', expected the equal exposures named", text);
    assert_int_equal(mh_command(fd, MB_CMD_RESET, 3), 0);
    read_fault_text(fd, text);
    assert_string_equal(text, "");

    /* a failure in the worker: the milky scene's spot saturates, no reference */
    uint16_t board_bracket[9] = {4, 0, 5, 0, 100, 0, 1000, 0, 20000};
    assert_int_equal(mh_write(fd, 16, 9, board_bracket), 0);
    assert_int_equal(mh_command(fd, MB_CMD_CAPTURE_REFERENCE, 4), 0);
    st = mh_wait_status(fd, MB_STATUS_DONE | MB_STATUS_FAULT, 60000);
    assert_true(st >= 0 && (st & MB_STATUS_FAULT));
    read_fault_text(fd, text);
    print_message("  fault_text: '%s'\n", text);
    if (!strstr(text, "reference: the direct spot saturated even at 5 us"))
        fail_msg("fault_text '%s', expected the saturated spot named", text);
    assert_true(mh_log_contains(&srv, text)); /* the log's line, cut to the register's length */
    /* a new command clears it */
    assert_int_equal(mh_command(fd, MB_CMD_RESET, 5), 0);
    read_fault_text(fd, text);
    assert_string_equal(text, "");
    close(fd);
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
}

/* ---- light_color and label (holding 33-66) ---- */
/* label as a client writes it: the text, NUL-padded to the block's 32 registers, high byte first */
static int write_label(int fd, const char *text)
{
    uint16_t w[MB_LABEL_REGS] = {0};
    for (size_t i = 0; text[i] && i < MB_LABEL_CHARS; i++)
        w[i / 2] |= (uint16_t)((unsigned char)text[i] << (i % 2 ? 0 : 8));
    return mh_write(fd, MB_LABEL_ADDR, MB_LABEL_REGS, w);
}

static void read_label(int fd, char *text)
{
    uint16_t w[MB_LABEL_REGS];
    assert_int_equal(mh_read(fd, 3, MB_LABEL_ADDR, MB_LABEL_REGS, w), 0);
    for (unsigned i = 0; i < MB_LABEL_REGS; i++) {
        text[2 * i] = (char)(w[i] >> 8);
        text[2 * i + 1] = (char)(w[i] & 0xFF);
    }
    text[MB_LABEL_CHARS] = '\0';
}

static uint32_t read_light_color(int fd)
{
    uint16_t w[2];
    assert_int_equal(mh_read(fd, 3, MB_LIGHT_COLOR_ADDR, 2, w), 0);
    return (uint32_t)w[0] << 16 | w[1];
}

/* One measure to done: hg_g, and the label in the newest result set's JSON ("" if none). */
static float measure_g(int fd, uint16_t seq, const char *out_dir, char *label, size_t n)
{
    assert_int_equal(mh_command(fd, MB_CMD_MEASURE, seq), 0);
    int st = mh_wait_status(fd, MB_STATUS_DONE | MB_STATUS_FAULT, 60000);
    if (st < 0 || !(st & MB_STATUS_DONE))
        fail_msg("measure %u: status 0x%04x, expected done", seq, (unsigned)st);
    uint16_t g[2];
    assert_int_equal(mh_read(fd, 4, 106, 2, g), 0);
    char path[256], json[1 << 17];
    snprintf(path, sizeof path, "%s/latest/result.json", out_dir);
    assert_true(tu_slurp(path, json, sizeof json) > 0);
    const char *at = strstr(json, "\"label\": ");
    assert_non_null(at);
    at += strlen("\"label\": ");
    label[0] = '\0';
    if (*at == '"') {
        const char *end = strchr(at + 1, '"');
        assert_non_null(end);
        snprintf(label, n, "%.*s", (int)(end - at - 1), at + 1);
    } else {
        assert_true(strncmp(at, "null", 4) == 0);
    }
    return mh_f32(g);
}

/* light_color and label over Modbus on the simulated board: both start as the board's, read
 * back what is written, refuse what the map refuses (black, half a colour, a byte that is not
 * printable ASCII: exception 03 or 02), and are latched with measure: the simulated light takes
 * the colour (a scene whose red channel's medium is HG 0.85, green and blue 0.9: red light
 * measures g 0.85 within 0.01, white the mix, above 0.87) and the result set's JSON carries the
 * label. A label with a character after its NUL refuses measure (settings, fault_text says
 * where); a light of one colour (light = record) refuses any other colour. */
static void test_light_color_and_label(void **state)
{
    (void)state;
    char dir[64], scene[128], board[128], out[128], text[4096], label[MB_LABEL_CHARS + 1];
    assert_int_equal(tu_mkdtemp(dir, sizeof dir, "/tmp/phasecam-colour-XXXXXX"), 0);
    snprintf(out, sizeof out, "%s/out", dir);
    snprintf(text, sizeof text,
             "depth_mm = 50\npixel_mm = 0.1\nsensor_width_px = 600\nsensor_height_px = 450\n"
             "beam_radius_mm = 0.2\nexposure_us = 1000\ngain_dn_per_e = 1\nblack_level_dn = 256\n"
             "read_noise_e = 2.5\nbit_depth = 12\nseed = 5\neffects = single_scattering "
             "direct_spot shot_noise read_noise black_level quantisation clipping\n"
             "medium = hg 0.9\nss_per_mm = 0.004\nst_per_mm = 0.0045\nbeam_power_e_per_us = 3.503e+05\n"
             "medium_r = hg 0.85\nss_r_per_mm = 0.003\nst_r_per_mm = 0.0035\n"
             "beam_power_r_e_per_us = 6.176e+05\n");
    snprintf(scene, sizeof scene, "%s", tu_write_file(dir, "rgb.scene", text, strlen(text)));
    const char *common = "camera = sim\nclock = sim\nsensor_width_px = 600\nsensor_height_px = 450\n"
                         "bit_depth = 12\ndepth_mm = 50\npixel_mm = 0.1\nexposure_us = 1000\nbins = 96\n";
    snprintf(text, sizeof text, "name = sim\nlight = sim\n%slabel = Board sample\n", common);
    snprintf(board, sizeof board, "%s", tu_write_file(dir, "rgb.conf", text, strlen(text)));
    start((const char *const[]){"--board", board, "--scene", scene, "--out", out, NULL});
    int fd = mh_connect(srv.port);

    /* the board's settings */
    assert_int_equal(read_light_color(fd), 0xFFFFFF);
    read_label(fd, label);
    assert_string_equal(label, "Board sample");
    float g_white = measure_g(fd, 1, out, label, sizeof label);
    assert_string_equal(label, "Board sample");

    /* refused writes change nothing */
    assert_int_equal(mh_write(fd, MB_LIGHT_COLOR_ADDR, 2, (const uint16_t[]){0, 0}), 3);
    assert_int_equal(mh_write(fd, MB_LIGHT_COLOR_ADDR, 2, (const uint16_t[]){0x0100, 0}), 3);
    assert_int_equal(mh_write1(fd, MB_LIGHT_COLOR_ADDR + 1, 0xFF00), 2);
    assert_int_equal(mh_write1(fd, MB_LABEL_ADDR, ('a' << 8) | 0x01), 3);
    assert_int_equal(mh_write1(fd, MB_LABEL_ADDR, 0xC384), 3); /* UTF-8 */
    assert_int_equal(read_light_color(fd), 0xFFFFFF);
    read_label(fd, label);
    assert_string_equal(label, "Board sample");

    /* red, and a label of the PLC's */
    assert_int_equal(mh_write(fd, MB_LIGHT_COLOR_ADDR, 2, (const uint16_t[]){0x00FF, 0x0000}), 0);
    assert_int_equal(read_light_color(fd), 0xFF0000);
    assert_int_equal(write_label(fd, "Milk 2% <tank B>"), 0);
    read_label(fd, label);
    assert_string_equal(label, "Milk 2% <tank B>");
    float g_red = measure_g(fd, 2, out, label, sizeof label);
    assert_string_equal(label, "Milk 2% <tank B>");
    print_message("  hg_g: white light %.4f, red light %.4f (red medium 0.85, green and blue 0.9)\n",
                  g_white, g_red);
    if (!(fabsf(g_red - 0.85f) < 0.01f) || !(g_white > 0.87f))
        fail_msg("hg_g %g under red, %g under white: expected 0.85 +- 0.01 and above 0.87", g_red,
                 g_white);
    assert_int_equal(read_light_color(fd), 0xFF0000); /* latched, still there */

    /* all NUL: no label */
    assert_int_equal(write_label(fd, ""), 0);
    (void)measure_g(fd, 3, out, label, sizeof label);
    assert_string_equal(label, "");

    /* a character after the NUL: measure refused, the reason in fault_text */
    assert_int_equal(write_label(fd, "ab"), 0);
    assert_int_equal(mh_write1(fd, MB_LABEL_ADDR + 3, 'z'), 0);
    assert_int_equal(mh_command(fd, MB_CMD_MEASURE, 4), 0);
    uint16_t v[2];
    assert_int_equal(mh_read(fd, 4, 10, 2, v), 0);
    assert_int_equal(v[0] & MB_STATUS_STATE_MASK, MB_STATE_FAULT);
    assert_int_equal(v[1], MB_ERR_SETTINGS);
    char fault[MB_FAULT_TEXT_CHARS + 1];
    read_fault_text(fd, fault);
    if (!strstr(fault, "label (holding 35-66): character 'z' at byte 7 (register 38) follows a NUL"))
        fail_msg("fault_text '%s', expected the stray character named", fault);
    assert_int_equal(mh_command(fd, MB_CMD_RESET, 5), 0);
    close(fd);
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
    mh_cleanup(&srv);

    /* a reference holds under its own colour: one loaded from a file counts as the board's; one
     * captured under red makes red measurable and white not */
    snprintf(text, sizeof text, "medium = none\nst_per_mm = 0.0005\ndepth_mm = 50\npixel_mm = 0.1\n"
             "sensor_width_px = 600\nsensor_height_px = 450\nbeam_radius_mm = 0.2\n"
             "beam_power_e_per_us = 3.503e+03\nexposure_us = 1000\ngain_dn_per_e = 1\n"
             "black_level_dn = 256\nread_noise_e = 2.5\nbit_depth = 12\nseed = 5\n"
             "effects = single_scattering direct_spot shot_noise read_noise black_level "
             "quantisation clipping\n");
    char clear[128], ref[128], log[128];
    snprintf(clear, sizeof clear, "%s", tu_write_file(dir, "clear.scene", text, strlen(text)));
    /* a bracket short enough for the direct spot of clear water */
    snprintf(text, sizeof text, "name = sim\nlight = sim\n%sexposures_us = 5,100,1000\n", common);
    snprintf(board, sizeof board, "%s", tu_write_file(dir, "bracket.conf", text, strlen(text)));
    snprintf(ref, sizeof ref, "%s/clear.ref", dir);
    snprintf(log, sizeof log, "%s/ref.log", dir);
    if (tu_sh("'%s' reference --board '%s' --scene '%s' --out '%s' >'%s' 2>&1", tu_phasecam(), board,
              clear, ref, log)) {
        mh_dump_file(log, "reference");
        fail_msg("phasecam reference failed");
    }
    start((const char *const[]){"--board", board, "--scene", clear, "--reference", ref, NULL});
    fd = mh_connect(srv.port);
    assert_int_equal(mh_write(fd, MB_LIGHT_COLOR_ADDR, 2, (const uint16_t[]){0x00FF, 0x0000}), 0);
    assert_int_equal(mh_command(fd, MB_CMD_MEASURE, 1), 0);
    assert_int_equal(mh_read(fd, 4, 10, 2, v), 0);
    assert_int_equal(v[1], MB_ERR_SETTINGS);
    read_fault_text(fd, fault);
    if (!strstr(fault, "light_color 0xFF0000: the reference was taken under 0xFFFFFF"))
        fail_msg("fault_text '%s', expected the reference's colour named", fault);
    assert_int_equal(mh_command(fd, MB_CMD_RESET, 2), 0);
    assert_int_equal(mh_command(fd, MB_CMD_CAPTURE_REFERENCE, 3), 0);
    int st = mh_wait_status(fd, MB_STATUS_DONE | MB_STATUS_FAULT, 60000);
    assert_true(st >= 0 && (st & MB_STATUS_DONE) && (st & MB_STATUS_REFERENCE_VALID));
    assert_int_equal(mh_command(fd, MB_CMD_MEASURE, 4), 0);
    st = mh_wait_status(fd, MB_STATUS_DONE | MB_STATUS_FAULT, 60000);
    assert_int_equal(mh_read(fd, 4, 10, 2, v), 0);
    print_message("  measure of clear water, red, under the red reference: status 0x%04x, "
                  "error_code %u\n", (unsigned)st, v[1]);
    /* taken and captured (red under the red reference); clear water has no halo: no_data */
    assert_true(st >= 0 && v[1] == MB_ERR_NO_DATA);
    assert_int_equal(mh_write(fd, MB_LIGHT_COLOR_ADDR, 2, (const uint16_t[]){0x00FF, 0xFFFF}), 0);
    assert_int_equal(mh_command(fd, MB_CMD_MEASURE, 5), 0);
    assert_int_equal(mh_read(fd, 4, 10, 2, v), 0);
    assert_int_equal(v[1], MB_ERR_SETTINGS);
    read_fault_text(fd, fault);
    if (!strstr(fault, "light_color 0xFFFFFF: the reference was taken under 0xFF0000"))
        fail_msg("fault_text '%s', expected the captured reference's colour named", fault);
    close(fd);
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
    mh_cleanup(&srv);

    /* a light of one colour: the board's colour only */
    static const char pgm[] = "P5 4 4 255\n0123456789abcdef";
    tu_write_file(dir, "dark.pgm", pgm, sizeof pgm - 1);
    tu_write_file(dir, "frame.pgm", pgm, sizeof pgm - 1);
    tu_write_file(dir, "index.txt", "dark.pgm off 1000\nframe.pgm on 1000\n", 36);
    snprintf(text, sizeof text, "name = rec\ncamera = replay\ncamera_id = %s\nlight = record\n"
             "clock = system\nsensor_width_px = 4\nsensor_height_px = 4\nbit_depth = 8\n"
             "depth_mm = 50\npixel_mm = 0.05\nexposure_us = 1000\n", dir);
    snprintf(board, sizeof board, "%s", tu_write_file(dir, "rec.conf", text, strlen(text)));
    start((const char *const[]){"--board", board, NULL});
    fd = mh_connect(srv.port);
    assert_int_equal(read_light_color(fd), 0xFFFFFF);
    assert_int_equal(mh_write(fd, MB_LIGHT_COLOR_ADDR, 2, (const uint16_t[]){0x0000, 0x00FF}), 0);
    assert_int_equal(mh_command(fd, MB_CMD_MEASURE, 1), 0);
    assert_int_equal(mh_read(fd, 4, 10, 2, v), 0);
    assert_int_equal(v[1], MB_ERR_SETTINGS);
    read_fault_text(fd, fault);
    if (!strstr(fault, "light_color 0x0000FF: the light 'record' (light = record) has one colour, "
                       "expected 0xFFFFFF"))
        fail_msg("fault_text '%s', expected the one-colour light named", fault);
    close(fd);
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
    assert_int_equal(tu_rm_rf(dir), 0);
}

/* The clear-water scene gives a reference (the operator's clear tank). */
static void test_reference(void **state)
{
    (void)state;
    start((const char *const[]){"--board", MH_BOARD, "--scene",
                                "tests/scenes/bench_clear_water.scene", NULL});
    int fd = mh_connect(srv.port);
    uint16_t v[4];
    assert_int_equal(mh_command(fd, MB_CMD_CAPTURE_REFERENCE, 1), 0);
    int st = mh_wait_status(fd, MB_STATUS_DONE | MB_STATUS_FAULT, 30000);
    uint8_t bits[5];
    assert_int_equal(mh_read_bits(fd, 0, 5, bits), 0);
    assert_int_equal(mh_read(fd, 4, 10, 4, v), 0);
    print_message("  capture_reference: status 0x%04x, error %u, discrete %u%u%u%u%u\n", st, v[1],
                  bits[0], bits[1], bits[2], bits[3], bits[4]);
    assert_true(st >= 0 && (st & MB_STATUS_DONE) && (st & MB_STATUS_REFERENCE_VALID));
    assert_true(bits[1] == 1 && bits[3] == 1 && bits[4] == 0);
    /* reset keeps the reference */
    assert_int_equal(mh_command(fd, MB_CMD_RESET, 2), 0);
    assert_int_equal(mh_read(fd, 4, 10, 1, v), 0);
    assert_true((v[0] & MB_STATUS_REFERENCE_VALID) && !(v[0] & MB_STATUS_DONE));
    close(fd);
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
}

/* The board's reference_file: serve starts with it (the systemd unit's way to pass one); a
 * board naming a missing file stops serve at start with exit status 2, naming the key. */
static void test_board_reference_file(void **state)
{
    (void)state;
    char dir[64], ref[128], board[128], log[128], text[4096];
    assert_int_equal(tu_mkdtemp(dir, sizeof dir, "/tmp/phasecam-ref-XXXXXX"), 0);
    snprintf(ref, sizeof ref, "%s/clear.ref", dir);
    snprintf(board, sizeof board, "%s/sim_ref.conf", dir);
    snprintf(log, sizeof log, "%s/log", dir);
    assert_int_equal(tu_sh("'%s' reference --board %s --scene tests/scenes/bench_clear_water.scene "
                           "--out '%s' >'%s' 2>&1", tu_phasecam(), MH_BOARD, ref, log), 0);
    assert_int_equal(tu_sh("{ cat %s; echo 'reference_file = %s'; } >'%s'", MH_BOARD, ref, board), 0);
    start((const char *const[]){"--board", board, "--scene", MH_SCENE, NULL});
    int fd = mh_connect(srv.port);
    uint16_t v[1];
    assert_int_equal(mh_read(fd, 4, 10, 1, v), 0);
    assert_true(v[0] & MB_STATUS_REFERENCE_VALID);
    close(fd);
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
    char want[256];
    snprintf(want, sizeof want, "phasecam serve: reference from %s\n", ref);
    assert_true(mh_log_contains(&srv, want));

    assert_int_equal(tu_sh("{ cat %s; echo 'reference_file = %s/nowhere.ref'; } >'%s'", MH_BOARD,
                           dir, board), 0);
    int rc = tu_sh("'%s' serve --board '%s' --scene %s --listen 127.0.0.1:0 >'%s' 2>&1",
                   tu_phasecam(), board, MH_SCENE, log);
    assert_int_equal(rc, 2);
    assert_true(tu_slurp(log, text, sizeof text) > 0);
    snprintf(want, sizeof want, "phasecam serve: %s names reference_file = %s/nowhere.ref\n", board,
             dir);
    if (!strstr(text, want) || !strstr(text, "nowhere.ref"))
        fail_msg("serve said '%s', expected '%s' and the loader's reason", text, want);
    assert_int_equal(tu_rm_rf(dir), 0);
}

/* ---- limits ---- */
static void test_read_only(void **state)
{
    (void)state;
    START("--read-only",);
    int fd = mh_connect(srv.port);
    uint16_t v[2];
    assert_int_equal(mh_read(fd, 3, 14, 1, v), 0);
    assert_int_equal(mh_write1(fd, 14, 128), 2);
    assert_int_equal(mh_command(fd, MB_CMD_MEASURE, 1), 2);
    assert_int_equal(mh_read(fd, 4, 10, 1, v), 0);
    assert_true(v[0] & MB_STATUS_READ_ONLY);
    assert_int_equal(v[0] & MB_STATUS_STATE_MASK, MB_STATE_IDLE);
    close(fd);
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
}

static void test_allowlist(void **state)
{
    (void)state;
    START("--allow", "10.0.0.0/8,fd00::/8",);
    int fd = mh_connect(srv.port);
    assert_true(fd >= 0);
    assert_true(closed_within(fd, 2000));
    close(fd);
    assert_true(mh_log_contains(&srv, "not in the allowlist"));
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
    START("--allow", "10.0.0.0/8,127.0.0.0/8",);
    fd = mh_connect(srv.port);
    uint16_t v;
    assert_int_equal(mh_read(fd, 4, 2, 1, &v), 0);
    close(fd);
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
}

/* Is fd still served? (one read answered) */
static int served(int fd)
{
    uint16_t v;
    return mh_read(fd, 4, 2, 1, &v) == 0;
}

static void test_max_connections(void **state)
{
    (void)state;
    START("--max-connections", "3",);
    uint16_t v;
    int a = mh_connect(srv.port);
    assert_true(served(a));
    /* a half-open connection (never asks) and a slow sender (half a request in) fill the slots */
    int h = mh_connect(srv.port), slow = mh_connect(srv.port);
    assert_int_equal(send(slow, "\0\1\0", 3, MSG_NOSIGNAL), 3);
    mh_sleep_ms(20);
    assert_int_equal(mh_read(a, 4, 16, 1, &v), 0);
    assert_int_equal(v, 3); /* the connections register */
    /* a fourth client: h has gone longest without an answered request, so h yields, not a
     * (which asked first but works), nor the slow sender (connected after h) */
    int c = mh_connect(srv.port);
    assert_true(closed_within(h, 2000));
    assert_true(served(c));
    assert_true(served(a));
    /* the slow sender is next: a and c work */
    int d = mh_connect(srv.port);
    assert_true(closed_within(slow, 2000));
    assert_true(served(d));
    /* every slot works now: a newcomer is refused, nobody is evicted */
    for (int k = 0; k < 5; k++) {
        int e = mh_connect(srv.port);
        assert_true(closed_within(e, 2000));
        close(e);
    }
    assert_true(served(a));
    assert_true(served(c));
    assert_true(served(d));
    assert_true(mh_log_contains(&srv, "evicted for a new client"));
    assert_true(mh_log_contains(&srv, "working clients are never evicted"));
    close(a);
    close(h);
    close(slow);
    close(c);
    close(d);
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
    assert_true(mh_log_contains(&srv, "2 evicted"));
}

/* Working clients outlast idle ones: with the slots full of idle connections, a flood of new ones
 * evicts only those, oldest first, and each other. */
static void test_eviction_keeps_working_clients(void **state)
{
    (void)state;
    START("--max-connections", "4",);
    int w1 = mh_connect(srv.port), w2 = mh_connect(srv.port);
    assert_true(served(w1));
    assert_true(served(w2));
    int idle1 = mh_connect(srv.port), idle2 = mh_connect(srv.port);
    mh_sleep_ms(20);
    int fl[50];
    for (int i = 0; i < 50; i++) {
        fl[i] = mh_connect(srv.port);
        assert_true(fl[i] >= 0);
        if (i % 5 == 0) {
            assert_true(served(w1));
            assert_true(served(w2));
        }
    }
    assert_true(closed_within(idle1, 2000));
    assert_true(closed_within(idle2, 2000));
    /* the last two of the flood hold the idle slots; the rest were evicted */
    for (int i = 0; i < 48; i++)
        assert_true(closed_within(fl[i], 2000));
    assert_true(served(w1));
    assert_true(served(w2));
    for (int i = 0; i < 50; i++)
        close(fl[i]);
    close(w1);
    close(w2);
    close(idle1);
    close(idle2);
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
}

static void test_idle_and_byte_timeouts(void **state)
{
    (void)state;
    START("--idle-timeout-ms", "300", "--byte-timeout-ms", "300",);
    uint16_t v;
    int idle = mh_connect(srv.port);
    assert_int_equal(mh_read(idle, 4, 2, 1, &v), 0);
    int slow = mh_connect(srv.port);
    /* a slow sender: one byte every 100 ms of a 12-byte request */
    const uint8_t req[] = {0, 1, 0, 0, 0, 6, 1, 0x04, 0, 0, 0, 1};
    int good = mh_connect(srv.port);
    long worst_us = 0;
    int slow_closed = 0;
    for (int i = 0; i < 12 && !slow_closed; i++) {
        if (send(slow, req + i, 1, MSG_NOSIGNAL) != 1)
            slow_closed = 1;
        for (int k = 0; k < 2; k++) {
            long us = timed_status(good, &v);
            assert_true(us >= 0);
            if (us > worst_us)
                worst_us = us;
            mh_sleep_ms(50);
        }
    }
    assert_true(slow_closed || closed_within(slow, 2000));
    assert_true(closed_within(idle, 2000));
    print_message("  good client while a slow sender was cut off: worst answer %.2f ms\n",
                  worst_us / 1000.0);
    assert_true(worst_us < 1000000);
    assert_true(mh_log_contains(&srv, "byte timeout"));
    assert_true(mh_log_contains(&srv, "idle for 300 ms"));
    close(idle);
    close(slow);
    close(good);
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
}

static void test_fd_setsize(void **state)
{
    (void)state;
    struct rlimit rl;
    getrlimit(RLIMIT_NOFILE, &rl);
    if (rl.rlim_max != RLIM_INFINITY && rl.rlim_max < FD_SETSIZE + 64) {
        print_message("  RLIMIT_NOFILE hard limit %lu: cannot place descriptors past FD_SETSIZE\n",
                      (unsigned long)rl.rlim_max);
        skip();
    }
    if (mh_start_ex(&srv, (const char *const[]){SIM_ARGS, NULL}, 0, 0, 1) != 0)
        fail_msg("server did not start");
    int fd = mh_connect(srv.port);
    assert_true(fd >= 0);
    assert_true(closed_within(fd, 2000));
    close(fd);
    assert_true(mh_log_contains(&srv, "at or past FD_SETSIZE"));
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
}

/* ---- one good client among bad ones ---- */
static void test_good_client_among_bad(void **state)
{
    (void)state;
    START("--max-connections", "8", "--byte-timeout-ms", "400",);
    int good = mh_connect(srv.port);
    uint16_t v;
    assert_int_equal(mh_read(good, 4, 2, 1, &v), 0);
    int flood[40], nflood = 0;
    int garbage = mh_connect(srv.port), slow = mh_connect(srv.port), deaf = mh_connect(srv.port);
    uint32_t x = 12345;
    long worst_us = 0, n = 0;
    for (int round = 0; round < 60; round++) {
        /* garbage: random bytes (often a bad MBAP header: closed, then reconnect) */
        uint8_t junk[64];
        for (size_t i = 0; i < sizeof junk; i++) {
            x = x * 1103515245u + 12345u;
            junk[i] = (uint8_t)(x >> 16);
        }
        if (send(garbage, junk, sizeof junk, MSG_NOSIGNAL | MSG_DONTWAIT) < 0) {
            close(garbage);
            garbage = mh_connect(srv.port);
        }
        /* slowloris: a byte now and then */
        if (send(slow, "\0", 1, MSG_NOSIGNAL | MSG_DONTWAIT) < 0) {
            close(slow);
            slow = mh_connect(srv.port);
        }
        /* a client that sends requests and never reads the answers */
        const uint8_t rq[] = {0, 1, 0, 0, 0, 6, 1, 0x04, 0x0F, 0xA0, 0, 125};
        for (int k = 0; k < 20; k++)
            if (send(deaf, rq, sizeof rq, MSG_NOSIGNAL | MSG_DONTWAIT) < 0) {
                close(deaf);
                deaf = mh_connect(srv.port);
                break;
            }
        /* oversize MBAP on a fresh connection */
        int big = mh_connect(srv.port);
        const uint8_t huge[] = {0, 1, 0, 0, 0xFF, 0xFF, 1, 0x03};
        if (big >= 0) {
            (void)send(big, huge, sizeof huge, MSG_NOSIGNAL);
            close(big);
        }
        /* many connections */
        if (nflood < 40)
            flood[nflood++] = mh_connect(srv.port);
        long us = timed_status(good, &v);
        if (us < 0)
            fail_msg("the good client lost its answer in round %d", round);
        if (us > worst_us)
            worst_us = us;
        n++;
        mh_sleep_ms(10);
    }
    print_message("  good client among garbage, slowloris, deaf, oversize and 40 connections: "
                  "%ld answers, worst %.2f ms\n", n, worst_us / 1000.0);
    assert_true(worst_us < 1000000);
    for (int i = 0; i < nflood; i++)
        if (flood[i] >= 0)
            close(flood[i]);
    close(garbage);
    close(slow);
    close(deaf);
    close(good);
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
}

/* ---- results never tear ---- */
/* Reads result_seq, the header and theta_deg[0..255] over several requests, then result_seq
 * again. Returns 1 for one whole result (bins finite entries, ascending), 0 if result_seq moved,
 * and fails on a torn read that result_seq did not reveal. */
static int read_whole(int fd, uint16_t *seq_out)
{
    uint16_t before, after, hdr[2], w[512];
    if (mh_read(fd, 4, 100, 2, hdr) != 0)
        fail_msg("header read failed");
    before = hdr[0];
    for (unsigned off = 0; off < 512; off += 124) {
        unsigned n = 512 - off < 124 ? 512 - off : 124;
        if (mh_read(fd, 4, (uint16_t)(MB_TABLE_THETA_ADDR + off), (uint16_t)n, w + off) != 0)
            fail_msg("table read failed");
    }
    if (mh_read(fd, 4, 100, 1, &after) != 0)
        fail_msg("seq read failed");
    *seq_out = after;
    if (before != after)
        return 0;
    unsigned bins = hdr[1], finite = 0;
    float last = -1.0f;
    for (unsigned i = 0; i < 256; i++) {
        float t = mh_f32(w + 2 * i);
        if (isfinite(t)) {
            finite++;
            if (t <= last)
                fail_msg("result %u: theta not ascending at bin %u", before, i);
            last = t;
        }
    }
    if (finite != (bins < 256 ? bins : 256))
        fail_msg("result %u torn: %u bins but %u finite angles", before, bins, finite);
    return 1;
}

static void test_no_torn_result(void **state)
{
    (void)state;
    START();
    int ctl = mh_connect(srv.port), rd = mh_connect(srv.port);
    uint16_t v, seq = 0;
    unsigned whole = 0, moved = 0, results = 0;
    /* one exposure (1000 us) a measurement: the results' shape is what is read here, and the
     * worker (nice 10) shares a core with this spinning reader and the server's loop */
    assert_int_equal(mh_write(ctl, 16, 3, (const uint16_t[]){1, 0, 1000}), 0);
    struct mh_deadline end = mh_deadline_ms(60000);
    while (results < 6 && !mh_expired(&end)) {
        assert_int_equal(mh_read(ctl, 4, 10, 1, &v), 0);
        if (!(v & MB_STATUS_BUSY)) {
            /* alternate the bin count: a torn read shows as a wrong number of angles */
            assert_int_equal(mh_write1(ctl, 14, results % 2 ? 128 : 256), 0);
            assert_int_equal(mh_command(ctl, MB_CMD_MEASURE, (uint16_t)(100 + results)), 0);
            results++;
        }
        if (results > 1) {
            if (read_whole(rd, &seq))
                whole++;
            else
                moved++;
        }
    }
    mh_wait_status(ctl, MB_STATUS_DONE | MB_STATUS_FAULT, 30000);
    print_message("  %u results, %u whole reads, %u reads saw result_seq move (re-read)\n",
                  results, whole, moved);
    assert_true(whole >= 5);
    close(ctl);
    close(rd);
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
}

/* ---- latency while measurements run ---- */
static int cmp_long(const void *a, const void *b)
{
    long x = *(const long *)a, y = *(const long *)b;
    return (x > y) - (x < y);
}

/* Other clients meanwhile: each reads the p table, 125 registers a request, as fast as it can. */
#define LOADERS 3
static atomic_int load_stop; /* the clients' threads read it */
static unsigned long load_requests[LOADERS];

static void *loader(void *arg)
{
    unsigned k = (unsigned)(uintptr_t)arg;
    int fd = mh_connect(srv.port);
    uint16_t w[125];
    unsigned off = 0;
    while (fd >= 0 && !atomic_load(&load_stop)) {
        if (mh_read(fd, 4, (uint16_t)(MB_TABLE_P_ADDR + off), 125, w) != 0)
            break;
        off = (off + 125) % 1875;
        load_requests[k]++;
    }
    if (fd >= 0)
        close(fd);
    return NULL;
}

static void report(const char *what, long *us, size_t n)
{
    if (n == 0) {
        print_message("  %-10s no reads\n", what);
        return;
    }
    qsort(us, n, sizeof us[0], cmp_long);
    print_message("  %-10s %6zu reads, median %.3f ms, p99 %.3f ms, max %.3f ms\n", what, n,
                  us[n / 2] / 1000.0, us[n * 99 / 100] / 1000.0, us[n - 1] / 1000.0);
}

/* The probe times one read of input 10-13 (status, error, progress, ack) and files it under the
 * state that answer reports, while measurements follow each other and LOADERS other clients
 * read the result tables. */
static void test_latency_under_load(void **state)
{
    (void)state;
    START();
    int ctl = mh_connect(srv.port), probe = mh_connect(srv.port);
    enum { CAP = 100000 };
    static long lat[MB_STATES][CAP];
    size_t n[MB_STATES] = {0};
    unsigned measurements = 0;
    uint16_t v[4];
    /* idle, nobody else asking */
    for (int i = 0; i < 2000; i++) {
        uint64_t t0 = mh_now_us();
        assert_int_equal(mh_read(probe, 4, 10, 4, v), 0);
        lat[MB_STATE_IDLE][n[MB_STATE_IDLE]++] = (long)(mh_now_us() - t0);
    }
    report("idle", lat[MB_STATE_IDLE], n[MB_STATE_IDLE]);
    n[MB_STATE_IDLE] = 0;
    atomic_store(&load_stop, 0);
    pthread_t th[LOADERS];
    for (unsigned k = 0; k < LOADERS; k++) {
        load_requests[k] = 0;
        assert_int_equal(pthread_create(&th[k], NULL, loader, (void *)(uintptr_t)k), 0);
    }
    /* at least 8 s and two measurements started (the first one finished): on a loaded machine
     * the worker (nice 10) may take longer than 8 s per measurement; 180 s is the hang guard */
    uint64_t t_start = mh_now_ms(), end = t_start + 8000, give_up = t_start + 180000;
    while ((mh_now_ms() < end || measurements < 2) && mh_now_ms() < give_up) {
        assert_int_equal(mh_read(ctl, 4, 10, 1, v), 0);
        if (!(v[0] & MB_STATUS_BUSY)) {
            assert_int_equal(mh_command(ctl, MB_CMD_MEASURE, (uint16_t)measurements), 0);
            measurements++;
        }
        for (int k = 0; k < 50; k++) {
            uint64_t t0 = mh_now_us();
            assert_int_equal(mh_read(probe, 4, 10, 4, v), 0);
            long us = (long)(mh_now_us() - t0);
            unsigned st = v[0] & MB_STATUS_STATE_MASK;
            assert_true(st < MB_STATES);
            if (n[st] < CAP)
                lat[st][n[st]++] = us;
        }
    }
    atomic_store(&load_stop, 1);
    unsigned long loaded = 0;
    for (unsigned k = 0; k < LOADERS; k++) {
        pthread_join(th[k], NULL);
        loaded += load_requests[k];
    }
    double secs = (double)(mh_now_ms() - t_start) / 1000.0;
    mh_wait_status(ctl, MB_STATUS_DONE | MB_STATUS_FAULT, 30000);
    print_message("  under load: %u measurements in %.1f s; %u other clients answered %lu reads of "
                  "125 registers (%.0f/s)\n", measurements, secs, LOADERS, loaded,
                  (double)loaded / secs);
    report("capturing", lat[MB_STATE_CAPTURING], n[MB_STATE_CAPTURING]);
    report("processing", lat[MB_STATE_PROCESSING], n[MB_STATE_PROCESSING]);
    report("done", lat[MB_STATE_DONE], n[MB_STATE_DONE]);
    assert_true(measurements >= 2);
    assert_true(n[MB_STATE_CAPTURING] > 100); /* processing lasts milliseconds: often unseen */
    assert_true(loaded > 1000);
    /* liveness bounds only: a measurement takes over a second; no request may wait for one */
    for (unsigned st = 0; st < MB_STATES; st++)
        if (n[st])
            assert_true(lat[st][n[st] - 1] < 500000);
    close(ctl);
    close(probe);
    assert_int_equal(mh_stop(&srv, SIGTERM), 0);
}

/* ---- stop ---- */
static void test_graceful_stop(void **state)
{
    (void)state;
    START();
    int fd = mh_connect(srv.port);
    uint16_t port = srv.port;
    assert_int_equal(mh_write1(fd, 15, 4), 0);
    assert_int_equal(mh_command(fd, MB_CMD_MEASURE, 1), 0);
    mh_sleep_ms(100);
    assert_int_equal(mh_stop(&srv, SIGTERM), 0); /* during a measurement */
    assert_true(mh_log_contains(&srv, "stopped by SIGTERM: light off, 1 connection closed"));
    assert_true(closed_within(fd, 1000));
    close(fd);
    assert_true(mh_connect(port) < 0); /* the listener is gone */
}

int main(void)
{
    signal(SIGPIPE, SIG_IGN);
    const struct CMUnitTest tests[] = {
        cmocka_unit_test_teardown(test_identity, teardown),
        cmocka_unit_test_teardown(test_exceptions, teardown),
        cmocka_unit_test_teardown(test_commands, teardown),
        cmocka_unit_test_teardown(test_reference, teardown),
        cmocka_unit_test_teardown(test_light_color_and_label, teardown),
        cmocka_unit_test_teardown(test_progress_and_fault_text, teardown),
        cmocka_unit_test_teardown(test_board_reference_file, teardown),
        cmocka_unit_test_teardown(test_read_only, teardown),
        cmocka_unit_test_teardown(test_allowlist, teardown),
        cmocka_unit_test_teardown(test_max_connections, teardown),
        cmocka_unit_test_teardown(test_eviction_keeps_working_clients, teardown),
        cmocka_unit_test_teardown(test_idle_and_byte_timeouts, teardown),
        cmocka_unit_test_teardown(test_fd_setsize, teardown),
        cmocka_unit_test_teardown(test_good_client_among_bad, teardown),
        cmocka_unit_test_teardown(test_no_torn_result, teardown),
        cmocka_unit_test_teardown(test_latency_under_load, teardown),
        cmocka_unit_test_teardown(test_graceful_stop, teardown),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
