#!/usr/bin/env bash
# Run every test: the Rust crates (unit, integration, CLI, property tests of the readers), then
# the Python tests in the repository's virtualenv (.venv, made by scripts/setup-python.sh, which
# also builds the package's compiled core): our files opened by sarracen, swiftsimio, yt and our
# own readers, the Python API, the analysis functions, the figures, and docs/python.md's example.
# The MPI tests (feature `mpi`: 1, 2 and 4 ranks through mpirun) run where an MPI library is
# installed (setup.sh installs Open MPI unless DUSTYSPH_NO_MPI=1) and report SKIPPED elsewhere.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo test --release
if command -v mpicc >/dev/null 2>&1; then
    cargo test --release -p dustysph-cli --features mpi --test mpi
else
    echo "SKIPPED: the MPI tests (no MPI library; install libopenmpi-dev openmpi-bin libclang-dev)"
fi
cargo build --release --quiet -p dustysph-cli
bash scripts/setup-python.sh
DUSTYSPH_BIN="$PWD/target/release/dustysph" DUSTYSPH_PYTHON="$PWD/.venv/bin/python" .venv/bin/python -m pytest -q tests/python
