"""SPH images of particle data: column density and cross-section maps, drawn with sarracen's
argument names (``render(data, target, x, y, xsec=, rotation=, log_scale=, ...)``).

Every map is an SPH interpolation with each particle's own smoothing length (Price 2007,
"SPLASH", PASA 24, 159, §3; the same sums as sarracen's ``interpolate_3d_proj`` and
``interpolate_3d_cross``):

* column density (line-of-sight integral of ρ, ``xsec=None``)
  Σ(x, y) = Σ_j m_j F(|r⊥ − r⊥_j| / h_j) / h_j²,  F(q) = ∫ W_3D(√(q² + s²)) ds,
  the kernel integrated exactly along the line of sight (tabulated once; ∫ F 2πq dq = 1);
* column of another quantity A: Σ_j (m_j / ρ_j) A_j F(q) / h_j²;
* cross section at z = xsec: ρ(x, y) = Σ_j m_j W_3D(|r − r_j| / h_j) / h_j³ (and
  Σ_j (m_j / ρ_j) A_j W_3D / h_j³ for A).

The kernel is the M4 cubic spline scaled to the run's support: a particle's h (Phantom's
convention) reaches ``kernel_support`` × h (``data.attrs['kernel_support']``, 2 for the cubic
spline and for Phantom dumps). That is exact for the cubic kernel, dustysph's default; the
quintic and Wendland shapes differ by a few per cent inside h. A sarracen kernel object
(``sarracen.kernels.QuinticSplineKernel()``...) may be passed instead: its own shape and
radius (in units of h) are used.

Column maps conserve mass: a particle whose kernel is barely resolved by the pixels
(h < 2 pixels) is renormalised so that its pixels hold exactly m_j, and one that falls
between pixel centres puts its mass in the nearest pixel. Cross sections are point samples.

Accepted data: dustysph frames (``dustysph.read(path).gas``, ``.dust[k]``: columns
``x, y, z, mass, h, rho``, attrs with ``units``, ``hfact``, ``kernel_support``) and
SarracenDataFrames (``xcol``... detected, mass from ``params['mass']`` where there is no
mass column, units from ``params['udist']`` and ``params['umass']``).
"""
import functools
import math

import numpy as np

from .snapshot import AU_CM

#: Phantom's default kernel support in units of h (M4 cubic spline).
DEFAULT_SUPPORT = 2.0


# --- the particle data ----------------------------------------------------------------------

def _column(data, kind, default):
    """The column holding ``kind`` ('x', 'mass', ...): sarracen's detected one, else ``default``."""
    name = getattr(data, f"{kind}col", None) if hasattr(type(data), f"{kind}col") else None
    return name if name is not None else default


def params_of(data):
    """The frame's metadata: ``data.attrs`` (dustysph) over ``data.params`` (sarracen)."""
    out = dict(getattr(data, "params", None) or {}) if hasattr(type(data), "params") else {}
    out.update(data.attrs.get("params", {}) if isinstance(data.attrs.get("params"), dict) else {})
    out.update({k: v for k, v in data.attrs.items() if k != "params"})
    return out


def positions(data, origin=None):
    """(N, 3) positions [code length], relative to ``origin`` (an [x, y, z] point) if given."""
    cols = [_column(data, c, c) for c in ("x", "y", "z")]
    xyz = data[cols].to_numpy(dtype=float)
    return xyz if origin is None else xyz - np.asarray(origin, dtype=float)


def velocities(data):
    """(N, 3) velocities [code units]."""
    return data[[_column(data, f"v{c}", f"v{c}") for c in "xyz"]].to_numpy(dtype=float)


def masses(data):
    """Particle masses [code mass]: the mass column, or sarracen's ``params['mass']``."""
    name = _column(data, "m", "mass")
    if name in data.columns:
        return data[name].to_numpy(dtype=float)
    p = params_of(data)
    if "mass" not in p:
        raise KeyError("no mass column and no params['mass'] in this frame")
    return np.full(len(data), float(p["mass"]))


def smoothing_lengths(data):
    """Smoothing lengths h [code length], Phantom's convention (|h|: Phantom flags dead particles with h < 0)."""
    return np.abs(data[_column(data, "h", "h")].to_numpy(dtype=float))


def densities(data):
    """ρ [code density]: the rho column, else ρ = m (hfact / h)³ (Phantom's h–ρ relation)."""
    name = _column(data, "rho", "rho")
    if name in data.columns:
        return data[name].to_numpy(dtype=float)
    hfact = float(params_of(data).get("hfact", 1.2))
    return masses(data) * (hfact / smoothing_lengths(data)) ** 3


def kernel_support(data):
    """The support radius in units of h: ``data.attrs['kernel_support']`` (2 for Phantom's cubic)."""
    return float(data.attrs.get("kernel_support", DEFAULT_SUPPORT))


def units_of(data):
    """(udist [cm], umass [g]) per code unit, from attrs['units'] or sarracen's params."""
    p = params_of(data)
    u = p.get("units") if isinstance(p.get("units"), dict) else p
    if "udist" not in u or "umass" not in u:
        raise ValueError("the frame carries no units (udist, umass): use units='code'")
    return float(u["udist"]), float(u["umass"])


# --- kernels --------------------------------------------------------------------------------

def _m4(q):
    q = np.asarray(q, dtype=float)
    return np.where(q < 1.0, 1.0 - 1.5 * q**2 + 0.75 * q**3, np.where(q < 2.0, 0.25 * (2.0 - q) ** 3, 0.0))


def cubic_2d(q):
    """The M4 cubic spline in 2D with support q < 2 (normalised: ∫ W 2πq dq = 1)."""
    return _m4(q) * 10.0 / (7.0 * math.pi)


def cubic_3d(q):
    """The M4 cubic spline in 3D with support q < 2 (normalised: ∫ W 4πq² dq = 1)."""
    return _m4(q) / math.pi


def _column_table(w3d, radius, n=1000, samples=1001):
    """F(q) = 2 ∫_0^√(R² − q²) W_3D(√(q² + s²)) ds on n points of [0, R] (trapezoid, samples
    points per chord, so the integrand's end is exact)."""
    q = np.linspace(0.0, radius, n)
    t = np.linspace(0.0, 1.0, samples)
    s = np.sqrt(np.maximum(radius**2 - q**2, 0.0))[:, None] * t[None, :]
    w = w3d(np.sqrt(q[:, None] ** 2 + s**2))
    ds = s[:, 1] - s[:, 0]
    f = 2.0 * ds * (w.sum(axis=1) - 0.5 * (w[:, 0] + w[:, -1]))
    return q, f


_CUBIC_Q, _CUBIC_F = _column_table(cubic_3d, 2.0)


def column_kernel(q):
    """The cubic spline integrated along the line of sight, F(q) (zero beyond q = 2)."""
    return np.interp(q, _CUBIC_Q, _CUBIC_F, right=0.0)


class Kernel:
    """A kernel shape for the maps: ``w2d``, ``w3d``, ``column`` (functions of q), its
    ``radius`` (in units of its own h) and ``hscale``, turning a particle's h into that h."""

    def __init__(self, w2d, w3d, column, radius, hscale=1.0):
        self.w2d, self.w3d, self.column, self.radius, self.hscale = w2d, w3d, column, radius, hscale


@functools.lru_cache(maxsize=8)
def _sarracen_column(kernel_type):
    k = kernel_type()
    return _column_table(lambda q: k.w(q, 3), float(k.get_radius()))


def kernel_for(data, kernel=None):
    """The Kernel of the maps: the cubic spline at the frame's support (``kernel=None``), or a
    sarracen kernel object's own shape and radius."""
    if kernel is None:
        return Kernel(cubic_2d, cubic_3d, column_kernel, 2.0, kernel_support(data) / 2.0)
    if not (hasattr(kernel, "w") and hasattr(kernel, "get_radius")):
        raise TypeError(f"kernel must be None or a sarracen kernel (with w and get_radius), not {kernel!r}")
    qt, ft = _sarracen_column(type(kernel))
    return Kernel(lambda q: kernel.w(np.asarray(q, float), 2), lambda q: kernel.w(np.asarray(q, float), 3),
                  lambda q: np.interp(q, qt, ft, right=0.0), float(kernel.get_radius()))


# --- deposition on a pixel grid ------------------------------------------------------------

def deposit(xs, ys, weights, h, grid_x, grid_y, kernel, radius=2.0):
    """Σ_j w_j kernel(|r − r_j| / h_j) / h_j² on the (uniform) pixel centres grid_x × grid_y,
    as an array [len(grid_y), len(grid_x)]. ``kernel`` is a 2-D profile of support ``radius``
    normalised to ∫ kernel 2πq dq = 1, so each particle adds w_j to ∫∫ map dx dy; a kernel
    barely resolved by the pixels (h < 2 pixels) is renormalised so that it adds exactly w_j."""
    out = np.zeros((len(grid_y), len(grid_x)))
    dx, dy = grid_x[1] - grid_x[0], grid_y[1] - grid_y[0]
    for xj, yj, wj, hj in zip(xs, ys, weights, h):
        r = radius * hj
        i0, i1 = np.searchsorted(grid_x, [xj - r, xj + r])
        j0, j1 = np.searchsorted(grid_y, [yj - r, yj + r])
        if i1 <= i0 or j1 <= j0:
            # no pixel centre inside the kernel: all of it in the nearest pixel
            i, j = int(round((xj - grid_x[0]) / dx)), int(round((yj - grid_y[0]) / dy))
            if 0 <= i < len(grid_x) and 0 <= j < len(grid_y):
                out[j, i] += wj / (dx * dy)
            continue
        gx, gy = grid_x[i0:i1], grid_y[j0:j1]
        w = kernel(np.sqrt((gx[None, :] - xj) ** 2 + (gy[:, None] - yj) ** 2) / hj)
        total = w.sum() * dx * dy / hj**2
        norm = 1.0 / total if total > 0.0 and hj < 2.0 * max(dx, dy) else 1.0
        out[j0:j1, i0:i1] += wj * norm * w / hj**2
    return out


def _slice(xs, ys, dz, weights, h, grid_x, grid_y, w3d, radius):
    """Σ_j w_j W_3D(√(|r⊥ − r⊥_j|² + dz_j²) / h_j) / h_j³ at the pixel centres (point samples)."""
    out = np.zeros((len(grid_y), len(grid_x)))
    for xj, yj, zj, wj, hj in zip(xs, ys, dz, weights, h):
        r2 = (radius * hj) ** 2 - zj**2
        if r2 <= 0.0:
            continue
        r = math.sqrt(r2)
        i0, i1 = np.searchsorted(grid_x, [xj - r, xj + r])
        j0, j1 = np.searchsorted(grid_y, [yj - r, yj + r])
        if i1 <= i0 or j1 <= j0:
            continue
        gx, gy = grid_x[i0:i1], grid_y[j0:j1]
        q = np.sqrt((gx[None, :] - xj) ** 2 + (gy[:, None] - yj) ** 2 + zj**2) / hj
        out[j0:j1, i0:i1] += wj * w3d(q) / hj**3
    return out


# --- maps -----------------------------------------------------------------------------------

_AXES = ("x", "y", "z")


def _axes(x, y, z=None):
    """Indices of the image's x, y and line-of-sight axes among (x, y, z)."""
    for a in (x, y):
        if a not in _AXES:
            raise ValueError(f"axes must be among {_AXES}, not {a!r}")
    if x == y:
        raise ValueError(f"x and y are the same axis ({x!r})")
    if z is None or z in (x, y):
        z = next(a for a in _AXES if a not in (x, y))
    return _AXES.index(x), _AXES.index(y), _AXES.index(z)


def _rotation(rotation):
    """A scipy Rotation from sarracen's forms: Euler angles [z, y, x] in degrees, or a Rotation."""
    from scipy.spatial.transform import Rotation
    if isinstance(rotation, Rotation):
        return rotation
    return Rotation.from_euler("zyx", rotation, degrees=True)


def _rot_origin(xyz, rot_origin, m=None):
    """sarracen's rotation centre: the midpoint of the data (default), 'com', or a point."""
    if rot_origin is None or (isinstance(rot_origin, str) and rot_origin == "midpoint"):
        return 0.5 * (xyz.min(axis=0) + xyz.max(axis=0))
    if isinstance(rot_origin, str) and rot_origin == "com":
        return np.average(xyz, axis=0, weights=m)
    point = np.asarray(rot_origin, dtype=float)
    if point.shape != (3,):
        raise ValueError("rot_origin should be an [x, y, z] point, 'com' or 'midpoint'")
    return point


def view(data, x="x", y="y", z="z", rotation=None, rot_origin=None, origin=None):
    """Image coordinates (u, v, w) [code length] of the particles: positions relative to
    ``origin``, rotated as sarracen does (about ``rot_origin``), then the axes x, y and the
    line of sight z picked. Returns (u, v, w, the rotation applied to points, or None)."""
    xyz = positions(data, origin)
    apply = None
    if rotation is not None:
        rot, centre = _rotation(rotation), _rot_origin(xyz, rot_origin, masses(data))

        def apply(p):
            return rot.apply(np.atleast_2d(p) - centre) + centre

        xyz = apply(xyz)
    i, j, k = _axes(x, y, z)
    return xyz[:, i], xyz[:, j], xyz[:, k], apply


def _extent(u, v, extent):
    """(xmin, xmax, ymin, ymax): the given one, or the particles' bounds (sarracen's default)."""
    if extent is None:
        extent = (u.min(), u.max(), v.min(), v.max())
    extent = tuple(float(e) for e in extent)
    if len(extent) != 4 or extent[1] <= extent[0] or extent[3] <= extent[2]:
        raise ValueError(f"extent must be (xmin, xmax, ymin, ymax) with xmin < xmax, ymin < ymax: {extent}")
    return extent


def _pixels(pixels, extent):
    """(nx, ny): an int n gives n pixels along x and square pixels along y."""
    if np.ndim(pixels) == 0:
        nx = int(pixels)
        pixels = (nx, int(np.rint(nx * (extent[3] - extent[2]) / (extent[1] - extent[0]))))
    nx, ny = (int(p) for p in pixels)
    if nx < 2 or ny < 2:
        raise ValueError(f"an image needs at least 2 × 2 pixels, not {nx} × {ny}")
    return nx, ny


def pixel_centres(extent, pixels):
    """The pixel centres (gx, gy) of an image of ``pixels`` = (nx, ny) over ``extent``."""
    nx, ny = pixels
    dx, dy = (extent[1] - extent[0]) / nx, (extent[3] - extent[2]) / ny
    return extent[0] + (np.arange(nx) + 0.5) * dx, extent[2] + (np.arange(ny) + 0.5) * dy


def _weights(data, target):
    """m_j for the density, (m_j / ρ_j) A_j for another quantity."""
    m = masses(data)
    if target == "rho":
        return m
    if target not in data.columns:
        raise KeyError(f"no column {target!r} to render")
    return m / densities(data) * data[target].to_numpy(dtype=float)


def projection_map(data, target="rho", x="x", y="y", extent=None, pixels=256, kernel=None, rotation=None,
                   rot_origin=None, origin=None):
    """The line-of-sight integral of ``target`` on the image [ny, nx] (row 0 at ymin), code
    units: for 'rho' the column density Σ [code mass / code length²]."""
    u, v, _, _ = view(data, x, y, None, rotation, rot_origin, origin)
    extent = _extent(u, v, extent)
    gx, gy = pixel_centres(extent, _pixels(pixels, extent))
    k = kernel_for(data, kernel)
    return deposit(u, v, _weights(data, target), smoothing_lengths(data) * k.hscale, gx, gy, k.column, k.radius)


def column_density_map(data, x="x", y="y", extent=None, pixels=256, kernel=None, rotation=None, rot_origin=None,
                       origin=None):
    """The column density Σ(x, y) = ∫ ρ dz [code mass / code length²] on pixels [ny, nx] over
    ``extent`` = (xmin, xmax, ymin, ymax) [code length] (default: the particles' bounds);
    ``pixels`` = n (n along x, square pixels) or (nx, ny); ``origin`` shifts the positions
    first (e.g. the star); x='x', y='z' is the edge-on view of a disc in the x-y plane.
    Σ summed over the pixels × pixel area is the mass of the particles inside the image."""
    return projection_map(data, "rho", x, y, extent, pixels, kernel, rotation, rot_origin, origin)


def cross_section_map(data, target="rho", x="x", y="y", z="z", xsec=0.0, extent=None, pixels=256, kernel=None,
                      rotation=None, rot_origin=None, origin=None):
    """``target`` (ρ [code density] for 'rho') in the plane z = xsec, on pixels [ny, nx]."""
    u, v, w, _ = view(data, x, y, z, rotation, rot_origin, origin)
    extent = _extent(u, v, extent)
    gx, gy = pixel_centres(extent, _pixels(pixels, extent))
    k = kernel_for(data, kernel)
    return _slice(u, v, w - xsec, _weights(data, target), smoothing_lengths(data) * k.hscale, gx, gy, k.w3d,
                  k.radius)


# --- orientation helpers --------------------------------------------------------------------

def _angular_momentum_axis(data, origin=None):
    m = masses(data)[:, None]
    axis = np.sum(m * np.cross(positions(data, origin), velocities(data)), axis=0)
    norm = np.linalg.norm(axis)
    if norm == 0.0:
        raise ValueError("the particles have no angular momentum: no disc plane to align with")
    return axis / norm


def face_on(data, origin=None):
    """The rotation (a scipy Rotation, for ``render(rotation=...)``) that turns the particles'
    total angular momentum along +z: the disc seen face-on in x-y."""
    from scipy.spatial.transform import Rotation
    return Rotation.align_vectors([[0.0, 0.0, 1.0]], [_angular_momentum_axis(data, origin)])[0]


def edge_on(data, origin=None):
    """The rotation that turns the total angular momentum along +y: in the x-y image the disc
    is seen edge-on, its midplane horizontal."""
    from scipy.spatial.transform import Rotation
    return Rotation.align_vectors([[0.0, 1.0, 0.0]], [_angular_momentum_axis(data, origin)])[0]


# --- the figure -----------------------------------------------------------------------------

def render(data, target="rho", x="x", y="y", z="z", xsec=None, kernel=None, x_pixels=None, y_pixels=None,
           xlim=None, ylim=None, cmap="gist_heat", cbar=True, ax=None, rotation=None, log_scale=False, units="cgs",
           sinks=None, **kwargs):
    """Draw an SPH image of ``data`` on ``ax`` (default: the current Axes) and return the Axes.

    With ``xsec=None`` the line-of-sight integral along z (for 'rho' the column density),
    otherwise the cross section at z = xsec (for 'rho' the volume density). x, y, z name the
    image axes among 'x', 'y', 'z' (x='x', y='z' is edge-on for a disc in the x-y plane);
    ``rotation`` (sarracen's: Euler angles [z, y, x] in degrees, e.g. [0, 90, 0], or a scipy
    Rotation; see :func:`face_on`, :func:`edge_on`) turns the particles about ``rot_origin``
    (keyword; sarracen's default, the data's midpoint, or 'com' or a point) first.

    ``units='cgs'``: axes in au and ρ maps in g/cm² (column) or g/cm³ (slice), from the frame's
    udist and umass; xlim, ylim and xsec are then in au. ``units='code'``: everything in code units.
    Other targets are always drawn in code units (for a column, A × code length).

    ``sinks`` (a frame with x, y, z) are drawn as markers, rotated with the particles.
    ``log_scale`` spans four decades below the maximum (sarracen's default) unless vmin is
    given. Other keywords: ``rot_origin``, ``cbar_kws`` (for the colour bar), ``sink_kws``
    (for the markers), the rest for ``ax.imshow`` (vmin, vmax, interpolation, ...)."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    if units not in ("cgs", "code"):
        raise ValueError(f"units must be 'cgs' or 'code', not {units!r}")
    rot_origin = kwargs.pop("rot_origin", None)
    cbar_kws = dict(kwargs.pop("cbar_kws", {}))
    sink_kws = dict(kwargs.pop("sink_kws", {}))
    udist, umass = units_of(data) if units == "cgs" else (1.0, 1.0)
    scale_len = udist / AU_CM if units == "cgs" else 1.0

    u, v, w, apply = view(data, x, y, z, rotation, rot_origin)
    bounds = _extent(u, v, None)
    given = list(xlim or (None, None)) + list(ylim or (None, None))
    extent = _extent(u, v, [b if g is None else g / scale_len for g, b in zip(given, bounds)])
    if x_pixels is None and y_pixels is None:
        x_pixels = 512
    if x_pixels is None:
        x_pixels = max(1, int(np.rint(y_pixels * (extent[1] - extent[0]) / (extent[3] - extent[2]))))
    pixels = (x_pixels, y_pixels) if y_pixels is not None else x_pixels

    if xsec is None:
        img = projection_map(data, target, x, y, extent, pixels, kernel, rotation, rot_origin)
        unit, what = umass / udist**2, "column density" if target == "rho" else f"column {target}"
        unit_label = "g/cm²" if units == "cgs" else "code units"
    else:
        img = cross_section_map(data, target, x, y, z, xsec / scale_len, extent, pixels, kernel, rotation,
                                rot_origin)
        unit, what = umass / udist**3, "density" if target == "rho" else target
        unit_label = "g/cm³" if units == "cgs" else "code units"
    if target != "rho":
        unit, unit_label = 1.0, "code units"
    img = img * unit

    ax = plt.gca() if ax is None else ax
    kwargs.setdefault("origin", "lower")
    kwargs.setdefault("extent", [e * scale_len for e in extent])
    if log_scale and "norm" not in kwargs:
        vmax = kwargs.pop("vmax", img.max() if img.size else 1.0)
        vmin = kwargs.pop("vmin", max(10 ** (np.log10(vmax) - 4), img.min())) if vmax > 0 else None
        kwargs["norm"] = LogNorm(vmin=vmin, vmax=vmax, clip=True)
    image = ax.imshow(img, cmap=cmap, **kwargs)
    length = "au" if units == "cgs" else "code units"
    ax.set_xlabel(f"{x} [{length}]")
    ax.set_ylabel(f"{y} [{length}]")
    if sinks is not None and len(sinks):
        p = positions(sinks)
        p = apply(p) if apply is not None else p
        i, j, _ = _axes(x, y, z)
        sink_kws = {"marker": "*", "s": 80, "c": "cyan", "edgecolors": "k", "linewidths": 0.5, "zorder": 3,
                    **sink_kws}
        ax.scatter(p[:, i] * scale_len, p[:, j] * scale_len, **sink_kws)
        ax.set_xlim(extent[0] * scale_len, extent[1] * scale_len)
        ax.set_ylim(extent[2] * scale_len, extent[3] * scale_len)
    if cbar:
        cbar_kws.setdefault("label", f"{what} [{unit_label}]")
        ax.figure.colorbar(image, ax=ax, **cbar_kws)
    return ax
