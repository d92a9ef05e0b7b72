#!/bin/busybox sh
# /init of the tiny initramfs that scripts/vcan-run.sh boots in QEMU.
#
# Everything here runs from RAM with busybox-static (an exec over 9p costs
# 0.1-0.3 s under TCG, so the guest set-up avoids the shared filesystem):
#  1. insmod the modules listed in /modules.order (virtio, 9p, CAN, vcan;
#     dependency order, computed by modprobe --show-depends at build time);
#  2. mount the host root shared by 9p (mount tag "hostroot") on /mnt and give
#     it the guest's /proc /sys /dev (devtmpfs) plus /dev/pts, /dev/shm, /run
#     (tmpfs; the host's /run is left alone) and cgroup2; /tmp stays the
#     host's /tmp, so files written there are visible on the host;
#  3. create and raise the vcan interfaces (txqueuelen 1000: vcan's default
#     of 10 frames gives ENOBUFS on 1 kHz bursts; MTU 72, so that they
#     carry CAN FD frames too) and lo;
#  4. run the run's cmd.sh with the host's own bash in a chroot on /mnt,
#     with an empty environment (cmd.sh sets cwd, environment, exec's CMD),
#     stdin /dev/null, stdout/stderr into files in the work dir;
#  5. write CMD's exit status to <work>/status, sync, power off.
# The work dir comes from the kernel command line (vcanrun.dir=/tmp/...);
# <work>/config holds ifaces=, txqueuelen=, mtu=, host_epoch=, host_name=.
# Messages go to the serial console (console.log in the work dir).
bb=/bin/busybox
$bb mkdir -p /proc /sys /dev /mnt
$bb mount -t proc proc /proc
$bb mount -t sysfs sysfs /sys
$bb mount -t devtmpfs devtmpfs /dev 2>/dev/null

say() { echo "vcan-init: $*" > /dev/console; }

off() {
  $bb sync
  if [ -e /mnt/proc/sysrq-trigger ]; then echo o > /mnt/proc/sysrq-trigger
  elif [ -e /proc/sysrq-trigger ]; then echo o > /proc/sysrq-trigger
  fi
  $bb sleep 5
  $bb poweroff -f
  exit 1   # init exits -> panic -> panic=-1 reboot -> qemu -no-reboot quits
}

dir=
for arg in $($bb cat /proc/cmdline); do
  case $arg in vcanrun.dir=*) dir=${arg#vcanrun.dir=} ;; esac
done
[ -n "$dir" ] || { say "no vcanrun.dir= on the kernel command line"; off; }

while read -r mod; do
  [ -n "$mod" ] || continue
  $bb insmod "/modules/$mod" || say "insmod $mod failed"
done < /modules.order

if ! $bb mount -t 9p -o trans=virtio,version=9p2000.L,msize=512000,cache=mmap hostroot /mnt; then
  say "mounting the host root by 9p failed"; off
fi
for d in proc sys dev; do
  $bb mount --move "/$d" "/mnt/$d" || say "moving /$d failed"
done
R=/mnt
W=$R$dir
[ -f "$W/config" ] || { say "$dir/config not found on the shared root"; off; }
ifaces=vcan0 txqueuelen=1000 mtu=72 host_epoch='' host_name=''
# shellcheck disable=SC1091
. "$W/config"

# --- a sane system ---
$bb mkdir -p $R/dev/pts $R/dev/shm
$bb mount -t devpts -o gid=5,mode=620,ptmxmode=666 devpts $R/dev/pts
$bb mount -t tmpfs -o mode=1777,nosuid,nodev tmpfs $R/dev/shm
for l in fd:/proc/self/fd stdin:/proc/self/fd/0 stdout:/proc/self/fd/1 \
  stderr:/proc/self/fd/2 ptmx:pts/ptmx core:/proc/kcore; do
  [ -e "$R/dev/${l%%:*}" ] || $bb ln -s "${l#*:}" "$R/dev/${l%%:*}"
done
$bb mount -t tmpfs -o mode=755,nosuid,nodev tmpfs $R/run
$bb mkdir -p $R/run/lock $R/run/user && $bb chmod 1777 $R/run/lock
$bb mount -t cgroup2 cgroup2 $R/sys/fs/cgroup 2>/dev/null
[ -n "$host_name" ] && $bb hostname "$host_name"
# The guest RTC normally gives the right time; never be behind the host.
if [ -n "$host_epoch" ] && [ "$($bb date +%s)" -lt "$host_epoch" ]; then
  $bb date -s "@$host_epoch" >/dev/null || say "cannot set the clock"
fi

# --- SocketCAN interfaces ---
$bb ip link set dev lo up
ok=1
for i in $ifaces; do
  if [ ! -e "/mnt/sys/class/net/$i" ]; then
    $bb ip link add dev "$i" type vcan ||
      $bb chroot $R /usr/bin/env PATH=/usr/sbin:/usr/bin:/sbin:/bin ip link add dev "$i" type vcan ||
      { say "cannot create $i"; ok=0; continue; }
  fi
  echo "$txqueuelen" > "/mnt/sys/class/net/$i/tx_queue_len" || say "cannot set txqueuelen of $i"
  # 72: CAN FD frames as well as classic ones (vcan takes it only while down).
  echo "$mtu" > "/mnt/sys/class/net/$i/mtu" || say "cannot set MTU $mtu of $i"
  $bb ip link set dev "$i" up || { say "cannot set $i up"; ok=0; }
done
[ "$ok" = 1 ] || off

# --- the command ---
$bb env -i $bb chroot $R /bin/bash --noprofile --norc "$dir/cmd.sh" \
  < /dev/null > "$W/stdout" 2> "$W/stderr"
rc=$?
echo "$rc" > "$W/status.tmp" && $bb mv -f "$W/status.tmp" "$W/status"
off
