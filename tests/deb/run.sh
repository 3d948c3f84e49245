#!/usr/bin/env bash
# The Debian package: builds it (packaging/deb/build.sh, i.e. cargo deb), runs lintian (any error
# fails; warnings are printed), checks its contents and conffiles, installs it with apt into a clean
# Debian bookworm root and there runs `systemd-analyze verify` on the installed unit (any
# diagnostic fails) and `dogsync validate` on the installed configuration, then purges it.
#
# The clean root: `mmdebstrap --variant=minbase --include=systemd bookworm`, made once and kept as a
# tarball in $DEB_CACHE (default /var/cache/dogsync-deb; DEB_REFRESH=1 makes it again), unpacked
# anew for every run. Installs what it needs on a fresh Debian machine (root): mmdebstrap, lintian,
# cargo-deb (cargo install). Ends with `deb: N passed, M failed`; non-zero exit on any failure.
set -euo pipefail
cd "$(dirname "$0")/../.."
TARGET=${CARGO_TARGET_DIR:-target}
TARGET=$(mkdir -p "$TARGET" && cd "$TARGET" && pwd -P)
CACHE=${DEB_CACHE:-/var/cache/dogsync-deb}
WORK=$TARGET/deb-test
t0=$(date +%s)
log() { echo "deb: $*"; }
pass=0; fail=0
ok() { pass=$((pass+1)); echo "PASS $*"; }
bad() { fail=$((fail+1)); echo "FAIL $*"; }

# ---- install --------------------------------------------------------------------------------------
need=()
command -v mmdebstrap >/dev/null || need+=(mmdebstrap)
command -v lintian >/dev/null || need+=(lintian)
command -v objcopy >/dev/null || need+=(binutils)   # cargo deb's debug-symbol package
if [ ${#need[@]} -gt 0 ]; then
  log "installing ${need[*]}"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi
if ! command -v cargo-deb >/dev/null; then
  log "installing cargo-deb (cargo install --locked)"
  tc=$(date +%s)
  cargo install --quiet --locked cargo-deb@3.8.0
  log "cargo-deb installed in $(( $(date +%s) - tc )) s"
fi

# ---- build ----------------------------------------------------------------------------------------
rm -rf "$WORK"; mkdir -p "$WORK"
tb=$(date +%s)
if packaging/deb/build.sh --quiet --output "$WORK/" >"$WORK/build.log" 2>&1; then
  ok "cargo deb ($(( $(date +%s) - tb )) s)"
else
  tail -30 "$WORK/build.log"; bad "cargo deb"; echo "deb: $pass passed, $fail failed"; exit 1
fi
deb=$(ls "$WORK"/dogsync_*.deb | head -1)
log "$(basename "$deb"): $(stat -c %s "$deb") bytes, installed size $(dpkg-deb -f "$deb" Installed-Size) KiB, Depends: $(dpkg-deb -f "$deb" Depends)"

# ---- lintian --------------------------------------------------------------------------------------
tl=$(date +%s)
rc=0; lintian --tag-display-limit 0 "$deb" >"$WORK/lintian.out" 2>"$WORK/lintian.err" || rc=$?
sed 's/^/    | /' "$WORK/lintian.out"
nerr=$(grep -c '^E:' "$WORK/lintian.out" || true)
if [ "$nerr" -gt 0 ]; then bad "lintian: $nerr errors"
elif [ $rc != 0 ]; then sed 's/^/    | /' "$WORK/lintian.err"; bad "lintian exited $rc"
else ok "lintian: no errors, $(grep -c '^W:' "$WORK/lintian.out" || true) warnings ($(( $(date +%s) - tl )) s)"; fi

# ---- contents -------------------------------------------------------------------------------------
dpkg-deb -c "$deb" | awk '{print $6}' | sed 's#^\./#/#' >"$WORK/files"
dpkg-deb --ctrl-tarfile "$deb" | tar -xO ./conffiles >"$WORK/conffiles" 2>/dev/null || true
missing=()
for f in /usr/bin/dogsync /etc/dogsync/gateway.toml /etc/dogsync/plant.toml /etc/dogsync/gearbox.toml \
  /etc/dogsync/dbc/vehicle.dbc /etc/dogsync/dbc/gearbox.dbc /usr/lib/systemd/system/dogsync-gateway.service \
  /usr/share/doc/dogsync/examples/network/80-can0.network /usr/share/doc/dogsync/examples/network/80-can1.network \
  /usr/share/dogsync/scenarios/launch_two_upshifts.toml /usr/share/doc/dogsync/deploy.md; do
  grep -qx "$f" "$WORK/files" || missing+=("$f")
done
grep -q '^/etc/dogsync/lut/gearbox-.*\.json$' "$WORK/files" || missing+=("/etc/dogsync/lut/gearbox-*.json")
if [ ${#missing[@]} = 0 ]; then ok "contents (binary, configuration, DBC, LUT, unit, network examples)"; else bad "contents: missing ${missing[*]}"; fi
notconf=$(grep '^/etc/.*[^/]$' "$WORK/files" | grep -vxF -f "$WORK/conffiles" || true)
if [ -z "$notconf" ] && [ -s "$WORK/conffiles" ]; then ok "every file in /etc is a conffile ($(wc -l <"$WORK/conffiles"))"; else bad "not conffiles: ${notconf:-conffiles missing}"; fi

# ---- clean root -----------------------------------------------------------------------------------
mkdir -p "$CACHE"
base=$CACHE/bookworm-minbase-systemd.tar
if [ ! -f "$base" ] || [ ! -s "$base" ] || [ "${DEB_REFRESH:-0}" = 1 ]; then
  tm=$(date +%s)
  log "making the clean root (mmdebstrap --variant=minbase --include=systemd bookworm)"
  # --format=tar: mmdebstrap otherwise guesses the format from the output name (a directory here)
  rm -rf "$base" "$base.tmp"
  mmdebstrap --quiet --format=tar --variant=minbase --include=systemd bookworm "$base.tmp" >"$WORK/mmdebstrap.log" 2>&1 \
    || { tail -20 "$WORK/mmdebstrap.log"; bad "mmdebstrap"; echo "deb: $pass passed, $fail failed"; exit 1; }
  mv "$base.tmp" "$base"
  log "clean root made in $(( $(date +%s) - tm )) s"
fi
root=$WORK/root
mkdir -p "$root"
tar -xf "$base" -C "$root"
cp /etc/resolv.conf "$root/etc/resolv.conf" 2>/dev/null || true
cp "$deb" "$root/tmp/"
in_root() { chroot "$root" /usr/bin/env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin HOME=/root LANG=C.UTF-8 "$@"; }
ti=$(date +%s)
if in_root sh -c "apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends /tmp/$(basename "$deb")" >"$WORK/install.log" 2>&1; then
  ok "apt-get install into a clean bookworm root ($(( $(date +%s) - ti )) s)"
  out=$(in_root systemd-analyze verify --man=no /usr/lib/systemd/system/dogsync-gateway.service 2>&1) && rc=0 || rc=$?
  if [ $rc = 0 ] && [ -z "$out" ]; then ok "systemd-analyze verify on the installed unit"; else bad "systemd-analyze verify (rc $rc)"; echo "$out" | sed 's/^/    | /'; fi
  for c in gateway plant; do
    if out=$(in_root dogsync validate --config /etc/dogsync/$c.toml 2>&1); then ok "installed: $out"; else bad "dogsync validate /etc/dogsync/$c.toml"; echo "$out" | sed 's/^/    | /'; fi
  done
  if out=$(in_root dogsync validate --config /etc/dogsync/plant.toml --scenario /usr/share/dogsync/scenarios/stale_sensors.toml 2>&1); then ok "installed scenario: $out"; else bad "dogsync validate with the installed scenario"; echo "$out" | sed 's/^/    | /'; fi
  # a broken conffile is named by validate (the installed binary really reads /etc/dogsync)
  sed -i 's/^cycle_s = .*/cycle_s = -1.0/' "$root/etc/dogsync/gateway.toml"
  if out=$(in_root dogsync validate --config /etc/dogsync/gateway.toml 2>&1); then
    bad "validate accepted cycle_s = -1.0 in /etc/dogsync/gateway.toml"
  elif grep -q cycle_s <<<"$out"; then ok "installed validate refuses a broken conffile, naming the key"
  else bad "validate's refusal does not name cycle_s"; echo "$out" | sed 's/^/    | /'; fi
  if in_root sh -c 'DEBIAN_FRONTEND=noninteractive apt-get purge -y -qq dogsync' >>"$WORK/install.log" 2>&1 \
     && [ ! -e "$root/etc/dogsync" ] && [ ! -e "$root/usr/bin/dogsync" ]; then
    ok "purge removes /usr/bin/dogsync and /etc/dogsync"
  else bad "purge left files behind"; ls -la "$root/etc/dogsync" 2>/dev/null | sed 's/^/    | /' || true; fi
else
  tail -20 "$WORK/install.log" | sed 's/^/    | /'; bad "apt-get install into a clean bookworm root"
fi
rm -rf "$root"
log "total $(( $(date +%s) - t0 )) s"
echo "deb: $pass passed, $fail failed"
[ $fail = 0 ]
