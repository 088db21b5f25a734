# hal/: the HAL core, the simulator, and the real backends (libcamera, gpiod, replay + record).
# Cross-building and installation rules come first: they set the tools and pkg-config used below.
include hal/cross.mk

HAL_SRCS += $(wildcard hal/*.c) $(wildcard hal/sim/*.c)
HAL_SRCS += $(wildcard hal/libcamera/*.c) $(wildcard hal/libcamera/*.cpp)
HAL_SRCS += $(wildcard hal/gpiod/*.c) $(wildcard hal/replay/*.c)
HAL_SRCS += $(wildcard hal/drm/*.c)

# libcamera (C++ shim: Debian 12's 0.0.3, Debian 13's 0.4, the Raspberry Pi fork's 0.3 and later;
# lc_camera.cpp checks LIBCAMERA_VERSION_* where the API differs), libgpiod 1.6 or 2.x, libpng
# 1.6 and LibRaw for recorded frames.
DEB_PACKAGES += g++ libcamera-dev libgpiod-dev libpng-dev libraw-dev
# libgpiod's API by the installed version: 2.x has the v2 API (hal/gpiod/gpiod_lines.c). Tests see
# it too (tests/test_hw_gpiod_lines.c emulates the API the build uses).
HAL_GPIOD_API := $(if $(shell $(PKG_CONFIG) --atleast-version=2 libgpiod 2>/dev/null && echo 2),2,1)
EXTRA_CFLAGS_hal_gpiod_ += -DHAL_GPIOD_API=$(HAL_GPIOD_API)
EXTRA_CFLAGS_tests_ += -DHAL_GPIOD_API=$(HAL_GPIOD_API)
# libdrm 2.4.114 for the projector light (hal/drm: KMS modeset, dumb buffers, page flips).
DEB_PACKAGES += libdrm-dev
HAL_PC_CFLAGS = $(shell $(PKG_CONFIG) --cflags $(1) 2>/dev/null)
CXXFLAGS += $(call HAL_PC_CFLAGS,libcamera)
EXTRA_CFLAGS_hal_replay_ := $(call HAL_PC_CFLAGS,libpng libraw)
HAL_DRM_CFLAGS := $(or $(call HAL_PC_CFLAGS,libdrm),-I/usr/include/libdrm)
EXTRA_CFLAGS_hal_drm_ := $(HAL_DRM_CFLAGS)
LDLIBS += $(shell $(PKG_CONFIG) --libs libcamera 2>/dev/null || echo -lcamera -lcamera-base)
LDLIBS += $(shell $(PKG_CONFIG) --libs libgpiod 2>/dev/null || echo -lgpiod)
LDLIBS += $(shell $(PKG_CONFIG) --libs libdrm 2>/dev/null || echo -ldrm)
LDLIBS += $(shell $(PKG_CONFIG) --libs libpng 2>/dev/null || echo -lpng16)
LDLIBS += $(shell $(PKG_CONFIG) --libs libraw 2>/dev/null || echo -lraw)

# The fake-DRM suite (tests/test_hw_drm.c) sees libdrm's headers and takes the place of the libdrm
# calls hal/drm makes, and of mmap on the fake card, at link time (__wrap_*; __real_* reaches
# libdrm itself on a machine with vkms).
HAL_DRM_WRAPPED := drmModeGetResources drmModeFreeResources drmModeGetConnector \
    drmModeFreeConnector drmModeGetEncoder drmModeFreeEncoder drmModeCreateDumbBuffer \
    drmModeDestroyDumbBuffer drmModeMapDumbBuffer drmModeAddFB drmModeRmFB drmModeSetCrtc \
    drmModePageFlip drmHandleEvent mmap munmap
$(BUILD)/tests/test_hw_drm.o: CPPFLAGS += $(HAL_DRM_CFLAGS)
$(BUILD)/tests/test_hw_drm: LDFLAGS += $(foreach f,$(HAL_DRM_WRAPPED),-Wl,--wrap=$(f))
