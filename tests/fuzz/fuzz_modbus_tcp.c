/* The Modbus TCP request path (proto/mb_server.c conn_read, mb_validate.c, libmodbus's replies):
 * the input is one connection's byte stream in chunks (tests/fuzz/fuzz_clock.h), then the client
 * stops sending. Checked: every answer is one well-formed MBAP frame, the connection is closed
 * once the stream ends. */
#include "fuzz/fuzz_modbus.h"

static struct mb_server srv;
static uint8_t stream[1 << 16];
static size_t stream_n;

static void collect(const uint8_t *b, size_t n)
{
    if (n > sizeof stream - stream_n)
        n = sizeof stream - stream_n;
    memcpy(stream + stream_n, b, n);
    stream_n += n;
}

static void dump_stream(void)
{
    fprintf(stderr, "fuzz: the server sent %zu bytes:", stream_n);
    for (size_t i = 0; i < stream_n && i < 512; i++)
        fprintf(stderr, "%s%02x", i % 32 ? " " : "\n  ", stream[i]);
    fputc('\n', stderr);
}

/* Every answer: protocol id 0, a length of 2 to 254 that the bytes fill, unit 1 or 255. */
static void check_answers(void)
{
    size_t at = 0;
    if (getenv("FUZZ_VERBOSE"))
        dump_stream();
    while (at < stream_n) {
        FUZZ_CHECK(stream_n - at >= 7, "%zu stray bytes", stream_n - at);
        const uint8_t *h = stream + at;
        unsigned proto = (unsigned)h[2] << 8 | h[3], len = (unsigned)h[4] << 8 | h[5];
        FUZZ_CHECK(proto == 0, "protocol id %u", proto);
        FUZZ_CHECK(len >= 2 && len <= 254, "length %u", len);
        FUZZ_CHECK(stream_n - at >= 6 + (size_t)len, "answer cut short");
        FUZZ_CHECK(h[6] == 1 || h[6] == 255 || (h[7] & 0x80), "unit %u", h[6]);
        at += 6 + (size_t)len;
    }
}

FUZZ_TARGET(modbus_tcp)
{
    static int open_;
    if (!open_) {
        struct mb_server_config cfg;
        mb_server_config_default(&cfg);
        cfg.tcp = 1;
        snprintf(cfg.tcp_host, sizeof cfg.tcp_host, "127.0.0.1");
        cfg.log = fopen("/dev/null", "w");
        struct mb_hooks hooks = {NULL, fm_refresh, NULL, fm_written};
        char err[256];
        FUZZ_CHECK(mb_server_open(&srv, &cfg, &hooks, err, sizeof err) == 0, "%s", err);
        open_ = 1;
    }
    mb_image_init(&srv.image, 0x000100);
    int sp[2];
    if (socketpair(AF_UNIX, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0, sp) != 0)
        return 0;
    struct timespec ts;
    fuzz_clock_gettime(CLOCK_MONOTONIC, &ts);
    struct mb_conn *c = &srv.conns[0];
    FUZZ_CHECK(c->fd < 0 && srv.n_conns == 0, "the last input's connection is still open");
    c->fd = sp[0];
    c->have = c->need = 0;
    c->last_request_ms = (uint64_t)ts.tv_sec * 1000u + (uint64_t)ts.tv_nsec / 1000000u;
    c->frame_start_ms = 0;
    c->requests = 0;
    c->recency = ++srv.events;
    snprintf(c->peer, sizeof c->peer, "fuzz");
    srv.n_conns = 1;
    stream_n = 0;

    struct fuzz_chunk ch;
    while (c->fd >= 0 && fuzz_next_chunk(&data, &size, &ch)) {
        if (ch.n && send(sp[1], ch.bytes, ch.n, MSG_NOSIGNAL | MSG_DONTWAIT) < 0)
            break;
        for (int k = 0; k < 4 && c->fd >= 0; k++) {
            mb_server_step(&srv, 0);
            fm_drain(sp[1], collect);
        }
        fuzz_clock_advance_ms(ch.pause_ms);
        mb_server_step(&srv, 0);
        fm_drain(sp[1], collect);
    }
    /* the client stops sending: whatever is half in is dropped, the connection closed */
    shutdown(sp[1], SHUT_WR);
    for (int k = 0; k < 200 && c->fd >= 0; k++) {
        mb_server_step(&srv, 0);
        fm_drain(sp[1], collect);
    }
    FUZZ_CHECK(c->fd < 0 && srv.n_conns == 0, "connection open after the client hung up");
    close(sp[1]);
    check_answers();
    return 0;
}
