#!/usr/bin/env python3
"""Files written by dogsync's candump writer (examples/write_candump, with size rotation) must load
in python-can's log reader (can.CanutilsLogReader) frame for frame, and every line must follow the
syntax canplayer (can-utils) accepts: `(%llu.%06llu) IFACE FRAME` with FRAME as can-utils'
parse_canframe reads it (3 or 8 hex id digits, '#', hex byte pairs (max 8), 'R' + optional DLC digit,
or '##' + one flags nibble + up to 64 bytes of a CAN FD length). If `canplayer` is installed and a
vcan interface exists, the first file is also played through it.

Usage: candump_compat.py WRITE_CANDUMP_BINARY
"""
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile

import can

FD_LENS = {0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64}
LINE = re.compile(r"^\((\d+)\.(\d{6})\) (\S{1,15}) (\S+)$")


def canplayer_frame_ok(s):
    if "#" not in s:
        return False
    ident, rest = s.split("#", 1)
    if not re.fullmatch(r"[0-9A-Fa-f]{3}|[0-9A-Fa-f]{8}", ident):
        return False
    if len(ident) == 3 and int(ident, 16) > 0x7FF:
        return False
    if rest.startswith("#"):
        body = rest[2:]
        return (len(rest) >= 2 and re.fullmatch(r"[0-9A-Fa-f]", rest[1]) is not None
                and re.fullmatch(r"([0-9A-Fa-f]{2})*", body) is not None and len(body) // 2 in FD_LENS)
    if rest[:1] in ("R", "r"):
        return re.fullmatch(r"[Rr][0-8]?", rest) is not None
    return re.fullmatch(r"([0-9A-Fa-f]{2}){0,8}", rest) is not None


def main():
    writer = sys.argv[1]
    fails = []
    with tempfile.TemporaryDirectory() as d:
        out = subprocess.run([writer, d, "4000"], capture_output=True, text=True, check=True)
        expected = [json.loads(l) for l in out.stdout.splitlines()]
        files = out.stderr.split()
        if len(files) < 3:
            fails.append(f"expected rotation into several files, got {files}")
        got = []
        for path in files:
            if os.path.getsize(path) > 4000:
                fails.append(f"{path} is {os.path.getsize(path)} bytes, over the 4000-byte rotation size")
            with open(path) as f:
                for n, line in enumerate(f, 1):
                    m = LINE.match(line.rstrip("\n"))
                    if not m or not canplayer_frame_ok(m.group(4)):
                        fails.append(f"{path}:{n}: not canplayer syntax: {line!r}")
            got.extend(can.CanutilsLogReader(path))
        if len(got) != len(expected):
            fails.append(f"python-can read {len(got)} messages, {len(expected)} were written")
        for i, (msg, e) in enumerate(zip(got, expected)):
            what = f"frame {i} ({e['kind']})"
            if abs(msg.timestamp - float(e["t"])) > 1e-6:
                fails.append(f"{what}: timestamp {msg.timestamp} != {e['t']}")
            if e["kind"] == "err":
                # python-can keeps only the timestamp of an error frame (no channel, no class).
                if not msg.is_error_frame:
                    fails.append(f"{what}: not read as an error frame")
                continue
            if msg.channel != e["iface"]:
                fails.append(f"{what}: channel {msg.channel} != {e['iface']}")
            if msg.arbitration_id != e["id"] or msg.is_extended_id != e["extended"]:
                fails.append(f"{what}: id {msg.arbitration_id:X}/{msg.is_extended_id} != {e['id']:X}/{e['extended']}")
            if e["kind"] == "rtr":
                if not msg.is_remote_frame or msg.dlc != e["dlc"]:
                    fails.append(f"{what}: remote {msg.is_remote_frame} dlc {msg.dlc} != {e['dlc']}")
                continue
            if bytes(msg.data).hex().upper() != e["data"]:
                fails.append(f"{what}: data {bytes(msg.data).hex()} != {e['data']}")
            if msg.is_fd != (e["kind"] == "fd") or (msg.is_fd and msg.bitrate_switch != e["brs"]):
                fails.append(f"{what}: fd {msg.is_fd} brs {msg.bitrate_switch} != {e['kind']} {e['brs']}")
        player = shutil.which("canplayer")
        if player and os.path.exists("/sys/class/net/vcan0"):
            r = subprocess.run([player, "-I", files[0], "-t", "vcan0=vcan0", "vcan1=vcan0"],
                               capture_output=True, text=True)
            if r.returncode != 0:
                fails.append(f"canplayer failed: {r.stderr}")
            print("candump_compat: canplayer played", files[0])
        else:
            print("candump_compat: canplayer/vcan not available here; checked canplayer's line syntax instead")
    for f in fails[:20]:
        print("FAIL:", f)
    if fails:
        sys.exit(1)
    print(f"candump_compat: {len(expected)} frames in {len(files)} rotated files load in python-can and follow canplayer syntax")


if __name__ == "__main__":
    main()
