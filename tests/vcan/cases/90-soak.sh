# Soak: gateway + plant over vcan for VCAN_SOAK_S seconds (default 75: the CI
# version; `tests/soak.sh --minutes N` runs the long one) with the vehicle bus at 80 % load.
#
# Load: vcan has no bit rate, so load is frames/s relative to what a 250 kbit/s J1939 bus carries:
# a 29-bit data frame with 8 bytes is 131 bits (SOF 1, arbitration 32, control 6, data 64, CRC 16,
# ACK 2, EOF 7, intermission 3; stuff bits not counted, i.e. the most frames a bus can carry), so
# 100 % = 250000 / 131 = 1908.4 frames/s and 80 % = 1526.7 frames/s. tests/vcan/c/loadgen.c adds
# 1526.7 - 150 frames/s of non-contract PGNs from SA 0x30 (the contract traffic on vcan0 is 230-240
# frames/s: EEC1 and ETC1 100, TC1 20, CCVS1 and ETC2 10, less while a daemon starts; the 80-90
# frames/s over the target leave room for that start and for the load generator falling behind);
# the load is measured from the kernel's vcan0 tx_packets counter over the run and must be >= 80 %.
# Scenario: generated, the shift pattern VCAN_SOAK_PATTERN (default "1 0": a launch from standstill
# into gear 1, back to neutral) repeated every VCAN_SOAK_STEP_S (default 2.5 s) per step for the
# whole run, the vehicle held at standstill (DOGSYNC__PLANT__DRIVE_ACCEL_M_S2=0) so that the pattern
# can repeat; every synchronization must end engaged in its gear with one dog enable and no
# tooth-on-tooth (extra load phases only after a stale-input safe entry, counted). (Upshifts at standstill
# meet tooth-on-tooth: both shafts stop, there is no relative speed for the dog to find a gap.)
# The plant's clutch closing in neutral drags the stopped input shaft to idle through its slip torque
# ([plant] clutch_torque_nm, no speed jump), so no GBX_SENSORS may fail the gateway's speed-step check.
# Checked: RSS of gateway and plant sampled from /proc every 5 s: after a warm-up (the first 20 %
# of the run), growth <= VCAN_SOAK_RSS_KB (default 1024 kB); no missed cycle beyond the stated
# jitter, judged against the platform's own (tests/vcan/c/ticker.c, a minimal C 10 ms task at the
# gateway's priority in the same run, like cyclictest) — see "Stated jitter" below; the plant's
# command timeouts <= one per 10 s of run; GW_CSB_CMD's counter +1 on every frame (no cycle that ran
# lost its frame), and the gateway's own statistics:
# skipped (overrun) cycles <= 2 % (the VM's CPU is emulated and shared with the host's jobs; the
# figures are printed); counters consistent: the gateway's frames out equal the capture's
# frames from it, its frames in equal the capture's frames to it plus the load generator's count,
# every contract frame valid (canlog.py check), its drop counters 0 (its vehicle socket's kernel
# filter passes only what the gateway reads, so the load generator's frames never reach it) but for
# one refused frame after each silence over 30 ms of GBX_SENSORS or GBX_STATUS (counted in the
# capture: the replay window resynchronises by two consecutive frames).
. "$REPO/tests/vcan/lib.sh"
need_dogsync gateway plant
S=${VCAN_SOAK_S:-75}
STEP=${VCAN_SOAK_STEP_S:-2.5}
PATTERN=${VCAN_SOAK_PATTERN:-1 0}
MAX_GAP=${VCAN_SOAK_MAX_GAP_MS:-50}
RSS_BOUND=${VCAN_SOAK_RSS_KB:-1024}
FULL=$(awk 'BEGIN{printf "%.1f", 250000 / 131}')
TARGET=$(awk -v f="$FULL" 'BEGIN{printf "%.1f", 0.8 * f}')
EXTRA=$(awk -v t="$TARGET" 'BEGIN{printf "%.1f", t - 150}')
# the scenario: the pattern repeated until S seconds
python3 - "$S" "$STEP" "$PATTERN" >soak.toml <<'PY'
import sys
s, step, pattern = float(sys.argv[1]), float(sys.argv[2]), [int(g) for g in sys.argv[3].split()]
print(f'name = "soak: {" ".join(map(str, pattern))} repeated"\nend_s = {s:.2f}\n')
t, k = 0.5, 0
while t < s - step:
    print(f"[[step]]\nat_s = {t:.2f}\ngear = {pattern[k % len(pattern)]}\n")
    t += step; k += 1
PY
expect=$(python3 - "$S" "$STEP" "$PATTERN" <<'PY'
import sys
s, step, pattern = float(sys.argv[1]), float(sys.argv[2]), [int(g) for g in sys.argv[3].split()]
t, k, out = 0.5, 0, []
while t < s - step:
    g = pattern[k % len(pattern)]
    if g: out.append(str(g))
    t += step; k += 1
print(",".join(out))
PY
)
neutrals=$(grep -c '^gear = 0' soak.toml || true)
export SOAK_NEUTRALS=$neutrals
echo "soak: ${S} s, load target $TARGET frames/s on vcan0 (80 % of $FULL), loadgen $EXTRA frames/s; shifts $expect"
# capture everything except the load generator (SA 0x30) on vcan0, and all of vcan1
capture_start cap.log vcan0,00000030~000000FF vcan1
# platform jitter reference: a minimal C 10 ms task at the gateway's priority, on vcan2, captured apart
listen candump -L -r 1048576 vcan2 >ticker.cap
TICK_CAP=$LAST_PID
"${RT[@]}" "$VBIN/ticker" vcan2 18FFAA99 10 >ticker.out 2>&1 &
TICK=$!
start_gateway gateway.log
tx0=$(cat /sys/class/net/vcan0/statistics/tx_packets); t0=$EPOCHREALTIME
"$VBIN/loadgen" vcan0 "$EXTRA" 2>loadgen.err &
LG=$!
DOGSYNC__PLANT__DRIVE_ACCEL_M_S2=0 start_plant plant.log soak.toml
: >rss.csv
while kill -0 "$PLANT_PID" 2>/dev/null; do
  echo "$EPOCHREALTIME $(rss_kb "$GW_PID") $(rss_kb "$PLANT_PID")" >>rss.csv
  sleep 5
done
rc=0; wait "$PLANT_PID" || rc=$?
tx1=$(cat /sys/class/net/vcan0/statistics/tx_packets); t1=$EPOCHREALTIME
kill -TERM $LG; wait $LG || true
kill -TERM $TICK; wait $TICK || true
kill -0 "$GW_PID" 2>/dev/null || { tail -20 gateway.log; fail "the gateway died during the soak"; }
stop_gateway
sleep 0.2
capture_stop
kill -INT $TICK_CAP 2>/dev/null || true; wait $TICK_CAP 2>/dev/null || true
cat ticker.out loadgen.err; tail -3 plant.log; tail -3 gateway.log
[ $rc = 0 ] || fail "the plant exited $rc"
load=$(awk -v a="$tx0" -v b="$tx1" -v s="$t0" -v e="$t1" -v f="$FULL" 'BEGIN{printf "%.1f", 100 * (b - a) / (e - s) / f}')
fps=$(awk -v a="$tx0" -v b="$tx1" -v s="$t0" -v e="$t1" 'BEGIN{printf "%.1f", (b - a) / (e - s)}')
echo "vehicle bus: $fps frames/s = $load % of 250 kbit/s"
awk -v l="$load" 'BEGIN{exit !(l >= 80.0)}' || fail "vehicle bus load $load % < 80 %"
# memory
python3 - "$RSS_BOUND" <<'PY' | tee rss.json || fail "memory grew beyond the bound"
import json, sys
bound = float(sys.argv[1])
rows = [l.split() for l in open("rss.csv") if len(l.split()) == 3]
t = [float(r[0]) for r in rows]
out, errs = {"samples": len(rows), "bound_kb": bound}, []
for k, name in ((1, "gateway"), (2, "plant")):
    v = [float(r[k]) for r in rows]
    if len(v) < 4:
        errs.append(f"only {len(v)} RSS samples"); break
    w = max(1, len(v) // 5)                      # warm-up: the first 20 %
    base = v[w]
    growth = max(v[w:]) - base
    n = len(v) - w; tt = t[w:]; vv = v[w:]
    mt, mv = sum(tt) / n, sum(vv) / n
    slope = sum((a - mt) * (b - mv) for a, b in zip(tt, vv)) / max(1e-9, sum((a - mt) ** 2 for a in tt))
    out[name] = {"rss_kb_first": v[0], "rss_kb_after_warmup": base, "rss_kb_max": max(v), "rss_kb_last": v[-1],
                 "growth_kb": growth, "slope_kb_per_h": round(slope * 3600, 1)}
    if growth > bound:
        errs.append(f"{name} RSS grew {growth:.0f} kB after the warm-up (bound {bound:.0f} kB)")
print(json.dumps(out))
for e in errs:
    print("error:", e, file=sys.stderr)
sys.exit(1 if errs else 0)
PY
# cycles, from the capture (the gateway's GW_CSB_CMD) and from the gateway's own statistics
# Judged against the platform: the reference task's gaps show what the (emulated) machine does to a
# 10 ms loop in the same run. Stated jitter of the GW_CSB_CMD gaps in the capture:
#   p99 <= the reference's p99 + 5 ms; p99.9 <= the reference's p99.9 + 10 ms;
#   missed cycles (a gap of k periods misses k - 1) <= 2 x the reference's + 0.2 % of the cycles;
#   every gap longer than max(MAX_GAP (50 ms, the I/O unit's command timeout), 1.5 x the reference's
#   longest) lies in a platform disturbance (reference gaps > 15 ms overlapping it, 10 ms slack) and
#   exceeds that disturbance's span by <= 50 ms — a long gap while the reference kept its period is the
#   gateway's own stall and fails (canlog.judge_jitter, unit-tested in test_canlog.py);
#   no counter break (no cycle that ran lost its frame).
# Why not "longest gap <= the reference's longest + 15 ms": a VM stall hits the two processes unequally
# by chance (which vCPU, where in the period). A capture had gateway 82.2 ms at 28.54 s while the
# reference had 35.8 + 18.8 + 19.4 ms gaps at 28.55–28.62 s: one disturbance, 73 ms long for the
# reference; the gateway's p99.9 was below the reference's (14.8 vs 15.3 ms).
$CANLOG period cap.log --id vcan1:0CFF2003 --period-ms 10 --max-gap-ms 1e9 >period.json ||
  { cat period.json; fail "GW_CSB_CMD counter breaks: a cycle's frame was lost"; }
$CANLOG period ticker.cap --id vcan2:18FFAA99 --period-ms 10 --max-gap-ms 1e9 >ticker_period.json ||
  { cat ticker_period.json; fail "the reference task's frames are missing"; }
python3 - "$MAX_GAP" "${VCAN_SOAK_MAX_RATIO:-1.5}" <<'PY' | tee jitter.json || fail "missed cycles: the gateway's gaps exceed the platform's by more than the stated jitter"
import json, os, sys
sys.path.insert(0, os.environ["REPO"] + "/tests/vcan")
import canlog
times = lambda path, iface, ident: [f.t for f in canlog.parse(path)[0] if f.iface == iface and f.id == ident]
gw, ref = times("cap.log", "vcan1", 0x0CFF2003), times("ticker.cap", "vcan2", 0x18FFAA99)
out, errs = canlog.judge_jitter(gw, ref, 10.0, float(sys.argv[1]), float(sys.argv[2]))
out["gateway"]["counter_breaks"] = json.load(open("period.json"))["counter_breaks"]
print(json.dumps(out))
for e in errs:
    print("error:", e, file=sys.stderr)
sys.exit(1 if errs else 0)
PY
# the gateway's run summary at exit: overruns and period jitter over the whole run
overruns=$(log_field gateway.log "Gateway stopped" overruns | tail -1)
jmax=$(log_field gateway.log "Gateway stopped" jitter_max_ms | tail -1)
jp99=$(log_field gateway.log "Gateway stopped" jitter_p99_ms | tail -1)
ivp99=$(log_field gateway.log "Cycle statistics" jitter_p99_ms | sort -g | tail -1)
cycles=$(log_field gateway.log "Gateway stopped" cycles | tail -1)
echo "gateway cycle statistics: $cycles cycles, overruns $overruns, period jitter p99 $jp99 ms, max $jmax ms (worst interval p99 $ivp99 ms)"
awk -v o="$overruns" -v c="$cycles" 'BEGIN{exit !(c > 0 && o <= 0.02 * c)}' || fail "the gateway skipped $overruns of $cycles cycles (> 2 %)"
ptimeouts=$(sed -n 's/.*command timeouts \([0-9]*\).*/\1/p' plant.log | tail -1)
# the plant's own loop also stalls on a busy host: at most VCAN_SOAK_MAX_PLANT_TIMEOUTS (default one
# per 10 s of run) command timeouts, printed
maxpt=${VCAN_SOAK_MAX_PLANT_TIMEOUTS:-$((S / 10))}
echo "plant command timeouts: $ptimeouts (allowed $maxpt)"
[ -n "$ptimeouts" ] && [ "$ptimeouts" -le "$maxpt" ] || fail "the plant hit its 50 ms command timeout $ptimeouts times (allowed $maxpt)"
# counters: every contract frame valid; the gateway's frames out = the capture's frames from it;
# its frames in = the capture's frames to it (the load generator's never reach it); no drops
$CANLOG check cap.log | tee check.json || fail "capture check failed"
python3 - <<'PY' | tee counters.json || fail "counters inconsistent"
import json, os, re, sys
sys.path.insert(0, os.environ["REPO"] + "/tests/vcan")
import canlog
frames, _ = canlog.parse("cap.log")
log = re.sub(r"\x1b\[[0-9;]*m", "", open("gateway.log").read())
summary = re.findall(r"Gateway stopped.*", log)
errs = []
if not summary:
    print("{}"); print("error: the gateway logged no run summary at exit", file=sys.stderr); sys.exit(1)
s = summary[-1]
field = lambda k: int(float(re.search(rf" {k}=([0-9.]+)", s).group(1)))
d = json.loads(re.search(r" drops(?:_total)?=(\{[^ ]*\})", s).group(1))
lg = re.search(r"loadgen: sent (\d+) frames", open("loadgen.err").read())
loadgen = int(lg.group(1)) if lg else None
# the gateway sends with SA 0x03 on both buses and forwards TC1 (SA 0x05) onto vcan1
sent = sum(1 for f in frames if (f.id & 0xFF) == 0x03 or (f.iface == "vcan1" and canlog.pgn_of(f.id) == 256))
heard = sum(1 for f in frames if not ((f.id & 0xFF) == 0x03 or (f.iface == "vcan1" and canlog.pgn_of(f.id) == 256)))
out = {"gateway_frames_out": field("frames_out"), "capture_frames_from_gateway": sent,
       "gateway_frames_in": field("frames_in"), "capture_frames_to_gateway": heard,
       "loadgen_sent": loadgen, "gateway_cycles": field("cycles"), "gateway_overruns": field("overruns"),
       "gateway_drops_nonzero": {k: v for k, v in d.items() if v},
       "gateway_missed_frames": field("missed_frames")}
# frames lost before the gateway (counter steps of 2-3: a kernel queue overflow, say) in a
# fault-free soak would also break frames_in == capture; said on their own here
if out["gateway_missed_frames"]:
    errs.append(f"the gateway inferred {out['gateway_missed_frames']} lost frames from counter steps")
if out["gateway_frames_out"] != sent:
    errs.append(f"the gateway says it sent {out['gateway_frames_out']} frames, the capture has {sent} from it")
if loadgen is None:
    errs.append("loadgen reported no count")
elif out["gateway_frames_in"] != heard:
    errs.append(f"the gateway says it received {out['gateway_frames_in']} frames, the buses carried {heard} to it (the load generator's filtered out)")
neutrals = int(os.environ["SOAK_NEUTRALS"])
out["neutral_requests"] = neutrals
# Fault-free: every contract frame the gateway receives is accepted, but for one: after a silence
# of a counter message (no frame for more than the replay window's 30 ms, which the emulated CPU
# causes now and then) the window resynchronises by two consecutive frames, so the first frame
# after each silence is refused (rx_counter_window). The silences are counted in the capture (its
# kernel timestamps are the gateway's; gaps within 1 ms of 30 ms may go either way). Nothing is
# unknown.
silences = {}
for name, cid in (("GBX_SENSORS", 0x0CFF1080), ("GBX_STATUS", 0x0CFF1180)):
    ts = [f.t for f in frames if f.iface == "vcan1" and f.id == cid]
    gaps = [b - a for a, b in zip(ts, ts[1:])]
    silences[name] = (sum(1 for g in gaps if g > 0.031), sum(1 for g in gaps if g > 0.029))
lo, hi = sum(v[0] for v in silences.values()), sum(v[1] for v in silences.values())
out["counter_message_silences"] = {k: v[0] for k, v in silences.items()}
cw = d.get("rx_counter_window", 0)
if not lo <= cw <= hi:
    errs.append(f"rx_counter_window {cw}: the capture has {lo}-{hi} silences over 30 ms of GBX_SENSORS/GBX_STATUS (one refused frame each)")
if any(v for k, v in d.items() if k not in ("rx_unknown", "rx_counter_window")):
    errs.append(f"the gateway dropped frames in a fault-free soak: {out['gateway_drops_nonzero']}")
if d.get("rx_unknown", 0) != 0:
    errs.append(f"rx_unknown {d.get('rx_unknown')}: the load generator's frames passed the gateway's kernel filter")
print(json.dumps(out))
for e in errs:
    print("error:", e, file=sys.stderr)
sys.exit(1 if errs else 0)
PY
# every synchronization ends engaged in its gear, without tooth-on-tooth, with one dog enable; a
# second load phase is allowed (and counted) when the gateway's stale-input safe state interrupted
# the synchronization (a GBX_SENSORS gap > 30 ms on the emulated CPU: logged by the gateway)
$CANLOG shifts cap.log --expect "$expect" --strict-after 1e12 >shifts.json || { head -c 600 shifts.json; fail "soak shifts failed"; }
stale=$(grep -c "inputs are stale" gateway.log || true)
python3 - "$stale" <<'PY' | tee shifts_summary.json || fail "soak synchronizations failed"
import json, sys
stale = int(sys.argv[1])
syncs = json.load(open("shifts.json"))["syncs"]
tot = sum(1 for s in syncs if s["tooth_on_tooth"])
multi = [s["t0"] for s in syncs if s["load_pulses"] != 1]
enables = [s["t0"] for s in syncs if s["dog_enables"] != 1]
out = {"synchronizations": len(syncs), "engaged": sum(1 for s in syncs if s["engaged"]), "tooth_on_tooth": tot,
       "with_more_than_one_load_phase": len(multi), "gateway_stale_safe_entries": stale,
       "dog_enables_not_1": len(enables)}
print(json.dumps(out))
errs = []
if tot: errs.append(f"{tot} tooth-on-tooth")
if enables: errs.append(f"synchronizations at {enables} s did not have exactly one dog enable")
if len(multi) > stale: errs.append(f"{len(multi)} synchronizations with extra load phases, only {stale} stale-input safe entries")
for e in errs: print("error:", e, file=sys.stderr)
sys.exit(1 if errs else 0)
PY
nsync=$(python3 -c 'import json; print(json.load(open("shifts_summary.json"))["synchronizations"])')
result soak "duration ${S} s; vehicle bus $fps frames/s = $load % of 250 kbit/s; $nsync synchronizations: $(cat shifts_summary.json)"
result soak_rss "$(cat rss.json)"
result soak_cycles "$(cat period.json); gateway overruns $overruns, period jitter p99 $jp99 ms, max $jmax ms, worst 10 s interval p99 $ivp99 ms"
result soak_counters "$(cat counters.json) $(cat check.json)"
