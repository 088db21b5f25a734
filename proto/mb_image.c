/* The register image and the only code that puts 32-bit values into registers. */
#include "mb_image.h"

#include <assert.h>
#include <math.h>
#include <string.h>

#define QUIET_NAN_BITS 0x7FC00000u

_Static_assert(sizeof(float) == 4, "float must be IEEE-754 binary32");

void mb_pack_u32(uint32_t v, uint16_t w[2])
{
    w[0] = (uint16_t)(v >> 16);
    w[1] = (uint16_t)(v & 0xFFFFu);
}

uint32_t mb_unpack_u32(const uint16_t w[2]) { return (uint32_t)w[0] << 16 | w[1]; }

void mb_pack_f32(float f, uint16_t w[2])
{
    uint32_t u;
    memcpy(&u, &f, sizeof u);
    if (isnan(f))
        u = QUIET_NAN_BITS; /* one NaN on the wire, whatever its payload was */
    mb_pack_u32(u, w);
}

float mb_unpack_f32(const uint16_t w[2])
{
    uint32_t u = mb_unpack_u32(w);
    float f;
    memcpy(&f, &u, sizeof f);
    return f;
}

void mb_image_init(struct mb_image *img, uint32_t fw_version)
{
    memset(img, 0, sizeof *img);
    img->mapping.nb_input_bits = (int)MB_IMAGE_DISCRETE;
    img->mapping.tab_input_bits = img->discrete;
    img->mapping.nb_input_registers = (int)MB_IMAGE_INPUT;
    img->mapping.tab_input_registers = img->input;
    img->mapping.nb_registers = (int)MB_IMAGE_HOLDING;
    img->mapping.tab_registers = img->holding;
    /* no coils: tab_bits stays NULL and the server never lets a coil function reach libmodbus */
    mb_image_set_u32(img, MB_R_MAGIC, 0, MB_MAGIC);
    mb_image_set_u16(img, MB_R_MAP_VERSION, 0, MB_MAP_VERSION);
    mb_image_set_u32(img, MB_R_FW_VERSION, 0, fw_version);
    mb_image_set_u16(img, MB_R_MAX_BINS, 0, MB_MAX_BINS);
    for (unsigned i = 0; i < MB_MAX_BINS; i++) {
        mb_image_set_f32(img, MB_R_THETA_DEG, i, NAN);
        mb_image_set_f32(img, MB_R_P, i, NAN);
        mb_image_set_f32(img, MB_R_P_ERR, i, NAN);
    }
    static const enum mb_reg_id nan_header[] = {MB_R_HG_G, MB_R_HG_G_ERR, MB_R_HG_CHI2_RED,
                                                MB_R_ST_PER_MM, MB_R_SS_PER_MM, MB_R_CENTER_X_PX, MB_R_CENTER_Y_PX};
    for (size_t i = 0; i < sizeof nan_header / sizeof nan_header[0]; i++)
        mb_image_set_f32(img, nan_header[i], 0, NAN);
}

/* The registers of element `index` of entry id. */
static uint16_t *words(struct mb_image *img, enum mb_reg_id id, unsigned index, enum mb_type t)
{
    assert((unsigned)id < MB_R_COUNT);
    const struct mb_reg *r = &mb_regs[id];
    assert(r->type == t && index < r->elements);
    unsigned a = r->address + index * mb_type_words(t);
    if (r->table == MB_INPUT) {
        assert(a + mb_type_words(t) <= MB_IMAGE_INPUT);
        return &img->input[a];
    }
    assert(r->table == MB_HOLDING && a + mb_type_words(t) <= MB_IMAGE_HOLDING);
    return &img->holding[a];
}

static const uint16_t *cwords(const struct mb_image *img, enum mb_reg_id id, unsigned index,
                              enum mb_type t)
{
    return words((struct mb_image *)img, id, index, t);
}

void mb_image_set_u16(struct mb_image *img, enum mb_reg_id id, unsigned index, uint16_t v)
{
    *words(img, id, index, MB_U16) = v;
}

void mb_image_set_u32(struct mb_image *img, enum mb_reg_id id, unsigned index, uint32_t v)
{
    mb_pack_u32(v, words(img, id, index, MB_U32));
}

void mb_image_set_f32(struct mb_image *img, enum mb_reg_id id, unsigned index, double v)
{
    /* out of float range or not finite: NaN, never a silent infinity */
    float f = isfinite(v) && fabs(v) <= 3.4e38 ? (float)v : NAN;
    mb_pack_f32(f, words(img, id, index, MB_F32));
}

void mb_image_set_bit(struct mb_image *img, enum mb_reg_id id, unsigned index, int on)
{
    assert((unsigned)id < MB_R_COUNT);
    const struct mb_reg *r = &mb_regs[id];
    assert(r->type == MB_BIT && r->table == MB_DISCRETE && index < r->elements);
    assert(r->address + index < MB_IMAGE_DISCRETE);
    img->discrete[r->address + index] = on ? 1 : 0;
}

uint16_t mb_image_get_u16(const struct mb_image *img, enum mb_reg_id id, unsigned index)
{
    return *cwords(img, id, index, MB_U16);
}

uint32_t mb_image_get_u32(const struct mb_image *img, enum mb_reg_id id, unsigned index)
{
    return mb_unpack_u32(cwords(img, id, index, MB_U32));
}

float mb_image_get_f32(const struct mb_image *img, enum mb_reg_id id, unsigned index)
{
    return mb_unpack_f32(cwords(img, id, index, MB_F32));
}

int mb_image_get_bit(const struct mb_image *img, enum mb_reg_id id, unsigned index)
{
    const struct mb_reg *r = &mb_regs[id];
    assert(r->type == MB_BIT && index < r->elements);
    return img->discrete[r->address + index];
}

void mb_image_set_text(struct mb_image *img, enum mb_reg_id id, const char *text)
{
    const struct mb_reg *r = &mb_regs[id];
    uint16_t *w = words(img, id, 0, MB_ASCII);
    size_t n = text ? strlen(text) : 0;
    for (unsigned i = 0; i < r->elements; i++) {
        uint16_t v = 0;
        for (unsigned k = 0; k < 2; k++) {
            size_t at = 2u * i + k;
            unsigned char c = at < n ? (unsigned char)text[at] : 0;
            if (at < n && (c < 0x20 || c > 0x7E))
                c = '?';
            v = (uint16_t)(v << 8 | c);
        }
        w[i] = v;
    }
}

int mb_image_get_text(const struct mb_image *img, enum mb_reg_id id, char *out, size_t n)
{
    const struct mb_reg *r = &mb_regs[id];
    const uint16_t *w = cwords(img, id, 0, MB_ASCII);
    size_t len = 0;
    int ended = 0;
    for (unsigned k = 0; k < 2u * r->elements; k++) {
        unsigned char c = (unsigned char)(k % 2 ? w[k / 2] & 0xFFu : w[k / 2] >> 8);
        if (ended && c)
            return -1 - (int)k;
        if (!c)
            ended = 1;
        else if (len + 1 < n)
            out[len++] = (char)c;
    }
    if (n)
        out[len] = '\0';
    return (int)len;
}

void mb_image_put_result(struct mb_image *img, const pc_result *r, const struct mb_result_meta *m)
{
    uint32_t bins = r->bins <= MB_MAX_BINS ? r->bins : MB_MAX_BINS;
    uint16_t info = 0;
    int st_known = r->st_measured && isfinite(r->st_per_mm);
    int abs_ok = r->absolute_ok && isfinite(r->ss_per_mm);
    if (r->fit.ok)
        info |= MB_RESULT_FIT_OK;
    if (st_known)
        info |= MB_RESULT_ST_KNOWN;
    if (m->reference_used)
        info |= MB_RESULT_REFERENCE_USED;
    if (abs_ok)
        info |= MB_RESULT_ABSOLUTE_OK;
    mb_image_set_u16(img, MB_R_RESULT_SEQ, 0, m->result_seq);
    mb_image_set_u16(img, MB_R_BINS, 0, (uint16_t)bins);
    mb_image_set_u16(img, MB_R_N_VALID, 0, (uint16_t)(r->n_valid <= bins ? r->n_valid : bins));
    mb_image_set_u16(img, MB_R_RESULT_INFO, 0, info);
    mb_image_set_u32(img, MB_R_GLOBAL_FLAGS, 0, r->global_flags);
    mb_image_set_f32(img, MB_R_HG_G, 0, r->fit.ok ? r->fit.g : NAN);
    mb_image_set_f32(img, MB_R_HG_G_ERR, 0, r->fit.ok ? r->fit.g_err : NAN);
    mb_image_set_f32(img, MB_R_HG_CHI2_RED, 0, r->fit.ok ? r->fit.chi2_red : NAN);
    mb_image_set_f32(img, MB_R_ST_PER_MM, 0, st_known ? r->st_per_mm : NAN);
    mb_image_set_f32(img, MB_R_SS_PER_MM, 0, abs_ok ? r->ss_per_mm : NAN);
    mb_image_set_f32(img, MB_R_CENTER_X_PX, 0, r->center.found ? r->center.x_px : NAN);
    mb_image_set_f32(img, MB_R_CENTER_Y_PX, 0, r->center.found ? r->center.y_px : NAN);
    mb_image_set_u32(img, MB_R_DURATION_MS, 0, m->duration_ms);
    mb_image_set_u16(img, MB_R_CHANNELS, 0, m->channels > 1 ? m->channels : 1);
    mb_image_set_u16(img, MB_R_CHANNEL, 0, m->channels > 1 ? m->channel : 0);
    for (uint32_t i = 0; i < MB_MAX_BINS; i++) {
        int in = i < bins;
        mb_image_set_f32(img, MB_R_THETA_DEG, i, in ? r->theta_deg[i] : NAN);
        mb_image_set_f32(img, MB_R_P, i, in ? r->p[i] : NAN);
        /* one number per bin for a PLC: the noise and the correction's systematic together */
        mb_image_set_f32(img, MB_R_P_ERR, i, in ? hypot(r->p_err[i], r->p_sys_ms[i]) : NAN);
        mb_image_set_u16(img, MB_R_FLAGS, i, in ? r->flags[i] : 0);
        mb_image_set_bit(img, MB_R_VALID, i, in && r->valid[i]);
    }
}

void mb_image_put_status(struct mb_image *img, enum mb_state state, uint16_t flags,
                         uint16_t error_code, uint16_t progress_pct, uint16_t command_ack)
{
    uint16_t st = (uint16_t)((unsigned)state & MB_STATUS_STATE_MASK);
    int busy = state == MB_STATE_CAPTURING || state == MB_STATE_PROCESSING;
    flags &= (uint16_t)(MB_STATUS_REFERENCE_VALID | MB_STATUS_RESULT_VALID | MB_STATUS_READ_ONLY);
    st |= flags;
    if (busy)
        st |= MB_STATUS_BUSY;
    if (state == MB_STATE_DONE)
        st |= MB_STATUS_DONE;
    if (state == MB_STATE_FAULT)
        st |= MB_STATUS_FAULT;
    mb_image_set_u16(img, MB_R_STATUS, 0, st);
    mb_image_set_u16(img, MB_R_ERROR_CODE, 0, error_code);
    mb_image_set_u16(img, MB_R_PROGRESS_PCT, 0, progress_pct > 100 ? 100 : progress_pct);
    mb_image_set_u16(img, MB_R_COMMAND_ACK, 0, command_ack);
    mb_image_set_u16(img, MB_R_COMMAND_ACK_H, 0, command_ack);
    mb_image_set_bit(img, MB_R_BUSY, 0, busy);
    mb_image_set_bit(img, MB_R_DONE, 0, state == MB_STATE_DONE);
    mb_image_set_bit(img, MB_R_FAULT, 0, state == MB_STATE_FAULT);
    mb_image_set_bit(img, MB_R_REFERENCE_VALID, 0, (flags & MB_STATUS_REFERENCE_VALID) != 0);
    mb_image_set_bit(img, MB_R_RESULT_VALID, 0, (flags & MB_STATUS_RESULT_VALID) != 0);
}
