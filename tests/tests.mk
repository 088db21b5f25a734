# Each suite is tests/test_<name>.c, one cmocka binary build/tests/test_<name>.
TEST_SRCS   := $(wildcard tests/test_*.c)
TEST_SUITES += $(patsubst tests/%.c,%,$(TEST_SRCS))
TEST_LDLIBS := $(shell pkg-config --libs cmocka 2>/dev/null || echo -lcmocka)

# cmocka_env.o: TEST_FILTER in the environment becomes cmocka's test filter (one test of a suite).
TEST_COMMON := $(BUILD)/tests/testutil.o $(BUILD)/tests/cmocka_env.o
$(BUILD)/tests/test_%: $(BUILD)/tests/test_%.o $(TEST_COMMON) $(ALL_LIBS)
	$(LINK) $(LDFLAGS) -o $@ $< $(TEST_COMMON) $(ALL_LIBS) $(TEST_LDLIBS) $(LDLIBS)
# kept: as intermediates make would delete them after a clean build and compile them again in
# the next make test (once the .d files name them)
.SECONDARY: $(TEST_SUITES:%=$(BUILD)/tests/%.o) $(TEST_COMMON)

.PHONY: test-build
test-build: all check-nomalloc $(TEST_SUITES:%=$(BUILD)/tests/%)

# Suites tests/run_suites.sh never runs beside each other (each still runs beside the others): the
# load tests of test_proto_server saturate loopback TCP, and meanwhile this machine's kernel (6.18,
# a 2-core VM) delivers pseudo-terminal bytes up to seconds late (a socat pty round trip: median
# 0.2 ms, max 0.6 to 3.6 s, measured; max 7 ms beside CPU or syscall hogs). The RTU tests of the
# others frame by silence through ptys (20 to 30 ms gaps, answers awaited 0.3 to 2 s), so they fail
# beside it; test_proto_clients also loads loopback TCP itself.
TEST_APART ?= test_proto_server test_proto_soak test_proto_clients test_proto_inproc test_hw_gpiod_lines

# The allocation counter wraps the allocator at link time.
$(BUILD)/tests/test_alloc: LDFLAGS += -Wl,--wrap=malloc,--wrap=calloc,--wrap=realloc

# The libcamera lifecycle through libcamera 0.4's virtual camera (tests/lc_virtual.c): not a
# suite (Debian 12's 0.0.3 has no virtual pipeline); .ci/run builds and runs it in Debian 13.
$(BUILD)/tests/lc_virtual: $(BUILD)/tests/lc_virtual.o $(TEST_COMMON) $(ALL_LIBS)
	$(LINK) $(LDFLAGS) -o $@ $< $(TEST_COMMON) $(ALL_LIBS) $(TEST_LDLIBS) $(LDLIBS)
