/* Noise for test frames, independent of the simulator's generator: xorshift64 uniforms in
 * [0, 1) and Box-Muller normals, each caller with its own state. */
#ifndef TEST_NOISE_H
#define TEST_NOISE_H
#include <math.h>
#include <stdint.h>

static inline double tn_uniform(uint64_t *state)
{
    *state ^= *state << 13;
    *state ^= *state >> 7;
    *state ^= *state << 17;
    return (double)(*state >> 11) * (1.0 / 9007199254740992.0);
}

static inline double tn_normal(uint64_t *state)
{
    double u = tn_uniform(state) + 1e-300, v = tn_uniform(state);
    return sqrt(-2 * log(u)) * cos(2 * M_PI * v);
}
#endif
