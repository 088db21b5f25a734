# make bench, simulator part: tests/bench_sim.c (the time each effect of hal/sim/ adds, and the
# Monte Carlo's error against its photon count). Included by the top Makefile.
BENCH_PROGRAMS += $(BUILD)/tests/bench_sim
$(BUILD)/tests/bench_sim: $(BUILD)/tests/bench_sim.o $(LIBHAL) $(LIBPIPELINE)
	$(LINK) $(LDFLAGS) -o $@ $< $(LIBHAL) $(LIBPIPELINE) $(LDLIBS)

# make bench-pyfai (make bench calls it): the analytic frame of tests/bench_frame.h binned by ours
# (tests/bench_bin.c) and by pyFAI (tests/bench_pyfai.py, Debian's python3-pyfai, installed when
# missing), one table. glibc keeps its buffers for pyFAI (else its page faults make it 3 to 5
# times slower): the settings of its best case.
BENCH_DIR := $(BUILD)/bench
PYFAI_TUNABLES := glibc.malloc.mmap_threshold=4294967296:glibc.malloc.trim_threshold=4294967296
.PHONY: bench-pyfai
bench-pyfai: $(BUILD)/tests/bench_bin
	@$(MAKE) --no-print-directory deps DEB_PACKAGES=python3-pyfai
	@/usr/bin/python3 -c 'import pyFAI' || { echo "bench-pyfai: python3-pyfai is installed but pyFAI does not import"; exit 1; }
	@mkdir -p $(BENCH_DIR)
	$(BUILD)/tests/bench_bin $(BENCH_DIR)
	GLIBC_TUNABLES=$(PYFAI_TUNABLES) /usr/bin/python3 tests/bench_pyfai.py $(BENCH_DIR)
$(BUILD)/tests/bench_bin: $(BUILD)/tests/bench_bin.o $(LIBPIPELINE)
	$(LINK) $(LDFLAGS) -o $@ $< $(LIBPIPELINE) $(LDLIBS)

# make bench-instr: instructions per pixel of each stage from callgrind (valgrind from Debian,
# installed when missing): the stable figure beside make bench's times.
.PHONY: bench-instr
bench-instr: $(BUILD)/tests/bench_instr
	@$(MAKE) --no-print-directory deps DEB_PACKAGES=valgrind
	@mkdir -p $(BENCH_DIR) && rm -f $(BENCH_DIR)/callgrind.out*
	@valgrind --tool=callgrind --collect-atstart=no --callgrind-out-file=$(BENCH_DIR)/callgrind.out \
	  $(BUILD)/tests/bench_instr >$(BENCH_DIR)/bench_instr.out 2>$(BENCH_DIR)/callgrind.log || \
	  { cat $(BENCH_DIR)/bench_instr.out $(BENCH_DIR)/callgrind.log; exit 1; }
	@cat $(BENCH_DIR)/bench_instr.out; px=$$(sed -n 's/.*, \([0-9]*\) pixels;.*/\1/p' $(BENCH_DIR)/bench_instr.out); \
	[ -n "$$px" ] || { echo "bench-instr: no pixel count in bench_instr's output"; exit 1; }; \
	echo "instructions per pixel, callgrind (valgrind $$(valgrind --version | sed 's/valgrind-//')), this build's flags"; \
	echo "| stage (the analytic frame, dark subtracted) | instructions | per pixel |"; echo "|---|---|---|"; \
	for f in $$(ls $(BENCH_DIR)/callgrind.out.* | sort -t. -k3 -n); do \
	  name=$$(sed -n 's/^desc: Trigger: Client Request: //p' $$f); \
	  ir=$$(sed -n 's/^totals: //p' $$f | awk '{print $$1}'); \
	  [ -n "$$name" ] && [ -n "$$ir" ] || { echo "bench-instr: $$f has no trigger or totals"; exit 1; }; \
	  awk -v n="$$name" -v ir="$$ir" -v px=$$px 'BEGIN { printf "| %s | %d | %.1f |\n", n, ir, ir / px }'; \
	done
$(BUILD)/tests/bench_instr: $(BUILD)/tests/bench_instr.o $(LIBPIPELINE)
	$(LINK) $(LDFLAGS) -o $@ $< $(LIBPIPELINE) $(LDLIBS)

# the whole measure of a 4056x3040 pair, stage by stage (tests/bench_measure.c)
BENCH_PROGRAMS += $(BUILD)/tests/bench_measure
$(BUILD)/tests/bench_measure: $(BUILD)/tests/bench_measure.o $(ALL_LIBS)
	$(LINK) $(LDFLAGS) -o $@ $< $(ALL_LIBS) $(LDLIBS)

# the binning and the centre search on 1 and 2 threads (tests/bench_threads.c)
BENCH_PROGRAMS += $(BUILD)/tests/bench_threads
$(BUILD)/tests/bench_threads: $(BUILD)/tests/bench_threads.o $(ALL_LIBS)
	$(LINK) $(LDFLAGS) -o $@ $< $(ALL_LIBS) $(LDLIBS)
