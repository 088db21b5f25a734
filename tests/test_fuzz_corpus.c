/* Every input committed for the fuzz harnesses (tests/fuzz/README.md) through its harness, in the
 * ordinary build: the seeds in tests/fuzz/corpus/NAME and the inputs that once crashed a reader
 * in tests/fuzz/regressions/NAME. A harness aborts on what the reader's contract forbids (a
 * refusal without a message, a success that breaks its promises); under SANITIZE=address the
 * sanitizers check each input as libFuzzer did. One test per harness; each must have seeds. */
#include <dirent.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <cmocka.h>

#define TARGETS(X) X(pgm) X(replay_pgm) X(png) X(board) X(scene) X(reference) X(replay_index) \
    X(modbus_tcp) X(modbus_rtu) X(lc_unpack) X(http_route)
#define DECLARE(name) int fuzz_##name(const uint8_t *data, size_t size);
TARGETS(DECLARE)

static uint8_t input[1 << 20];

/* Each file of dir through fn; how many. */
static unsigned replay_dir(const char *dir, int (*fn)(const uint8_t *, size_t))
{
    DIR *d = opendir(dir);
    if (!d)
        return 0;
    unsigned n = 0;
    for (struct dirent *e; (e = readdir(d));) {
        if (e->d_name[0] == '.')
            continue;
        char path[512];
        snprintf(path, sizeof path, "%s/%s", dir, e->d_name);
        FILE *f = fopen(path, "rb");
        if (!f)
            fail_msg("%s: cannot open", path);
        size_t len = fread(input, 1, sizeof input, f);
        int big = fgetc(f) != EOF;
        fclose(f);
        if (big)
            fail_msg("%s: larger than %zu bytes, expected a small input", path, sizeof input);
        /* a copy exactly as long as the input: the sanitizers see a read past its end */
        uint8_t *copy = malloc(len ? len : 1);
        assert_non_null(copy);
        memcpy(copy, input, len);
        fn(copy, len);
        free(copy);
        n++;
    }
    closedir(d);
    return n;
}

static void replay(const char *name, int (*fn)(const uint8_t *, size_t))
{
    char dir[256];
    snprintf(dir, sizeof dir, "tests/fuzz/corpus/%s", name);
    unsigned seeds = replay_dir(dir, fn);
    snprintf(dir, sizeof dir, "tests/fuzz/regressions/%s", name);
    unsigned regressions = replay_dir(dir, fn);
    print_message("  %s: %u seeds, %u regression inputs\n", name, seeds, regressions);
    if (seeds == 0)
        fail_msg("tests/fuzz/corpus/%s: no seeds, expected the committed corpus", name);
}

#define TEST(name) \
    static void test_##name(void **state) { (void)state; replay(#name, fuzz_##name); }
TARGETS(TEST)
#define ENTRY(name) cmocka_unit_test(test_##name),

int main(void)
{
    const struct CMUnitTest tests[] = {TARGETS(ENTRY)};
    return cmocka_run_group_tests(tests, NULL, NULL);
}
