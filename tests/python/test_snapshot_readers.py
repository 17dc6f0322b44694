"""dustysph snapshots open in the field's readers (h5py, swiftsimio) with their units intact."""
import os
import subprocess

import h5py
import numpy as np
import pytest

BIN = os.environ.get("DUSTYSPH_BIN", os.path.join(os.path.dirname(__file__), "..", "..", "target", "release", "dustysph"))
UNIT_ATTRS = [
    "U_M exponent", "U_L exponent", "U_t exponent", "U_I exponent", "U_T exponent",
    "a-scale exponent", "h-scale exponent",
    "Conversion factor to CGS (not including cosmological corrections)",
    "Conversion factor to physical CGS (including cosmological corrections)",
    "Description",
]


@pytest.fixture(scope="module")
def snapshot(tmp_path_factory):
    out = tmp_path_factory.mktemp("sod")
    subprocess.run(
        [BIN, "run", "sod", "--out", str(out), "--quiet", "--set", "setup.nx=16", "--set", "run.t_end=0.02",
         "--set", "run.dt_output=0.01"],
        check=True,
    )
    return out / "sod_00002.h5"


def test_layout_and_units_with_h5py(snapshot):
    with h5py.File(snapshot, "r") as f:
        h = f["Header"].attrs
        assert h["Time"][0] == pytest.approx(0.02, abs=1e-14)
        assert h["Dimension"][0] == 3
        n = h["NumPart_ThisFile"]
        assert len(n) == 7 and n[0] > 0 and n[2] == 0 and n[3] == 0
        box, shift = h["BoxSize"], h["Shift"]
        x = f["PartType0/Coordinates"][:]
        assert x.shape == (n[0], 3)
        assert np.all(x >= 0) and np.all(x < box), "coordinates must lie in [0, BoxSize)"
        # the tube spans x in [-0.5, 0.5] before the shift
        live = f["PartType0/BoundaryFlags"][:] == 0
        assert np.min(x[live, 0] - shift[0]) == pytest.approx(-0.5, abs=0.02)
        for name, ds in f["PartType0"].items():
            for a in UNIT_ATTRS:
                assert a in ds.attrs, f"{name} lacks '{a}'"
        u = f["Units"].attrs
        assert u["Unit length in cgs (U_L)"][0] == pytest.approx(1.496e13)
        assert u["Unit mass in cgs (U_M)"][0] == pytest.approx(1.9891e33)
        g = f["PhysicalConstants/CGS"].attrs["G"][0]
        ut = u["Unit time in cgs (U_t)"][0]
        assert g * 1.9891e33 * ut**2 / 1.496e13**3 == pytest.approx(1.0, rel=1e-12)
        assert f["Parameters"].attrs["run:t_end"] in ("0.02", b"0.02")
        # SWIFT h convention: gamma_K * h_SWIFT = support = 2 h_Phantom (cubic)
        gam = f["HydroScheme"].attrs["Kernel gamma"][0]
        hs = f["PartType0/SmoothingLengths"][:]
        hp = f["PartType0/PhantomSmoothingLengths"][:]
        assert np.allclose(gam * hs, 2 * hp, rtol=1e-6)
        ids = f["PartType0/ParticleIDs"][:]
        assert np.all(np.diff(ids) > 0), "particles stored in id order"


def test_swiftsimio_loads_it(snapshot):
    sw = pytest.importorskip("swiftsimio")
    d = sw.load(str(snapshot))
    with h5py.File(snapshot, "r") as f:
        n = int(f["Header"].attrs["NumPart_ThisFile"][0])
        rho = f["PartType0/Densities"][:]
        ut = f["Units"].attrs["Unit time in cgs (U_t)"][0]
        conv = f["PartType0/Densities"].attrs["Conversion factor to CGS (not including cosmological corrections)"][0]
    assert d.metadata.n_gas == n
    # swiftsimio builds its time unit from U_t rounded to 5 significant digits ("0.15916*yr")
    assert float(d.metadata.time.to("s").value) == pytest.approx(0.02 * ut, rel=1e-4)
    dens = d.gas.densities.to("g/cm**3").value
    assert np.allclose(dens, rho * conv, rtol=1e-5)


def test_sarracen_reads_the_ev_file(snapshot):
    sarracen = pytest.importorskip("sarracen")
    ev = sarracen.read_phantom_ev(str(snapshot.parent / "sod01.ev"))
    assert list(ev.columns[:6]) == ["time", "ekin", "etherm", "emag", "epot", "etot"]
    assert ev["time"].iloc[0] == 0.0 and ev["time"].iloc[-1] == pytest.approx(0.02, abs=1e-14)
    # energy is conserved by the adiabatic run to well below 1e-3 over these few steps
    assert abs(ev["etot"].iloc[-1] / ev["etot"].iloc[0] - 1) < 1e-3
    with h5py.File(snapshot, "r") as f:
        assert ev["npart"].iloc[-1] == f["Header"].attrs["NumPart_ThisFile"][0]


@pytest.fixture(scope="module")
def dusty(tmp_path_factory):
    out = tmp_path_factory.mktemp("dustybox")
    subprocess.run(
        [BIN, "run", "dustybox", "--out", str(out), "--quiet", "--set", "run.t_end=0.01", "--set", "run.dt_output=0.01",
         "--set", 'dust.species=[{grain_size="1 mm"}, {grain_size="1 cm"}]'],
        check=True,
    )
    return out


def test_dust_in_parttype2(dusty):
    with h5py.File(dusty / "dustybox_00001.h5", "r") as f:
        n = f["Header"].attrs["NumPart_ThisFile"]
        d = f["PartType2"]
        assert n[2] == 2 * n[0], "two species on the gas lattice"
        assert set(np.unique(d["DustSpecies"][:])) == {0, 1}
        assert np.allclose(np.unique(d["GrainSizes"][:]) * f["Units"].attrs["Unit length in cgs (U_L)"][0], [0.1, 1.0], rtol=1e-6)
        # constant K = 0.35, rho_g = 1, each species rho_d = 0.5: t_s = 0.5 / (0.35 * 1.5)
        assert np.allclose(d["StoppingTimes"][:], 0.5 / (0.35 * 1.5), rtol=1e-2)
        for name, ds in d.items():
            for a in UNIT_ATTRS:
                assert a in ds.attrs, f"PartType2/{name} lacks '{a}'"
        s = f["DustScheme"].attrs
        assert s["NumSpecies"][0] == 2 and s["EpsteinPrefactor"][0] == pytest.approx(np.sqrt(8 / np.pi))
        assert np.allclose(s["GrainSizes_cgs"], [0.1, 1.0])
        # dust moves along x and has slowed: exact v_d(0.01) = 1 - (2/3)(1 - exp(-1.05 * 0.01)) ... > 0.99
        vx = d["Velocities"][:, 0]
        assert np.all(vx < 1.0) and np.all(vx > 0.99)


def test_swiftsimio_reads_the_dust(dusty):
    sw = pytest.importorskip("swiftsimio")
    d = sw.load(str(dusty / "dustybox_00001.h5"))
    assert d.metadata.n_boundary == 2 * d.metadata.n_gas
    assert d.boundary.velocities.shape[1] == 3


def test_ev_has_dust_columns(dusty):
    sarracen = pytest.importorskip("sarracen")
    ev = sarracen.read_phantom_ev(str(dusty / "dustybox01.ev"))
    for k in ("001", "002"):
        assert f"mdust{k}" in ev.columns and f"pxdust{k}" in ev.columns
    # momentum exchanged between the phases, conserved in total
    assert ev["pxdust001"].iloc[-1] < ev["pxdust001"].iloc[0]
    assert ev["px"].iloc[-1] == pytest.approx(ev["px"].iloc[0], rel=1e-12)


@pytest.fixture(scope="module")
def disc_with_sink(tmp_path_factory):
    out = tmp_path_factory.mktemp("kepler")
    subprocess.run(
        [BIN, "run", "kepler", "--out", str(out), "--quiet", "--set", "setup.n_gas=300", "--set", "run.t_end=0.1",
         "--set", "run.dt_output=0.1", "--set", "gravity.self_gravity=true", "--set", "gravity.softening=0.05",
         "--set", "sinks=[{mass=1.0, accretion_radius=0.5}]"],
        check=True,
    )
    return out


def test_sinks_in_parttype3_and_their_ev(disc_with_sink):
    snap = disc_with_sink / "kepler_00001.h5"
    with h5py.File(snap, "r") as f:
        n = f["Header"].attrs["NumPart_ThisFile"]
        assert n[3] == 1
        s = f["PartType3"]
        assert s["Coordinates"].shape == (1, 3) and s["Masses"][0] >= 1.0
        for name, ds in s.items():
            for a in UNIT_ATTRS:
                assert a in ds.attrs, f"PartType3/{name} lacks '{a}'"
        assert "Potentials" in f["PartType0"]
    sarracen = pytest.importorskip("sarracen")
    ev = sarracen.read_phantom_ev(str(disc_with_sink / "keplerSink0001N01.ev"))
    assert list(ev.columns[:5]) == ["time", "x", "y", "z", "mass"]
    main = sarracen.read_phantom_ev(str(disc_with_sink / "kepler01.ev"))
    assert main["epot"].iloc[0] < 0


def test_swiftsimio_loads_sinks(disc_with_sink):
    sw = pytest.importorskip("swiftsimio")
    d = sw.load(str(disc_with_sink / "kepler_00001.h5"))
    assert d.metadata.n_gas == 300 or d.metadata.n_gas > 250
    assert d.sinks.masses.shape == (1,)
