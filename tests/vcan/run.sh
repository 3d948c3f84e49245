#!/usr/bin/env bash
# Closed loop over real SocketCAN vcan, in a qemu VM (the host kernel has no CAN).
#
# Boots a Debian 6.1 kernel (software emulation) with busybox as init, mounts the host root read-only
# over virtio-9p and chroots into it, so the guest runs the binaries cargo built on the host. Inside,
# vcan0 (vehicle bus) and vcan1 (gearbox bus) are created and every tests/vcan/cases/*.sh runs in
# turn; each exits 0 (pass), 77 (skip, prints why) or anything else (fail). Results come back through
# a writable 9p share. Ends with `vcan: N passed, M failed[, K skipped]`; non-zero exit on any failure.
#
# Installs what it needs on a fresh Debian machine (root): qemu-system-x86, busybox-static, cpio,
# can-utils, and the kernel package (downloaded once, cached in /var/cache/dogsync-vcan).
# Env: VCAN_CASES="10-foo 20-bar" runs only those cases; VCAN_TIMEOUT (s, default 900) bounds the VM;
# VCAN_CASE_TIMEOUT (s, default 240) bounds each case; VCAN_MEM_MB (default 1024) is the guest's memory; VCAN_NICE (default -10 as root, empty: unchanged) is the VM's nice value: the
# closed-loop cases are real-time (10 ms cycles, 30/50 ms timeouts) on an emulated CPU, so on a host
# busy with other jobs a negative value (root) keeps them meaningful. Every VCAN_* variable is
# visible to the cases.
set -euo pipefail
cd "$(dirname "$0")/../.."
REPO=$(pwd -P)
TARGET=${CARGO_TARGET_DIR:-target}
mkdir -p "$TARGET"
TARGET=$(cd "$TARGET" && pwd -P)
CACHE=${VCAN_CACHE:-/var/cache/dogsync-vcan}
WORK=$TARGET/vcan
RUN=$WORK/run
t0=$(date +%s)

log() { echo "vcan: $*"; }

# ---- install --------------------------------------------------------------------------------------
need=()
command -v qemu-system-x86_64 >/dev/null || need+=(qemu-system-x86)
{ [ -x /bin/busybox ] && dpkg -s busybox-static >/dev/null 2>&1; } || need+=(busybox-static)
command -v cpio >/dev/null || need+=(cpio)
command -v candump >/dev/null || need+=(can-utils)
command -v gcc >/dev/null || need+=(gcc libc6-dev)
[ -x /usr/bin/python3 ] || need+=(python3)   # the guest's checker (tests/vcan/canlog.py) uses it
updated=0
apt_update() { [ $updated = 1 ] || { log "apt-get update"; apt-get update -qq; updated=1; }; }
if [ ${#need[@]} -gt 0 ]; then
  apt_update
  log "installing ${need[*]}"
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi
mkdir -p "$CACHE"
deb=$(ls "$CACHE"/linux-image-*-amd64_*.deb 2>/dev/null | sort -V | tail -1 || true)
if [ -z "$deb" ]; then
  apt_update
  pkg=$(apt-cache depends linux-image-amd64 | awk '/Depends: linux-image-/{print $2; exit}')
  [ -n "$pkg" ] || { log "cannot resolve the kernel package from linux-image-amd64"; exit 1; }
  log "downloading $pkg"
  (cd "$CACHE" && apt-get download -q "$pkg" 2>&1 | grep -v 'unsandboxed' || true)
  deb=$(ls "$CACHE"/linux-image-*-amd64_*.deb | sort -V | tail -1)
fi
kroot=$CACHE/$(basename "$deb" .deb)
if [ ! -f "$kroot/.unpacked" ]; then
  rm -rf "$kroot"; mkdir -p "$kroot"
  dpkg-deb -x "$deb" "$kroot"
  touch "$kroot/.unpacked"
fi
kver=$(ls "$kroot/lib/modules" | head -1)
vmlinuz=$kroot/boot/vmlinuz-$kver
moddir=$kroot/lib/modules/$kver

# the independent bus checker the cases rely on must itself be right
log "self-test of tests/vcan/canlog.py"
mkdir -p "$WORK"
if ! /usr/bin/python3 -m unittest tests/vcan/test_canlog.py >"$WORK/test_canlog.out" 2>&1; then
  cat "$WORK/test_canlog.out"; echo "vcan: 0 passed, 1 failed"; exit 1
fi
tail -3 "$WORK/test_canlog.out"

# ---- build what the guest runs --------------------------------------------------------------------
log "building (cargo build --release)"
cargo build --release --quiet --bins
mkdir -p "$WORK/bin"
for c in tests/vcan/c/*.c; do
  [ -e "$c" ] || continue
  gcc -O2 -static -Wall -Werror -o "$WORK/bin/$(basename "$c" .c)" "$c"
done

# ---- initramfs: busybox + the modules, in dependency order ----------------------------------------
. tests/vcan/kmod.sh
kmod_resolve "$moddir" virtio_pci 9p 9pnet_virtio can can_raw can_gw can_j1939 can_dev vcan
ird=$WORK/initramfs
rm -rf "$ird"; mkdir -p "$ird"/{bin,proc,sys,dev,host,results,lib/modules}
cp /bin/busybox "$ird/bin/busybox"
kmod_install "$ird"
cp tests/vcan/init.sh "$ird/init"; chmod +x "$ird/init"
(cd "$ird" && find . | cpio -o -H newc --quiet) >"$WORK/initramfs.cpio"

# ---- run ------------------------------------------------------------------------------------------
rm -rf "$RUN"; mkdir -p "$RUN/cases"
cases=${VCAN_CASES:-$(cd tests/vcan/cases && ls *.sh | sed 's/\.sh$//' | tr '\n' ' ')}
cat >"$RUN/env.sh" <<ENV
REPO='$REPO'
TARGET='$TARGET'
RUN='$RUN'
VBIN='$WORK/bin'
CASES='$cases'
ENV
# every VCAN_* variable reaches the cases (e.g. VCAN_CASE_TIMEOUT, VCAN_SOAK_S)
while IFS='=' read -r k v; do
  printf 'export %s=%q\n' "$k" "$v" >>"$RUN/env.sh"
done < <(env | grep '^VCAN_[A-Z0-9_]*=' || true)
log "booting $kver (modules: ${kmod_order[*]})"
accel=tcg
tb=$(date +%s)
qemu=(qemu-system-x86_64 -nodefaults -no-user-config -accel $accel
  -m "${VCAN_MEM_MB:-1024}" -smp 2 -display none -no-reboot
  -serial "file:$RUN/console.log"
  -kernel "$vmlinuz" -initrd "$WORK/initramfs.cpio"
  -append "console=ttyS0 quiet loglevel=3 panic=-1"
  -fsdev local,id=hostroot,path=/,security_model=none,readonly=on,multidevs=remap
  -device virtio-9p-pci,fsdev=hostroot,mount_tag=hostroot
  -fsdev local,id=results,path="$RUN",security_model=none
  -device virtio-9p-pci,fsdev=results,mount_tag=results)
set +e
# default -10 when root (the VM tier is real time), VCAN_NICE= (empty) leaves the priority alone
[ "$(id -u)" = 0 ] && VCAN_NICE=${VCAN_NICE--10}
if [ -n "${VCAN_NICE:-}" ]; then
  # The kernel groups CPU time per session (sched autogroup): a plain nice value only ranks the VM
  # against this session's own processes. Give the VM its own session and set that group's nice.
  setsid nice -n "$VCAN_NICE" timeout "${VCAN_TIMEOUT:-900}" "${qemu[@]}" &
  qpid=$!
  sleep 0.2
  if [ -w /proc/$qpid/autogroup ] && echo "$VCAN_NICE" >/proc/$qpid/autogroup 2>/dev/null; then
    log "VM priority: $(cat /proc/$qpid/autogroup 2>/dev/null) (VCAN_NICE)"
  else
    log "VM priority: nice $VCAN_NICE (no sched autogroup to adjust)"
  fi
  wait $qpid
else
  timeout "${VCAN_TIMEOUT:-900}" "${qemu[@]}"
fi
qrc=$?
set -e
log "VM ran $(( $(date +%s) - tb )) s (qemu exit $qrc)"

# ---- report ---------------------------------------------------------------------------------------
pass=0; fail=0; skip=0
for c in $cases; do
  r=$(awk -v c="$c" '$2==c{print $1}' "$RUN/results" 2>/dev/null | tail -1 || true)
  case "$r" in
    PASS) pass=$((pass+1)); echo "PASS $c"; grep '^RESULT' "$RUN/cases/$c.log" 2>/dev/null | sed 's/^/    /' || true;;
    SKIP) skip=$((skip+1)); echo "SKIP $c: $(tail -1 "$RUN/cases/$c.log" 2>/dev/null)";;
    *) fail=$((fail+1)); echo "FAIL $c${r:+ ($r)}"
       if [ -f "$RUN/cases/$c.log" ]; then tail -40 "$RUN/cases/$c.log" | sed 's/^/    | /'; fi;;
  esac
done
if ! grep -q '^DONE' "$RUN/results" 2>/dev/null; then
  echo "the guest did not finish; console:"; tail -60 "$RUN/console.log" | sed 's/^/    | /'
  fail=$((fail+1))
fi
log "total $(( $(date +%s) - t0 )) s; logs in $RUN"
echo "vcan: $pass passed, $fail failed$([ $skip = 0 ] || echo ", $skip skipped")"
[ $fail = 0 ]
