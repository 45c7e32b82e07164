#!/usr/bin/env bash
# The Python venv tests/record_python.rs runs its independent MCAP reader in: PyPI `mcap`,
# `mcap-protobuf-support`, `protobuf` and Pillow at the versions pinned in
# tests/python/requirements.txt. Idempotent and cached: the venv lives in
# ${CARGO_TARGET_DIR:-target}/py-venv and is rebuilt only when the requirements change.
# Needs python3 with venv (scripts/setup-system.sh installs them) and PyPI once.
set -euo pipefail
cd "$(dirname "$0")/.."
req=tests/python/requirements.txt
venv="${CARGO_TARGET_DIR:-target}/py-venv"
stamp="$venv/.requirements"
if [ -x "$venv/bin/python" ] && [ -f "$stamp" ] && cmp -s "$req" "$stamp"; then
  echo "setup-python: $venv up to date"
  exit 0
fi
command -v python3 >/dev/null || { echo "setup-python: python3 missing (run scripts/setup-system.sh as root)" >&2; exit 1; }
echo "setup-python: building $venv from $req"
python3 -m venv --clear "$venv"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$req"
"$venv/bin/python" -c "import mcap, mcap_protobuf, PIL"
cp "$req" "$stamp"
echo "setup-python: $venv ready"
