#!/usr/bin/env python3
"""Cross-check dogsync's DBC codec against cantools (independent implementation).

1. The DBC files load in cantools and describe the contract ids.
2. A log of random and edge-case payloads for every contract message (random source addresses,
   a random DA for the PDU1 TC1) is decoded by `dogsync decode --csv` and by cantools (matching on
   PGN, as the contract says); every row must agree, "not available" must be empty exactly where
   the raw value is all ones.
3. Frames produced by dogsync's encoder (examples/encode_contract) decode in cantools to the values
   they were encoded from, and their counter/checksum follow the contract formula computed here.

Usage: cantools_check.py DOGSYNC_BINARY ENCODE_CONTRACT_BINARY
"""
import csv
import io
import json
import os
import random
import subprocess
import sys
import tempfile

import cantools

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DBCS = [os.path.join(ROOT, "dbc", f) for f in ("vehicle.dbc", "gearbox.dbc")]

failures = []


def check(cond, what):
    if not cond:
        failures.append(what)
        if len(failures) <= 20:
            print("FAIL:", what)


def pgn_of(frame_id):
    pf = (frame_id >> 16) & 0xFF
    pgn = (frame_id >> 8) & 0x3FFFF
    return pgn & 0x3FF00 if pf < 240 else pgn


def tsc1(frame_id, data, counter):
    s = sum(data[:7]) + counter + sum(frame_id.to_bytes(4, "little"))
    return (((s >> 6) & 3) + (s >> 3) + s) & 7


def na_capable(sig, message):
    """The n/a rule of dogsync, stated independently: unsigned 2/4/8/16/24/32-bit signals other than
    a TSC1 counter/checksum pair, unless the DBC range includes the all-ones value."""
    names = {s.name for s in message.signals}
    tsc1 = {"Counter", "Checksum"} <= names
    if sig.is_signed or sig.is_float or sig.length not in (2, 4, 8, 16, 24, 32):
        return False
    if tsc1 and sig.name in ("Counter", "Checksum"):
        return False
    ones = ((1 << sig.length) - 1) * sig.scale + sig.offset
    if sig.minimum is not None and sig.maximum is not None and sig.minimum < sig.maximum:
        if sig.minimum - abs(sig.scale) / 4 <= ones <= sig.maximum + abs(sig.scale) / 4:
            return False
    return True


def main():
    dogsync, encoder = sys.argv[1], sys.argv[2]
    db = cantools.database.Database()
    for f in DBCS:
        db.add_dbc_file(f)
    by_pgn = {pgn_of(m.frame_id): m for m in db.messages}
    contract_ids = {"EEC1": 0x0CF00400, "CCVS1": 0x18FEF100, "TC1": 0x0C010305, "ETC1": 0x0CF00203,
                    "ETC2": 0x18F00503, "GBX_SENSORS": 0x0CFF1080, "GBX_STATUS": 0x0CFF1180,
                    "GW_CSB_CMD": 0x0CFF2003, "GW_SYNC_STATUS": 0x18FF2103}
    for name, fid in contract_ids.items():
        m = db.get_message_by_name(name)
        check(m.frame_id == fid and m.is_extended_frame and m.length == 8, f"{name} id/length in cantools")

    # --- 2. random payloads decoded by both -----------------------------------------------------
    rng = random.Random(1)
    lines, expect = [], []
    t = 1702468800_000000
    for m in db.messages:
        for k in range(400):
            sa = rng.randrange(256)
            fid = (m.frame_id & ~0xFF) | sa
            if pgn_of(m.frame_id) < 0xF000:  # PDU1: random destination too
                fid = (fid & ~0xFF00) | (rng.randrange(256) << 8)
            if k == 0:
                data = bytes([0xFF] * 8)
            elif k == 1:
                data = bytes(8)
            else:
                data = bytes(rng.randrange(256) for _ in range(8))
            t += 1000
            ts = f"({t // 1000000}.{t % 1000000:06d})"
            lines.append(f"{ts} vcan0 {fid:08X}#{data.hex().upper()}")
            raw = m.decode(data, decode_choices=False, scaling=False)
            phys = m.decode(data, decode_choices=False)
            for sig in m.signals:
                v = None if na_capable(sig, m) and raw[sig.name] == (1 << sig.length) - 1 else phys[sig.name]
                expect.append((ts[1:-1], "vcan0", m.name, sig.name, v))
    lines.append("(1702468900.000000) vcan0 18FECA00#0011223344556677")  # DM1: not in the DBC
    lines.append("this line is malformed")
    with tempfile.TemporaryDirectory() as d:
        log = os.path.join(d, "random.log")
        with open(log, "w") as f:
            f.write("\n".join(lines) + "\n")
        out = subprocess.run([dogsync, "decode", log, "--csv"], capture_output=True, text=True)
        check(out.returncode == 0, f"dogsync decode exit {out.returncode}: {out.stderr[-500:]}")
        rows = list(csv.reader(io.StringIO(out.stdout)))
        check(rows[0] == ["t", "interface", "message", "signal", "value"], f"CSV header {rows[0]}")
        rows = rows[1:]
        check(len(rows) == len(expect), f"{len(rows)} rows from dogsync, {len(expect)} from cantools")
        na_rows = 0
        for got, want in zip(rows, expect):
            key = tuple(got[:4])
            check(key == tuple(want[:4]), f"row key {key} != {want[:4]}")
            if want[4] is None:
                na_rows += 1
                check(got[4] == "", f"{key}: n/a expected, dogsync wrote {got[4]!r}")
            else:
                ok = got[4] != "" and abs(float(got[4]) - want[4]) <= 1e-9 * max(1.0, abs(want[4]))
                check(ok, f"{key}: dogsync {got[4]!r}, cantools {want[4]!r}")
        check(na_rows > 0, "some n/a values were exercised")
        check("malformed_lines=1" in out.stderr.replace("\x1b[0m", "").replace("\x1b[2m", "").replace("\x1b[3m", ""),
              "the malformed line was counted")
        print(f"cantools_check: {len(rows)} decoded rows agree with cantools ({na_rows} n/a)")

    # --- 3. our encoder, decoded by cantools ------------------------------------------------------
    enc = subprocess.run([encoder], capture_output=True, text=True, check=True).stdout.splitlines()
    n_enc = 0
    counters = {}
    for ln in enc:
        obj = json.loads(ln)
        _, _, frame = obj["line"].split()
        fid_s, data_s = frame.split("#")
        fid, data = int(fid_s, 16), bytes.fromhex(data_s)
        m = by_pgn[pgn_of(fid)]
        check(m.name == obj["message"], f"encoded {obj['message']} matched {m.name}")
        phys = m.decode(data, decode_choices=False)
        for sig, v in obj["values"].items():
            check(abs(phys[sig] - v) <= 1e-9 * max(1.0, abs(v)), f"{m.name}.{sig}: encoded {v}, cantools {phys[sig]}")
        names = [s.name for s in m.signals]
        if "Checksum" in names:
            c = phys["Counter"]
            check(phys["Checksum"] == tsc1(fid, data, int(c)), f"{m.name}: checksum {phys['Checksum']} != contract formula")
            prev = counters.get(m.name)
            check(prev is None or c == (prev + 1) % 16, f"{m.name}: counter {prev} -> {c}")
            counters[m.name] = c
        n_enc += 1
    check(len(counters) == 3, f"counter/checksum messages seen: {sorted(counters)}")
    print(f"cantools_check: {n_enc} frames from dogsync's encoder decode in cantools to their values")

    # --- 4. generic DBC features: Motorola, signed, float, multiplexing, 11-bit ids ------------------
    generic = '''VERSION ""

BS_:

BU_: A

BO_ 291 MOTO: 8 A
 SG_ BeU16 : 7|16@0+ (0.1,-20) [0|0] "" A
 SG_ BeS12 : 19|12@0- (1,0) [0|0] "" A
 SG_ BeOdd : 38|7@0+ (2,1) [0|0] "" A
 SG_ LeS8 : 40|8@1- (0.5,0) [0|0] "" A
 SG_ LeBit : 56|1@1+ (1,0) [0|0] "" A
 SG_ Be9 : 55|9@0+ (1,0) [0|0] "" A

BO_ 2147484160 FLT: 8 A
 SG_ F32 : 0|32@1- (1,0) [0|0] "" A
 SG_ U32 : 32|32@1+ (1,0) [0|0] "" A

BO_ 1280 MUX: 8 A
 SG_ Sel M : 0|8@1+ (1,0) [0|0] "" A
 SG_ A0 m0 : 8|16@1+ (1,0) [0|0] "" A
 SG_ A1 m1 : 8|16@1- (0.01,0) [0|0] "" A
 SG_ Common : 56|8@1+ (1,0) [0|0] "" A

SIG_VALTYPE_ 2147484160 F32 : 1;
'''
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "generic.dbc")
        with open(path, "w") as f:
            f.write(generic)
        gdb = cantools.database.load_file(path, strict=False)
        lines, expect, refused = [], [], []
        t = 1702468800_000000
        for k in range(3000):
            m = gdb.messages[k % 3]
            data = bytearray(rng.randrange(256) for _ in range(8))
            if m.name == "MUX":
                data[0] = rng.choice([0, 1, 0, 1, 7])
            if m.name == "FLT" and k % 2:
                import struct
                data[0:4] = struct.pack("<f", rng.uniform(-1e6, 1e6))
            data = bytes(data)
            t += 1000
            ts = f"{t // 1000000}.{t % 1000000:06d}"
            ident = f"{m.frame_id:08X}" if m.is_extended_frame else f"{m.frame_id:03X}"
            lines.append(f"({ts}) can0 {ident}#{data.hex().upper()}")
            try:
                phys = m.decode(data, decode_choices=False)
            except Exception:
                # cantools refuses a multiplexor value that selects no signal; so does dogsync
                refused.append((ts, m.name))
                continue
            # not a J1939 database: all-ones raw values are numbers, as in cantools
            for sig in m.signals:
                if sig.name not in phys:
                    continue
                expect.append((ts, "can0", m.name, sig.name, phys[sig.name]))
        log = os.path.join(d, "generic.log")
        with open(log, "w") as f:
            f.write("\n".join(lines) + "\n")
        out = subprocess.run([dogsync, "decode", log, "--dbc", path, "--csv"], capture_output=True, text=True)
        check(out.returncode == 0, f"generic decode exit {out.returncode}: {out.stderr[-300:]}")
        rows = [r for r in csv.reader(io.StringIO(out.stdout))][1:]
        got = {tuple(r[:4]): r[4] for r in rows}
        for ts, iface, mname, sname, v in expect:
            key = (ts, iface, mname, sname)
            g = got.get(key)
            if v is None:
                check(g == "", f"generic {key}: n/a expected, got {g!r}")
            elif isinstance(v, float) and (v != v):
                check(g in ("NaN", ""), f"generic {key}: NaN expected, got {g!r}")
            else:
                ok = g not in (None, "") and abs(float(g) - v) <= 1e-6 * max(1.0, abs(v))
                check(ok, f"generic {key}: dogsync {g!r}, cantools {v!r}")
        for name in ("MOTO", "FLT", "MUX"):
            n = sum(1 for e in expect if e[2] == name)
            check(n >= 900, f"generic: only {n} cantools rows for {name}")
        check(len(refused) >= 50, f"generic: only {len(refused)} frames with an unknown multiplexor value")
        for ts, mname in refused:
            check(not any(k[0] == ts and k[2] == mname for k in got), f"generic {ts} {mname}: decoded, cantools refuses it")
        print(f"cantools_check: {len(expect)} rows of a Motorola/signed/float/multiplexed DBC agree with cantools")

    if failures:
        print(f"cantools_check: {len(failures)} failures")
        sys.exit(1)
    print("cantools_check: passed")


if __name__ == "__main__":
    main()
