#!/usr/bin/env bash
# scripts/soak.sh [-k] [-s SEED] SECONDS  -- the soak of issue 10 item 6.
#
# Runs `abs-hil bench --iface vcan0 --json` (both nodes, real-time threads,
# over SocketCAN) stop after stop for SECONDS, and injects one fault from
# outside the process into each stop, chosen at random (seeded) at a random
# moment of the stop:
#   none    a clean stop;
#   flood   `cangen -D r -g 2 -n 200` on one sensor ID (random payloads from a
#           second sender, 500 frames/s);
#   badcrc  20 frames on one sensor ID whose CRC is wrong (cangen, fixed
#           payload, CRC byte = the right CRC xor 0x5A);
#   short   20 frames on one sensor ID with 3 data bytes (DBC: 8 or 6);
#           the E2E check rejects them before decoding
#   flap    `ip link set vcan0 down`, 50-300 ms, `up`;
#   pause   SIGSTOP the bench process for 20-300 ms, then SIGCONT.
# Checks, each a violation (exit 1) when it fails:
#   - every stop exits 0, its report says stopped, and its stderr has no
#     "panic";
#   - frames: the kernel's vcan0 tx_packets over the stop equal the frames
#     both nodes sent (minus those dropped on write) plus the injected ones,
#     exactly; the controller received every sensor frame the plant sent
#     (3 per plant cycle) plus the injected ones, less at most 3 still queued
#     when the plant finished; the plant received every frame the controller
#     sent (those that came after its last tick counted as bench drains
#     them, `frames_after_stop`), less at most 6. In a flap stop the frames in flight when the link
#     went down are lost by design: counted, reported, and bounded by 3 per
#     ms of the outage (as timed, execs included) plus 150 (the 50 ms
#     recovery at 3 frames/ms); the controller's count is an estimate there;
#   - detection: badcrc stops add at least 20 E2E rejections, short stops
#     at least 20 E2E rejections or decode errors, flood stops at least one rejection,
#     implausible or too-fast count, flap stops a link-down event and a
#     reopen on both nodes;
#   - counters: within a stop the periodic status lines' tick counter and
#     rejected counter never decrease, and neither does the scenario time;
#   - memory: the peak RSS of a stop (VmHWM) in the last quarter of the
#     stops is within 10 % + 2 MiB of the first quarter's (medians).
# Prints a per-kind table and the violations; exit 0 when there are none.
#
# vcan: natively when the kernel has it (scripts/vcan-run.sh), else in the
# QEMU guest; no vcan at all is a failure (never a skip). The bench must be
# alone on the interface (the tx_packets identity counts every sender).
#   -k        keep the per-stop files (their directory is printed)
#   -s SEED   seed of the fault choice (default: the time)
# Environment: CARGO_TARGET_DIR; SOAK_OUT=FILE also writes the per-stop
# table there (a host path; /tmp is shared with the guest).
set -euo pipefail

usage() { sed -n '2,/^set -euo/p' "$0" | sed '$d' | sed 's/^# \{0,1\}//'; }
die() { echo "soak: $*" >&2; exit 2; }

keep=0 inside=0 seed=
while getopts ':ks:hI' opt; do
  case $opt in
    k) keep=1 ;;
    s) seed=$OPTARG ;;
    h) usage; exit 0 ;;
    I) inside=1 ;;
    :) die "-$OPTARG needs a value" ;;
    *) die "unknown option -$OPTARG (scripts/soak.sh -h)" ;;
  esac
done
shift $((OPTIND - 1))
[ "$#" -eq 1 ] || die "usage: scripts/soak.sh [-k] [-s SEED] SECONDS"
secs=$1
case $secs in '' | *[!0-9]*) die "SECONDS must be a whole number" ;; esac
[ "$secs" -ge 1 ] || die "SECONDS must be at least 1"
: "${seed:=$(date +%s)}"
case $seed in '' | *[!0-9]*) die "-s takes a whole number" ;; esac

cd "$(dirname "$0")/.."
target=${CARGO_TARGET_DIR:-target}
bin=$target/release/abs-hil

# ------------------------------------------------------------------ host ---
if [ "$inside" = 0 ]; then
  cargo build --release -q --bin abs-hil
  flags=(-I -s "$seed")
  [ "$keep" = 1 ] && flags+=(-k)
  # The guest is killed 10 min after the soak should have ended.
  VCAN_RUN_TIMEOUT=$((secs + 600)) VCAN_RUN_ENV="SOAK_OUT ${VCAN_RUN_ENV:-}" \
    exec bash scripts/vcan-run.sh bash scripts/soak.sh "${flags[@]}" "$secs"
fi

# ----------------------------------------------------- inside (vcan0 up) ---
iface=vcan0
[ -x "$bin" ] || { echo "soak: missing $bin" >&2; exit 1; }
for t in cangen jq ip; do command -v "$t" >/dev/null || { echo "soak: needs $t" >&2; exit 1; }; done
[ -d "/sys/class/net/$iface" ] || { echo "soak: no $iface" >&2; exit 1; }
if [ "${VCAN_RUN_IN_GUEST:-0}" = 1 ]; then base=/run; else base=${TMPDIR:-/tmp}; fi
out=$(mktemp -d "$base/soak.XXXXXX")
bpid='' fpid=''
cleanup() {
  [ -n "$fpid" ] && kill "$fpid" 2>/dev/null
  [ -n "$bpid" ] && { kill -CONT "$bpid" 2>/dev/null; kill "$bpid" 2>/dev/null; }
  ip link set "$iface" up 2>/dev/null || true
  if [ "$keep" = 1 ]; then
    local k
    k=$(mktemp -d /tmp/soak-keep.XXXXXX)
    cp -r "$out"/. "$k"/ && echo "soak: per-stop files kept in $k" >&2
  fi
  rm -rf -- "$out"
}
trap cleanup EXIT
RANDOM=$seed
violations=()
violate() { violations+=("$*"); echo "soak: VIOLATION: $*" >&2; }

tx_packets() { local n; read -r n <"/sys/class/net/$iface/statistics/tx_packets"; echo "$n"; }
kb() { local k v u; while read -r k v u; do [ "$k" = "$1:" ] && { echo "$v"; return; }; done 2>/dev/null <"/proc/$2/status"; echo 0; }

# CRC-8-SAE-J1850 (poly 0x1D, init 0xFF, xorout 0xFF) over bytes given as
# numbers: the E2E CRC of src/can/e2e.rs (data ID low, high, payload[1..]).
crc8() {
  local c=255 b i
  for b in "$@"; do
    c=$((c ^ b))
    for ((i = 0; i < 8; i++)); do
      if ((c & 128)); then c=$(((c << 1 ^ 0x1D) & 255)); else c=$((c << 1 & 255)); fi
    done
  done
  echo $((c ^ 255))
}
# A WheelSpeeds (0x100, data ID 0x1100) payload with a wrong CRC: counter 3,
# speeds raw 0x1234 each.
bad_payload() {
  local body=(3 0x34 0x12 0x34 0x12 0x34 0x12) crc
  crc=$(crc8 0x00 0x11 "${body[@]}")
  printf '%02X' $((crc ^ 0x5A)) "${body[@]}"
}
BAD=$(bad_payload)

kinds=(none flood badcrc short flap pause)
sensor_ids=(100 101 102)
echo "== soak: $secs s of abs-hil bench over $iface, seed $seed"
echo "kernel $(uname -r), $(nproc) CPUs$([ "${VCAN_RUN_IN_GUEST:-0}" = 1 ] && echo ', QEMU guest (TCG): timing figures are not valid')"
printf 'stop\tkind\trc\tstopped\tdist_m\twall_s\tsent_p\tsent_c\ttx_drop\tinjected\tbus_delta\tlost_c\tlost_p\trejected\tdecode\timplaus\ttoo_fast\tlinkdown\thwm_kb\trss_end_kb\tmissed_pct\tstall_ms\n' >"$out/stops.tsv"

start=$SECONDS n=0
while ((SECONDS - start < secs)); do
  n=$((n + 1))
  kind=${kinds[$((RANDOM % ${#kinds[@]}))]}
  sid=${sensor_ids[$((RANDOM % 3))]}
  at_ms=$((500 + RANDOM % 3000)) # after the plant starts running
  dur_ms=$((20 + RANDOM % 281))
  [ "$kind" = flap ] && dur_ms=$((50 + RANDOM % 251))
  inj_expect=0
  case $kind in flood) inj_expect=200 ;; badcrc | short) inj_expect=20 ;; esac
  tag=$(printf 's%04d' "$n")
  tx0=$(tx_packets)
  "$bin" bench --iface "$iface" --seed "$n" --json >"$out/$tag.json" 2>"$out/$tag.err" &
  bpid=$!
  : >"$out/$tag.rss"
  injected_at=-1 t0=$EPOCHREALTIME
  # Sample memory every 0.2 s; inject once, at_ms after "plant running".
  while kill -0 "$bpid" 2>/dev/null; do
    echo "$(kb VmRSS "$bpid") $(kb VmHWM "$bpid")" >>"$out/$tag.rss"
    if [ "$injected_at" = -1 ] && grep -q 'plant running' "$out/$tag.err"; then
      injected_at=$(((${EPOCHREALTIME/./} - ${t0/./}) / 1000 + at_ms))
    fi
    now_ms=$(((${EPOCHREALTIME/./} - ${t0/./}) / 1000))
    if [ "$now_ms" -gt 120000 ]; then # a stop takes about 11 s in the guest
      violate "$tag ($kind): still running after 120 s: killed"
      kill -KILL "$bpid" 2>/dev/null
      break
    fi
    if [ "$injected_at" -ge 0 ] && [ "$now_ms" -ge "$injected_at" ]; then
      injected_at=-2
      case $kind in
        flood) cangen "$iface" -I "$sid" -L 8 -D r -g 2 -n 200 2>"$out/$tag.inj" & fpid=$! ;;
        badcrc) cangen "$iface" -I 100 -L 8 -D "$BAD" -g 2 -n 20 2>"$out/$tag.inj" & fpid=$! ;;
        short) cangen "$iface" -I "$sid" -L 3 -D 0102AA -g 2 -n 20 2>"$out/$tag.inj" & fpid=$! ;;
        flap)
          d0=$EPOCHREALTIME
          ip link set "$iface" down && sleep "0.$(printf '%03d' "$dur_ms")" && ip link set "$iface" up
          # The outage as it was: each exec in the TCG guest adds 0.1-0.3 s.
          dur_ms=$(((${EPOCHREALTIME/./} - ${d0/./}) / 1000))
          ;;
        pause) kill -STOP "$bpid" && sleep "0.$(printf '%03d' "$dur_ms")" && kill -CONT "$bpid" ;;
      esac
    fi
    sleep 0.2
  done
  rc=0
  wait "$bpid" || rc=$?
  bpid=''
  if [ -n "$fpid" ]; then wait "$fpid" || violate "$tag: the $kind injection (cangen) failed: $(head -c 200 "$out/$tag.inj")"; fpid=''; fi
  if [ "$injected_at" != -2 ] && [ "$kind" != none ]; then inj_expect=0; kind="$kind(not injected)"; fi
  tx1=$(tx_packets)
  wall=$(awk -v a="$t0" -v b="$EPOCHREALTIME" 'BEGIN { printf "%.1f", b - a }')
  hwm=$(awk 'BEGIN { m = 0 } $2 > m { m = $2 } END { print m }' "$out/$tag.rss")
  rss_end=$(awk 'NF == 2 && $1 > 0 { r = $1 } END { print r + 0 }' "$out/$tag.rss")

  if [ "$rc" -ne 0 ]; then violate "$tag ($kind): bench exited $rc: $(tail -n 3 "$out/$tag.err" | tr '\n' ' ')"; fi
  if grep -qi 'panic' "$out/$tag.err"; then violate "$tag ($kind): stderr says panic: $(grep -i -m1 panic "$out/$tag.err")"; fi
  # Status lines: tick, rejected and scenario time never decrease.
  mono=$(sed 's/\x1b\[[0-9;]*m//g' "$out/$tag.err" | awk '
    / controller tick / { for (i = 1; i < NF; i++) { if ($i == "tick") t = $(i + 1); if ($i == "rejected") r = $(i + 1) }
      if (t < lt || r < lr) bad = bad " controller tick/rejected " lt "/" lr " -> " t "/" r; lt = t; lr = r }
    / plant t / { for (i = 1; i < NF; i++) if ($i == "t") p = $(i + 1) + 0
      if (p < lp) bad = bad " plant t " lp " -> " p; lp = p; if ($0 ~ /rejected/) { q = $NF + 0; if (q < lq) bad = bad " plant rejected"; lq = q } }
    END { print bad }')
  [ -z "$mono" ] || violate "$tag ($kind): a counter went backwards:$mono"
  if ! jq -e '.hil.controller and .hil.plant' "$out/$tag.json" >/dev/null 2>&1; then
    violate "$tag ($kind): no report with both nodes' statistics"
    printf '%s\t%s\t%s\t-\t-\t%s\t-\t-\t-\t-\t%s\t-\t-\t-\t-\t-\t-\t-\t%s\t%s\n' "$n" "$kind" "$rc" "$wall" $((tx1 - tx0)) "$hwm" "$rss_end" >>"$out/stops.tsv"
    continue
  fi
  read -r stopped dist cyc sp sc dp dc rp rc_ rej dec impl fast ldp ldc rop roc miss stall < <(jq -r '.hil as $h |
    [.stopped, (.stopping_distance_m * 10 | round / 10), $h.plant.cycles, $h.plant.frames_sent, $h.controller.frames_sent,
     $h.plant.tx_dropped, $h.controller.tx_dropped, $h.plant.frames_received + ($h.plant.frames_after_stop // 0),
     $h.controller.frames_received,
     $h.controller.rejected_e2e, $h.controller.decode_errors, ($h.controller.implausible | add),
     ($h.controller.too_fast | add), $h.plant.link_down_events, $h.controller.link_down_events,
     $h.plant.reopens, $h.controller.reopens,
     ([$h.plant, $h.controller] | map(100 * .missed_deadlines / ([.cycles + .missed_deadlines, 1] | max)) | max | round),
     ([$h.plant.lateness.max_us, $h.controller.lateness.max_us] | max / 1000 | round)] | @tsv' "$out/$tag.json")
  sent_ok=$((sp - dp + sc - dc))
  bus=$((tx1 - tx0))
  injected=$((bus - sent_ok))
  lost_c=$((3 * cyc - dp + injected - rc_))
  lost_p=$((sc - dc - rp))
  [ "$stopped" = true ] || violate "$tag ($kind): the vehicle did not stop"
  base_kind=${kind%%(*}
  if [ "$base_kind" = flap ] && [ "$injected_at" = -2 ]; then
    # Frames written just as the link went down never reach the wire
    # (sent_ok - bus of them); the plant's frames dropped on write are its
    # 3 sensor frames a tick and 2 instrumentation frames every 10th, in
    # that proportion (30 of 32) on average: the controller's loss is an
    # estimate here, the plant's exact.
    kernel_lost=$((sent_ok - bus))
    injected=0
    lost_c=$((3 * cyc - dp * 30 / 32 - rc_))
    bound=$((3 * dur_ms + 150))
    { [ "$kernel_lost" -ge 0 ] && [ "$kernel_lost" -le "$bound" ]; } ||
      violate "$tag (flap $dur_ms ms): $kernel_lost frames written but not on the bus, outside 0..$bound"
    { [ "$lost_c" -le "$bound" ] && [ "$lost_p" -ge 0 ] && [ "$lost_p" -le "$bound" ]; } ||
      violate "$tag (flap $dur_ms ms): lost $lost_c/$lost_p frames (controller/plant), more than $bound"
    { [ "$ldp" -ge 1 ] && [ "$ldc" -ge 1 ] && [ "$rop" -ge 1 ] && [ "$roc" -ge 1 ]; } ||
      violate "$tag (flap): link down/reopen not seen by both nodes (plant $ldp/$rop, controller $ldc/$roc)"
  else
    [ "$injected" -eq "$inj_expect" ] || violate "$tag ($kind): bus tx_packets $bus != nodes' $sent_ok + injected $inj_expect"
    { [ "$lost_c" -ge 0 ] && [ "$lost_c" -le 3 ]; } ||
      violate "$tag ($kind): the controller received $rc_ frames of $((3 * cyc + injected)) sent to it (lost $lost_c; missed deadlines $miss %, longest stall $stall ms)"
    { [ "$lost_p" -ge 0 ] && [ "$lost_p" -le 6 ]; } ||
      violate "$tag ($kind): the plant received $rp of the controller's $((sc - dc)) frames (lost $lost_p; missed deadlines $miss %, longest stall $stall ms)"
  fi
  if [ "$injected_at" = -2 ]; then
    case $base_kind in
      badcrc) [ "$rej" -ge 20 ] || violate "$tag (badcrc): only $rej E2E rejections for 20 bad-CRC frames" ;;
      short) [ $((rej + dec)) -ge 20 ] || violate "$tag (short): only $rej E2E rejections + $dec decode errors for 20 short frames" ;;
      flood) [ $((rej + impl + fast)) -ge 1 ] || violate "$tag (flood): nothing rejected or flagged" ;;
    esac
  fi
  printf '%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\n' \
    "$n" "$kind" "$rc" "$stopped" "$dist" "$wall" "$sp" "$sc" $((dp + dc)) "$injected" "$bus" "$lost_c" "$lost_p" \
    "$rej" "$dec" "$impl" "$fast" $((ldp + ldc)) "$hwm" "$rss_end" "$miss" "$stall" >>"$out/stops.tsv"
  echo "stop $n: $kind, rc $rc, $dist m, ${wall} s, bus $bus frames, injected $injected, lost $lost_c/$lost_p, peak RSS $hwm KiB, missed deadlines $miss %, longest stall $stall ms" >&2
done

[ "$n" -ge 1 ] || violate "no stop ran"
# Memory: medians of the peak RSS of the first and the last quarter of stops.
read -r q1 q4 < <(awk -F'\t' 'NR > 1 && $19 > 0 { h[++n] = $19 }
  function med(a, lo, hi,   m, i, j, t, b) { m = 0; for (i = lo; i <= hi; i++) b[++m] = a[i]
    for (i = 1; i <= m; i++) for (j = i + 1; j <= m; j++) if (b[j] < b[i]) { t = b[i]; b[i] = b[j]; b[j] = t }
    return m ? b[int((m + 1) / 2)] : 0 }
  END { q = int(n / 4); if (q < 1) q = 1; print med(h, 1, q), med(h, n - q + 1, n) }' "$out/stops.tsv")
if [ "${q1:-0}" -gt 0 ] && [ "$q4" -gt $((q1 + q1 / 10 + 2048)) ]; then
  violate "memory: peak RSS median grew from $q1 KiB (first quarter of stops) to $q4 KiB (last quarter)"
fi

echo
echo "== summary: $n stops in $((SECONDS - start)) s"
awk -F'\t' 'NR > 1 { k = $2; c[k]++; if ($3 != 0 || $4 != "true") f[k]++; d[k] += $5; sent[k] += $7 + $8; inj[k] += $10
    lc[k] += $12; lp[k] += $13; rej[k] += $14; dec[k] += $15; im[k] += $16; tf[k] += $17; ld[k] += $18
    T["stops"]++; Ts += $7 + $8; Ti += $10; Tlc += $12; Tlp += $13 }
  END {
    printf "%-22s %5s %6s %9s %11s %9s %8s %8s %8s %8s %8s %8s %7s\n", "fault", "stops", "failed", "mean m", "frames sent", "injected", "lost->c", "lost->p", "rej e2e", "decode", "implaus", "too fast", "linkdn"
    for (k in c) printf "%-22s %5d %6d %9.1f %11d %9d %8d %8d %8d %8d %8d %8d %7d\n", k, c[k], f[k], d[k] / c[k], sent[k], inj[k], lc[k], lp[k], rej[k], dec[k], im[k], tf[k], ld[k]
    printf "%-22s %5d %6s %9s %11d %9d %8d %8d\n", "all", T["stops"], "", "", Ts, Ti, Tlc, Tlp
  }' "$out/stops.tsv"
# How starved the loops were: a loaded host slows the TCG guest, and a stall
# longer than a socket's receive queue (the default SO_RCVBUF of the node
# sockets: a few hundred frames, on the order of 100 ms here) loses frames.
awk -F'\t' 'NR > 1 && $21 != "" { m[++n] = $21; if ($22 > s) s = $22 }
  END { if (!n) exit
    for (i = 1; i <= n; i++) for (j = i + 1; j <= n; j++) if (m[j] < m[i]) { t = m[i]; m[i] = m[j]; m[j] = t }
    printf "loops: missed deadlines per stop median %d %% (max %d %%), longest stall %d ms\n", m[int((n + 1) / 2)], m[n], s }' "$out/stops.tsv"
echo "memory: peak RSS per stop, median of the first quarter of stops $q1 KiB, of the last quarter $q4 KiB (tolerance 10 % + 2 MiB)"
if [ -n "${SOAK_OUT:-}" ]; then cp "$out/stops.tsv" "$SOAK_OUT" && echo "per-stop table: $SOAK_OUT"; fi
if [ "${#violations[@]}" -gt 0 ]; then
  echo "== ${#violations[@]} violation(s):"
  printf '  %s\n' "${violations[@]}"
  exit 1
fi
echo "== no violation"
