# A contract frame (GBX_SENSORS example of can-interface.md, 29-bit id) sent with cansend on each
# vcan interface comes back byte-exact from candump, with only that interface seeing it.
. "$REPO/tests/vcan/lib.sh"
frame=0CFF1080#A00F0000E01F00A5
for i in vcan0 vcan1; do
  other=$([ $i = vcan0 ] && echo vcan1 || echo vcan0)
  listen candump -L -n 1 -T 60000 $i >$i.log
  a=$LAST_PID
  capture_start $other.leak $other
  cansend $i $frame
  wait $a || true
  capture_stop
  got=$(awk '{print $2, $3}' $i.log)
  [ "$got" = "$i $frame" ] || fail "on $i expected '$i $frame', got '$got'"
  [ ! -s $other.leak ] || fail "frame sent on $i appeared on $other: $(cat $other.leak)"
  echo "ok: $i round-trips $frame"
done
