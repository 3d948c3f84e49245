# Closed loop over real SocketCAN: `dogsync gateway` and `dogsync plant` on vcan0 (vehicle) and vcan1
# (gearbox) run the launch and two upshifts of scenarios/launch_two_upshifts.toml. Judged by an
# independent candump capture of both buses (tests/vcan/canlog.py, written from the contract):
# every frame known, right bus, DLC 8, counter +1 and checksum valid; each synchronization engaged,
# no tooth-on-tooth, exactly one load phase and one dog enable; SIGTERM: the safe frame on the bus
# within 50 ms, clean exit within 100 ms more than a reference process takes in the same run.
. "$REPO/tests/vcan/lib.sh"
need_dogsync gateway plant
capture_start cap.log vcan0 vcan1
RUST_LOG=info "${RT[@]}" "$DOGSYNC" gateway --config "$REPO/config/gateway.toml" >gateway.log 2>&1 &
gw=$!
wait_frame vcan1 0CFF2003 120 || { cat gateway.log; fail "the gateway sent no GW_CSB_CMD within 120 s"; }
t0=$(now_ms)
RUST_LOG=info "${RT[@]}" "$DOGSYNC" plant --config "$REPO/config/plant.toml" \
  --scenario "$REPO/scenarios/launch_two_upshifts.toml" >plant.log 2>&1 || { rc=$?; tail -20 plant.log; fail "plant exited $rc"; }
echo "plant ran $(( $(now_ms) - t0 )) ms"
kill -0 $gw 2>/dev/null || { tail -20 gateway.log; fail "the gateway died during the scenario"; }
# reference: the same SIGTERM -> exit -> wait on a process that does nothing at its exit, started the
# same way, so the limit is on the gateway's shutdown, not on the emulated guest's process handling
"${RT[@]}" sleep 60 >ref.log 2>&1 &
ref=$!
sleep 0.5
t_ref=$(now_ms); kill -TERM $ref; wait $ref 2>/dev/null || true
ref_ms=$(( $(now_ms) - t_ref ))
t_term_us=${EPOCHREALTIME/[.,]/}
t_term=$(( t_term_us / 1000 ))
kill -TERM $gw
rc=0; wait $gw || rc=$?
exit_ms=$(( $(now_ms) - t_term ))
sleep 0.2
capture_stop
tail -5 gateway.log
[ $rc = 0 ] || fail "gateway exit status $rc after SIGTERM"
# the safe frame on the bus: the capture's last GW_CSB_CMD, after SIGTERM (same clock)
safe_ms=$(grep ' vcan1 0CFF2003#' cap.log | tail -1 | tr -d '()' | awk -v t="$t_term_us" '{printf "%.1f", ($1 * 1e6 - t) / 1000}')
result sigterm_exit_ms "$exit_ms (reference process $ref_ms); safe frame ${safe_ms} ms after SIGTERM"
awk -v s="$safe_ms" 'BEGIN{exit !(s <= 50)}' || fail "the last (safe) GW_CSB_CMD came $safe_ms ms after SIGTERM (limit 50)"
[ "$exit_ms" -le $(( 100 + ref_ms )) ] || fail "gateway took $exit_ms ms to exit after SIGTERM (limit 100 + the reference process's $ref_ms)"
# the last GW_CSB_CMD on the bus is the safe one
last=$(grep ' vcan1 0CFF2003#' cap.log | tail -1 | cut -d'#' -f2)
[ "${last:0:2}" = 00 ] && [ $(( 0x${last:2:2} & 3 )) = 0 ] || fail "last GW_CSB_CMD $last is not exhaust + enable off"
$CANLOG check cap.log | tee check.json || fail "capture check failed"
$CANLOG shifts cap.log --expect 1,3,5 | tee shifts.json || fail "closed-loop shifts failed"
# the project's own decoder over the same capture: nothing unknown/bad, and the same values
"$DOGSYNC" decode cap.log --csv --check -o decoded.csv 2>decode.err || { cat decode.err; fail "dogsync decode failed"; }
summary=$(sed 's/\x1b\[[0-9;]*m//g' decode.err | grep 'Decoded the log')
echo "$summary"
for k in unknown not_data wrong_length bad_checksum repeated_counter malformed_lines; do
  echo "$summary" | grep -q " $k=0" || fail "dogsync decode of the capture: $k is not 0"
done
$CANLOG compare cap.log decoded.csv | tee compare.json || fail "dogsync decode and the contract checker disagree"
result frames "$(cat check.json)"
result decode_agreement "$(cat compare.json)"
result shifts "$(cat shifts.json)"
