#!/usr/bin/env bash
# Real-time loop timing, side by side with the yardstick (cyclictest, rt-tests),
# in the same script on the same machine, at the same settings. For each
# setting, interleaved:
#   cyclictest          its 1 kHz wake-up latency (an empty loop);
#   abs-hil empty tick  `rt-bench --work empty`: our loop machinery alone
#                       (sleep, lateness ring, reader thread);
#   abs-hil full tick   `rt-bench --work full`: both nodes and their frames
#                       over the in-process bus, the real work.
# Settings: SCHED_OTHER; SCHED_FIFO 80; SCHED_FIFO 80 pinned to one CPU
# (`--cpu`, cyclictest -a); and SCHED_FIFO 80 without the CPU wake-up latency
# request that cyclictest makes by default (cyclictest --laptop, ours without
# --cpu-dma-latency-us 0). Memory is locked in all (cyclictest -m, ours --mlock).
# Prints one table: p50, p99, p99.9 and max of the wake-up lateness, missed
# deadlines, and ours / cyclictest at p50 and p99. Asserts nothing: the VM's
# figures vary from run to run (docs/PERFORMANCE.md records three runs).
#
# Usage: scripts/rt-bench.sh [SECONDS [RUNS]]   (default 10 s per program, 1 run)
# Needs: cyclictest (apt-get install rt-tests), python3, root for SCHED_FIFO,
# mlock and /dev/cpu_dma_latency (else each program warns and runs without).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ "${1:-}" = -h ] || [ "${1:-}" = --help ]; then
  sed -n '2,/^set -e/p' "$0" | sed -n 's/^# \{0,1\}//p'
  exit 0
fi
secs=${1:-10}
runs=${2:-1}
case $secs in ''|*[!0-9]*|0) echo "rt-bench: SECONDS must be a whole number above 0" >&2; exit 2 ;; esac
case $runs in ''|*[!0-9]*|0) echo "rt-bench: RUNS must be a whole number above 0" >&2; exit 2 ;; esac
loops=$((secs * 1000))
command -v cyclictest >/dev/null || { echo "rt-bench: cyclictest missing: apt-get install rt-tests" >&2; exit 2; }
command -v python3 >/dev/null || { echo "rt-bench: python3 missing" >&2; exit 2; }
cargo build --release -q
bin=./target/release/abs-hil
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
cpu=$(( $(nproc) - 1 ))

echo "machine: kernel $(uname -r), $(nproc) CPUs ($(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //')), load $(cut -d' ' -f1-3 /proc/loadavg)"
echo "each program ${secs} s at 1 kHz (${loops} cycles); $(date -u +%Y-%m-%dT%H:%MZ)"

# Cyclictest's histogram (-h) to the same percentiles as ours, as JSON.
cyc_json() {
  awk '
    /^[0-9]/ { n = $2 + 0; total += n; bucket[$1 + 0] = n }
    /# Max Latencies/ { max = $4 + 0 }
    /# Histogram Overflows/ { over = $4 + 0 }
    END {
      total += over; acc = 0; p50 = p99 = p999 = -1;
      for (us = 0; us < 10000; us++) { acc += bucket[us];
        if (p50 < 0 && acc >= 0.5 * total) p50 = us;
        if (p99 < 0 && acc >= 0.99 * total) p99 = us;
        if (p999 < 0 && acc >= 0.999 * total) p999 = us }
      if (p99 < 0) p99 = max; if (p999 < 0) p999 = max;
      printf "{\"lateness\":{\"p50_us\":%d,\"p99_us\":%d,\"p999_us\":%d,\"max_us\":%d},\"missed_deadlines\":null}\n", p50, p99, p999, max }'
}

settings=(other fifo fifo-cpu fifo-no-dma)
for run in $(seq "$runs"); do
  for s in "${settings[@]}"; do
    cyc=(cyclictest -m -q -i 1000 -l "$loops" -h 10000)
    ours=("$bin" rt-bench --json --seconds "$secs" --mlock)
    case $s in
      other) ours+=(--cpu-dma-latency-us 0) ;;
      fifo) cyc+=(-p 80); ours+=(--rt-priority 80 --cpu-dma-latency-us 0) ;;
      fifo-cpu) cyc+=(-p 80 -a "$cpu"); ours+=(--rt-priority 80 --cpu "$cpu" --cpu-dma-latency-us 0) ;;
      fifo-no-dma) cyc+=(-p 80 --laptop); ours+=(--rt-priority 80) ;;
    esac
    "${cyc[@]}" 2>/dev/null | cyc_json >"$out/$run-$s-cyclictest.json"
    "${ours[@]}" --work empty >"$out/$run-$s-empty.json"
    "${ours[@]}" --work full >"$out/$run-$s-full.json"
  done
done

python3 - "$out" "$runs" <<'EOF'
import json, sys, os
out, runs = sys.argv[1], int(sys.argv[2])
names = {"other": "SCHED_OTHER", "fifo": "SCHED_FIFO 80", "fifo-cpu": "FIFO 80, one CPU",
         "fifo-no-dma": "FIFO 80, no DMA-latency request"}
progs = [("cyclictest", "cyclictest"), ("empty", "abs-hil, empty tick"), ("full", "abs-hil, full tick")]
print()
print("| run | setting | program | p50 us | p99 us | p99.9 us | max us | missed | p50 / cyclictest | p99 / cyclictest |")
print("|---|---|---|---|---|---|---|---|---|---|")
warnings = set()
for run in range(1, runs + 1):
    for s in names:
        base = json.load(open(os.path.join(out, f"{run}-{s}-cyclictest.json")))["lateness"]
        for key, label in progs:
            d = json.load(open(os.path.join(out, f"{run}-{s}-{key}.json")))
            l = d["lateness"]
            warnings.update(d.get("warnings", []))
            missed = "-" if d.get("missed_deadlines") is None else str(d["missed_deadlines"])
            ratio = lambda q: "-" if key == "cyclictest" else f"{l[q] / max(base[q], 1):.2f}"
            print(f"| {run} | {names[s]} | {label} | {l['p50_us']:.0f} | {l['p99_us']:.0f} | {l['p999_us']:.0f} "
                  f"| {l['max_us']:.0f} | {missed} | {ratio('p50_us')} | {ratio('p99_us')} |")
for w in sorted(warnings):
    print(f"warning (abs-hil): {w}")
EOF
