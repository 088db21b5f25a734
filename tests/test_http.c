/* serve --http: the status page of a running serve on the simulated board, after one
 * measurement over Modbus. A plain HTTP client (raw sockets) checks the answers, the read-only
 * rule, paths outside the result sets, the size and connection limits and the allowlist; then
 * headless Chromium (Debian's chromium) loads the page: its DOM text (--dump-dom) and a
 * screenshot's size. The idle timeout (HTTP_TIMEOUT_S, wall clock by nature) is not tested. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <cmocka.h>
#include <math.h>

#include "http_server.h"
#include "modbus/harness.h"
#include "regmap.h"

static struct mh_server srv;
static char dir[64];          /* the result sets (--out) */
static uint16_t http_port;
static char set_id[64];       /* the measurement's set */
static char answer[1 << 20];

static uint16_t port_from_startup(const char *startup)
{
    const char *key = "http status page on http://127.0.0.1:";
    const char *p = strstr(startup, key);
    return p ? (uint16_t)atoi(p + strlen(key)) : 0;
}

/* Sends raw and reads until the server closes: the whole answer (NUL-terminated), its length;
 * -1 if nothing came. */
static long http_raw(const char *raw, size_t raw_len)
{
    int fd = mh_connect(http_port);
    if (fd < 0)
        return -1;
    if (mh_send_all(fd, raw, raw_len)) {
        close(fd);
        return -1;
    }
    size_t have = 0;
    ssize_t r;
    while (have < sizeof answer - 1 && (r = recv(fd, answer + have, sizeof answer - 1 - have, 0)) > 0)
        have += (size_t)r;
    answer[have] = '\0';
    close(fd);
    return have ? (long)have : -1;
}

/* GET (or another method) of path: the status code, the body in *body; -1 if no answer. */
static int http_req(const char *method, const char *path, const char **body)
{
    char req[1024];
    int n = snprintf(req, sizeof req, "%s %s HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n"
                     "%s\r\n", method, path, strcmp(method, "POST") ? "" :
                     "Content-Length: 3\r\nContent-Type: text/plain\r\n\r\nabc");
    if (http_raw(req, (size_t)n) < 0)
        return -1;
    int status = 0;
    if (sscanf(answer, "HTTP/1.%*d %d", &status) != 1)
        return -1;
    const char *b = strstr(answer, "\r\n\r\n");
    if (body)
        *body = b ? b + 4 : "";
    return status;
}

static int has_header(const char *name_value)
{
    const char *end = strstr(answer, "\r\n\r\n");
    const char *p = strstr(answer, name_value);
    return p && end && p < end;
}

static int setup(void **state)
{
    (void)state;
    signal(SIGPIPE, SIG_IGN);
    if (tu_mkdtemp(dir, sizeof dir, "/tmp/phasecam-http-XXXXXX"))
        return -1;
    const char *args[] = {"--board", MH_BOARD, "--scene", MH_SCENE, "--out", dir, "--http",
                          "127.0.0.1:0", NULL};
    if (mh_start(&srv, args))
        return -1;
    http_port = port_from_startup(srv.startup);
    if (!http_port) {
        fprintf(stderr, "no http line in: %s\n", srv.startup);
        return -1;
    }
    /* one measurement, so the page has a result, a plot and a set */
    int fd = mh_connect(srv.port);
    if (fd < 0 || mh_command(fd, MB_CMD_MEASURE, 1))
        return -1;
    int st = mh_wait_status(fd, MB_STATUS_DONE | MB_STATUS_FAULT, 60000);
    close(fd);
    if (st < 0 || !(st & MB_STATUS_DONE))
        return -1;
    FILE *p;
    char cmd[128];
    snprintf(cmd, sizeof cmd, "ls '%s' | grep -- '-0001$'", dir);
    if (!(p = popen(cmd, "r")) || !fgets(set_id, sizeof set_id, p))
        return -1;
    pclose(p);
    set_id[strcspn(set_id, "\n")] = '\0';
    return 0;
}

static int teardown(void **state)
{
    (void)state;
    if (getenv("MH_VERBOSE"))
        mh_dump_log(&srv);
    mh_cleanup(&srv);
    return tu_rm_rf(dir);
}

static void test_page(void **state)
{
    (void)state;
    const char *body;
    assert_int_equal(http_req("GET", "/", &body), 200);
    assert_true(has_header("Content-Type: text/html; charset=utf-8"));
    assert_true(has_header("Content-Security-Policy: default-src 'none'"));
    const char *need[] = {"<title>phasecam: sim</title>", "state: done", "Last result",
                          "g (HG)</th><td>0.90", "252 valid of 256", "History",
                          "Modbus register map", "<td>fault_text</td>", "<td>progress_pct</td>",
                          "error_code</th><td>0 (none)"};
    for (size_t i = 0; i < sizeof need / sizeof need[0]; i++)
        if (!strstr(body, need[i]))
            fail_msg("the page has no '%s'", need[i]);
    char link[160];
    snprintf(link, sizeof link, "<img src=\"/sets/%s/result.svg\"", set_id);
    assert_non_null(strstr(body, link));
    snprintf(link, sizeof link, "<a href=\"/sets/%s/result.json\">", set_id);
    assert_non_null(strstr(body, link));
    /* nothing from elsewhere, no script */
    assert_null(strstr(body, "<script"));
    assert_null(strstr(body, "http://"));
    assert_null(strstr(body, "https://"));
    assert_int_equal(http_req("HEAD", "/", &body), 200);
    assert_string_equal(body, "");
}

static void test_set_files(void **state)
{
    (void)state;
    const char *body;
    char path[160], file[256], want[1 << 16];
    snprintf(path, sizeof path, "/sets/%s/result.svg", set_id);
    assert_int_equal(http_req("GET", path, &body), 200);
    assert_true(has_header("Content-Type: image/svg+xml"));
    snprintf(file, sizeof file, "%s/%s/result.svg", dir, set_id);
    long n = tu_slurp(file, want, sizeof want);
    assert_true(n > 1000);
    assert_int_equal(strlen(body), (size_t)n);
    assert_memory_equal(body, want, (size_t)n);
    snprintf(path, sizeof path, "/sets/%s/result.csv", set_id);
    assert_int_equal(http_req("GET", path, &body), 200);
    /* anything but a set's own files: 404 */
    const char *bad[] = {"/nosuch", "/sets/", "/sets/../../../etc/passwd", "/sets/x/result.svg",
                         "/etc/passwd", "/sets/%s/../result.svg", "/sets/%s/board.conf",
                         "/sets/%s/result.svg/", "/sets/%s/.lock"};
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        snprintf(path, sizeof path, bad[i], set_id);
        int st = http_req("GET", path, &body);
        if (st != 404)
            fail_msg("GET %s answered %d, expected 404", path, st);
    }
}

static void test_read_only_and_limits(void **state)
{
    (void)state;
    const char *body;
    const char *methods[] = {"POST", "PUT", "DELETE", "PATCH"};
    for (size_t i = 0; i < 4; i++) {
        assert_int_equal(http_req(methods[i], "/", &body), 405);
        assert_true(has_header("Allow: GET, HEAD"));
    }
    /* headers beyond the connection's memory: refused, never a page */
    static char big[3 * HTTP_CONNECTION_MEMORY];
    int n = snprintf(big, sizeof big, "GET / HTTP/1.1\r\nHost: x\r\nX-Big: ");
    memset(big + n, 'a', 2 * HTTP_CONNECTION_MEMORY);
    n += 2 * HTTP_CONNECTION_MEMORY;
    n += snprintf(big + n, sizeof big - (size_t)n, "\r\nConnection: close\r\n\r\n");
    long got = http_raw(big, (size_t)n);
    int st = 0;
    if (got > 0)
        sscanf(answer, "HTTP/1.%*d %d", &st);
    print_message("  %d-byte request: %.*s\n", n, got > 0 ? (int)strcspn(answer, "\r\n") : 25,
                  got > 0 ? answer : "closed without an answer");
    assert_true(got < 0 || st == 431 || st == 413 || st == 414 || st == 400);
    /* per-client limit: HTTP_PER_IP_CONNECTIONS idle connections, the next one is closed */
    int fds[HTTP_PER_IP_CONNECTIONS + 1];
    for (unsigned i = 0; i < HTTP_PER_IP_CONNECTIONS; i++) {
        fds[i] = mh_connect(http_port);
        assert_true(fds[i] >= 0);
        assert_int_equal(mh_send_all(fds[i], "GET / HTTP/1.1\r\n", 16), 0); /* unfinished */
    }
    mh_sleep_ms(200);
    int extra = mh_connect(http_port);
    assert_true(extra >= 0);
    (void)mh_send_all(extra, "GET / HTTP/1.1\r\nConnection: close\r\n\r\n", 37);
    char b[64];
    ssize_t r = recv(extra, b, sizeof b, 0);
    assert_true(r <= 0); /* closed (0) or reset, no answer */
    close(extra);
    for (unsigned i = 0; i < HTTP_PER_IP_CONNECTIONS; i++)
        close(fds[i]);
    mh_sleep_ms(200);
    assert_int_equal(http_req("GET", "/", &body), 200); /* and the server answers again */
}

/* ---- a real browser ---- */
static void test_chromium(void **state)
{
    (void)state;
    if (tu_sh("command -v chromium >/dev/null") != 0)
        fail_msg("chromium is missing: make deps installs it (Debian's chromium package)");
    char url[64], dom[128], shot[128], log[128], profile[128];
    snprintf(url, sizeof url, "http://127.0.0.1:%u/", (unsigned)http_port);
    snprintf(dom, sizeof dom, "%s/dom.html", dir);
    snprintf(shot, sizeof shot, "%s/shot.png", dir);
    snprintf(log, sizeof log, "%s/chromium.log", dir);
    snprintf(profile, sizeof profile, "%s/profile", dir);
    const char *flags = "--headless --no-sandbox --disable-gpu --no-first-run "
                        "--disable-extensions --disable-background-networking "
                        "--hide-scrollbars --virtual-time-budget=3000";
    assert_int_equal(tu_sh("HOME='%s' timeout 120 chromium %s --user-data-dir='%s' --dump-dom '%s' "
                           ">'%s' 2>'%s'", dir, flags, profile, url, dom, log), 0);
    long n = tu_slurp(dom, answer, sizeof answer);
    assert_true(n > 0);
    /* the text the browser built (tbody added by its parser: it really parsed the page) */
    const char *need[] = {"<h1>phasecam: sim</h1>", "state: done", "<tbody>", "252 valid of 256",
                          set_id, "fault_text", "progress_pct"};
    for (size_t i = 0; i < sizeof need / sizeof need[0]; i++)
        if (!strstr(answer, need[i]))
            fail_msg("chromium's DOM has no '%s'", need[i]);
    assert_int_equal(tu_sh("HOME='%s' timeout 120 chromium %s --user-data-dir='%s' "
                           "--window-size=1200,1400 --screenshot='%s' '%s' >>'%s' 2>&1", dir,
                           flags, profile, shot, url, log), 0);
    static unsigned char png[1 << 21];
    n = tu_slurp(shot, (char *)png, sizeof png);
    assert_true(n > 24);
    assert_memory_equal(png, "\x89PNG\r\n\x1a\n", 8);
    assert_memory_equal(png + 12, "IHDR", 4);
    uint32_t w = (uint32_t)png[16] << 24 | (uint32_t)png[17] << 16 | (uint32_t)png[18] << 8 | png[19];
    uint32_t h = (uint32_t)png[20] << 24 | (uint32_t)png[21] << 16 | (uint32_t)png[22] << 8 | png[23];
    print_message("  screenshot %ux%u, %ld bytes\n", w, h, n);
    assert_int_equal(w, 1200);
    assert_int_equal(h, 1400);
    /* a page of text and a plot compresses to far more than a blank one (about 5 KB here) */
    assert_true(n > 40000);
    if (getenv("HTTP_SCREENSHOT"))
        assert_int_equal(tu_sh("cp '%s' '%s'", shot, getenv("HTTP_SCREENSHOT")), 0);
}

/* A colour result (an RGGB sensor, cfa auto) on the page: a column per channel (r, g, b) and
 * a per-bin table each; its result.state holds every channel (version 2), and a server started
 * again on the same --out reloads them: the page and the Modbus channels register (input 122)
 * say 3 again. */
static void test_colour_result(void **state)
{
    (void)state;
    char cdir[64], text[2048], scene[256], board[256];
    assert_int_equal(tu_mkdtemp(cdir, sizeof cdir, "/tmp/phasecam-http-colour-XXXXXX"), 0);
    snprintf(text, sizeof text, "%s", tu_bayer_scene_300x240);
    snprintf(scene, sizeof scene, "%s", tu_write_file(cdir, "bayer.scene", text, strlen(text)));
    snprintf(text, sizeof text, "%s", tu_sim_board_300x240);
    snprintf(board, sizeof board, "%s", tu_write_file(cdir, "bayer.conf", text, strlen(text)));
    char out[128];
    snprintf(out, sizeof out, "%s/out", cdir);
    const char *args[] = {"--board", board, "--scene", scene, "--out", out, "--http", "127.0.0.1:0",
                          NULL};
    const uint16_t keep = http_port;
    for (int round = 0; round < 2; round++) {
        struct mh_server colour;
        assert_int_equal(mh_start(&colour, args), 0);
        http_port = port_from_startup(colour.startup);
        assert_true(http_port != 0);
        int fd = mh_connect(colour.port);
        assert_true(fd >= 0);
        if (round == 0) { /* measure; the second round shows what the first left on disk */
            assert_int_equal(mh_command(fd, MB_CMD_MEASURE, 1), 0);
            int st = mh_wait_status(fd, MB_STATUS_DONE | MB_STATUS_FAULT, 60000);
            if (!(st >= 0 && (st & MB_STATUS_DONE))) {
                mh_dump_log(&colour);
                fail_msg("colour measure: status %d", st);
            }
        }
        uint16_t v[2];
        assert_int_equal(mh_read(fd, 4, 122, 2, v), 0);
        close(fd);
        if (v[0] != 3) {
            mh_dump_log(&colour);
            fail_msg("round %d: channels %u, expected 3", round, v[0]);
        }
        const char *body;
        assert_int_equal(http_req("GET", "/", &body), 200);
        const char *need[] = {"<tr><th>channel</th><td><b>r</b></td><td><b>g</b></td><td><b>b</b>",
                              "g (HG)</th><td>0.9", "Per-bin table, channel r (64 bins)",
                              "Per-bin table, channel g (64 bins)",
                              "Per-bin table, channel b (64 bins)"};
        for (size_t i = 0; i < sizeof need / sizeof need[0]; i++)
            if (!strstr(body, need[i]))
                fail_msg("round %d: the colour page has no '%s'", round, need[i]);
        /* the g row: a cell per channel, each the medium's 0.9 within 0.01 */
        const char *c = strstr(body, "g (HG)</th><td>"), *row_end = c ? strstr(c, "</tr>") : NULL;
        int cells = 0;
        for (c = c ? c + strlen("g (HG)</th><td>") : NULL; c && c < row_end; cells++) {
            double g = strtod(c, NULL);
            if (!(fabs(g - 0.9) < 0.01)) fail_msg("round %d: channel %d's g %g", round, cells, g);
            c = strstr(c, "</td><td>");
            if (c) c += strlen("</td><td>");
        }
        if (cells != 3) fail_msg("round %d: %d cells on the g (HG) row, expected 3", round, cells);
        http_port = keep;
        assert_int_equal(mh_stop(&colour, SIGTERM), 0);
        if (round == 1 && !mh_log_contains(&colour, "reloaded result set")) {
            mh_dump_log(&colour);
            fail_msg("the second server did not reload the colour set");
        }
        mh_cleanup(&colour);
        mh_server_pid = srv.pid;
    }
    snprintf(text, sizeof text, "%s/latest/result.state", out);
    static char st_text[1 << 16];
    assert_true(tu_slurp(text, st_text, sizeof st_text) > 0);
    assert_int_equal(strncmp(st_text, "phasecam_result_state 2\n", 24), 0);
    assert_non_null(strstr(st_text, "\nchannels 3 r g b\nchannel r\nbins 64\n"));
    assert_non_null(strstr(st_text, "\nchannel g\nbins 64\n"));
    assert_non_null(strstr(st_text, "\nchannel b\nbins 64\n"));
    tu_rm_rf(cdir);
}

/* The Modbus allowlist holds for the page too: a client outside it gets no answer. */
static void test_allowlist(void **state)
{
    (void)state;
    struct mh_server other;
    const char *args[] = {"--board", MH_BOARD, "--scene", MH_SCENE, "--http", "127.0.0.1:0",
                          "--allow", "10.0.0.0/8", NULL};
    assert_int_equal(mh_start(&other, args), 0);
    uint16_t keep = http_port;
    http_port = port_from_startup(other.startup);
    assert_true(http_port != 0);
    assert_true(http_req("GET", "/", NULL) < 0);
    http_port = keep;
    assert_int_equal(mh_stop(&other, SIGTERM), 0);
    assert_true(mh_log_contains(&other, "http: refused 127.0.0.1 (not in --allow)"));
    mh_cleanup(&other);
    mh_server_pid = srv.pid; /* deadlines count the first server again */
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_page),
        cmocka_unit_test(test_set_files),
        cmocka_unit_test(test_read_only_and_limits),
        cmocka_unit_test(test_chromium),
        cmocka_unit_test(test_allowlist),
        cmocka_unit_test(test_colour_result),
    };
    return cmocka_run_group_tests_name("http", tests, setup, teardown);
}
