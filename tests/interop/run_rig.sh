#!/usr/bin/env bash
# Our packing plan against cantools on the example rig DBCs, classic and
# CAN FD (issue 9):
# tests/rig.rs writes random encoding vectors, rig_cantools.py checks them.
# Usage: bash tests/interop/run_rig.sh   (VENV=... to reuse a venv)
set -euo pipefail
cd "$(dirname "$0")/../.."
. tests/interop/venv.sh
DIR="${ABS_HIL_INTEROP_DIR:-target/interop-rig}"
rm -rf "$DIR"
mkdir -p "$DIR"
DIR="$(cd "$DIR" && pwd)"
ABS_HIL_INTEROP_DIR="$DIR" cargo test --release --test rig interop_write_rig_vectors -- --exact
for dbc in docs/examples/rig/brake_ecu.dbc docs/examples/rig/brake_ecu_fd.dbc; do
  "$VENV/bin/python" tests/interop/rig_cantools.py "$DIR" "$dbc"
done
