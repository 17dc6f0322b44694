//! HDF5 snapshots in the SWIFT-flavoured layout of ECOSYSTEM.md §2.4, which swiftsimio, yt's
//! SWIFT frontend (with `output.swift_compat = true`, which writes `Code = "SWIFT"`), splash's
//! gadget_hdf5 reader and plain h5py open.
//!
//! * `/Header`: scalars as 1-element arrays (swiftsimio indexes `[0]`), `BoxSize`, `Shift`
//!   (the offset added to every coordinate so that they lie in `[0, BoxSize)`), particle counts
//!   for types 0..6 (gas in `PartType0`; `PartType2` dust and `PartType3` sinks are reserved);
//! * `/Units`, `/InternalCodeUnits`: cgs values of the code units;
//! * `/PhysicalConstants/CGS`: the constants actually used;
//! * `/Parameters`: every resolved config key as a `Section:key` string attribute;
//! * `/HydroScheme`: kernel, its SWIFT `Kernel gamma`, hfact, EOS, viscosity;
//! * `/PartType0`: datasets with the nine SWIFT unit attributes plus `Description` and `Units`.
//!
//! Smoothing lengths are stored in SWIFT's convention, `h_SWIFT = R_kern h / γ_K` (so that
//! `γ_K h_SWIFT` is the kernel support); `PhantomSmoothingLengths` keeps Phantom's h exactly,
//! and `PhantomCoordinates` the unshifted positions exactly.

use crate::engine::Simulation;
use crate::units::{Dim, UnitSystem};
use hdf5::types::VarLenUnicode;
use hdf5::{Group, H5Type, Location};
use std::path::Path;

/// What `PhantomCoordinates` holds: `Coordinates` minus the shift, to the bit (a shifted and
/// unshifted float differ in their last bits, and a round trip through the file must not).
const UNSHIFTED: &str = "Positions in the simulation's frame (no shift), exactly as in the run and its Phantom dumps";

/// SWIFT's kernel gamma (support radius over SWIFT h; Dehnen & Aly 2012 Table 1).
pub fn swift_kernel_gamma(kernel: crate::kernel::KernelChoice) -> f64 {
    use crate::kernel::KernelChoice::*;
    match kernel {
        Cubic => 1.825742,
        Quartic => 2.018932,
        Quintic => 2.195775,
        WendlandC2 => 1.936492,
        WendlandC4 => 2.207940,
        WendlandC6 => 2.449490,
    }
}

fn attr<T: H5Type + Copy>(loc: &Location, name: &str, values: &[T]) -> hdf5::Result<()> {
    loc.new_attr::<T>().shape(values.len()).create(name)?.write_raw(values)
}

fn attr_str(loc: &Location, name: &str, value: &str) -> hdf5::Result<()> {
    let v: VarLenUnicode = value.parse().map_err(|e| hdf5::Error::from(format!("{e:?}")))?;
    loc.new_attr::<VarLenUnicode>().create(name)?.write_scalar(&v)
}

fn attr_ascii(loc: &Location, name: &str, value: &str) -> hdf5::Result<()> {
    let v = hdf5::types::FixedAscii::<32>::from_ascii(value).map_err(|e| hdf5::Error::from(format!("{e:?}")))?;
    loc.new_attr::<hdf5::types::FixedAscii<32>>().create(name)?.write_scalar(&v)
}

/// Write one dataset with SWIFT's unit attributes.
fn dataset<T: H5Type + Copy>(
    g: &Group,
    name: &str,
    data: &[T],
    cols: usize,
    dim: Dim,
    units: &UnitSystem,
    description: &str,
    unit_text: &str,
) -> hdf5::Result<()> {
    let n = data.len() / cols;
    let ds = if cols == 1 {
        g.new_dataset::<T>().shape(n).create(name)?
    } else {
        g.new_dataset::<T>().shape((n, cols)).create(name)?
    };
    ds.write_raw(data)?;
    attr(&ds, "U_M exponent", &[dim.m as f32])?;
    attr(&ds, "U_L exponent", &[dim.l as f32])?;
    attr(&ds, "U_t exponent", &[dim.t as f32])?;
    attr(&ds, "U_I exponent", &[0.0f32])?;
    attr(&ds, "U_T exponent", &[0.0f32])?;
    attr(&ds, "a-scale exponent", &[0.0f32])?;
    attr(&ds, "h-scale exponent", &[0.0f32])?;
    let cgs = units.cgs_per_code(dim);
    attr(&ds, "Conversion factor to CGS (not including cosmological corrections)", &[cgs])?;
    attr(&ds, "Conversion factor to physical CGS (including cosmological corrections)", &[cgs])?;
    attr_str(&ds, "Description", description)?;
    attr_str(&ds, "Units", unit_text)?;
    Ok(())
}

/// Box size and shift written to the snapshot: the domain where it holds every particle (always
/// for periodic dimensions), else the particles' bounding box with a 5% margin.
pub fn box_and_shift(sim: &Simulation) -> ([f64; 3], [f64; 3]) {
    let (lo, hi) = crate::tree::bounding_box(&sim.particles.x);
    let d = &sim.domain;
    let mut size = [0.0; 3];
    let mut shift = [0.0; 3];
    for k in 0..3 {
        if d.periodic[k] || (lo[k] >= d.lo[k] && hi[k] < d.hi[k]) {
            size[k] = d.hi[k] - d.lo[k];
            shift[k] = -d.lo[k];
        } else {
            let margin = 0.05 * (hi[k] - lo[k]).max(1e-10);
            size[k] = hi[k] - lo[k] + 2.0 * margin;
            shift[k] = margin - lo[k];
        }
    }
    (size, shift)
}

/// Write snapshot `path` atomically.
pub fn write(path: &Path, sim: &Simulation) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    super::write_atomically(path, |tmp| -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
        write_file(tmp, sim)?;
        Ok(())
    })
}

fn write_file(path: &Path, sim: &Simulation) -> hdf5::Result<()> {
    let units = sim.cfg.unit_system().map_err(|e| hdf5::Error::from(e.to_string()))?;
    let f = hdf5::File::create(path)?;
    let p = &sim.particles;
    let n = p.len();
    let (box_size, shift) = box_and_shift(sim);

    let h = f.create_group("Header")?;
    // yt recognises its SWIFT frontend by this string alone (output.swift_compat), and decodes it
    // as bytes: a scalar fixed-length ASCII string, as SWIFT writes it
    attr_ascii(&h, "Code", if sim.cfg.output.swift_compat { "SWIFT" } else { "dustysph" })?;
    attr_str(&h, "WrittenBy", concat!("dustysph ", env!("CARGO_PKG_VERSION")))?;
    attr_str(&h, "CodeVersion", env!("CARGO_PKG_VERSION"))?;
    attr_str(&h, "RunName", &sim.cfg.run.name)?;
    attr_str(&h, "Units", "all header values in code units (see /Units; G = 1)")?;
    attr(&h, "Dimension", &[3i32])?;
    attr(&h, "Time", &[sim.t])?;
    attr(&h, "Step", &[sim.step as i64])?;
    attr(&h, "Redshift", &[0.0f64])?;
    attr(&h, "Scale-factor", &[1.0f64])?;
    attr(&h, "BoxSize", &box_size)?;
    attr(&h, "Shift", &shift)?;
    let mut counts = [0u64; 7];
    counts[0] = n as u64;
    counts[2] = sim.dust.iter().map(|d| d.particles.len() as u64).sum();
    counts[3] = sim.sinks.len() as u64;
    attr(&h, "NumPart_ThisFile", &counts)?;
    attr(&h, "NumPart_Total", &counts)?;
    attr(&h, "NumPart_Total_HighWord", &[0u64; 7])?;
    attr(&h, "MassTable", &[0.0f64; 7])?;
    attr(&h, "NumFilesPerSnapshot", &[1i32])?;
    attr(&h, "Flag_Entropy_ICs", &[0i32])?;
    attr(&h, "Periodic", &sim.domain.periodic.map(i32::from))?;

    for gname in ["Units", "InternalCodeUnits"] {
        let g = f.create_group(gname)?;
        attr(&g, "Unit length in cgs (U_L)", &[units.udist])?;
        attr(&g, "Unit mass in cgs (U_M)", &[units.umass])?;
        attr(&g, "Unit time in cgs (U_t)", &[units.utime])?;
        attr(&g, "Unit current in cgs (U_I)", &[1.0f64])?;
        attr(&g, "Unit temperature in cgs (U_T)", &[1.0f64])?;
    }
    let pc = f.create_group("PhysicalConstants")?.create_group("CGS")?;
    let c = units.constants;
    attr(&pc, "G", &[c.g])?;
    attr(&pc, "au", &[c.au])?;
    attr(&pc, "Msun", &[c.msun])?;
    attr(&pc, "year", &[c.year])?;
    let policy = f.create_group("Policy")?;
    attr(&policy, "cosmological integration", &[0i32])?;
    let cosmo = f.create_group("Cosmology")?;
    attr(&cosmo, "Cosmological run", &[0i32])?;
    let params = f.create_group("Parameters")?;
    for (k, v) in sim.cfg.flattened() {
        attr_str(&params, &k, &v)?;
    }
    let periodic = if sim.domain.periodic.iter().all(|&x| x) { "1" } else { "0" };
    attr_str(&params, "InitialConditions:periodic", periodic)?;
    let hs = f.create_group("HydroScheme")?;
    attr_str(&hs, "Kernel function", sim.cfg.sph.kernel.name())?;
    attr(&hs, "Kernel gamma", &[swift_kernel_gamma(sim.cfg.sph.kernel)])?;
    attr(&hs, "Kernel support in units of Phantom h", &[sim.cfg.sph.kernel.support()])?;
    attr(&hs, "hfact", &[sim.cfg.sph.hfact])?;
    attr(&hs, "Adiabatic index", &[sim.cfg.eos.gamma])?;
    attr_str(&hs, "EOS", &format!("{:?}", sim.cfg.eos.r#type))?;
    attr_str(&hs, "Viscosity", &format!("{:?}", sim.cfg.viscosity.form))?;
    attr(&hs, "Viscosity alpha", &[sim.cfg.viscosity.alpha])?;
    attr(&hs, "Viscosity beta", &[sim.cfg.viscosity.beta])?;
    attr(&hs, "Conductivity alpha_u", &[sim.cfg.viscosity.alpha_u])?;
    f.create_group("SubgridScheme")?;
    write_dust_scheme(&f, sim, &units)?;

    let g = f.create_group("PartType0")?;
    let order = p.order_by_id();
    let flat3 = |v: &[[f64; 3]], s: [f64; 3]| -> Vec<f64> {
        order.iter().flat_map(|&i| [v[i][0] + s[0], v[i][1] + s[1], v[i][2] + s[2]]).collect()
    };
    let col = |v: &[f64]| -> Vec<f64> { order.iter().map(|&i| v[i]).collect() };
    let col32 = |v: &[f64], s: f64| -> Vec<f32> { order.iter().map(|&i| (v[i] * s) as f32).collect() };
    let gamma_k = swift_kernel_gamma(sim.cfg.sph.kernel);
    let h_swift = sim.cfg.sph.kernel.support() / gamma_k;
    let ul = "code length (au by default)";
    dataset(
        &g,
        "Coordinates",
        &flat3(&p.x, shift),
        3,
        Dim::LENGTH,
        &units,
        "Positions, shifted by Header/Shift into [0, BoxSize)",
        ul,
    )?;
    dataset(&g, "PhantomCoordinates", &flat3(&p.x, [0.0; 3]), 3, Dim::LENGTH, &units, UNSHIFTED, ul)?;
    dataset(&g, "Velocities", &flat3(&p.v, [0.0; 3]), 3, Dim::VELOCITY, &units, "Velocities", "code velocity")?;
    dataset(
        &g,
        "Accelerations",
        &flat3(&p.a, [0.0; 3]),
        3,
        Dim::ACCELERATION,
        &units,
        "Accelerations from hydrodynamics, drag and self-gravity (sinks' pull excluded)",
        "code acceleration",
    )?;
    dataset(&g, "Masses", &col(&p.m), 1, Dim::MASS, &units, "Particle masses", "code mass")?;
    dataset(
        &g,
        "SmoothingLengths",
        &col32(&p.h, h_swift),
        1,
        Dim::LENGTH,
        &units,
        "SWIFT smoothing lengths: kernel support = Kernel gamma x this",
        ul,
    )?;
    dataset(
        &g,
        "PhantomSmoothingLengths",
        &col(&p.h),
        1,
        Dim::LENGTH,
        &units,
        "Phantom smoothing lengths h (cubic kernel support 2h)",
        ul,
    )?;
    dataset(&g, "Densities", &col32(&p.rho, 1.0), 1, Dim::DENSITY, &units, "SPH densities", "code density")?;
    dataset(
        &g,
        "InternalEnergies",
        &col(&p.u),
        1,
        Dim::SPECIFIC_ENERGY,
        &units,
        "Specific internal energies",
        "code energy/mass",
    )?;
    dataset(&g, "Pressures", &col32(&sim.pressure, 1.0), 1, Dim::PRESSURE, &units, "Pressures", "code pressure")?;
    dataset(&g, "GradHTerms", &col32(&p.omega, 1.0), 1, Dim::NONE, &units, "Grad-h terms Omega", "dimensionless")?;
    let ids: Vec<i64> = order.iter().map(|&i| p.id[i] as i64).collect();
    dataset(&g, "ParticleIDs", &ids, 1, Dim::NONE, &units, "Unique particle identifiers", "dimensionless")?;
    let fixed: Vec<i8> = order.iter().map(|&i| i8::from(p.fixed[i])).collect();
    dataset(&g, "BoundaryFlags", &fixed, 1, Dim::NONE, &units, "1 for boundary particles held fixed", "dimensionless")?;
    if sim.gravity.is_some() {
        dataset(
            &g,
            "Potentials",
            &col(&p.phi),
            1,
            Dim::SPECIFIC_ENERGY,
            &units,
            "Self-gravity potential per unit mass",
            "code energy/mass",
        )?;
    }
    if !sim.dust.is_empty() {
        write_dust(&f, sim, &units)?;
    }
    if !sim.sinks.is_empty() {
        write_sinks(&f, sim, &units)?;
    }
    f.close()?;
    Ok(())
}

/// `PartType3`: the sink particles (SWIFT's sink type).
fn write_sinks(f: &hdf5::File, sim: &Simulation, units: &UnitSystem) -> hdf5::Result<()> {
    let g = f.create_group("PartType3")?;
    let s = &sim.sinks;
    let (_, shift) = box_and_shift(sim);
    let flat = |v: &[[f64; 3]], sh: [f64; 3]| -> Vec<f64> {
        v.iter().flat_map(|x| [x[0] + sh[0], x[1] + sh[1], x[2] + sh[2]]).collect()
    };
    let ul = "code length (au by default)";
    dataset(&g, "Coordinates", &flat(&s.x, shift), 3, Dim::LENGTH, units, "Positions, shifted by Header/Shift", ul)?;
    dataset(&g, "PhantomCoordinates", &flat(&s.x, [0.0; 3]), 3, Dim::LENGTH, units, UNSHIFTED, ul)?;
    dataset(&g, "Velocities", &flat(&s.v, [0.0; 3]), 3, Dim::VELOCITY, units, "Velocities", "code velocity")?;
    dataset(&g, "Masses", &s.m, 1, Dim::MASS, units, "Sink masses (accreted mass included)", "code mass")?;
    let spin_dim = crate::units::Dim { l: 2, m: 1, t: -1 };
    dataset(
        &g,
        "Spins",
        &flat(&s.spin, [0.0; 3]),
        3,
        spin_dim,
        units,
        "Spin angular momenta",
        "code mass length^2/time",
    )?;
    dataset(&g, "AccretionRadii", &s.r_acc, 1, Dim::LENGTH, units, "Accretion radii h_acc", ul)?;
    dataset(
        &g,
        "SofteningRadii",
        &s.softening,
        1,
        Dim::LENGTH,
        units,
        "Radius of kernel softening of the sink's gravity (0: none)",
        ul,
    )?;
    dataset(&g, "AccretedMasses", &s.accreted_mass, 1, Dim::MASS, units, "Mass accreted so far", "code mass")?;
    let ids: Vec<i64> = s.id.iter().map(|&i| i as i64).collect();
    dataset(&g, "ParticleIDs", &ids, 1, Dim::NONE, units, "Unique identifiers (after gas and dust)", "dimensionless")?;
    let n_acc: Vec<i64> = s.accreted_count.iter().map(|&i| i as i64).collect();
    dataset(&g, "NumberAccreted", &n_acc, 1, Dim::NONE, units, "Particles accreted so far", "dimensionless")?;
    Ok(())
}

/// `/DustScheme`: method, drag law, Epstein prefactor, species and their grains (cgs).
fn write_dust_scheme(f: &hdf5::File, sim: &Simulation, units: &UnitSystem) -> hdf5::Result<()> {
    let g = f.create_group("DustScheme")?;
    attr_str(&g, "Method", "two-fluid")?;
    attr_str(&g, "Drag", &format!("{:?}", sim.cfg.dust.drag))?;
    attr_str(&g, "Integration", &format!("{:?}", sim.cfg.dust.integration))?;
    attr(&g, "EpsteinPrefactor", &[sim.cfg.dust.epstein_prefactor])?;
    attr_str(
        &g,
        "EpsteinPrefactorMeaning",
        "v_th / c_iso in the Epstein stopping time: sqrt(8/pi) physical, 1 legacy",
    )?;
    attr(&g, "NumSpecies", &[sim.dust.len() as i32])?;
    let sizes: Vec<f64> = sim.dust.iter().map(|d| d.grain.size * units.udist).collect();
    let dens: Vec<f64> = sim.dust.iter().map(|d| d.grain.density * units.cgs_per_code(Dim::DENSITY)).collect();
    attr(&g, "GrainSizes_cgs", &sizes)?;
    attr(&g, "GrainDensities_cgs", &dens)?;
    attr(&g, "OverdampedFraction", &sim.overdamped_fraction())?;
    attr_str(
        &g,
        "OverdampedFractionMeaning",
        "per species: fraction of gas particles with h > c_s t_s (Laibe & Price 2012a)",
    )?;
    attr_str(&g, "StoppingTimeConvention", "t_s = rho_g rho_d / (K (rho_g + rho_d)), two-fluid (Laibe & Price 2012a)")?;
    Ok(())
}

/// `/PartType2`: every dust species together, with its species index, grain size and stopping time.
fn write_dust(f: &hdf5::File, sim: &Simulation, units: &UnitSystem) -> hdf5::Result<()> {
    let g = f.create_group("PartType2")?;
    let gamma_k = swift_kernel_gamma(sim.cfg.sph.kernel);
    let h_swift = sim.cfg.sph.kernel.support() / gamma_k;
    let mut x0 = Vec::new();
    let (mut x, mut v, mut m, mut hs, mut hp, mut rho, mut ids, mut species, mut size, mut ts) =
        (vec![], vec![], vec![], vec![], vec![], vec![], vec![], vec![], vec![], vec![]);
    let (_, shift) = box_and_shift(sim);
    for (k, d) in sim.dust.iter().enumerate() {
        let p = &d.particles;
        for i in p.order_by_id() {
            x.extend((0..3).map(|c| p.x[i][c] + shift[c]));
            x0.extend(p.x[i]);
            v.extend(p.v[i]);
            m.push(p.m[i]);
            hs.push((p.h[i] * h_swift) as f32);
            hp.push(p.h[i]);
            rho.push(p.rho[i] as f32);
            ids.push(p.id[i] as i64);
            species.push(k as i8);
            size.push(d.grain.size as f32);
            ts.push(d.t_s.get(i).copied().unwrap_or(f64::INFINITY) as f32);
        }
    }
    let ul = "code length (au by default)";
    dataset(&g, "Coordinates", &x, 3, Dim::LENGTH, units, "Positions, shifted by Header/Shift into [0, BoxSize)", ul)?;
    dataset(&g, "PhantomCoordinates", &x0, 3, Dim::LENGTH, units, UNSHIFTED, ul)?;
    dataset(&g, "Velocities", &v, 3, Dim::VELOCITY, units, "Velocities", "code velocity")?;
    dataset(&g, "Masses", &m, 1, Dim::MASS, units, "Particle masses", "code mass")?;
    dataset(
        &g,
        "SmoothingLengths",
        &hs,
        1,
        Dim::LENGTH,
        units,
        "SWIFT smoothing lengths: kernel support = Kernel gamma x this",
        ul,
    )?;
    dataset(&g, "PhantomSmoothingLengths", &hp, 1, Dim::LENGTH, units, "Phantom smoothing lengths h", ul)?;
    // not `Densities`: yt's SWIFT frontend takes every type with `Densities` for its gas fields
    dataset(
        &g,
        "DustDensities",
        &rho,
        1,
        Dim::DENSITY,
        units,
        "Dust densities (summed over the same species)",
        "code density",
    )?;
    dataset(
        &g,
        "ParticleIDs",
        &ids,
        1,
        Dim::NONE,
        units,
        "Unique particle identifiers (after the gas)",
        "dimensionless",
    )?;
    dataset(&g, "DustSpecies", &species, 1, Dim::NONE, units, "Index into dust.species (0-based)", "dimensionless")?;
    dataset(&g, "GrainSizes", &size, 1, Dim::LENGTH, units, "Grain radius s", ul)?;
    dataset(
        &g,
        "StoppingTimes",
        &ts,
        1,
        Dim::TIME,
        units,
        "Smallest pair stopping time t_s with the gas (two-fluid convention)",
        "code time",
    )?;
    Ok(())
}
