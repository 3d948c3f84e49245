#!/bin/bash
# Runs inside the VM, chrooted into the host's (read-only) root. Brings up vcan0/vcan1 (and vcan2, the
# plant side of a fault proxy) and runs the
# cases named in $RUN/env.sh, writing `PASS|FAIL|SKIP name` lines to $RUN/results.
set -u
. "$RUN/env.sh"
export REPO TARGET RUN VBIN
export DOGSYNC=$TARGET/release/dogsync
cd "$REPO"
results=$RUN/results
vcan_up() {
  for i in vcan0 vcan1 vcan2; do
    ip link del dev $i 2>/dev/null
    ip link add dev $i type vcan && ip link set up $i || return 1
  done
}
if ! vcan_up; then
  echo "FAIL setup (vcan interfaces)" >>"$results"
fi
# Each case runs in a scratch dir on the guest's tmpfs, copied to the results share afterwards:
# every write to the 9p share is a synchronous round trip to qemu's main thread, which stalls a
# 10 ms daemon loop that logs (or a capture) for milliseconds under the emulated CPU.
for c in $CASES; do
  export CASE_DIR=/tmp/vcan-cases/$c
  mkdir -p "$CASE_DIR" "$RUN/cases"
  start=$(date +%s%N)
  (cd "$CASE_DIR" && timeout -k 5 "${VCAN_CASE_TIMEOUT:-240}" bash "$REPO/tests/vcan/cases/$c.sh") >"/tmp/vcan-cases/$c.log" 2>&1
  rc=$?
  cp -r "$CASE_DIR" "$RUN/cases/" && cp "/tmp/vcan-cases/$c.log" "$RUN/cases/$c.log" && rm -rf "$CASE_DIR"
  dur=$(( ($(date +%s%N) - start) / 1000000 ))
  case $rc in
    0) r=PASS;; 77) r=SKIP;; 124) r=FAIL-timeout;; *) r=FAIL;;
  esac
  echo "$r $c $rc ${dur}ms" >>"$results"
  echo "guest: $r $c (rc $rc, ${dur}ms)"
  # leave a clean bus for the next case
  cangw -F >/dev/null 2>&1
  jobs -p | xargs -r kill 2>/dev/null
  vcan_up >/dev/null 2>&1
done
echo DONE >>"$results"
sync
