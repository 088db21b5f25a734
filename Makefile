# phasecam: `make` builds build/phasecam; see README.md for the other targets.
CC      ?= gcc
CXX     ?= g++
AR      ?= ar
NM      ?= nm
BUILD   ?= build
PREFIX  ?= /usr/local
DESTDIR ?=
BOARD   ?= sim
.DEFAULT_GOAL := all

WARN      := -Wall -Wextra -Werror
CSTD      := -std=c11 -D_POSIX_C_SOURCE=200809L -D_DEFAULT_SOURCE
OPT       ?= -O2 -g
CFLAGS    ?=
CPPFLAGS  += -I. -Ipipeline -Ihal -Iproto -Ifirmware
BASE_CFLAGS := $(CSTD) $(OPT) $(WARN) $(CFLAGS)
PIPE_CFLAGS := $(BASE_CFLAGS) -Wconversion
LDLIBS    += -lm

# Debian packages the build and the tests need (installed by `make deps` when missing).
DEB_PACKAGES := gcc make pkg-config libcmocka-dev python3-numpy python3-scipy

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

include tests/tests.mk
-include tests/bench.mk

.PHONY: all deps test run bench clean install check-nomalloc
BENCH_PROGRAMS += $(BUILD)/tests/bench_pipeline $(BUILD)/tests/bench_knobs
all: $(BUILD)/phasecam

$(BUILD)/pipeline/%.o: pipeline/%.c
	@mkdir -p $(dir $@)
	$(CC) $(CPPFLAGS) $(PIPE_CFLAGS) -MMD -MP -c $< -o $@

$(BUILD)/%.o: %.c
	@mkdir -p $(dir $@)
	$(CC) $(CPPFLAGS) $(BASE_CFLAGS) $(EXTRA_CFLAGS_$(subst /,_,$(dir $<))) -MMD -MP -c $< -o $@

$(BUILD)/%.o: %.cpp
	@mkdir -p $(dir $@)
	$(CXX) $(CPPFLAGS) -std=c++17 $(OPT) $(WARN) $(CXXFLAGS) -MMD -MP -c $< -o $@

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

deps:
	@missing=""; for p in $(DEB_PACKAGES); do dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then echo "deps: installing$$missing"; \
	  if [ "$$(id -u)" = 0 ]; then SUDO=; else SUDO=sudo; fi; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing >/dev/null || { echo "deps: apt-get failed for$$missing"; exit 1; }; \
	else echo "deps: all Debian packages present"; fi

test: deps
	@$(MAKE) --no-print-directory test-build
	@BUILD=$(BUILD) bash tests/run_suites.sh $(TEST_SUITES:%=$(BUILD)/tests/%)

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

$(BUILD)/tests/bench_pipeline: $(BUILD)/tests/bench_pipeline.o $(BUILD)/tests/testutil.o $(ALL_LIBS)
	$(LINK) $(LDFLAGS) -o $@ $< $(BUILD)/tests/testutil.o $(ALL_LIBS) $(LDLIBS)
$(BUILD)/tests/bench_knobs: $(BUILD)/tests/bench_knobs.o $(BUILD)/tests/testutil.o $(ALL_LIBS)
	$(LINK) $(LDFLAGS) -o $@ $< $(BUILD)/tests/testutil.o $(ALL_LIBS) $(LDLIBS)

install: all
	install -d $(DESTDIR)$(PREFIX)/bin $(DESTDIR)$(PHASECAM_CONFDIR)
	install -m 755 $(BUILD)/phasecam $(DESTDIR)$(PREFIX)/bin/phasecam
	install -m 644 board/*.conf $(DESTDIR)$(PHASECAM_CONFDIR)/

clean:
	rm -rf $(BUILD)

-include $(shell find $(BUILD) -name '*.d' 2>/dev/null)
