#!/bin/busybox sh
# PID 1 of the arm64 VM (tests/arm64/vm.sh copies it into the initramfs as /init).
# Everything the guest runs is in the initramfs (busybox, the aarch64 dogsync build and its shared
# libraries, candump, the configuration); the only share is /results (virtio-9p, written back once at
# the end: a write to 9p is a synchronous round trip to qemu, which would stall a 10 ms loop).
# The closed loop is the one of tests/vcan/cases/60-closed-loop.sh: gateway on vcan0/vcan1, plant
# running scenarios/launch_two_upshifts.toml, an independent candump capture of both buses, SIGTERM.
/bin/busybox --install -s /bin
export PATH=/bin
up() { cut -d' ' -f1 /proc/uptime; }
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev
mount -t tmpfs tmp /tmp
echo "init: userspace at $(up) s"
for m in $(cat /modules.order); do
  insmod /lib/modules/$m.ko || echo "init: insmod $m failed"
done
mount -t 9p -o trans=virtio,version=9p2000.L,msize=512000 results /results || echo "init: mounting the results share failed"
. /results/env.sh
ok=1
for i in vcan0 vcan1; do
  { ip link add dev $i type vcan && ip link set up $i; } || { echo "init: vcan $i failed"; ok=0; }
done
[ $ok = 1 ] && echo "init: VCAN-UP at $(up) s"
echo "vcan_up_s $(up)" >/results/guest-times
echo "nproc $(nproc)" >>/results/guest-times

RT=""
[ -n "$RT_PRIO" ] && RT="rt fifo $RT_PRIO"
D=/tmp/case
mkdir -p $D
cd $D
log() { echo "guest: $*"; echo "$*" >>$D/guest.log; }
# wait until a frame with that 29-bit id appears (candump -T exits 0 on timeout: look at its output)
wait_frame() { [ -n "$(candump -L -n 1 -T $(( $3 * 1000 )) "$1,$2:1FFFFFFF")" ]; }
receivers() { cat /proc/net/can/rcvlist_* 2>/dev/null | grep -c ' raw$'; }
closed_loop() {
  [ $ok = 1 ] || { log "FAIL no vcan"; return 1; }
  n0=$(receivers)
  candump -L -r 8388608 vcan0 vcan1 >cap.log &
  cap=$!
  i=0; while [ "$(receivers)" -le "$n0" ] && [ $i -lt 200 ]; do sleep 0.05; i=$((i+1)); done
  log "capture bound after $(up) s"
  t_gw=$(rt now)
  RUST_LOG=info $RT /bin/dogsync gateway --config /repo/config/gateway.toml >gateway.log 2>&1 &
  gw=$!
  if ! wait_frame vcan1 0CFF2003 "$GW_WAIT_S"; then
    log "FAIL the gateway sent no GW_CSB_CMD within $GW_WAIT_S s"; kill $cap; return 1
  fi
  t0=$(rt now)
  log "gateway_first_cmd_ms $(( (t0 - t_gw) / 1000 ))"
  rc=0
  RUST_LOG=info $RT /bin/dogsync plant --config /repo/config/plant.toml \
    --scenario /repo/scenarios/launch_two_upshifts.toml >plant.log 2>&1 || rc=$?
  t1=$(rt now)
  log "plant_ran_ms $(( (t1 - t0) / 1000 )) (exit $rc)"
  kill -0 $gw 2>/dev/null || { log "FAIL the gateway died during the scenario"; kill $cap; return 1; }
  # reference: SIGTERM -> exit -> wait on a process that does nothing at its exit, started the same way
  $RT sleep 60 &
  ref=$!
  sleep 0.5
  tr0=$(rt term $ref); wait $ref; tr1=$(rt now)
  log "ref_exit_ms $(( (tr1 - tr0) / 1000 ))"
  tt=$(rt term $gw)
  grc=0; wait $gw || grc=$?
  te=$(rt now)
  log "sigterm_us $tt"
  log "gateway_exit_ms $(( (te - tt) / 1000 )) (exit $grc)"
  # candump may still be reading queued frames: wait until the file has not grown for 1 s
  last=-1; quiet=0; i=0
  while [ $i -lt 60 ]; do
    s=$(stat -c %s cap.log)
    if [ "$s" = "$last" ]; then quiet=$((quiet+1)); [ $quiet -ge 2 ] && break; else quiet=0; fi
    last=$s; sleep 0.5; i=$((i+1))
  done
  kill -INT $cap; wait $cap
  log "capture_lines $(wc -l <cap.log)"
  # the project's own decoder (the aarch64 build) over the same capture
  td=$(rt now)
  /bin/dogsync decode cap.log --csv --check -o decoded.csv 2>decode.err; drc=$?
  log "decode_ms $(( ($(rt now) - td) / 1000 )) (exit $drc)"
  return 0
}
closed_loop; echo "loop_rc $?" >>/results/guest-times
echo "done_s $(up)" >>/results/guest-times
cp -r $D /results/
sync
echo "init: DONE at $(up) s"
poweroff -f
