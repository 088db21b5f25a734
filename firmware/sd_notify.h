/* systemd's service notifications (sd_notify(3), the notify socket protocol) without libsystemd:
 * one datagram per message ("READY=1", "WATCHDOG=1", "STOPPING=1") to the AF_UNIX socket
 * NOTIFY_SOCKET names (a path, or '@' and a name in the abstract namespace). The watchdog is on
 * when WATCHDOG_USEC is set (and WATCHDOG_PID, if set, is this process): serve pings it every half
 * of that from its loop, while the loop turns and no capture hangs (serve.c). Without
 * NOTIFY_SOCKET every call does nothing. */
#ifndef SD_NOTIFY_H
#define SD_NOTIFY_H

#include <stdint.h>
#include <stdio.h>

struct fw_notify {
    int fd;                    /* -1: off */
    uint64_t ping_every_ms;    /* 0: no watchdog */
    uint64_t next_ping_ms;
};

/* Reads the environment and opens the socket; a NOTIFY_SOCKET that cannot be used is said on
 * log and left off (the service then fails systemd's start timeout, which says why). */
void fw_notify_open(struct fw_notify *n, FILE *log);
void fw_notify_send(const struct fw_notify *n, const char *msg);
/* A watchdog ping when one is due at now_ms; healthy 0 withholds it. */
void fw_notify_tick(struct fw_notify *n, uint64_t now_ms, int healthy);
void fw_notify_close(struct fw_notify *n);

#endif
