"""dustysph particles render in yt: ``to_yt`` (stream frontend) and the SWIFT frontend.

The projected mass is the same whatever smoothing length yt is given (every kernel integrates
to one), so the mass check cannot catch a kernel of the wrong size. The lattice test does: it
measures the support radius yt used, from the edge of the projected image, and the flatness of
the column density inside.
"""
import os
import subprocess
import sys

import numpy as np
import pytest

yt = pytest.importorskip("yt")
pd = pytest.importorskip("pandas")
h5py = pytest.importorskip("h5py")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "python"))
from dustysph.ytcompat import load_swift, to_yt  # noqa: E402

UNITS = {"udist": 1.496e13, "umass": 1.9891e33, "utime": 5.0226e6}  # au, Msun, G = 1
yt.set_log_level(40)


def frame(pos, mass, h, rho, kind="gas", kernel_support=2.0, vel=None):
    vel = np.zeros_like(pos) if vel is None else vel
    f = pd.DataFrame({"x": pos[:, 0], "y": pos[:, 1], "z": pos[:, 2], "vx": vel[:, 0], "vy": vel[:, 1],
                      "vz": vel[:, 2], "mass": mass, "h": h, "rho": rho})
    f.attrs = {"units": UNITS, "kernel_support": kernel_support, "kind": kind}
    if kind == "dust":
        f.attrs["species"] = 0
    return f


def column(ds, field, width, res, center=(0.0, 0.0, 0.0)):
    """Projected density on a res x res image of the given width (code units), and its pixel size."""
    frb = ds.proj(field, "z").to_frb((width, "code_length"), res, center=list(center))
    return frb[field].to("code_mass/code_length**2").d, width / res


@pytest.mark.parametrize("kind", ["gas", "dust"])
def test_gaussian_blob_projects_to_its_mass(kind):
    rng = np.random.default_rng(3)
    n, m_tot, sigma = 2000, 1e-2, 10.0
    pos = rng.normal(0.0, sigma, (n, 3))
    rho = m_tot / (2 * np.pi * sigma**2) ** 1.5 * np.exp(-(pos**2).sum(axis=1) / (2 * sigma**2))
    mass = np.full(n, m_tot / n)
    vel = rng.normal(0.0, 0.1, (n, 3))
    ds = to_yt(frame(pos, mass, 1.2 * (mass / rho) ** (1 / 3), rho, kind=kind, vel=vel))

    ad = ds.all_data()
    assert ad[kind, "particle_mass"].size == n, "particles lost outside the bbox"
    assert ad[kind, "particle_mass"].sum().to("g").d == pytest.approx(m_tot * UNITS["umass"], rel=1e-12)
    v_cgs = np.sort(ad[kind, "particle_velocity_x"].to("cm/s").d)
    assert np.allclose(v_cgs, np.sort(vel[:, 0]) * UNITS["udist"] / UNITS["utime"], rtol=1e-12)

    width = float(ds.domain_width[0].to("code_length"))
    img, pix = column(ds, (kind, "density"), width, 400, ds.domain_center.to("code_length").d)
    assert img.sum() * pix**2 == pytest.approx(m_tot, rel=0.03)


def lattice(kernel_support, n=13, dx=1.0, hfact=1.2, m=1e-5):
    """Project a cubic lattice: (support radius yt used / h, worst relative error of the interior
    column density, pixel size / h)."""
    g = (np.arange(n) - (n - 1) / 2) * dx
    pos = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    h = hfact * dx
    ds = to_yt(frame(pos, m, h, m / dx**3, kernel_support=kernel_support))
    width = 2 * (g.max() + 2 * kernel_support * h)
    img, pix = column(ds, ("gas", "density"), width, 480)
    c = (np.arange(480) + 0.5) * pix - width / 2
    mid_row = img[240]  # through the lattice column at y = 0
    support = c[mid_row > 0].max() - g.max()
    inner = np.abs(c) < g.max() - 2.5 * dx
    err = np.abs(img[np.ix_(inner, inner)] / (n * m / dx**2) - 1).max()
    return support / h, err, pix / h


def test_smoothing_length_is_the_support_radius():
    support, err, pix = lattice(kernel_support=2.0)
    assert support == pytest.approx(2.0, abs=2 * pix), "yt's kernel support is not 2 h (Phantom)"
    assert err < 0.01, f"interior column density off by {err:.1%} on a lattice"


def test_lattice_check_sees_a_wrong_kernel_size():
    support, err, pix = lattice(kernel_support=1.0)  # h passed as if it were the support radius
    assert support == pytest.approx(1.0, abs=2 * pix) and err > 0.1


BIN = os.environ.get("DUSTYSPH_BIN")
needs_bin = pytest.mark.skipif(not BIN, reason="set DUSTYSPH_BIN to a dustysph binary")


@pytest.fixture(scope="module")
def swift_snapshot(tmp_path_factory):
    out = tmp_path_factory.mktemp("disc")
    subprocess.run([BIN, "run", "disc", "--out", str(out), "--quiet", "--set", "setup.n_gas=1000",
                    "--set", "setup.n_dust=500", "--set", 'run.t_end="10 yr"', "--set", 'run.dt_output="10 yr"',
                    "--set", "output.swift_compat=true"], check=True, capture_output=True)
    return out / "disc_00001.h5"


def gas_from_h5(path):
    with h5py.File(path, "r") as f:
        code = f["Header"].attrs["Code"]
        assert hasattr(code, "decode"), (  # yt.load() of any HDF5 file with a /Header dies otherwise
            "yt calls Header/Code.decode(): write Code as a scalar fixed-length ASCII string, "
            f"not a variable-length one (h5py gives {type(code).__name__})")
        g = f["PartType0"]
        gas = {k: g[k][:] for k in ("Coordinates", "Velocities", "Masses", "PhantomSmoothingLengths", "Densities")}
        return gas, int(f["Header"].attrs["NumPart_ThisFile"][0]), f["Header"].attrs["BoxSize"][:]


@needs_bin
def test_swift_frontend_sees_every_gas_particle(swift_snapshot):
    gas, n_gas, _ = gas_from_h5(swift_snapshot)
    ds = yt.load(str(swift_snapshot))
    ad = ds.all_data()
    assert ad["PartType0", "particle_mass"].size == n_gas
    assert ad["PartType0", "particle_mass"].sum().to("code_mass").d == pytest.approx(gas["Masses"].sum(), rel=1e-10)
    # yt points ("gas", ...) at the last particle type with a density it sets up, in hash order
    others = [p for p in ds.particle_types_raw if p != "PartType0" and (p, "density") in ds.field_info]
    assert not others, f"{others} have a dataset yt calls 'density', so ('gas', 'density') may be theirs"


@needs_bin
def test_load_swift_renders_like_to_yt(swift_snapshot):
    gas, n_gas, box = gas_from_h5(swift_snapshot)
    ds = load_swift(swift_snapshot)
    ad = ds.all_data()
    assert ad["gas", "mass"].size == n_gas
    h_yt = np.sort(ad["gas", "smoothing_length"].to("code_length").d)
    assert np.allclose(h_yt, np.sort(2 * gas["PhantomSmoothingLengths"]), rtol=1e-5)

    ref = to_yt(frame(gas["Coordinates"], gas["Masses"], gas["PhantomSmoothingLengths"], gas["Densities"],
                      vel=gas["Velocities"]), bbox=[[0.0, b] for b in box])
    a, pix = column(ds, ("gas", "density"), 0.6 * box[0], 300, box / 2)
    b, _ = column(ref, ("gas", "density"), 0.6 * box[0], 300, box / 2)
    assert np.abs(a - b).sum() < 1e-3 * b.sum()
    assert b.sum() * pix**2 == pytest.approx(gas["Masses"].sum(), rel=0.03)
