/* The status page's HTTP server: read-only (GET and HEAD), on libmicrohttpd 0.9.75 (Debian 12)
 * with its own thread, limits and the Modbus server's allowlist. The pages are the caller's
 * (http_route_fn, called in the server's thread, one request at a time).
 *
 * What libmicrohttpd allocates (it has no way to take caller memory): at start its daemon and
 * its thread; per connection, its connection record and one memory pool of at most
 * HTTP_CONNECTION_MEMORY bytes that holds the request line and headers (a request larger than
 * it is answered 431 or 414 and closed); per answer, a response record and, for a page built in
 * memory, a copy of its body (freed when it is sent). At most max_connections are open at once,
 * so the memory in use is bounded by max_connections times (pool + largest page). */
#ifndef HTTP_SERVER_H
#define HTTP_SERVER_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include "mb_server.h"

#define HTTP_DEFAULT_CONNECTIONS 8u
#define HTTP_MAX_CONNECTIONS 64u
#define HTTP_PER_IP_CONNECTIONS 4u
/* A connection idle (or a request unfinished) this long is closed. */
#define HTTP_TIMEOUT_S 10u
/* Request line and headers of one request, at most (libmicrohttpd's per-connection pool). */
#define HTTP_CONNECTION_MEMORY 16384u

struct http_server_config {
    char host[64];                    /* numeric IPv4 or IPv6 address */
    uint16_t port;                    /* 0: any free port (http_server_port says which) */
    unsigned max_connections;         /* 1..HTTP_MAX_CONNECTIONS */
    struct mb_allow_entry allow[MB_MAX_ALLOW];
    unsigned n_allow;                 /* 0: any client address */
    FILE *log;                        /* refusals and libmicrohttpd's errors; NULL: silent */
};

/* Defaults: 127.0.0.1, port 0, HTTP_DEFAULT_CONNECTIONS, any client. */
void http_server_config_default(struct http_server_config *c);

/* One answer. Either body/len (copied), or fd (a file the server sends and closes) with its
 * size; status 200, 404, ... and the Content-Type. */
struct http_answer {
    unsigned status;
    const char *content_type;
    const char *body;
    size_t len;
    int fd;                           /* -1: body */
    uint64_t fd_size;
};
/* path: the request's path (no query), as sent; fill a. */
typedef void (*http_route_fn)(void *ctx, const char *path, struct http_answer *a);

struct http_server {
    void *daemon;                     /* struct MHD_Daemon */
    struct http_server_config cfg;
    http_route_fn route;
    void *ctx;
    uint16_t port;
};

/* Listens and starts the server's thread. 0, or -errno with err naming the address and why. */
int http_server_start(struct http_server *s, const struct http_server_config *c, http_route_fn route,
                      void *ctx, char *err, size_t err_len);
/* Stops the thread, closes every connection and the listener. Safe on a server never started. */
void http_server_stop(struct http_server *s);

#endif
