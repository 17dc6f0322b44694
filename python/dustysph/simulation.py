"""``dustysph.Simulation``: set up, run and inspect a simulation in-process, on the Rust core.

    sim = dustysph.Simulation(setup="disc", setup__n_gas=2000, setup__n_dust=2000)
    sim.run(t_end="200 yr")              # steps in memory, landing on t_end exactly
    sim.gas                              # a DataFrame with sarracen's columns (a copy)
    sim.save("disc_00001.h5")            # or a Phantom dump: sim.save("disc_00001", format="phantom")
    sim.checkpoint("disc.checkpoint")    # the whole state; Simulation.load(...) continues bit for bit

Overrides are the CLI's ``--set`` keys, as keyword arguments with ``__`` for the dot
(``run__t_end="1000 yr"``), by their bare name when only one section has it (``n_gas=2000``,
``t_end="1000 yr"``), or as a dict (``set={"run.t_end": "1000 yr"}``); values are Python
numbers, strings (with units, "10 au"), booleans or lists, as in the TOML file.
"""
import os

import numpy as np
import pandas as pd

from .snapshot import Quantity, Snapshot, frame

_NO_CORE = ("dustysph.Simulation needs the compiled core (dustysph._core): install the package from the "
            "repository with `pip install .` (or `maturin develop --release`), see docs/python.md")


def _core():
    try:
        from . import _core
    except ImportError as e:
        raise ImportError(f"{_NO_CORE} ({e})") from None
    return _core


def _toml_value(v):
    """A Python value as TOML text."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float, np.integer, np.floating)):
        return repr(float(v)) if isinstance(v, (float, np.floating)) else str(int(v))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as a configuration value")


def _key(name):
    """A keyword's configuration key: ``run__t_end`` -> ``run.t_end``; a bare name such as
    ``n_gas`` -> the one section that has it (an error names the candidates if several do)."""
    if "__" in name or "." in name:
        return name.replace("__", ".")
    matches = [k for k in _core().Core.keys() if k.split(".", 1)[1] == name]
    if len(matches) == 1:
        return matches[0]
    if not matches:
        return name  # the core's error names it and suggests the closest key
    raise ValueError(f"{name}: several sections have this key ({', '.join(matches)}); "
                     f"write it as {matches[0].replace('.', '__')}=...")


def _overrides(setup=None, set=None, **kwargs):
    out = []
    if setup is not None:
        out.append(f'setup.name="{setup}"')
    for k, v in (set or {}).items():
        out.append(f"{k}={_toml_value(v)}")
    for k, v in kwargs.items():
        out.append(f"{_key(k)}={_toml_value(v)}")
    return out


class Simulation:
    """A simulation running in this process. Build it with ``Simulation(setup=..., **overrides)``,
    ``Simulation.from_toml(path)``, ``Simulation.from_dump(path)`` or ``Simulation.load(checkpoint)``."""

    def __init__(self, setup="disc", *, set=None, _core_object=None, **overrides):
        if _core_object is not None:
            self._c = _core_object
        else:
            self._c = _core().Core.from_config("", _overrides(setup, set, **overrides))

    @classmethod
    def from_toml(cls, path, *, set=None, **overrides):
        """The run a TOML file describes (what ``dustysph params`` prints is one), with overrides."""
        with open(path) as f:
            text = f.read()
        return cls(_core_object=_core().Core.from_config(text, _overrides(None, set, **overrides)))

    @classmethod
    def from_dump(cls, path, setup="disc", *, set=None, **overrides):
        """Start from a Phantom full dump: particles, sinks, time, units, grains and EOS from it."""
        return cls(_core_object=_core().Core.from_dump(str(path), "", _overrides(setup, set, **overrides)))

    @classmethod
    def load(cls, path):
        """Continue from a checkpoint (``sim.checkpoint(path)`` or a run's ``*.checkpoint``)."""
        return cls(_core_object=_core().Core.from_checkpoint(str(path)))

    # --- running -----------------------------------------------------------------------------

    def _time(self, t):
        """A time in code units from a number (code units) or a string with units ("100 yr",
        "2 orbits @ 100 au"), parsed as the configuration parses ``run.t_end``."""
        return self._c.time(t) if isinstance(t, str) else float(t)

    def step(self, dt=None):
        """One step (default: the step the criteria allow); the step taken, in code units."""
        return self._c.step(None if dt is None else self._time(dt))

    def run(self, t_end=None, out=None):
        """Advance to ``t_end`` (code units or "100 yr"; default ``run.t_end``). With ``out``, run
        the CLI's loop instead: snapshots, ``.ev`` files and checkpoints in that directory. Returns
        the number of steps."""
        if out is not None:
            if t_end is not None:
                self._c.set([f"run.t_end={self._time(t_end)!r}"])
            os.makedirs(out, exist_ok=True)
            steps, _ = self._c.run(str(out))
            return steps
        target = self._time(t_end) if t_end is not None else self.params_value("run:t_end")
        return self._c.advance_to(target)

    # --- state ---------------------------------------------------------------------------------

    @property
    def time(self):
        return Quantity(self._c.t, self.units["utime"], "s")

    @property
    def t(self):
        return self._c.t

    @property
    def steps(self):
        return self._c.steps

    @property
    def updates(self):
        return self._c.updates

    @property
    def units(self):
        udist, umass, utime = self._c.units()
        return {"udist": udist, "umass": umass, "utime": utime}

    @property
    def params(self):
        """Every configuration key as ``section:key`` -> TOML text (the snapshots' /Parameters)."""
        return dict(self._c.parameters)

    def params_value(self, key):
        import tomllib
        return tomllib.loads(f"v = {self.params[key]}")["v"]

    @property
    def config(self):
        """The resolved configuration as TOML text (``dustysph params`` prints the same)."""
        return self._c.config

    def totals(self):
        """Mass, momentum, angular momentum and energies [code units]."""
        return self._c.totals()

    def arrays(self, phase=0):
        """Numpy arrays of phase 0 (gas) or k + 1 (dust species k), in particle-id order (copies)."""
        return self._c.arrays(phase)

    def _frame(self, phase):
        a = self.arrays(phase)
        support, hfact, grains = self._c.scheme()
        cols = {"iorig": a["iorig"], "x": a["x"][:, 0], "y": a["x"][:, 1], "z": a["x"][:, 2],
                "vx": a["v"][:, 0], "vy": a["v"][:, 1], "vz": a["v"][:, 2], "mass": a["mass"], "h": a["h"],
                "rho": a["rho"]}
        if phase == 0:
            cols["u"] = a["u"]
        else:
            cols["t_s"] = a["t_s"]
        common = dict(params=self.params, units=self.units, hfact=hfact, kernel_support=support, time=self.t)
        if phase == 0:
            return frame(pd.DataFrame(cols), "gas", **common)
        size, dens = grains[phase - 1]
        u = self.units
        return frame(pd.DataFrame(cols), "dust", species=phase - 1, grain_size=size,
                     grain_size_cm=size * u["udist"], grain_density=dens,
                     grain_density_cgs=dens * u["umass"] / u["udist"] ** 3, **common)

    @property
    def gas(self):
        return self._frame(0)

    @property
    def dust(self):
        return [self._frame(k + 1) for k in range(self._c.n_species)]

    @property
    def sinks(self):
        s = self._c.sinks()
        support, hfact, _ = self._c.scheme()
        df = pd.DataFrame({"x": s["x"][:, 0], "y": s["x"][:, 1], "z": s["x"][:, 2], "m": s["m"], "h": s["h"],
                           "hsoft": s["hsoft"], "maccreted": s["maccreted"], "spinx": s["spin"][:, 0],
                           "spiny": s["spin"][:, 1], "spinz": s["spin"][:, 2], "vx": s["v"][:, 0],
                           "vy": s["v"][:, 1], "vz": s["v"][:, 2]})
        return frame(df, "sinks", params=self.params, units=self.units, hfact=hfact, kernel_support=support,
                     time=self.t)

    def snapshot(self):
        """The present state as a Snapshot (what reading a snapshot file gives)."""
        return Snapshot(gas=self.gas, dust=self.dust, sinks=self.sinks, params=self.params, time=self.t,
                        units=self.units, source="memory")

    def save(self, path, format=None):
        """Write a snapshot: HDF5 (``.h5``, default) or a Phantom dump (``format="phantom"`` or no
        extension)."""
        path = str(path)
        if format is None:
            format = "hdf5" if path.endswith((".h5", ".hdf5")) else "phantom"
        self._c.write_snapshot(path, format)
        return path

    def checkpoint(self, path):
        """Write the whole state; ``Simulation.load(path)`` continues bit for bit."""
        self._c.write_checkpoint(str(path))
        return str(path)

    def __repr__(self):
        n = [len(self.arrays(0)["mass"])] + [len(d) for d in self.dust]
        return f"<Simulation t = {self.time.to('yr'):.6g} yr, step {self.steps}, particles {n}>"
