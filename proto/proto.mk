# proto/: the Modbus register map, its validation and the server (libmodbus 3.1.6 underneath).
# gen/ holds the generator of registers.csv, commands.csv and REGISTERS.md (not in the library).
PROTO_SRCS += $(wildcard proto/*.c)
LDLIBS     += $(shell pkg-config --libs libmodbus 2>/dev/null || echo -lmodbus)
MODBUS_CFLAGS := $(shell pkg-config --cflags libmodbus 2>/dev/null || echo -I/usr/include/modbus)
LDLIBS     += -lpthread
DEB_PACKAGES += libmodbus-dev mbpoll socat python3-pymodbus python3-serial
# serve --http (proto/http_server.c): libmicrohttpd; its test loads the page in headless Chromium
LDLIBS     += $(shell pkg-config --libs libmicrohttpd 2>/dev/null || echo -lmicrohttpd)
DEB_PACKAGES += libmicrohttpd-dev chromium

REGMAP_GEN   := $(BUILD)/proto/gen_regmap
REGMAP_FILES := proto/registers.csv proto/commands.csv proto/REGISTERS.md

$(REGMAP_GEN): $(BUILD)/proto/gen/gen_regmap.o $(BUILD)/libproto.a
	$(CC) $(LDFLAGS) -o $@ $^ $(LDLIBS)

# Regenerates the committed map files from proto/regmap.c (tests/test_proto.c checks them).
.PHONY: regmap
regmap: $(REGMAP_GEN)
	$(REGMAP_GEN) proto
