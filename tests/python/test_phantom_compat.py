"""Our Phantom dumps open in sarracen (columns, dtypes, per-type masses, header values, a render)
and in dustysph's own reader; a dump written by sarracen's writer starts a dustysph run; a round
trip HDF5 -> Phantom dump -> HDF5 keeps every particle's state; damaged files are refused."""
import os
import struct
import subprocess

import h5py
import numpy as np
import pytest

import dustysph

ROOT = os.path.join(os.path.dirname(__file__), "..", "..")
BIN = os.environ.get("DUSTYSPH_BIN", os.path.join(ROOT, "target", "release", "dustysph"))
BAD = os.path.join(ROOT, "tests", "data", "bad")
G_PHANTOM = 6.672041e-8


def run(*args):
    r = subprocess.run([BIN, *args], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    return r


@pytest.fixture(scope="module")
def disc(tmp_path_factory):
    """A two-species disc with self-gravity and a star, 10 yr; the star's accretion radius is
    inside the disc's inner edge so that no particle is accreted at the output step (the
    neighbours of a particle accreted there keep the h of their last density evaluation)."""
    out = tmp_path_factory.mktemp("disc")
    run("run", "disc", "--out", str(out), "--quiet", "--set", "setup.n_gas=1500", "--set", "setup.n_dust=600",
        "--set", 'dust.species=[{grain_size="1 mm"}, {grain_size="1 cm"}]', "--set", "gravity.self_gravity=true",
        "--set", 'run.t_end="10 yr"', "--set", 'run.dt_output="10 yr"', "--set", 'setup.accretion_radius="2 au"')
    return out


def test_sarracen_reads_our_dump(disc):
    sarracen = pytest.importorskip("sarracen")
    dump = str(disc / "disc_00001")
    gas, d1, d2, sinks = sarracen.read_phantom(dump, separate_types="all")
    for df in (gas, d1, d2):
        assert df["itype"].dtype == np.int8 and df["h"].dtype == np.float32 and df["iorig"].dtype == np.int64
        for c in ("x", "y", "z", "vx", "vy", "vz"):
            assert df[c].dtype == np.float64
        assert list(df.columns[:5]) == ["itype", "iorig", "x", "y", "z"]
        assert [c for c in df.columns if c.startswith("dustfrac")] == ["dustfrac", "dustfrac_2"]
    assert set(gas["itype"]) == {1} and set(d1["itype"]) == {7} and set(d2["itype"]) == {8}
    assert len(sinks) == 1 and len(sinks.columns) == 33
    p = gas.params
    assert p["ntypes"] == 28 and p["ndustlarge"] == 2 and p["ndustsmall"] == 0 and p["idust"] == 7
    assert p["nparttot"] == len(gas) + len(d1) + len(d2)
    assert p["npartoftype"] == len(gas) and p["npartoftype_7"] == len(d1) and p["npartoftype_8"] == len(d2)
    assert abs(G_PHANTOM * p["umass"] * p["utime"] ** 2 / p["udist"] ** 3 - 1) < 1e-12, "G = 1 in Phantom's units"
    assert p["grainsize"] * p["udist"] == pytest.approx(0.1, rel=1e-12)
    assert p["grainsize_2"] * p["udist"] == pytest.approx(1.0, rel=1e-12)
    assert p["graindens"] * p["umass"] / p["udist"] ** 3 == pytest.approx(3.0, rel=1e-12)
    assert "+dust" in p.get("fileident", "+dust") and "+1dust" not in str(p.get("fileident", ""))
    # per-type masses equal the HDF5 snapshot's particle masses
    ours = dustysph.read(str(disc / "disc_00001.h5"))
    assert p["massoftype"] == ours.gas["mass"].iloc[0] and np.all(ours.gas["mass"] == p["massoftype"])
    assert p["massoftype_7"] == ours.dust[0]["mass"].iloc[0] and p["massoftype_8"] == ours.dust[1]["mass"].iloc[0]
    assert p["time"] == float(ours.time)
    # sarracen's density from h agrees with our SPH density to the h-rho solver's tolerance
    gas.calc_density()
    g = ours.gas.set_index("iorig").loc[gas["iorig"]]
    assert np.allclose(gas["rho"], g["rho"], rtol=2e-3)
    ax = gas.render("rho", xlim=(-60, 60), ylim=(-60, 60), log_scale=True)
    assert ax is not None


def test_our_reader_gives_the_same_particles_from_the_dump_and_the_hdf5(disc):
    a = dustysph.read(str(disc / "disc_00001.h5"))
    b = dustysph.read(str(disc / "disc_00001"))
    assert a.source == "hdf5" and b.source == "phantom"
    for x, y in [(a.gas, b.gas)] + list(zip(a.dust, b.dust)):
        x, y = x.sort_values("iorig").reset_index(drop=True), y.sort_values("iorig").reset_index(drop=True)
        for c in ("iorig", "x", "y", "z", "vx", "vy", "vz", "mass"):
            assert np.array_equal(x[c].to_numpy(), y[c].to_numpy()), c
        assert np.allclose(x["h"], y["h"], rtol=1e-7), "h travels as real*4"
        assert x.attrs["kind"] == y.attrs["kind"]
    for x, y in zip(a.dust, b.dust):
        assert x.attrs["grain_size_cm"] == pytest.approx(y.attrs["grain_size_cm"], rel=1e-14)
    for c in ("x", "y", "z", "m", "h", "vx", "vy", "vz", "spinz", "maccreted"):
        assert np.array_equal(a.sinks[c].to_numpy(), b.sinks[c].to_numpy()), c


def test_sarracens_writer_starts_a_dustysph_run(disc, tmp_path):
    sarracen = pytest.importorskip("sarracen")
    sdf, sinks = sarracen.read_phantom(str(disc / "disc_00001"), separate_types="sinks")
    written = tmp_path / "from_sarracen_00000"
    sarracen.write_phantom(str(written), sdf, sinks)
    snap = dustysph.read(str(written))
    assert len(snap.gas) == (sdf["itype"] == 1).sum() and len(snap.dust) == 2
    out = tmp_path / "cont"
    t0 = float(sdf.params["time"])
    run("run", "disc", "--from", str(written), "--out", str(out), "--quiet", "--set", f"run.t_end={t0 * 1.001!r}",
        "--set", f"run.dt_output={t0!r}", "--set", 'run.name="cont"')
    first = dustysph.read(str(out / "cont_00000.h5"))
    assert float(first.time) == t0
    want = sdf[sdf["itype"] == 1].sort_values("iorig")
    got = first.gas.sort_values("iorig")
    assert np.array_equal(got["iorig"].to_numpy(), want["iorig"].to_numpy())
    assert np.array_equal(got["x"].to_numpy(), want["x"].to_numpy())
    assert (out / "cont_00001.h5").exists()


def test_hdf5_to_phantom_to_hdf5_keeps_every_particle(disc, tmp_path):
    """The run's snapshot and the one a run started from its Phantom dump writes at the same time."""
    t = float(dustysph.read(str(disc / "disc_00001.h5")).time)
    out = tmp_path / "rt"
    run("run", "disc", "--from", str(disc / "disc_00001"), "--out", str(out), "--quiet",
        "--set", f"run.t_end={t * 1.0001!r}", "--set", 'run.name="rt"', "--set", "gravity.self_gravity=true")
    with h5py.File(disc / "disc_00001.h5") as a, h5py.File(out / "rt_00000.h5") as b:
        assert a["Header"].attrs["Time"][0] == b["Header"].attrs["Time"][0]
        for g in ("PartType0", "PartType2", "PartType3"):
            ia, ib = a[g]["ParticleIDs"][:], b[g]["ParticleIDs"][:]
            assert np.array_equal(np.sort(ia), np.sort(ib)), f"{g}: same particles"
            oa, ob = np.argsort(ia), np.argsort(ib)
            for name in ("PhantomCoordinates", "Velocities", "Masses"):
                assert np.array_equal(a[g][name][:][oa], b[g][name][:][ob]), f"{g}/{name} changed"
            if g != "PartType3":
                ha, hb = a[g]["PhantomSmoothingLengths"][:][oa], b[g]["PhantomSmoothingLengths"][:][ob]
                # h travels as real*4 and is then solved again with the h-rho relation (tolh 1e-4)
                assert np.allclose(ha, hb, rtol=3e-4)
                rho = "Densities" if g == "PartType0" else "DustDensities"
                assert np.allclose(a[g][rho][:][oa], b[g][rho][:][ob], rtol=1e-3)
        for name in ("AccretionRadii", "AccretedMasses", "Spins"):
            assert np.array_equal(a["PartType3"][name][:], b["PartType3"][name][:]), name
        for k in ("Unit length in cgs (U_L)", "Unit mass in cgs (U_M)", "Unit time in cgs (U_t)"):
            assert a["Units"].attrs[k][0] == b["Units"].attrs[k][0]
        assert np.array_equal(a["DustScheme"].attrs["GrainSizes_cgs"], b["DustScheme"].attrs["GrainSizes_cgs"])
        pa, pb = a["Parameters"].attrs, b["Parameters"].attrs
        for k in ("eos:type", "eos:cs0", "eos:r0", "eos:q", "eos:radius"):
            assert pa[k] == pb[k], k


def test_multi_block_dumps_read_in_sarracen_and_dustysph(tmp_path):
    """Dumps split into blocks (as MPI runs and files above 2 GiB are) read as one."""
    sarracen = pytest.importorskip("sarracen")
    out = tmp_path / "blocks"
    run("run", "disc", "--out", str(out), "--quiet", "--set", "setup.n_gas=500", "--set", "setup.n_dust=200",
        "--set", 'run.t_end="1 yr"', "--set", 'run.dt_output="1 yr"', "--set", "output.phantom_max_block=150")
    dump = str(out / "disc_00001")
    with open(dump, "rb") as f:
        data = f.read()
    sdf, sinks = sarracen.read_phantom(dump, separate_types="sinks")
    assert sdf.params["nblocks"] == 5 and len(sdf) == 700 and len(sinks) == 1
    ours = dustysph.read(dump)
    assert len(ours.gas) == 500 and len(ours.dust[0]) == 200 and len(ours.sinks) == 1
    h5 = dustysph.read(str(out / "disc_00001.h5"))
    assert np.array_equal(np.sort(ours.gas["iorig"]), np.sort(h5.gas["iorig"]))
    assert len(data) > 0


@pytest.mark.parametrize("name", sorted(n for n in os.listdir(BAD) if not n.startswith("checkpoint_is_a_dump")))
def test_every_bad_file_is_refused_by_name(name):
    path = os.path.join(BAD, name)
    with pytest.raises(dustysph.ReadError) as e:
        dustysph.read(path)
    assert name in str(e.value)


def test_a_truncated_or_damaged_hdf5_snapshot_is_refused(disc, tmp_path):
    good = (disc / "disc_00001.h5").read_bytes()
    cut = tmp_path / "cut.h5"
    cut.write_bytes(good[: len(good) // 2])
    with pytest.raises(dustysph.ReadError, match="cut.h5"):
        dustysph.read(str(cut))
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = np.arange(3)
    with pytest.raises(dustysph.ReadError, match="foreign.h5.*not a dustysph"):
        dustysph.read(str(foreign))
    rng = np.random.default_rng(1)
    for _ in range(20):
        b = bytearray(good)
        for i in rng.integers(0, len(b), size=8):
            b[i] ^= 0xFF
        p = tmp_path / "flipped.h5"
        p.write_bytes(bytes(b))
        try:
            snap = dustysph.read(str(p))
        except dustysph.ReadError as e:
            assert "flipped.h5" in str(e)
        else:
            assert len(snap.gas) > 0  # damage in bytes the reader does not use


def test_read_detects_each_kind(disc):
    with pytest.raises(dustysph.ReadError, match="Simulation.load"):
        dustysph.read(str(sorted(disc.glob("*.checkpoint"))[-1]))
    assert isinstance(dustysph.read(str(disc / "disc_00001")), dustysph.Snapshot)
    ev = dustysph.read(str(disc / "disc01.ev"))
    assert list(ev.columns[:6]) == ["time", "ekin", "etherm", "emag", "epot", "etot"]
    assert ev["time"].iloc[-1] == pytest.approx(float(dustysph.read(str(disc / "disc_00001")).time), rel=1e-10)
    with open(disc / "disc_00001", "rb") as f:
        assert struct.unpack("<i", f.read(4))[0] == 24


def test_accreted_particles_stay_in_the_dump_with_negative_h(tmp_path):
    sarracen = pytest.importorskip("sarracen")
    out = tmp_path / "acc"
    run("run", "disc", "--out", str(out), "--quiet", "--set", "setup.n_gas=1000", "--set", "setup.n_dust=400",
        "--set", 'setup.accretion_radius="14 au"', "--set", 'run.t_end="5 yr"', "--set", 'run.dt_output="5 yr"')
    with h5py.File(out / "disc_00001.h5") as f:
        n_acc = int(f["PartType3/NumberAccreted"][0])
        n_live = int(f["Header"].attrs["NumPart_ThisFile"][0] + f["Header"].attrs["NumPart_ThisFile"][2])
    assert n_acc > 10, "the test needs accretion"
    everything = sarracen.read_phantom(str(out / "disc_00001"), separate_types=None, ignore_inactive=False)
    assert (everything["h"] < 0).sum() == n_acc
    assert len(everything) == n_live + n_acc + 1, "+1: the sink row"
    live = sarracen.read_phantom(str(out / "disc_00001"), separate_types=None)
    assert len(live) == n_live + 1, "sarracen drops them by default (+1: the sink row)"
    ours = dustysph.read(str(out / "disc_00001"))
    assert len(ours.gas) + len(ours.dust[0]) == n_live
    # the accreted mass is in the sink, and the dump's accreted particles carry the same mass
    dead = everything[everything["h"] < 0]
    assert dead["mass"].sum() == pytest.approx(ours.sinks["maccreted"].iloc[0], rel=1e-12)
    # and a run started from this dump starts with the live particles only
    run("run", "disc", "--from", str(out / "disc_00001"), "--out", str(tmp_path / "c"), "--quiet",
        "--set", 'run.t_end="6 yr"', "--set", 'run.dt_output="1 yr"')
    first = dustysph.read(str(tmp_path / "c" / "disc_00000.h5"))
    assert len(first.gas) + len(first.dust[0]) == n_live
