#!/usr/bin/python3
"""Writes the seed corpora of tests/fuzz/corpus/ (run from the repository top; the committed
files are this script's output plus copies of board/*.conf, a few tests/scenes/*.scene and one
reference file made by `phasecam reference`). Each seed is a valid input or a near miss, small."""
import os, shutil, struct, sys, zlib

top = "tests/fuzz/corpus"


def put(target, name, data):
    d = os.path.join(top, target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data if isinstance(data, bytes) else data.encode())


# ---- PGM: both readers
pgms = {
    "8bit.pgm": b"P5\n3 2\n255\n" + bytes([0, 1, 2, 253, 254, 255]),
    "16bit.pgm": b"P5\n2 2\n4095\n" + struct.pack(">4H", 0, 1, 4094, 4095),
    "comment.pgm": b"P5\n# exposure 1000 us\n# by phasecam simulate\n2 1\n65535\n\xff\xff\x00\x00",
    "maxval1.pgm": b"P5 1 3 1 \x00\x01\x00",
    "above_maxval.pgm": b"P5\n2 1\n100\n\x64\x65",
    "trailing.pgm": b"P5\n1 1\n255\n\x00\x00",
}
for k, v in pgms.items():
    put("pgm", k, v)
    put("replay_pgm", k, v)


# ---- PNG: greyscale 8 and 16 bit, tEXt, sBIT
def chunk(t, d):
    return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)


def png(w, h, depth, rows, extra=b"", interlace=0):
    ihdr = struct.pack(">IIBBBBB", w, h, depth, 0, 0, 0, interlace)
    raw = b"".join(b"\x00" + r for r in rows)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + extra +
            chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


put("png", "gray8.png", png(3, 2, 8, [bytes([0, 1, 2]), bytes([253, 254, 255])]))
put("png", "gray16_text.png", png(2, 2, 16, [struct.pack(">2H", 0, 4095)] * 2,
    chunk(b"sBIT", b"\x0c") + chunk(b"tEXt", b"exposure_us\x001000") +
    chunk(b"tEXt", b"analogue_gain\x002.0")))
put("png", "interlaced.png", png(2, 2, 8, [b"\x00\x01", b"\x02\x03"], interlace=1))

# ---- board files, scenes
for f in ("board/sim.conf", "board/rpi5.conf"):
    put("board", os.path.basename(f), open(f, "rb").read())
put("board", "bracket.conf", "name = fuzz\ncamera = sim\nlight = sim\nclock = sim\n"
    "exposures_us = 5, 100, 1000\nframes_per_exposure = 2\nmodbus_tcp = 127.0.0.1:1502\n")
for f in ("hg09_12bit.scene", "dark_only.scene", "bayer_rggb_12bit.scene", "glass_hg09_12bit.scene"):
    put("scene", f, open(os.path.join("tests/scenes", f), "rb").read())

# ---- a recording's index (the harness's folder holds a.pgm, 8-bit with an exposure comment,
#      and b.pgm, 16-bit)
put("replay_index", "two.txt", "# FILE LIGHT EXPOSURE_US [GAIN]\nb.pgm off 1000\na.pgm on file 2.0\n")
put("replay_index", "comment_only.txt", "# nothing\n\n")
put("replay_index", "climbs.txt", "../a.pgm on 1000\n")
put("replay_index", "absolute.txt", "/etc/hostname on 1000\n")


# ---- Modbus: chunks of (header byte: count | 0x80 silence after | 0xFF two seconds), bytes
def chunks(*parts):
    out = b""
    for p in parts:
        if p == "2s":
            out += b"\xff"
        else:
            data, silent = p if isinstance(p, tuple) else (p, False)
            assert len(data) < 128
            out += bytes([len(data) | (0x80 if silent else 0)]) + data
    return out


def mbap(tid, unit, pdu):
    return struct.pack(">HHHB", tid, 0, len(pdu) + 1, unit) + pdu


read_in = bytes([0x04, 0, 0, 0, 6])
read_hold = bytes([0x03, 0, 10, 0, 5])
write_multi = bytes([0x10, 0, 14, 0, 1, 2, 0, 128])
write_one = bytes([0x06, 0, 15, 0, 2])
bits = bytes([0x02, 0, 0, 0, 6])
ident = bytes([0x2B, 0x0E, 0x01, 0x00])
report = bytes([0x11])
measure = bytes([0x10, 0, 0, 0, 2, 4, 0, 1, 0, 7])
put("modbus_tcp", "reads.bin", chunks(mbap(1, 1, read_in), mbap(2, 1, read_hold), mbap(3, 255, bits)))
put("modbus_tcp", "writes.bin", chunks(mbap(4, 1, write_multi) + mbap(5, 1, write_one), mbap(6, 1, measure)))
put("modbus_tcp", "identity.bin", chunks(mbap(7, 1, ident), mbap(8, 1, report)))
put("modbus_tcp", "split_timeout.bin", chunks(mbap(9, 1, read_in)[:5], "2s", mbap(10, 1, read_in)))
put("modbus_tcp", "bad_proto.bin", chunks(b"\x00\x01\x00\x07\x00\x06\x01\x04\x00\x00\x00\x01"))
put("modbus_tcp", "length_lies.bin", chunks(b"\x00\x01\x00\x00\x00\x09\x01\x04\x00\x00\x00\x01\x00\x00\x00"))


def crc16(b):
    crc = 0xFFFF
    for x in b:
        crc ^= x
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return crc


def rtu(unit, pdu):
    f = bytes([unit]) + pdu
    return f + struct.pack("<H", crc16(f))


put("modbus_rtu", "reads.bin", chunks((rtu(1, read_in), True), (rtu(1, read_hold), True), (rtu(1, bits), True)))
put("modbus_rtu", "writes.bin", chunks((rtu(1, write_multi), True), (rtu(0, write_one), True)))
put("modbus_rtu", "identity.bin", chunks((rtu(1, ident), True), (rtu(1, report), True)))
put("modbus_rtu", "split.bin", chunks(rtu(1, read_in)[:3], (rtu(1, read_in)[3:], True), (rtu(2, read_in), True)))
put("modbus_rtu", "unknown_fc.bin", chunks((rtu(1, bytes([0x07])), True), (rtu(1, bytes([0x41, 1, 2, 3])), True)))
put("modbus_rtu", "bad_crc.bin", chunks((rtu(1, read_in)[:-1] + b"\x00", False), (rtu(1, read_in), True)))

# ---- libcamera raw unpacking: packing, bits, width (2 bytes), height, stride (3), dst (3), pad
def unpack_seed(packing, bits, w, h, stride, row_data):
    hdr = bytes([packing, (bits - 6) % 12, w - 1 & 0xFF, (w - 1) >> 8, h - 1, stride & 0xFF,
                 stride >> 8 & 0xFF, 0, (w * h) & 0xFF, (w * h) >> 8 & 0xFF, 0, 0])
    return hdr + row_data * h


put("lc_unpack", "u8.bin", unpack_seed(1, 8, 4, 2, 4, bytes([1, 2, 3, 4])))
put("lc_unpack", "u16le.bin", unpack_seed(2, 12, 2, 2, 4, bytes([0xff, 0x0f, 0x01, 0x00])))
put("lc_unpack", "u16le_msb.bin", unpack_seed(3, 10, 2, 2, 4, bytes([0xc0, 0xff, 0x40, 0x00])))
put("lc_unpack", "csi2p10.bin", unpack_seed(4, 10, 4, 2, 5, bytes([1, 2, 3, 4, 0xe4])))
put("lc_unpack", "csi2p12.bin", unpack_seed(5, 12, 2, 2, 3, bytes([1, 2, 0x21])))

# ---- a reference file, as `phasecam reference` writes it (argument: its path)
if len(sys.argv) > 1:
    put("reference", "bench_clear_water.ref", open(sys.argv[1], "rb").read())
