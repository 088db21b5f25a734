/* tests/fuzz/fuzz_clock.h */
#include "fuzz/fuzz_clock.h"

#include <stddef.h>

static uint64_t fake_ns = 1000000000ull * 1000u; /* an uptime of 1000 s */

int fuzz_clock_gettime(clockid_t id, struct timespec *ts)
{
    (void)id;
    ts->tv_sec = (time_t)(fake_ns / 1000000000ull);
    ts->tv_nsec = (long)(fake_ns % 1000000000ull);
    return 0;
}

void fuzz_clock_advance_ms(uint32_t ms) { fake_ns += (uint64_t)ms * 1000000ull; }

int fuzz_next_chunk(const uint8_t **data, size_t *size, struct fuzz_chunk *c)
{
    if (*size == 0)
        return 0;
    uint8_t h = (*data)[0];
    size_t n = h == 0xFF ? 0 : (size_t)(h & 0x7F);
    if (n > *size - 1)
        n = *size - 1;
    c->bytes = *data + 1;
    c->n = n;
    c->pause_ms = h == 0xFF ? 2000u : (h & 0x80) ? 30u : 1u;
    *data += 1 + n;
    *size -= 1 + n;
    return 1;
}
