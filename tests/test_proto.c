/* proto/ without sockets: the map's consistency, the generated files against the table, ABCD
 * packing against hand-computed IEEE-754 words, every exception of the validator, the framing
 * lengths, the CRC against the specification's example, the parsers, and a fuzz that checks
 * that libmodbus answers every request we let through without an exception of its own (so it
 * never takes its sleeping error paths). */
#include <errno.h>
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>
#include <arpa/inet.h>
#include <cmocka.h>

#include "mb_image.h"
#include "mb_server.h"
#include "mb_validate.h"
#include "pc_limits.h"
#include "regmap.h"

static char err[512];

/* ---- the map ---- */
static void test_map_consistent(void **state)
{
    (void)state;
    for (size_t i = 0; i < MB_R_COUNT; i++) {
        const struct mb_reg *r = &mb_regs[i];
        assert_non_null(r->name);
        assert_non_null(r->description);
        assert_true(r->elements >= 1);
        for (size_t j = 0; j < i; j++)
            if (!strcmp(mb_regs[j].name, r->name))
                fail_msg("name %s twice", r->name);
        /* ordered by table and address, never overlapping */
        if (i > 0 && mb_regs[i - 1].table == r->table)
            assert_true(mb_regs[i - 1].address + mb_reg_span(&mb_regs[i - 1]) <= r->address);
        /* each table's entries together: a table seen before does not come back */
        for (size_t j = 0; i > 0 && j + 1 < i; j++)
            if (mb_regs[j].table == r->table && mb_regs[j + 1].table != r->table)
                fail_msg("%s: its table appears twice in the list", r->name);
        /* bits only in the discrete table, registers never there */
        assert_true((r->type == MB_BIT) == (r->table == MB_DISCRETE));
        assert_true(r->table != MB_COIL);
        if (r->access == MB_RW)
            assert_true(r->table == MB_HOLDING);
        if (r->check == MB_CHECK_RANGE)
            assert_true(r->min <= r->max && r->access == MB_RW);
        assert_ptr_equal(mb_reg_at(r->table, r->address), r);
        assert_ptr_equal(mb_reg_at(r->table, r->address + mb_reg_span(r) - 1), r);
    }
    assert_int_equal(mb_table_end(MB_DISCRETE), MB_IMAGE_DISCRETE);
    assert_int_equal(mb_table_end(MB_INPUT), MB_IMAGE_INPUT);
    assert_int_equal(mb_table_end(MB_HOLDING), MB_IMAGE_HOLDING);
    assert_int_equal(mb_table_end(MB_COIL), 0);
    /* the names are all there */
    const char *need[] = {"magic", "map_version", "fw_version", "status", "error_code",
                          "progress_pct", "command", "command_seq", "command_ack", "result_seq",
                          "bins", "hg_g", "st_per_mm", "theta_deg", "p", "p_err", "valid",
                          "depth_mm", "pixel_mm", "bin_count", "exposure_count", "exposures_us",
                          "frames_averaged"};
    for (size_t k = 0; k < sizeof need / sizeof need[0]; k++) {
        int found = 0;
        for (size_t i = 0; i < MB_R_COUNT; i++)
            found |= !strcmp(mb_regs[i].name, need[k]);
        if (!found)
            fail_msg("register %s missing", need[k]);
    }
    const char *cmds[] = {"measure", "capture_reference", "abort", "reset"};
    for (size_t k = 0; k < 4; k++) {
        int found = 0;
        for (size_t i = 0; i < mb_command_count; i++)
            found |= !strcmp(mb_commands[i].name, cmds[k]);
        assert_true(found);
    }
    assert_int_equal(mb_reference(MB_HOLDING, 0), 400001);
    assert_int_equal(mb_reference(MB_INPUT, 4000), 304001);
}

/* The committed files are what the table generates (`make regmap` after a change). */
static void expect_generated(const char *path, int (*fn)(FILE *))
{
    char *mem = NULL;
    size_t len = 0;
    FILE *m = open_memstream(&mem, &len);
    assert_non_null(m);
    assert_int_equal(fn(m), 0);
    fclose(m);
    FILE *f = fopen(path, "rb");
    if (!f)
        fail_msg("%s missing: run make regmap", path);
    char *disk = malloc(len + 2);
    size_t got = fread(disk, 1, len + 1, f);
    fclose(f);
    if (got != len || memcmp(disk, mem, len) != 0)
        fail_msg("%s is stale (%zu bytes on disk, %zu generated): run make regmap", path, got, len);
    free(disk);
    free(mem);
}

static void test_generated_files_current(void **state)
{
    (void)state;
    expect_generated("proto/registers.csv", mb_write_registers_csv);
    expect_generated("proto/commands.csv", mb_write_commands_csv);
    expect_generated("proto/REGISTERS.md", mb_write_registers_md);
}

/* ---- packing ---- */
static void test_abcd_packing(void **state)
{
    (void)state;
    uint16_t w[2];
    /* IEEE-754 binary32 by hand: 1.0 = 0x3F800000, -2.5 = 0xC0200000, 0.05 = 0x3D4CCCCD */
    mb_pack_f32(1.0f, w);
    assert_true(w[0] == 0x3F80 && w[1] == 0x0000);
    mb_pack_f32(-2.5f, w);
    assert_true(w[0] == 0xC020 && w[1] == 0x0000);
    mb_pack_f32(0.05f, w);
    assert_true(w[0] == 0x3D4C && w[1] == 0xCCCD);
    assert_true(mb_unpack_f32(w) == 0.05f);
    mb_pack_f32(NAN, w);
    assert_true(w[0] == 0x7FC0 && w[1] == 0x0000);
    mb_pack_u32(0x5043414Du, w);
    assert_true(w[0] == 0x5043 && w[1] == 0x414D);
    assert_int_equal(mb_unpack_u32(w), 0x5043414Du);
    /* libmodbus 3.1.6's modbus_set_float_abcd puts BADC here on little-endian hosts */
    uint16_t lib[2];
    modbus_set_float_abcd(0.05f, lib);
    print_message("  0.05f: ours %04X %04X, libmodbus 3.1.6 'abcd' %04X %04X\n", 0x3D4C, 0xCCCD,
                  lib[0], lib[1]);
}

static struct mb_image img;

static void test_image_result(void **state)
{
    (void)state;
    static pc_result r;
    memset(&r, 0, sizeof r);
    r.bins = 3;
    for (int i = 0; i < 3; i++) {
        r.theta_deg[i] = 1.0 + i;
        r.p[i] = 10.0 * (i + 1);
        r.p_err[i] = 0.5;
        r.valid[i] = i != 1;
        r.flags[i] = (uint16_t)(i == 1 ? PC_FLAG_LOW_SNR : 0);
    }
    r.n_valid = 2;
    r.fit.ok = 1;
    r.fit.g = 0.9;
    r.center.found = 1;
    r.center.x_px = 1014.25;
    r.st_measured = 0;
    mb_image_init(&img, 0x000100);
    assert_int_equal(mb_image_get_u32(&img, MB_R_MAGIC, 0), MB_MAGIC);
    assert_true(isnan(mb_image_get_f32(&img, MB_R_P, 0)));
    struct mb_result_meta m = {7, 1, 812, 1, 0};
    mb_image_put_result(&img, &r, &m);
    assert_int_equal(mb_image_get_u16(&img, MB_R_RESULT_SEQ, 0), 7);
    assert_int_equal(mb_image_get_u16(&img, MB_R_BINS, 0), 3);
    assert_true(mb_image_get_f32(&img, MB_R_P, 2) == 30.0f);
    assert_true(mb_image_get_f32(&img, MB_R_HG_G, 0) == 0.9f);
    assert_true(isnan(mb_image_get_f32(&img, MB_R_ST_PER_MM, 0)));
    assert_true(isnan(mb_image_get_f32(&img, MB_R_P, 3)));
    assert_true(isnan(mb_image_get_f32(&img, MB_R_THETA_DEG, MB_MAX_BINS - 1)));
    assert_int_equal(mb_image_get_bit(&img, MB_R_VALID, 0), 1);
    assert_int_equal(mb_image_get_bit(&img, MB_R_VALID, 1), 0);
    assert_int_equal(mb_image_get_u16(&img, MB_R_FLAGS, 1), PC_FLAG_LOW_SNR);
    uint16_t info = mb_image_get_u16(&img, MB_R_RESULT_INFO, 0);
    assert_true((info & MB_RESULT_FIT_OK) && (info & MB_RESULT_REFERENCE_USED));
    assert_false(info & MB_RESULT_ST_KNOWN);
    /* the registers on the wire: p[2] = 30.0f = 0x41F00000 at input 4004..4005 */
    assert_true(img.input[MB_TABLE_P_ADDR + 4] == 0x41F0 && img.input[MB_TABLE_P_ADDR + 5] == 0);
    r.st_measured = 1;
    r.st_per_mm = 0.0045;
    mb_image_put_result(&img, &r, &m);
    assert_true(mb_image_get_f32(&img, MB_R_ST_PER_MM, 0) == 0.0045f);
    mb_image_put_status(&img, MB_STATE_PROCESSING, MB_STATUS_RESULT_VALID, 0, 140, 9);
    uint16_t st = mb_image_get_u16(&img, MB_R_STATUS, 0);
    assert_int_equal(st & MB_STATUS_STATE_MASK, MB_STATE_PROCESSING);
    assert_true((st & MB_STATUS_BUSY) && (st & MB_STATUS_RESULT_VALID) && !(st & MB_STATUS_DONE));
    assert_int_equal(mb_image_get_u16(&img, MB_R_PROGRESS_PCT, 0), 100);
    assert_int_equal(mb_image_get_bit(&img, MB_R_BUSY, 0), 1);
    assert_int_equal(mb_image_get_u16(&img, MB_R_COMMAND_ACK_H, 0), 9);
}

/* ---- validation ---- */
static int check(const uint8_t *pdu, size_t n) { struct mb_request rq; return mb_check_request(pdu, n, 0, &rq); }
#define CHECK(...) check((const uint8_t[]){__VA_ARGS__}, sizeof((const uint8_t[]){__VA_ARGS__}))
#define CHECK_RO(...) mb_check_request((const uint8_t[]){__VA_ARGS__}, \
                                       sizeof((const uint8_t[]){__VA_ARGS__}), 1, &rq)

/* ASCII blocks: set then get gives the text back (cut at the block), high byte first on the
 * wire; a character after a NUL is found at its byte. */
static void test_image_text(void **state)
{
    (void)state;
    static struct mb_image img;
    mb_image_init(&img, 0);
    char out[MB_LABEL_CHARS + 1];
    mb_image_set_text(&img, MB_R_LABEL, "Milk 2%");
    assert_int_equal(img.holding[MB_LABEL_ADDR], ('M' << 8) | 'i');
    assert_int_equal(img.holding[MB_LABEL_ADDR + 3], '%' << 8);
    assert_int_equal(mb_image_get_text(&img, MB_R_LABEL, out, sizeof out), 7);
    assert_string_equal(out, "Milk 2%");
    char longer[100];
    memset(longer, 'x', sizeof longer - 1);
    longer[sizeof longer - 1] = '\0';
    mb_image_set_text(&img, MB_R_LABEL, longer);
    assert_int_equal(mb_image_get_text(&img, MB_R_LABEL, out, sizeof out), MB_LABEL_CHARS);
    assert_int_equal(strlen(out), MB_LABEL_CHARS);
    mb_image_set_text(&img, MB_R_LABEL, NULL);
    assert_int_equal(mb_image_get_text(&img, MB_R_LABEL, out, sizeof out), 0);
    assert_string_equal(out, "");
    /* "ab", NUL, then 'z' in the low byte of the fourth register: byte 7 */
    mb_image_set_text(&img, MB_R_LABEL, "ab");
    img.holding[MB_LABEL_ADDR + 3] = 'z';
    assert_int_equal(mb_image_get_text(&img, MB_R_LABEL, out, sizeof out), -1 - 7);
    /* a short buffer cuts the text */
    mb_image_set_text(&img, MB_R_LABEL, "abcdef");
    assert_int_equal(mb_image_get_text(&img, MB_R_LABEL, out, 4), 3);
    assert_string_equal(out, "abc");
}

static void test_validate_exceptions(void **state)
{
    (void)state;
    struct mb_request rq;
    /* good ones */
    assert_int_equal(CHECK(0x04, 0, 0, 0, 6), 0);            /* identity */
    assert_int_equal(CHECK(0x04, 0x0F, 0xA0, 0, 125), 0);    /* p[0..61] and a half */
    assert_int_equal(CHECK(0x03, 0, 0, 0, 3), 0);            /* command, seq, ack */
    assert_int_equal(CHECK(0x02, 0x03, 0xE8, 0x04, 0x00), 0); /* valid[0..1023] */
    assert_int_equal(CHECK(0x06, 0, 14, 0, 128), 0);         /* bin_count 128 */
    assert_int_equal(CHECK(0x10, 0, 0, 0, 2, 4, 0, 1, 0, 42), 0); /* measure, seq 42 */
    assert_int_equal(CHECK(0x10, 0, 10, 0, 2, 4, 0x42, 0x48, 0, 0), 0); /* depth 50.0 */
    assert_int_equal(CHECK(0x11), 0);
    assert_int_equal(CHECK(0x2B, 0x0E, 1, 0), 0);
    assert_int_equal(CHECK(0x2B, 0x0E, 4, 2), 0);

    /* 01: functions we do not serve */
    assert_int_equal(CHECK(0x01, 0, 0, 0, 1), MB_EX_ILLEGAL_FUNCTION);   /* coils */
    assert_int_equal(CHECK(0x05, 0, 0, 0xFF, 0), MB_EX_ILLEGAL_FUNCTION);
    assert_int_equal(CHECK(0x07), MB_EX_ILLEGAL_FUNCTION);
    assert_int_equal(CHECK(0x16, 0, 0, 0, 0, 0, 0), MB_EX_ILLEGAL_FUNCTION);
    assert_int_equal(CHECK(0x17, 0, 0, 0, 1, 0, 0, 0, 1, 2, 0, 0), MB_EX_ILLEGAL_FUNCTION);
    assert_int_equal(CHECK(0x2B, 0x0D, 0, 0), MB_EX_ILLEGAL_FUNCTION);
    assert_int_equal(CHECK(0x63), MB_EX_ILLEGAL_FUNCTION);
    assert_int_equal(CHECK(0x83, 0, 0, 0, 1), MB_EX_ILLEGAL_FUNCTION);

    /* 03: quantities and lengths */
    assert_int_equal(CHECK(0x04, 0, 0, 0, 0), MB_EX_ILLEGAL_VALUE);
    assert_int_equal(CHECK(0x04, 0, 0, 0, 126), MB_EX_ILLEGAL_VALUE);
    assert_int_equal(CHECK(0x02, 0, 0, 0x07, 0xD1), MB_EX_ILLEGAL_VALUE); /* 2001 bits */
    assert_int_equal(CHECK(0x04, 0, 0, 0, 1, 0), MB_EX_ILLEGAL_VALUE);    /* one byte too many */
    assert_int_equal(CHECK(0x04, 0, 0, 0), MB_EX_ILLEGAL_VALUE);          /* one too few */
    assert_int_equal(CHECK(0x10, 0, 0, 0, 2, 3, 0, 1, 0), MB_EX_ILLEGAL_VALUE); /* count != 2n */
    assert_int_equal(CHECK(0x10, 0, 0, 0, 1, 2, 0, 1, 0, 0), MB_EX_ILLEGAL_VALUE); /* extra */
    assert_int_equal(CHECK(0x10, 0, 0, 0, 124, 248), MB_EX_ILLEGAL_VALUE);
    assert_int_equal(CHECK(0x11, 0), MB_EX_ILLEGAL_VALUE);
    assert_int_equal(CHECK(0x2B, 0x0E, 1), MB_EX_ILLEGAL_VALUE);
    assert_int_equal(CHECK(0x2B, 0x0E, 2, 0), MB_EX_ILLEGAL_VALUE); /* regular: not served */
    assert_int_equal(CHECK(0x2B, 0x0E, 0, 0), MB_EX_ILLEGAL_VALUE);

    /* 02: addresses */
    assert_int_equal(CHECK(0x04, 0, 6, 0, 1), MB_EX_ILLEGAL_ADDRESS);    /* gap 6-9 */
    assert_int_equal(CHECK(0x04, 0, 0, 0, 10), MB_EX_ILLEGAL_ADDRESS);   /* runs into the gap */
    assert_int_equal(CHECK(0x04, 0xFF, 0xFF, 0, 2), MB_EX_ILLEGAL_ADDRESS); /* past 65535 */
    assert_int_equal(CHECK(0x03, 0, 68, 0, 1), MB_EX_ILLEGAL_ADDRESS);   /* past result_channel */
    assert_int_equal(CHECK(0x03, 0, 10, 0, 58), 0);                      /* every setting, 10-67 */
    assert_int_equal(CHECK(0x06, 0, 67, 0, 3), MB_EX_ILLEGAL_VALUE);     /* result_channel 0 to 2 */
    assert_int_equal(CHECK(0x06, 0, 67, 0, 2), MB_EX_NONE);
    assert_int_equal(CHECK(0x02, 0, 5, 0, 1), MB_EX_ILLEGAL_ADDRESS);
    assert_int_equal(CHECK(0x06, 0, 2, 0, 1), MB_EX_ILLEGAL_ADDRESS);    /* command_ack_h: r */
    assert_int_equal(CHECK(0x06, 0, 10, 0x42, 0x48), MB_EX_ILLEGAL_ADDRESS); /* half a float */
    assert_int_equal(CHECK(0x10, 0, 11, 0, 2, 4, 0, 0, 0, 0), MB_EX_ILLEGAL_ADDRESS); /* straddles */
    assert_int_equal(CHECK(0x10, 0, 0, 0, 3, 6, 0, 1, 0, 1, 0, 1), MB_EX_ILLEGAL_ADDRESS);
    assert_int_equal(CHECK(0x06, 0, 68, 0, 1), MB_EX_ILLEGAL_ADDRESS);
    assert_int_equal(CHECK(0x06, 0, 33, 0, 0xFF), MB_EX_ILLEGAL_ADDRESS);  /* half light_color */
    assert_int_equal(CHECK(0x10, 0, 67, 0, 2, 4, 0, 1, 0, 1), MB_EX_ILLEGAL_ADDRESS); /* past the end */
    assert_int_equal(CHECK_RO(0x06, 0, 14, 0, 128), MB_EX_ILLEGAL_ADDRESS); /* read-only mode */
    assert_int_equal(CHECK_RO(0x04, 0, 0, 0, 6), 0);

    /* 03: values */
    assert_int_equal(CHECK(0x06, 0, 14, 0, 7), MB_EX_ILLEGAL_VALUE);     /* bins 7 */
    assert_int_equal(CHECK(0x06, 0, 14, 0x04, 0x01), MB_EX_ILLEGAL_VALUE); /* bins 1025 */
    assert_int_equal(CHECK(0x06, 0, 14, 0x04, 0x00), 0);                 /* bins 1024 */
    assert_int_equal(CHECK(0x06, 0, 15, 0, 0), MB_EX_ILLEGAL_VALUE);     /* frames 0 */
    assert_int_equal(CHECK(0x06, 0, 16, 0, 9), MB_EX_ILLEGAL_VALUE);     /* 9 exposures */
    assert_int_equal(CHECK(0x06, 0, 0, 0, 0), MB_EX_ILLEGAL_VALUE);      /* command 0 */
    assert_int_equal(CHECK(0x06, 0, 0, 0, 99), MB_EX_ILLEGAL_VALUE);     /* command 99 */
    assert_int_equal(CHECK(0x10, 0, 10, 0, 2, 4, 0, 0, 0, 0), MB_EX_ILLEGAL_VALUE); /* depth 0 */
    assert_int_equal(CHECK(0x10, 0, 10, 0, 2, 4, 0xBF, 0x80, 0, 0), MB_EX_ILLEGAL_VALUE); /* -1 */
    assert_int_equal(CHECK(0x10, 0, 10, 0, 2, 4, 0x7F, 0xC0, 0, 0), MB_EX_ILLEGAL_VALUE); /* NaN */
    assert_int_equal(CHECK(0x10, 0, 10, 0, 2, 4, 0x7F, 0x80, 0, 0), MB_EX_ILLEGAL_VALUE); /* inf */
    assert_int_equal(CHECK(0x10, 0, 12, 0, 2, 4, 0x42, 0xCA, 0, 0), MB_EX_ILLEGAL_VALUE); /* 101 */
    assert_int_equal(CHECK(0x10, 0, 17, 0, 2, 4, 0, 0, 0, 0), MB_EX_ILLEGAL_VALUE); /* 0 us */
    assert_int_equal(CHECK(0x10, 0, 17, 0, 2, 4, 0x03, 0x93, 0x87, 0x01), MB_EX_ILLEGAL_VALUE);
    assert_int_equal(CHECK(0x10, 0, 17, 0, 2, 4, 0x03, 0x93, 0x87, 0x00), 0); /* 60000000 */
    /* light_color: 0xRRGGBB, 1 to 0xFFFFFF */
    assert_int_equal(CHECK(0x10, 0, 33, 0, 2, 4, 0, 0xFF, 0, 0), 0);             /* red */
    assert_int_equal(CHECK(0x10, 0, 33, 0, 2, 4, 0, 0xFF, 0xFF, 0xFF), 0);       /* white */
    assert_int_equal(CHECK(0x10, 0, 33, 0, 2, 4, 0, 0, 0, 1), 0);                /* 0x000001 */
    assert_int_equal(CHECK(0x10, 0, 33, 0, 2, 4, 0, 0, 0, 0), MB_EX_ILLEGAL_VALUE); /* black */
    assert_int_equal(CHECK(0x10, 0, 33, 0, 2, 4, 0x01, 0, 0, 0), MB_EX_ILLEGAL_VALUE);
    assert_int_equal(CHECK(0x10, 0, 33, 0, 2, 4, 0xFF, 0xFF, 0xFF, 0xFF), MB_EX_ILLEGAL_VALUE);
    /* label: each byte printable ASCII or NUL */
    assert_int_equal(CHECK(0x10, 0, 35, 0, 2, 4, 'M', 'i', 'l', 'k'), 0);
    assert_int_equal(CHECK(0x06, 0, 66, ' ', '~'), 0);                   /* the last register */
    assert_int_equal(CHECK(0x06, 0, 36, 'a', 0), 0);
    assert_int_equal(CHECK(0x06, 0, 36, 0, 0), 0);
    assert_int_equal(CHECK(0x06, 0, 36, 'a', 0x1F), MB_EX_ILLEGAL_VALUE);
    assert_int_equal(CHECK(0x06, 0, 36, 0x7F, 'a'), MB_EX_ILLEGAL_VALUE);
    assert_int_equal(CHECK(0x06, 0, 36, 0xC3, 0x84), MB_EX_ILLEGAL_VALUE); /* UTF-8 */
    assert_int_equal(CHECK(0x10, 0, 35, 0, 2, 4, 'o', 'k', '\n', 0), MB_EX_ILLEGAL_VALUE);
    /* one bad value refuses the whole write: bins fine, frames 0 */
    assert_int_equal(CHECK(0x10, 0, 14, 0, 2, 4, 0, 128, 0, 0), MB_EX_ILLEGAL_VALUE);
    /* the order of the state diagrams: quantity before address, address before value */
    assert_int_equal(CHECK(0x04, 0, 6, 0, 0), MB_EX_ILLEGAL_VALUE);
    assert_int_equal(CHECK(0x06, 0, 2, 0xFF, 0xFF), MB_EX_ILLEGAL_ADDRESS);
}

/* One value written to a settings register: write single for uint16, write multiple else. */
static int write_value(const struct mb_reg *r, double v)
{
    uint8_t pdu[16] = {0};
    uint32_t u;
    if (r->type == MB_F32) {
        float f = (float)v;
        memcpy(&u, &f, sizeof u);
    } else
        u = (uint32_t)v;
    pdu[1] = (uint8_t)(r->address >> 8);
    pdu[2] = (uint8_t)r->address;
    if (r->type == MB_U16) {
        pdu[0] = 0x06;
        pdu[3] = (uint8_t)(u >> 8);
        pdu[4] = (uint8_t)u;
        return check(pdu, 5);
    }
    pdu[0] = 0x10;
    pdu[4] = 2;
    pdu[5] = 4;
    for (int i = 0; i < 4; i++)
        pdu[6 + i] = (uint8_t)(u >> (24 - 8 * i));
    return check(pdu, 10);
}

/* The settings registers carry pc_limits.h's ranges; each edge is taken, just outside refused. */
static void test_settings_range_edges(void **state)
{
    (void)state;
    struct { enum mb_reg_id id; double lo, hi; int open; } k[] = {
        {MB_R_DEPTH_MM, PC_DEPTH_MM_MIN_EXCL, PC_DEPTH_MM_MAX, 1},
        {MB_R_PIXEL_MM, PC_PIXEL_MM_MIN_EXCL, PC_PIXEL_MM_MAX, 1},
        {MB_R_BIN_COUNT, PC_BINS_MIN, PC_BINS_MAX, 0},
        {MB_R_FRAMES_AVERAGED, PC_FRAMES_AVERAGED_MIN, PC_FRAMES_AVERAGED_MAX, 0},
        {MB_R_EXPOSURE_COUNT, PC_EXPOSURES_MIN, PC_EXPOSURES_MAX, 0},
        {MB_R_EXPOSURES_US, PC_EXPOSURE_US_MIN, PC_EXPOSURE_US_MAX, 0},
    };
    for (size_t i = 0; i < sizeof k / sizeof k[0]; i++) {
        const struct mb_reg *r = &mb_regs[k[i].id];
        assert_true(r->check == MB_CHECK_RANGE && r->min == k[i].lo && r->max == k[i].hi &&
                    r->min_open == k[i].open);
        int f = r->type == MB_F32;
        if (f && ((double)(float)r->min != r->min || (double)(float)r->max != r->max))
            fail_msg("%s: bounds %.17g and %.17g, expected them exact in float32", r->name, r->min,
                     r->max);
        double in_lo = k[i].open ? nextafterf((float)k[i].lo, 1.0f) : k[i].lo;
        double out_lo = k[i].open ? k[i].lo : f ? nextafterf((float)k[i].lo, -INFINITY) : k[i].lo - 1;
        double out_hi = f ? nextafterf((float)k[i].hi, INFINITY) : k[i].hi + 1;
        if (write_value(r, in_lo) || write_value(r, k[i].hi) ||
            write_value(r, out_lo) != MB_EX_ILLEGAL_VALUE || write_value(r, out_hi) != MB_EX_ILLEGAL_VALUE)
            fail_msg("%s: %.9g and %.9g taken, %.9g and %.9g refused expected", r->name, in_lo, k[i].hi,
                     out_lo, out_hi);
    }
}

static void test_framing(void **state)
{
    (void)state;
    const uint8_t fc16[] = {0x10, 0, 0, 0, 2, 4};
    assert_int_equal(mb_pdu_request_length(fc16, 1), 0);
    assert_int_equal(mb_pdu_request_length(fc16, 6), 10);
    assert_int_equal(mb_pdu_request_length((const uint8_t[]){0x03}, 1), 5);
    assert_int_equal(mb_pdu_request_length((const uint8_t[]){0x11}, 1), 1);
    assert_int_equal(mb_pdu_request_length((const uint8_t[]){0x2B, 0x0E}, 2), 4);
    assert_int_equal(mb_pdu_request_length((const uint8_t[]){0x2B, 0x0D}, 2), -1);
    assert_int_equal(mb_pdu_request_length((const uint8_t[]){0x41}, 1), -1);
    size_t adu;
    assert_int_equal(mb_mbap_check((const uint8_t[]){0, 1, 0, 0, 0, 6, 1}, &adu), 0);
    assert_int_equal(adu, 12);
    assert_int_equal(mb_mbap_check((const uint8_t[]){0, 1, 0, 1, 0, 6, 1}, &adu), -EPROTO);
    assert_int_equal(mb_mbap_check((const uint8_t[]){0, 1, 0, 0, 0, 1, 1}, &adu), -EMSGSIZE);
    assert_int_equal(mb_mbap_check((const uint8_t[]){0, 1, 0, 0, 0, 255, 1}, &adu), -EMSGSIZE);
    assert_int_equal(mb_mbap_check((const uint8_t[]){0, 1, 0, 0, 0, 254, 1}, &adu), 0);
    /* Modbus over serial line, appendix: 01 03 00 00 00 0A -> CRC C5 CD (low byte first) */
    uint16_t crc = mb_crc16((const uint8_t[]){1, 3, 0, 0, 0, 0x0A}, 6);
    assert_int_equal(crc & 0xFF, 0xC5);
    assert_int_equal(crc >> 8, 0xCD);
}

static void test_parsers(void **state)
{
    (void)state;
    char host[64];
    uint16_t port;
    assert_int_equal(mb_parse_host_port("127.0.0.1:1502", 0, host, &port, err, sizeof err), 0);
    assert_string_equal(host, "127.0.0.1");
    assert_int_equal(port, 1502);
    assert_int_equal(mb_parse_host_port("[::1]:0", 1, host, &port, err, sizeof err), 0);
    assert_string_equal(host, "::1");
    assert_int_equal(mb_parse_host_port("127.0.0.1:0", 0, host, &port, err, sizeof err), -EINVAL);
    assert_int_equal(mb_parse_host_port("localhost:502", 0, host, &port, err, sizeof err), -EINVAL);
    assert_non_null(strstr(err, "numeric IPv4"));
    assert_int_equal(mb_parse_host_port("1.2.3.4:65536", 0, host, &port, err, sizeof err), -EINVAL);
    assert_int_equal(mb_parse_host_port("1.2.3.4", 0, host, &port, err, sizeof err), -EINVAL);

    struct mb_allow_entry al[MB_MAX_ALLOW];
    unsigned n;
    assert_int_equal(mb_parse_allowlist("10.0.0.0/8,192.168.1.20,fd00::/8", al, &n, err,
                                        sizeof err), 0);
    assert_int_equal(n, 3);
    uint8_t a4[4] = {10, 1, 2, 3}, b4[4] = {11, 0, 0, 1}, c4[4] = {192, 168, 1, 20};
    assert_true(mb_allowed(al, n, AF_INET, a4));
    assert_false(mb_allowed(al, n, AF_INET, b4));
    assert_true(mb_allowed(al, n, AF_INET, c4));
    uint8_t mapped[16] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0xFF, 0xFF, 10, 9, 9, 9};
    assert_true(mb_allowed(al, n, AF_INET6, mapped));
    uint8_t v6[16] = {0xfd, 0x12};
    assert_true(mb_allowed(al, n, AF_INET6, v6));
    v6[0] = 0xfe;
    assert_false(mb_allowed(al, n, AF_INET6, v6));
    assert_true(mb_allowed(al, 0, AF_INET, b4)); /* no list: everyone */
    assert_int_equal(mb_parse_allowlist("10.0.0.0/33", al, &n, err, sizeof err), -EINVAL);
    assert_int_equal(mb_parse_allowlist("10.0.0.0/8,", al, &n, err, sizeof err), -EINVAL);
    assert_int_equal(mb_parse_allowlist("host.example", al, &n, err, sizeof err), -EINVAL);

    struct mb_server_config c;
    mb_server_config_default(&c);
    assert_int_equal(mb_parse_de("gpio:17", &c, err, sizeof err), 0);
    assert_true(c.rtu_de == MB_DE_GPIO && c.rtu_de_gpio_line == 17);
    assert_string_equal(c.rtu_de_gpio_chip, "gpiochip0");
    assert_int_equal(mb_parse_de("gpio:gpiochip4:5", &c, err, sizeof err), 0);
    assert_string_equal(c.rtu_de_gpio_chip, "gpiochip4");
    assert_int_equal(mb_parse_de("rts-low", &c, err, sizeof err), 0);
    assert_int_equal(c.rtu_de, MB_DE_RTS_LOW);
    assert_int_equal(mb_parse_de("gpio:x", &c, err, sizeof err), -EINVAL);
    uint32_t baud;
    assert_int_equal(mb_parse_baud("19200", &baud, err, sizeof err), 0);
    assert_int_equal(mb_parse_baud("19201", &baud, err, sizeof err), -EINVAL);
    char par;
    assert_int_equal(mb_parse_parity("even", &par, err, sizeof err), 0);
    assert_int_equal(par, 'E');
    assert_int_equal(mb_parse_parity("mark", &par, err, sizeof err), -EINVAL);
}

/* ---- fuzz: what we accept, libmodbus answers at once and without an exception ---- */
static uint64_t rng = 0x9E3779B97F4A7C15u;
static uint32_t next_u32(void)
{
    rng ^= rng << 13;
    rng ^= rng >> 7;
    rng ^= rng << 17;
    return (uint32_t)(rng >> 11);
}

/* A PDU that is often nearly right: a function we know, addresses near the mapped ones. */
static size_t random_pdu(uint8_t *p)
{
    static const uint8_t fcs[] = {0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07, 0x0F, 0x10, 0x11,
                                  0x16, 0x17, 0x2B, 0x41, 0x90};
    static const uint16_t addrs[] = {0, 1, 2, 5, 10, 12, 14, 17, 30, 33, 100, 119, 121, 1000,
                                     3047, 4000, 9000, 10000, 11023, 11024, 65535};
    p[0] = fcs[next_u32() % sizeof fcs];
    uint16_t a = (uint16_t)(addrs[next_u32() % (sizeof addrs / sizeof addrs[0])] +
                            (next_u32() % 3) - 1);
    uint16_t q = (uint16_t)(next_u32() % 4 == 0 ? next_u32() % 2100 : next_u32() % 130);
    p[1] = (uint8_t)(a >> 8);
    p[2] = (uint8_t)a;
    p[3] = (uint8_t)(q >> 8);
    p[4] = (uint8_t)q;
    size_t n = 5;
    if (p[0] == 0x10) {
        unsigned bytes = next_u32() % 8 == 0 ? next_u32() % 256 : 2u * q;
        if (bytes > 247)
            bytes = 247;
        p[5] = (uint8_t)bytes;
        for (unsigned i = 0; i < bytes; i++)
            p[6 + i] = (uint8_t)next_u32();
        n = 6 + bytes;
    }
    if (p[0] == 0x11 || p[0] == 0x07)
        n = 1;
    if (p[0] == 0x2B) {
        p[1] = next_u32() % 4 ? 0x0E : 0x0D;
        p[2] = (uint8_t)(next_u32() % 6);
        p[3] = (uint8_t)(next_u32() % 5);
        n = 4;
    }
    if (next_u32() % 10 == 0)
        n = next_u32() % (n + 2); /* wrong length now and then */
    if (n == 0)
        n = 1;
    return n;
}

static void test_fuzz_libmodbus_agrees(void **state)
{
    (void)state;
    int sv[2];
    assert_int_equal(socketpair(AF_UNIX, SOCK_STREAM, 0, sv), 0);
    modbus_t *ctx = modbus_new_tcp("127.0.0.1", 502);
    assert_non_null(ctx);
    modbus_set_socket(ctx, sv[0]);
    mb_image_init(&img, 0x000100);
    unsigned accepted = 0, refused = 0;
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (int k = 0; k < 20000; k++) {
        uint8_t adu[MB_TCP_ADU_MAX];
        size_t n = random_pdu(adu + 7);
        struct mb_request rq;
        int ex = mb_check_request(adu + 7, n, 0, &rq);
        if (ex) {
            assert_true(ex == 1 || ex == 2 || ex == 3);
            refused++;
            continue;
        }
        accepted++;
        if (rq.function == 0x11 || rq.function == 0x2B)
            continue; /* ours, not libmodbus's */
        adu[0] = (uint8_t)(k >> 8);
        adu[1] = (uint8_t)k;
        adu[2] = adu[3] = 0;
        adu[4] = (uint8_t)((n + 1) >> 8);
        adu[5] = (uint8_t)(n + 1);
        adu[6] = 1;
        assert_true(modbus_reply(ctx, adu, (int)(7 + n), &img.mapping) > 0);
        uint8_t rsp[MB_TCP_ADU_MAX];
        ssize_t got = read(sv[1], rsp, sizeof rsp);
        assert_true(got >= 9);
        if (rsp[7] != adu[7])
            fail_msg("libmodbus answered exception %u to a request we accepted (fc %02X addr %u "
                     "qty %u)", rsp[8], adu[7], rq.address, rq.quantity);
        assert_true(rsp[0] == adu[0] && rsp[1] == adu[1]);
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    double s = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
    print_message("  fuzz: %u accepted (answered by libmodbus), %u refused, %.2f s\n", accepted,
                  refused, s);
    assert_true(accepted > 1000 && refused > 1000);
    /* libmodbus sleeps 0.5 s on its own error paths: 20000 requests in well under that many
     * half-seconds means none of them reached one */
    assert_true(s < 60.0);
    modbus_set_socket(ctx, -1);
    modbus_free(ctx);
    close(sv[0]);
    close(sv[1]);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_map_consistent),
        cmocka_unit_test(test_generated_files_current),
        cmocka_unit_test(test_abcd_packing),
        cmocka_unit_test(test_image_result),
        cmocka_unit_test(test_image_text),
        cmocka_unit_test(test_validate_exceptions),
        cmocka_unit_test(test_settings_range_edges),
        cmocka_unit_test(test_framing),
        cmocka_unit_test(test_parsers),
        cmocka_unit_test(test_fuzz_libmodbus_agrees),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
