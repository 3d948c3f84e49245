# Frames round-trip through the project's SocketCAN Bus (dogsync::can::bus::SocketCanBus, via
# examples/vcan_bus.rs): a mixed list (11- and 29-bit ids, DLC 0..8, remote frames, contract frames)
# is sent by the Bus on vcan0 (half of it by can-utils' cansend instead), forwarded by a Bus echo to
# vcan1 and received by a third Bus on vcan1. An independent candump capture of both interfaces must
# show exactly the list on each, and the Bus receiver must report the same frames with the same
# kernel timestamps as candump.
. "$REPO/tests/vcan/lib.sh"
VB=$TARGET/release/examples/vcan_bus
[ -x "$VB" ] || skip "examples/vcan_bus not built"
cat >frames.txt <<'F'
0CFF1080#A00F0000E01F0005
0CF00400#FF7D7D803E00FFFF
18FEF100#FF0000FFFFFFFFFF
0C010305#FFFF7EFFFFFFFFFF
18EEFF03#0300500003030080
123#
7FF#01
000#0102
456#010203
1FFFFFFF#01020304
00000000#0102030405
18FF2103#010203040506
0CFF2003#01020304050607
0CFF1180#0102030405060708
321#R
12345678#R
F
n=$(wc -l <frames.txt)
capture_start cap.log vcan0 vcan1
"$VB" recv vcan1 "$n" >bus_recv.log 2>recv.err &
recv=$!
"$VB" echo vcan0 vcan1 2>echo.err &
echo=$!
wait_listening
head -8 frames.txt | sed "s/^/(1700000000.000000) vcan0 /" >first.txt
"$VB" send vcan0 first.txt
tail -n +9 frames.txt | while read -r f; do cansend vcan0 "$f"; done
for _ in $(seq 50); do [ "$(wc -l <bus_recv.log)" -ge "$n" ] && break; sleep 0.1; done
kill -TERM $echo; wait $echo || fail "the Bus echo exited with $? on SIGTERM"
cat echo.err
wait $recv || { cat recv.err; fail "the Bus receiver failed"; }
capture_stop
on() { awk -v i="$1" '$2==i{print $3}' cap.log; }
diff <(on vcan0) frames.txt || fail "candump on vcan0 differs from what was sent"
diff <(on vcan1) frames.txt || fail "candump on vcan1 (after the Bus echo) differs from what was sent"
diff <(grep ' vcan1 ' cap.log) bus_recv.log || fail "the Bus receiver's frames/timestamps differ from candump's"
grep -q "forwarded $n frames" echo.err || fail "echo reports a different count"
echo "ok: $n frames round-tripped (Bus send, cansend -> Bus echo -> Bus recv), timestamps equal candump's"
result socketcan_bus_frames "$n"
