/* One measurement, whole: a bracket of dark/frame pairs (frames averaged per exposure), merged
 * per bin, with the direct spot from the shortest exposure and, against a clear-water reference,
 * extinction, glare subtraction, the halo-in-aperture correction, absolute scattering and the
 * multiple-scattering decision (docs/PHYSICS.md "Dynamic range", "Absolute scattering", "A
 * reference frame of clear water", "Limits to report"). The caller captures; this does the rest:
 *
 *     pc_measurement_init(m, settings, bracket, reference_or_NULL, ws);
 *     for each pair the bracket asks for: pc_measurement_add_pair(m, frame, dark, exposure_us);
 *     pc_measurement_finish(m, result);          (or _finish_reference(m, reference, result))
 *
 * Pairs may come in any order; the first one added fixes the centre and the bins, so add the
 * longest exposure first (pc_measurement_exposure_us lists the bracket in that order). */
#ifndef PC_MEASUREMENT_H
#define PC_MEASUREMENT_H

#include "pc.h"

typedef struct {
    uint32_t exposures_us[PC_MAX_EXPOSURES]; /* distinct and > 0, any order */
    uint32_t n_exposures;                    /* 1 .. PC_MAX_EXPOSURES */
    uint32_t frames_per_exposure;            /* 1 .. PC_MAX_FRAMES_PER_EXPOSURE */
    int reference_subtraction;               /* with a reference: subtract T * its profile (glare) */
    int ms_correction;                       /* remove second-order scattering when moderately thick */
} pc_bracket;

/* One exposure of exposure_us, one frame, glare and multiple-scattering corrections on. */
void pc_bracket_single(pc_bracket *b, uint32_t exposure_us);

/* One more colour channel of a reference (g or b; r is in the reference's own fields). */
typedef struct {
    pc_profile profile;
    double spot_dn_per_us, spot_err_dn_per_us;
} pc_reference_channel;

/* The clear-water reference: its merged profile per microsecond, the direct-spot total and
 * the aperture it was summed in, and the bins it was made with (a measurement uses them). A
 * colour reference (channels 3) has r in profile and spot_*, g and b in colour[0] and [1]. */
typedef struct {
    int valid;                       /* 0: not captured, or the spot saturated in every exposure */
    uint32_t bins;
    double r_max_px;
    pc_profile profile;
    double spot_dn_per_us, spot_err_dn_per_us;
    double aperture_px;              /* radius the spot was summed in; measurements reuse it */
    uint32_t spot_exposure_us;       /* the exposure the spot was measured in */
    double center_x_px, center_y_px; /* where the beam was */
    uint32_t channels;               /* 1 (mono; 0 is read as 1) or 3 (colour, r g b) */
    pc_reference_channel colour[PC_MAX_CHANNELS - 1];
} pc_reference;

/* The instance: about PC_MAX_EXPOSURES annuli (bins-sized), whatever the frame size. */
typedef struct {
    pc_settings settings;            /* checked; bins from the reference when there is one */
    pc_bracket bracket;              /* exposures sorted longest first */
    const pc_reference *reference;   /* NULL: none */
    pc_workspace *ws;
    uint32_t pairs_added;
    uint32_t frames_added[PC_MAX_EXPOSURES];
    pc_status failed;                /* PC_OK, or why no pair can be added any more */
    /* fixed by the first pair */
    uint32_t width_px, height_px;
    pc_center center;
    double read_noise_dn, r_full_circle_px, r_max_px;
    uint32_t global_flags;
    uint32_t channels;               /* 1 (mono) or 3 (settings.cfa a Bayer order: r, g, b) */
    double channel_scale[PC_MAX_CHANNELS]; /* colour: each channel's factor to the brightest's
                                              level, for the centre search */
    /* the direct spot, from the shortest exposure, per channel */
    double aperture_px, spot_sum_dn_per_us[PC_MAX_CHANNELS], spot_var[PC_MAX_CHANNELS];
    uint32_t spot_frames, spot_saturated_px[PC_MAX_CHANNELS];
    /* one per channel and exposure, frames summed in (mono: channel 0 alone) */
    pc_annuli annuli[PC_MAX_CHANNELS][PC_MAX_EXPOSURES];
} pc_measurement;

/* PC_OK, or PC_ERR_ARGUMENT with msg naming the setting, exposure or reference field that is
 * out of range and what was expected (msg may be NULL). */
PC_MUST_CHECK pc_status pc_measurement_init(pc_measurement *m, const pc_settings *s,
                                            const pc_bracket *b, const pc_reference *reference_or_null,
                                            pc_workspace *ws, char *msg, size_t msg_len);

/* The i-th exposure to capture, longest first (0 past the end). */
uint32_t pc_measurement_exposure_us(const pc_measurement *m, uint32_t i);
/* Pairs still to add before finishing. */
uint32_t pc_measurement_pairs_left(const pc_measurement *m);

/* Bins one dark/frame pair (dark may be NULL: no subtraction, read noise 2 DN unless set).
 * PC_ERR_ARGUMENT: exposure not in the bracket, or all its frames already added. PC_ERR_FRAME:
 * unusable frame, or not the size of the first. PC_ERR_NO_BEAM: the first pair shows no direct
 * spot and no centre was given (the instance then takes no more pairs; finish reports it). */
PC_MUST_CHECK pc_status pc_measurement_add_pair(pc_measurement *m, const pc_frame *frame,
                                                const pc_frame *dark, uint32_t exposure_us);

/* The result, with every global flag. PC_OK; PC_ERR_NO_BEAM (out holds the flags and empty
 * bins); PC_ERR_NO_DATA (no valid bin: flag no_halo); PC_ERR_ARGUMENT if pairs are missing. */
PC_MUST_CHECK pc_status pc_measurement_finish(pc_measurement *m, pc_result *out);

/* A colour measurement's channel ch (PC_CH_*) alone, as pc_measurement_finish gives a mono one
 * (which is channel 0): call it for each of m->channels; each call overwrites the workspace. A
 * channel past m->channels: PC_ERR_ARGUMENT. */
PC_MUST_CHECK pc_status pc_measurement_finish_channel(pc_measurement *m, uint32_t ch,
                                                      pc_result *out);

/* The pairs were clear water: the reference (colour: every channel; a colour frame under a
 * light of one primary, settings.lit_channels: that channel's alone, a one-channel reference a
 * measurement with the same lit channel takes), and in out the centre and the spot (colour:
 * r's, or the lit channel's; spot_saturated if any channel's saturated). PC_OK;
 * PC_ERR_NO_BEAM (no direct spot: a reference needs one); PC_ERR_NO_DATA when the spot
 * saturated in the shortest exposure (reference not valid); PC_ERR_ARGUMENT as above. */
PC_MUST_CHECK pc_status pc_measurement_finish_reference(pc_measurement *m, pc_reference *ref,
                                                        pc_result *out);

/* One pair, no reference, exposure 1 us, no multiple-scattering correction (the frame taken as
 * singly scattered light, as a renderer of single scattering makes it): the single-frame case. */
PC_MUST_CHECK pc_status pc_measure(pc_measurement *m, const pc_frame *frame, const pc_frame *dark,
                                   const pc_settings *s, pc_workspace *ws, pc_result *out);

#endif
