"""Self-test of tests/vcan/canlog.py, the independent bus checker the vcan cases rely on.
Run: python3 -m unittest tests/vcan/test_canlog.py (host, no CAN needed)."""
import json
import os
import subprocess
import sys
import tempfile
import unittest

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import canlog  # noqa: E402


def run(*args, lines):
    with tempfile.NamedTemporaryFile("w", suffix=".log", delete=False) as f:
        f.write("\n".join(lines) + "\n")
    try:
        p = subprocess.run([sys.executable, os.path.join(HERE, "canlog.py"), args[0], f.name, *args[1:]],
                           capture_output=True, text=True)
        return p.returncode, json.loads(p.stdout), p.stderr
    finally:
        os.unlink(f.name)


def sensors(t, counter, payload="A00F0000E01F00"):
    d = bytearray.fromhex(payload + "00")
    d[7] = counter
    d[7] |= canlog.checksum(0x0CFF1080, d) << 4
    return f"({t:.6f}) vcan1 0CFF1080#{d.hex().upper()}"


def cmd(t, counter, duty_pct, enable, phase=0):
    d = bytearray(8)
    d[0] = round(duty_pct / 0.4)
    d[1] = enable | (phase << 4)
    d[7] = counter
    d[7] |= canlog.checksum(0x0CFF2003, d) << 4
    return f"({t:.6f}) vcan1 0CFF2003#{d.hex().upper()}"


class Checksum(unittest.TestCase):
    def test_hand_computed_value(self):
        # bytes A0 0F 00 00 E0 1F 00 = 430, counter 5, id bytes 80 10 FF 0C = 411: s = 846;
        # ((846 >> 6) & 3) + (846 >> 3) + 846 = 1 + 105 + 846 = 952; 952 & 7 = 0
        self.assertEqual(canlog.checksum(0x0CFF1080, bytes.fromhex("A00F0000E01F0005")), 0)

    def test_j1939_pgn(self):
        self.assertEqual(canlog.pgn_of(0x0C010305), 256)       # PDU1: DA dropped
        self.assertEqual(canlog.pgn_of(0x0CF00400), 61444)     # PDU2
        self.assertEqual(canlog.pgn_of(0x18EEFF03), 60928)
        self.assertEqual(canlog.pgn_of(0x0CFF1080), 0xFF10)


class Check(unittest.TestCase):
    def test_valid_sequence_passes(self):
        rc, out, err = run("check", lines=[sensors(0.01 * i, i % 16) for i in range(40)])
        self.assertEqual((rc, out["per_message"]["GBX_SENSORS"]), (0, 40), err)

    def test_bit_flip_repeat_dlc_unknown_and_garbage_are_each_reported(self):
        good = [sensors(0.01 * i, i % 16) for i in range(5)]
        flipped = good[3].replace("A00F", "A10F")
        lines = good[:3] + [flipped, good[2].replace("(0.020000)", "(0.035000)"),
                            "(0.05) vcan1 0CFF1080#A00F", "(0.06) vcan1 0CFFAA80#0000000000000000",
                            "garbage", "(0.07) vcan0 0CFF1080#" + good[0].split("#")[1]]
        rc, out, err = run("check", lines=lines)
        self.assertEqual(rc, 1)
        for needle in ("checksum", "counter 2 after 3", "DLC 2", "unknown PGN 0xffaa", "malformed", "not its bus"):
            self.assertIn(needle, err)


class Safe(unittest.TestCase):
    def test_measures_from_last_sensor_frame_to_first_safe_command(self):
        lines = []
        for i in range(100):  # sensors every 10 ms until 0.50 s, silent until 0.80 s
            t = 0.01 * i
            if not 50 < i < 80:
                lines.append(sensors(t, i % 16))
            safe = 53 <= i < 80  # the gateway goes safe in the cycle at 0.532 s
            lines.append(cmd(t + 0.002, i % 16, 0 if safe else 100, 0 if safe else 1))
        rc, out, err = run("safe", "--after", "0.1", lines=sorted(lines))
        self.assertEqual(rc, 0, err)
        self.assertAlmostEqual(out["safe_after_ms"], 32.0, delta=0.01)  # 0.532 - 0.500

    def test_too_late_fails(self):
        lines = [sensors(0.0, 0), cmd(0.005, 0, 100, 1), cmd(0.045, 1, 100, 1), cmd(0.055, 2, 0, 0), sensors(0.3, 1)]
        rc, out, err = run("safe", "--gap", "0.1", lines=lines)
        self.assertEqual((rc, out["safe_after_ms"]), (1, 55.0))
        self.assertIn("limit 40", err)


class Compare(unittest.TestCase):
    def test_agreeing_and_disagreeing_decoders(self):
        cap = ["(1.000000) vcan1 0CFF2003#FA1100000000000F"]  # duty 250*0.4 = 100 %, enable 1, phase 1
        rows = ["t,interface,message,signal,value", "1.000000,vcan1,GW_CSB_CMD,CsbSolenoidDuty,100",
                "1.000000,vcan1,GW_CSB_CMD,DogEnable,1", "1.000000,vcan1,GW_CSB_CMD,SyncMode,0",
                "1.000000,vcan1,GW_CSB_CMD,SyncPhase,1", "1.000000,vcan1,GW_CSB_CMD,Counter,15"]
        with tempfile.NamedTemporaryFile("w", suffix=".csv", delete=False) as f:
            f.write("\n".join(rows) + "\n")
        try:
            rc, out, err = run("compare", f.name, lines=cap)
            self.assertEqual((rc, out["values_equal"]), (0, 4), err)
            with open(f.name, "w") as g:
                g.write("\n".join(rows[:2] + [rows[2].replace(",1", ",2")] + rows[3:4]) + "\n")
            rc, out, err = run("compare", f.name, lines=cap)
            self.assertEqual(rc, 1)
            self.assertIn("DogEnable at 1.000000 on vcan1: dogsync decode 2.0, contract 1", err)
            self.assertIn("no GW_CSB_CMD.SyncPhase", err)
        finally:
            os.unlink(f.name)


class NotAvailable(unittest.TestCase):
    def test_two_bit_all_ones_is_not_available(self):
        # contract: "n/a values: 0xFF (8 bit), 0xFFFF (16 bit), 3 (2 bit)"
        etc1 = canlog.decode("ETC1", bytes.fromhex("F0FFFFFFFFFFFFFF"))
        self.assertIsNone(etc1["TransShiftInProcess"])
        self.assertEqual(canlog.decode("ETC1", bytes.fromhex("D0FFFFFFFFFFFFFF"))["TransShiftInProcess"], 1)
        cmd_ = canlog.decode("GW_CSB_CMD", bytes([0, 0x0F, 0, 0, 0, 0, 0, 0]))
        self.assertEqual((cmd_["DogEnable"], cmd_["SyncMode"]), (None, None))


class Latency(unittest.TestCase):
    def test_a_lost_frame_is_an_error(self):
        lines = [f"({i:.6f}) vcan0 0C010305#FFFF7EFFFFFFFFFF" for i in range(3)]
        lines += [f"({i + 0.5:.6f}) vcan1 0C010305#FFFF7EFFFFFFFFFF" for i in range(2)]
        rc, out, err = run("latency", "--in", "vcan0:0C010305", "--out", "vcan1:0C010305", lines=sorted(lines))
        self.assertEqual(rc, 1)
        self.assertIn("3 input frames but 2 output", err)

    def test_pairs_each_input_with_the_next_output(self):
        lines = []
        for i in range(10):
            lines.append(f"({i:.6f}) vcan0 0C010305#FFFF7EFFFFFFFFFF")
            lines.append(f"({i + 0.0001 * (i + 1):.6f}) vcan1 0C010305#FFFF7EFFFFFFFFFF")
        rc, out, err = run("latency", "--in", "vcan0:0C010305", "--out", "vcan1:0C010305", lines=lines)
        self.assertEqual((rc, out["pairs"], out["max_us"]), (0, 10, 1000.0), err)
        self.assertAlmostEqual(out["p50_us"], 600.0, delta=0.5)


class Period(unittest.TestCase):
    def test_quantiles_gaps_and_counter_breaks(self):
        # 10 ms commands; from the 11th on 25 ms late (one 35 ms gap); the 7th lost (counter 5 -> 7,
        # a 20 ms gap, under the limit)
        ts = [0.01 * i + (0.025 if i >= 10 else 0.0) for i in range(20)]
        lines = [cmd(t, i % 16, 0, 0) for i, t in enumerate(ts) if i != 6]
        rc, out, err = run("period", "--id", "vcan1:0CFF2003", "--period-ms", "10", "--max-gap-ms", "30", lines=lines)
        self.assertEqual(rc, 1)
        self.assertEqual((out["frames"], out["gaps_over_limit"], out["counter_breaks"]), (19, 1, 1))
        # the 20 ms gap misses one cycle, the 35 ms gap three (at +10, +20, +30 ms)
        self.assertEqual(out["missed_cycles"], 4)
        self.assertAlmostEqual(out["max_ms"], 35.0, delta=0.002)
        self.assertAlmostEqual(out["min_ms"], 10.0, delta=0.002)
        self.assertAlmostEqual(out["p50_ms"], 10.0, delta=0.002)
        self.assertIn("1 gaps longer than 30.0 ms", err)
        self.assertIn("1 counter steps", err)

    def test_regular_stream_passes_and_counts_cycles(self):
        lines = [cmd(0.01 * i, i % 16, 0, 0) for i in range(101)]
        rc, out, err = run("period", "--id", "vcan1:0CFF2003", "--period-ms", "10", "--max-gap-ms", "15", lines=lines)
        self.assertEqual((rc, out["gaps_over_limit"], out["counter_breaks"], out["missed_cycles"]), (0, 0, 0, 0), err)
        self.assertAlmostEqual(out["frames_per_cycle"], 1.0, delta=1e-4)
        self.assertAlmostEqual(out["span_s"], 1.0, delta=1e-6)


class Jitter(unittest.TestCase):
    """canlog.judge_jitter: the soak's rule for the gateway's period against the C reference task."""

    @staticmethod
    def ticks(n=3000, period=0.01, offset=0.0):
        return [offset + period * i for i in range(n)]

    @staticmethod
    def stall(ts, start, length):
        """The task sends nothing after `start` until `start + length` (a late frame then, unless one is due)."""
        end = start + length
        out = [t for t in ts if not start + 1e-9 < t < end - 1e-9]
        if not any(abs(t - end) < 1e-9 for t in out):
            out = sorted(out + [end])
        return out

    def test_a_long_gap_inside_a_platform_disturbance_passes(self):
        # the CI run's shape: gateway 82 ms silent while the reference lost 36 + 19 + 19 ms at the same time
        ref = self.ticks(offset=0.003)
        for s0, ln in ((10.003, 0.036), (10.049, 0.019), (10.078, 0.019)):
            ref = self.stall(ref, s0, ln)
        gw = self.stall(self.ticks(), 10.0, 0.082)
        out, errs = canlog.judge_jitter(gw, ref)
        self.assertEqual(errs, [])
        self.assertEqual([(g["gap_ms"] > 80, g["explained"]) for g in out["long_gaps"]], [(True, True)])
        self.assertGreater(out["long_gaps"][0]["reference_disturbance_ms"], 60)

    def test_a_long_gap_while_the_reference_kept_its_period_fails(self):
        ref = self.stall(self.ticks(offset=0.003), 20.003, 0.036)   # the reference's own stall elsewhere
        gw = self.stall(self.ticks(), 10.0, 0.082)
        out, errs = canlog.judge_jitter(gw, ref)
        self.assertEqual(len(errs), 1, errs)
        self.assertIn("the reference kept its period meanwhile", errs[0])
        self.assertFalse(out["long_gaps"][0]["explained"])

    def test_a_gap_far_beyond_the_disturbance_fails_and_a_short_one_is_not_judged(self):
        ref = self.stall(self.ticks(offset=0.003), 10.003, 0.036)
        errs = canlog.judge_jitter(self.stall(self.ticks(), 10.0, 0.200), ref)[1]
        self.assertTrue(any("200.0 ms at 10.000 s" in e and "beyond the reference's disturbance of 36.0 ms" in e
                            for e in errs), errs)
        # 50 ms is within max(50 ms, 1.5 x 36 ms): not a long gap at all
        out, errs = canlog.judge_jitter(self.stall(self.ticks(), 25.0, 0.050), ref)
        self.assertEqual((errs, out["long_gaps"]), ([], []))

    def test_quantiles_and_missed_cycles_are_judged_against_the_reference(self):
        ref = self.ticks()
        gw = self.ticks()
        for k in range(1, 12):                 # eleven 30 ms gaps: 22 missed cycles > 0.2 % of 3000 frames
            gw = self.stall(gw, 2.0 * k, 0.03)
        out, errs = canlog.judge_jitter(gw, ref)
        self.assertEqual(out["gateway"]["missed_cycles"], 22)
        self.assertEqual(out["reference"]["missed_cycles"], 0)
        self.assertTrue(any("missed_cycles 22 > allowed 5.956" in e for e in errs), errs)
        self.assertFalse(any("p99_ms" in e for e in errs), errs)


def cmd_phase(t, counter, duty_pct, enable, phase):
    return cmd(t, counter, duty_pct, enable, phase)


class Unsafe(unittest.TestCase):
    def test_actuation_after_stale_or_invalid_inputs_is_caught(self):
        lines = [sensors(0.000, 0), cmd_phase(0.005, 0, 100, 0, 2),            # 5 ms after valid input: fine
                 sensors(0.010, 0),                                             # repeated counter: invalid
                 sensors(0.020, 1).replace("A00F", "A10F"),                     # bit flip: invalid
                 cmd_phase(0.039, 1, 100, 0, 2),                                # 39 ms after the last valid one
                 cmd_phase(0.041, 2, 100, 0, 2),                                # 41 ms: too old
                 cmd_phase(0.042, 3, 0, 0, 0),                                  # safe: not judged
                 sensors(0.050, 2), cmd_phase(0.052, 4, 0, 1, 3)]               # enable on outside phase 4
        rc, out, err = run("unsafe", lines=lines)
        self.assertEqual(rc, 1)
        self.assertEqual(out["actuating_cmds"], 4)
        self.assertEqual(out["invalid_sensors"]["repeated_counter"], 1)
        self.assertEqual(out["invalid_sensors"]["bad_checksum"], 1)
        self.assertAlmostEqual(out["max_input_age_ms"], 39.0, delta=0.01)
        self.assertIn("41.0 ms after the last valid GBX_SENSORS (limit 40.0 ms)", err)
        self.assertIn("dog enable on in SyncPhase 3", err)
        self.assertEqual(err.count("error:"), 2, err)

    def test_actuation_before_any_input(self):
        rc, out, err = run("unsafe", lines=[cmd_phase(0.0, 0, 0, 1, 4)])
        self.assertEqual(rc, 1)
        self.assertIn("before any valid GBX_SENSORS", err)


class ShiftsStrictAfter(unittest.TestCase):
    def status(self, t, counter, req, cur, phase):
        d = bytearray(8)
        d[0], d[1], d[2] = req + 125, cur + 125, phase
        d[3] = d[4] = d[5] = 125
        d[7] = counter
        d[7] |= canlog.checksum(0x0CFF1180, d) << 4
        return f"({t:.6f}) vcan1 0CFF1180#{d.hex().upper()}"

    def test_interrupted_sync_only_needs_to_engage(self):
        # sync into 1 at 0.0 with two load pulses (interrupted by a fault), sync into 3 at 1.0 clean
        L = [self.status(0.0, 0, 1, 0, 4), cmd(0.01, 0, 100, 0), cmd(0.02, 1, 0, 0), cmd(0.03, 2, 100, 0),
             cmd(0.04, 3, 0, 1), self.status(0.05, 1, 1, 1, 6), self.status(0.5, 2, 1, 1, 0),
             self.status(1.0, 3, 3, 1, 4), cmd(1.01, 4, 100, 0), cmd(1.02, 5, 0, 1), self.status(1.05, 4, 3, 3, 6)]
        rc, out, err = run("shifts", "--strict-after", "0.9", lines=L)
        self.assertEqual(rc, 0, err)
        self.assertEqual([s["load_pulses"] for s in out["syncs"]], [2, 1])
        rc, out, err = run("shifts", lines=L)
        self.assertEqual(rc, 1)
        self.assertIn("2 load phases", err)

    def test_a_neutral_request_ends_the_window(self):
        # launch into 1, engaged; neutral requested at 1.0 (no synchronization); launch again at 2.0
        L = [self.status(0.0, 0, 1, 0, 4), cmd(0.01, 0, 100, 0), cmd(0.02, 1, 0, 1), self.status(0.05, 1, 1, 1, 6),
             self.status(0.5, 2, 1, 1, 0), self.status(1.0, 3, 0, 0, 3), cmd(1.5, 2, 100, 0),
             self.status(2.0, 4, 1, 0, 4), cmd(2.01, 3, 100, 0), cmd(2.02, 4, 0, 1), self.status(2.05, 5, 1, 1, 6)]
        rc, out, err = run("shifts", "--expect", "1,1", lines=L)
        self.assertEqual(rc, 0, err)
        self.assertEqual([(s["final_gear"], s["load_pulses"]) for s in out["syncs"]], [(1, 1), (1, 1)])


if __name__ == "__main__":
    unittest.main()
