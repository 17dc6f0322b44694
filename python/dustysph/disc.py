"""Disc analysis with sarracen's names and signatures (``sarracen.disc``), for dustysph frames
(``dustysph.read(path).gas``, ``.dust[k]``) and SarracenDataFrames alike. Code units
throughout (G = 1 in dustysph's units); radii about ``origin``: None (0, 0, 0), an [x, y, z]
point, or a sinks frame (its first sink, e.g. ``origin=snap.sinks`` for the star).

Radial profiles (``bins`` rings between r_in and r_out, linear or ``log``; cylindrical R or
``geometry='spherical'`` r; ``retbins=True`` also returns the bin midpoints, arithmetic or
geometric for log bins, as sarracen):

* ``surface_density``: Σ_i = (mass in ring i) / π(r_{i+1}² − r_i²), the SPH surface density
  of Lodato & Price (2010, MNRAS 405, 1212) §3.2.6;
* ``azimuthal_average``: the mean of a column over each ring's particles;
* ``angular_momentum``: L_i = Σ_ring m (r − origin) × v (a unit vector per ring by default);
* ``scale_height``: H/R, H the standard deviation (ddof = 1) of each particle's height
  L̂_i · r along its ring's angular-momentum axis, divided by the ring's midpoint radius;
* ``honH``: ⟨h⟩/H per ring, the resolution of the vertical structure.

Rings are (r_i, r_{i+1}], as ``pandas.cut`` makes them, except that the first ring includes
r_in: sarracen's default r_in = min(r) − machine epsilon rounds back to min(r) for r > 1, which
leaves the innermost particle out of every profile; here it is counted.

Maps and particle quantities:

* ``rz_map``: the azimuthal average in (R, z), every particle's mass spread over its ring,
  ρ(R, z) = Σ_j m_j W_2D(|(R, z) − (R_j, z_j)|, h_j) / (2πR) (exact azimuthal average of the
  SPH density for h ≪ R), so ∫∫ ρ 2πR dR dz = M; for another quantity A the mass-weighted
  average ⟨A⟩ = Σ_j m_j A_j W_2D / Σ_j m_j W_2D (splash's and sarracen's density-weighted,
  normalised interpolation; the 2πR cancels);
* ``stokes_number``: St = t_s Ω_K(R), Ω_K = √(G M_* / R³), t_s the dust frame's ``t_s``
  column when it has one (dustysph HDF5 snapshots), otherwise Epstein drag (Epstein 1924;
  Weidenschilling 1977) t_s = ρ_grain s / (ρ_g v_th), v_th = √(8/π) c_s, with ρ_g the SPH
  gas density at the dust particle, Σ_j m_j W_3D(|r − r_j|, h_j) over the gas.

The W are the M4 cubic spline scaled to the frame's kernel support (``attrs['kernel_support']``
× h, 2 for the cubic and for Phantom dumps), as in :mod:`dustysph.maps`.
"""
import warnings

import numpy as np

from .maps import (cubic_2d, cubic_3d, densities, deposit, kernel_support, masses, positions, smoothing_lengths,
                     velocities)


# --- rings ----------------------------------------------------------------------------------

def _get_origin(origin):
    """[x, y, z] of the origin: (0, 0, 0), a point, or the first row of a sinks frame."""
    if origin is None:
        return np.zeros(3)
    if hasattr(origin, "columns"):
        if not len(origin):
            raise ValueError("origin is an empty sinks frame")
        return origin[["x", "y", "z"]].iloc[0].to_numpy(dtype=float)
    if hasattr(origin, "keys") and all(k in origin for k in ("x", "y", "z")):
        return np.array([float(origin[k]) for k in ("x", "y", "z")])
    point = np.asarray(origin, dtype=float)
    if point.shape != (3,):
        raise ValueError(f"origin must be an [x, y, z] point or a sinks frame, not {origin!r}")
    return point


def _radii(data, geometry, origin):
    xyz = positions(data, origin)
    if geometry == "cylindrical":
        return np.hypot(xyz[:, 0], xyz[:, 1])
    if geometry == "spherical":
        return np.linalg.norm(xyz, axis=1)
    raise ValueError("geometry should be either 'cylindrical' or 'spherical'")


def _edges(r, r_in, r_out, bins, log):
    r_in = float(r.min()) if r_in is None else float(r_in)
    r_out = float(r.max()) if r_out is None else float(r_out)
    if not r_out > r_in or (log and r_in <= 0.0):
        raise ValueError(f"need 0 {'<' if log else '<='} r_in < r_out, got r_in = {r_in}, r_out = {r_out}")
    return np.geomspace(r_in, r_out, bins + 1) if log else np.linspace(r_in, r_out, bins + 1)


def _rings(data, r_in, r_out, bins, log, geometry, origin):
    """(ring index per particle, −1 outside; bin edges)."""
    r = _radii(data, geometry, origin)
    edges = _edges(r, r_in, r_out, int(bins), log)
    ring = np.searchsorted(edges, r, side="left") - 1
    ring[r == edges[0]] = 0
    ring[ring >= int(bins)] = -1
    return ring, edges


def _midpoints(edges, log):
    return np.sqrt(edges[:-1] * edges[1:]) if log else 0.5 * (edges[:-1] + edges[1:])


def _ring_sum(ring, values, bins):
    inside = ring >= 0
    return np.bincount(ring[inside], weights=np.asarray(values, float)[inside], minlength=bins)


def _ring_mean(ring, values, bins):
    with np.errstate(invalid="ignore", divide="ignore"):
        return _ring_sum(ring, values, bins) / _ring_sum(ring, np.ones(len(ring)), bins)


def _result(profile, edges, log, retbins):
    return (profile, _midpoints(edges, log)) if retbins else profile


def _check_two_fluid(data):
    p = getattr(data, "params", None) if hasattr(type(data), "params") else None
    if p and int(p.get("ndustsmall", 0) or 0) > 0:
        raise NotImplementedError("a one-fluid (dust-as-mixture) dump: use sarracen.disc.surface_density, "
                                  "which splits each particle's mass by its dust fractions")
    if "itype" in data.columns and data["itype"].nunique() > 1:
        warnings.warn("Surface density being calculated from multiple particle types. Ensure that this is what "
                      "you intend.", UserWarning, stacklevel=3)


# --- radial profiles ------------------------------------------------------------------------

def surface_density(data, r_in=None, r_out=None, bins=300, log=False, geometry="cylindrical", origin=None,
                    retbins=False):
    """Σ per ring [code mass / code length²]: mass in the ring / ring area (Lodato & Price
    2010, §3.2.6); with ``retbins`` also the bin midpoints [code length]."""
    _check_two_fluid(data)
    ring, edges = _rings(data, r_in, r_out, bins, log, geometry, _get_origin(origin))
    area = np.pi * (edges[1:] ** 2 - edges[:-1] ** 2)
    return _result(_ring_sum(ring, masses(data), int(bins)) / area, edges, log, retbins)


def azimuthal_average(data, target, r_in=None, r_out=None, bins=300, log=False, geometry="cylindrical", origin=None,
                      retbins=False):
    """The mean of column ``target`` over each ring's particles (NaN in empty rings)."""
    ring, edges = _rings(data, r_in, r_out, bins, log, geometry, _get_origin(origin))
    return _result(_ring_mean(ring, data[target].to_numpy(dtype=float), int(bins)), edges, log, retbins)


def _ring_angular_momentum(data, ring, bins, origin, unit_vector):
    m = masses(data)[:, None]
    lvec = m * np.cross(positions(data, origin), velocities(data))
    L = np.stack([_ring_sum(ring, lvec[:, k], bins) for k in range(3)], axis=1)
    if unit_vector:
        with np.errstate(invalid="ignore", divide="ignore"):
            L = L / np.linalg.norm(L, axis=1)[:, None]
    return L


def angular_momentum(data, r_in=None, r_out=None, bins=300, log=False, geometry="cylindrical", origin=None,
                     retbins=False, unit_vector=True):
    """(Lx, Ly, Lz) per ring, L = Σ m (r − origin) × v [code units], unit vectors by default
    (NaN in empty rings); with ``retbins`` also the midpoints."""
    origin = _get_origin(origin)
    ring, edges = _rings(data, r_in, r_out, bins, log, geometry, origin)
    L = _ring_angular_momentum(data, ring, int(bins), origin, unit_vector)
    out = (L[:, 0], L[:, 1], L[:, 2])
    return out + (_midpoints(edges, log),) if retbins else out


def _ring_scale_height(data, ring, bins, origin):
    """H per ring: the standard deviation (ddof = 1) of L̂_ring · r."""
    L = _ring_angular_momentum(data, ring, bins, origin, unit_vector=True)
    inside = ring >= 0
    height = np.full(len(ring), np.nan)
    height[inside] = np.einsum("ij,ij->i", L[ring[inside]], positions(data, origin)[inside])
    n = _ring_sum(ring, np.ones(len(ring)), bins)
    mean = _ring_mean(ring, np.where(inside, height, 0.0), bins)
    dev2 = np.where(inside, (height - mean[np.maximum(ring, 0)]) ** 2, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sqrt(_ring_sum(ring, dev2, bins) / np.where(n > 1, n - 1, np.nan))


def scale_height(data, r_in=None, r_out=None, bins=300, log=False, geometry="cylindrical", origin=None,
                 retbins=False):
    """H/R per ring: H the spread (standard deviation) of the heights along the ring's
    angular-momentum axis, R the ring's midpoint (NaN in rings with fewer than 2 particles)."""
    origin = _get_origin(origin)
    ring, edges = _rings(data, r_in, r_out, bins, log, geometry, origin)
    mid = _midpoints(edges, log)
    return _result(_ring_scale_height(data, ring, int(bins), origin) / mid, edges, log, retbins)


def honH(data, r_in=None, r_out=None, bins=300, log=False, geometry="cylindrical", origin=None, retbins=False):
    """⟨h⟩/H per ring: the mean smoothing length (Phantom's h) over the scale height H."""
    origin = _get_origin(origin)
    ring, edges = _rings(data, r_in, r_out, bins, log, geometry, origin)
    H = _ring_scale_height(data, ring, int(bins), origin)
    return _result(_ring_mean(ring, smoothing_lengths(data), int(bins)) / H, edges, log, retbins)


# --- the r-z map ----------------------------------------------------------------------------

def rz_map(data, target="rho", r_bins=64, z_bins=64, r_range=None, z_range=None, origin=None):
    """The azimuthal average of ``target`` on an (R, z) grid: (map [z_bins, r_bins], R edges,
    z edges), code units. For 'rho' ρ(R, z) = Σ_j m_j W_2D / (2πR) [code density], every
    particle's mass spread over its ring, so ∫∫ ρ 2πR dR dz is the mass on the grid; for any
    other column A the mass-weighted ⟨A⟩ = Σ_j m_j A_j W_2D / Σ_j m_j W_2D (NaN where no
    particle reaches). W_2D is the cubic spline at the frame's support. Defaults: R from 0 and
    z symmetric, both reaching every particle's kernel. Mass whose kernel crosses the axis
    (R < 0) is not folded back: it is lost from the map within a smoothing length of R = 0."""
    xyz = positions(data, _get_origin(origin))
    R, z = np.hypot(xyz[:, 0], xyz[:, 1]), xyz[:, 2]
    h = smoothing_lengths(data) * kernel_support(data) / 2.0
    reach = 2.0 * h
    r_range = (0.0, float(np.max(R + reach))) if r_range is None else r_range
    if z_range is None:
        zmax = float(np.max(np.abs(z) + reach))
        z_range = (-zmax, zmax)
    r_edges = np.linspace(r_range[0], r_range[1], int(r_bins) + 1)
    z_edges = np.linspace(z_range[0], z_range[1], int(z_bins) + 1)
    rc, zc = 0.5 * (r_edges[1:] + r_edges[:-1]), 0.5 * (z_edges[1:] + z_edges[:-1])
    m = masses(data)
    mass_rz = deposit(R, z, m, h, rc, zc, cubic_2d)  # mass per unit area of the (R, z) plane
    if target == "rho":
        with np.errstate(divide="ignore", invalid="ignore"):
            return mass_rz / (2.0 * np.pi * rc[None, :]), r_edges, z_edges
    a = data[target].to_numpy(dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        avg = deposit(R, z, m * a, h, rc, zc, cubic_2d) / mass_rz
    return np.where(mass_rz > 0.0, avg, np.nan), r_edges, z_edges


# --- Stokes numbers -------------------------------------------------------------------------

def _pairs(xyz_gas, reach, xyz_dust):
    """(gas index, dust index) of every dust particle inside a gas particle's kernel."""
    try:
        from sklearn.neighbors import KDTree
        found = KDTree(xyz_dust, leaf_size=16).query_radius(xyz_gas, r=reach)
    except ImportError:
        try:
            from scipy.spatial import cKDTree
            found = cKDTree(xyz_dust).query_ball_point(xyz_gas, r=reach)
        except ImportError:  # brute force, in chunks of gas particles
            found = []
            for lo in range(0, len(xyz_gas), 256):
                d = np.linalg.norm(xyz_gas[lo:lo + 256, None, :] - xyz_dust[None, :, :], axis=2)
                found.extend(np.nonzero(row <= r)[0] for row, r in zip(d, reach[lo:lo + 256]))
    counts = np.array([len(f) for f in found], dtype=np.int64)
    gas = np.repeat(np.arange(len(xyz_gas)), counts)
    dust = np.concatenate([np.asarray(f, dtype=np.int64) for f in found]) if counts.sum() else np.zeros(0, np.int64)
    return gas, dust


def gas_density_at(gas, points):
    """The SPH gas density Σ_j m_j W_3D(|r − r_j|, h_j) at ``points`` (N, 3) [code density],
    each gas particle with its own h (the cubic spline at the gas frame's support)."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    xyz = positions(gas)
    h = smoothing_lengths(gas) * kernel_support(gas) / 2.0
    ig, ip = _pairs(xyz, 2.0 * h, points)
    q = np.linalg.norm(points[ip] - xyz[ig], axis=1) / h[ig]
    w = masses(gas)[ig] * cubic_3d(q) / h[ig] ** 3
    return np.bincount(ip, weights=w, minlength=len(points))


def _grain(dust, value, attr, param):
    if value is not None:
        return float(value)
    if attr in dust.attrs:
        return float(dust.attrs[attr])
    p = getattr(dust, "params", None) if hasattr(type(dust), "params") else None
    if p and param in p:
        return float(p[param])
    raise ValueError(f"no {attr} given and none in the dust frame's attrs or params")


def stokes_number(gas, dust, c_s=None, rho_grain=None, grain_size=None, mstar=1.0, G=1.0,
                  epstein_prefactor=np.sqrt(8.0 / np.pi), origin=None, with_dust=False):
    """St = t_s Ω_K(R) per dust particle (dimensionless), Ω_K = √(G mstar / R³), R the
    cylindrical radius about ``origin`` (None: (0, 0, 0); a sinks frame: its first sink).

    t_s is the dust frame's ``t_s`` column where it has one (dustysph HDF5 snapshots: the
    run's smallest pair stopping time with the gas, ``StoppingTimes``); otherwise Epstein drag, t_s = rho_grain · grain_size / (ρ_g · v_th), v_th =
    epstein_prefactor · c_s, ρ_g the SPH gas density at the dust particle. All in code units:
    ``c_s`` the isothermal sound speed (a number, an array per dust particle, or a function
    c_s(R)); ``rho_grain``, ``grain_size`` (the grain radius s) default to the dust frame's
    ``attrs['grain_density']``, ``attrs['grain_size']`` (or sarracen's params graindens,
    grainsize). ``with_dust=True`` uses ρ_g + ρ_d (the dust particle's own density) instead of
    ρ_g, the mixture density of dustysph's drag and of sarracen's stokes_number_2fluid; the
    two agree where ρ_d ≪ ρ_g. The Kwok (1975) supersonic factor is not applied (subsonic
    drift), and unlike sarracen's St = t_s c_s / h, this is the disc's St = t_s Ω_K."""
    xyz = positions(dust, _get_origin(origin))
    R = np.hypot(xyz[:, 0], xyz[:, 1])
    omega = np.sqrt(G * mstar / R**3)
    if "t_s" in dust.columns:
        return dust["t_s"].to_numpy(dtype=float) * omega
    if c_s is None:
        raise ValueError("the dust frame has no t_s column: give c_s (code units) for Epstein drag")
    cs = np.asarray(c_s(R) if callable(c_s) else c_s, dtype=float)
    if cs.ndim and cs.shape != R.shape:
        raise ValueError(f"c_s has {cs.shape[0]} values for {len(R)} dust particles")
    rho = gas_density_at(gas, positions(dust))
    if with_dust:
        rho = rho + densities(dust)
    rho_s = _grain(dust, rho_grain, "grain_density", "graindens")
    size = _grain(dust, grain_size, "grain_size", "grainsize")
    t_s = rho_s * size / (rho * epstein_prefactor * cs)
    return t_s * omega
