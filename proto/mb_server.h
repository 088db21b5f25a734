/* The Modbus server: TCP (several clients) and RTU (one serial line), one thread, poll().
 *
 * libmodbus 3.1.6 is used for what it does right: building the answers to reads and writes
 * (modbus_reply, modbus_reply_exception), the serial line's settings and the UART's kernel
 * RS-485 mode. Everything it gets wrong is ours: framing (TCP by the MBAP length, RTU by the
 * function code and the line's silences, never modbus_receive, which trusts neither), every
 * check before a reply (mb_validate.h), identity (functions 17 and 43/14), RTS driver enable
 * and the timing of a GPIO one (its RTS path sleeps through each frame), descriptors and
 * limits. All memory is in struct mb_server, which the caller owns; libmodbus allocates its two
 * contexts in mb_server_open and nothing after. A GPIO line is the caller's (mb_de_ops). */
#ifndef MB_SERVER_H
#define MB_SERVER_H

#include <modbus.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include "mb_config.h"
#include "mb_image.h"
#include "mb_validate.h"

/* How the RS-485 transceiver's driver-enable line is switched. */
enum mb_rtu_de {
    MB_DE_AUTO = 0,  /* the UART's RS-485 mode (TIOCSRS485) if it has one, else none */
    MB_DE_NONE,      /* RS-232, or a transceiver that switches itself */
    MB_DE_RS485,     /* the UART's RS-485 mode, required */
    MB_DE_RTS,       /* RTS high while sending */
    MB_DE_RTS_LOW,   /* RTS low while sending */
    MB_DE_GPIO       /* a GPIO line high while sending, switched by the caller's mb_de_ops */
};
/* RTS and GPIO are switched by the server, not by libmodbus (whose RTS path sleeps for the
 * whole frame inside the send, which stalls every TCP client): on just before an answer is
 * written, off from the loop's timer once the answer's time on the wire has passed and the
 * UART reports its transmitter empty (TIOCSERGETLSR, where the driver has it). */
const char *mb_de_name(enum mb_rtu_de de);

/* MB_DE_GPIO's line: set(ctx, 1) just before an RTU answer is written, 0 once it is off the wire;
 * server's thread; no allocation, no blocking past the GPIO write; -errno: logged, answer sent. */
struct mb_de_ops {
    int (*set)(void *ctx, int transmit);  /* 0 or -errno */
    void *ctx;
};

struct mb_allow_entry {
    int family;              /* AF_INET or AF_INET6 */
    uint8_t addr[16];
    unsigned prefix_bits;
};

struct mb_server_config {
    int tcp;                          /* 1: listen on tcp_host:tcp_port */
    char tcp_host[64];                /* numeric IPv4 or IPv6 address */
    uint16_t tcp_port;                /* 0: any free port (mb_server_tcp_port says which) */
    char rtu_device[256];             /* "": no RTU */
    uint32_t rtu_baud;
    char rtu_parity;                  /* 'N', 'E' or 'O' */
    int rtu_stop_bits;                /* 1 or 2 */
    enum mb_rtu_de rtu_de;
    char rtu_de_gpio_chip[64];        /* MB_DE_GPIO: the caller opens this chip's line */
    uint32_t rtu_de_gpio_line;
    struct mb_de_ops rtu_de_ops;      /* MB_DE_GPIO: required */
    uint8_t unit_id;                  /* 1..247 */
    int read_only;                    /* 1: every write answers 02 */
    uint32_t max_connections;         /* 1..MB_MAX_CONNECTIONS */
    uint32_t idle_timeout_ms;         /* a connection without a request this long is closed */
    uint32_t byte_timeout_ms;         /* a request must be whole this long after its first byte */
    struct mb_allow_entry allow[MB_MAX_ALLOW];
    unsigned n_allow;                 /* 0: any client address */
    char revision[MB_ID_TEXT_MAX];    /* MajorMinorRevision, the firmware's version text */
    uint32_t fw_version;              /* major << 16 | minor << 8 | patch */
    FILE *log;                        /* connection events and refusals; NULL: silent */
};

/* Defaults: no TCP, no RTU, unit 1, the MB_DEFAULT_* limits, 19200 8E1 with DE auto. */
void mb_server_config_default(struct mb_server_config *c);

/* The firmware's side: called in the server's thread, between two requests. */
struct mb_hooks {
    void *ctx;
    /* Before a request is answered: bring the image up to date (status, result). */
    void (*refresh)(void *ctx, struct mb_image *img);
    /* A write the map accepts, before anything is written: 0, or the exception to answer
     * instead (MB_EX_BUSY for a command the state does not allow). May be NULL. */
    int (*check_write)(void *ctx, const struct mb_image *img, const struct mb_request *rq);
    /* After a write is in the image (and answered): take commands, latch nothing else. */
    void (*written)(void *ctx, struct mb_image *img, const struct mb_request *rq);
};

struct mb_conn {
    int fd;                           /* -1: free slot */
    uint8_t buf[MB_TCP_ADU_MAX];
    size_t have, need;                /* need 0: the MBAP header is not in yet */
    uint64_t frame_start_ms;
    uint64_t last_request_ms;         /* its last answered request, or its accept */
    uint64_t requests;                /* answered on this connection */
    uint64_t recency;                 /* the server's event count at its last request/accept */
    char peer[64];
};

struct mb_rtu_link {
    modbus_t *ctx;
    int fd;                           /* -1: closed (lost, opened again later) */
    uint8_t buf[MB_RTU_ADU_MAX];
    size_t have;
    int resync;                       /* dropping bytes until the line falls silent */
    uint64_t first_ms, last_ms, reopen_ms;
    uint32_t gap_ms, frame_ms;        /* silence that ends a frame; longest frame on the wire */
    enum mb_rtu_de de_used;
    int de_manual;                    /* RTS or GPIO, switched by us */
    int de_transmitting;              /* the line is enabled for an answer now */
    int de_switch_ok;                 /* 0: the device refused the RTS ioctl (said at open) */
    int de_failing;                   /* the GPIO ops' last set failed (said once) */
    uint64_t de_off_us;               /* when to check whether the answer is out */
    uint32_t char_us;                 /* one character on the wire */
};

struct mb_server_stats {
    uint64_t requests, exceptions, accepted, refused, evicted, closed_timeout, closed_protocol;
};

struct mb_server {
    struct mb_server_config cfg;
    struct mb_hooks hooks;
    struct mb_image image;
    modbus_t *tcp_ctx;
    int listen_fd;
    uint16_t port;
    uint64_t accept_pause_until_ms;   /* out of descriptors: stop accepting for a moment */
    struct mb_conn conns[MB_MAX_CONNECTIONS];
    unsigned n_conns;
    struct mb_rtu_link rtu;
    uint64_t start_ms;
    struct mb_server_stats stats;
    uint64_t events;                  /* orders connections by recency (ms ties) */
    uint64_t log_second;
    unsigned log_count, log_suppressed;
    int open;
};

/* Listens, opens the serial line, fills the identity registers. 0 or -errno with "what, why,
 * expected" in err; on error nothing stays open. */
int mb_server_open(struct mb_server *s, const struct mb_server_config *cfg,
                   const struct mb_hooks *hooks, char *err, size_t err_len);
/* One turn: waits at most max_wait_ms for traffic, answers what came, enforces the limits.
 * 0, or -errno if poll itself fails (EINTR is 0: the caller checks its stop flag). */
int mb_server_step(struct mb_server *s, int max_wait_ms);
/* Closes every connection, the listener and the serial line. Safe twice. */
void mb_server_close(struct mb_server *s);

uint16_t mb_server_tcp_port(const struct mb_server *s);
struct mb_image *mb_server_image(struct mb_server *s);

/* ---- parsing of the settings above (flags, board keys): 0, or -EINVAL with a message ---- */
/* "ADDR:PORT" with a numeric IPv4 address or [IPv6]; port 1..65535, or 0 if allow_zero. */
int mb_parse_host_port(const char *v, int allow_zero, char host[64], uint16_t *port, char *err,
                       size_t err_len);
/* "CIDR[,CIDR...]": 10.0.0.0/8, 192.168.1.20, ::1, fd00::/8 */
int mb_parse_allowlist(const char *v, struct mb_allow_entry *out, unsigned *n, char *err,
                       size_t err_len);
/* auto, none, rs485, rts, rts-low, gpio:LINE or gpio:CHIP:LINE (default chip gpiochip0) */
int mb_parse_de(const char *v, struct mb_server_config *c, char *err, size_t err_len);
/* 1200 .. 230400, a standard rate */
int mb_parse_baud(const char *v, uint32_t *baud, char *err, size_t err_len);
/* none, even, odd (or N, E, O) */
int mb_parse_parity(const char *v, char *parity, char *err, size_t err_len);
/* Is this client address in the list? (IPv4-mapped IPv6 addresses count as IPv4.) */
int mb_allowed(const struct mb_allow_entry *list, unsigned n, int family, const uint8_t *addr);

/* proto's error path: the message into err (when given), then rc. */
int mb_errf(int rc, char *err, size_t n, const char *fmt, ...) __attribute__((format(printf, 4, 5)));

#endif
