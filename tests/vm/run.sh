#!/usr/bin/env bash
# Boot a tiny VM (QEMU, TCG) whose kernel has the `vivid` virtual capture driver loaded,
# run fovea's checks inside it against that real kernel driver, and report. When the
# fovea binary links libcamera (feature `libcamera`), the same boot also loads `vimc` (the
# kernel's virtual media-controller camera, which libcamera has a pipeline handler for)
# with libcamera's vimc IPA module, for the `guest_libcamera_*` checks.
#
#   FOVEA_BIN=target/debug/fovea FOVEA_GUEST_TEST=target/debug/deps/v4l2_vivid-HASH \
#     tests/vm/run.sh
#
# The initramfs is built from the binaries given (nothing is compiled here): busybox, the
# vivid module and its dependencies (from the kernel package), v4l2-ctl, `fovea`, the
# guest test binary (its `guest_*` tests are the checks), and every shared library `ldd`
# lists for them. /init (tests/vm/init) loads the modules, runs each check under its own
# timeout, prints `FOVEA-VM-RESULT: PASS n/m` (or FAIL) and powers off.
#
# Environment:
#   FOVEA_BIN, FOVEA_GUEST_TEST  the binaries (required)
#   FOVEA_VM_TIMEOUT             seconds for the whole VM run (default 420)
#   FOVEA_VM_CHECKS              space-separated check names to run (default: all)
#   FOVEA_VM_EXPORT_DIR          unpack what the checks left in the guest's /out here
#   FOVEA_VM_WORK                build directory to use and keep (default: a temp dir)
#   FOVEA_VIMC_CACHE             where the vimc module is built once per kernel (default
#                                target/vm-vimc; a second run does not rebuild it)
# Exit: 0 all checks passed; 1 a check failed or no result marker; 2 missing tools.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
repo="$(cd "$here/../.." && pwd)"

missing=()
for tool in qemu-system-x86_64 busybox v4l2-ctl cpio gzip modprobe ldd timeout strip readelf; do
  command -v "$tool" >/dev/null 2>&1 || missing+=("$tool")
done
kver=""
for m in /lib/modules/*/; do
  v="$(basename "$m")"
  if [ -f "/boot/vmlinuz-$v" ] && modprobe -S "$v" --show-depends vivid >/dev/null 2>&1; then
    kver="$v"
  fi
done
[ -n "$kver" ] || missing+=("a kernel with the vivid module (linux-image-amd64)")
if [ ${#missing[@]} -gt 0 ]; then
  echo "vm: missing: ${missing[*]} (scripts/setup-system.sh installs them)" >&2
  exit 2
fi
: "${FOVEA_BIN:?set FOVEA_BIN to the fovea binary}"
: "${FOVEA_GUEST_TEST:?set FOVEA_GUEST_TEST to the guest test binary}"

# Feature `libcamera`: the binary links libcamera, so the guest gets vimc and libcamera.
libcamera_so="$(ldd "$FOVEA_BIN" 2>/dev/null | awk '/libcamera\.so/{print $3; exit}')"
if [ -n "$libcamera_so" ]; then
  # Debian's kernel does not build vimc (CONFIG_VIDEO_VIMC is not set); it builds out of
  # tree in seconds from linux-source's drivers/media/test-drivers/vimc against the
  # headers of the same kernel (scripts/setup-system.sh installs both).
  vimc_cache="${FOVEA_VIMC_CACHE:-$repo/target/vm-vimc}/$kver"
  if [ ! -s "$vimc_cache/vimc.ko" ]; then
    src_tar="$(ls /usr/src/linux-source-*.tar.xz 2>/dev/null | tail -n 1)"
    headers="/usr/src/linux-headers-$kver"
    if [ -z "$src_tar" ] || [ ! -d "$headers" ] || ! command -v make >/dev/null; then
      echo "vm: the libcamera checks need linux-source-6.1, linux-headers-$kver and make \
(scripts/setup-system.sh installs them)" >&2
      exit 2
    fi
    t0=$(date +%s)
    rm -rf "$vimc_cache/src"; mkdir -p "$vimc_cache/src"
    top="$(basename "$src_tar" .tar.xz)"  # linux-source-6.1: the tarball's top directory
    tar -xJf "$src_tar" -C "$vimc_cache/src" "$top/drivers/media/test-drivers/vimc"
    vimc_dir="$vimc_cache/src/$top/drivers/media/test-drivers/vimc"
    if ! make -s -C "$headers" M="$vimc_dir" CONFIG_VIDEO_VIMC=m modules \
      > "$vimc_cache/build.log" 2>&1; then
      cat "$vimc_cache/build.log" >&2
      echo "vm: building vimc failed (log above)" >&2
      exit 1
    fi
    cp "$vimc_dir/vimc.ko" "$vimc_cache/vimc.ko"
    rm -rf "$vimc_cache/src"
    echo "vm: built vimc for $kver in $(( $(date +%s) - t0 ))s ($vimc_cache/vimc.ko)" >&2
  fi
fi

if [ -n "${FOVEA_VM_WORK:-}" ]; then
  work="$FOVEA_VM_WORK"; rm -rf "$work"; mkdir -p "$work"
else
  work="$(mktemp -d /tmp/fovea-vm.XXXXXX)"
  trap 'rm -rf "$work"' EXIT
fi
root="$work/root"
mkdir -p "$root"/{bin,sbin,etc,proc,sys,dev,tmp,out,modules,lib64,work}

# busybox and its applets (the `busybox` name itself is the binary).
cp "$(command -v busybox)" "$root/bin/busybox"
for applet in $(busybox --list); do
  [ "$applet" = busybox ] && continue
  ln -sf busybox "$root/bin/$applet"
done

# vivid and what it needs, in load order.
: > "$root/modules/order"
while read -r cmd path _; do
  [ "$cmd" = insmod ] || continue
  name="$(basename "$path")"
  case "$name" in
    *.ko) cp "$path" "$root/modules/$name" ;;
    *.ko.xz) xz -dc "$path" > "$root/modules/${name%.xz}"; name="${name%.xz}" ;;
    *.ko.zst) zstd -qdc "$path" > "$root/modules/${name%.zst}"; name="${name%.zst}" ;;
    *) echo "vm: unexpected module file $path" >&2; exit 1 ;;
  esac
  echo "$name" >> "$root/modules/order"
done < <(
  modprobe -S "$kver" --show-depends vivid
  # vimc's dependencies (loaded before vivid, harmless); vimc itself is loaded by /init
  # after vivid, so that vivid keeps /dev/video0.
  if [ -n "$libcamera_so" ]; then
    for dep in $(modinfo -F depends "$vimc_cache/vimc.ko" | tr ',' ' '); do
      modprobe -S "$kver" --show-depends "$dep"
    done
  fi
)
# Each module once, in first-needed order.
awk '!seen[$0]++' "$root/modules/order" > "$root/modules/order.tmp"
mv "$root/modules/order.tmp" "$root/modules/order"
extra_libs=()
if [ -n "$libcamera_so" ]; then
  cp "$vimc_cache/vimc.ko" "$root/modules/vimc.ko"
  # libcamera's vimc IPA module with its signature (unstripped: the signature covers the
  # file; without a valid one libcamera runs it isolated through vimc_ipa_proxy, also
  # copied) and its tuning file, at the paths libcamera was built with.
  lcdir="$(readlink -f "$(dirname "$libcamera_so")")/libcamera"  # /usr/lib/…: where libcamera looks
  mkdir -p "$root$lcdir" "$root/usr/share/libcamera/ipa"
  for f in ipa_vimc.so ipa_vimc.so.sign vimc_ipa_proxy; do
    [ -e "$lcdir/$f" ] || { echo "vm: $lcdir/$f missing (libcamera-ipa)" >&2; exit 2; }
    cp -L "$lcdir/$f" "$root$lcdir/$f"
  done
  cp -r /usr/share/libcamera/ipa/vimc "$root/usr/share/libcamera/ipa/vimc"
  extra_libs=("$lcdir/ipa_vimc.so" "$lcdir/vimc_ipa_proxy")
fi

# The binaries, and every library they load (at the same paths) with the loader.
# Debug info would make the initramfs ~10× larger than the guest's memory can unpack.
strip --strip-debug -o "$root/bin/fovea" "$FOVEA_BIN"
strip --strip-debug -o "$root/bin/guest" "$FOVEA_GUEST_TEST"
install -m 755 "$(command -v v4l2-ctl)" "$root/bin/v4l2-ctl"
for bin in "$FOVEA_BIN" "$FOVEA_GUEST_TEST" "$(command -v v4l2-ctl)" "${extra_libs[@]}"; do
  { ldd "$bin" 2>/dev/null || true; } | awk '/=> \//{print $3} /^\s*\/[^ ]*ld-linux/{print $1}'
done | sort -u | while read -r lib; do
  mkdir -p "$root$(dirname "$lib")"
  cp -L "$lib" "$root$lib"
done
# The loader at the path the binaries ask for.
interp="$(readelf -l "$FOVEA_BIN" 2>/dev/null | sed -n 's/.*interpreter: \(.*\)]/\1/p')"
interp="${interp:-/lib64/ld-linux-x86-64.so.2}"
mkdir -p "$root$(dirname "$interp")"
[ -e "$root$interp" ] || cp -L "$interp" "$root$interp"

# Data files `fovea run` reads (calibration): relative to the guest's working directory,
# and installed beside the executable (/bin/fovea finds /share/fovea, as an installed
# fovea finds <prefix>/share/fovea: no path is compiled into the binary).
cp -r "$repo/calib" "$root/work/calib"
mkdir -p "$root/share/fovea"
cp -r "$repo/calib" "$root/share/fovea/calib"
install -m 755 "$here/init" "$root/init"
install -m 755 "$here/vivid-reload" "$root/bin/vivid-reload"
echo "${FOVEA_VM_CHECKS:-}" > "$root/etc/fovea-checks"
# Checks copy what they made (the vivid recording) to /out only when it is wanted.
[ -z "${FOVEA_VM_EXPORT_DIR:-}" ] || touch "$root/etc/fovea-export"

(cd "$root" && find . | cpio -o -H newc --quiet) | gzip -1 > "$work/initrd.gz"
echo "vm: kernel $kver, initramfs $(du -h "$work/initrd.gz" | cut -f1), booting (TCG)" >&2

log="$work/serial.log"
start=$(date +%s)
set +e
timeout -k 5 "${FOVEA_VM_TIMEOUT:-420}" qemu-system-x86_64 \
  -accel tcg -smp 1 -m 512 -nodefaults -display none -no-reboot \
  -serial "file:$log" -serial "file:$work/export.b64" \
  -kernel "/boot/vmlinuz-$kver" -initrd "$work/initrd.gz" \
  -append 'console=ttyS0 quiet panic=-1' </dev/null
qrc=$?
set -e
secs=$(( $(date +%s) - start ))
tr -d '\r' < "$log" > "$log.txt" || true
cat "$log.txt"
echo "vm: qemu exited with status $qrc after ${secs}s" >&2
if [ -n "${FOVEA_VM_EXPORT_DIR:-}" ] && [ -s "$work/export.b64" ]; then
  mkdir -p "$FOVEA_VM_EXPORT_DIR"
  tr -d '\r' < "$work/export.b64" | base64 -d | tar -x -C "$FOVEA_VM_EXPORT_DIR"
  echo "vm: exported to $FOVEA_VM_EXPORT_DIR: $(ls "$FOVEA_VM_EXPORT_DIR" | tr '\n' ' ')" >&2
fi
marker="$(grep -a '^FOVEA-VM-RESULT: ' "$log.txt" | tail -n 1 || true)"
if [ -z "$marker" ]; then
  [ "$qrc" -eq 124 ] && echo "vm: timed out after ${FOVEA_VM_TIMEOUT:-420}s" >&2
  echo "vm: no result marker in the serial log: FAIL" >&2
  exit 1
fi
echo "vm: $marker" >&2
case "$marker" in
  "FOVEA-VM-RESULT: PASS "*) exit 0 ;;
  *) exit 1 ;;
esac
