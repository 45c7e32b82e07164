#!/usr/bin/env bash
# The whole test suite: system packages, formatting, lints, every test. `.ci/run` calls
# exactly this.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup-system.sh
scripts/setup-python.sh
cargo fmt --check
# Every target with every feature CI can build (the default features and more: one lint
# pass, not one per feature set). `opencv` (Debian's OpenCV 4.6, for `fovea bench
# accuracy`) is linted and compiled; the benchmark itself is not run here. `libcamera`
# (libcamera 0.3.2 from bookworm-backports) is linted here and tested below: the suite is
# built with it, so the VM run also checks the libcamera source against vimc.
cargo clippy --all-targets --features opencv,libcamera -- -D warnings
# The library alone, as a crate with `default-features = false` builds it (no CLI crates;
# also the code paths for a build without `libcamera`).
cargo clippy --lib --no-default-features -- -D warnings
if cargo nextest --version >/dev/null 2>&1; then
  cargo nextest run --no-fail-fast --features libcamera
else
  cargo test --no-fail-fast --features libcamera
fi
cargo test --doc --features libcamera
