/* Format, controls and limits decisions of the libcamera backend (lc_format.h). */
#include "lc_format.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "hal.h"

static const char *const kOrders[] = {"RGGB", "GRBG", "GBRG", "BGGR"};

static int parse_depth(const char *s, uint32_t *depth, const char **rest)
{
    char *end;
    unsigned long d = strtoul(s, &end, 10);
    if (end == s || (d != 8 && d != 10 && d != 12 && d != 14 && d != 16))
        return -1;
    *depth = (uint32_t)d;
    *rest = end;
    return 0;
}

int lc_format_parse(const char *name, struct lc_format_info *info)
{
    memset(info, 0, sizeof *info);
    if (!name)
        return -ENOTSUP;
    /* PiSP compressed: ORDER_PISP_COMPn or MONO_PISP_COMPn, 8 bits per sample of a 16-bit value */
    const char *comp = strstr(name, "_PISP_COMP");
    if (comp) {
        size_t len = (size_t)(comp - name);
        if (len == 0 || len >= sizeof info->order)
            return -ENOTSUP;
        memcpy(info->order, name, len);
        info->depth = 16;
        info->compressed = 1;
        return -EPROTO;
    }
    const char *rest;
    if (name[0] == 'R' && parse_depth(name + 1, &info->depth, &rest) == 0) {
        snprintf(info->order, sizeof info->order, "MONO");
    } else if (name[0] == 'S' && strlen(name) > 5) {
        for (size_t i = 0; i < 4; i++)
            if (strncmp(name + 1, kOrders[i], 4) == 0)
                snprintf(info->order, sizeof info->order, "%s", kOrders[i]);
        if (!info->order[0] || parse_depth(name + 5, &info->depth, &rest) != 0)
            return -ENOTSUP;
    } else {
        return -ENOTSUP;
    }
    if (strcmp(rest, "") == 0) {
        info->packing = info->depth == 8 ? LC_PACK_U8
                      : info->depth == 16 ? LC_PACK_U16LE_MSB : LC_PACK_U16LE;
        return 0;
    }
    if (strcmp(rest, "_CSI2P") == 0 && (info->depth == 10 || info->depth == 12)) {
        info->packing = info->depth == 10 ? LC_PACK_CSI2P10 : LC_PACK_CSI2P12;
        return 0;
    }
    return -ENOTSUP; /* _IPU3, 14-bit CSI-2, ... */
}

static struct lc_layout layout_of(const struct lc_format_info *fi, uint32_t bit_depth)
{
    struct lc_layout l = {fi->packing, fi->depth};
    if (fi->packing == LC_PACK_U16LE_MSB)
        l.bits = bit_depth; /* the sensor's bits at the top of the container */
    return l;
}

int lc_format_request(const char *const *offered, size_t n, uint32_t bit_depth, char *out,
                      size_t out_len, int *bayer, char *why, size_t why_len)
{
    int best = -1;
    size_t pick = 0;
    struct lc_format_info fi, pfi;
    for (size_t i = 0; i < n; i++) {
        if (lc_format_parse(offered[i], &fi) != 0)
            continue;
        struct lc_layout l = {fi.packing, fi.depth};
        int r = lc_layout_rank(&l, bit_depth, 1);
        if (r >= 0 && (best < 0 || r < best)) {
            best = r;
            pick = i;
            pfi = fi;
        }
    }
    if (best < 0) {
        char list[256] = "";
        size_t used = 0;
        for (size_t i = 0; i < n && used + 2 < sizeof list; i++)
            used += (size_t)snprintf(list + used, sizeof list - used, "%s%s", i ? ", " : "",
                                     offered[i]);
        return hal_errf(-ENOTSUP, why, why_len, "offers no raw format this backend unpacks at %u "
                        "bits; it offers: %s", bit_depth, n ? list : "none");
    }
    *bayer = strcmp(pfi.order, "MONO") != 0;
    if (pfi.packing == LC_PACK_CSI2P10 || pfi.packing == LC_PACK_CSI2P12) {
        if (*bayer)
            snprintf(out, out_len, "S%s%u", pfi.order, pfi.depth);
        else
            snprintf(out, out_len, "R%u", pfi.depth);
    } else {
        snprintf(out, out_len, "%s", offered[pick]);
    }
    return 0;
}

int lc_format_layout(const char *camera, const char *asked, const char *returned,
                     uint32_t bit_depth, struct lc_layout *layout, char *why, size_t why_len)
{
    struct lc_format_info fi;
    int rc = lc_format_parse(returned, &fi);
    if (rc == -EPROTO)
        return hal_errf(-EPROTO, why, why_len,
                        "camera '%s' gives %s (compressed raw) for the %s asked; this backend "
                        "reads uncompressed raw only, expected a libcamera with "
                        "SensorConfiguration (0.2 or later: Raspberry Pi OS's) to build against, "
                        "and bit_depth = the sensor mode's depth (12 on the HQ camera)",
                        camera, returned, asked);
    if (rc)
        return hal_errf(-ENOTSUP, why, why_len, "camera '%s' gives %s for the %s asked, which this "
                        "backend cannot unpack, expected an uncompressed raw or mono format",
                        camera, returned, asked);
    if (fi.depth != bit_depth && fi.depth != 16)
        return hal_errf(-ENOTSUP, why, why_len, "camera '%s' gives %s, %u-bit samples, for the %s "
                        "asked, expected bit_depth = %u or a %u-bit sensor mode", camera,
                        returned, fi.depth, asked, fi.depth, bit_depth);
    *layout = layout_of(&fi, bit_depth);
    return 0;
}

static int listed(const char *const *names, size_t n, const char *want)
{
    for (size_t i = 0; i < n; i++)
        if (names[i] && strcmp(names[i], want) == 0)
            return 1;
    return 0;
}

int lc_plan_controls(const char *camera, const char *const *names, size_t n,
                     struct lc_control_plan *plan, char *why, size_t why_len)
{
    memset(plan, 0, sizeof *plan);
    if (!listed(names, n, "ExposureTime"))
        return hal_errf(-ENOTSUP, why, why_len, "camera '%s' has no manual exposure "
                        "(controls::ExposureTime), expected a sensor whose exposure libcamera "
                        "can set", camera);
    plan->ae_enable = listed(names, n, "AeEnable");
    plan->exposure_mode = listed(names, n, "ExposureTimeMode");
    plan->gain_mode = listed(names, n, "AnalogueGainMode");
    plan->awb_enable = listed(names, n, "AwbEnable");
    plan->gain = listed(names, n, "AnalogueGain");
    plan->frame_duration = listed(names, n, "FrameDurationLimits");
    return 0;
}

int lc_check_exposures(const char *camera, const uint32_t *exposures_us, size_t n,
                       const char *key, int64_t min_us, int64_t max_us, uint32_t width,
                       uint32_t height, char *why, size_t why_len)
{
    for (size_t i = 0; i < n; i++) {
        int64_t us = exposures_us[i];
        int below = min_us > 0 && us < min_us, above = max_us > 0 && us > max_us;
        if (below || above)
            return hal_errf(-ERANGE, why, why_len,
                            "%s: %lld us is %s than camera '%s' can expose in its %ux%u mode "
                            "(%lld to %lld us), expected %s within that range",
                            key, (long long)us, below ? "shorter" : "longer", camera, width,
                            height, (long long)min_us, (long long)max_us, key);
    }
    return 0;
}

int lc_check_gain(const char *camera, double gain, double min, double max, char *why,
                  size_t why_len)
{
    if ((min > 0 && gain < min) || (max > 0 && gain > max))
        return hal_errf(-ERANGE, why, why_len, "analogue_gain: %g is outside the analogue gain "
                        "range of camera '%s', %g to %g, expected analogue_gain within it", gain,
                        camera, min, max);
    return 0;
}
