#!/usr/bin/env bash
# The whole test suite: system packages, formatting, lints, every test. `.ci/run` calls
# exactly this.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup-system.sh
scripts/setup-python.sh
cargo fmt --check
cargo clippy --all-targets -- -D warnings
# The library alone, as a crate with `default-features = false` builds it (no CLI crates).
cargo clippy --lib --no-default-features -- -D warnings
# Every feature CI can build: `opencv` (Debian's OpenCV 4.6, for `fovea bench accuracy`) is
# linted and compiled; the benchmark itself is not run here.
cargo clippy --all-targets --features opencv -- -D warnings
if cargo nextest --version >/dev/null 2>&1; then
  cargo nextest run --no-fail-fast
else
  cargo test --no-fail-fast
fi
cargo test --doc
