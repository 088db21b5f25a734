# The fuzz harnesses (tests/fuzz/README.md). Each tests/fuzz/fuzz_NAME.c is a libFuzzer target
# (clang -fsanitize=fuzzer,address,undefined, built in build-fuzz) and, in every ordinary build, a
# function tests/test_fuzz_corpus.c replays the committed inputs through (make test).
#   make fuzz                      every harness FUZZ_SECONDS (default 60) seconds, one after another
#   make fuzz FUZZ_TARGETS="pgm board" FUZZ_SECONDS=300
#   make fuzz-coverage             the line coverage the corpora reach (llvm-cov), per reader
FUZZ_TARGETS ?= pgm replay_pgm png board scene reference replay_index modbus_tcp modbus_rtu lc_unpack http_route
FUZZ_ALL     := pgm replay_pgm png board scene reference replay_index modbus_tcp modbus_rtu lc_unpack http_route
FUZZ_SECONDS ?= 60
FUZZ_CC      ?= clang
FUZZ_CXX     ?= clang++

# The Modbus harnesses run the server on a clock the input advances (tests/fuzz/fuzz_clock.h).
FUZZ_SUPPORT_OBJS := $(BUILD)/tests/fuzz/fuzz_util.o $(BUILD)/tests/fuzz/fuzz_clock.o \
                     $(BUILD)/tests/fuzz/mb_server_fakeclock.o
FUZZ_HARNESS_OBJS := $(FUZZ_ALL:%=$(BUILD)/tests/fuzz/fuzz_%.o)
$(BUILD)/tests/fuzz/mb_server_fakeclock.o: proto/mb_server.c | $(INC_STAMPS)
	@mkdir -p $(dir $@)
	$(CC) $(INC_proto) $(CPPFLAGS) $(BASE_CFLAGS) -Dclock_gettime=fuzz_clock_gettime -MMD -MP -c $< -o $@

# the replay of the corpora, an ordinary suite; the fake-clock server comes before libproto.a
$(BUILD)/tests/test_fuzz_corpus: $(BUILD)/tests/test_fuzz_corpus.o $(TEST_COMMON) $(FUZZ_HARNESS_OBJS) \
                                 $(FUZZ_SUPPORT_OBJS) $(ALL_LIBS)
	$(LINK) $(LDFLAGS) -o $@ $< $(TEST_COMMON) $(FUZZ_HARNESS_OBJS) $(FUZZ_SUPPORT_OBJS) $(ALL_LIBS) \
	  $(TEST_LDLIBS) $(LDLIBS)
.SECONDARY: $(FUZZ_HARNESS_OBJS) $(FUZZ_SUPPORT_OBJS)

# libFuzzer binaries (only with SANITIZE=fuzzer: `make fuzz` builds them so)
$(BUILD)/tests/fuzz/lf_%.o: tests/fuzz/fuzz_%.c | $(INC_STAMPS)
	@mkdir -p $(dir $@)
	$(CC) $(INC_tests) $(CPPFLAGS) $(BASE_CFLAGS) -DFUZZ_LIBFUZZER -MMD -MP -c $< -o $@
$(BUILD)/fuzz/fuzz_%: $(BUILD)/tests/fuzz/lf_%.o $(FUZZ_SUPPORT_OBJS) $(ALL_LIBS)
	@mkdir -p $(dir $@)
	$(FUZZ_CXX) $(LDFLAGS) -fsanitize=fuzzer $(FUZZ_COV_LDFLAGS) -o $@ $< $(FUZZ_SUPPORT_OBJS) $(ALL_LIBS) $(LDLIBS)

.PHONY: fuzz fuzz-build fuzz-coverage
fuzz-build: $(FUZZ_TARGETS:%=$(BUILD)/fuzz/fuzz_%)
fuzz:
	@command -v $(FUZZ_CC) >/dev/null || { echo "fuzz: $(FUZZ_CC) is missing: apt-get install clang"; exit 1; }
	@$(MAKE) --no-print-directory SANITIZE=fuzzer BUILD=build-fuzz CC=$(FUZZ_CC) CXX=$(FUZZ_CXX) \
	  FUZZ_TARGETS='$(FUZZ_TARGETS)' fuzz-build
	@FUZZ_BUILD=build-fuzz FUZZ_SECONDS=$(FUZZ_SECONDS) bash tests/fuzz/run.sh $(FUZZ_TARGETS)

# Line coverage: the same harnesses with clang's source coverage (build-fuzzcov), each run once
# over its committed seeds and what `make fuzz` found (build-fuzz/corpus), reported by llvm-cov
# for the source files it reads with.
fuzz-coverage:
	@$(MAKE) --no-print-directory SANITIZE=fuzzer BUILD=build-fuzzcov CC=$(FUZZ_CC) CXX=$(FUZZ_CXX) \
	  SAN_EXTRA='-fprofile-instr-generate -fcoverage-mapping' \
	  FUZZ_COV_LDFLAGS='-fprofile-instr-generate' FUZZ_TARGETS='$(FUZZ_TARGETS)' fuzz-build
	@FUZZ_BUILD=build-fuzzcov bash tests/fuzz/coverage.sh $(FUZZ_TARGETS)
