/* The Modbus harnesses' clock: tests/fuzz/fuzz.mk compiles proto/mb_server.c a second time with
 * clock_gettime renamed to fuzz_clock_gettime, so an input can make time pass (a line's
 * silence, a byte timeout) without waiting. */
#ifndef FUZZ_CLOCK_H
#define FUZZ_CLOCK_H

#include <stdint.h>
#include <time.h>

int fuzz_clock_gettime(clockid_t id, struct timespec *ts);
void fuzz_clock_advance_ms(uint32_t ms);

/* The inputs of both Modbus harnesses are chunks: a header byte (bits 0-6: how many bytes follow,
 * bit 7: the line falls silent for 30 ms after them; 0xFF: 2 s pass, past every byte timeout),
 * then the bytes. Each chunk ends with 1 ms passing. fuzz_chunk returns the next one, or 0 at
 * the end of data. */
struct fuzz_chunk {
    const uint8_t *bytes;
    size_t n;
    uint32_t pause_ms;
};
int fuzz_next_chunk(const uint8_t **data, size_t *size, struct fuzz_chunk *c);

#endif
