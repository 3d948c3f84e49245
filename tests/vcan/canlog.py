#!/usr/bin/env python3
"""Independent checker for candump captures of the dogsync buses (stdlib only).

Written from ../shared/spec/can-interface.md, not from the Rust codec, so that the closed-loop
tests over vcan judge the gateway and plant by what actually went over the bus.

  canlog.py check CAPTURE [--allow-pgn N ...]    every frame known, DLC, counter, checksum, ranges
  canlog.py shifts CAPTURE [--strict-after T]    per synchronization: load pulses, dog enables, result
                                                 (with --strict-after, synchronizations starting before
                                                 the epoch time T, e.g. interrupted by a fault, need only
                                                 end engaged in their gear; with --safe-entries LOG, a
                                                 stale-input safe entry the gateway logged inside a
                                                 synchronization allows it one more load phase: the
                                                 emulated CPU delays GBX_SENSORS past 30 ms now and then)
  canlog.py unsafe CAPTURE [--stale-ms S]        every actuating GW_CSB_CMD (duty > 0 or dog enable on)
                                                 follows a valid GBX_SENSORS (checksum, new counter,
                                                 speeds present) by at most S ms; enable only in phase 4
  canlog.py safe CAPTURE --after T               time from the last GBX_SENSORS before a silence
                                                 starting after T to the gateway's first safe frame
  canlog.py compare CAPTURE CSV                  `dogsync decode --csv` of CAPTURE agrees with this decoder
  canlog.py latency CAPTURE --in IF:ID --out IF:ID   frame-in -> frame-out latency (k-th out answers k-th in)
  canlog.py period CAPTURE --id IF:ID --period-ms P --max-gap-ms G [--from S --to S]
                                                 inter-arrival times of one periodic message: quantiles,
                                                 gaps longer than G, counter steps other than +1 (if it
                                                 has a counter), frames per expected cycle

CAPTURE is `candump -l`/`-L` form: `(secs.usecs) iface ID#DATA`. Prints JSON; exit 1 on a violation.
"""
import argparse
import json
import math
import sys

# PGN -> (name, dlc, has counter/checksum)
PGNS = {
    61444: ("EEC1", 8, False),
    65265: ("CCVS1", 8, False),
    256: ("TC1", 8, False),
    61442: ("ETC1", 8, False),
    61445: ("ETC2", 8, False),
    0xFF10: ("GBX_SENSORS", 8, True),
    0xFF11: ("GBX_STATUS", 8, True),
    0xFF20: ("GW_CSB_CMD", 8, True),
    0xFF21: ("GW_SYNC_STATUS", 8, False),
    60928: ("ADDRESS_CLAIMED", 8, False),
    59904: ("REQUEST", 3, False),
}
# which bus each message may appear on (vehicle = vcan0, gearbox = vcan1 in the tests)
BUS = {
    "EEC1": {"vehicle"}, "CCVS1": {"vehicle"}, "ETC1": {"vehicle"}, "ETC2": {"vehicle"},
    "TC1": {"vehicle", "gearbox"},  # the gateway forwards TC1 to the gearbox bus
    "GBX_SENSORS": {"gearbox"}, "GBX_STATUS": {"gearbox"},
    "GW_CSB_CMD": {"gearbox"}, "GW_SYNC_STATUS": {"gearbox"},
    "ADDRESS_CLAIMED": {"vehicle", "gearbox"}, "REQUEST": {"vehicle", "gearbox"},
}


class Frame:
    __slots__ = ("t", "iface", "id", "data", "line")

    def __init__(self, t, iface, can_id, data, line):
        self.t, self.iface, self.id, self.data, self.line = t, iface, can_id, data, line


def parse(path):
    frames, errors = [], []
    with open(path) as f:
        for n, line in enumerate(f, 1):
            line = line.strip()
            if not line:
                continue
            try:
                ts, iface, body = line.split()
                if not (ts.startswith("(") and ts.endswith(")")):
                    raise ValueError("timestamp not in parentheses")
                ident, data = body.split("#", 1)
                if len(ident) != 8:
                    raise ValueError("not a 29-bit (8 hex digit) identifier")
                if len(data) % 2:
                    raise ValueError("odd number of data hex digits")
                frames.append(Frame(float(ts[1:-1]), iface, int(ident, 16), bytes.fromhex(data), n))
            except ValueError as e:
                errors.append(f"{path}:{n}: malformed candump line ({e}): {line!r}")
    return frames, errors


def pgn_of(can_id):
    pf = (can_id >> 16) & 0xFF
    dp = (can_id >> 24) & 3
    if pf < 240:
        return (dp << 16) | (pf << 8)
    return (dp << 16) | (pf << 8) | ((can_id >> 8) & 0xFF)


def checksum(can_id, data):
    counter = data[7] & 0x0F
    s = sum(data[0:7]) + counter + sum((can_id >> (8 * i)) & 0xFF for i in range(4))
    return (((s >> 6) & 3) + (s >> 3) + s) & 7


def u16(d, byte):
    return d[byte] | (d[byte + 1] << 8)


def decode(name, d):
    """Physical values per the contract; None for 'not available'."""
    na16 = lambda v, f, o=0.0: None if v == 0xFFFF else v * f + o
    na8 = lambda v, f, o=0.0: None if v == 0xFF else v * f + o
    na2 = lambda v: None if v == 3 else v  # contract: "n/a values: 0xFF (8 bit), 0xFFFF (16 bit), 3 (2 bit)"
    if name == "EEC1":
        return {"EngSpeed": na16(u16(d, 3), 0.125)}
    if name == "CCVS1":
        return {"WheelBasedVehicleSpeed": na16(u16(d, 1), 1 / 256)}
    if name == "TC1":
        return {"TransRqedGear": na8(d[2], 1, -125)}
    if name == "ETC1":
        return {"TransShiftInProcess": na2((d[0] >> 4) & 3), "TransOutputShaftSpeed": na16(u16(d, 1), 0.125),
                "TransInputShaftSpeed": na16(u16(d, 5), 0.125)}
    if name == "ETC2":
        return {"TransSelectedGear": na8(d[0], 1, -125), "TransActualGearRatio": na16(u16(d, 1), 0.001),
                "TransCurrentGear": na8(d[3], 1, -125)}
    if name == "GBX_SENSORS":
        return {"InputShaftSpeed": na16(u16(d, 0), 0.125), "OutputShaftSpeed": na16(u16(d, 2), 0.125),
                "CsbChamberPressure": na16(u16(d, 4), 0.05), "ClutchPosition": na8(d[6], 0.4)}
    if name == "GBX_STATUS":
        return {"RequestedGear": na8(d[0], 1, -125), "CurrentGear": na8(d[1], 1, -125),
                "ShiftPhase": None if d[2] & 0x0F == 15 else d[2] & 0x0F, "SplitShifting": na2((d[2] >> 4) & 3), "RangeShifting": na2((d[2] >> 6) & 3),
                "MainShiftPosition": na8(d[3], 0.01, -1.25), "SplitPosition": na8(d[4], 0.01, -1.25),
                "RangePosition": na8(d[5], 0.01, -1.25)}
    if name == "GW_CSB_CMD":
        return {"CsbSolenoidDuty": na8(d[0], 0.4), "DogEnable": na2(d[1] & 3), "SyncMode": na2((d[1] >> 2) & 3),
                "SyncPhase": (d[1] >> 4) & 0x0F}
    if name == "GW_SYNC_STATUS":
        return {"EstChamberPressure": na16(u16(d, 0), 0.05), "MismatchSpeed": na16(u16(d, 2), 1 / 128, -256),
                "SyncTimeCurve": na16(u16(d, 4), 1.0)}
    return {}


RANGES = {  # enumerations and physical ranges a valid frame stays within
    "ShiftPhase": set(range(9)) | {15}, "SyncPhase": set(range(7)), "DogEnable": {0, 1, 2, 3},
    "SyncMode": {0, 1, 2, 3}, "TransShiftInProcess": {0, 1, 2, 3},
    "CsbSolenoidDuty": (0.0, 100.0), "ClutchPosition": (0.0, 100.0),
    "RequestedGear": (-5, 12), "CurrentGear": (-5, 12), "TransRqedGear": (-5, 12),
    "TransSelectedGear": (-5, 12), "TransCurrentGear": (-5, 12),
}


def bus_of(iface, vehicle, gearbox):
    return "vehicle" if iface == vehicle else "gearbox" if iface == gearbox else None


def cmd_check(a):
    frames, errors = parse(a.capture)
    allow = set(a.allow_pgn or [])
    counts, last_counter = {}, {}
    for fr in frames:
        where = f"{a.capture}:{fr.line}"
        pgn = pgn_of(fr.id)
        if pgn in allow:
            counts["allowed-extra"] = counts.get("allowed-extra", 0) + 1
            continue
        if pgn not in PGNS:
            errors.append(f"{where}: unknown PGN {pgn:#x} (id {fr.id:08X}) on {fr.iface}")
            continue
        name, dlc, cc = PGNS[pgn]
        bus = bus_of(fr.iface, a.vehicle, a.gearbox)
        if bus not in BUS[name]:
            errors.append(f"{where}: {name} on {fr.iface}, which is not its bus")
        if len(fr.data) != dlc:
            errors.append(f"{where}: {name} with DLC {len(fr.data)}, expected {dlc}")
            continue
        counts[name] = counts.get(name, 0) + 1
        if cc:
            c = fr.data[7] & 0x0F
            if (fr.data[7] >> 4) != checksum(fr.id, fr.data):
                errors.append(f"{where}: {name} checksum {fr.data[7] >> 4}, expected {checksum(fr.id, fr.data)}")
            key = (fr.iface, fr.id)
            if key in last_counter and c != (last_counter[key] + 1) % 16:
                errors.append(f"{where}: {name} counter {c} after {last_counter[key]} (expected +1 mod 16)")
            last_counter[key] = c
        for sig, v in decode(name, fr.data).items():
            r = RANGES.get(sig)
            if r is None or v is None:
                continue
            ok = v in r if isinstance(r, set) else r[0] - 1e-9 <= v <= r[1] + 1e-9
            if not ok:
                errors.append(f"{where}: {name}.{sig} = {v} outside its range")
    out = {"frames": len(frames), "per_message": counts, "errors": len(errors)}
    return out, errors


def messages(frames, name):
    pgn = next(p for p, v in PGNS.items() if v[0] == name)
    return [(f.t, decode(name, f.data)) for f in frames if pgn_of(f.id) == pgn and len(f.data) == 8]


def cmd_shifts(a):
    frames, errors = parse(a.capture)
    status = messages(frames, "GBX_STATUS")
    cmd = messages(frames, "GW_CSB_CMD")
    if not status:
        return {"syncs": []}, errors + ["no GBX_STATUS in the capture"]
    # a synchronization window starts when the sequencer's requested gear changes to a gear and
    # ends at its next change (to another gear, or to neutral: not a synchronization)
    starts, changes = [], []
    prev = status[0][1]["RequestedGear"]
    if prev not in (None, 0) and status[0][1]["CurrentGear"] != prev:
        starts.append((status[0][0], prev))
    for t, s in status[1:]:
        if s["RequestedGear"] != prev:
            changes.append(t)
            if s["RequestedGear"] not in (None, 0):
                starts.append((t, s["RequestedGear"]))
        prev = s["RequestedGear"]
    ends = [next((c for c in changes if c > t0), float("inf")) for t0, _ in starts]
    syncs = []
    for (t0, gear), t1 in zip(starts, ends):
        st = [s for t, s in status if t0 <= t < t1]
        cm = [c for t, c in cmd if t0 <= t < t1]
        phases = [s["ShiftPhase"] for s in st]
        load = sum(1 for i, c in enumerate(cm)
                   if (c["CsbSolenoidDuty"] or 0) > 0 and (i == 0 or (cm[i - 1]["CsbSolenoidDuty"] or 0) == 0))
        enables = sum(1 for i, c in enumerate(cm) if c["DogEnable"] == 1 and (i == 0 or cm[i - 1]["DogEnable"] != 1))
        engaged_at = next((t for t, s in status if t0 <= t < t1 and s["ShiftPhase"] == 6), None)
        syncs.append({
            "t0": round(t0 - frames[0].t, 3), "gear": gear,
            "engaged": engaged_at is not None,
            "engage_time_s": None if engaged_at is None else round(engaged_at - t0, 3),
            "tooth_on_tooth": 7 in phases,
            "load_pulses": load, "dog_enables": enables,
            "final_gear": st[-1]["CurrentGear"] if st else None,
        })
    stale = stale_entries(a.safe_entries) if getattr(a, "safe_entries", None) else []
    for (t0, _), t1, s in zip(starts, ends, syncs):
        s["stale_safe_entries"] = sum(1 for t in stale if t0 <= t < t1)
    for (t0, _), s in zip(starts, syncs):
        bad = []
        if not s["engaged"]:
            bad.append("never engaged")
        if a.strict_after is not None and t0 < a.strict_after:
            s["strict"] = False
            if s["final_gear"] != s["gear"]:
                bad.append(f"ended in gear {s['final_gear']}")
            if bad:
                errors.append(f"synchronization into gear {s['gear']} at {s['t0']} s (before the strict window): " + ", ".join(bad))
            continue
        if s["tooth_on_tooth"]:
            bad.append("tooth-on-tooth")
        if not 1 <= s["load_pulses"] <= 1 + s["stale_safe_entries"]:
            bad.append(f"{s['load_pulses']} load phases (expected exactly 1, or one more per stale-input safe entry: "
                       f"{s['stale_safe_entries']})")
        if s["dog_enables"] != 1:
            bad.append(f"{s['dog_enables']} dog enables (expected exactly 1)")
        if s["final_gear"] != s["gear"]:
            bad.append(f"ended in gear {s['final_gear']}")
        if bad:
            errors.append(f"synchronization into gear {s['gear']} at {s['t0']} s: " + ", ".join(bad))
    if a.expect is not None and [s["gear"] for s in syncs] != a.expect:
        errors.append(f"gears shifted {[s['gear'] for s in syncs]}, expected {a.expect}")
    return {"syncs": syncs}, errors


def stale_entries(path):
    """Epoch times of the gateway's stale-input safe entries in its log (ISO 8601 UTC time stamps)."""
    import datetime
    import re
    out = []
    for line in open(path, errors="replace"):
        line = re.sub(r"\x1b\[[0-9;]*m", "", line)
        if "Entered the safe state" in line and "inputs are stale" in line:
            stamp = line.split()[0].replace("Z", "+00:00")
            out.append(datetime.datetime.fromisoformat(stamp).timestamp())
    return out


def cmd_unsafe(a):
    """No actuation from stale or invalid inputs, judged as a receiver would (contract rules)."""
    frames, errors = parse(a.capture)
    last_valid, last_counter = None, None
    actuating, worst, enable_wrong_phase = 0, 0.0, 0
    invalid = {"bad_checksum": 0, "repeated_counter": 0, "wrong_length": 0, "speed_na": 0}
    for fr in frames:
        pgn = pgn_of(fr.id)
        if pgn == 0xFF10 and fr.iface == a.gearbox:
            if len(fr.data) != 8:
                invalid["wrong_length"] += 1
                continue
            if (fr.data[7] >> 4) != checksum(fr.id, fr.data):
                invalid["bad_checksum"] += 1
                continue
            c = fr.data[7] & 15
            if c == last_counter:
                invalid["repeated_counter"] += 1
                continue
            last_counter = c
            v = decode("GBX_SENSORS", fr.data)
            if v["InputShaftSpeed"] is None or v["OutputShaftSpeed"] is None:
                invalid["speed_na"] += 1
                continue
            last_valid = fr.t
        elif pgn == 0xFF20 and fr.iface == a.gearbox and len(fr.data) == 8:
            c = decode("GW_CSB_CMD", fr.data)
            if (c["CsbSolenoidDuty"] or 0) > 0 or c["DogEnable"] == 1:
                actuating += 1
                age = None if last_valid is None else (fr.t - last_valid) * 1e3
                if age is None or age > a.stale_ms:
                    errors.append(f"{a.capture}:{fr.line}: actuating GW_CSB_CMD (duty {c['CsbSolenoidDuty']} %, enable "
                                  f"{c['DogEnable']}) " + ("before any valid GBX_SENSORS" if age is None else
                                                           f"{age:.1f} ms after the last valid GBX_SENSORS (limit {a.stale_ms} ms)"))
                else:
                    worst = max(worst, age)
                if c["DogEnable"] == 1 and c["SyncPhase"] != 4:
                    enable_wrong_phase += 1
                    errors.append(f"{a.capture}:{fr.line}: dog enable on in SyncPhase {c['SyncPhase']} (expected 4, dog enabled)")
    out = {"actuating_cmds": actuating, "max_input_age_ms": round(worst, 3), "limit_ms": a.stale_ms,
           "invalid_sensors": invalid, "enable_outside_phase_4": enable_wrong_phase}
    return out, errors


def cmd_safe(a):
    frames, errors = parse(a.capture)
    t_start = frames[0].t if frames else 0.0
    sens = [f.t for f in frames if pgn_of(f.id) == 0xFF10]
    cmd = [(f.t, decode("GW_CSB_CMD", f.data)) for f in frames if pgn_of(f.id) == 0xFF20 and len(f.data) == 8]
    # the first gap in GBX_SENSORS longer than --gap after --after seconds into the capture
    gap = None
    for t_prev, t_next in zip(sens, sens[1:]):
        if t_prev - t_start >= a.after and t_next - t_prev > a.gap:
            gap = (t_prev, t_next)
            break
    if gap is None:
        return {}, errors + [f"no GBX_SENSORS silence longer than {a.gap} s after {a.after} s"]
    last, back = gap
    during = [(t, c) for t, c in cmd if last < t < back]
    first_safe = next((t for t, c in during if (c["CsbSolenoidDuty"] or 0) == 0 and c["DogEnable"] == 0), None)
    before = [(t, c) for t, c in cmd if t <= last][-1:]
    out = {"silence_s": round(back - last, 4),
           "cmd_before": before[0][1] if before else None,
           "safe_after_ms": None if first_safe is None else round((first_safe - last) * 1000, 2),
           "frames_during": len(during)}
    if first_safe is None:
        errors.append("no GW_CSB_CMD with exhaust and dog enable off during the silence")
    else:
        if (first_safe - last) * 1000 > a.limit_ms:
            errors.append(f"safe frame {out['safe_after_ms']} ms after the last GBX_SENSORS (limit {a.limit_ms} ms)")
        unsafe_later = [t for t, c in during if t > first_safe and ((c["CsbSolenoidDuty"] or 0) > 0 or c["DogEnable"] == 1)]
        if unsafe_later:
            errors.append(f"{len(unsafe_later)} unsafe GW_CSB_CMD after the safe one while inputs were still stale")
    if not during:
        errors.append("the gateway sent no GW_CSB_CMD at all while its input was silent")
    return out, errors


def spec(s):
    iface, ident = s.split(":")
    return iface, int(ident, 16)


def cmd_latency(a):
    frames, errors = parse(a.capture)
    (ii, iid), (oi, oid) = spec(a.inp), spec(a.out)
    ins = [f.t for f in frames if f.iface == ii and f.id == iid]
    outs = [f.t for f in frames if f.iface == oi and f.id == oid]
    # the forwarders keep order and the frames are identical: the k-th output answers the k-th input
    lat = [(o - i) * 1e6 for i, o in zip(ins, outs)]
    if len(outs) != len(ins):
        errors.append(f"{len(ins)} input frames but {len(outs)} output frames")
    if any(x < 0 for x in lat):
        errors.append("an output frame precedes its input: the forwarder lost or reordered frames")
    lat.sort()
    if not lat:
        return {"pairs": 0}, errors + ["no frame-in/frame-out pairs"]
    q = lambda p: round(lat[min(len(lat) - 1, int(p * len(lat)))], 1)
    out = {"pairs": len(lat), "inputs": len(ins), "p50_us": q(0.5), "p90_us": q(0.9), "p99_us": q(0.99),
           "max_us": round(lat[-1], 1)}
    if len(lat) < a.min_pairs:
        errors.append(f"only {len(lat)} pairs, expected {a.min_pairs}")
    return out, errors


def cmd_period(a):
    """Inter-arrival times of one periodic message (e.g. the gateway's GW_CSB_CMD every 10 ms)."""
    frames, errors = parse(a.capture)
    iface, ident = spec(a.id)
    sel = [f for f in frames if f.iface == iface and f.id == ident]
    if sel and (a.start is not None or a.end is not None):
        t_first = frames[0].t
        sel = [f for f in sel if (a.start is None or f.t - t_first >= a.start) and (a.end is None or f.t - t_first < a.end)]
    if len(sel) < 2:
        return {"frames": len(sel)}, errors + [f"fewer than 2 frames {ident:08X} on {iface}"]
    gaps = sorted((b.t - p.t) * 1e3 for p, b in zip(sel, sel[1:]))
    stats = gap_stats([f.t for f in sel], a.period_ms)
    span = sel[-1].t - sel[0].t
    pgn = pgn_of(ident)
    counter_steps = None
    if pgn in PGNS and PGNS[pgn][2]:
        counter_steps = sum(1 for p, b in zip(sel, sel[1:])
                            if len(p.data) == 8 and len(b.data) == 8 and (b.data[7] & 15) != ((p.data[7] & 15) + 1) % 16)
    over = [g for g in gaps if g > a.max_gap_ms]
    out = {"frames": len(sel), "span_s": round(span, 3),
           "frames_per_cycle": round((len(sel) - 1) / (span * 1e3 / a.period_ms), 5) if span > 0 else None,
           **{k: stats[k] for k in ("p50_ms", "p99_ms", "p999_ms", "max_ms", "missed_cycles")},
           "min_ms": round(gaps[0], 3), "gaps_over_limit": len(over), "limit_ms": a.max_gap_ms,
           "counter_breaks": counter_steps}
    if over:
        errors.append(f"{len(over)} gaps longer than {a.max_gap_ms} ms (longest {gaps[-1]:.3f} ms)")
    if counter_steps:
        errors.append(f"{counter_steps} counter steps other than +1: frames of this message were lost or repeated")
    return out, errors


def gap_stats(ts, period_ms):
    """Inter-arrival quantiles (ms) and missed cycles (a gap of k periods, to the nearest, misses k - 1)."""
    gaps = sorted((b - a) * 1e3 for a, b in zip(ts, ts[1:]))
    q = lambda x: round(gaps[min(len(gaps) - 1, int(x * len(gaps)))], 3)
    return {"frames": len(ts), "p50_ms": q(0.5), "p99_ms": q(0.99), "p999_ms": q(0.999), "max_ms": round(gaps[-1], 3),
            "missed_cycles": sum(max(0, math.floor(g / period_ms + 0.5) - 1) for g in gaps)}


def judge_jitter(gw, ref, period_ms=10.0, max_gap_ms=50.0, ratio=1.5, slack_ms=10.0, excess_ms=50.0):
    """The gateway's period (frame times `gw`, s) judged against a reference task's (`ref`) in the same run.

    p99 <= ref p99 + 5 ms; p99.9 <= ref p99.9 + 10 ms; missed cycles <= 2 x ref's + 0.2 % of the frames;
    every gap longer than max(max_gap_ms, ratio x ref's longest) must fall in a platform disturbance —
    reference gaps > 1.5 periods overlapping it (within slack_ms) — and exceed that disturbance's span by
    at most excess_ms. A long gateway gap while the reference kept its period is the gateway's own stall.
    Returns (report, errors)."""
    g, r = gap_stats(gw, period_ms), gap_stats(ref, period_ms)
    allowed = {"p99_ms": r["p99_ms"] + 5.0, "p999_ms": r["p999_ms"] + 10.0,
               "missed_cycles": 2 * r["missed_cycles"] + 0.002 * g["frames"]}
    errs = [f"GW_CSB_CMD {k} {g[k]} > allowed {allowed[k]:.3f} (reference {r[k]})" for k in allowed if g[k] > allowed[k]]
    limit = max(max_gap_ms, ratio * r["max_ms"])
    ref_gaps = [(a, b) for a, b in zip(ref, ref[1:]) if (b - a) * 1e3 > 1.5 * period_ms]
    long_gaps = []
    for a, b in zip(gw, gw[1:]):
        ms = (b - a) * 1e3
        if ms <= limit:
            continue
        lo, hi = a - slack_ms / 1e3, b + slack_ms / 1e3
        hit = [(ra, rb) for ra, rb in ref_gaps if ra < hi and rb > lo]
        span = (max(rb for _, rb in hit) - min(ra for ra, _ in hit)) * 1e3 if hit else 0.0
        ok = bool(hit) and ms <= span + excess_ms
        long_gaps.append({"t": round(a - gw[0], 3), "gap_ms": round(ms, 3), "reference_disturbance_ms": round(span, 3),
                          "reference_gaps": len(hit), "explained": ok})
        if not ok:
            why = (f"the reference kept its period meanwhile" if not hit
                   else f"more than {excess_ms} ms beyond the reference's disturbance of {span:.1f} ms")
            errs.append(f"GW_CSB_CMD gap {ms:.1f} ms at {a - gw[0]:.3f} s > {limit:.1f} ms: {why}")
    allowed["max_ms_without_platform_disturbance"] = limit
    return {"gateway": g, "reference": r, "allowed": {k: round(v, 3) for k, v in allowed.items()},
            "long_gaps": long_gaps}, errs


def cmd_compare(a):
    """Compare `dogsync decode --csv` output with this decoder, frame by frame, signal by signal."""
    import csv
    frames, errors = parse(a.capture)
    want = {}
    for fr in frames:
        pgn = pgn_of(fr.id)
        if pgn not in PGNS or len(fr.data) != PGNS[pgn][1]:
            continue
        name = PGNS[pgn][0]
        for sig, v in decode(name, fr.data).items():
            want.setdefault((f"{fr.t:.6f}", fr.iface, name, sig), []).append(v)
    got = {}
    with open(a.csv) as f:
        for row in csv.DictReader(f):
            v = None if row["value"] == "" else float(row["value"])
            got.setdefault((f"{float(row['t']):.6f}", row["interface"], row["message"], row["signal"]), []).append(v)
    same = 0
    for k, vs in want.items():
        gs = got.get(k)
        if gs is None:
            errors.append(f"dogsync decode has no {k[2]}.{k[3]} for the frame at {k[0]} on {k[1]}")
            continue
        for v, g in zip(vs, gs):
            if (v is None) != (g is None) or (v is not None and abs(v - g) > 1e-6 * max(1.0, abs(v))):
                errors.append(f"{k[2]}.{k[3]} at {k[0]} on {k[1]}: dogsync decode {g}, contract {v}")
            else:
                same += 1
    return {"values_compared": len(want), "values_equal": same}, errors


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("check")
    c.add_argument("capture")
    c.add_argument("--vehicle", default="vcan0")
    c.add_argument("--gearbox", default="vcan1")
    c.add_argument("--allow-pgn", type=lambda s: int(s, 0), action="append")
    s = sub.add_parser("shifts")
    s.add_argument("capture")
    s.add_argument("--expect", type=lambda v: [int(x) for x in v.split(",")])
    s.add_argument("--strict-after", type=float)
    s.add_argument("--safe-entries")
    u = sub.add_parser("unsafe")
    u.add_argument("capture")
    u.add_argument("--gearbox", default="vcan1")
    u.add_argument("--stale-ms", type=float, default=40.0)
    f = sub.add_parser("safe")
    f.add_argument("capture")
    f.add_argument("--after", type=float, default=0.0)
    f.add_argument("--gap", type=float, default=0.1)
    f.add_argument("--limit-ms", type=float, default=40.0)
    l = sub.add_parser("latency")
    l.add_argument("capture")
    l.add_argument("--in", dest="inp", required=True)
    l.add_argument("--out", required=True)
    l.add_argument("--min-pairs", type=int, default=1)
    pr = sub.add_parser("period")
    pr.add_argument("capture")
    pr.add_argument("--id", required=True)
    pr.add_argument("--period-ms", type=float, required=True)
    pr.add_argument("--max-gap-ms", type=float, required=True)
    pr.add_argument("--from", dest="start", type=float)
    pr.add_argument("--to", dest="end", type=float)
    m = sub.add_parser("compare")
    m.add_argument("capture")
    m.add_argument("csv")
    a = ap.parse_args()
    out, errors = {"check": cmd_check, "shifts": cmd_shifts, "safe": cmd_safe, "latency": cmd_latency, "compare": cmd_compare,
                    "period": cmd_period, "unsafe": cmd_unsafe}[a.cmd](a)
    print(json.dumps(out))
    for e in errors[:50]:
        print("error:", e, file=sys.stderr)
    if len(errors) > 50:
        print(f"error: ... and {len(errors) - 50} more", file=sys.stderr)
    sys.exit(1 if errors else 0)


if __name__ == "__main__":
    main()
