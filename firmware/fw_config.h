/* Every compile-time size of the firmware, in one place. */
#ifndef FW_CONFIG_H
#define FW_CONFIG_H

#include "pc_limits.h"

#define FW_VERSION "0.1.0"

/* The largest sensor the static frame buffers hold (Raspberry Pi HQ camera, IMX477). */
#define FW_MAX_WIDTH_PX 4056u
#define FW_MAX_HEIGHT_PX 3040u
#define FW_FRAME_MAX_SAMPLES ((size_t)FW_MAX_WIDTH_PX * FW_MAX_HEIGHT_PX)

/* Exposures in a bracket and frames averaged per exposure, at most (pc_limits.h). */
#define FW_MAX_EXPOSURES PC_EXPOSURES_MAX
#define FW_MAX_FRAMES_PER_EXPOSURE PC_FRAMES_AVERAGED_MAX

/* Input files of one `measure` (frames, darks, references each). */
#define FW_MAX_INPUTS 64

/* Board files: longest line and most lines read. */
#define FW_BOARD_LINE_MAX 1024
#define FW_BOARD_MAX_LINES 10000

/* Rows of the terminal table at most (every k-th bin beyond this). */
#define FW_TABLE_MAX_ROWS 40

/* Error messages: room for a path and a sentence. */
#define FW_ERR_MAX 1024

#endif
