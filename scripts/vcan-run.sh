#!/usr/bin/env bash
# scripts/vcan-run.sh CMD [ARGS...]  -- run CMD with vcan0 (SocketCAN) up.
#
# Native route: when the host kernel can have vcan (scripts/vcan.sh works),
# CMD is exec'd directly on the host. QEMU route otherwise: CMD runs in a
# throwaway QEMU guest (TCG) booting the Debian kernel (linux-image-amd64),
# with the host's root filesystem shared read-write by 9p, in the same working
# directory and with the relevant environment; stdin is /dev/null; CMD's
# stdout/stderr come back byte for byte (no boot noise) and the exit status is
# CMD's. Missing host packages are installed with apt-get (as root).
#
# Environment:
#   VCAN_RUN_IFACES   interfaces to bring up (default "vcan0"), e.g. "vcan0 vcan1"
#   VCAN_RUN_ENV      extra variables to pass into the guest ("A B PREFIX_*");
#                     always passed: PATH HOME USER TERM CI TZ LANG LC_* TMPDIR
#                     CARGO CARGO_* RUST_* RUSTUP_* RUSTFLAGS NEXTEST_* ABS_HIL_*
#                     LD_LIBRARY_PATH ... (see pass_names)
#   VCAN_RUN_TIMEOUT  seconds before the guest is killed (default 1800)
#   VCAN_RUN_MODE     auto (default) | native | qemu
#   VCAN_RUN_MEM      guest memory in MB (default 2048); VCAN_RUN_SMP (default 2)
#   VCAN_RUN_STREAM   1 (default): stream output while the guest runs; 0: at the end
#   VCAN_RUN_VERBOSE  1: also copy the guest console (boot log) to stderr
#   VCAN_RUN_INSTALL  auto (default) | never: apt-get install missing packages
#   VCAN_RUN_KERNEL   kernel image to boot (default: newest /boot/vmlinuz-* with vcan)
#   VCAN_RUN_PVH      1 (default): boot the cached uncompressed vmlinux (faster)
#   VCAN_TXQUEUELEN   txqueuelen of the vcan interfaces (default 1000)
#   VCAN_MTU          MTU of the vcan interfaces: 72 (default, CAN FD and classic) or 16
# Inside the guest VCAN_RUN_IN_GUEST=1 is set (e.g. to relax timing checks).
# Exit status: CMD's; 124 guest timed out; 125 vcan-run itself failed or the
# guest died without reporting a status; 2 usage. See docs/vcan.md.
set -u -o pipefail

prog=vcan-run.sh
here=$(cd -- "$(dirname -- "${BASH_SOURCE[0]}")" && pwd -P) || exit 125
log() { echo "$prog: $*" >&2; }
die() { log "$*"; exit 125; }

if [ "$#" -eq 0 ] || [ "$1" = -h ] || [ "$1" = --help ]; then
  sed -n '2,/^[^#]/p' "${BASH_SOURCE[0]}" | sed -n 's/^# \{0,1\}//p' >&2
  [ "$#" -eq 0 ] && exit 2
  exit 0
fi

ifaces=${VCAN_RUN_IFACES:-vcan0}
mode=${VCAN_RUN_MODE:-auto}
timeout_s=${VCAN_RUN_TIMEOUT:-1800}
mem=${VCAN_RUN_MEM:-2048}
smp=${VCAN_RUN_SMP:-2}
stream=${VCAN_RUN_STREAM:-1}
verbose=${VCAN_RUN_VERBOSE:-0}
install=${VCAN_RUN_INSTALL:-auto}
for i in $ifaces; do
  case $i in ''|-*|*[!A-Za-z0-9_.-]*|????????????????*) die "bad interface name '$i' in VCAN_RUN_IFACES" ;; esac
done
case $timeout_s in ''|*[!0-9]*) die "VCAN_RUN_TIMEOUT must be a number of seconds" ;; esac
case $mode in auto|native|qemu) ;; *) die "VCAN_RUN_MODE must be auto, native or qemu" ;; esac
export VCAN_RUN_IFACES="$ifaces"

# ---------------------------------------------------------------- native ---
if [ "$mode" != qemu ]; then
  reason=
  for i in $ifaces; do
    if ! reason=$(bash "$here/vcan.sh" "$i" 2>&1); then
      reason=${reason#vcan.sh: }
      reason=${reason%%; use scripts/vcan-run.sh*}
      [ -n "$reason" ] || reason="scripts/vcan.sh $i failed"
      break
    fi
    reason=
  done
  if [ -z "$reason" ]; then
    exec "$@"
  fi
  [ "$mode" = native ] && die "native vcan not available: $reason"
  log "no native vcan ($reason); running in a QEMU guest"
fi

# ------------------------------------------------------------------ qemu ---
busybox=${VCAN_RUN_BUSYBOX:-/bin/busybox}

is_static() { [ -x "$1" ] && ! ldd "$1" 2>/dev/null | grep -q '=>'; }

# Kernel version whose image is in /boot and whose modules include vcan + 9p.
kernel_versions() {
  local k v
  for k in /boot/vmlinuz-*; do
    [ -f "$k" ] || continue
    v=${k#/boot/vmlinuz-}
    [ -n "$(find "/lib/modules/$v/kernel/drivers/net/can" -name 'vcan.ko*' -print -quit 2>/dev/null)" ] || continue
    [ -n "$(find "/lib/modules/$v/kernel/fs/9p" -name '9p.ko*' -print -quit 2>/dev/null)" ] || continue
    echo "$v"
  done | sort -V
}

missing_pkgs() {
  local p=()
  command -v qemu-system-x86_64 >/dev/null 2>&1 || p+=(qemu-system-x86)
  if [ -z "${VCAN_RUN_KERNEL:-}" ] && [ -z "$(kernel_versions)" ]; then p+=(linux-image-amd64); fi
  is_static "$busybox" || p+=(busybox-static)
  command -v candump >/dev/null 2>&1 || p+=(can-utils)
  command -v ip >/dev/null 2>&1 || p+=(iproute2)
  command -v modprobe >/dev/null 2>&1 || p+=(kmod)
  echo "${p[*]}"
}

install_pkgs() {
  local pkgs=$1 aptlog
  [ "$install" = never ] && die "missing packages: $pkgs (VCAN_RUN_INSTALL=never)"
  [ "$(id -u)" = 0 ] || die "missing packages: $pkgs; install them as root: apt-get install $pkgs"
  command -v apt-get >/dev/null 2>&1 || die "missing packages: $pkgs and no apt-get to install them"
  aptlog=$(mktemp /tmp/vcan-run-apt.XXXXXXXX.log) || die "mktemp failed"
  log "installing $pkgs (log: $aptlog) ..."
  (
    # One installer at a time; a second concurrent run waits, then re-checks.
    if command -v flock >/dev/null 2>&1; then
      exec 9>/tmp/vcan-run-apt.lock && flock 9
    fi
    still=$(missing_pkgs)
    [ -n "$still" ] || exit 0
    export DEBIAN_FRONTEND=noninteractive
    # shellcheck disable=SC2086
    apt-get -o DPkg::Lock::Timeout=600 -q update &&
      apt-get -o DPkg::Lock::Timeout=600 -q -y --no-install-recommends install $pkgs
  ) </dev/null >"$aptlog" 2>&1
  local rc=$?
  if [ "$rc" -ne 0 ]; then
    tail -n 20 "$aptlog" >&2
    die "apt-get install $pkgs failed (rc $rc, log: $aptlog)"
  fi
  rm -f "$aptlog"
  local left; left=$(missing_pkgs)
  [ -z "$left" ] || die "still missing after install: $left"
}

pkgs=$(missing_pkgs)
[ -z "$pkgs" ] || install_pkgs "$pkgs"

if [ -n "${VCAN_RUN_KERNEL:-}" ]; then
  kernel=$VCAN_RUN_KERNEL
  kver=${kernel##*/vmlinuz-}
else
  kver=$(kernel_versions | tail -n 1)
  kernel=/boot/vmlinuz-$kver
fi
{ [ -n "$kver" ] && [ -r "$kernel" ]; } || die "no readable guest kernel (/boot/vmlinuz-* with vcan modules); apt-get install linux-image-amd64"
[ -d "/lib/modules/$kver" ] || die "no /lib/modules/$kver for $kernel"

# Work dir: visible to the guest at the same path (host /tmp is shared).
qpid='' fpid='' work=''
# shellcheck disable=SC2317  # invoked by trap
cleanup() {
  if [ -n "$qpid" ]; then kill "$qpid" 2>/dev/null; wait "$qpid" 2>/dev/null; fi
  if [ -n "$fpid" ]; then kill "$fpid" 2>/dev/null; wait "$fpid" 2>/dev/null; fi
  if [ -n "$work" ]; then rm -rf -- "$work"; fi
}
trap cleanup EXIT
work=$(mktemp -d /tmp/vcan-run.XXXXXXXX) || die "mktemp failed"
# Cache (initramfs, uncompressed kernel), keyed by kernel version + inputs.
# Only a directory of our own is trusted (/tmp may be shared with others).
if [ -n "${XDG_CACHE_HOME:-}" ]; then cache=$XDG_CACHE_HOME/abs-hil-vcan-run
else cache=/tmp/abs-hil-vcan-run-$(id -u); fi
# shellcheck disable=SC2174
mkdir -p -m 700 "$cache" 2>/dev/null
{ [ -d "$cache" ] && [ -O "$cache" ] && [ -w "$cache" ] && [ ! -L "$cache" ]; } || cache=$work
trap 'log "interrupted"; exit 130' INT
trap 'log "terminated"; exit 143' TERM HUP

# ---- initramfs (busybox-static + virtio/9p modules), cached per kernel ----
uncompress_module() { # SRC DEST
  case $1 in
    *.ko.xz)  xz -dc -- "$1" >"$2" ;;
    *.ko.zst) zstd -qdc -- "$1" >"$2" ;;
    *.ko.gz)  gzip -dc -- "$1" >"$2" ;;
    *)        cp -- "$1" "$2" ;;
  esac
}

# Modules the guest's /init loads (dependency order, each once): virtio + 9p
# for the shared root, CAN + vcan; the optional CAN protocols when present.
guest_modules() {
  local m out all=
  for m in virtio_pci 9pnet_virtio 9p can can_raw vcan can_bcm can_gw can_isotp can_j1939; do
    if out=$(modprobe -S "$kver" --show-depends "$m" 2>/dev/null); then
      all+=$out$'\n'
    else
      case $m in
        can_bcm|can_gw|can_isotp|can_j1939) ;;
        *) log "kernel $kver has no module $m"; return 1 ;;
      esac
    fi
  done
  printf '%s' "$all" | awk '$1 == "insmod" && !seen[$2]++ { print $2 }'
}

build_initramfs() {
  local init="$here/lib/vcan-initramfs-init.sh" mods key out tmp m b
  [ -f "$init" ] || die "missing $init"
  { mods=$(guest_modules) && [ -n "$mods" ]; } || die "no virtio/9p/vcan modules found for kernel $kver"
  # shellcheck disable=SC2086  # $mods: one path per line, no spaces
  key=$( { cat "$init"; echo "$kver"; stat -L -c '%n %s %Y' "$busybox" $mods; } |
    sha256sum | cut -c1-16)
  out=$cache/initramfs-$kver-$key.cpio
  if [ -s "$out" ]; then echo "$out"; return 0; fi
  tmp=$work/initramfs
  mkdir -p "$tmp/bin" "$tmp/modules" "$tmp/proc" "$tmp/sys" "$tmp/dev" "$tmp/mnt" || return 1
  cp -- "$busybox" "$tmp/bin/busybox" && cp -- "$init" "$tmp/init" &&
    chmod 755 "$tmp/init" "$tmp/bin/busybox" || return 1
  : >"$tmp/modules.order"
  while read -r m; do
    b=${m##*/}; b=${b%%.ko*}.ko
    uncompress_module "$m" "$tmp/modules/$b" || die "cannot unpack module $m"
    echo "$b" >>"$tmp/modules.order"
  done <<<"$mods"
  local cpio=(cpio -o -H newc --quiet)
  command -v cpio >/dev/null 2>&1 || cpio=("$busybox" cpio -o -H newc)
  if ! { (cd "$tmp" && find . -mindepth 1 | LC_ALL=C sort | "${cpio[@]}") >"$out.$$.tmp" 2>"$work/cpio.log" &&
    mv -f "$out.$$.tmp" "$out"; }; then
    cat "$work/cpio.log" >&2
    rm -f "$out.$$.tmp"
    return 1
  fi
  rm -rf "$tmp"
  echo "$out"
}
{ initrd=$(build_initramfs) && [ -s "$initrd" ]; } || die "building the initramfs failed"

# ---- the kernel: uncompressed ELF vmlinux when it has a PVH entry ----
# QEMU boots an ELF vmlinux with a PVH note directly; that skips the
# bzImage's xz decompression, which takes ~3 s under TCG. Falls back to the
# bzImage itself whenever the extraction does not give an ELF file.
is_elf() { [ "$(head -c 4 -- "$1" 2>/dev/null | od -An -c | tr -d ' \n')" = '177ELF' ]; }
boot_image() {
  local out off tool magic spec
  [ "${VCAN_RUN_PVH:-1}" = 1 ] || { echo "$kernel"; return; }
  grep -qx 'CONFIG_PVH=y' "/boot/config-$kver" 2>/dev/null || { echo "$kernel"; return; }
  out=$cache/vmlinux-$kver-$(stat -L -c '%s-%Y' -- "$kernel")
  if [ -s "$out" ]; then echo "$out"; return; fi
  for spec in 'xz:\xfd7zXZ' 'zstd:\x28\xb5\x2f\xfd' 'gzip:\x1f\x8b\x08'; do
    tool=${spec%%:*} magic=${spec#*:}
    command -v "$tool" >/dev/null 2>&1 || continue
    for off in $(LC_ALL=C grep -obUaP "$magic" -- "$kernel" 2>/dev/null | cut -d: -f1 | head -n 4); do
      case $tool in
        xz) tail -c +"$((off + 1))" -- "$kernel" | xz -dc --single-stream ;;
        *)  tail -c +"$((off + 1))" -- "$kernel" | "$tool" -dc ;;
      esac >"$out.$$.tmp" 2>/dev/null
      if is_elf "$out.$$.tmp" && [ "$(stat -c %s -- "$out.$$.tmp")" -gt 1000000 ]; then
        mv -f -- "$out.$$.tmp" "$out" && { echo "$out"; return; }
      fi
    done
  done
  rm -f -- "$out.$$.tmp"
  echo "$kernel"
}
boot_kernel=$(boot_image)

# ---- per-run files: config (read by the guest's busybox sh), the command ----
txq=${VCAN_TXQUEUELEN:-1000}
case $txq in ''|*[!0-9]*) die "VCAN_TXQUEUELEN must be a number" ;; esac
mtu=${VCAN_MTU:-72}
case $mtu in 16|72) ;; *) die "VCAN_MTU must be 16 (classic CAN) or 72 (CAN FD)" ;; esac
hn=$(hostname 2>/dev/null || cat /etc/hostname 2>/dev/null)
hn=${hn//[!A-Za-z0-9.-]/}
{
  echo "ifaces='$ifaces'"
  echo "txqueuelen=$txq"
  echo "mtu=$mtu"
  echo "host_epoch=$(date +%s)"
  echo "host_name='$hn'"
} >"$work/config"

pass_names() {
  local n p
  local fixed=" PATH HOME USER LOGNAME SHELL LANG LANGUAGE TZ TERM CI TMPDIR NO_COLOR \
RUST_LOG RUST_BACKTRACE RUST_MIN_STACK RUSTFLAGS RUSTDOCFLAGS RUSTC RUSTC_WRAPPER \
CARGO LD_LIBRARY_PATH VCAN_RUN_IFACES "
  local prefixes="CARGO_ RUSTUP_ RUST_ NEXTEST_ LC_ ABS_HIL_"
  local extra=" ${VCAN_RUN_ENV:-} "
  for n in $(compgen -e); do
    case $fixed in *" $n "*) echo "$n"; continue ;; esac
    for p in $prefixes; do
      case $n in "$p"*) echo "$n"; continue 2 ;; esac
    done
    for p in $extra; do
      case $p in
        *'*') case $n in "${p%\*}"*) echo "$n"; continue 2 ;; esac ;;
        *) [ "$n" = "$p" ] && { echo "$n"; continue 2; } ;;
      esac
    done
  done
}
{
  echo '# generated by scripts/vcan-run.sh: runs in the guest under env -i bash'
  for n in $(pass_names); do
    printf 'export %s=%q\n' "$n" "${!n}"
  done
  echo 'export VCAN_RUN_IN_GUEST=1'
  printf 'umask %s\n' "$(umask)"
  printf 'cd -- %q || exit 125\n' "$PWD"
  echo 'unset OLDPWD'
  printf 'exec --'
  printf ' %q' "$@"
  printf '\n'
} >"$work/cmd.sh"

# ---- boot ----
qemu_args=(
  -nodefaults -no-user-config
  -accel "${VCAN_RUN_ACCEL:-tcg}" -cpu max -m "$mem" -smp "$smp"
  -kernel "$boot_kernel" -initrd "$initrd"
  -append "console=ttyS0 panic=-1 quiet loglevel=3 vcanrun.dir=$work"
  -display none -monitor none -serial "file:$work/console.log"
  -no-reboot -net none
  -virtfs "local,path=/,mount_tag=hostroot,security_model=$([ "$(id -u)" = 0 ] && echo passthrough || echo none),id=hr,multidevs=remap"
)

follow() { # copy what CMD wrote so far; after qemu has exited, the rest
  # shellcheck disable=SC2034  # the offsets are updated by name in copy_new
  local off_o=0 off_e=0 off_c=0 last=0
  copy_new() { # FILE OFFSETVAR FD
    local size off=${!2}
    size=$(stat -c %s -- "$1" 2>/dev/null) || return 0
    if [ "$size" -gt "$off" ]; then
      dd if="$1" iflag=skip_bytes,count_bytes skip="$off" count="$((size - off))" \
        bs=65536 status=none >&"$3"
      printf -v "$2" %s "$size"
    fi
  }
  while :; do
    [ -e "$work/qemu.exited" ] && last=1
    copy_new "$work/stdout" off_o 1
    copy_new "$work/stderr" off_e 2
    [ "$verbose" = 1 ] && copy_new "$work/console.log" off_c 2
    [ "$last" = 1 ] && return 0
    sleep 0.2
  done
}

start=$(date +%s)
timeout -k 10 "$timeout_s" qemu-system-x86_64 "${qemu_args[@]}" </dev/null >"$work/qemu.log" 2>&1 &
qpid=$!
if [ "$stream" = 1 ]; then follow & fpid=$!; fi
wait "$qpid"
qrc=$?
qpid=
: >"$work/qemu.exited"
if [ -n "$fpid" ]; then wait "$fpid"; fpid=; else follow; fi

status=
[ -f "$work/status" ] && status=$(cat "$work/status")
case $status in
  ''|*[!0-9]*)
    if [ "$qrc" -eq 124 ] || [ "$qrc" -eq 137 ]; then
      log "the guest timed out after ${timeout_s}s (VCAN_RUN_TIMEOUT) and was killed"
      rc=124
    else
      log "the guest died without reporting CMD's exit status (qemu rc $qrc, $(($(date +%s) - start))s)"
      rc=125
    fi
    if [ -s "$work/qemu.log" ]; then log "qemu said:"; tail -n 10 "$work/qemu.log" >&2; fi
    log "guest console (last 30 lines):"
    tail -n 30 "$work/console.log" >&2 2>/dev/null
    exit "$rc"
    ;;
esac
exit "$status"
