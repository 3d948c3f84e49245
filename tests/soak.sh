#!/usr/bin/env bash
# Soak: gateway + plant over real SocketCAN (vcan, in the qemu VM of tests/vcan/run.sh) for N
# minutes with the vehicle bus at 80 % load (see tests/vcan/cases/90-soak.sh for what is checked
# and how the load is defined). CI runs the same case for 75 s as part of tests/vcan/run.sh.
#   tests/soak.sh                 # 10 minutes
#   tests/soak.sh --minutes 60    # one hour (the VM and case timeouts follow)
# Extra knobs (environment): VCAN_SOAK_PATTERN, VCAN_SOAK_STEP_S, VCAN_SOAK_MAX_GAP_MS, VCAN_SOAK_RSS_KB.
set -euo pipefail
cd "$(dirname "$0")/.."
minutes=10
while [ $# -gt 0 ]; do
  case $1 in
    --minutes) minutes=${2:?--minutes needs a number}; shift 2;;
    --minutes=*) minutes=${1#*=}; shift;;
    -h|--help) sed -n '2,9p' "$0"; exit 0;;
    *) echo "soak.sh: unknown argument $1 (usage: tests/soak.sh [--minutes N])" >&2; exit 2;;
  esac
done
[[ $minutes =~ ^[0-9]+([.][0-9]+)?$ ]] && awk -v m="$minutes" 'BEGIN{exit !(m > 0)}' ||
  { echo "soak.sh: --minutes $minutes is not a positive number" >&2; exit 2; }
s=$(awk -v m="$minutes" 'BEGIN{printf "%d", m * 60}')
export VCAN_SOAK_S=$s
export VCAN_CASE_TIMEOUT=$((s + 600))
export VCAN_TIMEOUT=$((s + 900))
export VCAN_CASES=90-soak
exec tests/vcan/run.sh
