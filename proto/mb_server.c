/* The Modbus server loop (mb_server.h): sockets, framing, limits, identity, dispatch. */
/* accept4() */
#define _GNU_SOURCE
#include "mb_server.h"

#include <arpa/inet.h>
#include <errno.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <stdarg.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/select.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#define RTU_CRC_BYTES 2u

const char *mb_de_name(enum mb_rtu_de de)
{
    switch (de) {
    case MB_DE_AUTO: return "auto";
    case MB_DE_NONE: return "none";
    case MB_DE_RS485: return "rs485";
    case MB_DE_RTS: return "rts";
    case MB_DE_RTS_LOW: return "rts-low";
    case MB_DE_GPIO: return "gpio";
    }
    return "?";
}

void mb_server_config_default(struct mb_server_config *c)
{
    memset(c, 0, sizeof *c);
    c->rtu_baud = MB_RTU_DEFAULT_BAUD;
    c->rtu_parity = 'E';
    c->rtu_stop_bits = 1;
    c->rtu_de = MB_DE_AUTO;
    snprintf(c->rtu_de_gpio_chip, sizeof c->rtu_de_gpio_chip, "gpiochip0");
    c->unit_id = 1;
    c->max_connections = MB_DEFAULT_CONNECTIONS;
    c->idle_timeout_ms = MB_DEFAULT_IDLE_TIMEOUT_MS;
    c->byte_timeout_ms = MB_DEFAULT_BYTE_TIMEOUT_MS;
}

static uint64_t now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000u + (uint64_t)ts.tv_nsec / 1000000u;
}

int mb_errf(int rc, char *err, size_t n, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    if (err && n)
        vsnprintf(err, n, fmt, ap);
    va_end(ap);
    return rc;
}

/* At most MB_LOG_PER_SECOND lines a second: a flood of bad clients must not flood the log. */
static void logf_(struct mb_server *s, const char *fmt, ...)
{
    if (!s->cfg.log)
        return;
    uint64_t sec = now_ms() / 1000u;
    if (sec != s->log_second) {
        if (s->log_suppressed)
            fprintf(s->cfg.log, "phasecam serve: (%u more log lines suppressed)\n",
                    s->log_suppressed);
        s->log_second = sec;
        s->log_count = s->log_suppressed = 0;
    }
    if (s->log_count >= MB_LOG_PER_SECOND) {
        s->log_suppressed++;
        return;
    }
    s->log_count++;
    va_list ap;
    va_start(ap, fmt);
    fputs("phasecam serve: ", s->cfg.log);
    vfprintf(s->cfg.log, fmt, ap);
    fputc('\n', s->cfg.log);
    fflush(s->cfg.log);
    va_end(ap);
}

static uint64_t now_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
}

/* ---- RTU ---- */
/* Driver enable on (transmit) or off (receive), for the modes we switch ourselves. 0 or -errno. */
static int de_set(struct mb_server *s, int transmit)
{
    struct mb_rtu_link *r = &s->rtu;
    if (!r->de_manual || r->fd < 0)
        return 0;
    if (r->de_used == MB_DE_GPIO) {
        int rc = s->cfg.rtu_de_ops.set(s->cfg.rtu_de_ops.ctx, transmit);
        if (rc && !r->de_failing)
            logf_(s, "rtu %s: driver enable gpio:%s:%u: cannot switch the line to %s (%s), "
                  "expected it to switch; answers still go out (said again after it works)",
                  s->cfg.rtu_device, s->cfg.rtu_de_gpio_chip, s->cfg.rtu_de_gpio_line,
                  transmit ? "transmit" : "receive", strerror(rc < 0 ? -rc : rc));
        r->de_failing = rc != 0;
        return rc;
    }
    int level = r->de_used == MB_DE_RTS ? transmit : !transmit;
    int bit = TIOCM_RTS;
    return ioctl(r->fd, level ? TIOCMBIS : TIOCMBIC, &bit) < 0 ? -errno : 0;
}

/* Before an answer goes out on the line. */
static void de_begin(struct mb_server *s)
{
    struct mb_rtu_link *r = &s->rtu;
    if (!r->de_manual || r->de_transmitting)
        return;
    (void)de_set(s, 1);
    r->de_transmitting = 1;
}

/* After `bytes` were handed to the UART: the earliest moment they can all be out. */
static void de_sent(struct mb_rtu_link *r, int bytes)
{
    if (!r->de_transmitting)
        return;
    /* one character of margin, as libmodbus's own RTS path allows */
    uint64_t end = now_us() + (uint64_t)(bytes > 0 ? bytes + 1 : 1) * r->char_us;
    if (end > r->de_off_us)
        r->de_off_us = end;
}

/* From the loop: back to receive once the UART's transmitter is empty. */
static void de_poll(struct mb_server *s, uint64_t t_us)
{
    struct mb_rtu_link *r = &s->rtu;
    if (!r->de_transmitting || t_us < r->de_off_us)
        return;
    unsigned lsr = 0;
    if (r->fd >= 0 && ioctl(r->fd, TIOCSERGETLSR, &lsr) == 0 && !(lsr & TIOCSER_TEMT)) {
        r->de_off_us = t_us + r->char_us / 4u + 1u; /* still shifting out: look again soon */
        return;
    }
    (void)de_set(s, 0);
    r->de_transmitting = 0;
}

static void rtu_close_fd(struct mb_server *s)
{
    struct mb_rtu_link *r = &s->rtu;
    if (r->de_transmitting) {
        (void)de_set(s, 0);
        r->de_transmitting = 0;
    }
    if (r->ctx && r->fd >= 0)
        modbus_close(r->ctx);
    r->fd = -1;
    r->have = 0;
    r->resync = 0;
}

/* Opens the line and sets up driver enable. 0 or -errno. */
static int rtu_connect(struct mb_server *s, char *err, size_t err_len)
{
    struct mb_rtu_link *r = &s->rtu;
    if (modbus_connect(r->ctx) < 0) {
        int e = errno;
        return mb_errf(-e, err, err_len, "RTU: cannot open %s: %s", s->cfg.rtu_device,
                    modbus_strerror(e));
    }
    r->fd = modbus_get_socket(r->ctx);
    if (r->fd >= FD_SETSIZE) {
        rtu_close_fd(s);
        return mb_errf(-EMFILE, err, err_len, "RTU: %s opened as descriptor %d, at or past "
                    "FD_SETSIZE (%d) which libmodbus cannot use", s->cfg.rtu_device, r->fd,
                    FD_SETSIZE);
    }
    int rc = 0;
    switch (s->cfg.rtu_de) {
    case MB_DE_AUTO:
        r->de_used = modbus_rtu_set_serial_mode(r->ctx, MODBUS_RTU_RS485) == 0 ? MB_DE_RS485
                                                                                 : MB_DE_NONE;
        break;
    case MB_DE_RS485:
        if (modbus_rtu_set_serial_mode(r->ctx, MODBUS_RTU_RS485) < 0) {
            int e = errno;
            rc = mb_errf(-e, err, err_len, "RTU: %s has no kernel RS-485 mode (TIOCSRS485: %s), "
                      "expected a UART that supports it, or --rtu-de rts/gpio:LINE/none",
                      s->cfg.rtu_device, strerror(e));
        }
        r->de_used = MB_DE_RS485;
        break;
    case MB_DE_RTS:
    case MB_DE_RTS_LOW: {
        r->de_used = s->cfg.rtu_de;
        r->de_manual = 1;
        r->de_transmitting = 0;
        int e = de_set(s, 0); /* receive */
        r->de_switch_ok = e == 0;
        if (e) /* a pseudo-terminal or an adapter without modem lines: answers still go out */
            logf_(s, "rtu %s: cannot switch RTS (%s): answers are sent, the driver-enable line "
                  "does not move", s->cfg.rtu_device, strerror(-e));
        break;
    }
    case MB_DE_GPIO:
        r->de_used = MB_DE_GPIO;
        r->de_manual = 1;
        r->de_transmitting = 0;
        r->de_switch_ok = 1;
        (void)de_set(s, 0);
        break;
    case MB_DE_NONE:
        r->de_used = MB_DE_NONE;
        break;
    }
    if (rc)
        rtu_close_fd(s);
    return rc;
}

static int rtu_open(struct mb_server *s, char *err, size_t err_len)
{
    struct mb_rtu_link *r = &s->rtu;
    const struct mb_server_config *c = &s->cfg;
    r->ctx = modbus_new_rtu(c->rtu_device, (int)c->rtu_baud, c->rtu_parity, 8, c->rtu_stop_bits);
    if (!r->ctx) {
        int e = errno;
        return mb_errf(-e, err, err_len, "RTU: cannot set up %s at %u baud: %s", c->rtu_device,
                    c->rtu_baud, modbus_strerror(e));
    }
    /* bits per character: start, 8 data, parity, stop */
    unsigned bits = 1 + 8 + (c->rtu_parity == 'N' ? 0 : 1) + (unsigned)c->rtu_stop_bits;
    uint32_t gap = (uint32_t)((3.5 * bits * 1000.0) / c->rtu_baud + 1.0);
    r->gap_ms = gap > MB_RTU_MIN_GAP_MS ? gap : MB_RTU_MIN_GAP_MS;
    r->frame_ms = (uint32_t)((double)MB_RTU_ADU_MAX * bits * 1000.0 / c->rtu_baud) + 1u;
    r->char_us = (uint32_t)((double)bits * 1e6 / c->rtu_baud + 1.0);
    return rtu_connect(s, err, err_len);
}

/* ---- the TCP listener ---- */
static int tcp_listen(struct mb_server *s, char *err, size_t err_len)
{
    struct sockaddr_storage ss;
    socklen_t sl;
    memset(&ss, 0, sizeof ss);
    struct sockaddr_in *a4 = (struct sockaddr_in *)&ss;
    struct sockaddr_in6 *a6 = (struct sockaddr_in6 *)&ss;
    if (inet_pton(AF_INET, s->cfg.tcp_host, &a4->sin_addr) == 1) {
        a4->sin_family = AF_INET;
        a4->sin_port = htons(s->cfg.tcp_port);
        sl = sizeof *a4;
    } else if (inet_pton(AF_INET6, s->cfg.tcp_host, &a6->sin6_addr) == 1) {
        a6->sin6_family = AF_INET6;
        a6->sin6_port = htons(s->cfg.tcp_port);
        sl = sizeof *a6;
    } else {
        return mb_errf(-EINVAL, err, err_len, "TCP: '%s' is not a numeric IPv4 or IPv6 address",
                    s->cfg.tcp_host);
    }
    int fd = socket(ss.ss_family, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
    if (fd < 0) {
        int e = errno;
        return mb_errf(-e, err, err_len, "TCP: socket: %s", strerror(e));
    }
    int one = 1;
    (void)setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    if (bind(fd, (struct sockaddr *)&ss, sl) < 0 || listen(fd, 16) < 0) {
        int e = errno;
        close(fd);
        return mb_errf(-e, err, err_len, "TCP: cannot listen on %s:%u: %s%s", s->cfg.tcp_host,
                    (unsigned)s->cfg.tcp_port, strerror(e),
                    e == EACCES ? " (ports below 1024 need root or CAP_NET_BIND_SERVICE)" : "");
    }
    sl = sizeof ss;
    if (getsockname(fd, (struct sockaddr *)&ss, &sl) == 0)
        s->port = ntohs(ss.ss_family == AF_INET ? a4->sin_port : a6->sin6_port);
    s->listen_fd = fd;
    return 0;
}

int mb_server_open(struct mb_server *s, const struct mb_server_config *cfg,
                   const struct mb_hooks *hooks, char *err, size_t err_len)
{
    memset(s, 0, sizeof *s);
    s->listen_fd = -1;
    s->rtu.fd = -1;
    for (unsigned i = 0; i < MB_MAX_CONNECTIONS; i++)
        s->conns[i].fd = -1;
    if (cfg->unit_id < 1 || cfg->unit_id > 247)
        return mb_errf(-EINVAL, err, err_len, "unit id %u, expected 1 to 247", cfg->unit_id);
    if (cfg->max_connections < 1 || cfg->max_connections > MB_MAX_CONNECTIONS)
        return mb_errf(-EINVAL, err, err_len, "max connections %u, expected 1 to %u",
                    cfg->max_connections, MB_MAX_CONNECTIONS);
    if (cfg->idle_timeout_ms < 1 || cfg->byte_timeout_ms < 1)
        return mb_errf(-EINVAL, err, err_len, "timeouts must be at least 1 ms");
    if (!cfg->tcp && !cfg->rtu_device[0])
        return mb_errf(-EINVAL, err, err_len, "neither TCP nor RTU configured, expected at least one "
                    "(board modbus_tcp, --listen or --rtu)");
    if (!hooks || !hooks->refresh || !hooks->written)
        return mb_errf(-EINVAL, err, err_len, "internal: server hooks missing");
    if (cfg->rtu_device[0] && cfg->rtu_de == MB_DE_GPIO && !cfg->rtu_de_ops.set)
        return mb_errf(-EINVAL, err, err_len, "internal: driver enable gpio:%s:%u has no line to "
                       "switch, expected the caller's rtu_de_ops", cfg->rtu_de_gpio_chip,
                       cfg->rtu_de_gpio_line);
    s->cfg = *cfg;
    s->hooks = *hooks;
    mb_image_init(&s->image, cfg->fw_version);
    s->start_ms = now_ms();

    int rc = 0;
    if (cfg->tcp) {
        s->tcp_ctx = modbus_new_tcp("127.0.0.1", MODBUS_TCP_DEFAULT_PORT);
        if (!s->tcp_ctx)
            rc = mb_errf(-ENOMEM, err, err_len, "TCP: cannot create the libmodbus context");
        if (!rc)
            rc = tcp_listen(s, err, err_len);
    }
    if (!rc && cfg->rtu_device[0])
        rc = rtu_open(s, err, err_len);
    s->open = 1;
    if (rc)
        mb_server_close(s);
    return rc;
}

void mb_server_close(struct mb_server *s)
{
    if (!s->open)
        return;
    for (unsigned i = 0; i < MB_MAX_CONNECTIONS; i++)
        if (s->conns[i].fd >= 0) {
            close(s->conns[i].fd);
            s->conns[i].fd = -1;
        }
    s->n_conns = 0;
    if (s->listen_fd >= 0)
        close(s->listen_fd);
    s->listen_fd = -1;
    if (s->tcp_ctx) {
        modbus_set_socket(s->tcp_ctx, -1); /* the descriptors were ours, and are closed */
        modbus_free(s->tcp_ctx);
        s->tcp_ctx = NULL;
    }
    if (s->rtu.ctx) {
        rtu_close_fd(s);
        modbus_free(s->rtu.ctx);
        s->rtu.ctx = NULL;
    }
    s->open = 0;
}

uint16_t mb_server_tcp_port(const struct mb_server *s) { return s->port; }
struct mb_image *mb_server_image(struct mb_server *s) { return &s->image; }

/* ---- answering ---- */
struct link {
    struct mb_conn *conn;   /* TCP, or NULL for RTU */
};

static void conn_close(struct mb_server *s, struct mb_conn *c, const char *why)
{
    if (c->fd < 0)
        return;
    if (why)
        logf_(s, "tcp %s: closed: %s", c->peer, why);
    close(c->fd);
    c->fd = -1;
    c->have = c->need = 0;
    s->n_conns--;
}

/* Sends a PDU we built ourselves (functions 17 and 43), with the request's header. */
static int send_own(struct mb_server *s, const struct link *l, const uint8_t *adu, uint8_t unit,
                    const uint8_t *pdu, size_t n)
{
    if (!l->conn) {
        uint8_t raw[1 + MB_PDU_MAX];
        raw[0] = unit;
        memcpy(raw + 1, pdu, n);
        de_begin(s);
        int w = modbus_send_raw_request(s->rtu.ctx, raw, (int)(n + 1));
        de_sent(&s->rtu, w);
        return w < 0 ? -EIO : 0;
    }
    uint8_t out[MB_TCP_ADU_MAX];
    out[0] = adu[0];
    out[1] = adu[1];
    out[2] = out[3] = 0;
    out[4] = (uint8_t)((n + 1) >> 8);
    out[5] = (uint8_t)((n + 1) & 0xFF);
    out[6] = unit;
    memcpy(out + 7, pdu, n);
    ssize_t w = send(l->conn->fd, out, 7 + n, MSG_NOSIGNAL | MSG_DONTWAIT);
    return w == (ssize_t)(7 + n) ? 0 : -EIO;
}

static size_t put_text(uint8_t *p, const char *t)
{
    size_t n = strlen(t);
    memcpy(p, t, n);
    return n;
}

static size_t identity_pdu(const struct mb_server *s, const struct mb_request *rq, uint8_t *p)
{
    const char *objects[3] = {MB_ID_VENDOR, MB_ID_PRODUCT_CODE, s->cfg.revision};
    size_t n = 0;
    if (rq->function == MB_FC_REPORT_SERVER_ID) {
        char text[96];
        snprintf(text, sizeof text, "phasecam %s map %d", s->cfg.revision, MB_MAP_VERSION);
        p[n++] = MB_FC_REPORT_SERVER_ID;
        size_t count_at = n++;
        p[n++] = s->cfg.unit_id;
        p[n++] = 0xFF; /* run indicator: on */
        n += put_text(p + n, text);
        p[count_at] = (uint8_t)(n - count_at - 1);
        return n;
    }
    unsigned first = rq->mei_object_id, last = 2;
    if (rq->mei_read_code == 4)
        last = first;
    else if (first > 2)
        first = 0; /* stream access from an unknown object starts over at 0 */
    p[n++] = MB_FC_MEI;
    p[n++] = MB_MEI_DEVICE_ID;
    p[n++] = rq->mei_read_code;
    p[n++] = 0x81; /* basic identification; stream and individual access */
    p[n++] = 0x00; /* no more follows */
    p[n++] = 0x00; /* next object id */
    p[n++] = (uint8_t)(last - first + 1);
    for (unsigned id = first; id <= last; id++) {
        size_t len = strlen(objects[id]);
        if (len > MB_ID_TEXT_MAX)
            len = MB_ID_TEXT_MAX;
        p[n++] = (uint8_t)id;
        p[n++] = (uint8_t)len;
        memcpy(p + n, objects[id], len);
        n += len;
    }
    return n;
}

/* An exception answer, built here: libmodbus's modbus_reply_exception adds 0x80 to the function
 * byte, which turns a request's function 0x80-0xFF into 0x00-0x7F (found by
 * tests/fuzz/fuzz_modbus_tcp.c); the exception's function is the request's with bit 7 set. */
static int reply_exception(struct mb_server *s, const struct link *l, const uint8_t *adu,
                           uint8_t unit, uint8_t function, int ex)
{
    s->stats.exceptions++;
    const uint8_t pdu[2] = {(uint8_t)(function | 0x80u), (uint8_t)ex};
    return send_own(s, l, adu, unit, pdu, sizeof pdu);
}

/* One whole request: adu as received (MBAP or address first, CRC included on RTU). Returns
 * -EIO if the answer could not be sent (the caller closes a TCP connection). */
static int handle(struct mb_server *s, const struct link *l, const uint8_t *adu, size_t adu_len,
                  uint8_t unit, const uint8_t *pdu, size_t pdu_len)
{
    s->stats.requests++;
    int broadcast = !l->conn && unit == 0;
    if (unit != s->cfg.unit_id && !broadcast && !(l->conn && unit == 0xFF)) {
        /* RTU: another device on the bus is asked; TCP: we are no gateway */
        return l->conn ? reply_exception(s, l, adu, unit, pdu[0], MB_EX_GATEWAY_TARGET) : 0;
    }
    struct mb_request rq;
    int ex = mb_check_request(pdu, pdu_len, s->cfg.read_only, &rq);
    if (broadcast && (ex || !rq.write))
        return 0; /* a broadcast is never answered; only valid writes act */
    if (ex)
        return reply_exception(s, l, adu, unit, pdu[0], ex);

    uint64_t now = now_ms();
    mb_image_set_u16(&s->image, MB_R_CONNECTIONS, 0, (uint16_t)s->n_conns);
    mb_image_set_u32(&s->image, MB_R_UPTIME_S, 0, (uint32_t)((now - s->start_ms) / 1000u));
    s->hooks.refresh(s->hooks.ctx, &s->image);
    if (rq.write && s->hooks.check_write) {
        ex = s->hooks.check_write(s->hooks.ctx, &s->image, &rq);
        if (ex)
            return broadcast ? 0 : reply_exception(s, l, adu, unit, pdu[0], ex);
    }
    int rc = 0;
    if (rq.function == MB_FC_REPORT_SERVER_ID || rq.function == MB_FC_MEI) {
        uint8_t out[MB_PDU_MAX];
        rc = send_own(s, l, adu, unit, out, identity_pdu(s, &rq, out));
    } else {
        modbus_t *ctx = l->conn ? s->tcp_ctx : s->rtu.ctx;
        if (l->conn)
            modbus_set_socket(ctx, l->conn->fd);
        else if (!broadcast)
            de_begin(s);
        /* checked above: libmodbus takes its immediate path, never a sleeping one */
        int w = modbus_reply(ctx, adu, (int)adu_len, &s->image.mapping);
        if (!l->conn)
            de_sent(&s->rtu, w);
        rc = w < 0 ? -EIO : 0;
    }
    if (rq.write)
        s->hooks.written(s->hooks.ctx, &s->image, &rq);
    return rc;
}

/* ---- TCP connections ---- */
static void peer_text(const struct sockaddr_storage *ss, char *out, size_t n)
{
    char a[INET6_ADDRSTRLEN] = "?";
    unsigned port = 0;
    if (ss->ss_family == AF_INET) {
        const struct sockaddr_in *v = (const struct sockaddr_in *)ss;
        inet_ntop(AF_INET, &v->sin_addr, a, sizeof a);
        port = ntohs(v->sin_port);
        snprintf(out, n, "%s:%u", a, port);
    } else if (ss->ss_family == AF_INET6) {
        const struct sockaddr_in6 *v = (const struct sockaddr_in6 *)ss;
        inet_ntop(AF_INET6, &v->sin6_addr, a, sizeof a);
        port = ntohs(v->sin6_port);
        snprintf(out, n, "[%s]:%u", a, port);
    } else {
        snprintf(out, n, "?");
    }
}

static int peer_allowed(const struct mb_server *s, const struct sockaddr_storage *ss)
{
    if (ss->ss_family == AF_INET)
        return mb_allowed(s->cfg.allow, s->cfg.n_allow, AF_INET,
                          (const uint8_t *)&((const struct sockaddr_in *)ss)->sin_addr);
    if (ss->ss_family == AF_INET6)
        return mb_allowed(s->cfg.allow, s->cfg.n_allow, AF_INET6,
                          (const uint8_t *)&((const struct sockaddr_in6 *)ss)->sin6_addr);
    return 0;
}

/* The connection that yields to a new client when every slot is taken: the one that has gone
 * longest without an answered request (its accept counts as its last), whatever it is doing
 * now: a half-open connection that never asks, a slow sender with a request half in, a client
 * gone quiet. A connection with a request answered within the idle timeout works and is never
 * evicted: with every slot working, NULL (the newcomer is refused). */
static struct mb_conn *eviction_victim(struct mb_server *s, uint64_t now)
{
    struct mb_conn *best = NULL;
    for (unsigned i = 0; i < MB_MAX_CONNECTIONS; i++) {
        struct mb_conn *c = &s->conns[i];
        if (c->fd < 0)
            continue;
        if (c->requests > 0 && now - c->last_request_ms <= s->cfg.idle_timeout_ms)
            continue; /* working */
        if (!best || c->last_request_ms < best->last_request_ms ||
            (c->last_request_ms == best->last_request_ms && c->recency < best->recency))
            best = c;
    }
    return best;
}

static void accept_some(struct mb_server *s, uint64_t now)
{
    for (unsigned k = 0; k < MB_ACCEPTS_PER_TURN; k++) {
        struct sockaddr_storage ss;
        socklen_t sl = sizeof ss;
        memset(&ss, 0, sizeof ss);
        int fd = accept4(s->listen_fd, (struct sockaddr *)&ss, &sl, SOCK_NONBLOCK | SOCK_CLOEXEC);
        if (fd < 0) {
            if (errno == EMFILE || errno == ENFILE || errno == ENOBUFS || errno == ENOMEM) {
                logf_(s, "tcp: cannot accept: %s; pausing new connections for 100 ms",
                      strerror(errno));
                s->accept_pause_until_ms = now + 100;
            }
            return; /* EAGAIN: no more; anything else: try again next turn */
        }
        char peer[64];
        peer_text(&ss, peer, sizeof peer);
        if (fd >= FD_SETSIZE) {
            /* libmodbus's select() cannot take it: FD_SET would write past the set */
            logf_(s, "tcp %s: refused: descriptor %d is at or past FD_SETSIZE (%d)", peer, fd,
                  FD_SETSIZE);
            close(fd);
            s->stats.refused++;
            continue;
        }
        if (!peer_allowed(s, &ss)) {
            logf_(s, "tcp %s: refused: not in the allowlist", peer);
            close(fd);
            s->stats.refused++;
            continue;
        }
        if (s->n_conns >= s->cfg.max_connections) {
            struct mb_conn *victim = eviction_victim(s, now);
            if (!victim) {
                logf_(s, "tcp %s: refused: all %u connections answered a request within the idle "
                      "timeout (%u ms); working clients are never evicted", peer, s->n_conns,
                      s->cfg.idle_timeout_ms);
                close(fd);
                s->stats.refused++;
                continue;
            }
            s->stats.evicted++;
            conn_close(s, victim, victim->requests ? "evicted for a new client (connection limit "
                       "reached; no request answered for the longest time)"
                       : "evicted for a new client (connection limit reached; no request "
                       "answered since it connected)");
        }
        struct mb_conn *c = NULL;
        for (unsigned i = 0; i < MB_MAX_CONNECTIONS && !c; i++)
            if (s->conns[i].fd < 0)
                c = &s->conns[i];
        int one = 1;
        (void)setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
        c->fd = fd;
        c->have = c->need = 0;
        c->last_request_ms = now;
        c->frame_start_ms = 0;
        c->requests = 0;
        c->recency = ++s->events;
        snprintf(c->peer, sizeof c->peer, "%s", peer);
        s->n_conns++;
        s->stats.accepted++;
    }
}

/* Reads what is there, answers up to MB_FRAMES_PER_TURN whole requests. */
static void conn_read(struct mb_server *s, struct mb_conn *c, uint64_t now)
{
    for (unsigned frames = 0; frames < MB_FRAMES_PER_TURN && c->fd >= 0;) {
        size_t want = c->need ? c->need : MB_TCP_MBAP_BYTES;
        ssize_t r = recv(c->fd, c->buf + c->have, want - c->have, 0);
        if (r == 0) {
            conn_close(s, c, NULL); /* the client hung up */
            return;
        }
        if (r < 0) {
            if (errno == EINTR)
                continue;
            if (errno != EAGAIN && errno != EWOULDBLOCK)
                conn_close(s, c, strerror(errno));
            return;
        }
        if (c->have == 0)
            c->frame_start_ms = now;
        c->have += (size_t)r;
        if (!c->need && c->have == MB_TCP_MBAP_BYTES) {
            size_t adu;
            int rc = mb_mbap_check(c->buf, &adu);
            if (rc) {
                unsigned proto = (unsigned)c->buf[2] << 8 | c->buf[3];
                unsigned len = (unsigned)c->buf[4] << 8 | c->buf[5];
                s->stats.closed_protocol++;
                char why[96];
                if (rc == -EPROTO)
                    snprintf(why, sizeof why, "MBAP protocol id %u, expected 0", proto);
                else
                    snprintf(why, sizeof why, "MBAP length %u, expected 2 to %u", len,
                             1 + MB_PDU_MAX);
                conn_close(s, c, why);
                return;
            }
            c->need = adu;
        }
        if (c->need && c->have == c->need) {
            int rc = handle(s, &(struct link){c}, c->buf, c->have, c->buf[6],
                            c->buf + MB_TCP_MBAP_BYTES, c->have - MB_TCP_MBAP_BYTES);
            c->have = c->need = 0;
            c->last_request_ms = now;
            c->requests++;
            c->recency = ++s->events;
            frames++;
            if (rc)
                conn_close(s, c, "cannot send the answer (client not reading?)");
        }
    }
}

/* ---- RTU reading and framing ---- */
static void rtu_lost(struct mb_server *s, const char *why)
{
    logf_(s, "rtu %s: %s; opening it again every %u ms", s->cfg.rtu_device, why,
          MB_RTU_REOPEN_MS);
    rtu_close_fd(s);
    s->rtu.reopen_ms = now_ms() + MB_RTU_REOPEN_MS;
}

static void rtu_drop(struct mb_rtu_link *r, size_t n)
{
    memmove(r->buf, r->buf + n, r->have - n);
    r->have -= n;
}

/* Whole frames framed by their function code; how many were taken. */
static unsigned rtu_frames(struct mb_server *s)
{
    struct mb_rtu_link *r = &s->rtu;
    unsigned taken = 0;
    while (r->fd >= 0 && !r->resync && r->have >= 2) {
        int plen = mb_pdu_request_length(r->buf + 1, r->have - 1);
        if (plen == 0)
            break; /* need more bytes */
        if (plen < 0)
            break; /* unknown function: wait for silence (rtu_timers) */
        size_t total = 1 + (size_t)plen + RTU_CRC_BYTES;
        if (total > MB_RTU_ADU_MAX) {
            r->resync = 1;
            r->have = 0;
            break;
        }
        if (r->have < total)
            break;
        uint16_t crc = mb_crc16(r->buf, total - RTU_CRC_BYTES);
        if (r->buf[total - 2] != (crc & 0xFF) || r->buf[total - 1] != (crc >> 8)) {
            r->resync = 1; /* not a frame of ours, or noise: drop until the line is silent */
            r->have = 0;
            break;
        }
        uint8_t frame[MB_RTU_ADU_MAX];
        memcpy(frame, r->buf, total);
        rtu_drop(r, total);
        if (handle(s, &(struct link){NULL}, frame, total, frame[0], frame + 1,
                   total - 1 - RTU_CRC_BYTES))
            logf_(s, "rtu %s: cannot send the answer", s->cfg.rtu_device);
        taken++;
    }
    return taken;
}

/* Reads what the line holds; the bytes read. A serial line in raw mode with VMIN = VTIME = 0
 * (libmodbus's setting) answers read() with 0 when it is empty, not with EAGAIN: 0 is "no more
 * now", never end of file. A lost line shows as POLLHUP/POLLERR or an error (EIO). */
static size_t rtu_read(struct mb_server *s, uint64_t now)
{
    struct mb_rtu_link *r = &s->rtu;
    size_t total = 0;
    while (r->fd >= 0) {
        uint8_t tmp[MB_RTU_ADU_MAX];
        ssize_t n = read(r->fd, tmp, sizeof tmp);
        if (n == 0)
            return total;
        if (n < 0) {
            if (errno == EINTR)
                continue;
            if (errno != EAGAIN && errno != EWOULDBLOCK)
                rtu_lost(s, strerror(errno));
            return total;
        }
        total += (size_t)n;
        if ((r->have || r->resync) && now - r->last_ms >= r->gap_ms) {
            /* a silence ends whatever came before it: an incomplete frame is dropped, and
             * these bytes start a new one (the serial line's 3.5-character rule) */
            r->have = 0;
            r->resync = 0;
        }
        r->last_ms = now;
        if (r->resync)
            continue; /* still inside a frame we gave up on */
        if (r->have == 0)
            r->first_ms = now;
        size_t room = sizeof r->buf - r->have;
        if ((size_t)n > room) {
            r->resync = 1;
            r->have = 0;
            continue;
        }
        memcpy(r->buf + r->have, tmp, (size_t)n);
        r->have += (size_t)n;
        /* an answer taken ends the turn: a master that asks again at once (its next request
         * is in before our send returns, as with RTS driver enable) must not keep the loop
         * from the TCP clients */
        if (rtu_frames(s))
            break;
    }
    return total;
}

/* Silence ends a frame we could not frame by length, or a resync; a frame that never
 * completes is dropped. */
static void rtu_timers(struct mb_server *s, uint64_t now)
{
    struct mb_rtu_link *r = &s->rtu;
    if (r->fd < 0) {
        if (r->ctx && now >= r->reopen_ms) {
            char err[256];
            if (rtu_connect(s, err, sizeof err) == 0)
                logf_(s, "rtu %s: open again", s->cfg.rtu_device);
            else
                r->reopen_ms = now + MB_RTU_REOPEN_MS;
        }
        return;
    }
    if (r->resync) {
        if (now - r->last_ms >= r->gap_ms)
            r->resync = 0;
        return;
    }
    if (r->have == 0)
        return;
    if (now - r->last_ms >= r->gap_ms && mb_pdu_request_length(r->buf + 1, r->have - 1) < 0) {
        size_t total = r->have;
        r->have = 0;
        if (total < 4)
            return;
        uint16_t crc = mb_crc16(r->buf, total - RTU_CRC_BYTES);
        if (r->buf[total - 2] == (crc & 0xFF) && r->buf[total - 1] == (crc >> 8))
            (void)handle(s, &(struct link){NULL}, r->buf, total, r->buf[0], r->buf + 1,
                         total - 1 - RTU_CRC_BYTES);
        return;
    }
    if (now - r->first_ms > (uint64_t)s->cfg.byte_timeout_ms + r->frame_ms)
        r->have = 0; /* incomplete: the master gave up on it too */
}

/* ---- the loop ---- */
static void tcp_timers(struct mb_server *s, uint64_t now)
{
    for (unsigned i = 0; i < MB_MAX_CONNECTIONS; i++) {
        struct mb_conn *c = &s->conns[i];
        if (c->fd < 0)
            continue;
        char why[96];
        if (c->have && now - c->frame_start_ms > s->cfg.byte_timeout_ms) {
            snprintf(why, sizeof why, "request incomplete %u ms after its first byte (byte "
                     "timeout)", s->cfg.byte_timeout_ms);
            s->stats.closed_timeout++;
            conn_close(s, c, why);
        } else if (!c->have && now - c->last_request_ms > s->cfg.idle_timeout_ms) {
            snprintf(why, sizeof why, "idle for %u ms", s->cfg.idle_timeout_ms);
            s->stats.closed_timeout++;
            conn_close(s, c, why);
        }
    }
}

int mb_server_step(struct mb_server *s, int max_wait_ms)
{
    struct pollfd pfd[2 + MB_MAX_CONNECTIONS];
    struct mb_conn *who[2 + MB_MAX_CONNECTIONS];
    nfds_t n = 0;
    int listen_at = -1, rtu_at = -1;
    uint64_t now = now_ms();
    if (s->listen_fd >= 0 && now >= s->accept_pause_until_ms) {
        listen_at = (int)n;
        pfd[n++] = (struct pollfd){s->listen_fd, POLLIN, 0};
    }
    if (s->rtu.fd >= 0) {
        rtu_at = (int)n;
        pfd[n++] = (struct pollfd){s->rtu.fd, POLLIN, 0};
    }
    int wait = max_wait_ms;
    for (unsigned i = 0; i < MB_MAX_CONNECTIONS; i++) {
        struct mb_conn *c = &s->conns[i];
        if (c->fd < 0)
            continue;
        who[n] = c;
        pfd[n++] = (struct pollfd){c->fd, POLLIN, 0};
        if (c->have) {
            uint64_t end = c->frame_start_ms + s->cfg.byte_timeout_ms + 1;
            int left = end > now ? (int)(end - now) : 0;
            if (left < wait)
                wait = left;
        }
    }
    if (s->rtu.fd >= 0 && (s->rtu.have || s->rtu.resync)) {
        uint64_t end = s->rtu.last_ms + s->rtu.gap_ms;
        int left = end > now ? (int)(end - now) : 0;
        if (left < wait)
            wait = left;
    }
    if (wait < 0)
        wait = 0;
    struct timespec ts = {wait / 1000, (long)(wait % 1000) * 1000000L};
    if (s->rtu.de_transmitting) {
        /* microseconds matter here: the master may answer soon after our last byte */
        uint64_t t = now_us();
        uint64_t left = s->rtu.de_off_us > t ? s->rtu.de_off_us - t : 0;
        if (left < (uint64_t)wait * 1000u)
            ts = (struct timespec){(time_t)(left / 1000000u), (long)(left % 1000000u) * 1000L};
    }
    int rc = ppoll(pfd, n, &ts, NULL);
    if (rc < 0)
        return errno == EINTR ? 0 : -errno;
    de_poll(s, now_us());
    now = now_ms();
    if (listen_at >= 0 && (pfd[listen_at].revents & POLLIN))
        accept_some(s, now);
    /* first the silence that ended before these bytes came (it may end an unframeable frame) */
    if (s->rtu.ctx)
        rtu_timers(s, now);
    if (rtu_at >= 0 && pfd[rtu_at].revents) {
        short ev = pfd[rtu_at].revents;
        size_t got = (ev & POLLIN) ? rtu_read(s, now) : 0;
        if (!got && s->rtu.fd >= 0 && (ev & (POLLHUP | POLLERR | POLLNVAL)))
            rtu_lost(s, "hung up");
    }
    for (nfds_t i = 0; i < n; i++) {
        if ((int)i == listen_at || (int)i == rtu_at || !pfd[i].revents)
            continue;
        struct mb_conn *c = who[i];
        if (c->fd == pfd[i].fd) /* not closed (and reused) during this turn */
            conn_read(s, c, now);
    }
    tcp_timers(s, now);
    return 0;
}
