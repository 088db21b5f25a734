/* phasecam serve under systemd's Type=notify with a watchdog (board/phasecam.service), with the
 * test as systemd: it holds the notify socket (NOTIFY_SOCKET) and sets WATCHDOG_USEC, starts
 * build/phasecam serve and reads what it sends (sd_notify(3)'s protocol: one datagram per
 * message). Checked: READY=1 once it serves, WATCHDOG=1 pings while its loop turns (and a full
 * socket queue does not block it), none while
 * the process is stopped (SIGSTOP) and again after SIGCONT, STOPPING=1 on SIGTERM; a capture that
 * hangs (a recorded frame that is a FIFO nobody writes) stops the pings, said in the log, and they
 * come back when the capture does. The waits are generous upper bounds, never measured times. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>
#include <sys/un.h>
#include "modbus/harness.h"
#include "regmap.h"

static char dir[64], sock_path[96];
static int sock = -1;

/* The next datagram within wait_ms (wall clock), into msg; 0 if none came. */
static int next_message(char *msg, size_t n, int wait_ms)
{
    struct pollfd p = {sock, POLLIN, 0};
    if (poll(&p, 1, wait_ms) <= 0)
        return 0;
    ssize_t r = recv(sock, msg, n - 1, 0);
    if (r < 0)
        return 0;
    msg[r] = '\0';
    return 1;
}

/* Waits up to wait_ms for a message containing want; the messages before it are dropped. */
static int wait_for(const char *want, int wait_ms)
{
    char msg[256];
    for (int waited = 0; waited < wait_ms; waited += 100)
        if (next_message(msg, sizeof msg, 100) && strstr(msg, want))
            return 1;
    return 0;
}

static void drain(void)
{
    char msg[256];
    while (next_message(msg, sizeof msg, 0))
        ;
}

static void test_ready_pings_and_a_stopped_loop(void **state)
{
    (void)state;
    struct mh_server s;
    const char *args[] = {"--board", MH_BOARD, "--scene", MH_SCENE, NULL};
    assert_int_equal(mh_start(&s, args), 0);
    char msg[256];
    assert_true(next_message(msg, sizeof msg, 20000));
    assert_string_equal(msg, "READY=1\nSTATUS=serving"); /* the first message, once it serves */
    /* WATCHDOG_USEC 200 ms: a ping every 100 ms or so (the loop turns every 100 ms at most) */
    int pings = 0;
    for (int i = 0; i < 5; i++)
        if (next_message(msg, sizeof msg, 5000) && strcmp(msg, "WATCHDOG=1") == 0)
            pings++;
    assert_int_equal(pings, 5);
    /* a receiver that stops reading (its queue full after ten or so) does not stop the loop:
     * it still answers Modbus */
    mh_sleep_ms(2500);
    int fd = mh_connect(s.port);
    assert_true(fd >= 0);
    uint16_t status;
    assert_int_equal(mh_read(fd, 4, 10, 1, &status), 0);
    close(fd);
    drain();
    /* the loop stopped: no ping at all over ten intervals; it turns again: pings again */
    assert_int_equal(kill(s.pid, SIGSTOP), 0);
    mh_sleep_ms(200);
    drain();
    assert_false(next_message(msg, sizeof msg, 1000));
    assert_int_equal(kill(s.pid, SIGCONT), 0);
    assert_true(wait_for("WATCHDOG=1", 5000));
    assert_int_equal(kill(s.pid, SIGTERM), 0);
    assert_true(wait_for("STOPPING=1", 10000));
    assert_int_equal(mh_stop(&s, SIGTERM), 0);
    mh_cleanup(&s);
}

/* A replay board whose frame becomes a FIFO once serve has read the recording: the measurement's
 * second capture blocks in open() as a wedged camera driver would. */
static void test_a_hung_capture_stops_the_pings(void **state)
{
    (void)state;
    static const char pgm_head[] = "P5 4 4 255\n";
    uint8_t pgm[sizeof pgm_head - 1 + 16];
    memcpy(pgm, pgm_head, sizeof pgm_head - 1);
    for (int i = 0; i < 16; i++)
        pgm[sizeof pgm_head - 1 + i] = (uint8_t)(i * 8);
    tu_write_file(dir, "dark.pgm", pgm, sizeof pgm);
    tu_write_file(dir, "frame.pgm", pgm, sizeof pgm);
    const char *index = "dark.pgm off 1000\nframe.pgm on 1000\n";
    tu_write_file(dir, "index.txt", index, strlen(index));
    char board[1024], board_path[128];
    snprintf(board, sizeof board, "name = t\ncamera = replay\ncamera_id = %s\nlight = record\n"
             "clock = system\nsensor_width_px = 4\nsensor_height_px = 4\nbit_depth = 8\n"
             "depth_mm = 50\npixel_mm = 0.05\nexposure_us = 1000\ncapture_timeout_ms = 100\n",
             dir);
    snprintf(board_path, sizeof board_path, "%s", tu_write_file(dir, "b.conf", board, strlen(board)));
    struct mh_server s;
    const char *args[] = {"--board", board_path, NULL};
    assert_int_equal(mh_start(&s, args), 0);
    assert_true(wait_for("READY=1", 20000));
    char fifo[160];
    snprintf(fifo, sizeof fifo, "%s/frame.pgm", dir);
    assert_int_equal(unlink(fifo), 0);
    assert_int_equal(mkfifo(fifo, 0600), 0);
    int fd = mh_connect(s.port);
    assert_true(fd >= 0);
    assert_int_equal(mh_command(fd, MB_CMD_MEASURE, 1), 0);
    /* the pair may take 2 x (100 ms + 1 ms) + 10 s: then the log says so and the pings stop */
    int said = 0;
    for (int waited = 0; waited < 40000 && !said; waited += 200) {
        mh_sleep_ms(200);
        drain();
        said = mh_log_contains(&s, "phasecam serve: a capture has made no progress for ");
    }
    if (!said) {
        mh_dump_log(&s);
        fail_msg("no stall reported");
    }
    assert_true(mh_log_contains(&s, "expected a dark/frame pair within 10 s; the watchdog pings "
                                    "stop (systemd restarts the service)"));
    mh_sleep_ms(200);
    drain();
    char msg[256];
    assert_false(next_message(msg, sizeof msg, 1000)); /* ten intervals, no ping */
    /* the capture comes back: a writer for the FIFO, the frame through it; pings again */
    int w = open(fifo, O_WRONLY);
    assert_true(w >= 0);
    assert_int_equal(write(w, pgm, sizeof pgm), (ssize_t)sizeof pgm);
    close(w);
    assert_true(wait_for("WATCHDOG=1", 10000));
    close(fd);
    assert_int_equal(mh_stop(&s, SIGTERM), 0);
    mh_cleanup(&s);
}

static int setup(void **state)
{
    (void)state;
    if (tu_mkdtemp(dir, sizeof dir, "/tmp/phasecam-service-XXXXXX"))
        return -1;
    snprintf(sock_path, sizeof sock_path, "%s/notify", dir);
    sock = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    struct sockaddr_un a = {0};
    a.sun_family = AF_UNIX;
    snprintf(a.sun_path, sizeof a.sun_path, "%s", sock_path);
    if (sock < 0 || bind(sock, (struct sockaddr *)&a, sizeof a) != 0)
        return -1;
    setenv("NOTIFY_SOCKET", sock_path, 1);
    setenv("WATCHDOG_USEC", "200000", 1);
    unsetenv("WATCHDOG_PID");
    return 0;
}

static int teardown(void **state)
{
    (void)state;
    close(sock);
    unsetenv("NOTIFY_SOCKET");
    unsetenv("WATCHDOG_USEC");
    return tu_rm_rf(dir);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_ready_pings_and_a_stopped_loop),
        cmocka_unit_test(test_a_hung_capture_stops_the_pings),
    };
    return cmocka_run_group_tests_name("hw_service", tests, setup, teardown);
}
