#!/bin/bash
# A sample batch script: the science case's high-resolution disc (2 x 125,000 particles,
# 1e4 yr) on 4 nodes of 2 sockets, one MPI rank per socket, threads inside each rank.
# Build first, on the cluster, against its MPI (module load openmpi, or the site's MPICH):
#     cargo build --release -p dustysph-cli --features mpi
# then submit from the repository root:  sbatch scripts/slurm-disc.sh
# The ranks divide the particles (run.mpi_memory = "auto", docs/mpi.md). The disc's default
# implicit drag stores its pairs: 2 x 125,000 need about 3.4 GB on one process, 2.3 GB per rank
# on 2 (each rank its share of the pairs, plus the setup's whole set until the first step).
#SBATCH --job-name=dustysph-disc
#SBATCH --nodes=4
#SBATCH --ntasks-per-node=2
#SBATCH --cpus-per-task=16
#SBATCH --time=12:00:00
#SBATCH --output=dustysph-disc-%j.log
set -euo pipefail
OUT=${OUT:-runs/disc-hires}
srun --cpu-bind=sockets target/release/dustysph run disc \
    --out "$OUT" --threads "$SLURM_CPUS_PER_TASK" --quiet \
    --set setup.n_gas=125000 --set setup.n_dust=125000 \
    --set 'run.t_end="1e4 yr"' --set 'run.wallclock_limit="11.5 h"'
# a run stopped by the wall-clock limit checkpoints; continue it (on any number of ranks) with
#     srun target/release/dustysph run --restart "$OUT"
