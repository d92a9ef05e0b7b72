#!/usr/bin/env bash
# Latency added over a bare echo, and the CPU cost of `abs-hil log` beside
# candump (issue 11 items 3 and 4), all in ONE run on one vcan interface:
#
#   1. four responders answer the wheel-speed frames (DBC WheelSpeeds) of
#      the same driver, `abs-hil plant` at 1 kHz (scenario ice, no wait),
#      with a duty frame (DBC PwmDuty), one responder at a time, SECONDS each:
#        - examples/can_reflector.rs: a blocking socketcan-crate loop;
#        - `abs-hil controller`: our node, its whole pipeline (its tick
#          phase-locked to the sensor frames, the default);
#        - `abs-hil controller --free-running`: the same node with the tick
#          left at the phase it started with (the schedule before the lock);
#        - scripts/lib/can_reflector.py: a python-can loop (the venv of
#          tests/interop/venv.sh).
#      Each reports, per answered frame, the kernel receive timestamp
#      (SO_TIMESTAMPNS) to the wall clock right after the send returns: the
#      definition of the controller's sensor_to_duty_latency. ROUNDS rounds,
#      the order rotated every round. The controller phase also gives the
#      1 kHz CPU cost of `controller` and `plant` from their summaries.
#   2. `abs-hil log` and `candump -L` (same receive buffer, both writing a
#      candump -L file to tmpfs) capture the same flood (`cangen -g 0`) for
#      CPU_SECONDS; user+system CPU of each from /proc/PID/stat over the same
#      window, and the log's own `cpu` summary.
#
# Prints the tables; asserts nothing (docs/PERFORMANCE.md holds recorded
# figures). On a kernel without CAN it runs inside the QEMU guest of
# scripts/vcan-run.sh (TCG: absolute figures are functional only; ratios of
# CPU-bound work between programs of one run hold, wake-up latencies do
# not: see docs/PERFORMANCE.md).
#
# Usage: scripts/latency-bench.sh [-s SECONDS] [-r ROUNDS] [-c CPU_SECONDS] [-k]
#   -s  seconds per responder and round (default 10)
#   -r  rounds (default 3)
#   -c  seconds of the log/candump flood (default 10; 0 skips it)
#   -k  keep the raw JSON of every phase (the directory is printed)
#   -h  this text
# Environment: CARGO_TARGET_DIR (where the binaries are built), VENV (the
# python-can venv; default $CARGO_TARGET_DIR/interop-venv or
# target/interop-venv), plus those of scripts/vcan-run.sh.
set -euo pipefail

usage() { sed -n '2,/^set -euo/p' "$0" | sed '$d' | sed 's/^# \{0,1\}//'; }

secs=10 rounds=3 cpu_secs=10 keep=0 inside=0
while getopts ':s:r:c:khI' opt; do
  case $opt in
    s) secs=$OPTARG ;;
    r) rounds=$OPTARG ;;
    c) cpu_secs=$OPTARG ;;
    k) keep=1 ;;
    h) usage; exit 0 ;;
    I) inside=1 ;; # internal: we are the run inside vcan-run.sh
    :) echo "latency-bench: -$OPTARG needs a value" >&2; echo "(scripts/latency-bench.sh -h for help)" >&2; exit 2 ;;
    *) echo "latency-bench: unknown option -$OPTARG" >&2; echo "(scripts/latency-bench.sh -h for help)" >&2; exit 2 ;;
  esac
done
shift $((OPTIND - 1))
[ "$#" -eq 0 ] || { echo "latency-bench: unexpected argument $1" >&2; echo "(scripts/latency-bench.sh -h for help)" >&2; exit 2; }
for v in "$secs" "$rounds" "$cpu_secs"; do
  case $v in ''|*[!0-9]*) echo "latency-bench: -s, -r and -c take whole numbers" >&2; exit 2 ;; esac
done
[ "$secs" -ge 1 ] && [ "$rounds" -ge 1 ] || { echo "latency-bench: -s and -r must be at least 1" >&2; exit 2; }

cd "$(dirname "$0")/.."
target=${CARGO_TARGET_DIR:-target}
bin=$target/release/abs-hil
reflector=$target/release/examples/can_reflector

# ------------------------------------------------------------------ host ---
if [ "$inside" = 0 ]; then
  cargo build --release -q --bin abs-hil --example can_reflector
  VENV=${VENV:-$target/interop-venv}
  # shellcheck source=../tests/interop/venv.sh
  . tests/interop/venv.sh
  flags=(-s "$secs" -r "$rounds" -c "$cpu_secs")
  [ "$keep" = 1 ] && flags+=(-k)
  VENV=$(cd "$VENV" && pwd) VCAN_RUN_ENV="VENV ${VCAN_RUN_ENV:-}" \
    exec bash scripts/vcan-run.sh bash scripts/latency-bench.sh -I "${flags[@]}"
fi

# ----------------------------------------------------- inside (vcan0 up) ---
iface=vcan0
py=$VENV/bin/python
for f in "$bin" "$reflector" "$py"; do
  [ -x "$f" ] || { echo "latency-bench: missing $f" >&2; exit 1; }
done
# Outputs on tmpfs: the guest's /tmp is the host's, over 9p.
if [ "${VCAN_RUN_IN_GUEST:-0}" = 1 ]; then base=/run; else base=${TMPDIR:-/tmp}; fi
out=$(mktemp -d "$base/latency-bench.XXXXXX")
pids=()
cleanup() {
  local p
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  if [ "$keep" = 1 ]; then
    # /run is the guest's own: copy the JSON to the shared /tmp.
    local keepdir
    keepdir=$(mktemp -d /tmp/latency-bench-keep.XXXXXX)
    cp "$out"/*.json "$out"/*.err "$keepdir"/ 2>/dev/null || true
    echo "raw JSON kept in $keepdir" >&2
  fi
  rm -rf -- "$out"
}
trap cleanup EXIT

echo "== machine"
echo "kernel $(uname -r), $(nproc) CPUs: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //')"
if [ "${VCAN_RUN_IN_GUEST:-0}" = 1 ]; then
  echo "QEMU guest, TCG software emulation (scripts/vcan-run.sh): absolute figures are functional only"
fi
echo "date $(date -u '+%Y-%m-%d %H:%M UTC'), $iface, $secs s per responder, $rounds rounds"

# Waits (up to 300 s: python's imports over 9p are slow) for PATTERN in FILE: a responder that says it is ready.
wait_for() {
  local i
  for ((i = 0; i < 3000; i++)); do
    grep -q -- "$2" "$1" 2>/dev/null && return 0
    sleep 0.1
  done
  echo "latency-bench: no '$2' in $1 after 300 s:" >&2
  tail -n 20 "$1" >&2
  return 1
}

# One phase: responder $1 answers the plant's frames for $secs s.
phase() {
  local who=$1 tag=$2 rpid ppid
  case $who in
    reflector) "$reflector" "$iface" --seconds $((secs + 60)) >"$out/$tag.json" 2>"$out/$tag.err" & ;;
    controller) "$bin" controller --iface "$iface" --json >"$out/$tag.json" 2>"$out/$tag.err" & ;;
    free) "$bin" controller --free-running --iface "$iface" --json >"$out/$tag.json" 2>"$out/$tag.err" & ;;
    python) "$py" scripts/lib/can_reflector.py "$iface" --seconds $((secs + 60)) >"$out/$tag.json" 2>"$out/$tag.err" & ;;
  esac
  rpid=$!
  pids+=("$rpid")
  case $who in
    reflector) sleep 0.5 ;;
    controller | free) wait_for "$out/$tag.err" "controller started" ;;
    python) wait_for "$out/$tag.err" "ready" ;;
  esac
  "$bin" plant --iface "$iface" --scenario ice --wait-s 0 --json >"$out/$tag.plant.json" 2>"$out/$tag.plant.err" &
  ppid=$!
  pids+=("$ppid")
  sleep "$secs"
  kill -TERM "$ppid"
  wait "$ppid" || { echo "latency-bench: plant failed ($tag):" >&2; tail -n 20 "$out/$tag.plant.err" >&2; return 1; }
  # The reflectors stop 1 s after the last frame; the controller on SIGTERM.
  case $who in controller | free) kill -TERM "$rpid" ;; esac
  wait "$rpid" || { echo "latency-bench: $who failed ($tag):" >&2; tail -n 20 "$out/$tag.err" >&2; return 1; }
  pids=()
}

orders=("reflector controller python free" "controller python free reflector"
  "python free reflector controller" "free reflector controller python")
for ((r = 1; r <= rounds; r++)); do
  order=${orders[$(((r - 1) % 4))]}
  echo
  echo "== round $r (order: $order)"
  for who in $order; do
    phase "$who" "r$r-$who"
  done
  # latency object of each: the controller's is sensor_to_duty_latency.
  lat() { # TAG -> "count p50 p90 p99 max"
    jq -r '(.latency // .sensor_to_duty_latency) | "\(.count) \(.p50_us) \(.p90_us) \(.p99_us) \(.max_us)"' "$out/$1.json"
  }
  {
    echo "reflector $(lat "r$r-reflector")"
    echo "controller $(lat "r$r-controller")"
    echo "python $(lat "r$r-python")"
    echo "free $(lat "r$r-free")"
  } | awk '
    { n[$1] = $2; for (i = 3; i <= 6; i++) v[$1, i] = $i }
    END {
      printf "   %-38s %7s %9s %9s %9s %9s\n", "receive timestamp -> send (us)", "frames", "p50", "p90", "p99", "max"
      split("reflector controller python free", w, " ")
      name["reflector"] = "bare reflector (Rust, socketcan)"
      name["controller"] = "abs-hil controller (whole node)"
      name["python"] = "python-can loop"
      name["free"] = "abs-hil controller --free-running"
      for (k = 1; k <= 4; k++)
        printf "   %-38s %7d %9.1f %9.1f %9.1f %9.1f\n", name[w[k]], n[w[k]], v[w[k],3], v[w[k],4], v[w[k],5], v[w[k],6]
      printf "   %-38s %7s %+9.1f %+9.1f %+9.1f %+9.1f\n", "ours - reflector", "",
        v["controller",3] - v["reflector",3], v["controller",4] - v["reflector",4],
        v["controller",5] - v["reflector",5], v["controller",6] - v["reflector",6]
      printf "   %-38s %7s %+9.1f %+9.1f %+9.1f %+9.1f\n", "python - reflector", "",
        v["python",3] - v["reflector",3], v["python",4] - v["reflector",4],
        v["python",5] - v["reflector",5], v["python",6] - v["reflector",6]
      printf "   %-38s %7s %+9.1f %+9.1f %+9.1f %+9.1f\n", "free-running - reflector", "",
        v["free",3] - v["reflector",3], v["free",4] - v["reflector",4],
        v["free",5] - v["reflector",5], v["free",6] - v["reflector",6]
    }'
  for who in controller free; do
    jq -r --arg w "$who" '"   \($w): \(.frames_received) frames in, \(.frames_sent) out, missed deadlines \(.missed_deadlines) of \(.cycles), wake-up lateness p50 \(.lateness.p50_us) us"' "$out/r$r-$who.json"
  done
  for who in reflector python; do
    jq -r --arg w "$who" '"   \($w): \(.frames_received) frames in, \(.frames_sent) out, \(.send_errors) send errors"' "$out/r$r-$who.json"
  done
  # 1 kHz CPU cost of the two nodes, from their own summaries (ms of CPU per s).
  jq -r '"   controller cpu (1 kHz): thread \(.cpu.thread_user_s_per_s * 1000 | . * 10 | round / 10) user + \(.cpu.thread_system_s_per_s * 1000 | . * 10 | round / 10) sys ms/s, process \(.cpu.process_user_s_per_s * 1000 | . * 10 | round / 10) + \(.cpu.process_system_s_per_s * 1000 | . * 10 | round / 10) ms/s over \(.cpu.wall_s | . * 10 | round / 10) s"' "$out/r$r-controller.json"
  jq -r '.hil.plant | "   plant cpu (1 kHz):      thread \(.cpu.thread_user_s_per_s * 1000 | . * 10 | round / 10) user + \(.cpu.thread_system_s_per_s * 1000 | . * 10 | round / 10) sys ms/s, process \(.cpu.process_user_s_per_s * 1000 | . * 10 | round / 10) + \(.cpu.process_system_s_per_s * 1000 | . * 10 | round / 10) ms/s over \(.cpu.wall_s | . * 10 | round / 10) s"' "$out/r$r-controller.plant.json"
done

[ "$cpu_secs" -gt 0 ] || exit 0

# ------------------------------------------- log vs candump at full load ---
echo
echo "== abs-hil log vs candump -L, both capturing cangen -g 0 for $cpu_secs s"
tck=$(getconf CLK_TCK)
# Read with bash builtins only: under the flood every exec in the TCG guest
# costs a good fraction of a second, which would blur the window.
cpu_ticks() { # PID -> utime + stime in clock ticks (neither comm has a space)
  local f
  read -r -a f <"/proc/$1/stat"
  echo $((f[13] + f[14]))
}
tx_packets() { local n; read -r n <"/sys/class/net/$iface/statistics/tx_packets"; echo "$n"; }
rcvbuf=$((64 * 1024 * 1024)) # what `abs-hil log` asks for by default (--rcvbuf-mb 64)
"$bin" log --iface "$iface" --out "$out/abs-hil.log" --json >"$out/log.json" 2>"$out/log.err" &
lpid=$!
candump -L -r "$rcvbuf" "$iface" >"$out/candump.log" 2>"$out/candump.err" &
cpid=$!
pids=("$lpid" "$cpid")
sleep 2
n0=$(tx_packets)
l0=$(cpu_ticks "$lpid") c0=$(cpu_ticks "$cpid") t0=$EPOCHREALTIME
cangen "$iface" -g 0 -I i -L 8 -D i -p 10 >/dev/null 2>&1 &
gpid=$!
pids+=("$gpid")
sleep "$cpu_secs"
kill -TERM "$gpid"
wait "$gpid" 2>/dev/null || true
tg=$EPOCHREALTIME
sleep 1 # both drain what is still queued
l1=$(cpu_ticks "$lpid") c1=$(cpu_ticks "$cpid") t1=$EPOCHREALTIME
n1=$(tx_packets)
kill -INT "$lpid" "$cpid"
wait "$lpid" || { echo "latency-bench: abs-hil log failed:" >&2; tail "$out/log.err" >&2; exit 1; }
wait "$cpid" 2>/dev/null || true
pids=()
sent=$((n1 - n0))
lframes=$(jq .frames "$out/log.json")
cframes=$(wc -l <"$out/candump.log")
ldrops=$(jq .dropped "$out/log.json")
awk -v tck="$tck" -v t0="$t0" -v t1="$t1" -v tg="$tg" -v sent="$sent" \
  -v l="$((l1 - l0))" -v c="$((c1 - c0))" -v lf="$lframes" -v cf="$cframes" -v ld="$ldrops" '
  BEGIN {
    w = t1 - t0
    printf "   window %.1f s (cangen ran %.1f s of it), %d frames sent (%.0f frames/s)\n", w, tg - t0, sent, sent / (tg - t0)
    printf "   %-30s %10s %12s %14s\n", "", "frames", "CPU ms/s", "CPU us/frame"
    printf "   %-30s %10d %12.0f %14.2f   (kernel drops %d)\n", "abs-hil log (candump -L file)", lf, 1000 * l / tck / w, (lf ? 1e6 * l / tck / lf : 0), ld
    printf "   %-30s %10d %12.0f %14.2f\n", "candump -L > file", cf, 1000 * c / tck / w, (cf ? 1e6 * c / tck / cf : 0)
    if (c > 0) printf "   log / candump CPU: %.2f per second, %.2f per frame\n", l / c, (lf && cf) ? (l / lf) / (c / cf) : 0
  }'
jq -r '"   abs-hil log own summary (capture thread, whole run incl. idle): \(.cpu.thread_user_s_per_s * 1000 | round) user + \(.cpu.thread_system_s_per_s * 1000 | round) sys ms/s over \(.cpu.wall_s | . * 10 | round / 10) s"' "$out/log.json"
