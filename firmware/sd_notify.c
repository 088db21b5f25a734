/* The notify socket protocol (sd_notify.h). */
#include "sd_notify.h"

#include <errno.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

static struct sockaddr_un notify_addr;
static socklen_t notify_len;

static int parse_u64(const char *s, uint64_t *v)
{
    if (!s || !*s)
        return -1;
    char *end;
    errno = 0;
    unsigned long long x = strtoull(s, &end, 10);
    if (errno || *end || s[0] == '-')
        return -1;
    *v = x;
    return 0;
}

void fw_notify_open(struct fw_notify *n, FILE *log)
{
    memset(n, 0, sizeof *n);
    n->fd = -1;
    const char *path = getenv("NOTIFY_SOCKET");
    if (!path || !*path)
        return;
    size_t len = strlen(path);
    if ((path[0] != '/' && path[0] != '@') || len >= sizeof notify_addr.sun_path) {
        fprintf(log, "phasecam serve: NOTIFY_SOCKET '%s' is not a socket path or @name, expected "
                "what systemd sets for Type=notify; no notifications sent\n", path);
        return;
    }
    memset(&notify_addr, 0, sizeof notify_addr);
    notify_addr.sun_family = AF_UNIX;
    memcpy(notify_addr.sun_path, path, len);
    if (path[0] == '@')
        notify_addr.sun_path[0] = '\0'; /* the abstract namespace */
    notify_len = (socklen_t)(offsetof(struct sockaddr_un, sun_path) + len);
    n->fd = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    if (n->fd < 0) {
        fprintf(log, "phasecam serve: cannot open a socket for NOTIFY_SOCKET: %s; no "
                "notifications sent\n", strerror(errno));
        return;
    }
    uint64_t usec = 0, pid = 0;
    const char *pid_text = getenv("WATCHDOG_PID");
    int ours = !pid_text || (parse_u64(pid_text, &pid) == 0 && pid == (uint64_t)getpid());
    if (ours && parse_u64(getenv("WATCHDOG_USEC"), &usec) == 0 && usec > 0) {
        n->ping_every_ms = usec / 2000u; /* half the watchdog time, as sd_watchdog_enabled(3) says */
        if (n->ping_every_ms == 0)
            n->ping_every_ms = 1;
    }
}

void fw_notify_send(const struct fw_notify *n, const char *msg)
{
    if (n->fd < 0)
        return;
    /* never waits: a receiver that does not read (its queue full) must not stop the loop */
    ssize_t r;
    do
        r = sendto(n->fd, msg, strlen(msg), MSG_NOSIGNAL | MSG_DONTWAIT,
                   (const struct sockaddr *)&notify_addr, notify_len);
    while (r < 0 && errno == EINTR);
}

void fw_notify_tick(struct fw_notify *n, uint64_t now_ms, int healthy)
{
    if (n->fd < 0 || !n->ping_every_ms || !healthy || now_ms < n->next_ping_ms)
        return;
    fw_notify_send(n, "WATCHDOG=1");
    n->next_ping_ms = now_ms + n->ping_every_ms;
}

void fw_notify_close(struct fw_notify *n)
{
    if (n->fd >= 0)
        close(n->fd);
    n->fd = -1;
}
