/* The status page's HTTP server on libmicrohttpd (http_server.h). */
#include "http_server.h"

#include <arpa/inet.h>
#include <errno.h>
#include <microhttpd.h>
#include <netinet/in.h>
#include <stdarg.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

_Static_assert(MHD_VERSION >= 0x00097100, "libmicrohttpd 0.9.71 or later (enum MHD_Result)");

static int errf(int rc, char *err, size_t n, const char *fmt, ...)
{
    if (err && n) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(err, n, fmt, ap);
        va_end(ap);
    }
    return rc;
}

void http_server_config_default(struct http_server_config *c)
{
    memset(c, 0, sizeof *c);
    snprintf(c->host, sizeof c->host, "127.0.0.1");
    c->max_connections = HTTP_DEFAULT_CONNECTIONS;
}

/* The allowlist, before libmicrohttpd allocates anything for the connection. */
static enum MHD_Result accept_policy(void *cls, const struct sockaddr *addr, socklen_t len)
{
    const struct http_server *s = cls;
    int ok = 0;
    if (addr->sa_family == AF_INET && len >= (socklen_t)sizeof(struct sockaddr_in))
        ok = mb_allowed(s->cfg.allow, s->cfg.n_allow, AF_INET,
                        (const uint8_t *)&((const struct sockaddr_in *)addr)->sin_addr);
    else if (addr->sa_family == AF_INET6 && len >= (socklen_t)sizeof(struct sockaddr_in6))
        ok = mb_allowed(s->cfg.allow, s->cfg.n_allow, AF_INET6,
                        (const uint8_t *)&((const struct sockaddr_in6 *)addr)->sin6_addr);
    if (!ok && s->cfg.log) {
        char text[INET6_ADDRSTRLEN] = "?";
        if (addr->sa_family == AF_INET)
            inet_ntop(AF_INET, &((const struct sockaddr_in *)addr)->sin_addr, text, sizeof text);
        else if (addr->sa_family == AF_INET6)
            inet_ntop(AF_INET6, &((const struct sockaddr_in6 *)addr)->sin6_addr, text, sizeof text);
        fprintf(s->cfg.log, "phasecam serve: http: refused %s (not in --allow)\n", text);
    }
    return ok ? MHD_YES : MHD_NO;
}

static enum MHD_Result queue(struct MHD_Connection *conn, unsigned status, const char *type,
                             struct MHD_Response *r)
{
    if (!r)
        return MHD_NO; /* out of memory: libmicrohttpd closes the connection */
    MHD_add_response_header(r, MHD_HTTP_HEADER_CONTENT_TYPE, type);
    MHD_add_response_header(r, "X-Content-Type-Options", "nosniff");
    /* no script, no outside fetch, no framing: what the page needs and nothing else */
    MHD_add_response_header(r, "Content-Security-Policy",
                            "default-src 'none'; img-src 'self'; style-src 'unsafe-inline'; "
                            "frame-ancestors 'none'");
    MHD_add_response_header(r, MHD_HTTP_HEADER_CACHE_CONTROL, "no-store");
    enum MHD_Result rc = MHD_queue_response(conn, status, r);
    MHD_destroy_response(r);
    return rc;
}

static enum MHD_Result text_answer(struct MHD_Connection *conn, unsigned status, const char *msg)
{
    struct MHD_Response *r =
        MHD_create_response_from_buffer(strlen(msg), (void *)msg, MHD_RESPMEM_PERSISTENT);
    if (r && status == MHD_HTTP_METHOD_NOT_ALLOWED)
        MHD_add_response_header(r, MHD_HTTP_HEADER_ALLOW, "GET, HEAD");
    return queue(conn, status, "text/plain; charset=utf-8", r);
}

static enum MHD_Result on_request(void *cls, struct MHD_Connection *conn, const char *url,
                                  const char *method, const char *version, const char *upload,
                                  size_t *upload_size, void **req_cls)
{
    (void)version;
    (void)upload;
    struct http_server *s = cls;
    /* read-only: no method with a body, so nothing is ever read past the headers */
    if (strcmp(method, MHD_HTTP_METHOD_GET) && strcmp(method, MHD_HTTP_METHOD_HEAD))
        return text_answer(conn, MHD_HTTP_METHOD_NOT_ALLOWED,
                           "405: this page is read-only, expected GET or HEAD\n");
    if (*upload_size != 0)
        return text_answer(conn, MHD_HTTP_BAD_REQUEST, "400: a GET has no body\n");
    *req_cls = NULL;
    struct http_answer a = {404, "text/plain; charset=utf-8", "404: no such page\n", 0, -1, 0};
    a.len = strlen(a.body);
    s->route(s->ctx, url, &a);
    struct MHD_Response *r;
    if (a.fd >= 0) {
        r = MHD_create_response_from_fd64(a.fd_size, a.fd);
        if (!r)
            close(a.fd);
    } else {
        r = MHD_create_response_from_buffer(a.len, (void *)a.body, MHD_RESPMEM_MUST_COPY);
    }
    return queue(conn, a.status, a.content_type, r);
}

static void log_mhd(void *cls, const char *fmt, va_list ap)
{
    FILE *log = cls;
    if (!log)
        return;
    fputs("phasecam serve: http: ", log);
    vfprintf(log, fmt, ap);
}

int http_server_start(struct http_server *s, const struct http_server_config *c, http_route_fn route,
                      void *ctx, char *err, size_t err_len)
{
    memset(s, 0, sizeof *s);
    s->cfg = *c;
    s->route = route;
    s->ctx = ctx;
    if (c->max_connections < 1 || c->max_connections > HTTP_MAX_CONNECTIONS)
        return errf(-EINVAL, err, err_len, "http: %u connections, expected 1 to %u",
                    c->max_connections, HTTP_MAX_CONNECTIONS);
    struct sockaddr_storage ss;
    memset(&ss, 0, sizeof ss);
    unsigned flags = MHD_USE_INTERNAL_POLLING_THREAD | MHD_USE_POLL | MHD_USE_ERROR_LOG;
    if (strchr(c->host, ':')) {
        struct sockaddr_in6 *a6 = (struct sockaddr_in6 *)&ss;
        a6->sin6_family = AF_INET6;
        a6->sin6_port = htons(c->port);
        if (inet_pton(AF_INET6, c->host, &a6->sin6_addr) != 1)
            return errf(-EINVAL, err, err_len, "http: '%s' is not a numeric IPv6 address", c->host);
        flags |= MHD_USE_IPv6;
    } else {
        struct sockaddr_in *a4 = (struct sockaddr_in *)&ss;
        a4->sin_family = AF_INET;
        a4->sin_port = htons(c->port);
        if (inet_pton(AF_INET, c->host, &a4->sin_addr) != 1)
            return errf(-EINVAL, err, err_len, "http: '%s' is not a numeric IPv4 address", c->host);
    }
    struct MHD_Daemon *d = MHD_start_daemon(
        flags, c->port, accept_policy, s, on_request, s,
        MHD_OPTION_SOCK_ADDR, (struct sockaddr *)&ss,
        MHD_OPTION_CONNECTION_LIMIT, (unsigned)c->max_connections,
        MHD_OPTION_PER_IP_CONNECTION_LIMIT, HTTP_PER_IP_CONNECTIONS,
        MHD_OPTION_CONNECTION_TIMEOUT, HTTP_TIMEOUT_S,
        MHD_OPTION_CONNECTION_MEMORY_LIMIT, (size_t)HTTP_CONNECTION_MEMORY,
        MHD_OPTION_LISTEN_BACKLOG_SIZE, 16u,
        MHD_OPTION_EXTERNAL_LOGGER, log_mhd, (void *)c->log,
        MHD_OPTION_END);
    if (!d)
        return errf(-EADDRINUSE, err, err_len, "http: cannot listen on %s%s%s:%u (in use, or not "
                    "an address of this machine), expected a free port on a local address",
                    flags & MHD_USE_IPv6 ? "[" : "", c->host, flags & MHD_USE_IPv6 ? "]" : "",
                    (unsigned)c->port);
    s->daemon = d;
    s->port = c->port;
    const union MHD_DaemonInfo *info = MHD_get_daemon_info(d, MHD_DAEMON_INFO_BIND_PORT);
    if (info && info->port)
        s->port = info->port;
    return 0;
}

void http_server_stop(struct http_server *s)
{
    if (s->daemon)
        MHD_stop_daemon(s->daemon);
    s->daemon = NULL;
}
