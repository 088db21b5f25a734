/* Shared by the fuzz harnesses (tests/fuzz/README.md). Each harness defines one target with
 * FUZZ_TARGET(name): built with -DFUZZ_LIBFUZZER it is the libFuzzer entry point; without, it is
 * fuzz_<name>(), which tests/test_fuzz_corpus.c calls on every committed input.
 *
 * A harness fails (abort, which libFuzzer and cmocka both report) on what the reader's contract
 * forbids, beyond the sanitizers' findings: a refusal without a message, a success that breaks
 * its own promises (a size past the buffer, a value out of its range). */
#ifndef FUZZ_H
#define FUZZ_H

#include <errno.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifdef FUZZ_LIBFUZZER
#define FUZZ_ENTRY(name)                                                   \
    int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);          \
    int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)           \
    {                                                                      \
        return fuzz_##name(data, size);                                    \
    }
#else
#define FUZZ_ENTRY(name)
#endif
#define FUZZ_TARGET(name)                                                  \
    int fuzz_##name(const uint8_t *data, size_t size);                     \
    FUZZ_ENTRY(name)                                                       \
    int fuzz_##name(const uint8_t *data, size_t size)

#define FUZZ_CHECK(cond, ...)                                              \
    do {                                                                   \
        if (!(cond)) {                                                     \
            fprintf(stderr, "fuzz: %s:%d: %s: ", __FILE__, __LINE__, #cond); \
            fprintf(stderr, __VA_ARGS__);                                  \
            fputc('\n', stderr);                                           \
            abort();                                                       \
        }                                                                  \
    } while (0)

/* A reader's answer: 0, or a negative errno with a message saying why. */
#define FUZZ_CHECK_REFUSAL(rc, err)                                        \
    FUZZ_CHECK((rc) <= 0 && ((rc) == 0 || (err)[0] != '\0'),               \
               "rc %d, message '%s': expected 0, or -errno with a message", (rc), (err))

/* The process's scratch folder (made once, under TMPDIR or /tmp). */
const char *fuzz_dir(void);
/* data written to fuzz_dir()/name; its path (static storage), or NULL (then the harness skips
 * the input: the machine, not the reader, failed). */
const char *fuzz_write_file(const char *name, const uint8_t *data, size_t size);

#endif
