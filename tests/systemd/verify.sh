#!/usr/bin/env bash
# `systemd-analyze verify` of every unit in systemd/, on the host (installs systemd if missing).
# The units name the installed binary /usr/local/bin/dogsync; verify checks that it is executable,
# so it runs in a private mount namespace where /usr/local/bin holds only a link to this build's binary
# (the unit files are verified unmodified; the host's /usr/local/bin is untouched).
# Any diagnostic printed by systemd-analyze counts as a failure.
set -euo pipefail
cd "$(dirname "$0")/../.."
TARGET=${CARGO_TARGET_DIR:-target}
TARGET=$(mkdir -p "$TARGET" && cd "$TARGET" && pwd -P)
shopt -s nullglob
units=(systemd/*.service systemd/*.socket systemd/*.timer systemd/*.path systemd/*.target)
if [ ${#units[@]} = 0 ]; then echo "systemd: no units in systemd/"; echo "systemd: 0 passed, 0 failed"; exit 0; fi
if ! command -v systemd-analyze >/dev/null; then
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends systemd >/dev/null
fi
[ -x "$TARGET/release/dogsync" ] || cargo build --release --quiet --bin dogsync
out=$(mktemp -d)
pass=0; fail=0
for u in "${units[@]}"; do
  rc=0
  if unshare --mount --propagation private true 2>/dev/null; then
    unshare --mount --propagation private bash -c '
      mount -t tmpfs dogsync-bin /usr/local/bin && ln -s "$1" /usr/local/bin/dogsync &&
      systemd-analyze verify --man=no "$2"' _ "$TARGET/release/dogsync" "$u" >"$out/log" 2>&1 || rc=$?
  else # no mount namespaces: verify a copy whose binary path points at this build
    sed "s#/usr/local/bin/dogsync#$TARGET/release/dogsync#g" "$u" >"$out/$(basename "$u")"
    systemd-analyze verify --man=no "$out/$(basename "$u")" >"$out/log" 2>&1 || rc=$?
  fi
  if [ $rc = 0 ] && [ ! -s "$out/log" ]; then
    pass=$((pass+1)); echo "PASS systemd-analyze verify $u"
  else
    fail=$((fail+1)); echo "FAIL systemd-analyze verify $u (rc $rc)"; sed 's/^/    | /' "$out/log"
  fi
done
rm -rf "$out"
echo "systemd: $pass passed, $fail failed"
[ $fail = 0 ]
