#!/usr/bin/env bash
# `abs-hil suite` in CI (issue 9): runs suites/r13h.toml with JUnit output and
# checks the XML against the JUnit schema, then a suite with a deliberately
# failing case (`none`) that must exit 1 and name its criterion and value.
# Usage: bash tests/interop/run_suite.sh   (VENV=... to reuse a venv)
set -euo pipefail
cd "$(dirname "$0")/../.."
. tests/interop/venv.sh
DIR="${ABS_HIL_INTEROP_DIR:-target/interop-suite}"
rm -rf "$DIR"
mkdir -p "$DIR"
cargo build --release --quiet
BIN="$PWD/target/release/abs-hil"
# r13h: exit 0 when every case passes, 1 when one fails (docs/RESULTS.md
# lists the known failures); anything else is a broken run.
set +e
"$BIN" suite suites/r13h.toml --junit "$DIR/r13h.xml" --out "$DIR/r13h"
code=$?
set -e
if [ "$code" -gt 1 ]; then
  echo "run_suite: suite r13h exited $code" >&2
  exit 1
fi
failed=$(grep -c "<failure " "$DIR/r13h.xml" || true)
"$VENV/bin/python" tests/interop/junit_check.py "$DIR/r13h.xml" 11 "$failed"
cat > "$DIR/failing.toml" <<'TOML'
name = "deliberately failing"
[[case]]
name = "no ABS on dry asphalt"
scenario = "dry-asphalt-100"
controller = "none"
criteria = { max_lock_s = 0.1 }
[[case]]
name = "smc on dry asphalt"
scenario = "dry-asphalt-100"
criteria = { max_lock_s = 0.1 }
TOML
set +e
"$BIN" suite "$DIR/failing.toml" --junit "$DIR/failing.xml"
code=$?
set -e
[ "$code" -eq 1 ] || { echo "run_suite: a failing case exited $code, not 1" >&2; exit 1; }
"$VENV/bin/python" tests/interop/junit_check.py "$DIR/failing.xml" 2 1 "no ABS on dry asphalt"
