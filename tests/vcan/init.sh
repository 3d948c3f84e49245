#!/bin/busybox sh
# PID 1 of the vcan test VM (copied into the initramfs by tests/vcan/run.sh).
/bin/busybox --install -s /bin
export PATH=/bin
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev
for m in $(cat /modules.order); do
  insmod /lib/modules/$m.ko || echo "init: insmod $m failed"
done
opts=trans=virtio,version=9p2000.L,msize=512000
mount -t 9p -o $opts,ro,cache=loose hostroot /host || echo "init: mounting the host root failed"
mount -t 9p -o $opts results /results || echo "init: mounting the results share failed"
. /results/env.sh
h=/host
mount -t proc proc $h/proc
mount -t sysfs sys $h/sys
mount -t devtmpfs dev $h/dev
mkdir -p $h/dev/pts $h/dev/shm
ln -sf /proc/self/fd $h/dev/fd
ln -sf /proc/self/fd/0 $h/dev/stdin
ln -sf /proc/self/fd/1 $h/dev/stdout
ln -sf /proc/self/fd/2 $h/dev/stderr
mount -t devpts devpts $h/dev/pts
mount -t tmpfs shm $h/dev/shm
# writable scratch dirs; keep the repo and target dir visible if they live below one of them
for p in "$REPO" "$TARGET"; do mkdir -p /keep$p; mount -o bind $h$p /keep$p; done
mount -t tmpfs tmp $h/tmp
mount -t tmpfs run $h/run
mount -t tmpfs vartmp $h/var/tmp
for p in "$REPO" "$TARGET"; do mkdir -p $h$p; mount -o bind /keep$p $h$p; done
mount -o bind /results $h$RUN
echo "init: guest up after $(cut -d' ' -f1 /proc/uptime) s"
chroot $h /usr/bin/env -i PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
  HOME=/tmp TMPDIR=/tmp RUN="$RUN" /bin/bash "$REPO/tests/vcan/guest.sh"
echo "init: guest.sh exited $?"
sync
poweroff -f
