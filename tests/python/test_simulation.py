"""dustysph.Simulation runs in-process on the Rust core: the same physics as the CLI (the
dustybox's analytic decay), the same configuration keys, checkpoints that continue bit for bit,
snapshots that read back as the arrays in memory, and clear errors for bad input."""
import math
import os
import subprocess

import numpy as np
import pytest

import dustysph

pytest.importorskip("dustysph._core", reason="the compiled core is built by scripts/setup-python.sh")
BIN = os.environ.get("DUSTYSPH_BIN", os.path.join(os.path.dirname(__file__), "..", "..", "target", "release",
                                                 "dustysph"))


def box(**kw):
    return dustysph.Simulation(setup="dustybox", setup__nx=8, dust__K=1.0, **kw)


def test_dustybox_velocity_decays_at_the_analytic_rate():
    sim = box()
    g, d = sim.gas, sim.dust[0]
    rho_g, rho_d = g["rho"].mean(), d["rho"].mean()
    dv0 = d["vx"].mean() - g["vx"].mean()
    t = 0.5
    sim.run(t_end=t)
    assert sim.t == t, "lands on t_end exactly"
    dv = sim.dust[0]["vx"].mean() - sim.gas["vx"].mean()
    # constant K: d(dv)/dt = -K (1/rho_g + 1/rho_d) dv (Laibe & Price 2011)
    want = dv0 * math.exp(-1.0 * (1 / rho_g + 1 / rho_d) * t)
    # after one e-fold: the drag sum over the sliding lattices is biased by up to 0.55% in rate
    # (tests/dustybox.rs), i.e. 0.5% in dv; a factor 2 in K would be off by 170%
    assert dv == pytest.approx(want, rel=1e-2)
    # momentum is exchanged, not made
    p0 = (g["mass"] * g["vx"]).sum() + (d["mass"] * d["vx"]).sum()
    p = (sim.gas["mass"] * sim.gas["vx"]).sum() + (sim.dust[0]["mass"] * sim.dust[0]["vx"]).sum()
    assert p == pytest.approx(p0, rel=1e-12)


def test_keys_and_values_as_in_the_toml_file(tmp_path):
    toml = tmp_path / "box.toml"
    toml.write_text(subprocess.run([BIN, "params", "dustybox", "--set", "setup.nx=8", "--set", "dust.K=1.0"],
                                   capture_output=True, text=True, check=True).stdout)
    a, b = dustysph.Simulation.from_toml(str(toml)), box()
    for k in ("x", "v", "mass", "h", "rho"):
        assert np.array_equal(a.arrays(1)[k], b.arrays(1)[k]), k
    assert a.params == b.params
    c = dustysph.Simulation(setup="dustybox", set={"setup.nx": 8, "dust.K": 1.0})
    assert c.params == b.params
    d = dustysph.Simulation(setup="dustybox", nx=8, K=1.0)  # bare names: one section has each
    assert d.params == b.params
    with pytest.raises(ValueError, match="several sections"):
        dustysph.Simulation(setup="dustybox", name="box")  # run.name and setup.name
    assert b.params["dust:K"] == "1.0"


def test_a_checkpoint_continues_bit_for_bit(tmp_path):
    a = box()
    a.run(t_end=0.1)
    path = a.checkpoint(tmp_path / "box.checkpoint")
    b = dustysph.Simulation.load(path)
    a.run(t_end=0.3)
    b.run(t_end=0.3)
    for phase in (0, 1):
        x, y = a.arrays(phase), b.arrays(phase)
        for k in x:
            assert np.array_equal(x[k], y[k]), (phase, k)
    assert a.steps == b.steps and a.updates == b.updates


def test_snapshots_read_back_as_the_arrays_in_memory(tmp_path):
    sim = box()
    sim.run(t_end=0.05)
    for path in (sim.save(tmp_path / "s.h5"), sim.save(tmp_path / "s_00001")):
        snap = dustysph.read(path)
        assert float(snap.time) == sim.t
        for mine, theirs in ((sim.gas, snap.gas), (sim.dust[0], snap.dust[0])):
            theirs = theirs.sort_values("iorig").reset_index(drop=True)
            for c in ("iorig", "x", "y", "z", "vx", "vy", "vz", "mass"):
                assert np.array_equal(mine[c].to_numpy(), theirs[c].to_numpy()), (path, c)
    mem = sim.snapshot()
    assert len(mem.gas) == len(sim.gas) and mem.dust[0].attrs["grain_size"] > 0


def test_run_with_an_output_directory_writes_what_the_cli_writes(tmp_path):
    sim = box(run__dt_output=0.05)
    steps = sim.run(t_end=0.1, out=tmp_path / "out")
    assert steps > 0
    names = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert "dustybox_00002.h5" in names and "dustybox_00002" in names and "dustybox01.ev" in names
    ev = dustysph.read(str(tmp_path / "out" / "dustybox01.ev"))
    assert ev["time"].iloc[-1] == pytest.approx(0.1)


def test_a_run_from_a_phantom_dump(tmp_path):
    a = box()
    a.run(t_end=0.05)
    dump = a.save(tmp_path / "box_00001", format="phantom")
    b = dustysph.Simulation.from_dump(dump, setup="dustybox", dust__K=1.0)
    assert b.t == a.t
    assert np.array_equal(a.arrays(1)["x"], b.arrays(1)["x"])
    b.run(t_end=0.1)
    assert b.t == 0.1


def test_bad_input_names_the_key():
    with pytest.raises(ValueError, match="setup.nx"):
        dustysph.Simulation(setup="dustybox", setup__nx=1)
    with pytest.raises(ValueError, match="dust.KK"):
        dustysph.Simulation(setup="dustybox", dust__KK=1.0)
    with pytest.raises(ValueError, match="unknown setup|setup.name"):
        dustysph.Simulation(setup="nonsense")
    with pytest.raises(ValueError, match="Phantom|record"):
        dustysph.Simulation.from_dump(os.path.join(os.path.dirname(__file__), "..", "data", "bad", "dump_empty"))
    sim = box()
    with pytest.raises(ValueError, match="only run"):
        sim._c.set(["viscosity.alpha=0.5"])


def test_running_twice_into_one_directory_continues_it(tmp_path):
    sim = box(run__dt_output=0.05)
    sim.run(t_end=0.05, out=tmp_path / "o")
    first = (tmp_path / "o" / "dustybox_00000.h5").read_bytes()
    sim.run(t_end=0.1, out=tmp_path / "o")
    assert (tmp_path / "o" / "dustybox_00000.h5").read_bytes() == first, "snapshot 0 was overwritten"
    snap = dustysph.read(str(tmp_path / "o" / "dustybox_00002.h5"))
    assert float(snap.time) == pytest.approx(0.1)
    assert (tmp_path / "o" / "dustybox02.ev").exists()
