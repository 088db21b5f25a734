/* Small helpers the firmware's modules share: error messages, numbers from text, paths. */
#ifndef FW_UTIL_H
#define FW_UTIL_H

#include <stddef.h>
#include <stdint.h>

#if defined(__GNUC__)
#define FW_PRINTF(a, b) __attribute__((format(printf, a, b)))
#define FW_MUST_CHECK __attribute__((warn_unused_result))
#else
#define FW_PRINTF(a, b)
#define FW_MUST_CHECK
#endif

/* Formats into err (if err and err_len are set) and returns rc, so `return fw_errf(...)` works. */
int fw_errf(int rc, char *err, size_t err_len, const char *fmt, ...) FW_PRINTF(4, 5);

/* Exit statuses of every subcommand: 0 ok, 2 bad usage or input, 1 a device or internal failure. */
#define FW_EXIT_OK 0
#define FW_EXIT_FAIL 1
#define FW_EXIT_USAGE 2

/* Where a failure came from: what the user gave (flags, paths, files, board, addresses), where a
 * missing beam is bad input too, or a device, where only a refused setting is. */
enum fw_rc_origin { FW_ORIGIN_INPUT = 0, FW_ORIGIN_DEVICE = 1 };
/* The exit status for 0 / -errno rc: the one mapping every subcommand uses. */
int fw_exit_status(int rc, enum fw_rc_origin origin);

/* Appends item to the string in buf, after sep unless buf is empty; cuts at n bytes. */
void fw_join(char *buf, size_t n, const char *sep, const char *item);

/* Decimal digits only (no sign, no blanks), value <= max. 0 or -EINVAL / -ERANGE. */
FW_MUST_CHECK int fw_parse_u64(const char *s, uint64_t max, uint64_t *out);
/* A finite decimal number, the whole string (no blanks, no nan/inf). 0 or -EINVAL / -ERANGE. */
FW_MUST_CHECK int fw_parse_double(const char *s, double *out);

/* dir + "/" + name into out; -ENAMETOOLONG if it does not fit. */
FW_MUST_CHECK int fw_path_join(char *out, size_t out_len, const char *dir, const char *name);
/* mkdir -p with mode 0755; 0 if it exists as a directory. 0 or -errno, message in err. */
FW_MUST_CHECK int fw_mkdir_p(const char *path, char *err, size_t err_len);

#endif
