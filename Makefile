# phasecam: `make` builds build/phasecam; see README.md for the other targets.
CC      ?= gcc
CXX     ?= g++
AR      ?= ar
NM      ?= nm
# make SANITIZE=address|thread|fuzzer: sanitizer builds in their own folders (tests/sanitize.mk)
include tests/sanitize.mk
BUILD   ?= build
PREFIX  ?= /usr/local
DESTDIR ?=
BOARD   ?= sim
.DEFAULT_GOAL := all

WARN      := -Wall -Wextra -Werror
# In the product (not tests/) no function keeps more than 32 KB on the stack: big buffers are
# static in firmware/ or the caller's.
FRAME_LIMIT = $(if $(filter tests/%,$<),,-Wframe-larger-than=32768)
CSTD      := -std=c11 -D_POSIX_C_SOURCE=200809L -D_DEFAULT_SOURCE
OPT       ?= -O2 -g
CFLAGS    ?=
BASE_CFLAGS := $(CSTD) $(OPT) $(WARN) $(CFLAGS)
PIPE_CFLAGS := $(BASE_CFLAGS) -Wconversion
CXX_FLAGS    = -std=c++17 $(OPT) $(WARN) $(CXXFLAGS)
LDLIBS    += -lm

# Debian packages the build and the tests need (installed by `make deps` when missing).
DEB_PACKAGES := gcc make pkg-config libcmocka-dev python3-numpy python3-scipy man-db groff-base

PIPELINE_SRCS :=
HAL_SRCS      :=
PROTO_SRCS    :=
FW_SRCS       :=
TEST_SUITES   :=

include pipeline/pipeline.mk
include hal/hal.mk
include proto/proto.mk
include firmware/firmware.mk

PIPELINE_OBJS := $(PIPELINE_SRCS:%.c=$(BUILD)/%.o)
HAL_OBJS      := $(patsubst %.cpp,$(BUILD)/%.o,$(HAL_SRCS:%.c=$(BUILD)/%.o))
PROTO_OBJS    := $(PROTO_SRCS:%.c=$(BUILD)/%.o)
FW_OBJS       := $(FW_SRCS:%.c=$(BUILD)/%.o)
FW_MAIN_OBJ   := $(BUILD)/firmware/main.o
FW_LIB_OBJS   := $(filter-out $(FW_MAIN_OBJ),$(FW_OBJS))

LIBPIPELINE := $(BUILD)/libpipeline.a
LIBHAL      := $(BUILD)/libhal.a
LIBPROTO    := $(BUILD)/libproto.a
LIBFW       := $(BUILD)/libfirmware.a
ALL_LIBS    := $(LIBFW) $(LIBPROTO) $(LIBHAL) $(LIBPIPELINE)

# Include paths per layer (issue 9): a folder sees its own headers and, of the pipeline's, only
# those listed, through symlinks in $(INC_DIR)/<layer>. `make check-includes` proves it.
INC_DIR           := $(BUILD)/include
INC_HEADERS_hal   := pc_phase.h pc_limits.h pc_config.h
INC_HEADERS_proto := pc_result.h pc_config.h pc_limits.h
INC_pipeline := -Ipipeline
INC_hal      := -Ihal -I$(INC_DIR)/hal
INC_proto    := -Iproto -I$(INC_DIR)/proto $(MODBUS_CFLAGS)
INC_firmware := -Ipipeline -Ihal -Iproto -Ifirmware $(MODBUS_CFLAGS)
INC_tests    := $(INC_firmware) -Itests
INC_STAMPS   := $(INC_DIR)/hal/.stamp $(INC_DIR)/proto/.stamp
# the include flags of the folder a source (or probe) path starts with
layer_inc = $(or $(INC_$(firstword $(subst /, ,$(1)))),$(error $(1): no include paths for its folder))

include tests/tests.mk
-include tests/bench.mk
# make fuzz: the libFuzzer harnesses (tests/fuzz/fuzz.mk)
include tests/fuzz/fuzz.mk

.PHONY: all deps test check-all run bench clean install check-nomalloc check-includes
BENCH_PROGRAMS += $(BUILD)/tests/bench_pipeline $(BUILD)/tests/bench_knobs
all: $(BUILD)/phasecam

$(BUILD)/pipeline/%.o: pipeline/%.c
	@mkdir -p $(dir $@)
	$(CC) $(INC_pipeline) $(CPPFLAGS) $(PIPE_CFLAGS) $(FRAME_LIMIT) -MMD -MP -c $< -o $@

$(BUILD)/%.o: %.c | $(INC_STAMPS)
	@mkdir -p $(dir $@)
	$(CC) $(call layer_inc,$<) $(CPPFLAGS) $(BASE_CFLAGS) $(FRAME_LIMIT) $(EXTRA_CFLAGS_$(subst /,_,$(dir $<))) -MMD -MP -c $< -o $@

$(BUILD)/%.o: %.cpp | $(INC_STAMPS)
	@mkdir -p $(dir $@)
	$(CXX) $(call layer_inc,$<) $(CPPFLAGS) $(CXX_FLAGS) $(FRAME_LIMIT) -MMD -MP -c $< -o $@

# A layer's allowed pipeline headers: relative symlinks (a header's edits rebuild through them);
# a header taken off the list loses its link.
$(INC_DIR)/%/.stamp: Makefile
	@mkdir -p $(@D)
	@rm -f $(filter-out $(addprefix $(@D)/,$(INC_HEADERS_$*)),$(wildcard $(@D)/*.h))
	@for h in $(INC_HEADERS_$*); do ln -sfr pipeline/$$h $(@D)/$$h || exit 1; done
	@touch $@

$(LIBPIPELINE): $(PIPELINE_OBJS)
	@mkdir -p $(dir $@)
	rm -f $@ && $(AR) rcs $@ $^
$(LIBHAL): $(HAL_OBJS)
	@mkdir -p $(dir $@)
	rm -f $@ && $(AR) rcs $@ $^
$(LIBPROTO): $(PROTO_OBJS)
	@mkdir -p $(dir $@)
	rm -f $@ && $(AR) rcs $@ $(if $^,$^,)
$(LIBFW): $(FW_LIB_OBJS)
	@mkdir -p $(dir $@)
	rm -f $@ && $(AR) rcs $@ $^

LINK := $(if $(filter %.cpp,$(HAL_SRCS)),$(CXX),$(CC))
$(BUILD)/phasecam: $(FW_MAIN_OBJ) $(ALL_LIBS)
	$(LINK) $(LDFLAGS) -o $@ $(FW_MAIN_OBJ) $(ALL_LIBS) $(LDLIBS)

# The pipeline may not reach the heap: its objects must not reference any allocator.
HEAP_SYMBOLS := malloc calloc realloc reallocarray free strdup strndup aligned_alloc posix_memalign memalign valloc pvalloc alloca __libc_malloc mmap sbrk brk
check-nomalloc: $(PIPELINE_OBJS)
	@bad=$$($(NM) -u $(PIPELINE_OBJS) | awk '{print $$NF}' | sort -u | grep -xE '$(subst $(space),|,$(HEAP_SYMBOLS))' || true); \
	io=$$($(NM) -u $(PIPELINE_OBJS) | awk '{print $$NF}' | sort -u | grep -xE 'fopen|fwrite|fread|printf|fprintf|puts|write|read|open|stdout|stderr' || true); \
	glob=$$($(NM) $(PIPELINE_OBJS) | awk '$$2 ~ /^[BDbdCGgSs]$$/ {print $$3}' | sort -u); \
	if [ -n "$$bad$$io$$glob" ]; then echo "check-nomalloc: pipeline/ references heap [$$bad] I/O [$$io] or has writable data [$$glob]"; exit 1; fi; \
	echo "check-nomalloc: pipeline/ has no heap, no I/O and no writable globals ($(words $(PIPELINE_OBJS)) objects)"
space := $(subst ,, )

# Include directions: each layer's flags must reject the headers it may not use. One probe per
# header, compiled with exactly the layer's flags (ALLOW must compile, FORBID must not find
# its header); no source may climb out with "../".
INC_ALLOW_pipeline  := pc.h pc_internal.h
INC_FORBID_pipeline := hal.h sim/sim.h mb_server.h regmap.h measurement.h
INC_ALLOW_hal       := hal.h sim/sim.h replay/replay.h $(INC_HEADERS_hal)
INC_FORBID_hal      := pc.h pc_internal.h pc_result.h pc_measurement.h mb_server.h regmap.h measurement.h board.h
INC_ALLOW_proto     := mb_server.h regmap.h $(INC_HEADERS_proto)
INC_FORBID_proto    := pc.h pc_internal.h pc_phase.h pc_measurement.h hal.h sim/sim.h measurement.h board.h
PROBE_DIR := $(BUILD)/include-probes
probe_cflags = $(call layer_inc,$(1)/) $(CPPFLAGS) $(if $(filter pipeline,$(1)),$(PIPE_CFLAGS),$(BASE_CFLAGS))
# $(1) layer, $(2) header, $(3) compiler and flags, $(4) file suffix, $(5) allow or forbid
define probe_one
f=$(PROBE_DIR)/$(1)/$(subst /,_,$(2))$(4); printf '#include "%s"\n' '$(2)' >$$f; \
if $(3) -fsyntax-only $$f >$$f.log 2>&1; then ok=1; else ok=0; fi; \
case "$(5):$$ok" in \
  allow:0) echo "check-includes: $(1)/ cannot include \"$(2)\" it may use:"; cat $$f.log; bad=1 ;; \
  forbid:1) echo "check-includes: $(1)/ can include \"$(2)\", which it may not"; bad=1 ;; \
  forbid:0) grep -q "$(2): No such file" $$f.log || { echo "check-includes: $(1)/ probe of \"$(2)\" failed for another reason:"; cat $$f.log; bad=1; } ;; \
esac; n=$$((n + 1));
endef
check-includes: $(INC_STAMPS)
	@rm -rf $(PROBE_DIR) && mkdir -p $(addprefix $(PROBE_DIR)/,pipeline hal proto); bad=0; n=0; \
	$(foreach l,pipeline hal proto,$(foreach h,$(INC_ALLOW_$(l)),$(call probe_one,$(l),$(h),$(CC) $(call probe_cflags,$(l)),.c,allow)) \
	  $(foreach h,$(INC_FORBID_$(l)),$(call probe_one,$(l),$(h),$(CC) $(call probe_cflags,$(l)),.c,forbid))) \
	$(foreach h,$(INC_FORBID_hal),$(call probe_one,hal,$(h),$(CXX) $(call layer_inc,hal/) $(CPPFLAGS) $(CXX_FLAGS),.cpp,forbid)) \
	up=$$(grep -rnE '^[[:space:]]*#[[:space:]]*include[[:space:]]*[<"][^">]*\.\./' pipeline hal proto firmware tests \
	  --include='*.c' --include='*.h' --include='*.cpp' --include='*.hpp' || true); \
	if [ -n "$$up" ]; then echo "check-includes: includes that climb out with ../:"; echo "$$up"; bad=1; fi; \
	[ $$bad = 0 ] || exit 1; \
	echo "check-includes: pipeline/, hal/ and proto/ reach only their allowed headers ($$n probes), no ../ includes"

deps:
	@installed=" $$(dpkg-query -W -f='$${Package}=$${db:Status-Abbrev}\n' $(DEB_PACKAGES) 2>/dev/null | sed -n 's/=ii *$$//p' | tr '\n' ' ')"; \
	missing=""; for p in $(DEB_PACKAGES); do case "$$installed" in *" $$p "*) ;; *) missing="$$missing $$p";; esac; done; \
	if [ -n "$$missing" ]; then echo "deps: installing$$missing"; \
	  if [ "$$(id -u)" = 0 ]; then SUDO=; else SUDO=sudo; fi; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing >/dev/null || { echo "deps: apt-get failed for$$missing"; exit 1; }; \
	else echo "deps: all Debian packages present"; fi

# The quick loop: every suite, JOBS at a time (default: the machine's cores); the last line on
# stdout is "N passed, N failed". One suite: make test TEST_SUITES=test_flags; one test of it:
# TEST_FILTER='test_hg*' (tests/cmocka_env.c). On a failure make exits 2 and, GNU make being what it
# is, adds its own "make: *** [Makefile:N: test] Error 1" on stderr after that line: a failing
# recipe always gets it, and ignoring the error (a '-' recipe) would make the exit status 0.
JOBS ?= $(shell nproc 2>/dev/null || echo 1)
test: deps
	@$(MAKE) --no-print-directory test-build
	@BUILD=$(BUILD) JOBS=$(JOBS) TEST_APART='$(TEST_APART)' bash tests/run_suites.sh $(TEST_SUITES:%=$(BUILD)/tests/%)

# The whole loop: the quick one, the aarch64 build and its suites under qemu-user (installs the
# cross toolchain when missing), the benchmarks. Runs all three, then says which failed.
check-all: deps
	@$(MAKE) --no-print-directory test; t=$$?; \
	JOBS=$(JOBS) bash tests/cross_test.sh; c=$$?; \
	$(MAKE) --no-print-directory bench; b=$$?; \
	echo "check-all: make test exit $$t, tests/cross_test.sh exit $$c, make bench exit $$b"; \
	[ $$t = 0 ] && [ $$c = 0 ] && [ $$b = 0 ]

# `make print-VAR`: a variable's value (tests/cross_test.sh reads TEST_APART so)
print-%:
	@echo '$($*)'

# the milk scene with multiple scattering simulated (ss Z = 0.2), as a real tank of diluted milk is
RUN_SCENE ?= tests/scenes/bench_ms_milk_hg09.scene
RUN_REFERENCE ?= tests/scenes/bench_clear_water.scene
RUN_OUT   ?= out
run: deps
	@$(MAKE) --no-print-directory all
	$(BUILD)/phasecam run --board board/$(BOARD).conf --scene $(RUN_SCENE) --reference-scene $(RUN_REFERENCE) --out $(RUN_OUT)

# Benchmarks: each program prints its own table (ratios against a baseline in the same process).
bench: deps
	@$(MAKE) --no-print-directory all $(BENCH_PROGRAMS)
	@for b in $(BENCH_PROGRAMS); do echo "== $$b"; $$b || exit 1; done
	@echo "== bench-pyfai" && $(MAKE) --no-print-directory bench-pyfai

$(BUILD)/tests/bench_pipeline: $(BUILD)/tests/bench_pipeline.o $(BUILD)/tests/testutil.o $(ALL_LIBS)
	$(LINK) $(LDFLAGS) -o $@ $< $(BUILD)/tests/testutil.o $(ALL_LIBS) $(LDLIBS)
$(BUILD)/tests/bench_knobs: $(BUILD)/tests/bench_knobs.o $(BUILD)/tests/testutil.o $(ALL_LIBS)
	$(LINK) $(LDFLAGS) -o $@ $< $(BUILD)/tests/testutil.o $(ALL_LIBS) $(LDLIBS)

# A board file already installed is the user's (a calibrated pixel_mm, a reference_file): it is
# never overwritten; a shipped one that differs goes beside it as NAME.conf.dist.
install: all
	install -d $(DESTDIR)$(PREFIX)/bin $(DESTDIR)$(PHASECAM_CONFDIR) $(DESTDIR)$(MANDIR)/man1
	install -m 755 $(BUILD)/phasecam $(DESTDIR)$(PREFIX)/bin/phasecam
	install -m 644 docs/phasecam.1 $(DESTDIR)$(MANDIR)/man1/phasecam.1
	@for f in board/*.conf; do t='$(DESTDIR)$(PHASECAM_CONFDIR)'/$${f##*/}; \
	  if [ ! -e "$$t" ]; then install -m 644 "$$f" "$$t" && echo "install: $$t" || exit 1; \
	  elif cmp -s "$$f" "$$t"; then echo "install: $$t is the shipped one already"; \
	  else install -m 644 "$$f" "$$t.dist" && echo "install: $$t kept as it is (yours); the shipped version is $$t.dist" || exit 1; fi; \
	done

# phasecam(1), from the help texts (docs/gen_man.py); tests/test_hw_install.c checks it is current.
.PHONY: man
man: $(BUILD)/phasecam
	/usr/bin/python3 docs/gen_man.py $(BUILD)/phasecam >docs/phasecam.1.tmp && mv docs/phasecam.1.tmp docs/phasecam.1

clean:
	rm -rf $(BUILD)

-include $(shell find $(BUILD) -name '*.d' 2>/dev/null)
