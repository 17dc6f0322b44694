#!/usr/bin/env bash
# Build dustysph and run the default job (the built-in science case: the dusty disc)
# into ./output. Extra arguments go to `dustysph run`, e.g. `scripts/run.sh sedov --threads 2`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo build --release --quiet -p dustysph-cli
mkdir -p output
exec target/release/dustysph run --out output "$@"
