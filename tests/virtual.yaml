%YAML 1.1
---
# libcamera 0.4 virtual pipeline handler: one camera for tests/lc_virtual.c (.ci/run copies
# this to /usr/share/libcamera/pipeline/virtual/virtual.yaml in its Debian 13 root).
"Virtual0":
  supported_formats:
    - width: 1920
      height: 1080
    - width: 640
      height: 480
  test_pattern: "bars"
  location: "CameraLocationFront"
  model: "Virtual Video Device"
