# Frame-in -> frame-out latency, side by side in the same VM: TC1 frames (gear 1) sent on vcan0 at
# 200 Hz are forwarded to vcan1 by (a) a minimal C SocketCAN read->write loop (tests/vcan/c/echo.c),
# (b) the project's SocketCAN Bus in a tokio loop (`dogsync cansock-echo forward`), (c) `dogsync gateway`,
# which forwards TC1 from the vehicle bus to the gearbox bus as it arrives. Timed from an independent
# candump capture of both interfaces (kernel timestamps). Under the VM's software CPU emulation the
# absolute figures are far above native ones; the ratio is what compares.
# VCAN_LAT_VARIANTS="tokio tokio-nots tokio-io tokio-multi blocking" also measures the other
# `cansock-echo forward --variant` loops (where a tokio forwarder's latency goes); default: tokio.
. "$REPO/tests/vcan/lib.sh"
N=${VCAN_LAT_FRAMES:-400}
measure() { # NAME CMD...: start CMD, send N TC1 frames, stop it, print the latency JSON
  local name=$1; shift
  listen "$@" >"$name.out" 2>&1
  local pid=$LAST_PID
  if [ "$name" = gateway ]; then
    wait_frame vcan1 0CFF2003 120 || { cat "$name.out"; fail "the gateway sent nothing within 120 s"; }
  fi
  capture_start "$name.cap" vcan0 vcan1
  cangen vcan0 -e -I 0C010305 -L 8 -D FFFF7EFFFFFFFFFF -g 5 -n "$N"
  sleep 0.3
  capture_stop
  kill -TERM $pid; wait $pid || true
  $CANLOG latency "$name.cap" --in vcan0:0C010305 --out vcan1:0C010305 --min-pairs "$N" >"$name.json" ||
    { cat "$name.json"; tail "$name.out"; fail "$name did not forward every frame"; }
  result "${name}_latency" "$(cat "$name.json")"
}
measure c_echo "$VBIN/echo" vcan0 vcan1 0C010305
if "$DOGSYNC" cansock-echo --help >/dev/null 2>&1; then
  for v in ${VCAN_LAT_VARIANTS:-tokio}; do
    name=bus_echo; [ "$v" = tokio ] || name=bus_echo_${v//-/_}
    measure $name "$DOGSYNC" cansock-echo forward vcan0 vcan1 --id 0C010305 --variant "$v"
  done
fi
if "$DOGSYNC" gateway --help >/dev/null 2>&1; then
  measure gateway "$DOGSYNC" gateway --config "$REPO/config/gateway.toml"
  python3 - <<'PY'
import json
c, g = (json.load(open(f + ".json")) for f in ("c_echo", "gateway"))
r = g["p50_us"] / c["p50_us"]
print(f"RESULT latency_ratio_p50 gateway/c_echo = {r:.2f} (target <= 1.5); p99 {g['p99_us'] / c['p99_us']:.2f}")
PY
else
  echo "RESULT gateway_latency not measured: dogsync gateway does not exist yet"
fi
