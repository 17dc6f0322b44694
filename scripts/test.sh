#!/usr/bin/env bash
# Run every test: the Rust workspace (unit, integration, CLI), then the Python tests that open
# dustysph's snapshots with the field's readers (h5py, swiftsimio) in a private virtualenv.
# MPI tests will join here when MPI lands (they report SKIPPED where no MPI is installed).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo test --release --workspace
cargo build --release --quiet -p dustysph-cli
if [ ! -x .venv/bin/python ]; then
    python3 -m venv .venv
fi
.venv/bin/python -m pip install --quiet --disable-pip-version-check -r tests/python/requirements.txt
DUSTYSPH_BIN="$PWD/target/release/dustysph" .venv/bin/python -m pytest -q tests/python
