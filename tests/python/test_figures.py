"""`dustysph plot` and `dustysph study grain-sizes`: the figures exist, are what they claim, and
the SPH maps behind them conserve mass (a wrong 2π or kernel normalisation fails here)."""
import os
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.join(os.path.dirname(__file__), "..", "..")
sys.path.insert(0, os.path.join(ROOT, "python"))
from dustysph import plot  # noqa: E402

BIN = os.environ.get("DUSTYSPH_BIN", os.path.join(ROOT, "target", "release", "dustysph"))
ENV = dict(os.environ, DUSTYSPH_PYTHON=sys.executable)
trapezoid = getattr(np, "trapezoid", None) or np.trapz


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    r = subprocess.run(
        [BIN, "study", "grain-sizes", "--n-gas", "1000", "--n-dust", "1000", "--t-end", "100 yr",
         "--sizes", "1 cm, 1 mm", "--out", str(out), "--quiet", "--threads", "2"],
        env=ENV, capture_output=True, text=True,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    return out, r.stdout


def is_png(path):
    with open(path, "rb") as f:
        return f.read(8) == b"\x89PNG\r\n\x1a\n"


def test_study_writes_every_figure_and_the_summary(study):
    out, stdout = study
    for d in ["s_1cm", "s_1mm"]:
        for fig in ["rz.png", "column.png"]:
            p = out / d / fig
            assert p.exists() and is_png(p) and p.stat().st_size > 20_000, p
        assert sorted(q.name for q in (out / d).glob("*.h5")) == ["disc_00000.h5", "disc_00001.h5"]
    assert is_png(out / "sigma.png")
    rows = [l for l in (out / "summary.txt").read_text().splitlines() if not l.startswith("#")]
    assert rows[0].split()[:2] == ["grain", "R_half"]
    assert [r.split()[0] + " " + r.split()[1] for r in rows[1:]] == ["1 cm", "1 mm"]
    assert "grain-size study" in stdout
    # nothing temporary is left behind
    assert not list(out.rglob("*.tmp*"))


def test_plot_rz_as_pdf_and_column(study):
    out, _ = study
    snap = out / "s_1cm" / "disc_00001.h5"
    pdf = out / "rz.pdf"
    r = subprocess.run([BIN, "plot", "rz", str(snap), "--format", "pdf", "--out", str(pdf)], env=ENV,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert pdf.read_bytes()[:5] == b"%PDF-"
    r = subprocess.run([BIN, "plot", "column", str(snap)], env=ENV, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert is_png(out / "s_1cm" / "disc_00001_column.png")


def test_plot_bad_input_names_the_problem(tmp_path):
    r = subprocess.run([BIN, "plot", "rz", str(tmp_path / "missing.h5")], env=ENV, capture_output=True, text=True)
    assert r.returncode == 2 and "no such file" in r.stderr
    bogus = tmp_path / "bogus.h5"
    bogus.write_bytes(b"not hdf5 at all")
    r = subprocess.run([BIN, "plot", "rz", str(bogus)], env=ENV, capture_output=True, text=True)
    assert r.returncode != 0 and "bogus.h5" in (r.stderr + r.stdout)
    r = subprocess.run([BIN, "plot", "sigma", str(tmp_path)], env=ENV, capture_output=True, text=True)
    assert r.returncode != 0 and "bogus.h5: cannot read" in (r.stderr + r.stdout)
    empty = tmp_path / "empty"
    empty.mkdir()
    r = subprocess.run([BIN, "plot", "sigma", str(empty)], env=ENV, capture_output=True, text=True)
    assert r.returncode != 0 and "no HDF5 snapshots" in (r.stderr + r.stdout)
    r = subprocess.run([BIN, "study", "grain-sizes", "--sizes", "1 parsec-ish", "--out", str(tmp_path / "s")],
                       env=ENV, capture_output=True, text=True)
    assert r.returncode == 2 and "grain_size" in r.stderr
    assert not (tmp_path / "s").exists(), "bad input must stop before anything is written"


def test_maps_conserve_mass(study):
    out, _ = study
    snap = plot.Snapshot(str(out / "s_1cm" / "disc_00000.h5"))
    msun_g = snap.umass
    # r-z: ∫ ρ 2πR dR dz over the plane is the mass (in g) of the particles inside it
    r_edges = np.linspace(0.0, 130.0, 261)
    z_edges = np.linspace(-40.0, 40.0, 161)
    for part in [snap.gas, snap.dust[0]]:
        rc, zc, rho = plot.rz_density(snap, part, r_edges, z_edges)
        dr, dz = (r_edges[1] - r_edges[0]) * snap.au, (z_edges[1] - z_edges[0]) * snap.au
        mass = np.sum(rho * 2.0 * np.pi * rc[None, :] * snap.au * dr * dz)
        assert mass == pytest.approx(part["m"].sum() * msun_g, rel=0.02)
    # column: ∫ Σ dx dy is the mass, face-on and edge-on
    for axes in [(0, 1), (0, 2)]:
        g, sig = plot.column_map(snap, snap.gas, axes, 130.0, n=260)
        d = (g[1] - g[0]) * snap.au
        assert np.sum(sig) * d * d == pytest.approx(snap.gas["m"].sum() * msun_g, rel=0.02)
    # the projected kernel integrates to one
    q = np.linspace(0.0, 2.0, 2001)
    assert trapezoid(2.0 * np.pi * q * plot.column_kernel(q), q) == pytest.approx(1.0, rel=2e-3)
    assert trapezoid(2.0 * np.pi * q * plot.cubic_2d(q), q) == pytest.approx(1.0, rel=1e-3)


def test_study_species_mode_runs_one_disc_with_every_size(tmp_path):
    out = tmp_path / "species"
    r = subprocess.run(
        [BIN, "study", "grain-sizes", "--mode", "species", "--n-gas", "600", "--n-dust", "300", "--t-end", "50 yr",
         "--sizes", "1 cm, 1 mm, 10 um", "--out", str(out), "--quiet", "--threads", "2", "--no-figures"],
        env=ENV, capture_output=True, text=True,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert [p.name for p in out.iterdir() if p.is_dir()] == ["species"]
    snap = plot.Snapshot(str(out / "species" / "disc_00000.h5"))
    assert [round(s, 6) for s in snap.grain_sizes_cm] == [1.0, 0.1, 0.001]
    assert [len(d["m"]) for d in snap.dust] == [300, 300, 300]
    rows = [l.split()[0] + " " + l.split()[1] for l in (out / "summary.txt").read_text().splitlines()[3:]]
    assert rows == ["1 cm", "1 mm", "10 um"]
    assert not list(out.glob("*.png")), "--no-figures draws nothing"
