/* PGM read/write and the atomic file writer: round trips, every refusal, no debris on failure. */
#include <dirent.h>
#include <errno.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <signal.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>
#include <cmocka.h>

#include "atomic_file.h"
#include "pgm.h"
#include "testutil.h"

static char dir[64];
static char err[1024];
static uint16_t buf[4096], back[4096];

static const char *tmp_path(const char *name)
{
    static char p[4][256];
    static int k;
    k = (k + 1) % 4;
    snprintf(p[k], sizeof p[k], "%s/%s", dir, name);
    return p[k];
}

static void write_bytes(const char *path, const void *data, size_t n)
{
    FILE *f = fopen(path, "wb");
    assert_non_null(f);
    assert_int_equal(fwrite(data, 1, n, f), n);
    assert_int_equal(fclose(f), 0);
}

static int read_str(const char *text, size_t n, struct fw_pgm_info *info)
{
    const char *p = tmp_path("in.pgm");
    write_bytes(p, text, n);
    return fw_pgm_read(p, buf, 4096, info, err, sizeof err);
}

/* Entries in dir, "." and ".." not counted. */
static int dir_entries(const char *d)
{
    DIR *dp = opendir(d);
    assert_non_null(dp);
    int n = 0;
    struct dirent *e;
    while ((e = readdir(dp)))
        if (strcmp(e->d_name, ".") && strcmp(e->d_name, ".."))
            n++;
    closedir(dp);
    return n;
}

static void clear_dir(void)
{
    DIR *dp = opendir(dir);
    struct dirent *e;
    while ((e = readdir(dp))) {
        if (!strcmp(e->d_name, ".") || !strcmp(e->d_name, ".."))
            continue;
        char p[512];
        snprintf(p, sizeof p, "%s/%s", dir, e->d_name);
        if (unlink(p) != 0)
            rmdir(p);
    }
    closedir(dp);
}

static int setup(void **state)
{
    (void)state;
    return tu_mkdtemp(dir, sizeof dir, "/tmp/test_pgm.XXXXXX");
}

static int teardown(void **state)
{
    (void)state;
    clear_dir();
    rmdir(dir);
    return 0;
}

static int each_clean(void **state)
{
    (void)state;
    clear_dir();
    err[0] = '\0';
    return 0;
}

/* ---- round trips ---- */
static void round_trip(uint32_t w, uint32_t h, uint32_t maxval, const char *comment)
{
    for (uint32_t i = 0; i < w * h; i++)
        buf[i] = (uint16_t)((i * 2654435761u >> 7) % (maxval + 1u));
    buf[0] = (uint16_t)maxval; /* the extremes appear */
    buf[w * h - 1] = 0;
    const char *p = tmp_path("rt.pgm");
    assert_int_equal(fw_pgm_write(p, buf, w, h, w, maxval, comment, err, sizeof err), 0);
    struct fw_pgm_info info;
    memset(back, 0xee, sizeof back);
    assert_int_equal(fw_pgm_read(p, back, 4096, &info, err, sizeof err), 0);
    assert_int_equal(info.width, w);
    assert_int_equal(info.height, h);
    assert_int_equal(info.maxval, maxval);
    assert_int_equal(info.bytes_per_sample, maxval < 256 ? 1 : 2);
    assert_memory_equal(back, buf, w * h * sizeof(uint16_t));
    struct stat st;
    assert_int_equal(stat(p, &st), 0);
    assert_int_equal((uint64_t)st.st_size, info.header_bytes + (uint64_t)w * h * info.bytes_per_sample);
}

static void test_round_trip_8_and_16_bit(void **state)
{
    (void)state;
    round_trip(7, 5, 255, NULL);
    round_trip(64, 48, 65535, "a comment");
    round_trip(1, 1, 1, NULL);
}

static void test_round_trip_odd_maxvals(void **state)
{
    (void)state;
    const uint32_t maxvals[] = {1, 2, 7, 100, 254, 256, 1023, 4095, 32767, 65534};
    for (size_t i = 0; i < sizeof maxvals / sizeof maxvals[0]; i++)
        round_trip(13, 11, maxvals[i], "odd\nmaxval"); /* a line break in a comment is flattened */
}

static void test_round_trip_stride(void **state)
{
    (void)state;
    /* a 3x2 image out of rows 5 samples apart */
    uint16_t src[10] = {1, 2, 3, 999, 999, 4, 5, 6, 999, 999};
    const char *p = tmp_path("s.pgm");
    assert_int_equal(fw_pgm_write(p, src, 3, 2, 5, 4095, NULL, err, sizeof err), 0);
    struct fw_pgm_info info;
    assert_int_equal(fw_pgm_read(p, back, 4096, &info, err, sizeof err), 0);
    const uint16_t want[6] = {1, 2, 3, 4, 5, 6};
    assert_memory_equal(back, want, sizeof want);
}

static void test_16_bit_is_big_endian(void **state)
{
    (void)state;
    const char f[] = "P5 2 1 65535\n\x12\x34\xab\xcd";
    struct fw_pgm_info info;
    assert_int_equal(read_str(f, sizeof f - 1, &info), 0);
    assert_int_equal(buf[0], 0x1234);
    assert_int_equal(buf[1], 0xabcd);
    /* and the writer puts the high byte first */
    const char *p = tmp_path("be.pgm");
    uint16_t v[1] = {0x0102};
    assert_int_equal(fw_pgm_write(p, v, 1, 1, 1, 65535, NULL, err, sizeof err), 0);
    FILE *fp = fopen(p, "rb");
    unsigned char all[64];
    size_t n = fread(all, 1, sizeof all, fp);
    fclose(fp);
    assert_true(n >= 2);
    assert_int_equal(all[n - 2], 0x01);
    assert_int_equal(all[n - 1], 0x02);
}

static void test_header_comments_and_whitespace(void **state)
{
    (void)state;
    const char f[] = "P5\n# made by hand\n#another\r\n 3\t# width\n2\r\n# maxval next\n  9\n"
                     "\x01\x02\x03\x04\x05\x09";
    struct fw_pgm_info info;
    assert_int_equal(read_str(f, sizeof f - 1, &info), 0);
    assert_int_equal(info.width, 3);
    assert_int_equal(info.height, 2);
    assert_int_equal(info.maxval, 9);
    const uint16_t want[6] = {1, 2, 3, 4, 5, 9};
    assert_memory_equal(buf, want, sizeof want);
}

static void test_raster_may_start_with_whitespace_bytes(void **state)
{
    (void)state;
    /* exactly one whitespace byte ends the header: a raster of '\n' and ' ' is data */
    const char f[] = "P5 2 1 255\n\n ";
    struct fw_pgm_info info;
    assert_int_equal(read_str(f, sizeof f - 1, &info), 0);
    assert_int_equal(buf[0], '\n');
    assert_int_equal(buf[1], ' ');
}

/* ---- refusals ---- */
static void expect_refusal(const char *text, size_t n, int rc, const char *needle)
{
    struct fw_pgm_info info;
    err[0] = '\0';
    int got = read_str(text, n, &info);
    if (got != rc || !strstr(err, needle) || !strstr(err, "in.pgm"))
        fail_msg("got %d '%s', expected %d with '%s' naming the file", got, err, rc, needle);
}
#define REFUSE(lit, rc, needle) expect_refusal(lit, sizeof lit - 1, rc, needle)

static void test_truncated(void **state)
{
    (void)state;
    REFUSE("P5 4 2 255\n\x01\x02\x03\x04\x05", -EINVAL, "expected 8 bytes of raster");
    REFUSE("P5 4 2 255\n\x01\x02\x03\x04\x05", -EINVAL, "found 5");
    REFUSE("P5 2 2 4095\n\x00\x01\x00", -EINVAL, "expected 8 bytes of raster (2x2, 2 bytes");
    REFUSE("P5 2 2 4095\n\x00\x01\x00", -EINVAL, "found 3");
    REFUSE("P5 2 2 255", -EINVAL, "truncated");
    REFUSE("P5 2 2", -EINVAL, "truncated header");
    REFUSE("P5 2", -EINVAL, "before the height");
    REFUSE("P5 # comment never ends", -EINVAL, "truncated header");
    REFUSE("P", -EINVAL, "truncated header");
    REFUSE("", -EINVAL, "truncated header");
}

static void test_bad_magic(void **state)
{
    (void)state;
    REFUSE("P2 2 1 255\n1 2\n", -EINVAL, "P2 is plain-text PGM");
    REFUSE("P6 1 1 255\n\x01\x02\x03", -EINVAL, "colour PPM");
    REFUSE("GIF89a", -EINVAL, "bad magic 0x47 0x49");
    REFUSE("p5 1 1 255\n\x01", -EINVAL, "expected \"P5\"");
    REFUSE("P51 1 255\n\x01", -EINVAL, "no whitespace between the magic and the width");
}

static void test_bad_dimensions_and_maxval(void **state)
{
    (void)state;
    REFUSE("P5 0 1 255\n", -EINVAL, "size 0x1, expected width and height 1 to 16384");
    REFUSE("P5 1 0 255\n", -EINVAL, "size 1x0");
    REFUSE("P5 16385 1 255\n", -EINVAL, "size 16385x1");
    REFUSE("P5 1 99999 255\n", -EINVAL, "size 1x99999");
    REFUSE("P5 1234567890 1 255\n", -EINVAL, "more than 9 digits");
    REFUSE("P5 1 1 0\n\x00", -EINVAL, "maxval 0, expected 1 to 65535");
    REFUSE("P5 1 1 65536\n\x00\x00", -EINVAL, "maxval 65536");
    REFUSE("P5 -1 1 255\n", -EINVAL, "expected a decimal number");
    REFUSE("P5 2x 1 255\n", -EINVAL, "no whitespace between the width and the height");
    REFUSE("P5 1 1 255#c\n\x01", -EINVAL, "expected exactly one whitespace byte");
}

static void test_sample_above_maxval(void **state)
{
    (void)state;
    REFUSE("P5 3 1 100\n\x01\xc8\x02", -EINVAL, "sample (1, 0) is 200, above maxval 100");
    REFUSE("P5 2 2 4095\n\x00\x00\x00\x00\x10\x00\x00\x00", -EINVAL,
           "sample (0, 1) is 4096, above maxval 4095");
}

static void test_trailing_data_refused(void **state)
{
    (void)state;
    REFUSE("P5 2 1 255\n\x01\x02\x03", -EINVAL, "1 bytes after the 2x1 raster");
    /* a 16-bit file labelled 8-bit shows up as trailing data */
    REFUSE("P5 2 1 255\n\x00\x01\x00\x02", -EINVAL, "2 bytes after");
}

static void test_larger_than_buffer(void **state)
{
    (void)state;
    const char *p = tmp_path("big.pgm");
    write_bytes(p, "P5 100 100 255\n", 15);
    struct fw_pgm_info info;
    assert_int_equal(fw_pgm_read(p, buf, 4096, &info, err, sizeof err), -E2BIG);
    assert_non_null(strstr(err, "100x100 is 10000 samples, expected at most 4096"));
}

static void test_missing_file(void **state)
{
    (void)state;
    struct fw_pgm_info info;
    const char *p = tmp_path("nope.pgm");
    assert_int_equal(fw_pgm_read(p, buf, 4096, &info, err, sizeof err), -ENOENT);
    assert_non_null(strstr(err, "nope.pgm"));
}

static void test_same_shape(void **state)
{
    (void)state;
    struct fw_pgm_info a = {640, 480, 4095, 2, 15}, b = {2028, 1520, 4095, 2, 17}, c = a;
    assert_int_equal(fw_pgm_same_shape("dark.pgm", &a, "frame.pgm", &c, err, sizeof err), 0);
    assert_int_equal(fw_pgm_same_shape("dark.pgm", &a, "frame.pgm", &b, err, sizeof err), -EINVAL);
    assert_string_equal(err, "dark.pgm is 640x480 maxval 4095 but frame.pgm is 2028x1520 maxval 4095");
    c.maxval = 255;
    assert_int_equal(fw_pgm_same_shape("d", &a, "f", &c, err, sizeof err), -EINVAL);
    assert_string_equal(err, "d is 640x480 maxval 4095 but f is 640x480 maxval 255");
}

static void test_write_refuses_bad_input(void **state)
{
    (void)state;
    uint16_t v[4] = {1, 2, 300, 4};
    const char *p = tmp_path("bad.pgm");
    assert_int_equal(fw_pgm_write(p, v, 2, 2, 2, 255, NULL, err, sizeof err), -EINVAL);
    assert_non_null(strstr(err, "sample (0, 1) is 300, above maxval 255"));
    assert_int_equal(fw_pgm_write(p, v, 0, 2, 2, 255, NULL, err, sizeof err), -EINVAL);
    assert_int_equal(fw_pgm_write(p, v, 2, 2, 2, 0, NULL, err, sizeof err), -EINVAL);
    assert_int_equal(fw_pgm_write(p, v, 2, 2, 1, 65535, NULL, err, sizeof err), -EINVAL);
    assert_int_equal(dir_entries(dir), 0);
}

/* Bytes from a fixed LCG: the parser must refuse or accept, never read past its buffer. */
static void test_hostile_bytes_do_not_crash(void **state)
{
    (void)state;
    static const char *seeds[] = {"P5 4 4 255\n", "P5 3 3 65535\n", "P5\n#c\n2 2\n15\n"};
    uint32_t x = 12345;
    unsigned char data[96];
    for (int it = 0; it < 3000; it++) {
        const char *s = seeds[it % 3];
        size_t n = strlen(s);
        memcpy(data, s, n);
        for (size_t i = n; i < sizeof data; i++) {
            x = x * 1664525u + 1013904223u;
            data[i] = (unsigned char)(x >> 24);
        }
        /* mutate a few bytes, including the header */
        for (int m = 0; m < 3; m++) {
            x = x * 1664525u + 1013904223u;
            data[(x >> 8) % sizeof data] = (unsigned char)(x >> 24);
        }
        x = x * 1664525u + 1013904223u;
        size_t len = 1 + (x >> 8) % sizeof data;
        FILE *fp = fmemopen(data, len, "rb");
        assert_non_null(fp);
        struct fw_pgm_info info;
        int rc = fw_pgm_read_stream(fp, "fuzz", back, 16, &info, err, sizeof err);
        fclose(fp);
        assert_true(rc == 0 || rc == -EINVAL || rc == -E2BIG);
        if (rc == 0)
            for (uint32_t i = 0; i < info.width * info.height; i++)
                assert_true(back[i] <= info.maxval);
        else
            assert_non_null(strstr(err, "fuzz"));
    }
}

/* ---- atomic writes ---- */
static int write_hello(FILE *fp, void *ctx, char *e, size_t n)
{
    (void)ctx;
    (void)e;
    (void)n;
    fputs("hello\n", fp);
    return 0;
}

static int write_then_fail(FILE *fp, void *ctx, char *e, size_t n)
{
    (void)ctx;
    fputs("half of it", fp);
    return fw_errf(-EPROTO, e, n, "writer gave up");
}

static void test_atomic_replaces_whole(void **state)
{
    (void)state;
    const char *p = tmp_path("a.txt");
    write_bytes(p, "old\n", 4);
    assert_int_equal(fw_atomic_write_file(p, write_hello, NULL, err, sizeof err), 0);
    char got[16] = {0};
    FILE *f = fopen(p, "r");
    assert_non_null(fgets(got, sizeof got, f));
    fclose(f);
    assert_string_equal(got, "hello\n");
    assert_int_equal(dir_entries(dir), 1); /* no temporary left */
}

static void test_atomic_failure_leaves_old_file(void **state)
{
    (void)state;
    const char *p = tmp_path("a.txt");
    write_bytes(p, "old\n", 4);
    assert_int_equal(fw_atomic_write_file(p, write_then_fail, NULL, err, sizeof err), -EPROTO);
    assert_string_equal(err, "writer gave up");
    char got[16] = {0};
    FILE *f = fopen(p, "r");
    assert_non_null(fgets(got, sizeof got, f));
    fclose(f);
    assert_string_equal(got, "old\n");
    assert_int_equal(dir_entries(dir), 1);
    /* and with no earlier file, nothing at all */
    const char *q = tmp_path("b.txt");
    assert_int_equal(fw_atomic_write_file(q, write_then_fail, NULL, err, sizeof err), -EPROTO);
    assert_int_equal(access(q, F_OK), -1);
    assert_int_equal(dir_entries(dir), 1);
}

static void test_atomic_missing_directory(void **state)
{
    (void)state;
    const char *p = tmp_path("no/such/dir/out.pgm");
    uint16_t v[1] = {1};
    assert_int_equal(fw_pgm_write(p, v, 1, 1, 1, 255, NULL, err, sizeof err), -ENOENT);
    assert_non_null(strstr(err, "cannot write"));
    assert_non_null(strstr(err, "no/such/dir/out.pgm"));
    assert_int_equal(dir_entries(dir), 0);
}

static void test_atomic_rename_fails_onto_directory(void **state)
{
    (void)state;
    /* the temporary is written, then rename onto a non-empty directory fails: no debris */
    const char *p = tmp_path("target");
    assert_int_equal(mkdir(p, 0755), 0);
    char inner[300];
    snprintf(inner, sizeof inner, "%s/keep", p);
    write_bytes(inner, "x", 1);
    int rc = fw_atomic_write_file(p, write_hello, NULL, err, sizeof err);
    assert_true(rc == -EISDIR || rc == -ENOTEMPTY || rc == -EEXIST);
    assert_non_null(strstr(err, "target"));
    assert_int_equal(dir_entries(dir), 1);
    unlink(inner);
}

static void test_atomic_read_only_directory(void **state)
{
    (void)state;
    if (geteuid() == 0) {
        /* root writes through a read-only mode; /proc refuses new files even to root */
        int rc = fw_atomic_write_file("/proc/phasecam-test.txt", write_hello, NULL, err, sizeof err);
        assert_true(rc < 0);
        assert_non_null(strstr(err, "/proc/phasecam-test.txt"));
        assert_int_equal(access("/proc/phasecam-test.txt", F_OK), -1);
        return;
    }
    const char *ro = tmp_path("ro");
    assert_int_equal(mkdir(ro, 0555), 0);
    char p[300];
    snprintf(p, sizeof p, "%s/out.txt", ro);
    assert_int_equal(fw_atomic_write_file(p, write_hello, NULL, err, sizeof err), -EACCES);
    assert_int_equal(dir_entries(ro), 0);
    chmod(ro, 0755);
}

static void test_atomic_stale_temporary_replaced(void **state)
{
    (void)state;
    /* a temporary left by a dead process that had our pid is ours to reuse */
    const char *p = tmp_path("c.txt");
    char stale[300];
    snprintf(stale, sizeof stale, "%s.tmp.%ld", p, (long)getpid());
    write_bytes(stale, "junk", 4);
    assert_int_equal(fw_atomic_write_file(p, write_hello, NULL, err, sizeof err), 0);
    assert_int_equal(access(stale, F_OK), -1);
    assert_int_equal(dir_entries(dir), 1);
}

/* n bytes, then the stream's state, as report.c's writers end */
static int write_n_bytes(FILE *fp, void *ctx, char *e, size_t n)
{
    (void)e;
    (void)n;
    for (size_t i = 0, len = *(const size_t *)ctx; i < len; i++)
        fputc('x', fp);
    return ferror(fp) ? -EIO : 0;
}

/* Files capped at limit bytes (RLIMIT_FSIZE: a write past it fails with EFBIG, as one on a
 * full disk fails with ENOSPC) until uncap_files. Nothing may print meanwhile. */
static struct rlimit fsize_was;
static void (*xfsz_was)(int);
static void cap_files(rlim_t limit)
{
    assert_int_equal(getrlimit(RLIMIT_FSIZE, &fsize_was), 0);
    struct rlimit capped = {limit, fsize_was.rlim_max};
    xfsz_was = signal(SIGXFSZ, SIG_IGN);
    assert_int_equal(setrlimit(RLIMIT_FSIZE, &capped), 0);
}
static void uncap_files(void)
{
    assert_int_equal(setrlimit(RLIMIT_FSIZE, &fsize_was), 0);
    signal(SIGXFSZ, xfsz_was);
}
static int write_capped(const char *p, rlim_t limit, size_t bytes)
{
    cap_files(limit);
    int rc = fw_atomic_write_file(p, write_n_bytes, &bytes, err, sizeof err);
    uncap_files();
    return rc;
}

static void expect_efbig(int rc, const char *p)
{
    char want[512];
    snprintf(want, sizeof want, "cannot write %s: %s", p, strerror(EFBIG));
    if (rc != -EFBIG || !strstr(err, want))
        fail_msg("got %d '%s', expected %d '%s'", rc, err, -EFBIG, want);
    char got[16] = {0};
    FILE *f = fopen(p, "r");
    assert_non_null(f);
    assert_non_null(fgets(got, sizeof got, f));
    fclose(f);
    assert_string_equal(got, "old\n");
    assert_int_equal(dir_entries(dir), 1); /* the temporary is gone */
}

/* A write that fails is reported with its own errno, not as an I/O error: in the writer (past
 * stdio's buffer), at commit's flush (inside it), through the PGM writer. */
static void test_atomic_failed_write_says_why(void **state)
{
    (void)state;
    const char *p = tmp_path("full.txt");
    write_bytes(p, "old\n", 4);
    expect_efbig(write_capped(p, 1000, 256 * 1024), p);
    expect_efbig(write_capped(p, 1000, 3000), p);
    static uint16_t px[64 * 64];
    cap_files(1000);
    int rc = fw_pgm_write(p, px, 64, 64, 64, 255, NULL, err, sizeof err);
    uncap_files();
    expect_efbig(rc, p);
    /* under the cap, the same write succeeds */
    assert_int_equal(write_capped(p, 100000, 3000), 0);
    assert_int_equal(dir_entries(dir), 1);
}

static void test_atomic_open_abort(void **state)
{
    (void)state;
    struct fw_atomic_file f;
    const char *p = tmp_path("d.txt");
    assert_int_equal(fw_atomic_open(&f, p, err, sizeof err), 0);
    fputs("never", f.fp);
    fw_atomic_abort(&f);
    fw_atomic_abort(&f); /* twice is harmless */
    assert_int_equal(dir_entries(dir), 0);
    assert_int_equal(fw_atomic_open(&f, "", err, sizeof err), -EINVAL);
    fw_atomic_abort(&f);
}

int main(void)
{
#define T(f) cmocka_unit_test_setup(f, each_clean)
    const struct CMUnitTest tests[] = {
        T(test_round_trip_8_and_16_bit),
        T(test_round_trip_odd_maxvals),
        T(test_round_trip_stride),
        T(test_16_bit_is_big_endian),
        T(test_header_comments_and_whitespace),
        T(test_raster_may_start_with_whitespace_bytes),
        T(test_truncated),
        T(test_bad_magic),
        T(test_bad_dimensions_and_maxval),
        T(test_sample_above_maxval),
        T(test_trailing_data_refused),
        T(test_larger_than_buffer),
        T(test_missing_file),
        T(test_same_shape),
        T(test_write_refuses_bad_input),
        T(test_hostile_bytes_do_not_crash),
        T(test_atomic_replaces_whole),
        T(test_atomic_failure_leaves_old_file),
        T(test_atomic_missing_directory),
        T(test_atomic_rename_fails_onto_directory),
        T(test_atomic_read_only_directory),
        T(test_atomic_stale_temporary_replaced),
        T(test_atomic_open_abort),
        T(test_atomic_failed_write_says_why),
    };
    return cmocka_run_group_tests_name("pgm", tests, setup, teardown);
}
