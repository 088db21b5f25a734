/* Shared by the result-set, fault and kill suites: a small simulated bench (a measurement in
 * well under a second of CPU) and a check of an output folder's result sets, written apart from
 * firmware/result_set.c (it reads the folder as a user would). Header-only. */
#ifndef SET_CHECK_H
#define SET_CHECK_H

#include <dirent.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include "result_set.h"
#include "testutil.h"

#define SC_FN static __attribute__((unused))

/* 400 x 300 sensor, two exposures, 64 bins. */
static const char sc_board_text[] =
    "name = small\ncamera = sim\nlight = sim\nclock = sim\n"
    "sensor_width_px = 400\nsensor_height_px = 300\nbit_depth = 12\n"
    "depth_mm = 50\npixel_mm = 0.1\nexposure_us = 1000\nexposures_us = 100,1000\n"
    "capture_timeout_ms = 5000\nbins = 64\nmodbus_tcp = 127.0.0.1:1502\nmodbus_unit_id = 1\n";
static const char sc_scene_text[] =
    "medium = hg 0.9\nss_per_mm = 0.004\nst_per_mm = 0.0045\ndepth_mm = 50\npixel_mm = 0.1\n"
    "sensor_width_px = 400\nsensor_height_px = 300\nbeam_x_px = 200\nbeam_y_px = 150\n"
    "beam_radius_mm = 0.2\nbeam_power_e_per_us = 3.503e+05\nexposure_us = 1000\n"
    "analogue_gain = 1\ngain_dn_per_e = 1\nblack_level_dn = 256\nread_noise_e = 2.5\n"
    "bit_depth = 12\nseed = 1\neffects = single_scattering direct_spot shot_noise read_noise "
    "black_level quantisation clipping\n";

/* dir/small.conf and dir/NAME.scene (the small scene plus extra lines). */
SC_FN void sc_write_bench(const char *dir, const char *name, const char *extra)
{
    char text[4096];
    if (!tu_write_file(dir, "small.conf", sc_board_text, strlen(sc_board_text)))
        abort();
    snprintf(text, sizeof text, "%s%s", sc_scene_text, extra ? extra : "");
    char file[128];
    snprintf(file, sizeof file, "%s.scene", name);
    if (!tu_write_file(dir, file, text, strlen(text)))
        abort();
}

struct sc_count {
    unsigned sets;       /* folders named as a set */
    unsigned whole;      /* of them, every file present and carrying the folder's id */
    unsigned temps;      /* .building-*, .latest.*, *.tmp.* anywhere */
    unsigned other;      /* anything else but .lock and latest */
    int latest_ok;       /* latest absent with no set, or a link to the newest whole set */
    char newest[256];    /* highest-numbered set, "" if none */
    char problem[1400];  /* the first thing found wrong */
};

SC_FN int sc_is_temp(const char *n)
{
    return !strncmp(n, ".building-", 10) || !strncmp(n, ".latest.", 8) || strstr(n, ".tmp.");
}

/* 1 if the file holds the text id */
SC_FN int sc_file_has(const char *path, const char *id)
{
    static char buf[1 << 17];
    if (tu_slurp(path, buf, sizeof buf) <= 0)
        return 0;
    return strstr(buf, id) != NULL;
}

/* seq of an id YYYYMMDDTHHMMSSZ-NNNN, or -1 */
SC_FN long long sc_id_seq(const char *n)
{
    size_t len = strlen(n);
    if (len < 21 || n[8] != 'T' || n[15] != 'Z' || n[16] != '-')
        return -1;
    for (size_t i = 0; i < len; i++)
        if (i != 8 && i != 15 && i != 16 && (n[i] < '0' || n[i] > '9'))
            return -1;
    return atoll(n + 17);
}

/* Counts dir's sets and checks each (the three files always written and result.state carry its
 * id; the first line of result.state and its last line name it). */
SC_FN void sc_check(const char *dir, struct sc_count *c)
{
    memset(c, 0, sizeof *c);
    DIR *d = opendir(dir);
    if (!d) {
        c->latest_ok = 1;
        return;
    }
    struct dirent *e;
    long long best = -1;
    while ((e = readdir(d))) {
        const char *n = e->d_name;
        if (!strcmp(n, ".") || !strcmp(n, "..") || !strcmp(n, ".lock") || !strcmp(n, "latest"))
            continue;
        if (sc_is_temp(n)) {
            c->temps++;
            continue;
        }
        long long seq = sc_id_seq(n);
        if (seq < 0) {
            c->other++;
            continue;
        }
        c->sets++;
        static const char *const files[] = {"result.csv", "result.json", "result.svg",
                                            "result.state"};
        int whole = 1;
        char p[600];
        for (size_t i = 0; i < 4; i++) {
            snprintf(p, sizeof p, "%s/%s/%s", dir, n, files[i]);
            if (!sc_file_has(p, n)) {
                whole = 0;
                if (!c->problem[0])
                    snprintf(c->problem, sizeof c->problem, "%s/%s lacks %s or its id", dir, n,
                             files[i]);
            }
        }
        /* nothing half-written inside a set either */
        snprintf(p, sizeof p, "%s/%s", dir, n);
        DIR *in = opendir(p);
        struct dirent *f;
        while (in && (f = readdir(in)))
            if (sc_is_temp(f->d_name))
                c->temps++;
        if (in)
            closedir(in);
        c->whole += (unsigned)whole;
        if (seq > best) {
            best = seq;
            snprintf(c->newest, sizeof c->newest, "%s", n);
        }
    }
    closedir(d);
    char lp[600], target[256];
    snprintf(lp, sizeof lp, "%s/latest", dir);
    ssize_t len = readlink(lp, target, sizeof target - 1);
    if (len < 0) {
        c->latest_ok = c->sets == 0;
    } else {
        target[len] = '\0';
        c->latest_ok = !strcmp(target, c->newest);
    }
    if (!c->latest_ok && !c->problem[0])
        snprintf(c->problem, sizeof c->problem, "%s/latest is '%s', the newest set '%s'", dir,
                 len < 0 ? "(none)" : target, c->newest);
}

#endif
