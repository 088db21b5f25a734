/* Results a person reads: SHA-256 against known digests and sha256sum, --label's checks, the
 * SVG's text layout (no two text boxes overlap, all inside the picture, well-formed XML), the
 * plot's contents, and the JSON's provenance from a bracket measured by build/phasecam. */
#include <errno.h>
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <cmocka.h>

#include "cli.h"
#include "pc.h"
#include "pgm.h"
#include "report.h"
#include "sha256.h"
#include "testutil.h"

static char err[1024];
static char dir[64];
static char text[1 << 20];

static const char *tmp_path(const char *name)
{
    static char p[16][300];
    static int k;
    k = (k + 1) % 16;
    snprintf(p[k], sizeof p[k], "%s/%s", dir, name);
    return p[k];
}

/* ---- SHA-256 ---- */
static void digest_of(const void *data, size_t n, size_t chunk, char hex[FW_SHA256_HEX_LEN])
{
    struct fw_sha256 c;
    fw_sha256_init(&c);
    const unsigned char *p = data;
    for (size_t done = 0; done < n; done += chunk)
        fw_sha256_update(&c, p + done, n - done < chunk ? n - done : chunk);
    fw_sha256_final_hex(&c, hex);
}

/* The FIPS 180-2 appendix B examples, fed in pieces of several sizes, and a file against
 * coreutils' sha256sum (an independent implementation) at lengths around the 56-byte edge. */
static void test_sha256(void **state)
{
    (void)state;
    char hex[FW_SHA256_HEX_LEN];
    const char *abc = "abc", *two = "abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq";
    for (size_t chunk = 1; chunk <= 64; chunk *= 4) {
        digest_of(abc, 3, chunk, hex);
        assert_string_equal(hex, "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
        digest_of(two, strlen(two), chunk, hex);
        assert_string_equal(hex, "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
    }
    digest_of("", 0, 1, hex);
    assert_string_equal(hex, "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
    static char million[1000000];
    memset(million, 'a', sizeof million);
    digest_of(million, sizeof million, 4093, hex);
    assert_string_equal(hex, "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0");
    for (size_t len = 54; len <= 130; len += 19) {
        char name[32], want[FW_SHA256_HEX_LEN] = "";
        snprintf(name, sizeof name, "h%zu.bin", len);
        for (size_t i = 0; i < len; i++)
            million[i] = (char)(i * 37 + len);
        const char *p = tu_write_file(dir, name, million, len);
        assert_non_null(p);
        assert_int_equal(fw_sha256_file(p, hex, err, sizeof err), 0);
        assert_int_equal(tu_sh("sha256sum '%s' | cut -c1-64 >'%s.sum'", p, p), 0);
        char sum[300];
        snprintf(sum, sizeof sum, "%s.sum", p);
        tu_slurp(sum, want, sizeof want);
        assert_string_equal(hex, want);
    }
    assert_int_equal(fw_sha256_file(tmp_path("missing"), hex, err, sizeof err), -ENOENT);
    assert_non_null(strstr(err, "missing: cannot open for its SHA-256"));
}

/* The CPU's SHA-256 instructions (when fw_sha256_init finds them) against the portable
 * compression: every length from 0 to 300 bytes, fed whole and in pieces of 1, 7 and 64, and
 * 3 MB of varied bytes; on a CPU without them both are the portable one and this is a no-op
 * comparison, so the engine is printed. */
static void test_sha256_engines_agree(void **state)
{
    (void)state;
    static unsigned char data[3 << 20];
    uint64_t x = 88172645463325252u;
    for (size_t i = 0; i < sizeof data; i++) {
        x ^= x << 13; x ^= x >> 7; x ^= x << 17;
        data[i] = (unsigned char)x;
    }
    print_message("  SHA-256 engine: %s\n", fw_sha256_engine());
    const size_t pieces[] = {1, 7, 64, 100000};
    for (size_t len = 0; len <= 300; len++)
        for (size_t q = 0; q < sizeof pieces / sizeof pieces[0]; q++) {
            struct fw_sha256 fast, ref;
            fw_sha256_init(&fast);
            fw_sha256_init_portable(&ref);
            for (size_t done = 0; done < len; done += pieces[q]) {
                size_t n = len - done < pieces[q] ? len - done : pieces[q];
                fw_sha256_update(&fast, data + done, n);
                fw_sha256_update(&ref, data + done, n);
            }
            char a[FW_SHA256_HEX_LEN], b[FW_SHA256_HEX_LEN];
            fw_sha256_final_hex(&fast, a);
            fw_sha256_final_hex(&ref, b);
            if (strcmp(a, b) != 0) fail_msg("length %zu in pieces of %zu: %s against %s", len, pieces[q], a, b);
        }
    char a[FW_SHA256_HEX_LEN], b[FW_SHA256_HEX_LEN];
    struct fw_sha256 fast, ref;
    fw_sha256_init(&fast);
    fw_sha256_init_portable(&ref);
    fw_sha256_update(&fast, data + 3, sizeof data - 3); /* unaligned */
    fw_sha256_update(&ref, data + 3, sizeof data - 3);
    fw_sha256_final_hex(&fast, a);
    fw_sha256_final_hex(&ref, b);
    assert_string_equal(a, b);
}

/* ---- --label ---- */
static void test_label(void **state)
{
    (void)state;
    char ok64[FW_LABEL_MAX + 2];
    memset(ok64, 'W', FW_LABEL_MAX);
    ok64[FW_LABEL_MAX] = '\0';
    const char *good[] = {"milk", "Milk 2% – batch 7 <A&B>", "Ölprobe 3", "試料", ok64};
    for (size_t i = 0; i < sizeof good / sizeof good[0]; i++)
        if (fw_label_check(good[i], err, sizeof err))
            fail_msg("'%s' refused: %s", good[i], err);
    ok64[FW_LABEL_MAX] = 'W';
    ok64[FW_LABEL_MAX + 1] = '\0';
    struct { const char *label, *why; } bad[] = {
        {"", "0 bytes"}, {ok64, "65 bytes"}, {"a\tb", "control character at byte 1"},
        {"\x1b[2J", "control character at byte 0"}, {"x\x7f", "control character at byte 1"},
        {"\xc2\x85", "control character"}, {"ab\xff", "byte 2 (0xff) is not UTF-8"},
        {"\xc0\xaf", "not UTF-8"}, {"\xed\xa0\x80", "not UTF-8"}, {"\xe2\x82", "not UTF-8"}};
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        err[0] = '\0';
        assert_int_equal(fw_label_check(bad[i].label, err, sizeof err), -EINVAL);
        if (!strstr(err, bad[i].why))
            fail_msg("label %zu: '%s' lacks '%s'", i, err, bad[i].why);
    }
    /* the parsers name the flag and the value */
    static struct fw_measure_args m;
    char *const mv[] = {"--frame", "f", "--dark", "d", "--depth-mm", "1", "--pixel-mm", "1",
                        "--label", "a\x01z"};
    assert_int_equal(fw_cli_parse_measure(10, mv, &m, err, sizeof err), -EINVAL);
    assert_non_null(strstr(err, "phasecam measure: --label 'a\\x01z': label: a control character"));
    char *const mg[] = {"--frame", "f", "--dark", "d", "--depth-mm", "1", "--pixel-mm", "1",
                        "--label=Milch 3 %"};
    assert_int_equal(fw_cli_parse_measure(9, mg, &m, err, sizeof err), 0);
    assert_string_equal(m.label, "Milch 3 %");
    struct fw_run_args ra;
    char *const rv[] = {"--board", "b", "--label", ""};
    assert_int_equal(fw_cli_parse_run(4, rv, &ra, err, sizeof err), -EINVAL);
    assert_non_null(strstr(err, "--label is empty"));
    char *const rg[] = {"--board", "b", "--label", "tank 2"};
    assert_int_equal(fw_cli_parse_run(4, rg, &ra, err, sizeof err), 0);
    assert_string_equal(ra.label, "tank 2");
}

/* ---- the SVG ---- */
static pc_result res;

/* An HG halo of g over bins up to theta_max_deg, p spanning as many decades as g makes. */
static void make_result(uint32_t bins, double theta_max_deg, double g)
{
    memset(&res, 0, sizeof res);
    res.bins = bins;
    for (uint32_t i = 0; i < bins; i++) {
        res.theta_deg[i] = theta_max_deg * (i + 0.5) / bins;
        res.p[i] = pc_hg(g, cos(res.theta_deg[i] * M_PI / 180.0));
        res.p_err[i] = 0.03 * res.p[i];
        res.valid[i] = i >= 3;
    }
    res.fit = (pc_hg_fit){.g = g, .g_err = 0.0021, .scale = 10.0, .chi2_red = 1.07, .n_bins = bins, .ok = 1};
    res.fit2 = (pc_tthg_fit){.g1 = g, .g1_err = 0.003, .g2 = -0.2, .g2_err = 0.05, .w = 0.97,
                             .w_err = 0.01, .scale = 1.0, .chi2_red = 1.01, .n_bins = bins, .ok = 1,
                             .improves_on_hg = 1, .determined = 1};
    res.st_measured = 1;
    res.transmission = 0.7893;
    res.transmission_err = 0.0059;
    res.st_per_mm = 0.004732;
    res.st_err_per_mm = 0.00015;
    res.absolute_ok = 1;
    res.ss_per_mm = 0.003961;
    res.ss_err_per_mm = 0.0001;
    res.tau_s = 0.198;
}

static double svg_size(const char *attr)
{
    const char *p = strstr(text, attr);
    assert_non_null(p);
    return atof(p + strlen(attr));
}

/* Every text box inside the picture, no two overlapping; the file is well-formed XML. */
static void check_layout(const char *path, const char *what)
{
    tu_slurp(path, text, sizeof text);
    double w = svg_size("<svg xmlns=\"http://www.w3.org/2000/svg\" width=\""), h = svg_size("height=\"");
    const struct fw_svg_box *b;
    unsigned n = fw_report_svg_boxes(&b);
    assert_true(n > 10 && n < FW_SVG_MAX_BOXES);
    for (unsigned i = 0; i < n; i++) {
        if (!(b[i].x0 >= 0 && b[i].y0 >= 0 && b[i].x1 <= w && b[i].y1 <= h && b[i].x0 < b[i].x1))
            fail_msg("%s: text '%s' [%.1f,%.1f]-[%.1f,%.1f] outside the %gx%g picture", what,
                     b[i].text, b[i].x0, b[i].y0, b[i].x1, b[i].y1, w, h);
        for (unsigned j = 0; j < i; j++)
            if (b[i].x0 < b[j].x1 && b[j].x0 < b[i].x1 && b[i].y0 < b[j].y1 && b[j].y0 < b[i].y1)
                fail_msg("%s: text '%s' overlaps '%s'", what, b[i].text, b[j].text);
    }
    int rc = tu_sh("/usr/bin/python3 -c 'import sys, xml.etree.ElementTree as E; E.parse(sys.argv[1])' '%s'",
                   path);
    if (rc)
        fail_msg("%s: %s is not well-formed XML", what, path);
}

static int count(const char *needle)
{
    int n = 0;
    for (const char *c = text; (c = strstr(c, needle)); c++)
        n++;
    return n;
}

static void test_svg_contents(void **state)
{
    (void)state;
    make_result(128, 40.0, 0.9);
    res.global_flags = PC_GFLAG_MS_CORRECTED | PC_GFLAG_FIT_POOR;
    struct fw_report_meta meta = {.command = "measure", .label = "Milk 2% <A&B>",
                                  .time_utc = "2026-12-17T15:30:12Z", .measurement_id = "20261217T153012Z-0042"};
    const char *p = tmp_path("c.svg");
    assert_int_equal(fw_report_svg(p, &res, &meta, err, sizeof err), 0);
    check_layout(p, "contents");
    const char *want[] = {">Milk 2% &lt;A&amp;B&gt;</text>", "measured 2026-12-17T15:30:12Z (UTC)",
                          "measurement 20261217T153012Z-0042", "HG: g = 0.9000 ± 0.0021",
                          "two-term HG: w = 0.970 ± 0.010, χ²_red 1.01",
                          ">g1 = 0.9000 ± 0.0030, g2 = -0.200 ± 0.050<",
                          "st = 0.004732 ± 0.00015 /mm", "ss = 0.003961 ± 0.0001 /mm",
                          "transmission = 0.7893 ± 0.0059", "tau_s = ss Z = 0.198",
                          "valid θ: ", "125 of 128 bins", "flags: ms_corrected, fit_poor",
                          "two-term HG fit</text>", "valid range</text>", "fill=\"#e8f3e8\"/>"};
    for (size_t i = 0; i < sizeof want / sizeof want[0]; i++)
        if (!strstr(text, want[i]))
            fail_msg("SVG lacks want[%zu]", i);
    assert_int_equal(count("<polyline"), 2); /* HG and the two-term curve */
    assert_int_equal(count("stroke-dasharray"), 2); /* its curve and its legend */
    /* not determined: one curve, and the panel says so */
    res.fit2.determined = 0;
    res.st_measured = 0;
    res.absolute_ok = 0;
    res.tau_s = NAN;
    assert_int_equal(fw_report_svg(p, &res, NULL, err, sizeof err), 0);
    check_layout(p, "undetermined");
    assert_int_equal(count("<polyline"), 1);
    assert_non_null(strstr(text, "two-term HG: not determined"));
    assert_non_null(strstr(text, "st: not measured (no reference)"));
    assert_non_null(strstr(text, "ss: not measured (no unsaturated spot)"));
    assert_non_null(strstr(text, "transmission: not measured"));
    assert_non_null(strstr(text, "tau_s: not known"));
    assert_non_null(strstr(text, "(no label)"));
    res.fit2.improves_on_hg = 0;
    assert_int_equal(fw_report_svg(p, &res, NULL, err, sizeof err), 0);
    tu_slurp(p, text, sizeof text);
    assert_non_null(strstr(text, ">two-term HG: not determined "));
    assert_non_null(strstr(text, "(no better"));
}

/* The worst cases for the layout: every flag, the longest label of wide letters, 12 decades,
 * tiny and large angles, no valid bin. */
static void test_svg_layout(void **state)
{
    (void)state;
    char wide[FW_LABEL_MAX + 1];
    memset(wide, 'W', FW_LABEL_MAX);
    wide[FW_LABEL_MAX] = '\0';
    struct fw_report_meta meta = {.label = wide, .time_utc = "2026-12-17T15:30:12Z",
                                  .measurement_id = "20261217T153012Z-18446744073709551615"};
    const struct { uint32_t bins; double theta, g; } cases[] = {
        {256, 40.0, 0.9}, {64, 0.35, 0.999}, {512, 85.0, 0.99}, {32, 12.0, 0.2}, {PC_MAX_BINS, 60.0, 0.97}};
    const char *p = tmp_path("l.svg");
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++) {
        make_result(cases[k].bins, cases[k].theta, cases[k].g);
        res.global_flags = 0xffffu; /* every named flag */
        assert_int_equal(fw_report_svg(p, &res, &meta, err, sizeof err), 0);
        char what[64];
        snprintf(what, sizeof what, "case %zu", k);
        check_layout(p, what);
        assert_non_null(strstr(text, "slant_uncorrected"));
        assert_non_null(strstr(text, "no_beam"));
    }
    memset(res.valid, 0, sizeof res.valid);
    res.fit.ok = 0;
    assert_int_equal(fw_report_svg(p, &res, &meta, err, sizeof err), 0);
    check_layout(p, "no valid bins");
    assert_non_null(strstr(text, "no valid bins"));
}

/* ---- the JSON of a bracket measured from files ---- */
#define FW_PX 200
#define FH_PX 160
static uint16_t frame[FW_PX * FH_PX], dark[FW_PX * FH_PX];

static void write_pair(const char *f, const char *d, double gain)
{
    uint32_t x = 7;
    for (int j = 0; j < FH_PX; j++)
        for (int i = 0; i < FW_PX; i++) {
            double r = hypot(i + 0.5 - 101.3, j + 0.5 - 79.6);
            x = x * 1664525u + 1013904223u;
            double nz = ((x >> 16) % 9) - 4.0;
            double v = r < 5.0 ? 4095.0 : gain * 3000.0 * exp(-r / 25.0) / (1.0 + r / 10.0);
            dark[j * FW_PX + i] = (uint16_t)(64 + nz);
            double s = 64 + v + nz;
            frame[j * FW_PX + i] = (uint16_t)(s > 4095 ? 4095 : s);
        }
    assert_int_equal(fw_pgm_write(f, frame, FW_PX, FH_PX, FW_PX, 4095, "ux frame", err, sizeof err), 0);
    assert_int_equal(fw_pgm_write(d, dark, FW_PX, FH_PX, FW_PX, 4095, "ux dark", err, sizeof err), 0);
}

/* sha256sum's digest of path */
static const char *sum_of(const char *path)
{
    static char hex[FW_SHA256_HEX_LEN];
    char out[300];
    snprintf(out, sizeof out, "%s.sum", path);
    assert_int_equal(tu_sh("sha256sum '%s' | cut -c1-64 >'%s'", path, out), 0);
    tu_slurp(out, hex, sizeof hex);
    return hex;
}

static void test_json_provenance(void **state)
{
    (void)state;
    const char *f1 = tmp_path("f100.pgm"), *d1 = tmp_path("d100.pgm");
    const char *f2 = tmp_path("f400.pgm"), *d2 = tmp_path("d400.pgm");
    write_pair(f1, d1, 1.0);
    write_pair(f2, d2, 4.0);
    const char *json = tmp_path("m.json"), *svg = tmp_path("m.svg"), *out = tmp_path("out.txt");
    int rc = tu_sh("'%s' measure --frame '%s:100' --frame '%s:400' --dark '%s:100' --dark '%s:400' "
                   "--depth-mm 50 --pixel-mm 0.05 --bins 48 --label 'sample Ä' --json '%s' --svg '%s' "
                   ">'%s' 2>&1", tu_phasecam(), f1, f2, d1, d2, json, svg, out);
    tu_slurp(out, text, sizeof text);
    if (rc)
        fail_msg("measure exit %d: %s", rc, text);
    assert_non_null(strstr(text, "extinction: transmission and st not measured (no reference)"));
    assert_non_null(strstr(text, "scattering: ss "));
    tu_slurp(json, text, sizeof text);
    assert_non_null(strstr(text, "\"label\": \"sample Ä\""));
    assert_non_null(strstr(text, "\"command\": \"measure\""));
    const char *t = strstr(text, "\"time_utc\": \"");
    assert_non_null(t);
    int y, mo, d, hh, mm, ss;
    char z;
    assert_int_equal(sscanf(t + 13, "%4d-%2d-%2dT%2d:%2d:%2d%c", &y, &mo, &d, &hh, &mm, &ss, &z), 7);
    assert_true(y >= 2024 && z == 'Z');
    const char *paths[4] = {f1, f2, d1, d2}, *roles[4] = {"frame", "frame", "dark", "dark"};
    const unsigned us[4] = {100, 400, 100, 400};
    static char want[4][1024];
    for (int i = 0; i < 4; i++) {
        snprintf(want[i], sizeof want[i],
                 "{\"role\": \"%s\", \"path\": \"%s\", \"exposure_us\": %u, \"sha256\": \"%s\"}",
                 roles[i], paths[i], us[i], sum_of(paths[i]));
        if (!strstr(text, want[i]))
            fail_msg("JSON lacks %s", want[i]);
    }
    assert_non_null(strstr(text, "\"phasecam_version\": \""));
    assert_non_null(strstr(text, "\"settings\": {"));
    assert_non_null(strstr(text, "\"board_sha256\": null"));
    check_layout(svg, "measure");
    assert_non_null(strstr(text, ">sample Ä</text>"));
}

/* ---- progress on a terminal, none elsewhere ---- */
/* cmd under script(1): its stdin, stdout and stderr a pseudo-terminal; what it wrote in text */
static int on_pty(const char *cmd)
{
    const char *ts = tmp_path("typescript");
    int rc = tu_sh("script -q -e -c \"%s\" '%s' </dev/null >/dev/null 2>&1", cmd, ts);
    tu_slurp(ts, text, sizeof text);
    return rc;
}

static void test_progress_only_on_a_terminal(void **state)
{
    (void)state;
    char cmd[2048];
    const char *scene = tu_path("tests/scenes/ms_hg09_moderate.scene");
    snprintf(cmd, sizeof cmd, "'%s' simulate --scene '%s' --out '%s' >/dev/null", tu_phasecam(),
             scene, tmp_path("sim"));
    assert_int_equal(on_pty(cmd), 0);
    assert_non_null(strstr(text, "\r\033[Ksimulate: multiple scattering: 65536 of 2000000 photons (3 %)"));
    assert_non_null(strstr(text, "simulate: multiple scattering: 2000000 of 2000000 photons (100 %)"));
    snprintf(cmd, sizeof cmd, "'%s' run --board '%s' --scene '%s' --out '%s' >/dev/null", tu_phasecam(),
             tu_path("board/sim.conf"), tu_path("tests/scenes/milk_hg09.scene"), tmp_path("run"));
    assert_int_equal(on_pty(cmd), 0);
    assert_non_null(strstr(text, "run: exposure 1 of "));
    assert_non_null(strstr(text, ", frame 1 of "));
    assert_non_null(strstr(text, "run: all frames captured, processing"));
    /* the same with stderr a file: not a byte of it */
    const char *e = tmp_path("stderr.txt");
    assert_int_equal(tu_sh("'%s' simulate --scene '%s' --out '%s' >/dev/null 2>'%s'", tu_phasecam(),
                           scene, tmp_path("sim2"), e), 0);
    assert_int_equal(tu_slurp(e, text, sizeof text), 0);
    /* a board naming the sample (the board key label) */
    const char *board = tmp_path("labelled.conf");
    assert_int_equal(tu_sh("cat '%s' >'%s' && echo 'label = tank 3, 0.5 %% milk' >>'%s'",
                           tu_path("board/sim.conf"), board, board), 0);
    assert_int_equal(tu_sh("'%s' run --board '%s' --scene '%s' --out '%s' >/dev/null 2>'%s'",
                           tu_phasecam(), board, tu_path("tests/scenes/milk_hg09.scene"),
                           tmp_path("run2"), e), 0);
    tu_slurp(e, text, sizeof text);
    assert_null(strstr(text, "exposure 1 of"));
    assert_null(strchr(text, '\r'));
    tu_slurp(tmp_path("run2/latest/result.json"), text, sizeof text);
    assert_non_null(strstr(text, "\"label\": \"tank 3, 0.5 % milk\""));
    assert_non_null(strstr(text, "\"board_sha256\": \""));
    assert_non_null(strstr(text, sum_of(board)));
    tu_slurp(tmp_path("run2/latest/result.svg"), text, sizeof text);
    assert_non_null(strstr(text, ">tank 3, 0.5 % milk</text>"));
}

static int setup(void **state)
{
    (void)state;
    return tu_mkdtemp(dir, sizeof dir, "/tmp/test_report_ux.XXXXXX");
}

static int teardown(void **state)
{
    (void)state;
    return tu_rm_rf(dir);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_sha256),
        cmocka_unit_test(test_sha256_engines_agree),
        cmocka_unit_test(test_label),
        cmocka_unit_test(test_svg_contents),
        cmocka_unit_test(test_svg_layout),
        cmocka_unit_test(test_json_provenance),
        cmocka_unit_test(test_progress_only_on_a_terminal),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
