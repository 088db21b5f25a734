#!/usr/bin/python3
"""An integrator's client, written with pymodbus (Debian's python3-pymodbus: 3.0 in Debian 12,
3.8 in Debian 13; it runs on both) from proto/REGISTERS.md alone: reads the identity, writes
settings, starts a measurement, waits for it and reads the whole result back.
tests/test_proto_clients.c runs it against `phasecam serve` over TCP and over RTU (a socat
pseudo-terminal pair) and checks what it prints; the physics (p against the scene's truth) is
checked there, not here.

usage: pymodbus_client.py tcp HOST PORT OUT | rtu DEVICE BAUD OUT  [--bins N] [--seq S]
                          [--check-map REGISTERS.csv COMMANDS.csv]
OUT gets `key=value` lines, then one `bin=i,theta,p,p_err,valid,flags` line per bin.
--check-map instead imports the map as an integrator would (csv module) and asks the server for
every entry: each is answered, one past each table is refused, writes go where `access` says.
Exit 0 when every protocol step answered as the map says; 1 with the reason on stderr.
Run it with /usr/bin/python3 (the interpreter that has Debian's pymodbus)."""

import argparse
import csv
import inspect
import statistics
import sys
import time

from pymodbus.client import ModbusSerialClient, ModbusTcpClient
from pymodbus.exceptions import ModbusException

UNIT = 1
# addresses from proto/REGISTERS.md (input registers unless said otherwise)
MAGIC, MAP_VERSION, FW_VERSION, MAX_BINS = 0, 2, 3, 5
STATUS, ERROR_CODE, PROGRESS, COMMAND_ACK = 10, 11, 12, 13
RESULT_SEQ, BINS, N_VALID, RESULT_INFO, HG_G, HG_G_ERR = 100, 101, 102, 103, 106, 108
THETA, P, P_ERR, FLAGS = 1000, 4000, 7000, 10000
VALID_BITS = 1000                                   # discrete inputs
H_COMMAND, H_DEPTH, H_PIXEL, H_BINS, H_FRAMES = 0, 10, 12, 14, 15   # holding
H_LIGHT_COLOR, H_LABEL, LABEL_REGS = 33, 35, 32
CMD_MEASURE = 1
ST_BUSY, ST_DONE, ST_FAULT = 1 << 4, 1 << 5, 1 << 6
CHUNK = 124                                         # registers per read (125 at most, even)


class Fail(Exception):
    pass


def ok(rr, what):
    if rr is None or rr.isError():
        raise Fail(f"{what}: {rr}")
    return rr


def exception_code(rr):
    """The exception code of an answer, 0 if it was no exception."""
    if rr is not None and rr.isError() and hasattr(rr, "exception_code"):
        return rr.exception_code
    if rr is not None and rr.isError():
        raise Fail(f"expected an exception answer, got {rr}")
    return 0


# pymodbus changed its API between Debian 12 (3.0) and Debian 13 (3.8); what differs is asked of
# the installed module, not of its version string.
# the unit id keyword: slave= in 3.0 and 3.8, device_id= in later releases
UNIT_KW = ("device_id" if "device_id" in
           inspect.signature(ModbusTcpClient.read_input_registers).parameters else "slave")
ID = {UNIT_KW: UNIT}
# floats: the client's converters where it has them (3.8; 3.8 says its payload module goes in
# 3.9), else the payload module with 3.0's Endian.Big
HAS_CONVERT = hasattr(ModbusTcpClient, "convert_from_registers")


def floats(words):
    """ABCD float32 pairs of registers, as a list."""
    if len(words) % 2:
        raise Fail(f"{len(words)} registers are no whole number of float32 pairs")
    if not words:
        return []
    if HAS_CONVERT:
        out = ModbusTcpClient.convert_from_registers(
            list(words), ModbusTcpClient.DATATYPE.FLOAT32, word_order="big")
        return out if isinstance(out, list) else [out]          # one float comes back bare
    from pymodbus.constants import Endian
    from pymodbus.payload import BinaryPayloadDecoder
    dec = BinaryPayloadDecoder.fromRegisters(words, byteorder=Endian.Big, wordorder=Endian.Big)
    return [dec.decode_32bit_float() for _ in range(len(words) // 2)]


def f32_words(value):
    if HAS_CONVERT:
        return ModbusTcpClient.convert_to_registers(
            float(value), ModbusTcpClient.DATATYPE.FLOAT32, word_order="big")
    from pymodbus.constants import Endian
    from pymodbus.payload import BinaryPayloadBuilder
    b = BinaryPayloadBuilder(byteorder=Endian.Big, wordorder=Endian.Big)
    b.add_32bit_float(value)
    return b.to_registers()


def read_device_identification(c):
    """Read Device Identification (0x2B/0x0E), basic objects from object 0."""
    if hasattr(c, "read_device_information"):
        return c.read_device_information(read_code=1, object_id=0, **ID)
    # pymodbus 3.0: no client method; the request is built and executed
    from pymodbus.mei_message import ReadDeviceInformationRequest
    return c.execute(ReadDeviceInformationRequest(read_code=1, object_id=0, unit=UNIT))


def report_server_id(c):
    """Report Server ID (0x11)."""
    if hasattr(c, "report_slave_id"):
        return c.report_slave_id(**ID)
    from pymodbus.other_message import ReportSlaveIdRequest      # pymodbus 3.0, as above
    return c.execute(ReportSlaveIdRequest(unit=UNIT))


def read_input(c, addr, count):
    out = []
    while count > 0:
        n = min(CHUNK, count)
        out += ok(c.read_input_registers(addr, count=n, **ID), f"read input {addr}+{n}").registers
        addr += n
        count -= n
    return out


def read_bits(c, addr, count):
    out = []
    while count > 0:
        n = min(2000, count)
        out += ok(c.read_discrete_inputs(addr, count=n, **ID), f"read discrete {addr}+{n}").bits[:n]
        addr += n
        count -= n
    return out


def check_map(c, registers_csv, commands_csv, put):
    """Every row of registers.csv against the live server."""
    with open(registers_csv, newline="") as f:
        rows = list(csv.DictReader(f))
    need = ["name", "table", "address", "reference", "count", "type", "access", "unit",
            "description"]
    missing = [k for k in need if k not in rows[0]]
    if missing:
        raise Fail(f"{registers_csv}: no column(s) {missing}")
    base = {"coil": 1, "discrete": 100001, "input": 300001, "holding": 400001}
    mapped = {}
    for r in rows:
        a, n = int(r["address"]), int(r["count"])
        if int(r["reference"]) != base[r["table"]] + a:
            raise Fail(f"{r['name']}: reference {r['reference']} is not {base[r['table']]} + {a}")
        mapped.setdefault(r["table"], set()).update(range(a, a + n))
    reads = refused = writes = 0

    def read(table, a, n):
        if table == "discrete":
            return c.read_discrete_inputs(a, count=n, **ID)
        if table == "input":
            return c.read_input_registers(a, count=n, **ID)
        return c.read_holding_registers(a, count=n, **ID)

    for r in rows:
        t, a, n = r["table"], int(r["address"]), int(r["count"])
        per = 2000 if t == "discrete" else CHUNK
        for start in sorted({a, a + max(0, n - per)}):
            k = min(per, n)
            ok(read(t, start, k), f"{r['name']}: read {t} {start}+{k}")
            reads += 1
        if a + n not in mapped[t]:
            code = exception_code(read(t, a + n, 1))
            if code != 2:
                raise Fail(f"{r['name']}: read one past it ({t} {a + n}) answered {code}, not 02")
            refused += 1
        if t != "holding":
            continue
        words = ok(read(t, a, n), f"{r['name']}: read").registers
        if r["access"] == "r":
            if exception_code(c.write_registers(a, words, **ID)) != 2:
                raise Fail(f"{r['name']}: a write to a read-only register was not refused with 02")
            refused += 1
        elif r["name"] == "command":
            # nothing has run: it holds 0, which is no command code
            if exception_code(c.write_registers(a, words, **ID)) != 3:
                raise Fail("command: writing 0 was not refused with 03")
            refused += 1
        else:
            ok(c.write_registers(a, words, **ID), f"{r['name']}: write its own value back")
            writes += 1
    with open(commands_csv, newline="") as f:
        cmds = {row["name"]: int(row["code"]) for row in csv.DictReader(f)}
    for name in ("measure", "capture_reference", "abort", "reset"):
        if name not in cmds:
            raise Fail(f"{commands_csv}: no command {name}")
    put("map_rows", len(rows))
    put("map_reads", reads)
    put("map_refused", refused)
    put("map_writes", writes)
    put("commands", ",".join(f"{k}={v}" for k, v in cmds.items()))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("mode", choices=["tcp", "rtu"])
    ap.add_argument("where")
    ap.add_argument("port_or_baud", type=int)
    ap.add_argument("out")
    ap.add_argument("--bins", type=int, default=200)
    ap.add_argument("--seq", type=int, default=4242)
    ap.add_argument("--check-map", nargs=2, metavar=("REGISTERS_CSV", "COMMANDS_CSV"))
    a = ap.parse_args()
    if a.mode == "tcp":
        c = ModbusTcpClient(a.where, port=a.port_or_baud, timeout=3, retries=0)
    else:
        # no parity: pyserial cannot set even parity on a pseudo-terminal
        c = ModbusSerialClient(port=a.where, baudrate=a.port_or_baud, parity="N", stopbits=1,
                               bytesize=8, timeout=3, retries=0)
    if not c.connect():
        raise Fail(f"cannot connect to {a.where}")
    kv = []

    def put(k, v):
        kv.append(f"{k}={v}")

    if a.check_map:
        check_map(c, a.check_map[0], a.check_map[1], put)
        c.close()
        with open(a.out, "w") as f:
            f.write("\n".join(kv) + "\n")
        return 0

    # identity
    ident = ok(c.read_input_registers(MAGIC, count=6, **ID), "identity").registers
    put("magic", f"0x{ident[0] << 16 | ident[1]:08X}")
    put("map_version", ident[MAP_VERSION])
    put("fw_version", ident[FW_VERSION] << 16 | ident[FW_VERSION + 1])
    put("max_bins", ident[MAX_BINS])
    di = ok(read_device_identification(c), "read device identification")
    for k, name in ((0, "vendor"), (1, "product_code"), (2, "revision")):
        put(name, di.information.get(k, b"?").decode("ascii", "replace"))
    rs = ok(report_server_id(c), "report server id")
    # pymodbus 3.0 and 3.8 keep the whole payload (server id, run indicator, text) as the identifier
    put("server_id", rs.identifier[2:].decode("ascii", "replace"))
    put("server_id_unit", rs.identifier[0])
    put("server_id_run", rs.identifier[1])

    # exceptions a careless client meets: each must be the map's code
    put("ex_coils", exception_code(c.read_coils(0, count=1, **ID)))
    put("ex_bins_7", exception_code(c.write_register(H_BINS, 7, **ID)))
    put("ex_write_ack", exception_code(c.write_register(2, 1, **ID)))
    put("ex_unmapped", exception_code(c.read_input_registers(6, count=1, **ID)))
    put("ex_command_99", exception_code(c.write_registers(H_COMMAND, [99, 1], **ID)))

    # settings: depth and pixel as ABCD floats, bins, one frame per exposure; read back
    ok(c.write_registers(H_DEPTH, f32_words(50.0) + f32_words(0.05), **ID), "write geometry")
    ok(c.write_registers(H_BINS, [a.bins, 1], **ID), "write bins, frames")
    h = ok(c.read_holding_registers(H_DEPTH, count=6, **ID), "read settings").registers
    d, px = floats(h[0:4])
    put("depth_mm", f"{d:.6g}")
    put("pixel_mm", f"{px:.6g}")
    put("bin_count", h[4])
    put("frames_averaged", h[5])

    # light_color (0xRRGGBB, ABCD) and label (ASCII, high byte first, NUL-padded), read back;
    # white again for the measurement (the scene's truth is white light's)
    put("ex_light_black", exception_code(c.write_registers(H_LIGHT_COLOR, [0, 0], **ID)))
    ok(c.write_registers(H_LIGHT_COLOR, [0x0000, 0xFF00], **ID), "write light_color green")
    w = ok(c.read_holding_registers(H_LIGHT_COLOR, count=2, **ID), "read light_color").registers
    put("light_color_green", f"0x{w[0] << 16 | w[1]:06X}")
    ok(c.write_registers(H_LIGHT_COLOR, [0x00FF, 0xFFFF], **ID), "write light_color white")
    text = b"pymodbus sample #1".ljust(2 * LABEL_REGS, b"\0")
    ok(c.write_registers(H_LABEL, [text[i] << 8 | text[i + 1] for i in range(0, len(text), 2)],
                         **ID), "write label")
    w = ok(c.read_holding_registers(H_LABEL, count=LABEL_REGS, **ID), "read label").registers
    put("label", b"".join(bytes([v >> 8, v & 0xFF]) for v in w).rstrip(b"\0").decode("ascii"))
    put("ex_label_control", exception_code(c.write_register(H_LABEL, 0x4109, **ID)))

    # measure: command_seq and command in one write, acked at once
    before = read_input(c, RESULT_SEQ, 1)[0]
    ok(c.write_registers(H_COMMAND, [CMD_MEASURE, a.seq], **ID), "measure")
    st = read_input(c, STATUS, 4)
    put("command_ack", st[3])
    put("busy_after_command", 1 if st[0] & ST_BUSY else 0)

    # wait, timing every status read while the measurement runs (a real client's latency)
    lat = []
    # a hang guard only: the test that runs this bounds it by the server's CPU time, and beside
    # other suites the measurement (its worker at nice 10) may take ten times as long as alone
    end = time.monotonic() + 600
    status = st[0]
    while not status & (ST_DONE | ST_FAULT):
        if time.monotonic() > end:
            raise Fail(f"no done or fault bit within 600 s (status 0x{status:04x})")
        t0 = time.perf_counter()
        status = ok(c.read_input_registers(STATUS, count=3, **ID), "status").registers[0]
        if status & ST_BUSY:
            lat.append((time.perf_counter() - t0) * 1000.0)
        time.sleep(0.005)
    put("status", f"0x{status:04x}")
    put("error_code", read_input(c, ERROR_CODE, 1)[0])
    if lat:
        put("busy_reads", len(lat))
        put("busy_latency_median_ms", f"{statistics.median(lat):.3f}")
        put("busy_latency_max_ms", f"{max(lat):.3f}")

    # the whole result, result_seq read before and after (double-buffered: equal means whole)
    for attempt in range(3):
        hdr = read_input(c, RESULT_SEQ, 22)
        seq, bins = hdr[0], hdr[BINS - RESULT_SEQ]
        theta = floats(read_input(c, THETA, 2 * bins))
        p = floats(read_input(c, P, 2 * bins))
        p_err = floats(read_input(c, P_ERR, 2 * bins))
        flags = read_input(c, FLAGS, bins)
        valid = read_bits(c, VALID_BITS, bins)
        if read_input(c, RESULT_SEQ, 1)[0] == seq:
            break
    else:
        raise Fail("result_seq moved during three whole reads")
    put("result_seq_before", before)
    put("result_seq", seq)
    put("bins", bins)
    put("n_valid", hdr[N_VALID - RESULT_SEQ])
    put("result_info", hdr[RESULT_INFO - RESULT_SEQ])
    g, g_err = floats(hdr[HG_G - RESULT_SEQ:HG_G - RESULT_SEQ + 4])
    put("hg_g", f"{g:.6f}")
    put("hg_g_err", f"{g_err:.6f}")
    put("valid_count", sum(1 for v in valid if v))
    c.close()
    with open(a.out, "w") as f:
        for line in kv:
            f.write(line + "\n")
        for i in range(bins):
            f.write(f"bin={i},{theta[i]:.9g},{p[i]:.9g},{p_err[i]:.9g},{int(valid[i])},{flags[i]}\n")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except (Fail, ModbusException) as e:    # 3.8 raises on no answer where 3.0 returned an error
        print(f"pymodbus_client: {e}", file=sys.stderr)
        sys.exit(1)
