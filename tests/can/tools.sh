#!/usr/bin/env bash
# CAN tool cross-checks: dogsync's codec against cantools (tests/cantools_check.py), any DBC of
# cantools' own test suite decoded as cantools decodes it (tests/dbc_corpus_check.py; the DBC files
# come from the cantools source package on PyPI, unpacked under the target dir, not kept here), and
# its candump writer against python-can's log reader and canplayer's syntax (tests/candump_compat.py),
# and its ASC/BLF/MF4 readers and writers against python-can's and asammdf both ways on the golden
# logs (tests/log_formats_check.py).
# Installs python3 / cantools / python-can if missing (apt-get, then a venv under the target dir).
set -euo pipefail
cd "$(dirname "$0")/../.."
TARGET=${CARGO_TARGET_DIR:-target}
PY=python3
if ! command -v python3 >/dev/null; then
  apt-get update -qq && apt-get install -y -qq python3 python3-venv >/dev/null
fi
if ! python3 -c "import cantools, can, asammdf" 2>/dev/null; then
  VENV="$TARGET/pyenv-can"
  if [ ! -x "$VENV/bin/python" ]; then
    python3 -m venv "$VENV" 2>/dev/null || {
      apt-get update -qq && apt-get install -y -qq python3-venv >/dev/null
      python3 -m venv "$VENV"
    }
  fi
  "$VENV/bin/python" -m pip install -q cantools python-can asammdf
  PY="$VENV/bin/python"
fi
cargo build --release -q --bin dogsync --example encode_contract --example write_candump
"$PY" tests/cantools_check.py "$TARGET/release/dogsync" "$TARGET/release/examples/encode_contract"
"$PY" tests/candump_compat.py "$TARGET/release/examples/write_candump"
"$PY" tests/log_formats_check.py "$TARGET/release/dogsync" tests/data/closed-loop.log tests/data/bench-null-10s.log tests/data/mixed-frames.log
CT_VER=$("$PY" -c "import cantools; print(cantools.__version__)")
CORPUS="$TARGET/cantools-corpus/$CT_VER"
if [ ! -d "$CORPUS/dbc" ]; then
  rm -rf "$CORPUS" && mkdir -p "$CORPUS"
  "$PY" -m pip download -q --no-deps --no-binary :all: "cantools==$CT_VER" -d "$CORPUS"
  tar xzf "$CORPUS"/cantools-*.tar.gz -C "$CORPUS"
  mv "$CORPUS"/cantools-*/tests/files/dbc "$CORPUS/dbc"
fi
"$PY" tests/dbc_corpus_check.py "$TARGET/release/dogsync" "$CORPUS/dbc"
echo "can tools: passed"
