"""Figures of dustysph runs: r-z cross sections, dust surface density, column-density maps.

Run as ``dustysph plot rz|sigma|column PATH [--out FILE] [--format png|pdf]`` (the CLI runs
this file with the Python it finds: $DUSTYSPH_PYTHON, the repository's .venv, or python3), or
``python -m dustysph.plot ...``. Needs numpy, h5py and matplotlib.

Every map is an SPH interpolation with each particle's own smoothing length h (Phantom's h,
``PhantomSmoothingLengths``) and the M4 cubic-spline shape scaled to the run's kernel support
(exact for the cubic kernel, the default; the shape of the quintic or Wendland kernels
differs by a few per cent within h):

* ``rz``: the azimuthally averaged volume density ρ(R, z) = Σ_j m_j W_2D(R - R_j, z - z_j; h_j)
  / (2π R), every particle's mass spread over its ring (exact azimuthal average for h ≪ R);
  gas as dots at (R_j, z_j), dust density contours at 1e-17 ... 1e-13 g/cm^3.
* ``sigma``: dust surface density Σ_d(R) = mass in annulus / annulus area, log-spaced annuli,
  at the first and last snapshot of each run (or species) in a directory.
* ``column``: Σ(x, y) = Σ_j m_j F(|x - x_j| / h_j) / h_j², F the cubic kernel integrated along
  the line of sight (tabulated), face-on (x-y) and edge-on (x-z), gas and dust, g/cm^2.
"""
import argparse
import glob
import math
import os
import sys

import h5py
import numpy as np

RZ_LEVELS = [1e-17, 1e-16, 1e-15, 1e-14, 1e-13]


def _attr(group, name, default=None):
    if name not in group.attrs:
        return default
    v = group.attrs[name]
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, str):
        return v
    return v[0] if np.ndim(v) else v


class Snapshot:
    """The parts of a dustysph HDF5 snapshot the figures need, in cgs and code units."""

    def __init__(self, path):
        self.path = path
        with h5py.File(path, "r") as f:
            if "Header" not in f or "PartType0" not in f:
                raise ValueError(f"{path}: not a dustysph HDF5 snapshot (no /Header or /PartType0)")
            units = f["Units"]
            self.udist = float(_attr(units, "Unit length in cgs (U_L)"))
            self.umass = float(_attr(units, "Unit mass in cgs (U_M)"))
            self.utime = float(_attr(units, "Unit time in cgs (U_t)"))
            cgs = f["PhysicalConstants/CGS"]
            self.au = float(_attr(cgs, "au"))
            self.year = float(_attr(cgs, "year"))
            self.time = float(_attr(f["Header"], "Time"))
            shift = np.asarray(f["Header"].attrs["Shift"], dtype=float)
            self.support = float(_attr(f["HydroScheme"], "Kernel support in units of Phantom h", 2.0))
            self.name = _attr(f["Header"], "RunName", os.path.basename(path))
            self.gas = self._part(f["PartType0"], shift)
            self.dust = []
            self.grain_sizes_cm = []
            if "PartType2" in f and f["PartType2/Masses"].shape[0] > 0:
                d = self._part(f["PartType2"], shift)
                species = f["PartType2/DustSpecies"][:]
                sizes = list(np.asarray(f["DustScheme"].attrs["GrainSizes_cgs"], dtype=float))
                for k, s in enumerate(sizes):
                    sel = species == k
                    self.dust.append({key: val[sel] for key, val in d.items()})
                    self.grain_sizes_cm.append(s)
            self.star = None
            if "PartType3" in f and f["PartType3/Masses"].shape[0] > 0:
                self.star = f["PartType3/Coordinates"][0] - shift

    @staticmethod
    def _part(g, shift):
        h = g["PhantomSmoothingLengths"][:] if "PhantomSmoothingLengths" in g else None
        return {"x": g["Coordinates"][:] - shift, "m": g["Masses"][:], "h": h}

    @property
    def time_years(self):
        return self.time * self.utime / self.year

    @property
    def length_au(self):
        """Code length in au."""
        return self.udist / self.au

    def centred(self, part):
        """Positions relative to the star (if any) in au."""
        x = part["x"] - (self.star if self.star is not None else 0.0)
        return x * self.length_au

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


# --- kernels ------------------------------------------------------------------------------

def cubic_2d(q):
    """The M4 cubic spline in 2D with support q < 2 (normalised: ∫ W d²q = 1)."""
    q = np.asarray(q)
    w = np.where(q < 1.0, 1.0 - 1.5 * q**2 + 0.75 * q**3, np.where(q < 2.0, 0.25 * (2.0 - q) ** 3, 0.0))
    return w * 10.0 / (7.0 * math.pi)


def cubic_3d(q):
    q = np.asarray(q)
    w = np.where(q < 1.0, 1.0 - 1.5 * q**2 + 0.75 * q**3, np.where(q < 2.0, 0.25 * (2.0 - q) ** 3, 0.0))
    return w / math.pi


def _column_table(n=400):
    """F(q) = ∫ W_3D(√(q² + s²)) ds, the line-of-sight integral of the cubic spline (q < 2)."""
    q = np.linspace(0.0, 2.0, n)
    s = np.linspace(0.0, 2.0, 801)
    r = np.sqrt(q[:, None] ** 2 + s[None, :] ** 2)
    integrate = getattr(np, "trapezoid", None) or np.trapz
    f = 2.0 * integrate(cubic_3d(r), s, axis=1)
    return q, f


_COLUMN_Q, _COLUMN_F = _column_table()


def column_kernel(q):
    return np.interp(q, _COLUMN_Q, _COLUMN_F, right=0.0)


def deposit(xs, ys, m, h, grid_x, grid_y, kernel):
    """Σ_j m_j kernel(|r - r_j| / h_j) / h_j² on the pixel centres grid_x × grid_y."""
    out = np.zeros((len(grid_y), len(grid_x)))
    dx, dy = grid_x[1] - grid_x[0], grid_y[1] - grid_y[0]
    for xj, yj, mj, hj in zip(xs, ys, m, h):
        # at least one pixel: particles smaller than a pixel deposit at its centre
        r = 2.0 * hj
        i0, i1 = np.searchsorted(grid_x, [xj - r, xj + r])
        j0, j1 = np.searchsorted(grid_y, [yj - r, yj + r])
        if i1 <= i0 or j1 <= j0:
            i = int(round((xj - grid_x[0]) / dx))
            j = int(round((yj - grid_y[0]) / dy))
            if 0 <= i < len(grid_x) and 0 <= j < len(grid_y):
                out[j, i] += mj / (dx * dy)
            continue
        gx, gy = grid_x[i0:i1], grid_y[j0:j1]
        q = np.sqrt((gx[None, :] - xj) ** 2 + (gy[:, None] - yj) ** 2) / hj
        w = kernel(q)
        total = w.sum() * dx * dy / hj**2
        # keep the mass exact where the kernel is barely resolved by the pixels
        norm = 1.0 / total if total > 0.0 and hj < 2.0 * max(dx, dy) else 1.0
        out[j0:j1, i0:i1] += mj * norm * w / hj**2
    return out


def _support_scale(snap):
    """Factor turning Phantom h into the cubic spline's h of the same support."""
    return snap.support / 2.0


# --- the figures ----------------------------------------------------------------------------

def plot_extent(snap):
    """Outer radius of the maps [au]: the gas's 95th percentile or all of the dust, whichever larger."""
    rg = np.hypot(*snap.centred(snap.gas)[:, :2].T)
    extent = 1.1 * float(np.percentile(rg, 95.0))
    for d in snap.dust:
        if len(d["m"]):
            extent = max(extent, 1.2 * float(np.percentile(np.hypot(*snap.centred(d)[:, :2].T), 99.5)))
    return extent


def rz_density(snap, part, r_edges, z_edges):
    """Azimuthally averaged volume density on the (R, z) pixel centres [g/cm^3]."""
    x = snap.centred(part)
    rr = np.hypot(x[:, 0], x[:, 1])
    h = part["h"] * snap.length_au * _support_scale(snap)
    rc = 0.5 * (r_edges[1:] + r_edges[:-1])
    zc = 0.5 * (z_edges[1:] + z_edges[:-1])
    # mass per area of the (R, z) plane, then per ring volume 2πR
    sigma_rz = deposit(rr, x[:, 2], part["m"], h, rc, zc, cubic_2d)
    au_cm = snap.au
    rho = sigma_rz / (2.0 * math.pi * rc[None, :]) * snap.umass / (au_cm**3)
    return rc, zc, rho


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
    """Σ(R) in annuli [g/cm^2]."""
    x = snap.centred(part)
    r = np.hypot(x[:, 0], x[:, 1])
    mass, _ = np.histogram(r, bins=edges_au, weights=part["m"])
    area = math.pi * (edges_au[1:] ** 2 - edges_au[:-1] ** 2)
    return mass / area * snap.umass / snap.au**2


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
    """Column density on an n × n grid over [-extent, extent]² in the plane `axes` [g/cm^2]."""
    x = snap.centred(part)
    h = part["h"] * snap.length_au * _support_scale(snap)
    g = np.linspace(-extent, extent, n)
    sigma = deposit(x[:, axes[0]], x[:, axes[1]], part["m"], h, g, g, column_kernel)
    return g, sigma * snap.umass / snap.au**2


def plot_column(snap, out, extent=None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    xg = snap.centred(snap.gas)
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
        raise SystemExit(f"error: plot {a.kind} needs a snapshot file (*.h5), not the directory {a.path}")
    snap = read(a.path)
    stem = os.path.splitext(a.path)[0]
    out = a.out or f"{stem}_{a.kind}.{a.format}"
    if a.kind == "rz":
        plot_rz(snap, out, r_max=a.r_max)
    else:
        plot_column(snap, out, extent=a.extent)


if __name__ == "__main__":
    main(sys.argv[1:])
