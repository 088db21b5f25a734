/* proto/'s server in this process, driven turn by turn (mb_server_step) over loopback TCP and a
 * pseudo-terminal of our own:
 *  - no allocation while serving: the whole process's allocator (libmodbus's and the C
 *    library's calls included, by ELF interposition of malloc and friends in this executable)
 *    is counted while the server answers TCP and RTU requests of every kind (reads, writes,
 *    each exception, identity, a hidden second request, a bad MBAP header, new and closed
 *    connections): 0 once every path has run once (first-use buffers, such as a FILE's);
 *  - the RTU framer under noise;
 *  - RS-485 driver enable on a GPIO line, through driver-enable ops that record each switch
 *    with its time (the line itself is hal/gpiod's, tests/test_hw_gpiod_lines.c): up before an
 *    answer is written, down after its time on the wire, TCP answered meanwhile; no switch
 *    without an answer; a failing switch said once, the answers still sent. */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <cmocka.h>
#include "mb_server.h"
#include "testutil.h"

/* ---- the counting allocator ----
 * Not under a sanitizer (SANITIZE=address or thread, tests/sanitize.mk): the sanitizer owns
 * malloc and free, and these would hand the C library's blocks to it; the count is then not
 * taken and its test says so (skipped). */
static volatile int counting;
static volatile unsigned long allocations;
#ifndef PHASECAM_SANITIZED
extern void *__libc_malloc(size_t n);
extern void *__libc_calloc(size_t n, size_t m);
extern void *__libc_realloc(void *p, size_t n);
extern void __libc_free(void *p);

void *malloc(size_t n)
{
    if (counting)
        allocations++;
    return __libc_malloc(n);
}
void *calloc(size_t n, size_t m)
{
    if (counting)
        allocations++;
    return __libc_calloc(n, m);
}
void *realloc(void *p, size_t n)
{
    if (counting)
        allocations++;
    return __libc_realloc(p, n);
}
void free(void *p) { __libc_free(p); }
#endif

/* ---- recording driver-enable ops: each switch, its time, the answer bytes written by then ---- */
static uint64_t mono_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
}

static int rtu_master = -1;
#define MAX_DE_EVENTS 64
static struct { int value; uint64_t us; int readable; } de_events[MAX_DE_EVENTS];
static unsigned n_de_events;
static int de_ctx, de_set_rc;

static int de_record(void *ctx, int transmit)
{
    if (ctx != &de_ctx)
        fail_msg("driver-enable ops called with ctx %p, expected %p", ctx, (void *)&de_ctx);
    int readable = 0;
    if (ioctl(rtu_master, FIONREAD, &readable) != 0)
        readable = -1;
    if (n_de_events < MAX_DE_EVENTS) {
        de_events[n_de_events].value = transmit;
        de_events[n_de_events].readable = readable; /* not yet read by the test */
        de_events[n_de_events++].us = mono_us();
    }
    return de_set_rc;
}

/* ---- an in-process server ---- */
static struct mb_server srv;
static void refresh(void *ctx, struct mb_image *img) { (void)ctx; (void)img; }
static void written(void *ctx, struct mb_image *img, const struct mb_request *rq)
{
    (void)ctx;
    (void)img;
    (void)rq;
}

static int tcp_client(void)
{
    int fd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    assert_true(fd >= 0);
    struct sockaddr_in a;
    memset(&a, 0, sizeof a);
    a.sin_family = AF_INET;
    a.sin_port = htons(mb_server_tcp_port(&srv));
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    assert_int_equal(connect(fd, (struct sockaddr *)&a, sizeof a), 0);
    return fd;
}

/* Turns of the server until fd has `want` bytes to read (or 2 s); the bytes read. */
static size_t answer(int fd, uint8_t *buf, size_t want)
{
    size_t have = 0;
    for (int turn = 0; turn < 2000 && have < want; turn++) {
        assert_int_equal(mb_server_step(&srv, 1), 0);
        ssize_t r = recv(fd, buf + have, 300 - have, MSG_DONTWAIT);
        if (r > 0)
            have += (size_t)r;
        else if (r == 0)
            break;
    }
    return have;
}

static void tcp(int fd, const uint8_t *adu, size_t n, size_t want)
{
    uint8_t buf[300];
    assert_int_equal(send(fd, adu, n, MSG_NOSIGNAL), (ssize_t)n);
    size_t got = answer(fd, buf, want);
    if (got != want)
        fail_msg("answer of %zu bytes, expected %zu (function %02X)", got, want, adu[7]);
}
#define TCP(fd, want, ...) \
    tcp(fd, (const uint8_t[]){__VA_ARGS__}, sizeof((const uint8_t[]){__VA_ARGS__}), want)


static void rtu(const uint8_t *frame, size_t n, size_t want)
{
    uint8_t f[260], buf[300];
    memcpy(f, frame, n);
    uint16_t c = tu_crc16(frame, n);
    f[n] = (uint8_t)(c & 0xFF);
    f[n + 1] = (uint8_t)(c >> 8);
    assert_int_equal(write(rtu_master, f, n + 2), (ssize_t)(n + 2));
    size_t have = 0;
    for (int turn = 0; turn < 2000 && have < want; turn++) {
        assert_int_equal(mb_server_step(&srv, 1), 0);
        ssize_t r = read(rtu_master, buf + have, sizeof buf - have);
        if (r > 0)
            have += (size_t)r;
    }
    if (have != want)
        fail_msg("rtu answer of %zu bytes, expected %zu (function %02X)", have, want, frame[1]);
}
#define RTU(want, ...) \
    rtu((const uint8_t[]){__VA_ARGS__}, sizeof((const uint8_t[]){__VA_ARGS__}), want)

/* One round of every kind of request. */
static void round_of_requests(int fd)
{
    TCP(fd, 9 + 12, 0, 1, 0, 0, 0, 6, 1, 0x04, 0, 0, 0, 6);           /* identity */
    TCP(fd, 9 + 250, 0, 2, 0, 0, 0, 6, 1, 0x04, 0x0F, 0xA0, 0, 125);  /* p[0..61] */
    TCP(fd, 9 + 128, 0, 3, 0, 0, 0, 6, 1, 0x02, 0x03, 0xE8, 0x04, 0); /* valid[0..1023] */
    TCP(fd, 9 + 6, 0, 4, 0, 0, 0, 6, 1, 0x03, 0, 0, 0, 3);            /* command, seq, ack */
    TCP(fd, 12, 0, 5, 0, 0, 0, 6, 1, 0x06, 0, 14, 0, 128);            /* bin_count */
    TCP(fd, 12, 0, 6, 0, 0, 0, 11, 1, 0x10, 0, 10, 0, 2, 4, 0x42, 0x48, 0, 0); /* depth 50 */
    TCP(fd, 9, 0, 7, 0, 0, 0, 6, 1, 0x01, 0, 0, 0, 1);                /* 01 */
    TCP(fd, 9, 0, 8, 0, 0, 0, 6, 1, 0x04, 0, 6, 0, 1);                /* 02 */
    TCP(fd, 9, 0, 9, 0, 0, 0, 6, 1, 0x04, 0, 0, 0, 200);              /* 03 */
    TCP(fd, 9, 0, 10, 0, 0, 0, 6, 1, 0x06, 0, 14, 0, 7);              /* 03, value */
    TCP(fd, 9, 0, 11, 0, 0, 0, 6, 2, 0x04, 0, 0, 0, 1);               /* 0B */
    TCP(fd, 9 + 12, 0, 12, 0, 0, 0, 6, 0xFF, 0x04, 0, 0, 0, 6);       /* unit 255 */
    TCP(fd, 7 + 1 + 1 + 2 + 20, 0, 13, 0, 0, 0, 2, 1, 0x11);          /* report server id */
    TCP(fd, 7 + 7 + 3 * 2 + 8 + 8 + 5, 0, 14, 0, 0, 0, 5, 1, 0x2B, 0x0E, 1, 0); /* device id */
    /* a second request hidden in the MBAP length: one exception, nothing more */
    TCP(fd, 9, 0, 15, 0, 0, 0, 18, 1, 0x03, 0, 0, 0, 1, 0, 16, 0, 0, 0, 6, 1, 0x06, 0, 14, 0, 64);
    /* RTU: a read, an exception, another unit (no answer: checked by the next answer alone) */
    RTU(5 + 12, 1, 0x04, 0, 0, 0, 6);
    RTU(5, 1, 0x07);
    RTU(0, 2, 0x04, 0, 0, 0, 1);
    RTU(5 + 250, 1, 0x04, 0x0F, 0xA0, 0, 125);
    /* a connection that hangs up, one with a bad protocol id */
    int c = tcp_client();
    close(c);
    c = tcp_client();
    const uint8_t bad[] = {0, 1, 0, 1, 0, 6, 1, 0x04, 0, 0, 0, 1};
    assert_int_equal(send(c, bad, sizeof bad, MSG_NOSIGNAL), (ssize_t)sizeof bad);
    uint8_t b[16];
    assert_int_equal(answer(c, b, 1), 0); /* closed, no answer */
    close(c);
    for (int k = 0; k < 5; k++)
        assert_int_equal(mb_server_step(&srv, 1), 0);
}

/* The test's end of a raw pseudo-terminal (rtu_master); the server opens ptsname(rtu_master). */
static void open_rtu_master(void)
{
    rtu_master = posix_openpt(O_RDWR | O_NOCTTY | O_NONBLOCK);
    assert_true(rtu_master >= 0);
    assert_int_equal(grantpt(rtu_master), 0);
    assert_int_equal(unlockpt(rtu_master), 0);
    struct termios t;
    assert_int_equal(tcgetattr(rtu_master, &t), 0);
    cfmakeraw(&t);
    assert_int_equal(tcsetattr(rtu_master, TCSANOW, &t), 0);
}

static void test_no_allocation_while_serving(void **state)
{
    (void)state;
#ifdef PHASECAM_SANITIZED
    print_message("  not run in a sanitizer build: the sanitizer replaces the allocator this test "
                  "counts (the ordinary build runs it)\n");
    skip();
#endif
    open_rtu_master();

    struct mb_server_config cfg;
    mb_server_config_default(&cfg);
    cfg.tcp = 1;
    snprintf(cfg.tcp_host, sizeof cfg.tcp_host, "127.0.0.1");
    cfg.tcp_port = 0;
    snprintf(cfg.rtu_device, sizeof cfg.rtu_device, "%s", ptsname(rtu_master));
    cfg.rtu_parity = 'N';
    cfg.rtu_de = MB_DE_NONE;
    snprintf(cfg.revision, sizeof cfg.revision, "0.1.0");
    cfg.fw_version = 0x000100;
    FILE *log = tmpfile();
    assert_non_null(log);
    cfg.log = log;
    struct mb_hooks hooks = {NULL, refresh, NULL, written};
    char err[256];
    if (mb_server_open(&srv, &cfg, &hooks, err, sizeof err) != 0)
        fail_msg("%s", err);
    int fd = tcp_client();
    round_of_requests(fd); /* every path once: first-use buffers */
    allocations = 0;
    counting = 1;
    for (int i = 0; i < 50; i++)
        round_of_requests(fd);
    counting = 0;
    print_message("  50 rounds of TCP and RTU requests (%u kinds, connections opened and closed): "
                  "%lu allocations\n", 23u, allocations);
    assert_int_equal(allocations, 0);
    /* the counter sees libmodbus's own allocations: a new context, counted */
    counting = 1;
    modbus_t *probe = modbus_new_tcp("127.0.0.1", 502);
    counting = 0;
    assert_non_null(probe);
    modbus_free(probe);
    print_message("  control: modbus_new_tcp counted %lu allocation(s)\n", allocations);
    assert_true(allocations >= 1);
    close(fd);
    mb_server_close(&srv);
    fclose(log);
    close(rtu_master);
    rtu_master = -1;
}

/* ---- RTU framing under noise: random bytes and random well-formed frames on the line; after
 * each burst and a silence, a good request gets exactly its answer ---- */
static uint64_t rng = 0x2545F4914F6CDD1Du;
static uint32_t next_u32(void)
{
    rng ^= rng << 13;
    rng ^= rng >> 7;
    rng ^= rng << 17;
    return (uint32_t)(rng >> 11);
}

static void steps_for(unsigned ms, uint8_t *sink, size_t *have, size_t cap)
{
    struct timespec t0, t;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (;;) {
        assert_int_equal(mb_server_step(&srv, 1), 0);
        ssize_t r = read(rtu_master, sink + *have, cap - *have);
        if (r > 0)
            *have += (size_t)r;
        if (*have == cap)
            *have = 0;
        clock_gettime(CLOCK_MONOTONIC, &t);
        if ((t.tv_sec - t0.tv_sec) * 1000 + (t.tv_nsec - t0.tv_nsec) / 1000000 >= (long)ms)
            return;
    }
}

static void test_rtu_noise(void **state)
{
    (void)state;
    open_rtu_master();
    struct mb_server_config cfg;
    mb_server_config_default(&cfg);
    snprintf(cfg.rtu_device, sizeof cfg.rtu_device, "%s", ptsname(rtu_master));
    cfg.rtu_parity = 'N';
    cfg.rtu_de = MB_DE_NONE;
    snprintf(cfg.revision, sizeof cfg.revision, "0.1.0");
    struct mb_hooks hooks = {NULL, refresh, NULL, written};
    char err[256];
    if (mb_server_open(&srv, &cfg, &hooks, err, sizeof err) != 0)
        fail_msg("%s", err);
    static uint8_t sink[4096];
    unsigned rounds = 150, framed = 0;
    for (unsigned k = 0; k < rounds; k++) {
        uint8_t burst[300];
        size_t n = 1 + next_u32() % 299;
        for (size_t i = 0; i < n; i++)
            burst[i] = (uint8_t)next_u32();
        if (k % 3 == 0 && n > 8) {
            /* a well-formed frame for us somewhere in the burst: any function, any fields */
            size_t at = next_u32() % (n - 8), len = 2 + next_u32() % 6;
            burst[at] = 1;
            uint16_t c = tu_crc16(burst + at, len);
            burst[at + len] = (uint8_t)(c & 0xFF);
            burst[at + len + 1] = (uint8_t)(c >> 8);
            framed++;
        }
        assert_int_equal(write(rtu_master, burst, n), (ssize_t)n);
        size_t have = 0;
        steps_for(30, sink, &have, sizeof sink); /* the silence after it */
        uint8_t good[8] = {1, 0x04, 0, 0, 0, 6};
        uint16_t c = tu_crc16(good, 6);
        good[6] = (uint8_t)(c & 0xFF);
        good[7] = (uint8_t)(c >> 8);
        assert_int_equal(write(rtu_master, good, 8), 8);
        uint8_t r[64];
        size_t got = 0;
        for (int turn = 0; turn < 2000 && got < 17; turn++) {
            assert_int_equal(mb_server_step(&srv, 1), 0);
            ssize_t m = read(rtu_master, r + got, sizeof r - got);
            if (m > 0)
                got += (size_t)m;
        }
        if (got != 17 || r[0] != 1 || r[1] != 4 || r[3] != 0x50 || r[4] != 0x43)
            fail_msg("round %u (%zu bytes of noise): the good request got %zu bytes", k, n, got);
        uint16_t rc = tu_crc16(r, 15);
        assert_true(r[15] == (rc & 0xFF) && r[16] == (rc >> 8));
    }
    print_message("  %u bursts of noise (%u with a well-formed frame inside): every good request "
                  "after the silence answered exactly\n", rounds, framed);
    mb_server_close(&srv);
    close(rtu_master);
    rtu_master = -1;
}

/* A server on rtu_master's pseudo-terminal (and TCP) with GPIO driver enable through de_record. */
static void open_gpio_de_server(FILE *log)
{
    open_rtu_master();
    struct mb_server_config cfg;
    mb_server_config_default(&cfg);
    cfg.tcp = 1;
    snprintf(cfg.tcp_host, sizeof cfg.tcp_host, "127.0.0.1");
    snprintf(cfg.rtu_device, sizeof cfg.rtu_device, "%s", ptsname(rtu_master));
    cfg.rtu_parity = 'N';
    cfg.rtu_baud = 19200;
    cfg.rtu_de = MB_DE_GPIO;
    cfg.rtu_de_gpio_line = 5;
    cfg.rtu_de_ops = (struct mb_de_ops){de_record, &de_ctx};
    snprintf(cfg.revision, sizeof cfg.revision, "0.1.0");
    cfg.log = log;
    struct mb_hooks hooks = {NULL, refresh, NULL, written};
    char err[256];
    n_de_events = 0;
    de_set_rc = 0;
    if (mb_server_open(&srv, &cfg, &hooks, err, sizeof err) != 0)
        fail_msg("%s", err);
    /* the line opened: receive, once */
    assert_int_equal(n_de_events, 1);
    assert_int_equal(de_events[0].value, 0);
}

static void send_rtu(const uint8_t *frame, size_t n)
{
    uint8_t f[260];
    memcpy(f, frame, n);
    uint16_t c = tu_crc16(frame, n);
    f[n] = (uint8_t)(c & 0xFF);
    f[n + 1] = (uint8_t)(c >> 8);
    assert_int_equal(write(rtu_master, f, n + 2), (ssize_t)(n + 2));
}

/* Turns of the server for ms milliseconds, or until `bytes` came on the line and `events`
 * switches were recorded in all (0: no such end); the RTU bytes that came meanwhile. */
static size_t steps_until(unsigned ms, size_t bytes, unsigned events)
{
    uint8_t sink[512];
    size_t have = 0;
    uint64_t end = mono_us() + ms * 1000u;
    while (mono_us() < end && !(events && have >= bytes && n_de_events >= events)) {
        assert_int_equal(mb_server_step(&srv, 1), 0);
        ssize_t r = read(rtu_master, sink, sizeof sink);
        if (r > 0)
            have += (size_t)r;
    }
    return have;
}

static unsigned log_count(FILE *log, const char *needle)
{
    static char text[8192];
    fflush(log);
    rewind(log);
    size_t n = fread(text, 1, sizeof text - 1, log);
    text[n] = '\0';
    fseek(log, 0, SEEK_END);
    unsigned count = 0;
    for (const char *p = text; (p = strstr(p, needle)) != NULL; p += strlen(needle))
        count++;
    return count;
}

/* GPIO driver enable: up before the answer leaves, down after its time on the wire (at 19200
 * 8N1 a character is 521 us: 255 bytes take 133 ms), TCP answered while it is up. */
static void test_rtu_gpio_driver_enable(void **state)
{
    (void)state;
    open_gpio_de_server(NULL);
    int fd = tcp_client();
    for (int round = 0; round < 2; round++) {
        unsigned first = n_de_events;
        send_rtu((const uint8_t[]){1, 0x04, 0x0F, 0xA0, 0, 125}, 6);
        uint8_t r[300];
        size_t have = 0;
        uint64_t t_first = 0, t_tcp = 0;
        int tcp_sent = 0;
        uint64_t end = mono_us() + 2000000u;
        while ((n_de_events == first || de_events[n_de_events - 1].value != 0 || !t_tcp) &&
               mono_us() < end) {
            assert_int_equal(mb_server_step(&srv, 1), 0);
            ssize_t k = read(rtu_master, r + have, sizeof r - have);
            if (k > 0) {
                if (!have)
                    t_first = mono_us();
                have += (size_t)k;
            }
            if (have && !tcp_sent) { /* the line is up now: a TCP client asks */
                const uint8_t rq[] = {0, 1, 0, 0, 0, 6, 1, 0x04, 0, 10, 0, 1};
                assert_int_equal(send(fd, rq, sizeof rq, MSG_NOSIGNAL), (ssize_t)sizeof rq);
                tcp_sent = 1;
            }
            uint8_t b[32];
            if (tcp_sent && !t_tcp && recv(fd, b, sizeof b, MSG_DONTWAIT) == 11)
                t_tcp = mono_us();
        }
        assert_int_equal(have, 255);
        assert_int_equal(n_de_events, first + 2); /* one up, one down: nothing else */
        assert_int_equal(de_events[first].value, 1);
        assert_int_equal(de_events[first + 1].value, 0);
        assert_int_equal(de_events[first].readable, 0); /* up before a byte was written */
        uint64_t on = de_events[first].us, off = de_events[first + 1].us;
        print_message("  gpio driver enable: up %.3f ms before the first byte, held %.1f ms for 255 "
                      "bytes (133.0 ms on the wire at 19200 8N1); a TCP answer %.1f ms before it "
                      "fell\n", (double)(t_first - on) / 1000.0, (double)(off - on) / 1000.0,
                      (double)(off - t_tcp) / 1000.0);
        assert_true(on <= t_first);
        assert_true(off - on >= 255u * 521u);          /* never before the last byte is out */
        assert_true(off - on < 255u * 521u + 100000u); /* and not much after: a sanity bound */
        assert_true(t_tcp > 0 && t_tcp < off);         /* the loop kept serving */
    }
    close(fd);
    mb_server_close(&srv);
    assert_int_equal(de_events[n_de_events - 1].value, 0);
    close(rtu_master);
    rtu_master = -1;
}

/* No answer, no switch; a switch that fails is said once and the answers still go out; closed
 * mid-answer, the line falls; GPIO mode without ops is refused. */
static void test_rtu_gpio_driver_enable_edges(void **state)
{
    (void)state;
    FILE *log = tmpfile();
    assert_non_null(log);
    open_gpio_de_server(log);
    /* another unit's request and a broadcast write: no answer, the line stays down */
    send_rtu((const uint8_t[]){2, 0x04, 0, 0, 0, 1}, 6);
    assert_int_equal(steps_until(30, 0, 0), 0);
    send_rtu((const uint8_t[]){0, 0x06, 0, 14, 0, 128}, 6);
    assert_int_equal(steps_until(30, 0, 0), 0);
    assert_int_equal(n_de_events, 1);
    /* an answer of 17 bytes: up, then down after 17 characters (8.9 ms) */
    send_rtu((const uint8_t[]){1, 0x04, 0, 0, 0, 6}, 6);
    assert_int_equal(steps_until(2000, 17, 3), 17);
    assert_int_equal(n_de_events, 3);
    assert_true(de_events[1].value == 1 && de_events[2].value == 0);
    assert_true(de_events[2].us - de_events[1].us >= 17u * 521u);

    /* the line fails to switch: both answers still whole, said once */
    const char *said = "driver enable gpio:gpiochip0:5: cannot switch the line to transmit "
                       "(Input/output error), expected it to switch; answers still go out";
    de_set_rc = -EIO;
    for (unsigned i = 0; i < 2; i++) {
        send_rtu((const uint8_t[]){1, 0x04, 0, 0, 0, 6}, 6);
        assert_int_equal(steps_until(2000, 17, 5 + 2 * i), 17);
    }
    assert_int_equal(n_de_events, 7);
    assert_int_equal(log_count(log, "cannot switch the line"), 1);
    assert_int_equal(log_count(log, said), 1);
    /* it works again, then fails again: said again */
    de_set_rc = 0;
    send_rtu((const uint8_t[]){1, 0x04, 0, 0, 0, 6}, 6);
    assert_int_equal(steps_until(2000, 17, 9), 17);
    de_set_rc = -EIO;
    send_rtu((const uint8_t[]){1, 0x04, 0, 0, 0, 6}, 6);
    assert_int_equal(steps_until(2000, 17, 11), 17);
    assert_int_equal(log_count(log, said), 2);
    de_set_rc = 0;

    /* closed while an answer is on the wire: the line falls */
    send_rtu((const uint8_t[]){1, 0x04, 0x0F, 0xA0, 0, 125}, 6);
    unsigned before = n_de_events;
    for (int turn = 0; turn < 2000 && n_de_events == before; turn++)
        assert_int_equal(mb_server_step(&srv, 1), 0);
    assert_int_equal(n_de_events, before + 1);
    assert_int_equal(de_events[before].value, 1);
    mb_server_close(&srv);
    assert_int_equal(n_de_events, before + 2);
    assert_int_equal(de_events[before + 1].value, 0);
    close(rtu_master);
    rtu_master = -1;
    fclose(log);

    /* GPIO driver enable without ops: refused, nothing opened */
    open_rtu_master();
    struct mb_server_config cfg;
    mb_server_config_default(&cfg);
    snprintf(cfg.rtu_device, sizeof cfg.rtu_device, "%s", ptsname(rtu_master));
    cfg.rtu_de = MB_DE_GPIO;
    cfg.rtu_de_gpio_line = 5;
    struct mb_hooks hooks = {NULL, refresh, NULL, written};
    char err[256];
    assert_int_equal(mb_server_open(&srv, &cfg, &hooks, err, sizeof err), -EINVAL);
    assert_string_equal(err, "internal: driver enable gpio:gpiochip0:5 has no line to switch, "
                             "expected the caller's rtu_de_ops");
    close(rtu_master);
    rtu_master = -1;
}

/* After each test, also one that failed half way: the server closed (mb_server_close is safe
 * twice; the next test's mb_server_open would drop what it holds), the pseudo-terminal too. */
static int close_all(void **state)
{
    (void)state;
    mb_server_close(&srv);
    if (rtu_master >= 0)
        close(rtu_master);
    rtu_master = -1;
    return 0;
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test_teardown(test_no_allocation_while_serving, close_all),
        cmocka_unit_test_teardown(test_rtu_noise, close_all),
        cmocka_unit_test_teardown(test_rtu_gpio_driver_enable, close_all),
        cmocka_unit_test_teardown(test_rtu_gpio_driver_enable_edges, close_all),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
