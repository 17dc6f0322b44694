"""A snapshot in memory: gas, dust species and sinks as pandas DataFrames with sarracen's column
names (``x, y, z, vx, vy, vz, mass, h, rho, iorig, itype``; sinks ``x, y, z, m, h, hsoft,
maccreted, spinx, spiny, spinz, vx, vy, vz``), all in code units, h in Phantom's convention
(kernel support = ``kernel_support`` × h, 2 for the cubic spline).

Each frame carries what analysis needs in ``frame.attrs``: ``kind`` ("gas", "dust", "sinks"),
``units`` (``udist`` cm, ``umass`` g, ``utime`` s per code unit), ``hfact``, ``kernel_support``,
``time``, ``params`` (the file's header or the run's configuration), and for dust
``species``, ``grain_size`` (code length), ``grain_size_cm``, ``grain_density`` (code density),
``grain_density_cgs``.
"""
import numpy as np
import pandas as pd

#: Seconds per year and cm per au (Phantom's constants, as dustysph's default units).
YEAR_S = 3.1556926e7
AU_CM = 1.496e13


def frame(df, kind, **attrs):
    """``df`` (a copy, index reset) with ``attrs`` and its kind."""
    out = df.reset_index(drop=True).copy()
    out.attrs = dict(attrs, kind=kind)
    return out


class Quantity(float):
    """A number in code units that knows its cgs value: ``q.cgs``, ``q.to("yr")``."""

    def __new__(cls, value, cgs_per_code, cgs_unit):
        q = super().__new__(cls, value)
        q.cgs_per_code, q.cgs_unit = cgs_per_code, cgs_unit
        return q

    @property
    def cgs(self):
        return float(self) * self.cgs_per_code

    def to(self, unit):
        """The value in ``unit``: "code", the cgs unit, or for times "yr", for lengths "au"."""
        scale = {"code": None, self.cgs_unit: 1.0, "yr": YEAR_S, "year": YEAR_S, "au": AU_CM}
        if unit not in scale:
            raise ValueError(f"unknown unit {unit!r}; use one of {sorted(scale)}")
        return float(self) if scale[unit] is None else self.cgs / scale[unit]

    def __repr__(self):
        return f"{float(self)!r} code units ({self.cgs:.6g} {self.cgs_unit})"


class Snapshot:
    """One output time of a run: ``.gas``, ``.dust[i]``, ``.sinks``, ``.params``, ``.time``."""

    def __init__(self, gas, dust, sinks, params, time, units, path=None, source=None):
        self.gas, self.dust, self.sinks = gas, list(dust), sinks
        self.params, self.units, self.path, self.source = params, units, path, source
        self.time = Quantity(time, units["utime"], "s")

    def __repr__(self):
        dust = ", ".join(f"{len(d)} dust ({d.attrs.get('grain_size_cm', float('nan')):.3g} cm)" for d in self.dust)
        return (f"<Snapshot {self.path or ''} t = {self.time.to('yr'):.6g} yr: {len(self.gas)} gas"
                f"{', ' + dust if dust else ''}, {len(self.sinks)} sinks>")

    @property
    def particles(self):
        """Gas and dust in one frame with ``itype`` (Phantom's types), as sarracen reads a dump."""
        frames = [self.gas] + self.dust
        out = pd.concat([f.drop(columns=[c for c in ("t_s",) if c in f]) for f in frames], ignore_index=True)
        out.attrs = dict(self.gas.attrs, kind="all")
        return out

    def sarracen_params(self):
        """The header keys sarracen's readers provide: hfact, massoftype per type, units, time."""
        p = {"hfact": self.gas.attrs["hfact"], "time": float(self.time)}
        p.update(self.units)
        p["massoftype"] = float(self.gas["mass"].iloc[0]) if len(self.gas) else 0.0
        for k, d in enumerate(self.dust):
            p[f"massoftype_{7 + k}"] = float(d["mass"].iloc[0]) if len(d) else 0.0
            p["grainsize" if k == 0 else f"grainsize_{k + 1}"] = d.attrs["grain_size"]
            p["graindens" if k == 0 else f"graindens_{k + 1}"] = d.attrs["grain_density"]
        p["ndustlarge"] = len(self.dust)
        return p

    def to_sarracen(self):
        """``[particles, sinks]`` as SarracenDataFrames (always a list of two, unlike
        ``sarracen.read_phantom``), with a per-particle ``mass`` column and sarracen's params."""
        import sarracen
        params = self.sarracen_params()
        parts = self.particles
        sdf = sarracen.SarracenDataFrame(pd.DataFrame(parts), params=dict(params))
        sinks = sarracen.SarracenDataFrame(pd.DataFrame(self.sinks), params=dict(params))
        return [sdf, sinks]

    def to_yt(self, kind="gas", species=0):
        """A yt dataset (``yt.load_particles``) of the gas or of one dust species, with SPH
        smoothing lengths, so that ``yt.ProjectionPlot`` renders either."""
        from .ytcompat import to_yt
        return to_yt(self.gas if kind == "gas" else self.dust[species])
