#!/usr/bin/env bash
# Do two dustysph binaries give the same bits? Runs the bench disc (explicit drag, 40 yr), the
# science-case disc (implicit drag, 10 yr), the disc with the reconstruction (implicit, Picard,
# 50 yr) and the dusty shock with individual steps (implicit, heating), each on 1 and 2 threads
# with both binaries, and compares every dataset of the last HDF5 snapshots with the first
# binary's 1-thread run (about a minute).
# Exit 0 only when all are identical. Usage: scripts/same-bits.sh OLD_BINARY NEW_BINARY
# (build the old one from a worktree: git worktree add /tmp/old REV && cd /tmp/old &&
#  CARGO_TARGET_DIR=/tmp/old-target cargo build --release -p dustysph-cli).
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -eq 2 ] || { echo "usage: $0 OLD_BINARY NEW_BINARY" >&2; exit 2; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
bench=(--set 'setup.n_gas=12500' --set 'setup.n_dust=12500' --set 'setup.R_in="10 au"'
    --set 'setup.R_out="100 au"' --set 'setup.p_index=1.0' --set 'eos.type="locally_isothermal"'
    --set 'eos.q=0.375' --set 'dust.species=[{grain_size="1 cm", grain_density="2.4 g/cm^3"}]'
    --set 'dust.drag="epstein_stokes"' --set 'dust.integration="explicit"'
    --set 'gravity.self_gravity=true' --set 'gravity.opening_angle=0.5' --set 'timestep.individual=true'
    --set 'viscosity.alpha=0.1' --set 'viscosity.beta=0.0' --set 'sph.kernel="quintic"'
    --set 'run.t_end="40 yr"' --set 'run.dt_output="20 yr"' --set setup.relax_iterations=0)
science=(--set 'run.t_end="10 yr"' --set 'run.dt_output="10 yr"' --set setup.relax_iterations=0)
# the implicit drag's other paths: the reconstruction (Picard) on the disc, and the heating of
# an adiabatic gas (the dusty shock), both with individual time steps
recon=(--set 'run.t_end="50 yr"' --set 'run.dt_output="50 yr"' --set setup.relax_iterations=0
    --set dust.reconstruct=true --set setup.n_gas=8000 --set setup.n_dust=8000)
for which in old new; do
    bin=$1
    [ "$which" = new ] && bin=$2
    for threads in 1 2; do
        "$bin" run disc "${bench[@]}" --threads "$threads" --quiet --out "$work/bench-$which-$threads" >/dev/null 2>&1
        "$bin" run disc "${science[@]}" --threads "$threads" --quiet --out "$work/science-$which-$threads" >/dev/null 2>&1
        "$bin" run disc "${recon[@]}" --threads "$threads" --quiet --out "$work/recon-$which-$threads" >/dev/null 2>&1
        "$bin" run dustyshock --set timestep.individual=true --threads "$threads" --quiet \
            --out "$work/shock-$which-$threads" >/dev/null 2>&1
    done
done
python=.venv/bin/python
[ -x "$python" ] || python=python3
"$python" - "$work" <<'PY'
import glob, sys
import h5py, numpy as np
work = sys.argv[1]
last = lambda d: sorted(glob.glob(f"{d}/*.h5"))[-1]
same = True
for case in ("bench", "science", "recon", "shock"):
    ref = last(f"{work}/{case}-old-1")
    for other in ("old-2", "new-1", "new-2"):
        with h5py.File(ref) as a, h5py.File(last(f"{work}/{case}-{other}")) as b:
            diff = []
            a.visititems(lambda name, obj: diff.append(name) if isinstance(obj, h5py.Dataset)
                         and not np.array_equal(obj[()], b[name][()]) else None)
        print(f"{case} {other} vs old-1: " + ("identical" if not diff else "DIFFERENT: " + ", ".join(diff[:5])))
        same &= not diff
sys.exit(0 if same else 1)
PY
