/* The Modbus RTU request path (proto/mb_server.c rtu_read, rtu_frames, rtu_timers: framing by
 * function code, CRC, silences): the serial line is a local datagram socket (one write, one
 * frame out), the input is what the master sends, in chunks with silences
 * (tests/fuzz/fuzz_clock.h). Checked: every answer is one RTU frame of at most 256 bytes, from
 * unit 1, with a valid CRC. */
/* posix_openpt, grantpt, unlockpt, ptsname */
#define _XOPEN_SOURCE 600
#include "fuzz/fuzz_modbus.h"
#include "mb_validate.h"

#include <fcntl.h>
#include <stdlib.h>

static struct mb_server srv;

static void check_answer(const uint8_t *b, size_t n)
{
    FUZZ_CHECK(n >= 5 && n <= MB_RTU_ADU_MAX, "answer of %zu bytes", n);
    FUZZ_CHECK(b[0] == 1, "answer from unit %u", b[0]);
    uint16_t crc = mb_crc16(b, n - 2);
    FUZZ_CHECK(b[n - 2] == (crc & 0xFF) && b[n - 1] == (crc >> 8), "bad CRC on a %zu-byte answer", n);
}

FUZZ_TARGET(modbus_rtu)
{
    static int open_;
    static int sp[2] = {-1, -1};
    if (!open_) {
        /* the server opens a pseudo-terminal as its line (libmodbus sets it up), then the
         * harness swaps in its socket */
        int master = posix_openpt(O_RDWR | O_NOCTTY);
        FUZZ_CHECK(master >= 0 && grantpt(master) == 0 && unlockpt(master) == 0, "no pty");
        struct mb_server_config cfg;
        mb_server_config_default(&cfg);
        snprintf(cfg.rtu_device, sizeof cfg.rtu_device, "%s", ptsname(master));
        cfg.rtu_de = MB_DE_NONE;
        cfg.log = fopen("/dev/null", "w");
        struct mb_hooks hooks = {NULL, fm_refresh, NULL, fm_written};
        char err[256];
        FUZZ_CHECK(mb_server_open(&srv, &cfg, &hooks, err, sizeof err) == 0, "%s", err);
        modbus_close(srv.rtu.ctx);
        close(master);
        open_ = 1;
    }
    if (sp[0] >= 0) {
        close(sp[0]);
        close(sp[1]);
    }
    if (socketpair(AF_UNIX, SOCK_SEQPACKET | SOCK_CLOEXEC, 0, sp) != 0) {
        sp[0] = sp[1] = -1;
        srv.rtu.fd = -1;
        return 0;
    }
    fcntl(sp[0], F_SETFL, O_NONBLOCK);
    mb_image_init(&srv.image, 0x000100);
    modbus_set_socket(srv.rtu.ctx, sp[0]);
    srv.rtu.fd = sp[0];
    srv.rtu.have = 0;
    srv.rtu.resync = 0;
    fuzz_clock_advance_ms(100); /* the last input's line fell silent */

    struct fuzz_chunk ch;
    while (fuzz_next_chunk(&data, &size, &ch)) {
        /* one chunk a datagram; the server reads them as a serial line's bursts */
        if (ch.n && send(sp[1], ch.bytes, ch.n, MSG_NOSIGNAL | MSG_DONTWAIT) < 0)
            break;
        for (int k = 0; k < 3; k++) {
            mb_server_step(&srv, 0);
            fm_drain(sp[1], check_answer);
        }
        fuzz_clock_advance_ms(ch.pause_ms);
        mb_server_step(&srv, 0);
        fm_drain(sp[1], check_answer);
        FUZZ_CHECK(srv.rtu.fd == sp[0], "the line was closed");
    }
    fuzz_clock_advance_ms(2000);
    mb_server_step(&srv, 0);
    fm_drain(sp[1], check_answer);
    return 0;
}
