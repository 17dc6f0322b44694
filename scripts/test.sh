#!/usr/bin/env bash
# Run every test: the Rust workspace (unit, integration, CLI), then the Python tests (the
# snapshots opened by the field's readers, h5py and swiftsimio; the figures of `dustysph plot`
# and `dustysph study`) in the repository's virtualenv (.venv, made by scripts/setup-python.sh).
# MPI tests will join here when MPI lands (they report SKIPPED where no MPI is installed).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo test --release --workspace
cargo build --release --quiet -p dustysph-cli
bash scripts/setup-python.sh
DUSTYSPH_BIN="$PWD/target/release/dustysph" DUSTYSPH_PYTHON="$PWD/.venv/bin/python" .venv/bin/python -m pytest -q tests/python
