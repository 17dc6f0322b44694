"""dustysph.disc and dustysph.maps (render): profiles and maps against analytic discs (a wrong factor
of 2π, R or a kernel normalisation fails), against sarracen on the same Phantom dump, and
Stokes numbers against the stopping time and against Epstein drag in uniform gas."""
import os
import subprocess
import sys
from statistics import NormalDist

import numpy as np
import pandas as pd
import pytest

ROOT = os.path.join(os.path.dirname(__file__), "..", "..")
sys.path.insert(0, os.path.join(ROOT, "python"))
import dustysph  # noqa: E402
from dustysph import disc  # noqa: E402
from dustysph.maps import (column_density_map, column_kernel, cubic_2d, cubic_3d, projection_map,  # noqa: E402
                             render)
from dustysph.snapshot import AU_CM, frame  # noqa: E402

BIN = os.environ.get("DUSTYSPH_BIN", os.path.join(ROOT, "target", "release", "dustysph"))
UNITS = {"udist": AU_CM, "umass": 1.9891e33, "utime": 5.0227287900823e6}
PLASTIC = 1.324717957244746  # the R2 low-discrepancy sequence in 2D (Roberts 2018): steps 1/p, 1/p²

# the analytic disc: Σ = M / (2π (R_out − R_in) R), H = ASPECT R, Keplerian about (0, 0, 0)
M_DISC, R_IN, R_OUT, ASPECT = 0.01, 1.0, 10.0, 0.05


def sigma_exact(R):
    return M_DISC / (2.0 * np.pi * (R_OUT - R_IN) * R)


def thin_disc(n, h_over_H=0.5, tilt_deg=0.0, kernel_support=2.0):
    """n particles of a disc with Σ ∝ 1/R (R uniform in [R_in, R_out]) and a Gaussian vertical
    profile of H/R = ASPECT, sampled without noise (stratified R, azimuths and Gaussian
    quantiles from the R2 sequence, uncorrelated), h = h_over_H × H; tilted by tilt_deg about x."""
    i = np.arange(n)
    R = R_IN + (R_OUT - R_IN) * (i + 0.5) / n
    phi = 2.0 * np.pi * ((0.5 + i / PLASTIC) % 1.0)
    u = (0.5 + i / PLASTIC**2) % 1.0
    g = np.array([NormalDist().inv_cdf(min(max(x, 1e-9), 1.0 - 1e-9)) for x in u])
    z = ASPECT * R * g
    xyz = np.stack([R * np.cos(phi), R * np.sin(phi), z], axis=1)
    vk = np.sqrt(1.0 / R)
    v = np.stack([-vk * np.sin(phi), vk * np.cos(phi), np.zeros(n)], axis=1)
    if tilt_deg:
        c, s = np.cos(np.radians(tilt_deg)), np.sin(np.radians(tilt_deg))
        rot = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
        xyz, v = xyz @ rot.T, v @ rot.T
    df = pd.DataFrame({"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "vx": v[:, 0], "vy": v[:, 1],
                       "vz": v[:, 2], "mass": np.full(n, M_DISC / n), "h": h_over_H * ASPECT * R})
    df["rho"] = df["mass"] * (1.2 / df["h"]) ** 3
    return frame(df, "gas", units=UNITS, hfact=1.2, kernel_support=kernel_support, time=0.0, params={})


def lattice(n_side=14, dx=0.1, centre=(10.0, 0.0, 0.0), m=1e-6, hfact=1.2):
    """A cubic lattice of equal-mass gas particles: uniform density m / dx³ inside."""
    k = (np.arange(n_side) - (n_side - 1) / 2.0) * dx
    x, y, z = (a.ravel() + c for a, c in zip(np.meshgrid(k, k, k, indexing="ij"), centre))
    df = pd.DataFrame({"x": x, "y": y, "z": z, "vx": 0.0, "vy": 0.0, "vz": 0.0, "mass": m, "h": hfact * dx,
                       "rho": m / dx**3})
    return frame(df, "gas", units=UNITS, hfact=hfact, kernel_support=2.0, time=0.0, params={})


@pytest.fixture(scope="module")
def thin():
    return thin_disc(40_000)


@pytest.fixture(scope="module")
def dump(tmp_path_factory):
    """A dustysph disc run's Phantom dump and HDF5 snapshot at t = 10 yr."""
    if not os.path.exists(BIN):
        pytest.skip(f"no dustysph binary at {BIN} (set DUSTYSPH_BIN)")
    out = tmp_path_factory.mktemp("disc")
    r = subprocess.run([BIN, "run", "disc", "--out", str(out), "--quiet", "--set", "setup.n_gas=2000",
                        "--set", "setup.n_dust=1000", "--set", 'run.t_end="10 yr"', "--set",
                        'run.dt_output="10 yr"'], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    return out / "disc_00001", out / "disc_00001.h5"


# --- (a) the analytic thin disc --------------------------------------------------------------

def test_surface_density_of_the_analytic_disc(thin):
    for log in (False, True):
        sigma, mid = disc.surface_density(thin, r_in=R_IN, r_out=R_OUT, bins=20, log=log, retbins=True)
        if log:  # a log ring's mean Σ is not Σ at its geometric midpoint: compare the ring masses
            edges = np.geomspace(R_IN, R_OUT, 21)
            expect = M_DISC * np.diff(edges) / (R_OUT - R_IN) / (np.pi * np.diff(edges**2))
        else:  # for Σ ∝ 1/R the ring mean is Σ at the ring's midpoint, exactly
            expect = sigma_exact(mid)
        np.testing.assert_allclose(sigma[1:-1], expect[1:-1], rtol=0.01)
    # every particle is counted once with the default range (sarracen drops the innermost)
    sigma, mid = disc.surface_density(thin, bins=30, retbins=True)
    edges = np.linspace(thin_radii(thin).min(), thin_radii(thin).max(), 31)
    assert np.sum(sigma * np.pi * np.diff(edges**2)) == pytest.approx(M_DISC, rel=1e-12)


def thin_radii(data):
    return np.hypot(data["x"], data["y"]).to_numpy()


def test_scale_height_angular_momentum_and_honH_of_the_analytic_disc(thin):
    hr, mid = disc.scale_height(thin, r_in=R_IN, r_out=R_OUT, bins=15, retbins=True)
    np.testing.assert_allclose(hr, ASPECT, rtol=0.02)
    np.testing.assert_allclose(disc.honH(thin, r_in=R_IN, r_out=R_OUT, bins=15), 0.5, rtol=0.03)
    lx, ly, lz = disc.angular_momentum(thin, r_in=R_IN, r_out=R_OUT, bins=15)
    np.testing.assert_allclose(lz, 1.0, atol=1e-5)
    np.testing.assert_allclose(np.hypot(lx, ly), 0.0, atol=5e-3)
    # unnormalised: L of a ring is its mass × √R (G M = 1)
    lz = disc.angular_momentum(thin, r_in=R_IN, r_out=R_OUT, bins=15, unit_vector=False)[2]
    ring_mass = M_DISC / 15
    np.testing.assert_allclose(lz, ring_mass * np.sqrt(mid), rtol=0.01)
    # the mean of a column: h = 0.5 H = 0.025 R, linear in R, so the ring mean is 0.025 × midpoint
    np.testing.assert_allclose(disc.azimuthal_average(thin, "h", r_in=R_IN, r_out=R_OUT, bins=15),
                               0.5 * ASPECT * mid, rtol=1e-3)


def test_scale_height_follows_each_rings_angular_momentum():
    tilted = thin_disc(20_000, tilt_deg=30.0)
    kw = dict(r_in=2.0, r_out=9.0, bins=7, geometry="spherical")
    np.testing.assert_allclose(disc.scale_height(tilted, **kw), ASPECT, rtol=0.04)
    lx, ly, lz = disc.angular_momentum(tilted, **kw)
    np.testing.assert_allclose(ly, -np.sin(np.radians(30.0)), atol=1e-3)
    np.testing.assert_allclose(lz, np.cos(np.radians(30.0)), atol=1e-3)
    # about another origin: the same disc shifted, profiles unchanged
    shifted = tilted.assign(x=tilted["x"] + 3.0)
    sinks = pd.DataFrame({"x": [3.0], "y": [0.0], "z": [0.0]})
    np.testing.assert_allclose(disc.scale_height(shifted, origin=sinks, **kw), disc.scale_height(tilted, **kw),
                               rtol=1e-9)
    with pytest.raises(ValueError, match="geometry"):
        disc.surface_density(tilted, geometry="polar")


# --- (b) against sarracen on a dustysph Phantom dump -----------------------------------------

def test_profiles_agree_with_sarracen(dump):
    sarracen = pytest.importorskip("sarracen")
    phantom, hdf5 = dump
    sdf, sinks = sarracen.read_phantom(str(phantom))  # particles (mass column) and sinks
    gas_sdf = sdf[sdf.itype == 1]
    gas_params_mass = sarracen.read_phantom(str(phantom), separate_types="all")[0]  # params['mass']
    assert gas_params_mass.mcol is None and "mass" in gas_params_mass.params
    ours = dustysph.read(str(phantom))
    from_h5 = dustysph.read(str(hdf5))
    for kw in (dict(r_in=5.0, r_out=120.0, bins=25), dict(r_in=5.0, r_out=120.0, bins=20, log=True)):
        ref, mid = sarracen.disc.surface_density(gas_sdf, retbins=True, **kw)
        assert np.count_nonzero(ref) > 10
        for data in (gas_sdf, gas_params_mass, ours.gas, from_h5.gas):
            sigma, ours_mid = disc.surface_density(data, retbins=True, **kw)
            np.testing.assert_allclose(sigma, ref, rtol=1e-9, atol=1e-12 * ref.max())
            np.testing.assert_allclose(ours_mid, mid, rtol=1e-12)
        for name in ("scale_height", "honH"):
            ref = getattr(sarracen.disc, name)(gas_sdf, **kw)
            assert np.count_nonzero(np.isfinite(ref)) > 10
            for data in (gas_sdf, gas_params_mass, ours.gas):
                np.testing.assert_allclose(getattr(disc, name)(data, **kw), ref, rtol=1e-9, equal_nan=True)
        for a, b in zip(sarracen.disc.angular_momentum(gas_sdf, **kw), disc.angular_momentum(ours.gas, **kw)):
            np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-12, equal_nan=True)
        np.testing.assert_allclose(disc.azimuthal_average(ours.gas, "h", **kw),
                                   sarracen.disc.azimuthal_average(gas_sdf, "h", **kw), rtol=1e-12, equal_nan=True)
    # the default range: the same rings, sarracen missing only the innermost particle
    ref = sarracen.disc.surface_density(gas_sdf, bins=30)
    sigma = disc.surface_density(ours.gas, bins=30)
    np.testing.assert_allclose(sigma[1:], ref[1:], rtol=1e-9)
    r = np.hypot(ours.gas["x"], ours.gas["y"])
    edges = np.linspace(r.min(), r.max(), 31)
    extra = (sigma[0] - ref[0]) * np.pi * (edges[1] ** 2 - edges[0] ** 2)
    assert extra == pytest.approx(0.0, abs=1e-12) or extra == pytest.approx(ours.gas["mass"].iloc[r.argmin()])
    # about the star
    star = ours.sinks
    a = sarracen.disc.surface_density(gas_sdf, r_in=5.0, r_out=120.0, bins=25,
                                      origin=star[["x", "y", "z"]].iloc[0].tolist())
    np.testing.assert_allclose(disc.surface_density(ours.gas, r_in=5.0, r_out=120.0, bins=25, origin=star), a,
                               rtol=1e-9)


# --- (c) the maps hold the mass ----------------------------------------------------------------

def test_rz_map_integrates_to_the_mass():
    # h of many pixels, so nothing is renormalised: the kernel's own normalisation and 2πR count
    puffy = thin_disc(3000, h_over_H=8.0)
    rho, r_edges, z_edges = disc.rz_map(puffy, "rho", r_bins=120, z_bins=80)
    R = 0.5 * (r_edges[1:] + r_edges[:-1])
    mass = np.sum(rho * 2.0 * np.pi * R[None, :]) * np.diff(r_edges)[0] * np.diff(z_edges)[0]
    assert mass == pytest.approx(M_DISC, rel=0.02)
    # a kernel of support 3h is the cubic spline of 1.5 times the h
    wide = thin_disc(3000, h_over_H=8.0 / 1.5, kernel_support=3.0)
    grid = dict(r_bins=60, z_bins=40, r_range=(0.0, 18.0), z_range=(-8.0, 8.0))
    np.testing.assert_allclose(disc.rz_map(wide, **grid)[0], disc.rz_map(puffy, **grid)[0], rtol=1e-9, atol=1e-15)
    # the mass stays where it belongs: ∫ ρ dz is Σ(R) between the edges of the disc
    thin = thin_disc(20_000, h_over_H=0.3)
    rho, r_edges, z_edges = disc.rz_map(thin, r_bins=45, z_bins=160, r_range=(0.0, 11.25), z_range=(-1.2, 1.2))
    R = 0.5 * (r_edges[1:] + r_edges[:-1])
    column = rho.sum(axis=0) * np.diff(z_edges)[0]
    inner = (R > 2.0) & (R < 9.0)
    np.testing.assert_allclose(column[inner], sigma_exact(R[inner]), rtol=0.03)
    # and the midplane density is Σ / (√(2π) H), H/R = 0.05, to the smoothing (h = 0.3 H)
    mid = rho[len(z_edges) // 2 - 1: len(z_edges) // 2 + 1].mean(axis=0)
    expect = sigma_exact(R) / (np.sqrt(2.0 * np.pi) * ASPECT * R)
    ratio = mid[(R > 4.0) & (R < 9.0)] / expect[(R > 4.0) & (R < 9.0)]
    assert np.median(ratio) == pytest.approx(1.0, abs=0.06)


def test_rz_map_of_another_quantity_is_the_mass_weighted_mean():
    puffy = thin_disc(2000, h_over_H=8.0)
    puffy["T"] = 7.5
    ones, _, _ = disc.rz_map(puffy, "T", r_bins=40, z_bins=20)
    assert np.nanmin(ones) == pytest.approx(7.5) and np.nanmax(ones) == pytest.approx(7.5)
    # A = R with one h for all: in the midplane the mass-weighted mean of R_j is the pixel's R
    # (the disc's mass is uniform in R); Σ m A W / (2πR) alone would be A ρ, not A
    flat = puffy.assign(R=np.hypot(puffy["x"], puffy["y"]), h=0.5)
    mean_r, r_edges, _ = disc.rz_map(flat, "R", r_bins=40, z_bins=20, r_range=(0.0, 12.0), z_range=(-1.0, 1.0))
    R = 0.5 * (r_edges[1:] + r_edges[:-1])
    inner = (R > 3.0) & (R < 8.0)
    np.testing.assert_allclose(mean_r[9:11].mean(axis=0)[inner], R[inner], rtol=0.01)


def test_column_density_map_integrates_to_the_mass_face_on_and_edge_on():
    puffy = thin_disc(3000, h_over_H=8.0)
    box = (-13.0, 13.0, -13.0, 13.0)
    for x, y in (("x", "y"), ("x", "z"), ("z", "y")):
        sig = column_density_map(puffy, x=x, y=y, extent=box, pixels=130)
        assert sig.shape == (130, 130)
        assert sig.sum() * (26.0 / 130) ** 2 == pytest.approx(M_DISC, rel=0.02)
    # non-square image, pixels (nx, ny); a kernel of support 3h is the cubic spline of 1.5 h
    wide = thin_disc(3000, h_over_H=8.0 / 1.5, kernel_support=3.0)
    sig = column_density_map(wide, x="x", y="z", extent=(-13, 13, -6, 6), pixels=(104, 48))
    assert sig.shape == (48, 104)
    np.testing.assert_allclose(sig, column_density_map(puffy, x="x", y="z", extent=(-13, 13, -6, 6),
                                                              pixels=(104, 48)), rtol=1e-9, atol=1e-15)
    # face-on, the map is the analytic Σ(R)
    thin = thin_disc(20_000, h_over_H=2.0)
    sig = column_density_map(thin, extent=(-11, 11, -11, 11), pixels=176)
    g = -11 + (np.arange(176) + 0.5) * 22 / 176
    R = np.hypot(*np.meshgrid(g, g))
    for lo in (3.0, 5.0, 7.0):
        ring = (R > lo) & (R < lo + 1.0)
        assert sig[ring].mean() == pytest.approx(sigma_exact(R[ring]).mean(), rel=0.03)


def test_projected_kernel_and_rotation():
    q = np.linspace(0.0, 2.0, 4001)
    trapezoid = getattr(np, "trapezoid", None) or np.trapz
    assert trapezoid(2.0 * np.pi * q * column_kernel(q), q) == pytest.approx(1.0, rel=1e-3)
    assert trapezoid(2.0 * np.pi * q * cubic_2d(q), q) == pytest.approx(1.0, rel=1e-4)
    assert trapezoid(4.0 * np.pi * q**2 * cubic_3d(q), q) == pytest.approx(1.0, rel=1e-4)
    puffy = thin_disc(1500, h_over_H=8.0)
    box = (-12.0, 12.0, -12.0, 12.0)
    # sarracen's Euler angles [z, y, x]: 90° about y puts the old z along the image x
    turned = projection_map(puffy, "rho", extent=box, pixels=60, rotation=[0, 90, 0], rot_origin=[0, 0, 0])
    side = column_density_map(puffy, x="z", y="y", extent=box, pixels=60)
    np.testing.assert_allclose(turned, side, rtol=1e-8, atol=1e-12 * side.max())
    # [90, 0, 0] is 90° about z: a disc centred at x = +4 moves to y = +4
    off = puffy.assign(x=puffy["x"] + 4.0)
    turned = projection_map(off, "rho", extent=box, pixels=60, rotation=[90, 0, 0], rot_origin=[0, 0, 0])
    moved = column_density_map(off.assign(x=-off["y"], y=off["x"]), extent=box, pixels=60)
    np.testing.assert_allclose(turned, moved, rtol=1e-8, atol=1e-12 * moved.max())


# --- (d) Stokes numbers --------------------------------------------------------------------------

def test_stokes_number_from_the_stopping_time_column():
    rng = np.random.default_rng(3)
    dust = pd.DataFrame({"x": rng.uniform(2, 9, 50) + 1.0, "y": rng.uniform(-5, 5, 50), "z": 0.01,
                         "mass": 1e-7, "h": 0.1, "rho": 1e-9, "t_s": rng.uniform(0.1, 10.0, 50)})
    star = pd.DataFrame({"x": [1.0], "y": [0.0], "z": [0.3], "m": [2.0]})
    st = disc.stokes_number(None, dust, mstar=2.0, G=1.0, origin=star)
    R = np.hypot(dust["x"] - 1.0, dust["y"])
    np.testing.assert_allclose(st, dust["t_s"] * np.sqrt(2.0 / R**3), rtol=1e-13)


def test_stokes_number_in_uniform_gas_is_epsteins():
    dx, m = 0.1, 1e-6
    gas = lattice(dx=dx, m=m)
    rho0 = m / dx**3
    rng = np.random.default_rng(7)
    pts = np.array([10.0, 0.0, 0.0]) + rng.uniform(-0.3, 0.3, (40, 3))
    dust = frame(pd.DataFrame({"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2], "mass": 1e-8, "h": 0.2,
                               "rho": 1e-3 * rho0}), "dust", grain_size=6.7e-14, grain_density=4.0e6,
                 kernel_support=2.0)
    np.testing.assert_allclose(disc.gas_density_at(gas, pts), rho0, rtol=0.01)
    c_s = 0.05
    R = np.hypot(pts[:, 0], pts[:, 1])
    expect = 4.0e6 * 6.7e-14 / (rho0 * np.sqrt(8.0 / np.pi) * c_s) * np.sqrt(1.0 / R**3)
    st = disc.stokes_number(gas, dust, c_s=c_s)
    np.testing.assert_allclose(st, expect, rtol=0.02)
    # the sound speed as an array or a function of R; explicit grain properties; the mixture density
    np.testing.assert_allclose(disc.stokes_number(gas, dust, c_s=np.full(40, c_s)), st, rtol=1e-13)
    np.testing.assert_allclose(disc.stokes_number(gas, dust, c_s=lambda r: c_s * (r / r)), st, rtol=1e-13)
    np.testing.assert_allclose(disc.stokes_number(gas, dust, c_s=c_s, rho_grain=8.0e6, grain_size=6.7e-14), 2 * st,
                               rtol=1e-13)
    np.testing.assert_allclose(disc.stokes_number(gas, dust, c_s=c_s, with_dust=True), st / 1.001, rtol=0.02)
    with pytest.raises(ValueError, match="c_s"):
        disc.stokes_number(gas, dust)


# --- (e) render draws ----------------------------------------------------------------------------

def test_render_returns_axes_and_writes_a_png(tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.axes import Axes

    puffy = thin_disc(1500, h_over_H=4.0)
    sinks = pd.DataFrame({"x": [0.0], "y": [0.0], "z": [0.0], "m": [1.0]})
    fig, axs = plt.subplots(1, 3, figsize=(12, 4))
    ax = render(puffy, "rho", ax=axs[0], log_scale=True, sinks=sinks, x_pixels=80)
    assert isinstance(ax, Axes) and ax is axs[0]
    img = ax.images[0].get_array()
    # cgs: g/cm² and au axes
    code = column_density_map(puffy, extent=ax.images[0].get_extent(), pixels=80)
    np.testing.assert_allclose(np.asarray(img), code * UNITS["umass"] / UNITS["udist"] ** 2, rtol=1e-12)
    assert ax.get_xlabel() == "x [au]" and len(ax.collections) == 1
    render(puffy, "rho", ax=axs[1], rotation=[0, 90, 0], units="code", cbar=False, x_pixels=60)
    render(puffy, "rho", ax=axs[2], xsec=0.0, x_pixels=60, xlim=(-11, 11), ylim=(-11, 11))
    out = tmp_path / "render.png"
    fig.savefig(out, dpi=60)
    plt.close(fig)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 5000


def test_cross_section_of_uniform_gas_in_cgs():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dx, m = 0.1, 1e-6
    gas = lattice(dx=dx, m=m)
    fig, ax = plt.subplots()
    render(gas, "rho", xsec=0.0, ax=ax, xlim=(9.8, 10.2), ylim=(-0.2, 0.2), x_pixels=20)
    img = np.asarray(ax.images[0].get_array())
    plt.close(fig)
    rho_cgs = m / dx**3 * UNITS["umass"] / UNITS["udist"] ** 3
    np.testing.assert_allclose(img, rho_cgs, rtol=0.02)
