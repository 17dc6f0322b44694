#!/usr/bin/env bash
# Install what building dustysph needs on a fresh Debian/Ubuntu machine: the HDF5 C library
# (for the hdf5-metno crate) and pkg-config. Does nothing when they are already there.
set -euo pipefail
if ! command -v cargo >/dev/null 2>&1; then
    echo "error: cargo (Rust) is needed: install it with rustup first" >&2
    exit 1
fi
if pkg-config --exists hdf5 2>/dev/null || [ -e /usr/include/hdf5/serial/hdf5.h ]; then
    exit 0
fi
if ! command -v apt-get >/dev/null 2>&1; then
    echo "error: the HDF5 C library is missing; install libhdf5-dev (or hdf5 with headers) and pkg-config" >&2
    exit 1
fi
SUDO=""
if [ "$(id -u)" != "0" ]; then SUDO="sudo"; fi
echo "installing libhdf5-dev and pkg-config (apt-get)" >&2
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq libhdf5-dev pkg-config >/dev/null
