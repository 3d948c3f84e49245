#!/usr/bin/env bash
# arm64 closed loop in a full system VM: qemu-system-aarch64 (-M virt -cpu cortex-a57, software
# emulation: TCG on an x86_64 host) boots Debian bookworm's arm64 kernel (linux-image-arm64) with a
# busybox initramfs that holds the aarch64 release build of dogsync, its shared libraries, candump and
# the configuration. Inside: can, can_raw and vcan loaded, vcan0 (vehicle) and vcan1 (gearbox) up,
# then the closed loop of tests/vcan/cases/60-closed-loop.sh (tests/arm64/vm-init.sh): gateway and
# plant running scenarios/launch_two_upshifts.toml, an independent candump capture of both buses,
# SIGTERM, and `dogsync decode` of the capture. The results come back over a virtio-9p share (copied
# there once at the end) and are judged on the host with tests/vcan/canlog.py, as the x86_64 case
# does: frames (counter, checksum, DLC, bus), shifts 1,3,5 engaged, decode agreement, safe frame after
# SIGTERM. Prints RESULT lines with the timings (boot to vcan up, gateway start, the cycle statistics
# of the gateway's run summary) and `arm64vm: N passed, M failed`.
#
# Installs what it needs on Debian (root): qemu-system-arm, cpio, python3, gcc-aarch64-linux-gnu,
# libc6-dev-arm64-cross, the rustup target; the arm64 packages (linux-image-arm64's kernel,
# busybox-static, can-utils) are downloaded with apt-get through a private arm64 apt state in the
# cache (the host's dpkg architectures are left alone). Where one cannot be had: one line, exit 77.
# Env: ARM64VM_DOGSYNC=PATH uses that aarch64 build instead of building; ARM64VM_TIMEOUT (s, default
# 600) bounds the VM; ARM64VM_GW_WAIT_S (default 240) bounds the wait for the gateway's first GW_CSB_CMD;
# ARM64VM_MEM_MB (default 1024); ARM64VM_SMP (default 2); ARM64VM_CPU (default
# cortex-a57); ARM64VM_RT_PRIO (default 40, as the systemd unit; empty: no real-time priority);
# ARM64VM_NICE (default -10 as root; empty: unchanged); ARM64VM_LOCK (a file; default none): the VM
# runs under `flock` on it, so that machines running several VM jobs run one system VM at a time.
set -euo pipefail
cd "$(dirname "$0")/../.."
REPO=$(pwd -P)
T=aarch64-unknown-linux-gnu
TARGET=${CARGO_TARGET_DIR:-target}
TARGET=$(mkdir -p "$TARGET" && cd "$TARGET" && pwd -P)
CACHE=${ARM64VM_CACHE:-/var/cache/dogsync-arm64vm}
WORK=$TARGET/arm64vm
RUN=$WORK/run
t0=$(date +%s)
log() { echo "arm64vm: $*"; }
skip() { echo "arm64vm: skipped: $*"; exit 77; }

# ---- install --------------------------------------------------------------------------------------
need=()
command -v qemu-system-aarch64 >/dev/null || need+=(qemu-system-arm)
command -v cpio >/dev/null || need+=(cpio)
[ -x /usr/bin/python3 ] || need+=(python3)
command -v aarch64-linux-gnu-gcc >/dev/null || need+=(gcc-aarch64-linux-gnu)
[ -e /usr/aarch64-linux-gnu/lib/libc.a ] || need+=(libc6-dev-arm64-cross)
if [ ${#need[@]} -gt 0 ]; then
  log "installing ${need[*]}"
  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null; } \
    || skip "cannot install ${need[*]} (apt-get failed)"
fi
# arm64 packages through a private apt state (architecture arm64, the host's sources)
A=$CACHE/apt
mkdir -p "$A"/{lists/partial,archives/partial,sources} "$CACHE/debs"
cat >"$A/apt.conf" <<EOF
APT::Architecture "arm64";
APT::Architectures { "arm64"; };
Dir::State "$A";
Dir::State::Lists "$A/lists";
Dir::State::status "$A/status";
Dir::Cache "$A";
Dir::Cache::archives "$A/archives";
Dir::Etc::SourceList "/etc/apt/sources.list";
Dir::Etc::SourceParts "/etc/apt/sources.list.d";
Dir::Etc::Preferences "/dev/null";
Dir::Etc::PreferencesParts "$A/sources";
EOF
touch "$A/status"
aptc() { APT_CONFIG=$A/apt.conf "$@"; }
debs=("$CACHE"/debs/linux-image-*-arm64_*.deb "$CACHE"/debs/busybox-static_*_arm64.deb "$CACHE"/debs/can-utils_*_arm64.deb)
if ! ls "${debs[@]}" >/dev/null 2>&1; then
  log "downloading the arm64 kernel, busybox-static and can-utils"
  aptc apt-get update -qq 2>/dev/null || skip "apt-get update for arm64 failed"
  kpkg=$(aptc apt-cache depends linux-image-arm64 2>/dev/null | awk '/Depends: linux-image-/{print $2; exit}')
  [ -n "$kpkg" ] || skip "cannot resolve the arm64 kernel package from linux-image-arm64"
  (cd "$CACHE/debs" && aptc apt-get download -q "$kpkg" busybox-static can-utils 2>&1 | grep -v -e unsandboxed -e '^W:' || true)
  ls "${debs[@]}" >/dev/null 2>&1 || skip "cannot download $kpkg busybox-static can-utils (arm64)"
fi
unpack() { # DEB -> directory (once)
  local d=$CACHE/x/$(basename "$1" .deb)
  if [ ! -f "$d/.unpacked" ]; then rm -rf "$d"; mkdir -p "$d"; dpkg-deb -x "$1" "$d"; touch "$d/.unpacked"; fi
  echo "$d"
}
kroot=$(unpack "$(ls "$CACHE"/debs/linux-image-*-arm64_*.deb | sort -V | tail -1)")
bbroot=$(unpack "$(ls "$CACHE"/debs/busybox-static_*_arm64.deb | tail -1)")
curoot=$(unpack "$(ls "$CACHE"/debs/can-utils_*_arm64.deb | tail -1)")
kver=$(ls "$kroot/lib/modules" | head -1)
vmlinuz=$kroot/boot/vmlinuz-$kver
moddir=$kroot/lib/modules/$kver

# ---- build ----------------------------------------------------------------------------------------
mkdir -p "$WORK"
if [ -n "${ARM64VM_DOGSYNC:-}" ]; then
  bin=$ARM64VM_DOGSYNC
else
  if ! rustup target list --installed 2>/dev/null | grep -qx $T; then
    rustup target add $T >/dev/null 2>&1 || skip "cannot install the Rust target $T (rustup target add failed)"
  fi
  tb=$(date +%s)
  log "building (cargo build --release --target $T --bin dogsync)"
  cargo build --release --quiet --target $T --bin dogsync
  log "built in $(( $(date +%s) - tb )) s"
  bin=$TARGET/$T/release/dogsync
fi
[ -x "$bin" ] || { echo "arm64vm: no aarch64 dogsync at $bin"; echo "arm64vm: 0 passed, 1 failed"; exit 1; }

# ---- initramfs ------------------------------------------------------------------------------------
. tests/vcan/kmod.sh
kmod_resolve "$moddir" virtio_pci 9p 9pnet_virtio can can_raw vcan
ird=$WORK/initramfs
rm -rf "$ird"; mkdir -p "$ird"/{bin,proc,sys,dev,tmp,results,lib/modules,lib/aarch64-linux-gnu,repo}
cp "$bbroot/bin/busybox" "$ird/bin/busybox"
aarch64-linux-gnu-strip -o "$ird/bin/dogsync" "$bin"
cp "$curoot/usr/bin/candump" "$ird/bin/"
aarch64-linux-gnu-gcc -O2 -static -Wall -Werror -o "$ird/bin/rt" tests/arm64/rt.c
L=/usr/aarch64-linux-gnu/lib
cp -L "$L/ld-linux-aarch64.so.1" "$ird/lib/"
for l in libc.so.6 libm.so.6 libgcc_s.so.1; do cp -L "$L/$l" "$ird/lib/aarch64-linux-gnu/"; done
ln -s lib "$ird/lib64"
# every shared library the binaries ask for must be there
for b in "$ird/bin/dogsync" "$ird/bin/candump"; do
  for l in $(aarch64-linux-gnu-readelf -d "$b" | sed -n 's/.*NEEDED.*\[\(.*\)\]/\1/p'); do
    [ -e "$ird/lib/$l" ] || [ -e "$ird/lib/aarch64-linux-gnu/$l" ] || { echo "arm64vm: $(basename "$b") needs $l"; exit 1; }
  done
done
cp -r config dbc scenarios "$ird/repo/"
kmod_install "$ird"
cp tests/arm64/vm-init.sh "$ird/init"; chmod +x "$ird/init"
log "initramfs built $(( $(date +%s) - t0 )) s after the start"
(cd "$ird" && find . | cpio -o -H newc --quiet) | gzip -1 >"$WORK/initramfs.cpio.gz"
log "initramfs $(( $(stat -c %s "$WORK/initramfs.cpio.gz") / 1024 )) KiB (dogsync $(( $(stat -c %s "$ird/bin/dogsync") / 1024 )) KiB stripped)"

# ---- run ------------------------------------------------------------------------------------------
rm -rf "$RUN"; mkdir -p "$RUN"
cat >"$RUN/env.sh" <<ENV
RT_PRIO='${ARM64VM_RT_PRIO-40}'
GW_WAIT_S='${ARM64VM_GW_WAIT_S:-240}'
ENV
qemu=(qemu-system-aarch64 -nodefaults -no-user-config -M virt -cpu "${ARM64VM_CPU:-cortex-a57}"
  -accel tcg,thread=multi -m "${ARM64VM_MEM_MB:-1024}" -smp "${ARM64VM_SMP:-2}" -display none -no-reboot
  -serial "file:$RUN/console.log"
  -kernel "$vmlinuz" -initrd "$WORK/initramfs.cpio.gz"
  -append "console=ttyAMA0 quiet loglevel=3 panic=-1"
  -fsdev local,id=results,path="$RUN",security_model=none
  -device virtio-9p-pci,fsdev=results,mount_tag=results)
lock=${ARM64VM_LOCK:-}
wrap=(timeout "${ARM64VM_TIMEOUT:-600}")
[ -n "$lock" ] && wrap=(flock "$lock" "${wrap[@]}")
[ "$(id -u)" = 0 ] && ARM64VM_NICE=${ARM64VM_NICE--10}
[ -n "${ARM64VM_NICE:-}" ] && wrap=(nice -n "$ARM64VM_NICE" "${wrap[@]}")
log "booting $kver ($(basename "$vmlinuz")) on qemu-system-aarch64 -M virt -cpu ${ARM64VM_CPU:-cortex-a57} -smp ${ARM64VM_SMP:-2}, TCG; modules: ${kmod_order[*]}${lock:+; waiting for $lock}"
log "host: $(nproc) cores, load average $(cut -d' ' -f1-3 /proc/loadavg)"
set +e
tl=$(date +%s.%N)
# the VM in its own session: the kernel's autogroup then takes the nice value as the group's
setsid "${wrap[@]}" "${qemu[@]}" &
qpid=$!
sleep 0.2
[ -n "${ARM64VM_NICE:-}" ] && [ -w /proc/$qpid/autogroup ] && echo "$ARM64VM_NICE" >/proc/$qpid/autogroup 2>/dev/null
# host-side time from qemu's start (it creates the console file; it starts once the lock is held)
# to the guest's "vcan up" line
tq=""; tv=""
while kill -0 $qpid 2>/dev/null; do
  [ -z "$tq" ] && [ -e "$RUN/console.log" ] && tq=$(date +%s.%N)
  if [ -n "$tq" ] && [ -z "$tv" ] && grep -q 'VCAN-UP' "$RUN/console.log" 2>/dev/null; then tv=$(date +%s.%N); fi
  sleep 0.1
done
wait $qpid; qrc=$?
set -e
te=$(date +%s.%N)
vm_s=$( [ -n "$tq" ] && awk -v a="$tq" -v b="$te" 'BEGIN{printf "%.1f", b-a}' || echo "?")
log "VM ran $vm_s s (exit $qrc)$([ -n "$tq" ] && awk -v a="$tl" -v b="$tq" 'BEGIN{printf "; %.1f s waiting for the lock", b-a}')"

# ---- judge ----------------------------------------------------------------------------------------
pass=0; fail=0
ok() { pass=$((pass+1)); echo "PASS $*"; }
bad() { fail=$((fail+1)); echo "FAIL $*"; }
result() { echo "RESULT $*"; }
gval() { awk -v k="$1" '$1==k{print $2}' "$RUN/guest-times" 2>/dev/null | tail -1; }
C=$RUN/case
CANLOG="python3 $REPO/tests/vcan/canlog.py"
if [ -n "$tv" ]; then
  ok "boot to vcan up"
  result boot_to_vcan_up_s "$(awk -v a="$tq" -v b="$tv" 'BEGIN{printf "%.1f", b-a}') (host wall clock from qemu start; guest uptime $(gval vcan_up_s) s; $(gval nproc) vCPUs)"
else
  bad "boot to vcan up"; tail -40 "$RUN/console.log" 2>/dev/null | sed 's/^/    | /'
fi
if [ "$(gval loop_rc)" = 0 ] && [ -s "$C/cap.log" ]; then
  gl() { sed -n "s/^$1 //p" "$C/guest.log" | tail -1; }
  result gateway_first_cmd_ms "$(gl gateway_first_cmd_ms) (gateway start to its first GW_CSB_CMD, look-up tables generated at start-up)"
  result plant_ran_ms "$(gl plant_ran_ms)"
  psum=$(sed 's/\x1b\[[0-9;]*m//g' "$C/plant.log" | grep 'Plant stopped' | tail -1 | sed 's/.*Plant stopped\. //')
  result plant_summary "$psum"
  # the 10 ms periods as the bus shows them (inter-arrival times in the capture)
  for m in vcan1:0CFF2003:GW_CSB_CMD vcan1:0CFF1080:GBX_SENSORS; do
    result "period_${m##*:}" "$($CANLOG period "$C/cap.log" --id "${m%:*}" --period-ms 10 --max-gap-ms 1000 2>&1)"
  done
  clean=$(sed 's/\x1b\[[0-9;]*m//g' "$C/gateway.log")
  summary=$(echo "$clean" | grep 'run summary' | tail -1)
  f() { echo "$summary" | grep -o "[ ]$1=[^ ]*" | cut -d= -f2- | head -1; }
  result gateway_run_summary "run_s=$(f run_s) cycles=$(f cycles) overruns=$(f overruns) jitter_p99_ms=$(f jitter_p99_ms) jitter_max_ms=$(f jitter_max_ms) step_p50_us=$(f step_p50_us) step_p99_us=$(f step_p99_us) step_max_us=$(f step_max_us) missed_frames=$(f missed_frames) dropped=$(f dropped) safe_entries=$(f safe_entries)"
  echo "$clean" | grep 'Cycle statistics' | while IFS= read -r l; do
    g() { echo "$l" | grep -o "[ ]$1=[^ ]*" | cut -d= -f2- | head -1; }
    result cycle_stats "cycles=$(g cycles) overruns=$(g overruns) period_mean_ms=$(g period_mean_ms) jitter_p99_ms=$(g jitter_p99_ms) jitter_max_ms=$(g jitter_max_ms) step_p50_us=$(g step_p50_us) step_p99_us=$(g step_p99_us) step_max_us=$(g step_max_us) safe_entries=$(g safe_entries)"
  done
  [ -n "$summary" ] && ok "gateway run summary logged" || bad "gateway logged no run summary"
  # SIGTERM: the safe frame on the bus within 50 ms, exit within 100 ms more than the reference
  tt=$(gl sigterm_us)
  exit_ms=$(gl gateway_exit_ms | cut -d' ' -f1); grc=$(gl gateway_exit_ms | sed 's/.*exit \([0-9]*\).*/\1/')
  ref_ms=$(gl ref_exit_ms)
  safe_ms=$(grep ' vcan1 0CFF2003#' "$C/cap.log" | tail -1 | tr -d '()' | awk -v t="$tt" '{printf "%.1f", ($1 * 1e6 - t) / 1000}')
  result sigterm_exit_ms "$exit_ms (reference process $ref_ms); safe frame ${safe_ms} ms after SIGTERM"
  [ "$grc" = 0 ] && ok "gateway exit status 0 after SIGTERM" || bad "gateway exit status $grc after SIGTERM"
  awk -v s="$safe_ms" 'BEGIN{exit !(s <= 50)}' && ok "safe frame within 50 ms of SIGTERM ($safe_ms ms)" \
    || bad "the last (safe) GW_CSB_CMD came $safe_ms ms after SIGTERM (limit 50)"
  [ "$exit_ms" -le $(( 100 + ref_ms )) ] && ok "gateway exit within 100 ms + reference ($exit_ms ms)" \
    || bad "gateway took $exit_ms ms to exit after SIGTERM (limit 100 + the reference process's $ref_ms)"
  last=$(grep ' vcan1 0CFF2003#' "$C/cap.log" | tail -1 | cut -d'#' -f2)
  [ "${last:0:2}" = 00 ] && [ $(( 0x${last:2:2} & 3 )) = 0 ] && ok "last GW_CSB_CMD is exhaust + enable off" \
    || bad "last GW_CSB_CMD $last is not exhaust + enable off"
  if $CANLOG check "$C/cap.log" >"$C/check.json"; then ok "capture check (canlog.py)"; else bad "capture check (canlog.py)"; fi
  result frames "$(cat "$C/check.json")"
  if $CANLOG shifts "$C/cap.log" --expect 1,3,5 >"$C/shifts.json"; then ok "closed-loop shifts 1,3,5 engaged (canlog.py)"; else bad "closed-loop shifts (canlog.py)"; fi
  result shifts "$(cat "$C/shifts.json")"
  dsum=$(sed 's/\x1b\[[0-9;]*m//g' "$C/decode.err" | grep 'Decoded the log' || true)
  dok=1
  for k in unknown not_data wrong_length bad_checksum repeated_counter malformed_lines; do
    echo "$dsum" | grep -q " $k=0" || dok=0
  done
  if [ $dok = 1 ] && $CANLOG compare "$C/cap.log" "$C/decoded.csv" >"$C/compare.json"; then
    ok "dogsync decode (aarch64, in the guest) agrees with canlog.py"
  else
    bad "dogsync decode of the capture: $dsum"; tail -5 "$C/decode.err"
  fi
  result decode "$(gl decode_ms) ms in the guest; $(cat "$C/compare.json" 2>/dev/null)"
else
  bad "closed loop (guest loop_rc $(gval loop_rc))"
  cat "$C/guest.log" 2>/dev/null | sed 's/^/    | /'
  tail -20 "$C/gateway.log" 2>/dev/null | sed 's/^/    gw| /'
  tail -40 "$RUN/console.log" 2>/dev/null | sed 's/^/    | /'
fi
result vm_total_s "$vm_s (qemu start to power-off; guest uptime at the end $(gval done_s) s)"
log "total $(( $(date +%s) - t0 )) s; logs in $RUN"
echo "arm64vm: $pass passed, $fail failed"
[ $fail = 0 ]
