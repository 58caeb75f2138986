#!/usr/bin/env bash
# The slipmap test suite: installs the Python third-party peers (MCAP readers, CycloneDDS) into
# .venv, then runs every Rust test in release mode. Interop tests need the venv and fail when it is
# missing under CI=true (they skip with a message otherwise).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
.venv/bin/pip install --quiet --disable-pip-version-check -r tests/requirements.txt
export SLIPMAP_PYTHON="$PWD/.venv/bin/python"
cargo test --release --workspace
