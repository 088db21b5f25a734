# Cross-building and installing. Included by hal/hal.mk before anything uses the tools.
#   make BOARD=rpi5 CROSS=aarch64-linux-gnu-       64-bit Arm build in build/aarch64-linux-gnu
#   make install PREFIX=/usr/local DESTDIR=...      adds the systemd unit to the Makefile's install
# CROSS uses Debian's cross toolchain and multiarch libraries; tests/cross_test.sh installs them,
# builds, and runs the test suites under qemu-user.
CROSS ?=
PKG_CONFIG ?= pkg-config
# The CPU a board's build is tuned for, with CROSS: the Raspberry Pi 5's BCM2712 is four
# Cortex-A76 (Armv8.2-A). qemu-user's default CPU ("max") runs that code. CPU_FLAGS= for none.
CPU_FLAGS_rpi5 := -mcpu=cortex-a76
# the Raspberry Pi 4's BCM2711: four Cortex-A72 (Armv8-A)
CPU_FLAGS_rpi4 := -mcpu=cortex-a72
CPU_FLAGS ?= $(CPU_FLAGS_$(BOARD))
ifneq ($(CROSS),)
CROSS_TRIPLET := $(patsubst %-,%,$(CROSS))
# the flags ride on the compiler's name, so compiling and linking, C and C++, all get them
CC  := $(CROSS)gcc $(CPU_FLAGS)
CXX := $(CROSS)g++ $(CPU_FLAGS)
AR  := $(CROSS)ar
NM  := $(CROSS)nm
# pkg-config sees the target's .pc files only; the headers are shared, the libraries are not
PKG_CONFIG := PKG_CONFIG_LIBDIR=/usr/lib/$(CROSS_TRIPLET)/pkgconfig:/usr/share/pkgconfig pkg-config
ifeq ($(origin BUILD),file)
BUILD := build/$(CROSS_TRIPLET)
endif
endif

# Where `make install` puts things: PREFIX/bin/phasecam, the board files in PHASECAM_CONFDIR
# (/etc/phasecam for PREFIX=/usr, else PREFIX/etc/phasecam), and the systemd unit for
# `phasecam serve` with the board BOARD names (board/phasecam.service) in UNITDIR, and
# phasecam(1) in MANDIR/man1. The unit runs serve unattended, so a board whose camera is the
# simulator (it needs --scene, BOARD=sim) gets none; UNIT=no installs none for any board.
UNITDIR ?= $(PREFIX)/lib/systemd/system
MANDIR ?= $(PREFIX)/share/man
PHASECAM_CONFDIR ?= $(if $(filter /usr /usr/,$(PREFIX)),/etc,$(PREFIX)/etc)/phasecam
UNIT ?= auto
SIM_CAMERA_LINE := ^[[:space:]]*camera[[:space:]]*=[[:space:]]*sim[[:space:]]*(\#.*)?$$
.PHONY: install-unit
install: install-unit
install-unit:
	@test -f board/$(BOARD).conf || { echo "install: board/$(BOARD).conf does not exist, expected BOARD=<name of a board file>"; exit 1; }
	@case '$(UNIT)' in auto|no) ;; *) echo "install: UNIT=$(UNIT), expected auto or no"; exit 1 ;; esac
	@if [ '$(UNIT)' = no ]; then echo "install: no systemd unit (UNIT=no)"; \
	elif grep -Eq '$(SIM_CAMERA_LINE)' board/$(BOARD).conf; then \
	  echo "install: no systemd unit for BOARD=$(BOARD): its camera is the simulator, which serve runs only with --scene (BOARD=rpi5: the Raspberry Pi bench)"; \
	else install -d '$(DESTDIR)$(UNITDIR)' && \
	  sed -e 's|@BINDIR@|$(PREFIX)/bin|g' -e 's|@CONFDIR@|$(PHASECAM_CONFDIR)|g' \
	    -e 's|@BOARD@|$(BOARD)|g' board/phasecam.service >'$(DESTDIR)$(UNITDIR)/phasecam.service' && \
	  chmod 644 '$(DESTDIR)$(UNITDIR)/phasecam.service' && echo "install: $(DESTDIR)$(UNITDIR)/phasecam.service for board $(BOARD)"; fi
