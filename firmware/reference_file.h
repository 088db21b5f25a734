/* The clear-water reference (pc_reference) on disk. */
#ifndef REFERENCE_FILE_H
#define REFERENCE_FILE_H

#include <stddef.h>
#include "fw_util.h"
#include "pc.h"

/* Writes a valid reference to path (temporary file, fsync, rename). 0 or -errno, err set. */
FW_MUST_CHECK int fw_reference_save(const char *path, const pc_reference *ref, char *err,
                                    size_t err_len);
/* Reads and validates path into ref (valid = 1); on error ref is zeroed and err names the line. */
FW_MUST_CHECK int fw_reference_load(const char *path, pc_reference *ref, char *err,
                                    size_t err_len);

#endif
