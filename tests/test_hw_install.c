/* `make install` as a device gets it: into a temporary DESTDIR, the binary, the board files
 * under an etc folder, and the systemd unit for `phasecam serve`, filled in for the board. The
 * unit's own commands are then run (through fw_main, so this also works on an emulated build)
 * from the installed board: on a machine without the bench they fail fast with the backends'
 * messages. Runs make from the repository top with the BUILD the suites were built in. */
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <cmocka.h>
#include <glob.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include "board.h"
#include "commands.h"
#include "testutil.h"

static char dest[64];
static char text[16384];

static size_t slurp(const char *path, char *buf, size_t n)
{
    long got = tu_slurp(path, buf, n);
    if (got < 0) fail_msg("cannot open %s", path);
    return (size_t)got;
}

static void assert_mode(const char *path, mode_t mode)
{
    struct stat st;
    if (stat(path, &st) != 0)
        fail_msg("%s was not installed", path);
    assert_true(S_ISREG(st.st_mode));
    assert_int_equal(st.st_mode & 07777, mode);
}

static int same_file(const char *a, const char *b) { return tu_sh("cmp -s '%s' '%s'", a, b) == 0; }

/* The value of `Key=` in the unit, without the key. */
static const char *unit_value(const char *unit, const char *key, char *out, size_t n)
{
    char k[64];
    snprintf(k, sizeof k, "\n%s=", key);
    const char *p = strstr(unit, k);
    if (!p)
        fail_msg("the unit has no %s=", key);
    p += strlen(k);
    size_t len = strcspn(p, "\n");
    snprintf(out, n, "%.*s", (int)len, p);
    return out;
}

static void test_install_layout(void **state)
{
    (void)state;
    char log[128], path[256], want[512];
    snprintf(log, sizeof log, "%s/make.log", dest);
    /* PREFIX=/usr: the board files go to /etc/phasecam, the unit to /usr/lib/systemd/system */
    int rc = tu_sh("make -s --no-print-directory install BUILD='%s' DESTDIR='%s/root' PREFIX=/usr "
                "BOARD=rpi5 >'%s' 2>&1", tu_build_dir(), dest, log);
    if (rc != 0) {
        slurp(log, text, sizeof text);
        fail_msg("make install: exit %d\n%s", rc, text);
    }
    snprintf(path, sizeof path, "%s/root/usr/bin/phasecam", dest);
    assert_mode(path, 0755);
    snprintf(want, sizeof want, "%s/phasecam", tu_build_dir());
    assert_true(same_file(path, want));
    const char *boards[] = {"rpi5", "rpi4", "sim"};
    for (size_t i = 0; i < 3; i++) {
        snprintf(path, sizeof path, "%s/root/etc/phasecam/%s.conf", dest, boards[i]);
        assert_mode(path, 0644);
        snprintf(want, sizeof want, "board/%s.conf", boards[i]);
        assert_true(same_file(path, want));
        struct fw_board b;
        char err[FW_ERR_MAX];
        if (fw_board_load(path, &b, err, sizeof err))
            fail_msg("installed board: %s", err);
    }
    snprintf(path, sizeof path, "%s/root/usr/lib/systemd/system/phasecam.service", dest);
    assert_mode(path, 0644);
    slurp(path, text, sizeof text);
    assert_null(strchr(text, '@')); /* every placeholder filled in */
    char v[512];
    assert_string_equal(unit_value(text, "ExecStart", v, sizeof v),
                        "/usr/bin/phasecam serve --board /etc/phasecam/rpi5.conf --out /var/lib/phasecam");
    assert_string_equal(unit_value(text, "ExecStopPost", v, sizeof v),
                        "-/usr/bin/phasecam light off --board /etc/phasecam/rpi5.conf");
    assert_string_equal(unit_value(text, "Restart", v, sizeof v), "on-failure");
    assert_string_equal(unit_value(text, "RestartPreventExitStatus", v, sizeof v), "2");
    assert_string_equal(unit_value(text, "Type", v, sizeof v), "notify");
    assert_string_equal(unit_value(text, "NotifyAccess", v, sizeof v), "main");
    assert_string_equal(unit_value(text, "WatchdogSec", v, sizeof v), "30s");
    assert_string_equal(unit_value(text, "WantedBy", v, sizeof v), "multi-user.target");
    snprintf(path, sizeof path, "%s/root/usr/share/man/man1/phasecam.1", dest);
    assert_mode(path, 0644);
    assert_true(same_file(path, "docs/phasecam.1"));

    /* the default PREFIX, /usr/local: everything under it; the simulator gets no unit (serve
     * needs --scene there, which a unit cannot give) */
    rc = tu_sh("make -s --no-print-directory install BUILD='%s' DESTDIR='%s/local' BOARD=sim "
            ">'%s' 2>&1", tu_build_dir(), dest, log);
    assert_int_equal(rc, 0);
    snprintf(path, sizeof path, "%s/local/usr/local/bin/phasecam", dest);
    assert_mode(path, 0755);
    snprintf(path, sizeof path, "%s/local/usr/local/etc/phasecam/sim.conf", dest);
    assert_mode(path, 0644);
    snprintf(path, sizeof path, "%s/local/usr/local/share/man/man1/phasecam.1", dest);
    assert_mode(path, 0644);
    snprintf(path, sizeof path, "%s/local/usr/local/lib/systemd/system/phasecam.service", dest);
    assert_int_not_equal(access(path, F_OK), 0);
    slurp(log, text, sizeof text);
    assert_non_null(strstr(text, "install: no systemd unit for BOARD=sim: its camera is the "
                                 "simulator, which serve runs only with --scene"));
    /* UNIT=no: none for a real board either; another value refused */
    rc = tu_sh("make -s --no-print-directory install BUILD='%s' DESTDIR='%s/nounit' BOARD=rpi5 "
               "UNIT=no >'%s' 2>&1", tu_build_dir(), dest, log);
    assert_int_equal(rc, 0);
    snprintf(path, sizeof path, "%s/nounit/usr/local/lib/systemd/system/phasecam.service", dest);
    assert_int_not_equal(access(path, F_OK), 0);
    rc = tu_sh("make -s --no-print-directory install BUILD='%s' DESTDIR='%s/nounit' BOARD=rpi5 "
               "UNIT=yes >'%s' 2>&1", tu_build_dir(), dest, log);
    assert_int_not_equal(rc, 0);
    slurp(log, text, sizeof text);
    assert_non_null(strstr(text, "install: UNIT=yes, expected auto or no"));

    /* a board that does not exist: refused, saying what was expected */
    rc = tu_sh("make -s --no-print-directory install BUILD='%s' DESTDIR='%s/bad' BOARD=nosuch "
            ">'%s' 2>&1", tu_build_dir(), dest, log);
    assert_int_not_equal(rc, 0);
    slurp(log, text, sizeof text);
    assert_non_null(strstr(text, "install: board/nosuch.conf does not exist, expected "
                                 "BOARD=<name of a board file>"));
}

/* A second install keeps what the user set: an edited board stays, the shipped one goes beside
 * it as .dist; a board still as shipped is left alone (no .dist). */
static void test_install_keeps_user_boards(void **state)
{
    (void)state;
    char log[128], mine[256], dist[256], other[256];
    snprintf(log, sizeof log, "%s/keep.log", dest);
    snprintf(mine, sizeof mine, "%s/keep/etc/phasecam/rpi5.conf", dest);
    snprintf(dist, sizeof dist, "%s/keep/etc/phasecam/rpi5.conf.dist", dest);
    snprintf(other, sizeof other, "%s/keep/etc/phasecam/sim.conf.dist", dest);
    const char *make_install = "make -s --no-print-directory install BUILD='%s' "
                               "DESTDIR='%s/keep' PREFIX=/usr BOARD=rpi5 >'%s' 2>&1";
    assert_int_equal(tu_sh(make_install, tu_build_dir(), dest, log), 0);
    assert_true(same_file(mine, "board/rpi5.conf"));
    /* the user calibrates pixel_mm */
    assert_int_equal(tu_sh("sed -i 's/^pixel_mm = .*/pixel_mm = 0.0421/' '%s'", mine), 0);
    assert_false(same_file(mine, "board/rpi5.conf"));
    assert_int_equal(tu_sh("cp '%s' '%s.mine'", mine, mine), 0);
    assert_int_equal(tu_sh(make_install, tu_build_dir(), dest, log), 0);
    char kept[300];
    snprintf(kept, sizeof kept, "%s.mine", mine);
    assert_true(same_file(mine, kept));
    assert_mode(dist, 0644);
    assert_true(same_file(dist, "board/rpi5.conf"));
    assert_int_not_equal(access(other, F_OK), 0);
    slurp(log, text, sizeof text);
    char want[1024];
    snprintf(want, sizeof want, "install: %s kept as it is (yours); the shipped version is %s",
             mine, dist);
    if (!strstr(text, want))
        fail_msg("make install said:\n%s\nexpected a line '%s'", text, want);
    struct fw_board b;
    char err[FW_ERR_MAX];
    if (fw_board_load(mine, &b, err, sizeof err))
        fail_msg("kept board: %s", err);
    assert_true(b.pixel_mm == 0.0421);
}

/* phasecam(1): the committed page is what docs/gen_man.py makes of this binary's help, and man
 * renders it without a warning, every command's synopsis in it. */
static void test_man_page(void **state)
{
    (void)state;
    char page[128], out[128], warn[128];
    snprintf(page, sizeof page, "%s/phasecam.1", dest);
    snprintf(out, sizeof out, "%s/man.txt", dest);
    snprintf(warn, sizeof warn, "%s/man.warn", dest);
    assert_int_equal(tu_sh("/usr/bin/python3 docs/gen_man.py '%s' >'%s'", tu_phasecam(), page), 0);
    if (!same_file(page, "docs/phasecam.1"))
        fail_msg("docs/phasecam.1 is not what the help text makes now: run make man");
    if (tu_sh("command -v man >/dev/null && command -v groff >/dev/null") != 0)
        fail_msg("man or groff missing: make deps installs man-db and groff-base");
    assert_int_equal(tu_sh("groff -man -Tutf8 -ww -z docs/phasecam.1 2>'%s'", warn), 0);
    slurp(warn, text, sizeof text);
    if (text[0])
        fail_msg("groff warns about docs/phasecam.1:\n%s", text);
    /* no hyphenation, no justification: the phrases below are searched with the line breaks
     * the filling put in taken as spaces */
    assert_int_equal(tu_sh("MANWIDTH=100 man --nh --nj -P cat -l docs/phasecam.1 2>'%s' | col -b | "
                           "tr -s ' \\n' '  ' >'%s'", warn, out), 0);
    slurp(warn, text, sizeof text);
    if (text[0])
        fail_msg("man -l warns:\n%s", text);
    slurp(out, text, sizeof text);
    const char *need[] = {"PHASECAM(1)", "NAME", "SYNOPSIS", "COMMANDS", "EXIT STATUS", "FILES",
                          "phasecam measure --frame F.pgm[:US]", "phasecam simulate --scene S",
                          "phasecam run --board B.conf", "phasecam reference --board B.conf",
                          "phasecam serve --board B.conf", "phasecam light off --board B.conf",
                          "SIGINT or SIGTERM: light off", "2 bad usage or bad input"};
    for (size_t i = 0; i < sizeof need / sizeof need[0]; i++)
        if (!strstr(text, need[i]))
            fail_msg("man -l docs/phasecam.1 has no '%s':\n%s", need[i], text);
}

/* systemd's own reading of the unit, where systemd-analyze is installed. */
static void test_unit_verifies(void **state)
{
    (void)state;
    if (tu_sh("command -v systemd-analyze >/dev/null 2>&1") != 0)
        skip();
    char unit[256], log[128];
    snprintf(unit, sizeof unit, "%s/root/usr/lib/systemd/system/phasecam.service", dest);
    snprintf(log, sizeof log, "%s/verify.log", dest);
    /* verify resolves ExecStart's binary: point it at the installed one */
    char copy[256];
    snprintf(copy, sizeof copy, "%s/phasecam.service", dest);
    assert_int_equal(tu_sh("sed 's|/usr/bin/phasecam|%s/root/usr/bin/phasecam|g' '%s' >'%s'", dest,
                        unit, copy),
                     0);
    int rc = tu_sh("SYSTEMD_LOG_LEVEL=warning systemd-analyze verify --man=no '%s' >'%s' 2>&1", copy,
                log);
    slurp(log, text, sizeof text);
    /* no systemd running (a container, CI) may make verify itself fail to start: skip then */
    if (rc != 0 && (strstr(text, "Failed to initialize manager") ||
                    strstr(text, "Failed to connect") || strstr(text, "not been booted")))
        skip();
    if (rc != 0 || strstr(text, "phasecam.service:"))
        fail_msg("systemd-analyze verify: exit %d\n%s", rc, text);
}

/* The unit's commands with the installed board, started here: no camera, no GPIO chip. */
static void test_unit_commands_fail_fast_here(void **state)
{
    (void)state;
    glob_t g;
    int have = (glob("/dev/media*", 0, NULL, &g) == 0 && g.gl_pathc) ||
               (globfree(&g), glob("/dev/gpiochip*", 0, NULL, &g) == 0 && g.gl_pathc);
    globfree(&g);
    if (have)
        skip();
    char board[256], errs[2048];
    snprintf(board, sizeof board, "%s/root/etc/phasecam/rpi5.conf", dest);
    char *const start[] = {"phasecam", "serve", "--board", board, NULL};
    assert_int_equal(tu_fw_main(start, errs, sizeof errs), 1);
    assert_string_equal(errs, "phasecam serve: no camera found; libcamera sees 0 cameras\n");
    char *const stop[] = {"phasecam", "light", "off", "--board", board, NULL};
    assert_int_equal(tu_fw_main(stop, errs, sizeof errs), 2);
    assert_string_equal(errs, "phasecam: gpio chip 'pinctrl-rp1': cannot open it: No such file or "
                              "directory; GPIO chips here: none, expected gpio_chip to be one of "
                              "them (name, /dev path, label or number)\n");
}

static int setup(void **state)
{
    (void)state;
    /* the suites run under make: its variables would make ours a sub-make of that one */
    unsetenv("MAKEFLAGS");
    unsetenv("MFLAGS");
    unsetenv("MAKELEVEL");
    return tu_mkdtemp(dest, sizeof dest, "/tmp/phasecam-install-XXXXXX");
}

static int teardown(void **state)
{
    (void)state;
    return tu_rm_rf(dest);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_install_layout),
        cmocka_unit_test(test_install_keeps_user_boards),
        cmocka_unit_test(test_man_page),
        cmocka_unit_test(test_unit_verifies),
        cmocka_unit_test(test_unit_commands_fail_fast_here),
    };
    return cmocka_run_group_tests_name("hw_install", tests, setup, teardown);
}
