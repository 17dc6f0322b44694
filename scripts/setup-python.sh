#!/usr/bin/env bash
# Create the repository's Python environment (.venv) with what the figures (`dustysph plot`,
# `dustysph study`) and the Python tests need: numpy, h5py, matplotlib, and the field's readers.
# Does nothing when it is already complete. Needs python3 with the venv module.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then
    python3 -m venv .venv
fi
if ! .venv/bin/python -c "import numpy, h5py, matplotlib, pytest, swiftsimio, sarracen" >/dev/null 2>&1; then
    .venv/bin/python -m pip install --quiet --disable-pip-version-check -r tests/python/requirements.txt
fi
