/* The board file (firmware/board.c: every command's --board). */
#include "fuzz/fuzz.h"
#include "board.h"

FUZZ_TARGET(board)
{
    static struct fw_board b;
    char err[512] = "";
    int rc = fw_board_parse((const char *)data, size, "fuzz.conf", &b, err, sizeof err);
    FUZZ_CHECK_REFUSAL(rc, err);
    if (rc == 0) {
        FUZZ_CHECK(b.camera >= 0 && b.camera < FW_CAMERA_KINDS, "camera %d", b.camera);
        FUZZ_CHECK(b.light >= 0 && b.light < FW_LIGHT_KINDS, "light %d", b.light);
        FUZZ_CHECK(b.clock >= 0 && b.clock < FW_CLOCK_KINDS, "clock %d", b.clock);
        FUZZ_CHECK(b.n_exposures <= FW_MAX_EXPOSURES, "%u exposures", b.n_exposures);
        FUZZ_CHECK(memchr(b.name, 0, sizeof b.name) && memchr(b.output_dir, 0, sizeof b.output_dir),
                   "unterminated text");
        pc_settings s;
        fw_board_settings(&b, &s);
    }
    return 0;
}
