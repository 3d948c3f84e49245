#!/usr/bin/env python3
"""ASC, BLF and MF4 logs of dogsync against python-can's readers and writers and asammdf, both ways.

For each golden candump log: dogsync converts it to ASC/BLF/MF4 and python-can (and asammdf, for
MF4) reads that back; python-can writes ASC/BLF/MF4 from the golden frames and dogsync converts
those to candump. Every frame must be equal: identifier, flags, data, interface, and time (exactly
to the microsecond where the format keeps the writer's start time, relative to the first frame
where python-can's writer truncates its start time).

usage: log_formats_check.py DOGSYNC GOLDEN.log...
"""
import os
import subprocess
import sys
import tempfile

os.environ["TZ"] = "UTC"
import time

time.tzset()

import can  # noqa: E402
import asammdf  # noqa: E402

DOGSYNC = sys.argv[1]
GOLDEN = sys.argv[2:]


def key(m, chan, ext=""):
    if m.is_error_frame:
        # ASC has no error class or data ("ErrorFrame"); elsewhere the class/identifier and data
        if ext == "asc":
            return ("error", chan)
        return ("error", chan, m.arbitration_id & 0x1FFFFFFF, bytes(m.data))
    return (
        chan,
        m.arbitration_id,
        bool(m.is_extended_id),
        bool(m.is_remote_frame),
        bool(m.is_error_frame),
        bool(m.is_fd),
        bool(m.bitrate_switch) if m.is_fd else False,
        bool(m.error_state_indicator) if m.is_fd else False,
        bytes(m.data),
    )


CAN_ERR_FLAG = 0x20000000


def golden_frames(path):
    """The frames of a candump log. python-can's reader takes an identifier with the error flag
    for an error frame only when it also has the bus-error class bit; here every error-flagged
    identifier is an error frame whose class (identifier) and data are kept, as candump has them."""
    msgs = list(can.CanutilsLogReader(path))
    with open(path) as f:
        lines = [l.split() for l in f if l.strip().startswith("(")]
    if len(lines) != len(msgs):
        raise SystemExit(f"{path}: {len(lines)} frame lines, python-can read {len(msgs)}")
    out = []
    for m, toks in zip(msgs, lines):
        ident, _, data = toks[2].partition("#")
        if len(ident) == 8 and int(ident, 16) & CAN_ERR_FLAG:
            m = can.Message(timestamp=m.timestamp, channel=m.channel, is_error_frame=True,
                            arbitration_id=int(ident, 16) & 0x1FFFFFFF, is_extended_id=False,
                            data=bytes.fromhex(data))
        out.append(m)
    return out


def ifnum(name):
    return int("".join(c for c in str(name) if c.isdigit()) or 0)


def compare(what, want, got, want_chan, got_chan, absolute, ext):
    bad = 0
    if len(want) != len(got):
        print(f"{what}: {len(got)} frames, want {len(want)}")
        return False
    t0w, t0g = want[0].timestamp, got[0].timestamp
    for i, (w, g) in enumerate(zip(want, got)):
        kw, kg = key(w, want_chan(w), ext), key(g, got_chan(g), ext)
        tw = w.timestamp if absolute else w.timestamp - t0w
        tg = g.timestamp if absolute else g.timestamp - t0g
        if kw != kg or abs(tw - tg) > 1.5e-6:
            if bad < 3:
                print(f"{what}: frame {i} differs: want {kw} at {tw:.6f}, got {kg} at {tg:.6f}")
            bad += 1
    if bad:
        print(f"{what}: {bad} of {len(want)} frames differ")
        return False
    return True


def run(*args):
    r = subprocess.run([DOGSYNC, *args], capture_output=True, text=True)
    if r.returncode != 0:
        print(f"dogsync {' '.join(args)} failed: {r.stderr.strip()}")
        return False
    return True


def main():
    ok = True
    total = 0
    with tempfile.TemporaryDirectory() as tmp:
        for gpath in GOLDEN:
            want = golden_frames(gpath)
            name = os.path.basename(gpath)
            # interfaces vcanK are written as channel K+1 (python-can's ASC/BLF channel K; MF4 BusChannel K+1)
            for ext, reader in (("asc", lambda p: can.ASCReader(p, relative_timestamp=False)),
                                ("blf", can.BLFReader), ("mf4", can.MF4Reader)):
                out = os.path.join(tmp, f"{name}.{ext}")
                if not run("convert", gpath, out):
                    ok = False
                    continue
                got = list(reader(out))
                chan = (lambda g: g.channel + 1) if ext != "mf4" else (lambda g: g.channel)
                good = compare(f"{name} -> dogsync {ext} -> python-can", want, got, lambda w: ifnum(w.channel) + 1, chan, True, ext)
                ok &= good
                total += len(got) if good else 0
                if ext == "mf4":
                    mdf = asammdf.MDF(out)
                    ids = mdf.get("CAN_DataFrame.ID").samples
                    ide = mdf.get("CAN_DataFrame.IDE").samples
                    dl = mdf.get("CAN_DataFrame.DataLength").samples
                    db = mdf.get("CAN_DataFrame.DataBytes").samples
                    bus = mdf.get("CAN_DataFrame.BusChannel").samples
                    t = mdf.get("CAN_DataFrame.ID").timestamps
                    start = mdf.header.start_time.timestamp()
                    data_frames = [w for w in want if not w.is_remote_frame and not w.is_error_frame]
                    diffs = 0
                    for i, w in enumerate(data_frames):
                        g = (int(bus[i]), int(ids[i]) & 0x1FFFFFFF, bool(ide[i]), bytes(db[i][: int(dl[i])]))
                        e = (ifnum(w.channel) + 1, w.arbitration_id, w.is_extended_id, bytes(w.data))
                        if g != e or abs(start + float(t[i]) - w.timestamp) > 1.5e-6:
                            diffs += 1
                            if diffs <= 3:
                                print(f"{name} -> dogsync mf4 -> asammdf: frame {i}: want {e}, got {g}")
                    if diffs or len(ids) != len(data_frames):
                        print(f"{name} -> dogsync mf4 -> asammdf: {diffs} differ, {len(ids)} of {len(data_frames)} read")
                        ok = False
                    mdf.close()
            # python-can writes, dogsync reads
            for ext, writer, pcmap in (("asc", can.ASCWriter, "1=vcan0,2=vcan1"), ("blf", can.BLFWriter, "1=vcan0,2=vcan1"),
                                       ("mf4", can.MF4Writer, "0=vcan0,1=vcan1")):
                src = os.path.join(tmp, f"pc-{name}.{ext}")
                w = writer(src)
                for m in want:
                    w.on_message_received(m)
                w.stop()
                back = os.path.join(tmp, f"pc-{name}.{ext}.log")
                args = ["convert", src, back]
                for c in pcmap.split(","):
                    args += ["--channel", c]
                if not run(*args):
                    ok = False
                    continue
                got = golden_frames(back)
                good = compare(f"{name} -> python-can {ext} -> dogsync", want, got, lambda m: str(m.channel), lambda m: str(m.channel), False, ext)
                ok &= good
                total += len(got) if good else 0
    print(f"log formats: {total} frames equal across ASC/BLF/MF4 both ways" if ok else "log formats: FAILED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
