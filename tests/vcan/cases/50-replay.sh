# `dogsync replay` onto real vcan: a golden bench recording (tests/data/bench-null-10s.log, 3000 frames
# over 10 s, recorded on vcan1) is re-injected onto vcan0 at --speed 2 (the recorded interface is
# mapped with --map, the default target is --to). An independent candump capture (kernel timestamps)
# must show every frame, unchanged and in order, and span half the recorded time (drift-free: the
# end may be late by scheduling noise, not by per-frame overshoot accumulated over 3000 frames).
. "$REPO/tests/vcan/lib.sh"
need_dogsync replay
LOG=$REPO/tests/data/bench-null-10s.log
[ -f "$LOG" ] || fail "golden log $LOG missing"
n=$(wc -l <"$LOG")
capture_start cap.log vcan0
"$DOGSYNC" replay "$LOG" --to vcan0 --map vcan1=vcan0 --speed 2 --json >replay.json 2>replay.err ||
  { cat replay.err; fail "dogsync replay failed"; }
capture_stop
cat replay.json
awk '{print $3}' "$LOG" >want.txt
awk '$2=="vcan0"{print $3}' cap.log >got.txt
diff want.txt got.txt >diff.txt || { head diff.txt; fail "candump on vcan0: $(wc -l <got.txt)/$n frames, or changed/reordered"; }
span() { awk 'NR==1{gsub(/[()]/,"",$1); a=$1} END{gsub(/[()]/,"",$1); printf "%.6f", $1-a}' "$1"; }
rec=$(span "$LOG")
got=$(span cap.log)
# Expected rec/2; allowed: 1 % + 50 ms (the VM's software CPU emulation is slow and noisy).
awk -v r="$rec" -v g="$got" 'BEGIN{w=r/2; e=g-w; if (e<0) e=-e; printf "replayed span %.3f s, expected %.3f s (error %.1f ms)\n", g, w, (g-w)*1000; exit !(e < 0.01*w + 0.05)}' ||
  fail "replay at --speed 2 took $got s for a $rec s log"
echo "ok: $n/$n frames on vcan0 in order, span $got s for a $rec s log at speed 2"
result replay "frames $n/$n; span ${got}s for ${rec}s at speed 2; $(python3 -c 'import json;j=json.load(open("replay.json"))["lateness_us"];print("lateness p50 %.0f us, p99 %.0f us, max %.0f us" % (j["p50"], j["p99"], j["max"]))')"
