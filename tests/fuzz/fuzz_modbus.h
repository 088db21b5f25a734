/* Shared by the Modbus TCP and RTU harnesses: an in-process server (proto/mb_server.c on the
 * fake clock) whose connection, or serial line, is a local socket the harness writes to. */
#ifndef FUZZ_MODBUS_H
#define FUZZ_MODBUS_H

#include "fuzz/fuzz.h"
#include "fuzz/fuzz_clock.h"
#include "mb_server.h"

#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

static void fm_refresh(void *ctx, struct mb_image *img)
{
    (void)ctx;
    (void)img;
}
static void fm_written(void *ctx, struct mb_image *img, const struct mb_request *rq)
{
    (void)ctx;
    (void)img;
    FUZZ_CHECK(rq->write, "written hook for a request that is no write");
}

/* Everything the server has sent on fd so far, handed to check() one recv at a time. */
static void fm_drain(int fd, void (*check)(const uint8_t *b, size_t n))
{
    uint8_t b[4096];
    ssize_t r;
    while ((r = recv(fd, b, sizeof b, MSG_DONTWAIT)) > 0)
        check(b, (size_t)r);
}

#endif
