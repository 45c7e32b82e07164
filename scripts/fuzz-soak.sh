#!/usr/bin/env bash
# Soak the corruption fuzzer (tests/fuzz_corruption.rs) far longer than the suite does:
# the same harness with many more cases per target, in the test profile (opt-level 1, the suite's build).
#   FOVEA_FUZZ_CASES  cases per target (default 20000; the suite runs 160-600)
#   FOVEA_FUZZ_SEED   base seed (default: the current time, printed, so a failure can be
#                     rerun with the same seed)
# A failure prints the target, the case and the seed; rerun with those two variables to
# reproduce it.
set -euo pipefail
cd "$(dirname "$0")/.."
export FOVEA_FUZZ_CASES="${FOVEA_FUZZ_CASES:-20000}"
export FOVEA_FUZZ_SEED="${FOVEA_FUZZ_SEED:-$(date +%s)}"
echo "fuzz-soak: FOVEA_FUZZ_SEED=$FOVEA_FUZZ_SEED FOVEA_FUZZ_CASES=$FOVEA_FUZZ_CASES"
exec cargo test --test fuzz_corruption -- --nocapture --test-threads 1 "$@"
