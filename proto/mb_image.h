/* The register image: what the server answers from. Static arrays laid out by the map, seen by
 * libmodbus through a modbus_mapping_t that points into them (no allocation), written through
 * typed setters that pack 32-bit values high word first (ABCD) by our own code. One thread
 * (the server's) reads and writes it. */
#ifndef MB_IMAGE_H
#define MB_IMAGE_H

#include <modbus.h>
#include <stdint.h>
#include "pc_result.h"
#include "regmap.h"

struct mb_image {
    uint8_t discrete[MB_IMAGE_DISCRETE];     /* one byte per bit, 0 or 1 (libmodbus's layout) */
    uint16_t input[MB_IMAGE_INPUT];
    uint16_t holding[MB_IMAGE_HOLDING];
    modbus_mapping_t mapping;                /* views of the arrays above */
};

/* Zeroes the image, points the mapping at it and fills the identity registers. */
void mb_image_init(struct mb_image *img, uint32_t fw_version);

/* IEEE-754 binary32 and uint32 in two registers, w[0] = bits 31-16 (ABCD). */
void mb_pack_f32(float f, uint16_t w[2]);
float mb_unpack_f32(const uint16_t w[2]);
void mb_pack_u32(uint32_t v, uint16_t w[2]);
uint32_t mb_unpack_u32(const uint16_t w[2]);

/* Element `index` of entry id (0 for a plain value). The type must be the entry's: a mismatch
 * is our bug and asserts. Floats that are not finite are stored as the quiet NaN 0x7FC00000. */
void mb_image_set_u16(struct mb_image *img, enum mb_reg_id id, unsigned index, uint16_t v);
void mb_image_set_u32(struct mb_image *img, enum mb_reg_id id, unsigned index, uint32_t v);
void mb_image_set_f32(struct mb_image *img, enum mb_reg_id id, unsigned index, double v);
void mb_image_set_bit(struct mb_image *img, enum mb_reg_id id, unsigned index, int on);
uint16_t mb_image_get_u16(const struct mb_image *img, enum mb_reg_id id, unsigned index);
uint32_t mb_image_get_u32(const struct mb_image *img, enum mb_reg_id id, unsigned index);
float mb_image_get_f32(const struct mb_image *img, enum mb_reg_id id, unsigned index);
int mb_image_get_bit(const struct mb_image *img, enum mb_reg_id id, unsigned index);
/* An MB_ASCII entry from text: printable ASCII kept, any other byte (a control character,
 * UTF-8) sent as '?', cut at the entry's length, the rest NUL. NULL or "": all NUL. */
void mb_image_set_text(struct mb_image *img, enum mb_reg_id id, const char *text);
/* An MB_ASCII entry as text: the characters before its first NUL into out (NUL-terminated; out
 * holds 2 x elements + 1 bytes at least, else the text is cut at n - 1). Their count, or -1 - k
 * when byte k is not NUL though a NUL came before it (the block is not NUL-padded). */
int mb_image_get_text(const struct mb_image *img, enum mb_reg_id id, char *out, size_t n);

/* What a result says beyond pc_result. */
struct mb_result_meta {
    uint16_t result_seq;
    int reference_used;
    uint32_t duration_ms;
    uint16_t channels;      /* 0 or 1: mono; 3: colour */
    uint16_t channel;       /* the channel r holds (0 r, 1 g, 2 b) */
};

/* The result header, the per-bin tables and the valid bits; entries past r->bins are NaN / 0. */
void mb_image_put_result(struct mb_image *img, const pc_result *r, const struct mb_result_meta *m);

/* The status register and its discrete-input mirrors, from a state and flags. */
void mb_image_put_status(struct mb_image *img, enum mb_state state, uint16_t flags,
                         uint16_t error_code, uint16_t progress_pct, uint16_t command_ack);

#endif
