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
  libopencv-dev clang  # feature `opencv` (with libclang-dev): bench accuracy times cv::remap (OpenCV 4.6)
  opencv-doc        # OpenCV's sample chessboard photographs (examples/data/left01.jpg…): tests/calib_detect.rs, bench detect
  # tests/v4l2_vivid.rs (tests/vm/): a tiny VM with the kernel's vivid capture driver.
  qemu-system-x86   # runs it (TCG)
  linux-image-amd64 # its kernel, and the vivid module with its dependencies
  busybox-static    # its userland (/init)
  v4l-utils         # v4l2-ctl in the guest: sets and reads back controls
  cpio kmod         # building the initramfs; modprobe --show-depends for the load order
)

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "setup-system: all ${#PACKAGES[@]} packages present"
  exit 0
fi
if [ "$(id -u)" -ne 0 ]; then
  echo "setup-system: missing packages (run as root to install): ${missing[*]}" >&2
  exit 1
fi
echo "setup-system: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
apt-get update -q
apt-get install -y -q --no-install-recommends "${missing[@]}"
