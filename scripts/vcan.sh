#!/usr/bin/env bash
# scripts/vcan.sh [IFACE]  -- create and raise a virtual CAN interface (default vcan0)
#
# Idempotent: an existing, already-up vcan interface is fine.
# Loads the vcan module with modprobe when it can. Sets txqueuelen 1000
# (the vcan default of 10 frames gives ENOBUFS on 1 kHz bursts) and MTU 72,
# so that the interface carries CAN FD frames as well as classic ones
# (VCAN_MTU=16 keeps it classic; vcan takes a new MTU only while down, so
# an existing interface that is up keeps its MTU, with a warning).
#
# Exit codes:
#   0  IFACE exists, is a vcan interface and is up
#   2  usage error
#   3  not permitted (needs root / CAP_NET_ADMIN)
#   4  this kernel cannot have vcan (no CONFIG_CAN / CONFIG_CAN_VCAN);
#      use scripts/vcan-run.sh, which falls back to a QEMU guest
#   5  IFACE exists but is not a vcan interface, or another failure
# See docs/vcan.md.
set -u

prog=vcan.sh
iface=${1:-vcan0}
txqlen=${VCAN_TXQUEUELEN:-1000}
mtu=${VCAN_MTU:-72}

die() { local rc=$1; shift; echo "$prog: $*" >&2; exit "$rc"; }

case $iface in
  -h|--help) sed -n '2,/^[^#]/p' "$0" | sed -n 's/^# \{0,1\}//p'; exit 0 ;;
  ''|-*|*/*|*' '*) die 2 "usage: $prog [IFACE]  (bad interface name '$iface')" ;;
esac
[ "$#" -le 1 ] || die 2 "usage: $prog [IFACE]"
case $mtu in 16|72) ;; *) die 2 "VCAN_MTU must be 16 (classic CAN) or 72 (CAN FD), not '$mtu'" ;; esac
command -v ip >/dev/null 2>&1 || die 5 "'ip' not found (install iproute2)"

is_root() { [ "$(id -u)" = 0 ]; }

# Does this kernel know AF_CAN at all? /proc/net/can appears with can.ko.
kernel_has_can() { [ -d /proc/net/can ] || [ -d /sys/module/can ]; }

set_txqlen() {
  local cur
  cur=$(cat "/sys/class/net/$iface/tx_queue_len" 2>/dev/null || echo 0)
  if [ "$cur" -lt "$txqlen" ] 2>/dev/null; then
    ip link set dev "$iface" txqueuelen "$txqlen" 2>/dev/null ||
      echo "$prog: warning: could not set txqueuelen $txqlen on $iface (is $cur)" >&2
  fi
}

set_mtu() {
  local cur
  cur=$(cat "/sys/class/net/$iface/mtu" 2>/dev/null || echo 0)
  [ "$cur" = "$mtu" ] && return 0
  if ip link show dev "$iface" | head -n1 | grep -q '[<,]UP[,>]'; then
    echo "$prog: warning: $iface is up with MTU $cur; CAN FD needs 72 (ip link set $iface down; ip link set $iface mtu 72)" >&2
    return 0
  fi
  ip link set dev "$iface" mtu "$mtu" 2>/dev/null ||
    echo "$prog: warning: could not set MTU $mtu on $iface (is $cur)" >&2
}

if ip link show dev "$iface" >/dev/null 2>&1; then
  # Exists already: must be vcan, make sure it is up.
  if ! ip -details link show dev "$iface" 2>/dev/null | grep -qw vcan; then
    die 5 "$iface exists but is not a vcan interface"
  fi
  set_txqlen
  set_mtu
  if ! ip link show dev "$iface" | head -n1 | grep -q '[<,]UP[,>]'; then
    ip link set up dev "$iface" 2>/dev/null ||
      die 3 "$iface exists but cannot be set up (needs root / CAP_NET_ADMIN)"
  fi
  exit 0
fi

# Not there yet: load the module when we can (no-op when built in / loaded).
if [ ! -d /sys/module/vcan ] && command -v modprobe >/dev/null 2>&1; then
  if is_root; then
    modprobe vcan 2>/dev/null || true
    modprobe can_raw 2>/dev/null || true
  fi
fi

if ! err=$(ip link add dev "$iface" type vcan 2>&1); then
  # A concurrent caller may have created it meanwhile.
  if ! ip link show dev "$iface" >/dev/null 2>&1; then
    case $err in
      *"Operation not permitted"*)
        die 3 "cannot create $iface: needs root / CAP_NET_ADMIN (try: sudo $0 $iface)" ;;
      *"Unknown device type"*|*"not supported"*|*"Not supported"*)
        if kernel_has_can; then why="the vcan driver (CONFIG_CAN_VCAN) is missing"
        else why="the kernel ($(uname -r)) has no CAN support (CONFIG_CAN/CONFIG_CAN_VCAN)"; fi
        die 4 "cannot create $iface: $why; use scripts/vcan-run.sh (QEMU fallback), see docs/vcan.md" ;;
      *) die 5 "cannot create $iface: $err" ;;
    esac
  fi
fi

set_txqlen
set_mtu
ip link set up dev "$iface" 2>/dev/null || die 3 "cannot set $iface up (needs root / CAP_NET_ADMIN)"
exit 0
