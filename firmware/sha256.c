/* SHA-256 after FIPS 180-4, section 6.2: the portable compression, and the CPUs' own SHA-256
 * instructions where they exist (x86 SHA extensions, Armv8 SHA2: the Pi 5's Cortex-A76), chosen
 * once at run time. The portable one is the reference the others are tested against. */
#include "sha256.h"

#include <errno.h>
#include <stdio.h>
#include <string.h>
#if defined(__x86_64__)
#include <cpuid.h>
#include <immintrin.h>
#elif defined(__aarch64__)
#include <arm_neon.h>
#include <sys/auxv.h>
#ifndef HWCAP_SHA2
#define HWCAP_SHA2 (1 << 6)
#endif
#endif

static const uint32_t K[64] = {
    0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4, 0xab1c5ed5,
    0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe, 0x9bdc06a7, 0xc19bf174,
    0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f, 0x4a7484aa, 0x5cb0a9dc, 0x76f988da,
    0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7, 0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967,
    0x27b70a85, 0x2e1b2138, 0x4d2c6dfc, 0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85,
    0xa2bfe8a1, 0xa81a664b, 0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070,
    0x19a4c116, 0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
    0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7, 0xc67178f2};

static uint32_t rotr(uint32_t x, unsigned n) { return (x >> n) | (x << (32 - n)); }

static void compress(uint32_t h[8], const unsigned char *p)
{
    uint32_t w[64], s[8];
    for (int i = 0; i < 16; i++)
        w[i] = (uint32_t)p[4 * i] << 24 | (uint32_t)p[4 * i + 1] << 16 |
               (uint32_t)p[4 * i + 2] << 8 | (uint32_t)p[4 * i + 3];
    for (int i = 16; i < 64; i++) {
        uint32_t s0 = rotr(w[i - 15], 7) ^ rotr(w[i - 15], 18) ^ (w[i - 15] >> 3);
        uint32_t s1 = rotr(w[i - 2], 17) ^ rotr(w[i - 2], 19) ^ (w[i - 2] >> 10);
        w[i] = w[i - 16] + s0 + w[i - 7] + s1;
    }
    memcpy(s, h, sizeof s);
    for (int i = 0; i < 64; i++) {
        uint32_t S1 = rotr(s[4], 6) ^ rotr(s[4], 11) ^ rotr(s[4], 25);
        uint32_t ch = (s[4] & s[5]) ^ (~s[4] & s[6]);
        uint32_t t1 = s[7] + S1 + ch + K[i] + w[i];
        uint32_t S0 = rotr(s[0], 2) ^ rotr(s[0], 13) ^ rotr(s[0], 22);
        uint32_t maj = (s[0] & s[1]) ^ (s[0] & s[2]) ^ (s[1] & s[2]);
        uint32_t t2 = S0 + maj;
        memmove(s + 1, s, 7 * sizeof s[0]);
        s[4] += t1;
        s[0] = t1 + t2;
    }
    for (int i = 0; i < 8; i++)
        h[i] += s[i];
}

static void compress_portable(uint32_t h[8], const unsigned char *p, size_t blocks)
{
    for (size_t b = 0; b < blocks; b++) compress(h, p + 64 * b);
}

#if defined(__x86_64__)
/* The state as the instructions hold it: ABEF and CDGH, four rounds per pair of sha256rnds2. */
__attribute__((target("sha,sse4.1,ssse3"))) static void compress_x86(uint32_t h[8],
                                                                     const unsigned char *p,
                                                                     size_t blocks)
{
    const __m128i swap = _mm_set_epi64x(0x0c0d0e0f08090a0bLL, 0x0405060700010203LL);
    __m128i dcba = _mm_loadu_si128((const __m128i *)(const void *)&h[0]);
    __m128i hgfe = _mm_loadu_si128((const __m128i *)(const void *)&h[4]);
    __m128i cdab = _mm_shuffle_epi32(dcba, 0xB1);
    __m128i efgh = _mm_shuffle_epi32(hgfe, 0x1B);
    __m128i abef = _mm_alignr_epi8(cdab, efgh, 8);
    __m128i cdgh = _mm_blend_epi16(efgh, cdab, 0xF0);
    for (size_t b = 0; b < blocks; b++, p += 64) {
        __m128i w[16];
        for (int i = 0; i < 4; i++)
            w[i] = _mm_shuffle_epi8(_mm_loadu_si128((const __m128i *)(const void *)(p + 16 * i)), swap);
        for (int i = 4; i < 16; i++) {
            __m128i t = _mm_add_epi32(_mm_sha256msg1_epu32(w[i - 4], w[i - 3]),
                                      _mm_alignr_epi8(w[i - 1], w[i - 2], 4));
            w[i] = _mm_sha256msg2_epu32(t, w[i - 1]);
        }
        const __m128i abef0 = abef, cdgh0 = cdgh;
        for (int i = 0; i < 16; i++) {
            __m128i wk = _mm_add_epi32(w[i], _mm_loadu_si128((const __m128i *)(const void *)&K[4 * i]));
            cdgh = _mm_sha256rnds2_epu32(cdgh, abef, wk);
            abef = _mm_sha256rnds2_epu32(abef, cdgh, _mm_shuffle_epi32(wk, 0x0E));
        }
        abef = _mm_add_epi32(abef, abef0);
        cdgh = _mm_add_epi32(cdgh, cdgh0);
    }
    __m128i feba = _mm_shuffle_epi32(abef, 0x1B);
    __m128i dchg = _mm_shuffle_epi32(cdgh, 0xB1);
    _mm_storeu_si128((__m128i *)(void *)&h[0], _mm_blend_epi16(feba, dchg, 0xF0));
    _mm_storeu_si128((__m128i *)(void *)&h[4], _mm_alignr_epi8(dchg, feba, 8));
}

static int cpu_has_sha(void)
{
    unsigned a, b, c, d;
    if (!__get_cpuid_count(7, 0, &a, &b, &c, &d)) return 0;
    int sha = (b >> 29) & 1;
    if (!__get_cpuid(1, &a, &b, &c, &d)) return 0;
    return sha && (c >> 19) & 1 && (c >> 9) & 1; /* and SSE4.1, SSSE3 */
}
#elif defined(__aarch64__)
__attribute__((target("+crypto"))) static void compress_arm(uint32_t h[8], const unsigned char *p,
                                                            size_t blocks)
{
    uint32x4_t abcd = vld1q_u32(&h[0]), efgh = vld1q_u32(&h[4]);
    for (size_t b = 0; b < blocks; b++, p += 64) {
        uint32x4_t w[16];
        for (int i = 0; i < 4; i++) w[i] = vreinterpretq_u32_u8(vrev32q_u8(vld1q_u8(p + 16 * i)));
        for (int i = 4; i < 16; i++)
            w[i] = vsha256su1q_u32(vsha256su0q_u32(w[i - 4], w[i - 3]), w[i - 2], w[i - 1]);
        const uint32x4_t abcd0 = abcd, efgh0 = efgh;
        for (int i = 0; i < 16; i++) {
            uint32x4_t wk = vaddq_u32(w[i], vld1q_u32(&K[4 * i])), prev = abcd;
            abcd = vsha256hq_u32(abcd, efgh, wk);
            efgh = vsha256h2q_u32(efgh, prev, wk);
        }
        abcd = vaddq_u32(abcd, abcd0);
        efgh = vaddq_u32(efgh, efgh0);
    }
    vst1q_u32(&h[0], abcd);
    vst1q_u32(&h[4], efgh);
}

static int cpu_has_sha(void) { return (getauxval(AT_HWCAP) & HWCAP_SHA2) != 0; }
#else
static int cpu_has_sha(void) { return 0; }
#endif

typedef void (*compress_fn)(uint32_t h[8], const unsigned char *p, size_t blocks);

static compress_fn engine(int portable)
{
#if defined(__x86_64__)
    if (!portable && cpu_has_sha()) return compress_x86;
#elif defined(__aarch64__)
    if (!portable && cpu_has_sha()) return compress_arm;
#else
    (void)portable;
#endif
    return compress_portable;
}

const char *fw_sha256_engine(void)
{
    if (engine(0) == compress_portable) return "portable C";
#if defined(__x86_64__)
    return "x86 SHA extensions";
#else
    return "Armv8 SHA2 instructions";
#endif
}

static void init(struct fw_sha256 *c, int portable)
{
    static const uint32_t h0[8] = {0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a,
                                   0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19};
    memcpy(c->h, h0, sizeof h0);
    c->total_bytes = 0;
    c->used = 0;
    c->portable = portable;
}

void fw_sha256_init(struct fw_sha256 *c) { init(c, 0); }
void fw_sha256_init_portable(struct fw_sha256 *c) { init(c, 1); }

void fw_sha256_update(struct fw_sha256 *c, const void *data, size_t n)
{
    const unsigned char *p = data;
    const compress_fn run = engine(c->portable);
    c->total_bytes += n;
    if (c->used > 0) {
        size_t take = 64 - c->used < n ? 64 - c->used : n;
        memcpy(c->block + c->used, p, take);
        c->used += take;
        p += take;
        n -= take;
        if (c->used < 64) return;
        run(c->h, c->block, 1);
        c->used = 0;
    }
    /* whole blocks straight from the caller's bytes, the rest kept */
    if (n >= 64) {
        run(c->h, p, n / 64);
        p += n / 64 * 64;
        n %= 64;
    }
    memcpy(c->block, p, n);
    c->used = n;
}

void fw_sha256_final_hex(struct fw_sha256 *c, char hex[FW_SHA256_HEX_LEN])
{
    uint64_t bits = c->total_bytes * 8u;
    unsigned char pad[72] = {0x80};
    size_t npad = (c->used < 56 ? 56 : 120) - c->used;
    for (int i = 0; i < 8; i++)
        pad[npad + (size_t)i] = (unsigned char)(bits >> (56 - 8 * i));
    fw_sha256_update(c, pad, npad + 8);
    for (int i = 0; i < 8; i++)
        snprintf(hex + 8 * i, 9, "%08x", (unsigned)c->h[i]);
}

int fw_sha256_file(const char *path, char hex[FW_SHA256_HEX_LEN], char *err, size_t err_len)
{
    FILE *fp = fopen(path, "rb");
    if (!fp)
        return fw_errf(-errno, err, err_len, "%s: cannot open for its SHA-256: %s", path,
                       strerror(errno));
    struct fw_sha256 c;
    unsigned char buf[16384];
    size_t n;
    fw_sha256_init(&c);
    while ((n = fread(buf, 1, sizeof buf, fp)) > 0)
        fw_sha256_update(&c, buf, n);
    int bad = ferror(fp);
    fclose(fp);
    if (bad)
        return fw_errf(-EIO, err, err_len, "%s: read error while hashing", path);
    fw_sha256_final_hex(&c, hex);
    return 0;
}
