#!/usr/bin/env python3
"""cantools side of benches/decode.rs: decode the same candump log with the same DBC files.
Prints JSON {frames, decode_fps, parse_decode_fps, version}. Messages are matched on PGN (as
dogsync does) through a dict prepared once; decode_choices=False (numbers, as dogsync).
Usage: cantools_decode.py LOG DBC... [--max N]"""
import json
import sys
import time

import cantools


def pgn_of(frame_id):
    pf = (frame_id >> 16) & 0xFF
    pgn = (frame_id >> 8) & 0x3FFFF
    return pgn & 0x3FF00 if pf < 240 else pgn


def main():
    log, dbcs = sys.argv[1], sys.argv[2:]
    limit = 100_000
    db = cantools.database.Database()
    for d in dbcs:
        db.add_dbc_file(d)
    by_pgn = {pgn_of(m.frame_id): m for m in db.messages}
    with open(log) as f:
        lines = f.read().splitlines()[:limit]

    def parse(line):
        _, _, frame = line.split()
        i, data = frame.split("#")
        return int(i, 16), bytes.fromhex(data)

    frames = [parse(l) for l in lines]
    # decode only
    t = time.perf_counter()
    for fid, data in frames:
        m = by_pgn.get(pgn_of(fid))
        if m is not None:
            m.decode(data, decode_choices=False)
    dec = time.perf_counter() - t
    # parse + decode
    t = time.perf_counter()
    for line in lines:
        fid, data = parse(line)
        m = by_pgn.get(pgn_of(fid))
        if m is not None:
            m.decode(data, decode_choices=False)
    pdec = time.perf_counter() - t
    print(json.dumps({"frames": len(frames), "decode_fps": len(frames) / dec,
                      "parse_decode_fps": len(frames) / pdec, "version": cantools.__version__}))


if __name__ == "__main__":
    main()
