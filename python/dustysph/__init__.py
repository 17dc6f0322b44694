"""dustysph from Python: read any file a run writes (and Phantom's), analyse it with sarracen's
names, and run simulations in-process on the Rust core.

    import dustysph
    snap = dustysph.read("out/disc_00010.h5")       # or out/disc_00010 (Phantom dump), out/disc01.ev
    sigma, r = dustysph.disc.surface_density(snap.dust[0], r_in=10, r_out=100, bins=30, retbins=True)
    sim = dustysph.Simulation(setup="disc", setup__n_gas=2000, setup__n_dust=2000)
    sim.run(t_end="100 yr")

The readers and analysis are pure Python (numpy, pandas, h5py); ``Simulation`` needs the
compiled core (``pip install .`` from the repository, see docs/python.md).
"""
from . import disc, maps
from .io import ReadError, read, read_ev, read_hdf5, read_phantom
from .maps import render
from .simulation import Simulation
from .snapshot import Quantity, Snapshot

__all__ = ["read", "read_ev", "read_hdf5", "read_phantom", "ReadError", "Snapshot", "Quantity", "Simulation",
           "disc", "maps", "render"]
