# The bus-level fault injector (tests/vcan/c/faultproxy.c) used by the fault cases does what it
# logs: 1000 frames from SA 0x80 on vcan2 with 30 % drops, 10 % duplicates, 10 % bit flips arrive on
# vcan1 as forwarded + duplicated = received and dropped + forwarded = sent, and its fault log
# agrees; frames from another SA are not forwarded (no loop between two opposite proxies).
. "$REPO/tests/vcan/lib.sh"
capture_start cap.log vcan1
listen "$VBIN/faultproxy" vcan2 vcan1 80 --drop 0.3 --dup 0.1 --flip 0.1 --seed 7 --log faults.log 2>proxy.err
px=$LAST_PID
cangen vcan2 -e -I 0CFF1080 -L 8 -D i -g 1 -n 1000
cangen vcan2 -e -I 0CFF2003 -L 8 -D i -g 1 -n 20
sleep 0.5
kill -TERM $px; wait $px
capture_stop
cat proxy.err
got=$(grep -c ' vcan1 0CFF1080#' cap.log || true)
other=$(grep -c ' vcan1 0CFF2003#' cap.log || true)
read -r fwd drop dup flip < <(sed -n 's/.*forwarded \([0-9]*\), dropped \([0-9]*\), duplicated \([0-9]*\), bit flips \([0-9]*\).*/\1 \2 \3 \4/p' proxy.err)
echo "received $got, forwarded $fwd, dropped $drop, duplicated $dup, flips $flip, other SA $other"
[ "$other" = 0 ] || fail "frames from SA 0x03 were forwarded"
[ $((fwd + drop)) = 1000 ] || fail "forwarded + dropped = $((fwd + drop)), sent 1000"
[ $((fwd + dup)) = "$got" ] || fail "forwarded + duplicated = $((fwd + dup)), received $got"
[ "$(grep -c ' drop ' faults.log)" = "$drop" ] && [ "$(grep -c ' dup ' faults.log)" = "$dup" ] &&
  [ "$(grep -c ' flip ' faults.log)" = "$flip" ] || fail "the fault log disagrees with the counts"
# about 30 % / 10 % / 10 % (binomial, n = 1000: 5 sigma is +-7 % / +-5 %)
[ "$drop" -gt 230 ] && [ "$drop" -lt 370 ] && [ "$dup" -gt 30 ] && [ "$dup" -lt 120 ] && [ "$flip" -gt 30 ] && [ "$flip" -lt 120 ] ||
  fail "fault rates far from the requested ones"
result faultproxy "drops $drop, dups $dup, flips $flip of 1000"
