# Peer figure for the gateway's frame-in -> frame-out latency: a minimal C SocketCAN read->write loop
# (tests/vcan/c/echo.c) forwarding TC1 from vcan0 to vcan1, timed from an independent candump
# capture of both interfaces (kernel receive timestamps).
. "$REPO/tests/vcan/lib.sh"
"$VBIN/echo" vcan0 vcan1 0C010305 &
candump -L vcan0 vcan1 >cap.log &
wait_listening
cangen vcan0 -e -I 0C010305 -L 8 -D FFFF7EFFFFFFFFFF -g 5 -n 400
sleep 0.3
cleanup_jobs
python3 "$REPO/tests/vcan/canlog.py" latency cap.log --in vcan0:0C010305 --out vcan1:0C010305 --min-pairs 400 | tee lat.json
result c_echo_latency "$(cat lat.json)"
