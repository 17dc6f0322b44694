"""Figures of dustysph runs: r-z cross sections, dust surface density, column-density maps.

Run as ``dustysph plot rz|sigma|column PATH [--out FILE] [--format png|pdf]`` (the CLI runs
this file with the Python it finds: $DUSTYSPH_PYTHON, the repository's .venv, or python3), or
``python -m dustysph.plot ...``. Needs numpy, pandas, h5py, matplotlib and the dustysph
package (this file's siblings): snapshots are read by :func:`dustysph.read` (a dustysph HDF5
snapshot or a Phantom dump) and the maps are those of :mod:`dustysph.disc` and
:mod:`dustysph.maps`, in code units, converted here to au and g/cm^n, centred on the star.

Every map is an SPH interpolation with each particle's own smoothing length h (Phantom's h)
and the M4 cubic-spline shape scaled to the run's kernel support (exact for the cubic kernel,
the default; the shape of the quintic or Wendland kernels differs by a few per cent within h):

* ``rz``: the azimuthally averaged volume density ρ(R, z) = Σ_j m_j W_2D(R - R_j, z - z_j; h_j)
  / (2π R), every particle's mass spread over its ring (exact azimuthal average for h ≪ R);
  gas as dots at (R_j, z_j), dust density contours at 1e-17 ... 1e-13 g/cm^3
  (:func:`dustysph.disc.rz_map`).
* ``sigma``: dust surface density Σ_d(R) = mass in annulus / annulus area, log-spaced annuli,
  at the first and last snapshot of each run (or species) in a directory
  (:func:`dustysph.disc.surface_density`).
* ``column``: Σ(x, y) = Σ_j m_j F(|x - x_j| / h_j) / h_j², F the cubic kernel integrated along
  the line of sight (tabulated), face-on (x-y) and edge-on (x-z), gas and dust, g/cm^2
  (:func:`dustysph.maps.column_density_map`).
"""
import argparse
import glob
import os
import sys

import numpy as np

try:
    from . import disc
    from .io import read as read_file
    from .maps import column_density_map, column_kernel, cubic_2d, cubic_3d, deposit  # noqa: F401 (re-exported)
    from .snapshot import AU_CM, YEAR_S
    from .snapshot import Snapshot as _Read
except ImportError:  # run as a script: `python plot.py ...`, or `python -c` by the CLI
    if "__file__" in globals():
        sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from dustysph import disc
    from dustysph.io import read as read_file
    from dustysph.maps import column_density_map, column_kernel, cubic_2d, cubic_3d, deposit  # noqa: F401
    from dustysph.snapshot import AU_CM, YEAR_S
    from dustysph.snapshot import Snapshot as _Read

RZ_LEVELS = [1e-17, 1e-16, 1e-15, 1e-14, 1e-13]
AXES = "xyz"


def _legacy(part):
    """A particle frame (code units) with ``m``, the old name of ``mass``, for older scripts."""
    out = part.assign(m=part["mass"])
    out.attrs = dict(part.attrs)
    return out


class Snapshot:
    """A snapshot as the figures see it: :func:`dustysph.read` (``.data``), with the gas and
    dust frames (code units; ``m`` an alias of ``mass``), the star (the first sink, code units)
    the figures centre on, and the conversions to au, years and cgs."""

    def __init__(self, path):
        self.path = path
        data = read_file(path)
        if not isinstance(data, _Read):
            raise ValueError(f"{path}: a .ev file, not a snapshot")
        self.data = data
        self.udist, self.umass, self.utime = (float(data.units[k]) for k in ("udist", "umass", "utime"))
        self.au, self.year = AU_CM, YEAR_S
        self.time = float(data.time)
        self.support = float(data.gas.attrs["kernel_support"])
        self.name = data.params.get("Header:RunName") or os.path.basename(path)
        self.gas = _legacy(data.gas)
        self.dust = [_legacy(d) for d in data.dust]
        self.grain_sizes_cm = [float(d.attrs["grain_size_cm"]) for d in data.dust]
        self.star = data.sinks[["x", "y", "z"]].to_numpy(dtype=float)[0] if len(data.sinks) else None

    @property
    def time_years(self):
        return self.time * self.utime / self.year

    @property
    def length_au(self):
        """Code length in au."""
        return self.udist / self.au

    @property
    def origin(self):
        """The centre of the figures [code length]: the star, or (0, 0, 0)."""
        return np.zeros(3) if self.star is None else self.star

    def centred(self, part):
        """Positions relative to the star (if any) in au."""
        return (part[["x", "y", "z"]].to_numpy(dtype=float) - self.origin) * self.length_au

    @property
    def density_cgs(self):
        return self.umass / self.udist**3

    @property
    def column_cgs(self):
        return self.umass / self.udist**2


def grain_label(size_cm):
    """1 m, 10 cm, 1 cm, 1 mm, 0.1 mm, 10 µm ..."""
    if size_cm >= 100.0:
        return f"{size_cm / 100.0:.3g} m"
    if size_cm >= 1.0:
        return f"{size_cm:.3g} cm"
    if size_cm >= 0.01:
        return f"{size_cm * 10.0:.3g} mm"
    return f"{size_cm * 1e4:.3g} µm"


def _uniform(edges, what):
    edges = np.asarray(edges, dtype=float)
    if len(edges) < 3 or not np.allclose(np.diff(edges), edges[1] - edges[0], rtol=1e-9, atol=0.0):
        raise ValueError(f"{what} edges must be uniform, at least 3 of them")
    return edges


# --- the figures ----------------------------------------------------------------------------

def plot_extent(snap):
    """Outer radius of the maps [au]: the gas's 95th percentile or all of the dust, whichever larger."""
    rg = np.hypot(*snap.centred(snap.gas)[:, :2].T)
    extent = 1.1 * float(np.percentile(rg, 95.0))
    for d in snap.dust:
        if len(d):
            extent = max(extent, 1.2 * float(np.percentile(np.hypot(*snap.centred(d)[:, :2].T), 99.5)))
    return extent


def rz_density(snap, part, r_edges, z_edges):
    """Azimuthally averaged volume density on the (R, z) pixel centres [au, au, g/cm^3], for
    uniform edges [au] (:func:`dustysph.disc.rz_map`)."""
    r_edges, z_edges = _uniform(r_edges, "R"), _uniform(z_edges, "z")
    to_code = 1.0 / snap.length_au
    rho, _, _ = disc.rz_map(part, "rho", r_bins=len(r_edges) - 1, z_bins=len(z_edges) - 1,
                            r_range=(r_edges[0] * to_code, r_edges[-1] * to_code),
                            z_range=(z_edges[0] * to_code, z_edges[-1] * to_code), origin=snap.origin)
    rc = 0.5 * (r_edges[1:] + r_edges[:-1])
    zc = 0.5 * (z_edges[1:] + z_edges[:-1])
    return rc, zc, rho * snap.density_cgs


def plot_rz(snap, out, r_max=None, z_max=None, levels=RZ_LEVELS):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    xg = snap.centred(snap.gas)
    rg = np.hypot(xg[:, 0], xg[:, 1])
    r_max = r_max or plot_extent(snap)
    z_max = z_max or 0.35 * r_max
    fig, ax = plt.subplots(figsize=(9, 4.5), constrained_layout=True)
    ax.scatter(rg, xg[:, 2], s=0.3, c="0.55", alpha=0.6, linewidths=0, rasterized=True)
    # fine pixels: a settled dust layer is a fraction of H thick
    r_edges = np.linspace(0.0, r_max, 601)
    z_edges = np.linspace(-z_max, z_max, 421)
    handles = [Line2D([], [], ls="", marker=".", color="0.55", label="gas particles")]
    colours = plt.cm.viridis(np.linspace(0.0, 0.9, max(1, len(snap.dust))))
    styles = ["solid", "dashed", "dashdot", "dotted"]
    for k, d in enumerate(snap.dust):
        rc, zc, rho = rz_density(snap, d, r_edges, z_edges)
        if np.nanmax(rho) > levels[0]:
            cs = ax.contour(rc, zc, rho, levels=levels, colors=[colours[k]], linestyles=styles[k % 4], linewidths=1.0)
            ax.clabel(cs, fmt=lambda v: f"{v:.0e}", fontsize=6)
        handles.append(Line2D([], [], color=colours[k], ls=styles[k % 4],
                              label=f"dust {grain_label(snap.grain_sizes_cm[k])}, ρ_d = 1e-17 … 1e-13 g/cm³"))
    ax.set_xlim(0.0, r_max)
    ax.set_ylim(-z_max, z_max)
    ax.set_xlabel("R [au]")
    ax.set_ylabel("z [au]")
    ax.set_title(f"{snap.name}: r–z cross section (azimuthally averaged), t = {snap.time_years:.0f} yr")
    ax.legend(handles=handles, loc="upper right", fontsize=8)
    save(fig, out)


def surface_density(snap, part, edges_au):
    """Σ(R) in the annuli of log-spaced edges [au], about the star [g/cm^2]
    (:func:`dustysph.disc.surface_density`)."""
    edges = np.asarray(edges_au, dtype=float)
    if len(edges) < 2 or not np.allclose(np.diff(np.log(edges)), np.log(edges[1] / edges[0]), rtol=1e-9):
        raise ValueError("surface density edges must be log-spaced")
    to_code = 1.0 / snap.length_au
    sigma = disc.surface_density(part, r_in=edges[0] * to_code, r_out=edges[-1] * to_code, bins=len(edges) - 1,
                                 log=True, origin=snap.origin)
    return sigma * snap.column_cgs


def run_snapshots(directory):
    """Snapshots of each run under directory: {run label: [first, last]}, sorted by grain size."""
    runs = {}
    for path in sorted(glob.glob(os.path.join(directory, "**", "*.h5"), recursive=True)):
        runs.setdefault(os.path.dirname(path), []).append(path)
    if not runs:
        raise SystemExit(f"error: no HDF5 snapshots (*.h5) under {directory}")
    return {d: [p[0], p[-1]] for d, p in runs.items()}


def plot_sigma(directory, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = []  # (grain size, label, R, Σ0, Σ1, t1)
    for d, (first, last) in run_snapshots(directory).items():
        s0, s1 = read(first), read(last)
        if not s0.dust:
            continue
        r_all = np.hypot(*s0.centred(s0.gas)[:, :2].T)
        edges = np.geomspace(max(0.5 * r_all.min(), 1e-3), 1.3 * r_all.max(), 41)
        rc = np.sqrt(edges[1:] * edges[:-1])
        for k in range(len(s0.dust)):
            size = s0.grain_sizes_cm[k]
            curves.append((size, grain_label(size), rc, surface_density(s0, s0.dust[k], edges),
                           surface_density(s1, s1.dust[k], edges), s0.time_years, s1.time_years))
    if not curves:
        raise SystemExit(f"error: no dust in the snapshots under {directory}")
    curves.sort(key=lambda c: -c[0])
    fig, ax = plt.subplots(figsize=(7, 5), constrained_layout=True)
    colours = plt.cm.plasma(np.linspace(0.0, 0.85, len(curves)))
    for c, (size, label, rc, sig0, sig1, t0, t1) in zip(colours, curves):
        ax.loglog(rc, np.where(sig0 > 0, sig0, np.nan), ls=":", color=c, lw=1.0)
        ax.loglog(rc, np.where(sig1 > 0, sig1, np.nan), ls="-", color=c, lw=1.6, label=f"{label}")
    ax.plot([], [], ls=":", color="k", label=f"t = {curves[0][5]:.0f} yr (start)")
    ax.plot([], [], ls="-", color="k", label=f"t = {curves[0][6]:.0f} yr")
    ax.set_xlabel("R [au]")
    ax.set_ylabel("dust surface density Σ_d [g/cm²]")
    ax.set_title("Dust surface density: start (dotted) and end (solid) by grain size")
    ax.legend(title="grain size", fontsize=8)
    ax.grid(True, which="both", alpha=0.2)
    save(fig, out)


def column_map(snap, part, axes, extent, n=300):
    """Column density on n × n pixel centres g = linspace(-extent, extent, n) [au] in the plane
    ``axes`` (0, 1: face-on; 0, 2: edge-on), centred on the star: (g, Σ [g/cm^2])
    (:func:`dustysph.maps.column_density_map`)."""
    g = np.linspace(-extent, extent, n)
    half = 0.5 * (g[1] - g[0])
    box = np.array([g[0] - half, g[-1] + half]) / snap.length_au
    sigma = column_density_map(part, x=AXES[axes[0]], y=AXES[axes[1]], extent=(*box, *box), pixels=(n, n),
                               origin=snap.origin)
    return g, sigma * snap.column_cgs


def plot_column(snap, out, extent=None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    extent = extent or plot_extent(snap)
    rows = [("gas", snap.gas)] + [(f"dust {grain_label(s)}", d) for s, d in zip(snap.grain_sizes_cm, snap.dust)]
    fig, axs = plt.subplots(len(rows), 2, figsize=(10, 4.2 * len(rows)), constrained_layout=True, squeeze=False)
    for row, (label, part) in enumerate(rows):
        for col, (axes, view) in enumerate((((0, 1), "face-on"), ((0, 2), "edge-on"))):
            g, sig = column_map(snap, part, axes, extent)
            positive = sig[sig > 0]
            vmax = positive.max() if positive.size else 1.0
            vmin = max(positive.min() if positive.size else vmax * 1e-4, vmax * 1e-4)
            ax = axs[row, col]
            im = ax.imshow(np.where(sig > 0, sig, np.nan), origin="lower", extent=[g[0], g[-1], g[0], g[-1]],
                           norm=LogNorm(vmin=vmin, vmax=vmax), cmap="inferno", interpolation="nearest")
            ax.set_facecolor("black")
            ax.set_xlabel("x [au]")
            ax.set_ylabel("y [au]" if view == "face-on" else "z [au]")
            if view == "edge-on":
                ax.set_ylim(-0.4 * extent, 0.4 * extent)
            ax.set_title(f"{label}, {view}, t = {snap.time_years:.0f} yr")
            fig.colorbar(im, ax=ax, label=f"{label} column density [g/cm²]", shrink=0.85)
    save(fig, out)


def read(path):
    """A Snapshot, or exit with an error naming the file."""
    try:
        return Snapshot(path)
    except (OSError, KeyError, ValueError, IndexError) as e:
        raise SystemExit(f"error: {path}: cannot read it as a dustysph snapshot: {e}")


def save(fig, out):
    import matplotlib.pyplot as plt

    directory = os.path.dirname(os.path.abspath(out))
    os.makedirs(directory, exist_ok=True)
    root, ext = os.path.splitext(out)
    tmp = f"{root}.tmp{ext}"
    fig.savefig(tmp, dpi=150)
    plt.close(fig)
    os.replace(tmp, out)
    print(out)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="dustysph plot", description=__doc__.split("\n")[0])
    ap.add_argument("kind", choices=["rz", "sigma", "column"])
    ap.add_argument("path", help="a snapshot (rz, column) or a directory of runs (sigma)")
    ap.add_argument("--out", help="output file (default: next to the input, <kind>.<format>)")
    ap.add_argument("--format", choices=["png", "pdf"], default="png")
    ap.add_argument("--r-max", type=float, help="(rz) outer radius of the plot [au]")
    ap.add_argument("--extent", type=float, help="(column) half width of the maps [au]")
    a = ap.parse_args(argv)
    if not os.path.exists(a.path):
        raise SystemExit(f"error: {a.path}: no such file or directory")
    if a.kind == "sigma":
        if not os.path.isdir(a.path):
            raise SystemExit(f"error: plot sigma needs a directory of runs, not {a.path}")
        out = a.out or os.path.join(a.path, f"sigma.{a.format}")
        plot_sigma(a.path, out)
        return
    if os.path.isdir(a.path):
        raise SystemExit(f"error: plot {a.kind} needs a snapshot file (*.h5 or a Phantom dump), "
                         f"not the directory {a.path}")
    snap = read(a.path)
    stem = os.path.splitext(a.path)[0]
    out = a.out or f"{stem}_{a.kind}.{a.format}"
    if a.kind == "rz":
        plot_rz(snap, out, r_max=a.r_max)
    else:
        plot_column(snap, out, extent=a.extent)


if __name__ == "__main__":
    main(sys.argv[1:])
