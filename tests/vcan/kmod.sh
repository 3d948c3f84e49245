# Kernel-module resolution for the VM initramfs images (sourced by tests/vcan/run.sh and
# tests/arm64/vm.sh on the host). The caller defines `log`.
#
# `kmod_resolve MODDIR WANT...`: every module of WANT and what it depends on (the `depends=` field of
# each .ko below MODDIR/kernel), in load order, in the array `kmod_order`; the path of each in the
# associative array `kmod_path`. A module that is not there: `log "module M not in KVER"`, exit 1.
# `kmod_install DIR`: copies them to DIR/lib/modules/M.ko and writes DIR/modules.order (what the
# guest's init loads, in order).
kmod_resolve() {
  local moddir=$1 f n m; shift
  declare -gA kmod_path=() kmod_seen=()
  kmod_order=()
  while IFS= read -r f; do
    n=$(basename "$f" .ko); kmod_path[${n//-/_}]=$f
  done < <(find "$moddir/kernel" -name '*.ko')
  for m in "$@"; do _kmod_visit "$m" "$(basename "$moddir")"; done
}
_kmod_deps() { tr '\0' '\n' <"${kmod_path[$1]}" | sed -n 's/^depends=//p' | head -1 | tr ',' ' '; }
_kmod_visit() {
  local m=${1//-/_} kver=$2 d
  [ -n "${kmod_seen[$m]:-}" ] && return 0
  kmod_seen[$m]=1
  [ -n "${kmod_path[$m]:-}" ] || { log "module $m not in $kver"; exit 1; }
  for d in $(_kmod_deps "$m"); do _kmod_visit "$d" "$kver"; done
  kmod_order+=("$m")
}
kmod_install() {
  local dir=$1 m
  mkdir -p "$dir/lib/modules"
  for m in "${kmod_order[@]}"; do cp "${kmod_path[$m]}" "$dir/lib/modules/$m.ko"; done
  printf '%s\n' "${kmod_order[@]}" >"$dir/modules.order"
}
