# Sanitizer builds, each in its own build folder (flags differ, objects must not mix):
#   make test SANITIZE=address   ASan + UBSan (gcc or clang), into build-asan
#   make test SANITIZE=thread    TSan, into build-tsan (.ci/run: the serve suites)
#   SANITIZE=fuzzer              ASan + UBSan + libFuzzer's coverage (clang; tests/fuzz/fuzz.mk)
# Every finding aborts the program (-fno-sanitize-recover); .ci/run also sends each report to
# a file (ASAN_OPTIONS / UBSAN_OPTIONS / TSAN_OPTIONS log_path) and fails when any exists.
# Suites that replace the allocator check PHASECAM_SANITIZED (below) and skip themselves.
SANITIZE ?=
ifneq ($(SANITIZE),)
SAN_CFLAGS_address  := -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
SAN_LDFLAGS_address := -fsanitize=address,undefined
SAN_CFLAGS_thread   := -fsanitize=thread
SAN_LDFLAGS_thread  := -fsanitize=thread
SAN_CFLAGS_fuzzer   := -fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
SAN_LDFLAGS_fuzzer  := -fsanitize=address,undefined
SAN_DIR_address := build-asan
SAN_DIR_thread  := build-tsan
SAN_DIR_fuzzer  := build-fuzz
ifeq ($(SAN_CFLAGS_$(SANITIZE)),)
$(error SANITIZE=$(SANITIZE): expected address, thread or fuzzer)
endif
BUILD    ?= $(SAN_DIR_$(SANITIZE))
# SAN_EXTRA: more flags for every compile (make fuzz-coverage: clang's source coverage)
CFLAGS   += $(SAN_CFLAGS_$(SANITIZE)) $(SAN_EXTRA) -DPHASECAM_SANITIZED=1
CXXFLAGS += $(SAN_CFLAGS_$(SANITIZE)) $(SAN_EXTRA) -DPHASECAM_SANITIZED=1
LDFLAGS  += $(SAN_LDFLAGS_$(SANITIZE))
endif
