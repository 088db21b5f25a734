/* The subcommands: files in, devices in, results out. The frame buffers, the measurement and
 * its result are measurement.c's statics; the reference buffers here are static too. */
#include "commands.h"

#include <errno.h>
#include <math.h>
#include <string.h>
#include <time.h>
#include "atomic_file.h"
#include "backends.h"
#include "board.h"
#include "light_latency.h"
#include "fw_config.h"
#include "measurement.h"
#include "thread_pool.h"
#include "pgm.h"
#include "progress.h"
#include "reference_file.h"
#include "replay/replay.h"
#include "report.h"
#include "result_set.h"
#include "serve.h"
#include "sim/sim.h"

static int fail(FILE *errs, int code, const char *msg)
{
    fprintf(errs, "phasecam: %s\n", msg);
    return code;
}

/* Writes the files asked for (NULL paths skipped); reports each; returns the worst exit code. */
static int write_results(FILE *out, FILE *errs, const struct fw_channels *c, const pc_settings *s,
                         const struct fw_report_meta *meta, const char *csv, const char *json,
                         const char *svg)
{
    char err[FW_ERR_MAX], wrote[3 * PATH_MAX + 16] = "";
    int code = FW_EXIT_OK, rc;
    const char *paths[3] = {csv, json, svg};
    for (int i = 0; i < 3; i++) {
        if (!paths[i])
            continue;
        if (i == 0)
            rc = fw_report_csv_channels(paths[i], c, err, sizeof err);
        else if (i == 1)
            rc = fw_report_json_channels(paths[i], c, s, meta, err, sizeof err);
        else
            rc = fw_report_svg_channels(paths[i], c, meta, err, sizeof err);
        if (rc) {
            fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
            if (code == FW_EXIT_OK || fw_exit_status(rc, FW_ORIGIN_INPUT) == FW_EXIT_FAIL)
                code = fw_exit_status(rc, FW_ORIGIN_INPUT);
            continue;
        }
        fw_join(wrote, sizeof wrote, ", ", paths[i]);
    }
    if (wrote[0])
        fprintf(out, "wrote %s\n", wrote);
    return code;
}

/* The Mitsuba tabphase and the absolute-scattering CSV, each when asked for. */
static int write_extras(FILE *out, FILE *errs, const struct fw_channels *c, const char *tabphase,
                        const char *beta)
{
    char err[FW_ERR_MAX];
    int code = FW_EXIT_OK, rc;
    if (tabphase) {
        if ((rc = fw_report_tabphase_channels(tabphase, c, err, sizeof err)))
            code = fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
        else
            fprintf(out, "wrote %s\n", tabphase);
    }
    if (beta) {
        if ((rc = fw_report_beta_csv_channels(beta, c, err, sizeof err)))
            code = fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
        else
            fprintf(out, "wrote %s\n", beta);
    }
    return code;
}

/* ---- provenance: every input file with its SHA-256 ---- */
static struct fw_report_file input_files[3 * FW_MAX_INPUTS + 4];
static uint32_t n_input_files;

static int add_input_file(const char *role, const char *path, uint32_t exposure_us, char *err,
                          size_t err_len)
{
    if (!path)
        return 0;
    if (n_input_files >= sizeof input_files / sizeof input_files[0])
        return fw_errf(-EINVAL, err, err_len, "more than %zu input files",
                       sizeof input_files / sizeof input_files[0]);
    struct fw_report_file *f = &input_files[n_input_files];
    *f = (struct fw_report_file){role, path, exposure_us, ""};
    int rc = fw_sha256_file(path, f->sha256, err, err_len);
    if (!rc)
        n_input_files++;
    return rc;
}

static int add_input_list(const char *role, const struct fw_input_list *l, char *err,
                          size_t err_len)
{
    int rc = 0;
    for (uint32_t i = 0; i < l->n && !rc; i++)
        rc = add_input_file(role, l->item[i].path, l->item[i].exposure_us, err, err_len);
    return rc;
}

/* ---- measure from files: the measurement loop with PGM files as its pair source ---- */
struct file_source {
    const struct fw_input_list *frames, *darks;
    struct fw_pgm_info shape;        /* of the first frame read: every file must match it */
    const char *shape_name;
    int have_shape;
    /* the frame buffer already holds this file (read for its size): its first pair takes it
     * without reading it again; any other frame read overwrites the buffer and clears it */
    const char *preloaded;
    struct fw_pgm_info preloaded_info;
    /* the first frame's Bayer order (enum hal_cfa, a raw file's CFA pattern; NONE: none said):
     * every later frame that says one must say the same */
    uint32_t cfa;
    const char *cfa_name;
};

static uint32_t nominal_exposure(const struct fw_input *in) { return in->exposure_us ? in->exposure_us : 1; }

/* An input image: PGM through pgm.c, PNG and camera raw through the replay backend's readers;
 * info->maxval is the saturation level (a PNG's sBIT or a raw file's white level), *cfa the
 * raw file's Bayer order from its CFA pattern (enum hal_cfa; NONE for PGM, PNG and mono raw). */
static int read_image(const char *path, uint16_t *buf, struct fw_pgm_info *info, uint32_t *cfa,
                      char *err, size_t err_len)
{
    enum hal_image_format f;
    *cfa = HAL_CFA_NONE;
    int rc = hal_image_sniff(path, &f, err, err_len);
    if (rc) return rc;
    if (f == HAL_IMAGE_PGM)
        return fw_pgm_read(path, buf, FW_FRAME_MAX_SAMPLES, info, err, err_len);
    struct hal_image_info hi;
    if ((rc = hal_image_read(path, buf, FW_FRAME_MAX_SAMPLES, &hi, err, err_len))) return rc;
    if (!(hi.saturation_dn >= 1 && hi.saturation_dn <= 65535))
        return fw_errf(-EINVAL, err, err_len, "%s: saturation level %g, expected 1 to 65535", path,
                       hi.saturation_dn);
    *info = (struct fw_pgm_info){hi.width, hi.height, (uint32_t)hi.saturation_dn, 2, 0};
    *cfa = hi.cfa <= HAL_CFA_GBRG ? hi.cfa : HAL_CFA_NONE;
    return 0;
}

static int read_checked(struct file_source *fs, const char *path, uint16_t *buf, char *err,
                        size_t err_len)
{
    struct fw_pgm_info info;
    uint32_t cfa = fs->cfa;
    int rc = 0;
    if (buf == fw_frame_buffer() && fs->preloaded && !strcmp(fs->preloaded, path))
        info = fs->preloaded_info;
    else
        rc = read_image(path, buf, &info, &cfa, err, err_len);
    if (buf == fw_frame_buffer()) fs->preloaded = NULL;
    if (rc) return rc;
    if (buf == fw_frame_buffer() && cfa != HAL_CFA_NONE && fs->cfa != HAL_CFA_NONE && cfa != fs->cfa)
        return fw_errf(-EINVAL, err, err_len, "%s: CFA pattern %s, but %s's is %s, expected the "
                       "frames of one sensor", path, pc_cfa_name((int)cfa), fs->cfa_name,
                       pc_cfa_name((int)fs->cfa));
    if (!fs->have_shape) {
        fs->shape = info;
        fs->shape_name = path;
        fs->have_shape = 1;
        return 0;
    }
    return fw_pgm_same_shape(path, &info, fs->shape_name, &fs->shape, err, err_len);
}

static int file_pair(void *ctx, uint32_t exposure_us, uint32_t index, pc_frame *frame,
                     pc_frame *dark, char *err, size_t err_len)
{
    struct file_source *fs = ctx;
    const struct fw_input *f = NULL, *d = NULL;
    for (uint32_t i = 0, seen = 0; i < fs->frames->n; i++)
        if (nominal_exposure(&fs->frames->item[i]) == exposure_us && seen++ == index) {
            f = &fs->frames->item[i];
            break;
        }
    for (uint32_t i = 0; i < fs->darks->n && !d; i++)
        if (nominal_exposure(&fs->darks->item[i]) == exposure_us) d = &fs->darks->item[i];
    if (!d && fs->darks->n == 1 && fs->darks->item[0].exposure_us == 0) d = &fs->darks->item[0];
    if (!f)
        return fw_errf(-EINVAL, err, err_len, "no frame %u at exposure %u us", index, exposure_us);
    if (!d)
        return fw_errf(-EINVAL, err, err_len,
                       "no --dark for exposure %u us (%s), expected a dark FILE:%u or one dark "
                       "without an exposure for all", exposure_us, f->path, exposure_us);
    uint16_t *fb = fw_frame_buffer(), *db = fw_dark_buffer();
    int rc = read_checked(fs, f->path, fb, err, err_len);
    if (!rc) rc = read_checked(fs, d->path, db, err, err_len);
    if (rc) return rc;
    double sat = (double)fs->shape.maxval;
    *frame = (pc_frame){fb, PC_PIXFMT_U16, fs->shape.width, fs->shape.height, fs->shape.width, sat};
    *dark = *frame;
    dark->data = db;
    return 0;
}

/* The bracket a list of inputs describes: its exposures and frames per exposure. */
static int bracket_from_inputs(const struct fw_input_list *l, const char *flag,
                                pc_bracket *p, char *err, size_t err_len)
{
    pc_bracket_single(p, 1);
    p->n_exposures = 0;
    uint32_t with = 0;
    for (uint32_t i = 0; i < l->n; i++) with += l->item[i].exposure_us != 0;
    if (with != 0 && with != l->n)
        return fw_errf(-EINVAL, err, err_len, "--%s: give every file an exposure (FILE:US) or none", flag);
    uint32_t counts[FW_MAX_EXPOSURES] = {0};
    for (uint32_t i = 0; i < l->n; i++) {
        uint32_t e = nominal_exposure(&l->item[i]), k = 0;
        while (k < p->n_exposures && p->exposures_us[k] != e) k++;
        if (k == p->n_exposures) {
            if (k == FW_MAX_EXPOSURES)
                return fw_errf(-EINVAL, err, err_len, "--%s: more than %d exposures, expected at most %d",
                               flag, FW_MAX_EXPOSURES, FW_MAX_EXPOSURES);
            p->exposures_us[p->n_exposures++] = e;
        }
        counts[k]++;
    }
    for (uint32_t k = 1; k < p->n_exposures; k++)
        if (counts[k] != counts[0])
            return fw_errf(-EINVAL, err, err_len,
                           "--%s: exposure %u us has %u files but %u us has %u, expected the same "
                           "number at every exposure", flag, p->exposures_us[k], counts[k],
                           p->exposures_us[0], counts[0]);
    if (counts[0] > FW_MAX_FRAMES_PER_EXPOSURE)
        return fw_errf(-EINVAL, err, err_len, "--%s: %u files per exposure, expected at most %d", flag,
                       counts[0], FW_MAX_FRAMES_PER_EXPOSURE);
    p->frames_per_exposure = counts[0];
    return 0;
}

/* The pipeline's threads (0: the machine's cores); a thread that cannot start leaves one, said
 * on errs (the results are the same). */
static void start_threads(uint32_t threads, FILE *errs)
{
    char err[FW_ERR_MAX];
    if (fw_pool_start(threads, err, sizeof err))
        fprintf(errs, "phasecam: %s; the pipeline runs on one thread\n", err);
}

int fw_cmd_measure(const struct fw_measure_args *a, FILE *out, FILE *errs)
{
    char err[FW_ERR_MAX];
    struct fw_pgm_info fi;
    uint32_t file_cfa;
    int rc = read_image(a->frame_path, fw_frame_buffer(), &fi, &file_cfa, err, sizeof err);
    if (rc)
        return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
    if (a->center_given && (a->center_px[0] > fi.width || a->center_px[1] > fi.height)) {
        snprintf(err, sizeof err, "--center %g,%g is outside the %ux%u frame %s, expected 0..%u,0..%u",
                 a->center_px[0], a->center_px[1], fi.width, fi.height, a->frame_path, fi.width,
                 fi.height);
        return fail(errs, FW_EXIT_USAGE, err);
    }
    pc_settings s;
    pc_settings_default(&s);
    s.depth_mm = a->depth_mm;
    s.pixel_mm = a->pixel_mm;
    if (a->bins_given)
        s.bins = a->bins;
    if (a->st_given)
        s.st_per_mm = a->st_per_mm;
    if (a->center_given) {
        s.center_given = 1;
        s.center_x_px = a->center_px[0];
        s.center_y_px = a->center_px[1];
    }
    /* no --cfa: a raw file's own CFA pattern (a PGM or PNG cannot say: mono) */
    s.cfa = a->cfa_name ? a->cfa : (int)file_cfa;
    if (!a->cfa_name && file_cfa != HAL_CFA_NONE)
        fprintf(out, "%s: CFA pattern %s (a colour sensor's raw mosaic): measured per channel "
                "(--cfa mono measures it as mono)\n", a->frame_path, pc_cfa_name(s.cfa));
    char msg[256];
    if (pc_settings_check(&s, msg, sizeof msg) != PC_OK) {
        snprintf(err, sizeof err, "settings: %s", msg);
        return fail(errs, FW_EXIT_USAGE, err);
    }
    start_threads(a->threads_given ? a->threads : 0, errs);
    static pc_reference ref;
    memset(&ref, 0, sizeof ref);
    const struct fw_capture_plan no_hooks = {0};
    pc_bracket b;
    if (a->references.n > 0) {
        struct file_source rs = {&a->references, &a->darks, {0}, NULL, 0, NULL, {0},
                                 file_cfa, a->frame_path};
        struct fw_pair_source src = {file_pair, &rs, NULL};
        if ((rc = bracket_from_inputs(&a->references, "reference", &b, err, sizeof err)) ||
            (rc = fw_measure_pairs(&src, &no_hooks, &b, &s, NULL, &ref, fw_result(), err, sizeof err)))
            return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
        if (a->reference_out && (rc = fw_reference_save(a->reference_out, &ref, err, sizeof err)))
            return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
        if (a->reference_out) fprintf(out, "wrote reference %s\n", a->reference_out);
    } else if (a->reference_in && (rc = fw_reference_load(a->reference_in, &ref, err, sizeof err))) {
        return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
    }
    /* the first frame is in the frame buffer still unless the reference's pairs took it */
    struct file_source fs = {&a->frames, &a->darks, {0}, NULL, 0,
                             a->references.n > 0 ? NULL : a->frame_path, fi, file_cfa,
                             a->frame_path};
    struct fw_pair_source src = {file_pair, &fs, NULL};
    if ((rc = bracket_from_inputs(&a->frames, "frame", &b, err, sizeof err)))
        return fail(errs, FW_EXIT_USAGE, err);
    pc_result *r = fw_result();
    rc = fw_measure_pairs(&src, &no_hooks, &b, &s, ref.valid ? &ref : NULL, NULL, r, err, sizeof err);
    if (rc) /* from files, a frame without beam or data is bad input */
        return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
    char when[32];
    fw_report_utc_now(when, sizeof when);
    n_input_files = 0;
    if ((rc = add_input_list("frame", &a->frames, err, sizeof err)) ||
        (rc = add_input_list("dark", &a->darks, err, sizeof err)) ||
        (rc = add_input_list("reference", &a->references, err, sizeof err)) ||
        (rc = add_input_file("reference_file", a->reference_in, 0, err, sizeof err)))
        return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
    struct fw_channels chs;
    fw_channels_of(r, &chs);
    fw_report_table_channels(out, &chs, FW_TABLE_MAX_ROWS);
    struct fw_report_meta meta = {"measure", a->frame_path, a->dark_path, NULL, NULL,
                                  fs.shape.width, fs.shape.height, (double)fs.shape.maxval, NULL,
                                  a->label, when, input_files, n_input_files, NULL};
    int code = write_results(out, errs, &chs, &s, &meta, a->csv_path, a->json_path, a->svg_path);
    int code2 = write_extras(out, errs, &chs, a->tabphase_path, a->beta_path);
    return code ? code : code2;
}

/* truth.csv: the scene's p(theta) from 0.1 to 60 degrees in 0.1-degree steps. */
static int truth_writer(FILE *fp, void *ctx, char *err, size_t err_len)
{
    struct sim_bench *b = ctx;
    fputs("theta_deg,p\n", fp);
    for (int k = 1; k <= 600; k++) {
        double t = k / 10.0, p = sim_bench_truth_p(b, t);
        if (!isfinite(p))
            return fw_errf(-EPROTO, err, err_len, "scene's p(%.1f deg) is not finite", t);
        fprintf(fp, "%.1f,%.9g\n", t, p);
    }
    return ferror(fp) ? -EIO : 0;
}

int fw_cmd_simulate(const struct fw_simulate_args *a, FILE *out, FILE *errs)
{
    char err[FW_ERR_MAX];
    struct fw_board board;
    fw_board_default(&board);
    snprintf(board.name, sizeof board.name, "simulate");
    board.camera = FW_CAMERA_SIM;
    board.light = FW_LIGHT_SIM;
    board.clock = FW_CLOCK_SIM;
    struct fw_backend_env env = {"phasecam simulate", a->scene_path, a->seed_given, a->seed};
    struct fw_session ses;
    int rc = fw_devices_open(&board, &env, &ses, err, sizeof err);
    if (rc)
        return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
    const struct sim_scene *sc = fw_session_scene(&ses);
    struct fw_capture_plan plan = {
        .width_px = sc->width_px,
        .height_px = sc->height_px,
        .bit_depth = sc->bit_depth,
        .exposure_us = a->exposure_given ? a->exposure_us : sc->exposure_us,
        .analogue_gain = sc->analogue_gain,
        .timeout_ms = (a->exposure_given ? a->exposure_us : sc->exposure_us) / 1000u + 10000u,
        .light_settle_us = 0,
    };
    struct fw_capture cap;
    struct fw_tty_progress tty;
    fw_tty_progress_start(&tty, errs, "simulate", NULL);
    sim_set_photon_progress(fw_tty_progress_photons, &tty);
    /* capture first: a failed capture leaves no empty directory behind */
    rc = fw_capture_pair(&ses.dev, &plan, &cap, err, sizeof err);
    sim_set_photon_progress(NULL, NULL);
    fw_tty_progress_end(&tty);
    if (!rc)
        rc = fw_mkdir_p(a->out_dir, err, sizeof err);
    if (rc) {
        fw_devices_close(&ses);
        return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
    }
    char frame_path[PATH_MAX], dark_path[PATH_MAX], truth_path[PATH_MAX], comment[PATH_MAX + 128];
    if (fw_path_join(frame_path, sizeof frame_path, a->out_dir, "frame.pgm") ||
        fw_path_join(dark_path, sizeof dark_path, a->out_dir, "dark.pgm") ||
        fw_path_join(truth_path, sizeof truth_path, a->out_dir, "truth.csv")) {
        fw_devices_close(&ses);
        return fail(errs, FW_EXIT_USAGE, "--out: directory name too long");
    }
    uint32_t maxval = (1u << plan.bit_depth) - 1u;
    const char *light[2] = {"off", "on"};
    const pc_frame *views[2] = {&cap.dark, &cap.frame};
    const char *paths[2] = {dark_path, frame_path};
    for (int i = 0; i < 2 && !rc; i++) {
        snprintf(comment, sizeof comment,
                 "phasecam simulate: scene %s, seed %llu, exposure %u us, gain %g, light %s",
                 a->scene_path, (unsigned long long)sc->seed, plan.exposure_us, plan.analogue_gain,
                 light[i]);
        rc = fw_pgm_write(paths[i], views[i]->data, views[i]->width, views[i]->height,
                          views[i]->stride, maxval, comment, err, sizeof err);
    }
    if (!rc)
        rc = fw_atomic_write_file(truth_path, truth_writer, ses.bench, err, sizeof err);
    fw_devices_close(&ses);
    /* -EINVAL here is a sample above maxval: the simulator's fault, not the user's */
    if (rc)
        return fail(errs, rc == -EINVAL ? FW_EXIT_FAIL : fw_exit_status(rc, FW_ORIGIN_INPUT), err);
    fprintf(out, "wrote %s, %s, %s\n", frame_path, dark_path, truth_path);
    return FW_EXIT_OK;
}

/* The board and the scene describe one bench twice; say where they disagree. */
static void warn_scene_mismatch(FILE *errs, const struct fw_board *b, const char *board_path,
                                const struct sim_scene *sc)
{
    if (!sc)
        return;
    if (fabs(sc->depth_mm - b->depth_mm) > 1e-9 * b->depth_mm)
        fprintf(errs, "phasecam: warning: %s has depth_mm %g but the scene %g; measuring with %g\n",
                board_path, b->depth_mm, sc->depth_mm, b->depth_mm);
    if (fabs(sc->pixel_mm - b->pixel_mm) > 1e-9 * b->pixel_mm)
        fprintf(errs, "phasecam: warning: %s has pixel_mm %g but the scene %g; measuring with %g\n",
                board_path, b->pixel_mm, sc->pixel_mm, b->pixel_mm);
}

int fw_cmd_run(const struct fw_run_args *a, FILE *out, FILE *errs)
{
    char err[FW_ERR_MAX];
    struct fw_board board;
    int rc = fw_board_load(a->board_path, &board, err, sizeof err);
    if (rc)
        return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
    start_threads(board.threads, errs);

    pc_settings s;
    fw_board_settings(&board, &s);
    if (a->bins_given)
        s.bins = a->bins;
    char msg[256];
    if (pc_settings_check(&s, msg, sizeof msg) != PC_OK) {
        snprintf(err, sizeof err, "%s: settings: %s", a->board_path, msg);
        return fail(errs, FW_EXIT_USAGE, err);
    }

    /* what interrupted runs left goes first (fw_set_write cleans again, under its lock) */
    const char *dir = a->out_dir ? a->out_dir : board.output_dir;
    unsigned removed = 0;
    if ((rc = fw_sets_clean(dir, &removed, err, sizeof err)))
        fprintf(errs, "phasecam: warning: %s\n", err);
    else if (removed)
        fprintf(errs, "phasecam: removed %u leftover%s of interrupted writes in %s\n", removed,
                removed == 1 ? "" : "s", dir);

    static pc_reference ref;
    memset(&ref, 0, sizeof ref);
    struct fw_capture_plan plan;
    fw_capture_plan_from_board(&board, &plan);
    /* --reference, else the board's reference_file */
    const char *ref_path = a->reference_in ? a->reference_in
                         : board.reference_file[0] && !a->reference_scene ? board.reference_file
                         : NULL;
    if (ref_path && (rc = fw_reference_load(ref_path, &ref, err, sizeof err))) {
        if (!a->reference_in)
            fprintf(errs, "phasecam: %s names reference_file = %s\n", a->board_path, ref_path);
        return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
    }
    if (a->reference_scene) { /* sim: the clear-water tank first, as an operator would */
        struct fw_backend_env renv = {a->board_path, a->reference_scene, 0, 0};
        struct fw_session rses;
        if ((rc = fw_devices_open(&board, &renv, &rses, err, sizeof err)))
            return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
        struct fw_capture_plan rplan = plan;
        struct fw_tty_progress rtty;
        fw_tty_progress_start(&rtty, errs, "reference", &rplan);
        sim_set_photon_progress(fw_tty_progress_photons, &rtty);
        rc = fw_reference_devices(&rses.dev, &rplan, &s, &ref, err, sizeof err);
        sim_set_photon_progress(NULL, NULL);
        fw_tty_progress_end(&rtty);
        fw_devices_close(&rses);
        if (rc)
            return fail(errs, fw_exit_status(rc, FW_ORIGIN_DEVICE),
                        fw_session_explain(&rses, err, sizeof err));
        fprintf(out, "reference: clear water from %s, direct spot %.6g DN/us%s\n", a->reference_scene,
                ref.spot_dn_per_us, ref.channels > 1 ? " (channel r; g and b kept too)" : "");
    }
    struct fw_backend_env env = {a->board_path, a->scene_path, 0, 0};
    struct fw_session ses;
    rc = fw_devices_open(&board, &env, &ses, err, sizeof err);
    if (rc)
        return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
    warn_scene_mismatch(errs, &board, a->board_path, fw_session_scene(&ses));
    pc_result *r = fw_result();
    enum fw_fault fault = FW_FAULT_NONE;
    plan.fault = &fault;
    struct timespec t0, t1;
    struct fw_tty_progress tty;
    fw_tty_progress_start(&tty, errs, "run", &plan);
    sim_set_photon_progress(fw_tty_progress_photons, &tty);
    clock_gettime(CLOCK_MONOTONIC, &t0);
    rc = fw_measure_devices(&ses.dev, &plan, &s, ref.valid ? &ref : NULL, r, err, sizeof err);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    sim_set_photon_progress(NULL, NULL);
    fw_tty_progress_end(&tty);
    if (rc) {
        /* a device fault: say which, and that the beam is off, before the devices close */
        char light[FW_ERR_MAX];
        if (fault == FW_FAULT_DEVICE) /* unnamed: the message says it all */
            fault = FW_FAULT_NONE;
        int off = fault != FW_FAULT_NONE ? fw_light_confirm_off(&ses.dev, light, sizeof light) : 0;
        fw_devices_close(&ses);
        int code = fail(errs, fw_exit_status(rc, FW_ORIGIN_DEVICE),
                        fw_session_explain(&ses, err, sizeof err));
        if (fault != FW_FAULT_NONE && !off)
            fprintf(errs, "phasecam: fault %s: light '%s' off (read back); no result set written\n",
                    fw_fault_name(fault), ses.dev.light.name ? ses.dev.light.name : "?");
        else if (fault != FW_FAULT_NONE)
            fprintf(errs, "phasecam: fault %s: %s; no result set written\n", fw_fault_name(fault),
                    light);
        return code;
    }
    fw_devices_close(&ses);
    double ms = (double)(t1.tv_sec - t0.tv_sec) * 1e3 + (double)(t1.tv_nsec - t0.tv_nsec) / 1e6;
    char when[32], board_hash[FW_SHA256_HEX_LEN];
    fw_report_utc_now(when, sizeof when);
    n_input_files = 0;
    if ((rc = fw_sha256_file(a->board_path, board_hash, err, sizeof err)) ||
        (rc = add_input_file("scene", a->scene_path, 0, err, sizeof err)) ||
        (rc = add_input_file("reference_scene", a->reference_scene, 0, err, sizeof err)) ||
        (rc = add_input_file("reference_file", a->reference_in, 0, err, sizeof err)))
        return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
    struct fw_channels chs;
    fw_channels_of(r, &chs);
    fw_report_table_channels(out, &chs, FW_TABLE_MAX_ROWS);
    int all_fit = 1, all_absolute = 1;
    for (uint32_t ch = 0; ch < chs.n; ch++) {
        all_fit &= chs.r[ch]->fit.ok != 0;
        all_absolute &= chs.r[ch]->absolute_ok != 0;
    }
    struct fw_set_content set = {
        .r = r, .s = &s,
        .report = {"run", NULL, NULL, a->board_path, a->scene_path, plan.width_px, plan.height_px,
                   (double)((1u << plan.bit_depth) - 1u), NULL,
                   a->label ? a->label : board.label[0] ? board.label : NULL, when, input_files,
                   n_input_files, board_hash},
        .reference_used = ref.valid, .duration_ms = ms > 0 && ms < 4e9 ? (uint32_t)ms : 0,
        /* a flagged result is still a result: the exports that need a fit or D are left out */
        .tabphase = all_fit, .beta = all_absolute, .channels = &chs,
    };
    if (!all_fit)
        fprintf(errs, "phasecam: note: no result.tabphase.xml: the HG fit failed (fit_failed), and "
                "the renderer export needs it outside the valid bins\n");
    char id[FW_SET_ID_MAX];
    uint64_t seq;
    if ((rc = fw_set_write(dir, 0, &set, id, sizeof id, &seq, err, sizeof err)))
        return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
    fprintf(out, "wrote result set %s/%s: result.csv, result.json, result.svg%s%s, %s; %s/%s -> %s\n",
            dir, id, set.tabphase ? ", result.tabphase.xml" : "", set.beta ? ", result_beta.csv" : "",
            FW_SET_STATE_FILE, dir, FW_SET_LATEST, id);
    return FW_EXIT_OK;
}

int fw_cmd_reference(const struct fw_reference_args *a, FILE *out, FILE *errs)
{
    char err[FW_ERR_MAX];
    struct fw_board board;
    int rc = fw_board_load(a->board_path, &board, err, sizeof err);
    if (rc)
        return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
    start_threads(board.threads, errs);
    pc_settings s;
    fw_board_settings(&board, &s);
    struct fw_backend_env env = {a->board_path, a->scene_path, 0, 0};
    struct fw_session ses;
    if ((rc = fw_devices_open(&board, &env, &ses, err, sizeof err)))
        return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
    struct fw_capture_plan plan;
    fw_capture_plan_from_board(&board, &plan);
    static pc_reference ref;
    struct fw_tty_progress tty;
    fw_tty_progress_start(&tty, errs, "reference", &plan);
    sim_set_photon_progress(fw_tty_progress_photons, &tty);
    rc = fw_reference_devices(&ses.dev, &plan, &s, &ref, err, sizeof err);
    sim_set_photon_progress(NULL, NULL);
    fw_tty_progress_end(&tty);
    fw_devices_close(&ses);
    if (rc)
        return fail(errs, fw_exit_status(rc, FW_ORIGIN_DEVICE),
                    fw_session_explain(&ses, err, sizeof err));
    if ((rc = fw_reference_save(a->out_path, &ref, err, sizeof err)))
        return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
    fprintf(out, "reference: direct spot %.6g +- %.2g DN/us at %u us, aperture %.1f px\n",
            ref.spot_dn_per_us, ref.spot_err_dn_per_us, ref.spot_exposure_us, ref.aperture_px);
    for (uint32_t ch = 1; ch < ref.channels && ch < PC_MAX_CHANNELS; ch++) /* r's is above */
        fprintf(out, "reference channel %s: direct spot %.6g +- %.2g DN/us\n", pc_channel_name(ch),
                ref.colour[ch - 1].spot_dn_per_us, ref.colour[ch - 1].spot_err_dn_per_us);
    fprintf(out, "wrote %s\n", a->out_path);
    return FW_EXIT_OK;
}


/* phasecam light off --board B.conf: what a service runs when it stops (board/phasecam.service),
 * in case a crash left the beam on. */
static int cmd_light(int n, char *const *rest, FILE *out, FILE *errs)
{
    const char *board_path = NULL;
    if (n >= 1 && (!strcmp(rest[0], "--help") || !strcmp(rest[0], "-h")))
        return fw_cli_usage(out, "light"), FW_EXIT_OK;
    if (n < 1 || strcmp(rest[0], "off"))
        return fprintf(errs, "phasecam light: '%.60s', expected off\n", n < 1 ? "" : rest[0]),
               FW_EXIT_USAGE;
    if (n == 3 && !strcmp(rest[1], "--board"))
        board_path = rest[2];
    else if (n == 2 && !strncmp(rest[1], "--board=", 8))
        board_path = rest[1] + 8;
    if (!board_path || !board_path[0])
        return fprintf(errs, "phasecam light off: expected --board B.conf and nothing else\n"),
               FW_EXIT_USAGE;
    char err[FW_ERR_MAX];
    struct fw_board board;
    int rc = fw_board_load(board_path, &board, err, sizeof err);
    if (!rc) {
        struct fw_backend_env env = {board_path, NULL, 0, 0};
        rc = fw_light_off(&board, &env, err, sizeof err);
    }
    if (rc)
        return fail(errs, fw_exit_status(rc, FW_ORIGIN_INPUT), err);
    if (board.light == FW_LIGHT_GPIOD)
        fprintf(out, "light off: %s line %d switched off and released\n", board.gpio_chip,
                (int)board.beam_line);
    else if (board.light == FW_LIGHT_DRM)
        fprintf(out, "light off: the projector on %s %s showed black and was released\n",
                board.drm_card[0] ? board.drm_card : "the first card",
                board.drm_connector[0] ? board.drm_connector : "(first connected)");
    else
        fprintf(out, "light off: light = %s has no beam line to switch\n",
                fw_light_kind_name(board.light));
    return FW_EXIT_OK;
}

/* Parser messages already start with "phasecam CMD:". */
static int usage_error(FILE *errs, const char *msg, const char *cmd)
{
    fprintf(errs, "%s\n(phasecam %s --help for its usage)\n", msg, cmd);
    return FW_EXIT_USAGE;
}

int fw_main(int argc, char *const argv[], FILE *out, FILE *errs)
{
    char err[FW_ERR_MAX];
    if (argc < 2 || !argv || !argv[1]) {
        fw_cli_usage(errs, NULL);
        return FW_EXIT_USAGE;
    }
    const char *cmd = argv[1];
    int n = argc - 2;
    char *const *rest = argv + 2;
    if (!strcmp(cmd, "--help") || !strcmp(cmd, "-h") ||
        (!strcmp(cmd, "help") && (n < 1 || !rest[0]))) {
        fw_cli_usage(out, NULL);
        return FW_EXIT_OK;
    }
    if (!strcmp(cmd, "help")) {
        if (fw_cli_usage(out, rest[0]) == 0)
            return FW_EXIT_OK;
        fprintf(errs, "phasecam help: no command '%.60s', expected one of: " FW_COMMANDS "\n", rest[0]);
        return FW_EXIT_USAGE;
    }
    if (!strcmp(cmd, "--version") || !strcmp(cmd, "version")) {
        fprintf(out, "phasecam %s\n", FW_VERSION);
        return FW_EXIT_OK;
    }
    if (!strcmp(cmd, "measure")) {
        static struct fw_measure_args a; /* about 100 KB of paths: not on the stack */
        if (fw_cli_parse_measure(n, rest, &a, err, sizeof err))
            return usage_error(errs, err, "measure");
        if (a.help)
            return fw_cli_usage(out, "measure"), FW_EXIT_OK;
        return fw_cmd_measure(&a, out, errs);
    }
    if (!strcmp(cmd, "simulate")) {
        struct fw_simulate_args a;
        if (fw_cli_parse_simulate(n, rest, &a, err, sizeof err))
            return usage_error(errs, err, "simulate");
        if (a.help)
            return fw_cli_usage(out, "simulate"), FW_EXIT_OK;
        return fw_cmd_simulate(&a, out, errs);
    }
    if (!strcmp(cmd, "reference")) {
        struct fw_reference_args a;
        if (fw_cli_parse_reference(n, rest, &a, err, sizeof err))
            return usage_error(errs, err, "reference");
        if (a.help)
            return fw_cli_usage(out, "reference"), FW_EXIT_OK;
        return fw_cmd_reference(&a, out, errs);
    }
    if (!strcmp(cmd, "run")) {
        struct fw_run_args a;
        if (fw_cli_parse_run(n, rest, &a, err, sizeof err))
            return usage_error(errs, err, "run");
        if (a.help)
            return fw_cli_usage(out, "run"), FW_EXIT_OK;
        return fw_cmd_run(&a, out, errs);
    }
    if (!strcmp(cmd, "serve")) {
        struct fw_serve_args a;
        if (fw_cli_parse_serve(n, rest, &a, err, sizeof err))
            return usage_error(errs, err, "serve");
        if (a.help)
            return fw_cli_usage(out, "serve"), FW_EXIT_OK;
        return fw_cmd_serve(&a, out, errs);
    }
    if (!strcmp(cmd, "light"))
        return cmd_light(n, rest, out, errs);
    if (!strcmp(cmd, "light-latency"))
        return fw_cmd_light_latency(n, rest, out, errs);
    fprintf(errs, "phasecam: unknown command '%.60s', expected one of: " FW_COMMANDS ", help, --version "
                  "(phasecam --help)\n", cmd);
    return FW_EXIT_USAGE;
}
