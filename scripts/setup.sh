#!/usr/bin/env bash
# Install what building dustysph needs on a fresh Debian/Ubuntu machine: the HDF5 C library
# (for the hdf5-metno crate) and pkg-config, and for the `mpi` feature and its tests Open MPI
# and libclang (DUSTYSPH_NO_MPI=1 leaves them out). Does nothing when they are already there.
set -euo pipefail
if ! command -v cargo >/dev/null 2>&1; then
    echo "error: cargo (Rust) is needed: install it with rustup first" >&2
    exit 1
fi
have_hdf5() { pkg-config --exists hdf5 2>/dev/null || [ -e /usr/include/hdf5/serial/hdf5.h ]; }
# MPI (the `mpi` feature and its tests): Open MPI, and libclang for the bindings' generator
have_mpi() { command -v mpirun >/dev/null 2>&1 && command -v mpicc >/dev/null 2>&1 && ls /usr/lib/llvm-*/lib/libclang*.so* >/dev/null 2>&1; }
if have_hdf5 && { have_mpi || [ "${DUSTYSPH_NO_MPI:-0}" = "1" ]; }; then
    exit 0
fi
if ! command -v apt-get >/dev/null 2>&1; then
    if have_hdf5; then
        echo "note: no MPI library and no apt-get: the MPI tests will be skipped (install Open MPI or MPICH, and libclang)" >&2
        exit 0
    fi
    echo "error: the HDF5 C library is missing; install libhdf5-dev (or hdf5 with headers) and pkg-config" >&2
    exit 1
fi
SUDO=""
if [ "$(id -u)" != "0" ]; then SUDO="sudo"; fi
PACKAGES="libhdf5-dev pkg-config"
if [ "${DUSTYSPH_NO_MPI:-0}" != "1" ]; then PACKAGES="$PACKAGES libopenmpi-dev openmpi-bin libclang-dev"; fi
echo "installing $PACKAGES (apt-get)" >&2
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $PACKAGES >/dev/null
