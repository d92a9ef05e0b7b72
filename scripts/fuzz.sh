#!/usr/bin/env bash
# scripts/fuzz.sh [-j JOBS] SECONDS [TARGET...]  -- the libFuzzer targets of
# fuzz/ (issue 10 item 5; docs/reliability.md), SECONDS each.
#
# Builds fuzz/ on the stable toolchain with the flags cargo-fuzz passes for
# `cargo fuzz build -s none` (SanitizerCoverage, --cfg fuzzing, debug
# assertions and overflow checks, release optimisation): they are all
# stable -C flags, so neither nightly nor cargo-fuzz is needed. Seeds: the
# `abs-hil config` output, the built-in and example scenarios, and a short
# capture of a stop in every log format (`abs-hil sim --log`, then `abs-hil
# convert`), and fuzz/regressions/TARGET. The corpus of each target grows in
# $CARGO_TARGET_DIR/fuzz-corpus/TARGET and is reused by later runs.
#
# Prints, per target: runs, executions, corpus entries, coverage and
# findings. A finding (a panic, an overflow, a time-out of 10 s on one
# input, an RSS above 2 GiB) is saved under
# $CARGO_TARGET_DIR/fuzz-artifacts/TARGET/ and makes the exit status 1.
#   -j JOBS   run JOBS targets at a time (default 1)
#   TARGET    any of the targets (default: all of fuzz/fuzz_targets)
# Environment: CARGO_TARGET_DIR (default target).
set -euo pipefail

usage() { sed -n '2,/^set -euo/p' "$0" | sed '$d' | sed 's/^# \{0,1\}//'; }
die() { echo "fuzz: $*" >&2; exit 2; }
jobs=1
while getopts ':j:h' opt; do
  case $opt in
    j) jobs=$OPTARG ;;
    h) usage; exit 0 ;;
    *) die "unknown option (scripts/fuzz.sh -h)" ;;
  esac
done
shift $((OPTIND - 1))
[ "$#" -ge 1 ] || die "usage: scripts/fuzz.sh [-j JOBS] SECONDS [TARGET...]"
secs=$1
shift
case $secs in '' | *[!0-9]*) die "SECONDS must be a whole number" ;; esac
case $jobs in '' | *[!0-9]* | 0) die "-j takes a positive number" ;; esac

cd "$(dirname "$0")/.."
root=$PWD
target=${CARGO_TARGET_DIR:-target}
case $target in /*) ;; *) target=$root/$target ;; esac
all=$(cd fuzz/fuzz_targets && ls -- *.rs | sed 's/\.rs$//')
targets=("$@")
[ "${#targets[@]}" -gt 0 ] || read -r -a targets <<<"$(echo $all)"
for t in "${targets[@]}"; do
  grep -qx -- "$t" <<<"$all" || die "no target '$t' (targets: $(echo $all))"
done

# ---------------------------------------------------------------- build ---
# What `cargo fuzz build -s none` (cargo-fuzz 0.13) passes, but
# -Ccodegen-units=1 (a slower build for little). --target keeps the flags
# off build scripts and proc macros, as cargo-fuzz does.
flags="-Cpasses=sancov-module -Cllvm-args=-sanitizer-coverage-level=4 \
-Cllvm-args=-sanitizer-coverage-inline-8bit-counters -Cllvm-args=-sanitizer-coverage-pc-table \
-Cllvm-args=-sanitizer-coverage-trace-compares --cfg fuzzing \
-Cllvm-args=-simplifycfg-branch-fold-threshold=0 -Cllvm-args=-sanitizer-coverage-stack-depth -Cdebug-assertions"
host=$(rustc -vV | sed -n 's/^host: //p')
fuzz_target=$target/fuzz
echo "fuzz: building fuzz/ (stable $(rustc --version | cut -d' ' -f2), SanitizerCoverage, debug assertions and overflow checks)" >&2
RUSTFLAGS="$flags" CARGO_TARGET_DIR=$fuzz_target \
  cargo build --release -q --manifest-path fuzz/Cargo.toml --target "$host" --bins
fuzz_bin=$fuzz_target/$host/release
cargo build --release -q --bin abs-hil
bin=$target/release/abs-hil

# ---------------------------------------------------------------- seeds ---
seeds=$target/fuzz-seeds
rm -rf "$seeds"
mkdir -p "$seeds"/{config,scenario,text_logs,binary_logs,decode,e2e,controller,plant,kernel_rx}
"$bin" config >"$seeds/config/default.toml"
cp docs/examples/*.toml "$seeds/scenario/" 2>/dev/null || true
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"$bin" sim --scenario wet-jennite --log "$tmp/stop.log" >/dev/null
head -n 60 "$tmp/stop.log" >"$seeds/text_logs/stop.log"
for ext in asc blf mf4; do
  "$bin" convert "$seeds/text_logs/stop.log" "$tmp/stop.$ext" 2>/dev/null
done
cp "$tmp/stop.asc" "$seeds/text_logs/"
cp "$tmp/stop.blf" "$tmp/stop.mf4" "$seeds/binary_logs/"
# Bytes for the frame targets: a genuine frame of every DBC message.
head -c 4096 "$tmp/stop.log" | awk '{ print $3 }' | sed 's/.*#//' | head -n 40 | while read -r hex; do
  printf '%s' "$hex" | xxd -r -p >"$seeds/decode/$hex" 2>/dev/null || true
done
printf '\x00\x11' >"$seeds/e2e/id"
head -c 512 /dev/zero >"$seeds/controller/quiet"
head -c 512 /dev/zero >"$seeds/plant/quiet"
: >"$seeds/kernel_rx/empty"

# ------------------------------------------------------------------ run ---
corpora=$target/fuzz-corpus
artifacts=$target/fuzz-artifacts
results=$tmp/results
mkdir -p "$results"
run_one() {
  local t=$1 corpus=$corpora/$1 art=$artifacts/$1 log=$results/$1.log
  # Findings are this run's: an earlier run's are gone (fixed, or kept in
  # fuzz/regressions/TARGET, which is replayed below).
  rm -rf -- "$art"
  mkdir -p "$corpus" "$art"
  local rc=0 dirs=("$corpus" "$seeds/$t")
  # Inputs that once crashed the target (tests/fuzz_logs.rs reads them too).
  [ -d "fuzz/regressions/$t" ] && dirs+=("fuzz/regressions/$t")
  "$fuzz_bin/$t" -max_total_time="$secs" -timeout=10 -rss_limit_mb=2048 -max_len=65536 \
    -print_final_stats=1 -artifact_prefix="$art/" "${dirs[@]}" >"$log" 2>&1 || rc=$?
  echo "$rc" >"$results/$t.rc"
}
echo "fuzz: ${#targets[@]} targets, $secs s each, $jobs at a time" >&2
running=0
for t in "${targets[@]}"; do
  run_one "$t" &
  running=$((running + 1))
  if [ "$running" -ge "$jobs" ]; then
    wait -n || true
    running=$((running - 1))
  fi
done
wait

findings=0
printf '%-12s %6s %12s %8s %8s %9s %s\n' target seconds executions exec/s corpus coverage findings
for t in "${targets[@]}"; do
  log=$results/$t.log rc=$(cat "$results/$t.rc")
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -n 1)
  rate=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -n 1)
  cov=$(grep -o 'cov: [0-9]*' "$log" | tail -n 1 | cut -d' ' -f2)
  corpus=$(find "$corpora/$t" -type f | wc -l)
  found=$(find "$artifacts/$t" -type f | wc -l)
  note=$found
  if [ "$rc" -ne 0 ] || [ "$found" -gt 0 ]; then
    findings=$((findings + 1))
    note="$found (exit $rc): $(grep -m1 -E 'panicked|ERROR: libFuzzer|SUMMARY' "$log" || tail -n 1 "$log")"
  fi
  printf '%-12s %6s %12s %8s %8s %9s %s\n' "$t" "$secs" "${execs:-?}" "${rate:-?}" "$corpus" "${cov:-?}" "$note"
done
if [ "$findings" -gt 0 ]; then
  echo "fuzz: $findings target(s) with findings; inputs in $artifacts (reproduce: $fuzz_bin/TARGET FILE)" >&2
  exit 1
fi
echo "fuzz: no finding"
