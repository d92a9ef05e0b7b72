#!/usr/bin/env bash
# Real-time loop timing, side by side with the yardstick (cyclictest, rt-tests),
# run in the same script on the same machine, at the same settings:
#   1. cyclictest: 1 kHz wake-up latency of an empty loop;
#   2. abs-hil rt-bench: the 1 kHz loop with the real work (both nodes, frames
#      over the in-process bus), wake-up lateness and work per tick.
# Each at SCHED_OTHER, then SCHED_FIFO 80 when permitted. Prints distributions;
# asserts nothing (docs/PERFORMANCE.md holds recorded figures).
# Usage: scripts/rt-bench.sh [SECONDS]   (default 10)
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-10}
loops=$((secs * 1000))
command -v cyclictest >/dev/null || { echo "rt-bench: cyclictest missing: apt-get install rt-tests" >&2; exit 2; }
cargo build --release -q
bin=./target/release/abs-hil

echo "== machine"
echo "kernel $(uname -r), $(nproc) CPUs: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //')"
for prio in none 80; do
  echo
  if [ "$prio" = none ]; then
    echo "== SCHED_OTHER, ${secs} s at 1 kHz"
    cyc=(cyclictest -m -q -i 1000 -l "$loops" -h 10000)
    ours=("$bin" rt-bench --seconds "$secs" --mlock)
  else
    echo "== SCHED_FIFO $prio, ${secs} s at 1 kHz"
    cyc=(cyclictest -m -q -p "$prio" -i 1000 -l "$loops" -h 10000)
    ours=("$bin" rt-bench --seconds "$secs" --mlock --rt-priority "$prio")
  fi
  echo "-- cyclictest (${cyc[*]})"
  "${cyc[@]}" | awk '
    /^[0-9]/ { n = $2 + 0; total += n; bucket[$1 + 0] = n }
    /# Min Latencies/ { min = $4 } /# Avg Latencies/ { avg = $4 } /# Max Latencies/ { max = $4 }
    END {
      acc = 0; p50 = p99 = p999 = "";
      for (us = 0; us < 10000; us++) { acc += bucket[us];
        if (p50 == "" && acc >= 0.5 * total) p50 = us;
        if (p99 == "" && acc >= 0.99 * total) p99 = us;
        if (p999 == "" && acc >= 0.999 * total) p999 = us }
      printf "   wake-up latency   p50 %s us, p99 %s us, p99.9 %s us, max %d us (min %d, avg %d)\n", p50, p99, p999, max, min, avg }'
  echo "-- abs-hil rt-bench (${ours[*]})"
  "${ours[@]}" | sed 's/^/   /'
done
