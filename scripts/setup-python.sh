#!/usr/bin/env bash
# Create the repository's Python environment (.venv): what the figures (`dustysph plot`,
# `dustysph study`) and the Python tests need (numpy, pandas, h5py, matplotlib, the field's
# readers sarracen, swiftsimio and yt), and the dustysph package itself, installed in editable
# mode with its compiled core (maturin builds crates/dustysph-py into python/dustysph/_core*.so).
# Does nothing that is already done. Needs python3 with the venv module, and cargo.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then
    python3 -m venv .venv
fi
if ! .venv/bin/python -c "import numpy, pandas, h5py, matplotlib, pytest, swiftsimio, sarracen, sklearn, yt, maturin" >/dev/null 2>&1; then
    .venv/bin/python -m pip install --quiet --disable-pip-version-check -r tests/python/requirements.txt
fi
# (re)build the compiled core when the Rust sources are newer than it
core=$(ls python/dustysph/_core*.so 2>/dev/null | head -1 || true)
if [ -z "$core" ] || [ -n "$(find crates -name '*.rs' -newer "$core" -print -quit)" ] || \
   ! .venv/bin/python -c "import dustysph._core" >/dev/null 2>&1; then
    if ! (. .venv/bin/activate && maturin develop --release >.venv/maturin.log 2>&1) || \
       ! .venv/bin/python -c "import dustysph._core" >/dev/null 2>&1; then
        cat .venv/maturin.log >&2
        echo "error: building dustysph._core (maturin develop --release) failed" >&2
        exit 1
    fi
fi
