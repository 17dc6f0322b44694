"""Readers for every file a dustysph run writes, and for Phantom's own files.

* ``read(path)`` detects the kind of file from its first bytes: a dustysph (SWIFT-flavoured)
  HDF5 snapshot, a Phantom native full dump (dustysph's or Phantom's, any number of blocks),
  or a Phantom ``.ev`` diagnostics file;
* ``read_hdf5``, ``read_phantom``, ``read_ev`` read one kind.

Snapshots come back as :class:`dustysph.snapshot.Snapshot` (gas, dust species and sinks as
pandas DataFrames with sarracen's column names, in code units); ``.ev`` files as a DataFrame
with Phantom's column names. A truncated, damaged or foreign file raises :class:`ReadError`
naming the file, the record and what was expected; nothing is read silently in part.
"""
import os
import re
import struct
import warnings

import numpy as np
import pandas as pd

from .snapshot import Snapshot, frame

#: Phantom's particle types (``part.F90``).
IGAS, IBOUNDARY, IDUST, IDUSTBOUND = 1, 3, 7, 18
#: Phantom's capture pattern: int32 60769, real 60878, int32 60878, iversion, int32 690706.
CAPTURE = (60769, 60878.0, 60878, 690706)
#: The eight header/array types in file order: numpy dtype and Fortran name.
TYPES = [("<i4", "default int"), ("<i1", "int*1"), ("<i2", "int*2"), ("<i4", "int*4"), ("<i8", "int*8"),
         ("<f8", "default real"), ("<f4", "real*4"), ("<f8", "real*8")]
#: Phantom's default kernel support in units of h (M4 cubic spline).
PHANTOM_SUPPORT = 2.0


class ReadError(ValueError):
    """A file that is not what it should be: ``file``, ``record`` (1-based; 0 for the file as a
    whole) and ``message``."""

    def __init__(self, file, record, message):
        self.file, self.record, self.message = str(file), record, message
        where = f"record {record}: " if record else ""
        super().__init__(f"{file}: {where}{message}")


def kind_of(path):
    """'hdf5', 'phantom', 'ev' or None, from the first bytes of ``path``."""
    with open(path, "rb") as f:
        head = f.read(64)
    if head.startswith(b"\x89HDF\r\n\x1a\n"):
        return "hdf5"
    if len(head) >= 8 and struct.unpack("<i", head[:4])[0] in (20, 24) and \
            struct.unpack("<i", head[4:8])[0] == CAPTURE[0]:
        return "phantom"
    if head.lstrip().startswith(b"#") and b"[01" in head:
        return "ev"
    if head.startswith(b"DUSTYSPH-CKPT"):
        return "checkpoint"
    return None


def read(path):
    """A Snapshot (HDF5 snapshot or Phantom dump) or, for an ``.ev`` file, a DataFrame."""
    if not os.path.exists(path):
        raise FileNotFoundError(f"{path}: no such file")
    kind = kind_of(path)
    if kind == "hdf5":
        return read_hdf5(path)
    if kind == "phantom":
        return read_phantom(path)
    if kind == "ev":
        return read_ev(path)
    if kind == "checkpoint":
        raise ReadError(path, 0, "a dustysph checkpoint: continue it with dustysph.Simulation.load(path) or "
                                 "`dustysph run --restart DIR`, or read the snapshot written with it")
    raise ReadError(path, 0, "neither a dustysph HDF5 snapshot, a Phantom dump nor a Phantom .ev file")


# --- Phantom native dumps -------------------------------------------------------------------

class _Records:
    """Fortran sequential records (int32 markers, little-endian), counted for error messages."""

    def __init__(self, path, data):
        self.path, self.data, self.pos, self.record = path, data, 0, 0

    def next(self, what, length=None):
        self.record += 1
        d, p = self.data, self.pos
        if len(d) - p < 4:
            raise ReadError(self.path, self.record, f"expected {what}, but the file ends at byte {p} (truncated?)")
        n = struct.unpack_from("<i", d, p)[0]
        if n < 0:
            raise ReadError(self.path, self.record, f"expected {what}, found a record marker of {n} (a Fortran "
                                                    "sub-record or a damaged file)")
        if len(d) - p < n + 8:
            raise ReadError(self.path, self.record, f"expected {what} of {n} bytes at byte {p}, but only "
                                                    f"{max(len(d) - p - 8, 0)} are left (truncated?)")
        if struct.unpack_from("<i", d, p + 4 + n)[0] != n:
            raise ReadError(self.path, self.record, f"expected {what}: the start and end markers differ "
                                                    "(a damaged file)")
        if length is not None and n != length:
            raise ReadError(self.path, self.record, f"expected {what} of {length} bytes, found {n} bytes")
        self.pos = p + 8 + n
        return d[p + 4:p + 4 + n]

    def int32(self, what):
        return struct.unpack("<i", self.next(what, 4))[0]


def _tags(b):
    return [b[i:i + 16].decode("ascii", "replace").strip() for i in range(0, len(b), 16)]


def _header(r):
    """The eight header blocks as an ordered list of (tag, value)."""
    items = []
    for dtype, name in TYPES:
        n = r.int32(f"the number of {name} header values")
        if not 0 <= n <= 100_000:
            raise ReadError(r.path, r.record, f"{name} header: {n} values is not a plausible count")
        if n == 0:
            continue
        tags = _tags(r.next(f"{n} {name} header tags", 16 * n))
        size = np.dtype(dtype).itemsize
        values = np.frombuffer(r.next(f"{n} {name} header values", size * n), dtype=dtype)
        items.extend(zip(tags, values.tolist()))
    return items


def _params(items):
    """sarracen's convention: repeated tags become key, key_2, key_3, ..."""
    params, seen = {}, {}
    for tag, v in items:
        seen[tag] = seen.get(tag, 0) + 1
        params[tag if seen[tag] == 1 else f"{tag}_{seen[tag]}"] = v
    return params


def _repeated(items, tag):
    return [v for t, v in items if t == tag]


def _blocks(r, nblocks, nlengths):
    """Arrays of every block, joined: (particle arrays, sink arrays), each a list of (tag, array)."""
    parts, sinks = None, None
    for _ in range(nblocks):
        heads = []
        for j in range(nlengths):
            h = r.next(f"the header of array length {j + 1}", 40)
            n = struct.unpack_from("<q", h, 0)[0]
            nums = struct.unpack_from("<8i", h, 8)
            if n < 0 or any(not 0 <= c <= 10_000 for c in nums):
                raise ReadError(r.path, r.record, f"array length {j + 1}: implausible block header "
                                                  f"(n = {n}, counts {nums})")
            heads.append((n, nums))
        for j, (n, nums) in enumerate(heads):
            arrays = []
            for (dtype, name), count in zip(TYPES, nums):
                for _ in range(count):
                    tag = _tags(r.next(f"a {name} array tag of array length {j + 1}", 16))[0]
                    size = np.dtype(dtype).itemsize
                    arrays.append((tag, np.frombuffer(r.next(f"array `{tag}` ({n} values of {name})", n * size),
                                                      dtype=dtype)))
            if j == 0 and n > 0:
                if parts is None:
                    parts = arrays
                else:
                    if [t for t, _ in parts] != [t for t, _ in arrays]:
                        raise ReadError(r.path, r.record, "a later block holds other particle arrays than the first")
                    parts = [(t, np.concatenate([a, b])) for (t, a), (_, b) in zip(parts, arrays)]
            elif j == 1 and n > 0 and sinks is None:
                sinks = arrays  # every MPI block repeats the sinks: keep the first copy
    return parts or [], sinks or []


def _unique_names(arrays):
    out, seen = [], {}
    for tag, a in arrays:
        seen[tag] = seen.get(tag, 0) + 1
        out.append((tag if seen[tag] == 1 else f"{tag}_{seen[tag]}", a))
    return out


def read_phantom(path, ignore_inactive=True):
    """A Phantom full dump (Phantom's or dustysph's) as a Snapshot. Particles with h < 0
    (accreted or dead) are dropped unless ``ignore_inactive`` is False."""
    with open(path, "rb") as f:
        data = f.read()
    r = _Records(path, data)
    cap = r.next("the capture pattern")
    if len(cap) == 20:
        raise ReadError(path, 1, "a single-precision (small) dump: only full dumps are read")
    if len(cap) != 24:
        raise ReadError(path, 1, f"expected the 24-byte capture pattern of a Phantom dump, found {len(cap)} bytes")
    i1, r1, i2, _, i3 = struct.unpack("<idiii", cap)
    if (i1, r1, i2, i3) != CAPTURE:
        raise ReadError(path, 1, f"capture pattern {(i1, r1, i2, i3)} is not Phantom's {CAPTURE}")
    fileid = r.next("the 100-character file id", 100).decode("ascii", "replace").rstrip()
    if fileid[1:2] != "T" or "Phantom" not in fileid:
        raise ReadError(path, 2, f"file id `{fileid}` is not a tagged Phantom dump")
    if fileid[0] != "F":
        raise ReadError(path, 2, f"file id `{fileid}`: a small dump (single precision, reduced arrays); "
                                 "expected a full dump (id starting with FT)")
    items = _header(r)
    params = _params(items)
    params["fileident"] = fileid
    nblockarrays = r.int32("the number of array blocks (nblockarrays)")
    nblocks = max(int(params.get("nblocks", 1)), 1)
    if nblockarrays <= 0 or nblockarrays % nblocks or nblockarrays // nblocks > 4:
        raise ReadError(path, r.record, f"nblockarrays = {nblockarrays} does not fit nblocks = {nblocks}")
    parts, sinks = _blocks(r, nblocks, nblockarrays // nblocks)
    if r.pos != len(data):
        raise ReadError(path, r.record, f"{len(data) - r.pos} bytes follow the last block (a damaged file?)")
    return _snapshot_from_dump(path, params, items, dict(_unique_names(parts)), dict(_unique_names(sinks)),
                               ignore_inactive)


def _snapshot_from_dump(path, params, items, arrays, sink_arrays, ignore_inactive):
    for need in ("x", "y", "z", "h"):
        if need not in arrays:
            raise ReadError(path, 0, f"the dump has no `{need}` array")
    massoftype = _repeated(items, "massoftype")
    if not massoftype and "pmass" not in arrays:
        raise ReadError(path, 0, "the header has no massoftype")
    n = len(arrays["x"])
    itype = arrays.get("itype", np.full(n, IGAS, dtype=np.int8)).astype(np.int64)
    h = arrays["h"].astype(np.float64)
    keep = (h > 0) if ignore_inactive else np.ones(n, bool)
    if "pmass" in arrays:
        mass = arrays["pmass"].astype(np.float64)
    else:
        table = np.asarray(massoftype, dtype=np.float64)
        if itype.min(initial=1) < 1 or itype.max(initial=1) > len(table):
            raise ReadError(path, 0, f"itype outside 1..{len(table)}")
        mass = table[itype - 1]
    hfact = float(params.get("hfact", 1.2))
    cols = {"iorig": arrays.get("iorig", np.arange(1, n + 1)).astype(np.int64), "itype": itype.astype(np.int8)}
    for c in ("x", "y", "z", "vx", "vy", "vz", "u"):
        if c in arrays:
            cols[c] = arrays[c].astype(np.float64)
    cols["mass"] = mass
    cols["h"] = h
    cols["rho"] = mass * (hfact / np.abs(h)) ** 3
    for extra in ("dt", "poten", "alpha", "divv"):
        if extra in arrays:
            cols[extra] = arrays[extra].astype(np.float64)
    everything = pd.DataFrame(cols)[keep]
    units = {k: float(params[k]) for k in ("udist", "umass", "utime") if k in params}
    if len(units) < 3:
        raise ReadError(path, 0, "the header lacks udist, umass or utime")
    common = dict(params=params, units=units, hfact=hfact, kernel_support=PHANTOM_SUPPORT, time=float(params.get("time", 0.0)))
    gas = frame(everything[np.isin(everything["itype"], [IGAS, IBOUNDARY])], "gas", **common)
    nd = int(params.get("ndustlarge", 0))
    # Phantom writes grainsize(1:ndustsmall+ndustlarge), the one-fluid (small) species first
    small = int(params.get("ndustsmall", 0))
    sizes, dens = _repeated(items, "grainsize")[small:], _repeated(items, "graindens")[small:]
    known = np.isin(everything["itype"], [IGAS, IBOUNDARY] + [IDUST + k for k in range(nd)] +
                    [IDUSTBOUND + k for k in range(nd)])
    if not known.all():
        other = sorted(set(everything["itype"][~known].tolist()))
        warnings.warn(f"{path}: {int((~known).sum())} particles of itype {other} (not gas or two-fluid dust) "
                      "are skipped (dustysph reads gas and two-fluid dust)", stacklevel=3)
    dust = []
    udens = units["umass"] / units["udist"] ** 3
    for k in range(nd):
        sel = np.isin(everything["itype"], [IDUST + k, IDUSTBOUND + k])
        size = sizes[k] if k < len(sizes) else float("nan")
        rho_s = dens[k] if k < len(dens) else float("nan")
        dust.append(frame(everything[sel], "dust", species=k, grain_size=size, grain_size_cm=size * units["udist"],
                          grain_density=rho_s, grain_density_cgs=rho_s * udens, **common))
    sinks = frame(pd.DataFrame({k: v.astype(np.float64) for k, v in sink_arrays.items()}), "sinks", **common)
    return Snapshot(gas=gas, dust=dust, sinks=sinks, params=params, time=common["time"], units=units,
                    path=str(path), source="phantom")


# --- dustysph HDF5 snapshots ----------------------------------------------------------------

def _attr(group, name, default=None):
    if name not in group.attrs:
        return default
    v = group.attrs[name]
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, str):
        return v
    return v[0] if np.ndim(v) and len(v) == 1 else v


def read_hdf5(path):
    """A dustysph HDF5 snapshot as a Snapshot (coordinates back in the simulation's frame)."""
    import h5py
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise ReadError(path, 0, f"HDF5 cannot open it ({e}): truncated or damaged?") from None
    try:
        with f:
            return _snapshot_from_hdf5(path, f)
    except (KeyError, OSError, ValueError, TypeError, RuntimeError, IndexError, AttributeError) as e:
        if isinstance(e, ReadError):
            raise
        raise ReadError(path, 0, f"not a readable dustysph snapshot: {e}") from None


def _snapshot_from_hdf5(path, f):
    for g in ("Header", "Units", "PartType0", "HydroScheme"):
        if g not in f:
            raise ReadError(path, 0, f"no /{g} group: not a dustysph HDF5 snapshot")
    hdr = f["Header"]
    units = {"udist": float(_attr(f["Units"], "Unit length in cgs (U_L)")),
             "umass": float(_attr(f["Units"], "Unit mass in cgs (U_M)")),
             "utime": float(_attr(f["Units"], "Unit time in cgs (U_t)"))}
    shift = np.asarray(hdr.attrs["Shift"], dtype=float)
    hs = f["HydroScheme"]
    support = float(_attr(hs, "Kernel support in units of Phantom h", 2.0))
    gamma_k = float(_attr(hs, "Kernel gamma", 1.825742))
    params = {k: _attr(f["Parameters"], k) for k in f["Parameters"].attrs} if "Parameters" in f else {}
    params.update({f"Header:{k}": _attr(hdr, k) for k in hdr.attrs})
    params["hfact"] = float(_attr(hs, "hfact", 1.2))
    params["kernel"] = _attr(hs, "Kernel function", "")
    time = float(_attr(hdr, "Time"))
    common = dict(params=params, units=units, hfact=params["hfact"], kernel_support=support, time=time)

    def part(g):
        x = g["PhantomCoordinates"][:] if "PhantomCoordinates" in g else g["Coordinates"][:] - shift
        v = g["Velocities"][:]
        h = g["PhantomSmoothingLengths"][:] if "PhantomSmoothingLengths" in g else \
            g["SmoothingLengths"][:] * gamma_k / support
        cols = {"iorig": g["ParticleIDs"][:].astype(np.int64),
                "x": x[:, 0], "y": x[:, 1], "z": x[:, 2], "vx": v[:, 0], "vy": v[:, 1], "vz": v[:, 2],
                "mass": g["Masses"][:], "h": np.asarray(h, dtype=np.float64),
                "rho": g["DustDensities" if "DustDensities" in g else "Densities"][:].astype(np.float64)}
        for name, col in (("InternalEnergies", "u"), ("Pressures", "pressure"), ("Potentials", "poten"),
                          ("StoppingTimes", "t_s")):
            if name in g:
                cols[col] = g[name][:].astype(np.float64)
        if "BoundaryFlags" in g:
            cols["itype"] = np.where(g["BoundaryFlags"][:] == 1, IBOUNDARY, IGAS).astype(np.int8)
        return pd.DataFrame(cols)

    gas = part(f["PartType0"])
    if "itype" not in gas:
        gas["itype"] = np.int8(IGAS)
    gas = frame(gas, "gas", **common)
    dust = []
    if "PartType2" in f and f["PartType2/Masses"].shape[0] > 0:
        d = part(f["PartType2"])
        species = f["PartType2/DustSpecies"][:]
        ds = f["DustScheme"].attrs
        sizes = np.atleast_1d(ds["GrainSizes_cgs"]).astype(float)
        dens = np.atleast_1d(ds["GrainDensities_cgs"]).astype(float)
        udens = units["umass"] / units["udist"] ** 3
        for k in range(len(sizes)):
            dk = d[species == k].reset_index(drop=True)
            dk.insert(0, "itype", np.int8(IDUST + k))
            dust.append(frame(dk, "dust", species=k, grain_size=sizes[k] / units["udist"], grain_size_cm=sizes[k],
                              grain_density=dens[k] / udens, grain_density_cgs=dens[k], **common))
    sinks = pd.DataFrame(columns=["x", "y", "z", "m", "h", "hsoft", "maccreted", "spinx", "spiny", "spinz",
                                  "vx", "vy", "vz"], dtype=float)
    if "PartType3" in f and f["PartType3/Masses"].shape[0] > 0:
        g = f["PartType3"]
        x = g["PhantomCoordinates"][:] if "PhantomCoordinates" in g else g["Coordinates"][:] - shift
        v, s = g["Velocities"][:], g["Spins"][:]
        sinks = pd.DataFrame({"x": x[:, 0], "y": x[:, 1], "z": x[:, 2], "m": g["Masses"][:],
                              "h": g["AccretionRadii"][:], "hsoft": g["SofteningRadii"][:],
                              "maccreted": g["AccretedMasses"][:], "spinx": s[:, 0], "spiny": s[:, 1],
                              "spinz": s[:, 2], "vx": v[:, 0], "vy": v[:, 1], "vz": v[:, 2]})
    sinks = frame(sinks, "sinks", **common)
    return Snapshot(gas=gas, dust=dust, sinks=sinks, params=params, time=time, units=units, path=str(path),
                    source="hdf5")


# --- .ev files ------------------------------------------------------------------------------

_LABEL = re.compile(r"\[\s*(\d+)\s+([^\]]*?)\s*\]")


def read_ev(path):
    """A Phantom ``.ev`` file (``<name>NN.ev`` or ``<name>SinkNNNNNNN.ev``) as a DataFrame with
    Phantom's column names (``time, ekin, etherm, epot, etot, totmom, angtot, ...``)."""
    with open(path) as f:
        header = f.readline()
        rows = [line for line in f if line.strip() and not line.lstrip().startswith("#")]
    labels = _LABEL.findall(header)
    if not header.startswith("#") or not labels:
        raise ReadError(path, 1, "expected a Phantom .ev header line `# [01 time] [02 ekin] ...`")
    names = [name for _, name in labels]
    try:
        data = np.array([[float(x) for x in line.split()] for line in rows], dtype=float).reshape(len(rows), -1)
    except ValueError as e:
        raise ReadError(path, 0, f"a data row is not a list of numbers: {e}") from None
    if len(rows) and data.shape[1] != len(names):
        raise ReadError(path, 0, f"rows have {data.shape[1]} columns but the header names {len(names)}")
    return pd.DataFrame(data, columns=names)
