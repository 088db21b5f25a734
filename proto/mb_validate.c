/* Framing and validation of requests against the map (mb_validate.h). */
#include "mb_validate.h"

#include <errno.h>
#include <math.h>
#include <string.h>

const char *mb_exception_name(int code)
{
    switch (code) {
    case MB_EX_NONE: return "none";
    case MB_EX_ILLEGAL_FUNCTION: return "illegal function";
    case MB_EX_ILLEGAL_ADDRESS: return "illegal data address";
    case MB_EX_ILLEGAL_VALUE: return "illegal data value";
    case MB_EX_SERVER_FAILURE: return "server device failure";
    case MB_EX_BUSY: return "server device busy";
    case MB_EX_GATEWAY_TARGET: return "gateway target failed to respond";
    default: return "?";
    }
}

int mb_pdu_request_length(const uint8_t *pdu, size_t have)
{
    if (have < 1)
        return 0;
    switch (pdu[0]) {
    case 0x01: case 0x02: case 0x03: case 0x04: case 0x05: case 0x06: case 0x08:
        return 5;
    case 0x07: case 0x0B: case 0x0C: case 0x11:
        return 1;
    case 0x0F: case 0x10:
        return have >= 6 ? 6 + pdu[5] : 0;
    case 0x14: case 0x15:
        return have >= 2 ? 2 + pdu[1] : 0;
    case 0x16:
        return 7;
    case 0x17:
        return have >= 10 ? 10 + pdu[9] : 0;
    case 0x18:
        return 3;
    case 0x2B:
        return have >= 2 ? (pdu[1] == MB_MEI_DEVICE_ID ? 4 : -1) : 0;
    default:
        return -1;
    }
}

int mb_mbap_check(const uint8_t hdr[7], size_t *adu_bytes)
{
    unsigned protocol = (unsigned)hdr[2] << 8 | hdr[3];
    unsigned length = (unsigned)hdr[4] << 8 | hdr[5];
    if (protocol != 0)
        return -EPROTO;
    if (length < 2 || length > 1 + MB_PDU_MAX)
        return -EMSGSIZE;
    *adu_bytes = 6 + length;
    return 0;
}

static unsigned be16(const uint8_t *p) { return (unsigned)p[0] << 8 | p[1]; }

/* Every address of [addr, addr + n) mapped in table t; for a write also writable, and no
 * 32-bit value covered in part. */
static int check_addresses(enum mb_table t, unsigned addr, unsigned n, int write, int read_only)
{
    if (addr + n > 65536u)
        return MB_EX_ILLEGAL_ADDRESS;
    for (unsigned a = addr; a < addr + n;) {
        const struct mb_reg *r = mb_reg_at(t, a);
        if (!r)
            return MB_EX_ILLEGAL_ADDRESS;
        unsigned end = r->address + mb_reg_span(r);
        if (write) {
            unsigned w = mb_type_words(r->type);
            if (read_only || r->access != MB_RW)
                return MB_EX_ILLEGAL_ADDRESS;
            /* a write must start and end on whole elements */
            if ((a - r->address) % w != 0 || (end > addr + n && (addr + n - r->address) % w != 0))
                return MB_EX_ILLEGAL_ADDRESS;
        }
        a = end;
    }
    return MB_EX_NONE;
}

static int value_ok(const struct mb_reg *r, const uint8_t *v)
{
    double x;
    if (r->check == MB_CHECK_TEXT) /* two bytes: printable ASCII or NUL */
        return r->type == MB_ASCII && (v[0] == 0 || (v[0] >= 0x20 && v[0] <= 0x7E)) &&
               (v[1] == 0 || (v[1] >= 0x20 && v[1] <= 0x7E));
    switch (r->type) {
    case MB_U16: x = be16(v); break;
    case MB_U32: x = (double)((uint32_t)be16(v) << 16 | be16(v + 2)); break;
    case MB_F32: {
        uint32_t u = (uint32_t)be16(v) << 16 | be16(v + 2);
        float f;
        memcpy(&f, &u, sizeof f);
        if (!isfinite(f))
            return 0;
        x = f;
        break;
    }
    default: return 0;
    }
    switch (r->check) {
    case MB_CHECK_NONE: return 1;
    case MB_CHECK_RANGE: return (r->min_open ? x > r->min : x >= r->min) && x <= r->max;
    case MB_CHECK_COMMAND: return x <= 65535 && mb_command_find((uint16_t)x) != NULL;
    case MB_CHECK_TEXT: break;
    }
    return 0;
}

/* Values of a write whose addresses passed check_addresses: each element whole. */
static int check_values(unsigned addr, unsigned n, const uint8_t *values)
{
    for (unsigned a = addr; a < addr + n;) {
        const struct mb_reg *r = mb_reg_at(MB_HOLDING, a);
        unsigned w = mb_type_words(r->type);
        if (!value_ok(r, values + 2 * (a - addr)))
            return MB_EX_ILLEGAL_VALUE;
        a += w;
    }
    return MB_EX_NONE;
}

int mb_check_request(const uint8_t *pdu, size_t len, int read_only, struct mb_request *out)
{
    memset(out, 0, sizeof *out);
    if (len < 1 || len > MB_PDU_MAX)
        return MB_EX_ILLEGAL_VALUE;
    out->function = pdu[0];
    switch (pdu[0]) {
    case MB_FC_READ_DISCRETE:
    case MB_FC_READ_HOLDING:
    case MB_FC_READ_INPUT: {
        if (len != 5)
            return MB_EX_ILLEGAL_VALUE;
        unsigned addr = be16(pdu + 1), n = be16(pdu + 3);
        unsigned max = pdu[0] == MB_FC_READ_DISCRETE ? MB_MAX_READ_BITS : MB_MAX_READ_REGS;
        if (n < 1 || n > max)
            return MB_EX_ILLEGAL_VALUE;
        out->table = pdu[0] == MB_FC_READ_DISCRETE ? MB_DISCRETE
                   : pdu[0] == MB_FC_READ_HOLDING ? MB_HOLDING : MB_INPUT;
        out->address = (uint16_t)addr;
        out->quantity = (uint16_t)n;
        return check_addresses(out->table, addr, n, 0, read_only);
    }
    case MB_FC_WRITE_SINGLE: {
        if (len != 5)
            return MB_EX_ILLEGAL_VALUE;
        unsigned addr = be16(pdu + 1);
        out->table = MB_HOLDING;
        out->address = (uint16_t)addr;
        out->quantity = 1;
        out->write = 1;
        out->values = pdu + 3;
        int ex = check_addresses(MB_HOLDING, addr, 1, 1, read_only);
        return ex ? ex : check_values(addr, 1, out->values);
    }
    case MB_FC_WRITE_MULTIPLE: {
        if (len < 6)
            return MB_EX_ILLEGAL_VALUE;
        unsigned addr = be16(pdu + 1), n = be16(pdu + 3), bytes = pdu[5];
        if (n < 1 || n > MB_MAX_WRITE_REGS || bytes != 2 * n || len != 6 + bytes)
            return MB_EX_ILLEGAL_VALUE;
        out->table = MB_HOLDING;
        out->address = (uint16_t)addr;
        out->quantity = (uint16_t)n;
        out->write = 1;
        out->values = pdu + 6;
        int ex = check_addresses(MB_HOLDING, addr, n, 1, read_only);
        return ex ? ex : check_values(addr, n, out->values);
    }
    case MB_FC_REPORT_SERVER_ID:
        return len == 1 ? MB_EX_NONE : MB_EX_ILLEGAL_VALUE;
    case MB_FC_MEI:
        if (len < 2 || pdu[1] != MB_MEI_DEVICE_ID)
            return MB_EX_ILLEGAL_FUNCTION;
        if (len != 4)
            return MB_EX_ILLEGAL_VALUE;
        out->mei_read_code = pdu[2];
        out->mei_object_id = pdu[3];
        /* basic identification only: stream (1) and individual (4) access */
        if (pdu[2] != 1 && pdu[2] != 4)
            return MB_EX_ILLEGAL_VALUE;
        if (pdu[2] == 4 && pdu[3] > 2)
            return MB_EX_ILLEGAL_ADDRESS;
        return MB_EX_NONE;
    default:
        return MB_EX_ILLEGAL_FUNCTION;
    }
}

uint16_t mb_crc16(const uint8_t *p, size_t n)
{
    uint16_t crc = 0xFFFF;
    for (size_t i = 0; i < n; i++) {
        crc ^= p[i];
        for (int b = 0; b < 8; b++)
            crc = (crc & 1u) ? (uint16_t)((crc >> 1) ^ 0xA001u) : (uint16_t)(crc >> 1);
    }
    return crc;
}
