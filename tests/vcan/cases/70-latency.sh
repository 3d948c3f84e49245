# Frame-in -> frame-out latency, side by side in the same VM: TC1 frames (gear 1) sent on vcan0 every
# 30 ms (the gateway forwards at most one TC1 per 25 ms after two in a row) are forwarded to vcan1 by (a) a minimal C SocketCAN read->write loop (tests/vcan/c/echo.c),
# (b) the project's SocketCAN Bus in a tokio loop (`dogsync cansock-echo forward`), (c) `dogsync gateway`,
# which forwards TC1 from the vehicle bus to the gearbox bus as it arrives, on its TC1 fast path (a
# dedicated thread with blocking sockets; VCAN_LAT_IN_LOOP=1 also measures `gateway --tc1-in-loop`, the
# forwarding in the tokio cycle loop, as `gateway_in_loop`). Timed from an independent
# candump capture of both interfaces (kernel timestamps). Under the VM's software CPU emulation the
# absolute figures are far above native ones; the ratio is what compares.
# The forwarders are measured in VCAN_LAT_ROUNDS rounds (default 2), interleaved (C, Bus, gateway,
# C, ...), so that host load drifting during the run hits all of them alike; the ratio is the median
# of the rounds' p50 ratios. Target: gateway p50 <= 1.5x the C loop's.
# VCAN_LAT_VARIANTS="tokio tokio-nots tokio-io tokio-multi blocking" also measures the other
# `cansock-echo forward --variant` loops (where a tokio forwarder's latency goes); default: tokio.
# A benchmark: it prints the figures and the ratio; VCAN_LAT_STRICT=1 makes a miss of the 1.5x target fail
# the case (default 0: a speed goal is measured, not a pass/fail gate of CI — on the emulated CPU the
# median ratio moved between 1.00 and 1.43 over five runs with the TC1 fast path, 1.43 on an idle host).
. "$REPO/tests/vcan/lib.sh"
N=${VCAN_LAT_FRAMES:-250}
ROUNDS=${VCAN_LAT_ROUNDS:-2}
measure() { # NAME CMD...: start CMD, send N TC1 frames, stop it, write NAME.json
  local name=$1; shift
  listen "$@" >"$name.out" 2>&1
  local pid=$LAST_PID
  if [[ $name == gateway* ]]; then   # gateway, gateway_in_loop
    wait_frame vcan1 0CFF2003 120 || { cat "$name.out"; fail "the gateway sent nothing within 120 s"; }
    sleep 0.5   # past the address claim
  fi
  capture_start "$name.cap" vcan0 vcan1
  cangen vcan0 -e -I 0C010305 -L 8 -D FFFF7EFFFFFFFFFF -g 30 -n "$N"
  sleep 0.3
  capture_stop
  kill -TERM $pid; wait $pid || true
  $CANLOG latency "$name.cap" --in vcan0:0C010305 --out vcan1:0C010305 --min-pairs "$N" >"$name.json" ||
    { cat "$name.json"; tail "$name.out"; fail "$name did not forward every frame"; }
  echo "$name $(cat "$name.json")"
}
have_echo=0; "$DOGSYNC" cansock-echo --help >/dev/null 2>&1 && have_echo=1
have_gw=0; "$DOGSYNC" gateway --help >/dev/null 2>&1 && have_gw=1
names="c_echo"
for r in $(seq "$ROUNDS"); do
  measure "c_echo.$r" "$VBIN/echo" vcan0 vcan1 0C010305
  if [ $have_echo = 1 ]; then
    for v in ${VCAN_LAT_VARIANTS:-tokio}; do
      name=bus_echo; [ "$v" = tokio ] || name=bus_echo_${v//-/_}
      [ $r = 1 ] && names="$names $name"
      measure "$name.$r" "$DOGSYNC" cansock-echo forward vcan0 vcan1 --id 0C010305 --variant "$v"
    done
  fi
  if [ $have_gw = 1 ]; then
    [ $r = 1 ] && names="$names gateway"
    measure "gateway.$r" "$DOGSYNC" gateway --config "$REPO/config/gateway.toml"
    if [ "${VCAN_LAT_IN_LOOP:-0}" = 1 ]; then
      [ $r = 1 ] && names="$names gateway_in_loop"
      measure "gateway_in_loop.$r" "$DOGSYNC" gateway --config "$REPO/config/gateway.toml" --tc1-in-loop
    fi
  fi
done
[ $have_gw = 1 ] || echo "RESULT gateway_latency not measured: dogsync gateway does not exist yet"
python3 - "$ROUNDS" $names <<'PY'
import json, os, statistics, sys
rounds, names = int(sys.argv[1]), sys.argv[2:]
res = {n: [json.load(open(f"{n}.{r}.json")) for r in range(1, rounds + 1)] for n in names}
for n in names:
    p50 = [x["p50_us"] for x in res[n]]
    p99 = [x["p99_us"] for x in res[n]]
    print(f"RESULT {n}_latency p50_us {statistics.median(p50):.1f} (rounds {p50}), p99_us {statistics.median(p99):.1f}, "
          f"pairs {sum(x['pairs'] for x in res[n])}")
strict = os.environ.get("VCAN_LAT_STRICT", "0") == "1"
bad = False
for n in names[1:]:
    ratios = [b["p50_us"] / c["p50_us"] for b, c in zip(res[n], res["c_echo"])]
    r = statistics.median(ratios)
    tgt = " (target <= 1.5)" if n == "gateway" else ""
    print(f"RESULT latency_ratio_p50 {n}/c_echo = {r:.2f}{tgt}; per round {[round(x, 2) for x in ratios]}")
    if n == "gateway" and r > 1.5:
        print(f"gateway p50 latency {r:.2f}x the C loop's: misses the 1.5x target" + ("" if strict else " (reported only: VCAN_LAT_STRICT=0)"))
        bad = strict
sys.exit(1 if bad else 0)
PY
