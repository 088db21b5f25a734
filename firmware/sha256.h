/* SHA-256 (FIPS 180-4) of memory and of files, for the provenance the JSON records. */
#ifndef SHA256_H
#define SHA256_H

#include <stddef.h>
#include <stdint.h>
#include "fw_util.h"

#define FW_SHA256_HEX_LEN 65 /* 64 hex digits and the NUL */

struct fw_sha256 {
    uint32_t h[8];
    uint64_t total_bytes;
    unsigned char block[64];
    size_t used;
    int portable; /* 1: the portable compression whatever the CPU has */
};

/* The fastest compression the CPU has; _portable: the portable C one, the reference. */
void fw_sha256_init(struct fw_sha256 *c);
void fw_sha256_init_portable(struct fw_sha256 *c);
/* What fw_sha256_init uses on this CPU, for the bench and the tests' messages. */
const char *fw_sha256_engine(void);
void fw_sha256_update(struct fw_sha256 *c, const void *data, size_t n);
/* The digest as 64 lower-case hex digits. */
void fw_sha256_final_hex(struct fw_sha256 *c, char hex[FW_SHA256_HEX_LEN]);
/* The digest of a whole file. 0 or -errno, the file named in err. */
FW_MUST_CHECK int fw_sha256_file(const char *path, char hex[FW_SHA256_HEX_LEN], char *err,
                                 size_t err_len);

#endif
