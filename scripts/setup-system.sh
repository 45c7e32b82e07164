#!/usr/bin/env bash
# Install the Debian 12 packages fovea's build, tests and features need. Idempotent:
# packages already present are not fetched again. Run as root (CI and the dev machines
# are); without root it only reports what is missing.
set -euo pipefail

PACKAGES=(
  pkg-config        # -sys crates find their libraries
  python3 python3-venv  # tests/python: an independent MCAP reader (PyPI `mcap`; scripts/setup-python.sh makes its venv)
  libclang-dev      # feature v4l2 (default): v4l2-sys-mit generates its bindings with bindgen
  linux-libc-dev    # feature v4l2: <linux/videodev2.h> for those bindings
  systemd           # tests/daemon.rs: systemd-analyze verify / security --offline on systemd/fovea.service
  libopencv-dev clang  # feature `opencv` (with libclang-dev): bench accuracy times cv::remap (OpenCV 4.6)
  opencv-doc        # OpenCV's sample chessboard photographs (examples/data/left01.jpg…): tests/calib_detect.rs, bench detect
  # tests/v4l2_vivid.rs (tests/vm/): a tiny VM with the kernel's vivid capture driver.
  # qemu-system-x86 runs it (TCG): added below, from the suite of the installed qemu-utils
  linux-image-amd64 # its kernel, and the vivid module with its dependencies
  busybox-static    # its userland (/init)
  v4l-utils         # v4l2-ctl in the guest: sets and reads back controls
  cpio kmod         # building the initramfs; modprobe --show-depends for the load order
  # tests/vm/run.sh builds the kernel's `vimc` driver out of tree (Debian does not ship it):
  # its source from linux-source-6.1, built against the headers of the VM's kernel.
  linux-source-6.1 xz-utils make gcc
)
# Kernel headers for the VM's kernel (whatever linux-image-amd64 pulled in), added below.
# Feature `libcamera` (crate `libcamera` 0.3) needs libcamera ≥ 0.3: Debian 12 has 0.0.3,
# bookworm-backports 0.3.2. These come from that suite (added here if missing); the VM
# check runs `cam` (libcamera-tools) and libcamera's pipeline handlers and IPA modules.
BACKPORTS=(libcamera-dev libcamera-tools libcamera-ipa)
BACKPORTS_MIN=0.3

installed() { dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q "install ok installed"; }
version_at_least() {
  local v
  v="$(dpkg-query -W -f='${Version}' "$1" 2>/dev/null)" || return 1
  dpkg --compare-versions "$v" ge "$2"
}

missing=()
for p in "${PACKAGES[@]}"; do
  installed "$p" || missing+=("$p")
done
# The headers of every installed kernel image (the VM boots the newest; see tests/vm/run.sh).
for img in /boot/vmlinuz-*; do
  [ -e "$img" ] || continue
  h="linux-headers-${img#/boot/vmlinuz-}"
  installed "$h" || missing+=("$h")
done
missing_bpo=()
# qemu-system-x86 must come from the same suite as qemu-utils when that is installed: some
# machines carry qemu-utils 10 from bookworm-backports, which Breaks bookworm's qemu 7.2
# (`qemu-utils : Breaks: qemu-system-common (< 1:8.0+dfsg-5~)`). Backports' qemu-system-x86
# also needs backports' qemu-system-common/-data and seabios, so it is installed by a second
# `apt-get install -t bookworm-backports`, which prefers that suite for its dependencies.
qemu_bpo=()
if ! installed qemu-system-x86; then
  if installed qemu-utils && dpkg-query -W -f='${Version}' qemu-utils | grep -q '~bpo'; then
    qemu_bpo+=(qemu-system-x86)
  else
    missing+=(qemu-system-x86)
  fi
fi
for p in "${BACKPORTS[@]}"; do
  { installed "$p" && version_at_least "$p" "$BACKPORTS_MIN"; } || missing_bpo+=("$p/bookworm-backports")
done
total=$(( ${#PACKAGES[@]} + ${#BACKPORTS[@]} + 1 ))
if [ ${#missing[@]} -eq 0 ] && [ ${#missing_bpo[@]} -eq 0 ] && [ ${#qemu_bpo[@]} -eq 0 ]; then
  echo "setup-system: all $total packages present"
  exit 0
fi
if [ "$(id -u)" -ne 0 ]; then
  echo "setup-system: missing packages (run as root to install): ${missing[*]} ${missing_bpo[*]}" >&2
  exit 1
fi
export DEBIAN_FRONTEND=noninteractive
if { [ ${#missing_bpo[@]} -gt 0 ] || [ ${#qemu_bpo[@]} -gt 0 ]; } \
  && ! grep -rqs 'bookworm-backports' /etc/apt/sources.list /etc/apt/sources.list.d/; then
  echo "setup-system: adding the bookworm-backports suite"
  cat > /etc/apt/sources.list.d/bookworm-backports.sources <<'SRC'
Types: deb
URIs: http://deb.debian.org/debian
Suites: bookworm-backports
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
SRC
fi
echo "setup-system: installing ${missing[*]} ${missing_bpo[*]} ${qemu_bpo[*]}"
apt-get update -q
if [ $(( ${#missing[@]} + ${#missing_bpo[@]} )) -gt 0 ]; then
  apt-get install -y -q --no-install-recommends "${missing[@]}" "${missing_bpo[@]}"
fi
if [ ${#qemu_bpo[@]} -gt 0 ]; then
  echo "setup-system: qemu-utils is from bookworm-backports; qemu-system-x86 from there too"
  apt-get install -y -q --no-install-recommends -t bookworm-backports "${qemu_bpo[@]}"
fi
# A kernel image installed just now (linux-image-amd64 on a bare machine) needs its headers
# too (the vimc build): a second pass over /boot.
late_headers=()
for img in /boot/vmlinuz-*; do
  [ -e "$img" ] || continue
  h="linux-headers-${img#/boot/vmlinuz-}"
  installed "$h" || late_headers+=("$h")
done
if [ ${#late_headers[@]} -gt 0 ]; then
  echo "setup-system: installing ${late_headers[*]} (for the kernel installed above)"
  apt-get install -y -q --no-install-recommends "${late_headers[@]}"
fi
