/* The clear-water reference file (firmware/reference_file.c: --reference-in, serve --reference). */
#include "fuzz/fuzz.h"
#include "reference_file.h"

FUZZ_TARGET(reference)
{
    static pc_reference ref;
    const char *path = fuzz_write_file("fuzz.ref", data, size);
    if (!path)
        return 0;
    char err[512] = "";
    int rc = fw_reference_load(path, &ref, err, sizeof err);
    FUZZ_CHECK_REFUSAL(rc, err);
    FUZZ_CHECK(rc != 0 || ref.valid, "loaded but not valid");
    if (rc != 0) {
        static const pc_reference zero;
        FUZZ_CHECK(memcmp(&ref, &zero, sizeof ref) == 0, "refused but not zeroed");
    }
    return 0;
}
