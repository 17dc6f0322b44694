"""dustysph particles in yt (https://yt-project.org).

Two routes, checked with yt 4.4.3:

* ``to_yt(frame)`` turns one particle species (a pandas DataFrame in code units) into a yt
  stream dataset with ``yt.load_particles``. This is the route that renders dust as well as gas.
* ``load_swift(path)`` opens a snapshot written with ``output.swift_compat = true`` through yt's
  SWIFT frontend and works around two of its quirks (see its docstring). It SPH-renders only
  ``PartType0`` (gas); dust (``PartType2``) and sinks (``PartType3``) are plain particle fields
  there (``yt.ParticleProjectionPlot`` works, ``yt.ProjectionPlot`` does not).

Conventions:

* **Smoothing length.** yt's ``smoothing_length`` is the kernel's *support radius* H: its cubic
  kernel lives on r/H in [0, 1]. Phantom's h has support 2h for the cubic kernel (the DataFrame
  attribute ``kernel_support``, and ``/HydroScheme`` "Kernel support in units of Phantom h"),
  so ``to_yt`` passes H = kernel_support * h. Our HDF5 ``SmoothingLengths`` are SWIFT's h,
  H = "Kernel gamma" * h_SWIFT = 2 h_Phantom, but yt's SWIFT frontend takes them as H without the
  factor, which renders every kernel 1.83 times too small (the total mass is unchanged, the
  image is not); ``load_swift`` redefines the field as gamma * SmoothingLengths.
* **Units.** Arrays are in code units; ``frame.attrs["units"]`` gives udist (cm), umass (g) and
  utime (s), and code velocity = udist / utime.
* **Domain.** yt drops (SWIFT frontend) or refuses (stream) particles outside the domain, so the
  default bbox is a cube around every particle's full kernel with a margin. Its centre (the
  default centre of yt's plots) is the middle of the particles, not the origin: pass
  ``center=([0, 0, 0], "code_length")`` to centre a plot on the star. Boundaries are not periodic.
* **Particle type.** The stream frontend SPH-renders any ptype name, provided exactly one ptype
  has both ``density`` and ``smoothing_length``. So gas is ptype ``"gas"`` and dust ``"dust"``,
  one dataset per species. yt also aliases the SPH fields to the ``"gas"`` field type, so
  ``("gas", "density")`` means the *dust* density in a dust dataset; ask for
  ``("dust", "density")`` there to keep it clear.
"""
import inspect
import warnings

import numpy as np

_YT_MISSING = "to_yt needs yt (pip install yt; its SWIFT frontend needs numpy < 2.4)"
_L, _V = "code_length", "code_velocity"
_FIELDS = {"x": ("particle_position_x", _L), "y": ("particle_position_y", _L),
           "z": ("particle_position_z", _L), "vx": ("particle_velocity_x", _V),
           "vy": ("particle_velocity_y", _V), "vz": ("particle_velocity_z", _V),
           "mass": ("particle_mass", "code_mass"), "rho": ("density", "code_mass/code_length**3")}


def _import_yt():
    try:
        import yt
    except ImportError as e:
        raise ImportError(_YT_MISSING) from e
    return yt


def to_yt(frame, *, bbox=None, n_ref=None):
    """Return a yt dataset (``yt.load_particles``) of one species, ready for SPH rendering.

    ``frame`` has columns x, y, z, vx, vy, vz, mass, h (Phantom h), rho in code units, and
    ``frame.attrs`` holds ``units`` ({"udist": cm, "umass": g, "utime": s}), ``kernel_support``
    (support radius in units of h, 2.0 for the cubic kernel), ``kind`` ("gas" or "dust"),
    ``species`` (dust only) and optionally ``time`` (code units). Other numeric columns are
    passed on as dimensionless particle fields of the same name.

    The particle type is ``kind``: ``ds.proj(("gas", "density"), "z")`` or, for dust,
    ``("dust", "density")``; ``ds.all_data()[kind, "particle_mass"]`` etc. The smoothing
    length given to yt is the support radius ``kernel_support * h``.

    ``bbox`` ([[xmin, xmax], [ymin, ymax], [zmin, zmax]], code units) must contain every
    particle; by default it is a cube 2 % wider than all the kernels. ``n_ref`` is passed on
    only to a yt whose ``load_particles`` takes it (yt 3); yt 4 indexes particles with a bitmap
    index and a kd-tree and has no ``n_ref``, so it is ignored there with a warning.
    """
    yt = _import_yt()
    attrs = frame.attrs
    kind = attrs.get("kind", "gas")
    if kind not in ("gas", "dust"):
        raise ValueError(f"frame.attrs['kind'] must be 'gas' or 'dust', not {kind!r}")
    u = attrs["units"]
    pos = frame[["x", "y", "z"]].to_numpy(dtype=float)
    support = float(attrs["kernel_support"]) * frame["h"].to_numpy(dtype=float)

    if bbox is None:
        lo, hi = (pos - support[:, None]).min(axis=0), (pos + support[:, None]).max(axis=0)
        half = 0.51 * (hi - lo).max()
        bbox = np.stack([(lo + hi) / 2 - half, (lo + hi) / 2 + half], axis=1)
    bbox = np.asarray(bbox, dtype=float)
    outside = np.any((pos < bbox[:, 0]) | (pos >= bbox[:, 1]), axis=1)
    if outside.any():
        raise ValueError(f"{outside.sum()} of {len(pos)} particles lie outside bbox {bbox.tolist()}")

    data = {(kind, "smoothing_length"): (support, "code_length")}
    for col in frame.columns:
        if col != "h" and np.issubdtype(frame[col].dtype, np.number):
            name, unit = _FIELDS.get(col, (col, ""))
            data[kind, name] = (frame[col].to_numpy(dtype=float), unit)

    kwargs = {}
    if n_ref is not None:
        if "n_ref" in inspect.signature(yt.load_particles).parameters:
            kwargs["n_ref"] = n_ref
        else:
            warnings.warn("yt >= 4 has no n_ref (bitmap index + kd-tree); ignored", stacklevel=2)
    name = kind if kind == "gas" else f"dust species {attrs.get('species', 0)}"
    return yt.load_particles(
        data, length_unit=u["udist"], mass_unit=u["umass"], time_unit=u["utime"],
        velocity_unit=u["udist"] / u["utime"], bbox=bbox, sim_time=attrs.get("time", 0.0),
        periodicity=(False, False, False), dataset_name=name, **kwargs)


def load_swift(path):
    """Open a ``swift_compat`` HDF5 snapshot with yt's SWIFT frontend, with two fixes.

    * yt reads ``PartType0/SmoothingLengths`` (SWIFT's h) as the support radius; here
      ``("PartType0", "smoothing_length")`` and ``("gas", "smoothing_length")`` are
      "Kernel gamma" x SmoothingLengths = 2 h_Phantom, the support our cubic kernel has.
    * yt aliases the ``("gas", ...)`` fields to *every* particle type that has a density, and
      the last one set up wins, in an order that changes from one Python process to the next
      (hash randomisation). With ``PartType2/Densities`` in the file, ``("gas", "density")``,
      ``("gas", "mass")`` etc. are then the dust's about half the time and ``ProjectionPlot``
      raises NotImplementedError. Here every ``("gas", ...)`` field reads ``PartType0``.

    Only the gas is SPH-rendered by this frontend; use ``to_yt`` for dust images.
    """
    yt = _import_yt()
    ds = yt.load(str(path))
    gamma = float(np.ravel(ds.parameters["hydro"]["Kernel gamma"])[0])

    def _support(field, data):
        return gamma * data["PartType0", "SmoothingLengths"]

    ds.add_field(("PartType0", "smoothing_length"), _support, sampling_type="particle",
                 units="code_length", force_override=True)
    fi = ds.field_info
    gas = {k: fi[k].alias_name[1] for k in list(fi)
           if k[0] == "gas" and fi[k].is_alias and fi[k].alias_name[0] != "PartType0"}
    gas["gas", "smoothing_length"] = "smoothing_length"
    for key, name in gas.items():
        ds.add_field(key, lambda field, data, src=("PartType0", name): data[src],
                     sampling_type="particle", units=fi[key].units, force_override=True)
    return ds
