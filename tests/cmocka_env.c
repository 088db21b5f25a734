/* Linked into every suite (tests/tests.mk), not into the benchmarks: TEST_FILTER=PATTERN in the
 * environment runs only the tests whose names match it (cmocka 1.1.5's cmocka_set_test_filter,
 * wildcards * and ?), e.g. TEST_FILTER='test_hg*' build/tests/test_golden_render, or
 * make test TEST_SUITES=test_golden_render TEST_FILTER=test_hg09. Unset or empty: every test. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <cmocka.h>

/* before main, so no suite's main has to call it */
__attribute__((constructor)) static void tu_test_filter_from_env(void)
{
    const char *pattern = getenv("TEST_FILTER");
    if (pattern && *pattern)
        cmocka_set_test_filter(pattern);
}
