#!/usr/bin/env bash
# Run every test: the Rust crates (unit, integration, CLI, property tests of the readers), then
# the Python tests in the repository's virtualenv (.venv, made by scripts/setup-python.sh, which
# also builds the package's compiled core): our files opened by sarracen, swiftsimio, yt and our
# own readers, the Python API, the analysis functions, the figures, and docs/python.md's example.
# MPI tests will join here when MPI lands (they report SKIPPED where no MPI is installed).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo test --release
cargo build --release --quiet -p dustysph-cli
bash scripts/setup-python.sh
DUSTYSPH_BIN="$PWD/target/release/dustysph" DUSTYSPH_PYTHON="$PWD/.venv/bin/python" .venv/bin/python -m pytest -q tests/python
