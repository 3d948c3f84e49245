# Files written by dogsync's candump writer load in can-utils' canplayer (real playback):
# every frame comes out on the bus, unchanged and in order, judged by a candump capture.
# 1. `dogsync replay LOG --to file:rec.log` (CandumpBus::record -> logfmt::LogRecorder) rewrites the
#    golden bench log (3000 frames) with its own timestamps; canplayer plays it onto vcan0.
# 2. when the daemons exist: `dogsync gateway --record` with a small rotate size (the rotating
#    writer, several files) records a live closed loop; canplayer plays every rotated file in order
#    onto vcan0/vcan1 and the capture must equal the recording.
. "$REPO/tests/vcan/lib.sh"
need_dogsync replay
LOG=$REPO/tests/data/bench-null-10s.log
[ -f "$LOG" ] || fail "golden log $LOG missing"
n=$(wc -l <"$LOG")

# ---- 1: the writer behind `replay --to file:` ----
"$DOGSYNC" replay "$LOG" --to file:rec.log --speed 20 >replay.out 2>replay.err ||
  { cat replay.err; fail "dogsync replay --to file:rec.log failed"; }
[ "$(wc -l <rec.log)" = "$n" ] || fail "dogsync wrote $(wc -l <rec.log) lines for $n frames"
diff <(awk '{print $3}' "$LOG") <(awk '{print $3}' rec.log) >/dev/null || fail "rec.log frames differ from the golden log"
iface=$(awk 'NR==1{print $2}' rec.log)
capture_start cap1.log vcan0
canplayer -I rec.log "vcan0=$iface" 2>canplayer1.err || { cat canplayer1.err; fail "canplayer rejected rec.log"; }
capture_stop
diff <(awk '{print $3}' rec.log) <(awk '$2=="vcan0"{print $3}' cap1.log) >diff1.txt ||
  { head diff1.txt; fail "canplayer of rec.log: $(grep -c . cap1.log) of $n frames on vcan0, or changed/reordered"; }
span() { awk 'NR==1{gsub(/[()]/,"",$1); a=$1} END{gsub(/[()]/,"",$1); printf "%.3f", $1-a}' "$1"; }
echo "ok: canplayer played dogsync's rec.log ($n frames, span $(span rec.log) s) onto vcan0: $n/$n captured in order (span $(span cap1.log) s)"
result canplayer_writer "frames $n/$n; recorded span $(span rec.log) s, played span $(span cap1.log) s"

# ---- 2: a daemon's --record output, rotated ----
if ! "$DOGSYNC" gateway --help 2>/dev/null | grep -q -- '--record'; then
  echo "RESULT canplayer_record not run: dogsync gateway has no --record yet"
  exit 0
fi
need_dogsync plant
DOGSYNC__RECORD__ROTATE_BYTES=65536 RUST_LOG=info "${RT[@]}" "$DOGSYNC" gateway --config "$REPO/config/gateway.toml" \
  --record gw.log >gateway.log 2>&1 &
gw=$!
wait_frame vcan1 0CFF2003 120 || { cat gateway.log; fail "the gateway sent no GW_CSB_CMD within 120 s"; }
RUST_LOG=info "${RT[@]}" "$DOGSYNC" plant --config "$REPO/config/plant.toml" \
  --scenario "$REPO/scenarios/launch_two_upshifts.toml" >plant.log 2>&1 || { tail -20 plant.log; fail "plant failed"; }
kill -TERM $gw; wait $gw || fail "gateway exit status $? after SIGTERM"
files=(gw.log)
for k in $(seq 1 999); do [ -f "gw.$k.log" ] && files+=("gw.$k.log") || break; done
[ ${#files[@]} -ge 2 ] || fail "the recording did not rotate at 65536 bytes ($(stat -c %s gw.log) bytes in gw.log)"
cat "${files[@]}" >all.log
m=$(wc -l <all.log)
[ "$m" -gt 1000 ] || fail "the gateway recorded only $m frames"
for f in "${files[@]}"; do
  s=$(stat -c %s "$f"); [ "$s" -le 65536 ] || fail "$f is $s bytes, above the rotate size 65536"
done
ifaces=$(awk '{print $2}' all.log | sort -u | tr '\n' ' ')
echo "recorded $m frames in ${#files[@]} files on: $ifaces"
capture_start cap2.log vcan0 vcan1
for f in "${files[@]}"; do
  canplayer -I "$f" 2>>canplayer2.err || { cat canplayer2.err; fail "canplayer rejected $f"; }
done
capture_stop
for i in $ifaces; do
  diff <(awk -v i="$i" '$2==i{print $3}' all.log) <(awk -v i="$i" '$2==i{print $3}' cap2.log) >diff2.txt ||
    { head diff2.txt; fail "canplayer of the gateway's recording: $i differs (recorded $(awk -v i="$i" '$2==i' all.log | wc -l), captured $(awk -v i="$i" '$2==i' cap2.log | wc -l))"; }
done
echo "ok: canplayer played the gateway's ${#files[@]} rotated files ($m frames) with every frame on the bus, in order"
result canplayer_record "frames $m/$m in ${#files[@]} rotated files"
