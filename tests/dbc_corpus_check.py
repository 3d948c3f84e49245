#!/usr/bin/env python3
"""Any DBC decodes as cantools decodes it: the DBC files of cantools' own test suite, random classic
frames of every message, decoded by `dogsync decode --json` and by cantools, frame by frame.

Per file: agree (every frame cantools decodes, dogsync decodes to the same message, signal names and
values; "not available" only for an all-ones raw value in a J1939 database), differ, or refused
(dogsync does not load the file). Files cantools does not load, or without classic messages, are not
counted. Prints one line per file that is not "agree" and the figure; exits 1 unless all agree.

usage: dbc_corpus_check.py DOGSYNC DBC_DIR [FRAMES_PER_MESSAGE]
"""
import json
import math
import os
import random
import subprocess
import sys
import tempfile

import cantools

DOGSYNC, DIR = sys.argv[1], sys.argv[2]
PER_MESSAGE = int(sys.argv[3]) if len(sys.argv) > 3 else 24
rng = random.Random(20241216)


def set_raw(data, sig, raw):
    """Write raw (unsigned) into the signal's bits of bytearray data, DBC numbering."""
    raw &= (1 << sig.length) - 1
    if sig.byte_order == "little_endian":
        for k in range(sig.length):
            pos = sig.start + k
            bit = (raw >> k) & 1
            data[pos // 8] = (data[pos // 8] & ~(1 << (pos % 8))) | (bit << (pos % 8))
    else:
        pos = sig.start
        for k in range(sig.length):
            bit = (raw >> (sig.length - 1 - k)) & 1
            data[pos // 8] = (data[pos // 8] & ~(1 << (pos % 8))) | (bit << (pos % 8))
            pos = pos + 15 if pos % 8 == 0 else pos - 1


def get_raw(data, sig):
    v = 0
    if sig.byte_order == "little_endian":
        for k in range(sig.length):
            pos = sig.start + k
            v |= ((data[pos // 8] >> (pos % 8)) & 1) << k
    else:
        pos = sig.start
        for k in range(sig.length):
            v = (v << 1) | ((data[pos // 8] >> (pos % 8)) & 1)
            pos = pos + 15 if pos % 8 == 0 else pos - 1
    return v


def is_j1939(db):
    p = db.dbc.attributes.get("ProtocolType") if db.dbc is not None else None
    return p is not None and str(p.value).strip().upper() == "J1939"


def frames_for(m):
    """Random payloads; for multiplexed messages each multiplexor set to one of its values mostly."""
    muxes = {}
    for s in m.signals:
        if s.multiplexer_ids and s.multiplexer_signal:
            muxes.setdefault(s.multiplexer_signal, set()).update(s.multiplexer_ids)
    out = []
    for i in range(PER_MESSAGE):
        data = bytearray(rng.getrandbits(8) for _ in range(m.length))
        if i % 6 == 1:
            data = bytearray(b"\xff" * m.length)  # all ones: n/a in J1939 databases
        elif i % 6 == 2:
            data = bytearray(m.length)
        for name, ids in muxes.items():
            if rng.random() < 0.85:
                sig = m.get_signal_by_name(name)
                set_raw(data, sig, rng.choice(sorted(ids)))
        out.append(bytes(data))
    return out


def close(a, b):
    if isinstance(a, str) or isinstance(b, str):
        return str(a) == str(b)
    a, b = float(a), float(b)
    if math.isnan(a) and math.isnan(b):
        return True
    return abs(a - b) <= 1e-9 * max(1.0, abs(a), abs(b))


def check_file(path, tmp):
    try:
        db = cantools.database.load_file(path, database_format="dbc")
    except Exception:
        return None, "cantools does not load it"
    classic = [m for m in db.messages if m.length <= 8]
    if not classic:
        return None, "no classic messages"
    j1939 = is_j1939(db)
    log = os.path.join(tmp, "frames.log")
    expect = []
    t = 1_700_000_000.0
    with open(log, "w") as f:
        for m in classic:
            for data in frames_for(m):
                t += 0.001
                try:
                    dec = m.decode(data, decode_choices=False)
                except Exception:
                    dec = None  # cantools refuses the frame (e.g. an unknown multiplexor value)
                idtxt = f"{m.frame_id:08X}" if m.is_extended_frame else f"{m.frame_id:03X}"
                f.write(f"({t:.6f}) can0 {idtxt}#{data.hex().upper()}\n")
                expect.append((f"{t:.6f}", m, data, dec))
    r = subprocess.run([DOGSYNC, "decode", log, "--dbc", path, "--json"], capture_output=True, text=True)
    if r.returncode != 0:
        return "refused", r.stderr.strip().splitlines()[-1] if r.stderr.strip() else f"exit {r.returncode}"
    rows = {}
    for line in r.stdout.splitlines():
        o = json.loads(line)
        rows.setdefault(o["t"] if isinstance(o["t"], str) else f"{o['t']:.6f}", []).append(o)
    for ts, m, data, dec in expect:
        got = rows.get(ts, [])
        if dec is None:
            if got:
                return "differ", f"{m.name} {data.hex()}: cantools refuses the frame, dogsync decodes {len(got)} signals"
            continue
        gotmap = {o["signal"]: o["value"] for o in got}
        names = {o["message"] for o in got}
        if got and names != {m.name}:
            return "differ", f"{m.name} {data.hex()}: dogsync names the message {sorted(names)}"
        if set(gotmap) != set(dec):
            miss = sorted(set(dec) - set(gotmap))[:4]
            extra = sorted(set(gotmap) - set(dec))[:4]
            return "differ", f"{m.name} {data.hex()}: signals missing {miss}, extra {extra}"
        for name, want in dec.items():
            g = gotmap[name]
            if g is None:
                if isinstance(want, float) and not math.isfinite(want):
                    continue  # NaN / infinity: JSON has no such number, dogsync writes null
                sig = m.get_signal_by_name(name)
                if not (j1939 and get_raw(data, sig) == (1 << sig.length) - 1):
                    return "differ", f"{m.name}.{name} {data.hex()}: dogsync n/a, cantools {want}"
                continue
            if not close(g, want):
                return "differ", f"{m.name}.{name} {data.hex()}: dogsync {g}, cantools {want}"
    return "agree", ""


def main():
    counts = {"agree": 0, "differ": 0, "refused": 0}
    skipped = 0
    with tempfile.TemporaryDirectory() as tmp:
        for fn in sorted(os.listdir(DIR)):
            if not fn.endswith(".dbc"):
                continue
            verdict, why = check_file(os.path.join(DIR, fn), tmp)
            if verdict is None:
                skipped += 1
                continue
            counts[verdict] += 1
            if verdict != "agree":
                print(f"{verdict}: {fn}: {why}")
    n = sum(counts.values())
    print(f"dbc corpus: {n} files with classic messages: {counts['agree']} agree, {counts['differ']} differ, "
          f"{counts['refused']} refused ({skipped} files cantools does not load or without classic messages)")
    return 0 if counts["agree"] == n else 1


if __name__ == "__main__":
    sys.exit(main())
