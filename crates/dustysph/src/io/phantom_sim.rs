//! A simulation as a Phantom full dump and back (ECOSYSTEM.md §1.4–§1.7): the header tags in
//! Phantom's order, `itype` first among the int*1 arrays, one `dustfrac` per species, grains in
//! code units, sinks with all 30 columns, and initial conditions from any Phantom full dump
//! (`dustysph run --from DUMP`).
//!
//! Particle types: gas 1, gas boundary 3, dust species k 7 + k, its boundary particles 18 + k
//! (Phantom's `igas`, `iboundary`, `idust`, `idustbound`). Masses are per type (`massoftype`);
//! a type whose particles do not all share one mass also gets a per-particle `pmass` array
//! (read back by dustysph; other readers see `massoftype`, the first particle's mass).
//! Accreted particles leave the simulation's arrays when accreted; the dumps keep them, as
//! Phantom does, with their state at accretion and h < 0 (after the live particles of their
//! type). On reading, accreted or dead particles (h < 0) are skipped.
//!
//! Phantom has no tags for three dustysph settings; they travel as extra header entries, which
//! Phantom and the other readers ignore: `iradius` (int*4: 1 when the locally isothermal
//! profile uses the cylindrical R, Phantom's ieos 3 uses the spherical r), `cs0` and `r0`
//! (default real: the profile's own reference, so that a round trip keeps it exactly),
//! `iperiodic` ×3 (int*4: periodicity per axis; Phantom's periodic runs are periodic in all
//! three).

use super::phantom::{file_id, Dump, Header, Kind, Tagged, Values};
use crate::config::{Config, EosKind, SinkConfig, SpeciesConfig};
use crate::domain::Domain;
use crate::engine::Simulation;
use crate::eos::RadiusKind;
use crate::particles::{NewParticle, Particles};
use crate::setups::InitialConditions;
use crate::units::Constants;

/// Phantom's number of particle types in a dusty build (`maxtypes = 6 + 2 maxdustlarge`).
pub const NTYPES: usize = 28;
/// Phantom's `igas`.
pub const IGAS: i64 = 1;
/// Phantom's `iboundary`.
pub const IBOUNDARY: i64 = 3;
/// Phantom's `idust`: the first dust type.
pub const IDUST: i64 = 7;
/// Phantom's `idustbound`: the first dust boundary type.
pub const IDUSTBOUND: i64 = 18;
/// Most dust species a Phantom dump can hold (`maxdustlarge`).
pub const MAX_DUST: usize = 11;

/// Phantom's 30 sink columns, in order (velocities follow).
pub const SINK_COLUMNS: [&str; 30] = [
    "x",
    "y",
    "z",
    "m",
    "h",
    "hsoft",
    "maccreted",
    "spinx",
    "spiny",
    "spinz",
    "tlast",
    "lum",
    "Teff",
    "Reff",
    "mdotloss",
    "mdotav",
    "mprev",
    "massenc",
    "J2",
    "Rstrom",
    "rate_ion",
    "tbirth",
    "vwind",
    "Twind",
    "ieject",
    "sftype",
    "nseed",
    "Rbondi",
    "Pr_Bondi",
    "alpha",
];

/// Phantom's `ieos` of a dustysph equation of state.
fn ieos(kind: EosKind) -> i64 {
    match kind {
        EosKind::Isothermal => 1,
        EosKind::Adiabatic => 2,
        EosKind::LocallyIsothermal => 3,
    }
}

/// `dd/mm/yyyy hh:mm:ss.s` (UTC) of now.
fn timestamp() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // civil date from days since 1970-01-01 (Howard Hinnant's algorithm)
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{day:02}/{month:02}/{year:04} {:02}:{:02}:{:02}.0", rem / 3600, rem % 3600 / 60, rem % 60)
}

/// One particle row of a dump: live particles by reference, accreted ones by their record.
#[derive(Clone, Copy)]
struct Row {
    itype: i64,
    id: u64,
    x: [f64; 3],
    v: [f64; 3],
    m: f64,
    /// Negative for accreted particles.
    h: f64,
    u: f64,
    dt: f64,
    poten: f64,
}

/// The dump's particle rows: each phase's live particles in id order, then its accreted ones
/// (h < 0, Phantom's mark), gas first.
fn rows(sim: &Simulation) -> Vec<Row> {
    let mut out = Vec::new();
    for (k, p) in sim.phases().enumerate() {
        let (live, fixed) = if k == 0 { (IGAS, IBOUNDARY) } else { (IDUST + k as i64 - 1, IDUSTBOUND + k as i64 - 1) };
        for i in p.order_by_id() {
            out.push(Row {
                itype: if p.fixed[i] { fixed } else { live },
                id: p.id[i],
                x: p.x[i],
                v: p.v[i],
                m: p.m[i],
                h: p.h[i],
                u: p.u[i],
                dt: if p.dt_want[i].is_finite() { p.dt_want[i] } else { 0.0 },
                poten: p.m[i] * p.phi[i],
            });
        }
        for a in sim.accreted.iter().filter(|a| a.phase == k) {
            let (x, v, m, h) = (a.x, a.v, a.m, -a.h.abs().max(f64::MIN_POSITIVE));
            out.push(Row { itype: live, id: a.id, x, v, m, h, u: 0.0, dt: 0.0, poten: 0.0 });
        }
    }
    out
}

/// The dump of `sim` as snapshot number `index`.
pub fn dump_of(sim: &Simulation, index: usize) -> Result<Dump, String> {
    let n_species = sim.dust.len();
    if n_species > MAX_DUST {
        return Err(format!("{n_species} dust species; a Phantom dump holds at most {MAX_DUST}"));
    }
    let rows = rows(sim);
    let mut count = [0i64; NTYPES];
    let mut mass = [0.0f64; NTYPES];
    let mut uniform = true;
    for r in &rows {
        let slot = (r.itype - 1) as usize;
        if count[slot] == 0 {
            mass[slot] = r.m;
        } else if r.m != mass[slot] {
            uniform = false;
        }
        count[slot] += 1;
    }
    let n = rows.len();
    let column = |f: &dyn Fn(&Row) -> f64| -> Vec<f64> { rows.iter().map(f).collect() };
    let real = |tag: &str, v: Vec<f64>| Tagged { tag: tag.into(), values: Values::Real(Kind::Real, v) };
    let real4 = |tag: &str, v: Vec<f64>| Tagged { tag: tag.into(), values: Values::Real(Kind::Real4, v) };
    let mut arrays = Vec::new();
    if n_species > 0 || count[(IBOUNDARY - 1) as usize] > 0 {
        arrays.push(Tagged {
            tag: "itype".into(),
            values: Values::Int(Kind::Int1, rows.iter().map(|r| r.itype).collect()),
        });
    }
    arrays.push(Tagged {
        tag: "iorig".into(),
        values: Values::Int(Kind::Int8, rows.iter().map(|r| r.id as i64).collect()),
    });
    for (c, tag) in ["x", "y", "z"].iter().enumerate() {
        arrays.push(real(tag, column(&|r| r.x[c])));
    }
    for _ in 0..n_species {
        arrays.push(real("dustfrac", vec![0.0; n]));
    }
    for (c, tag) in ["vx", "vy", "vz"].iter().enumerate() {
        arrays.push(real(tag, column(&|r| r.v[c])));
    }
    if sim.cfg.eos.r#type == EosKind::Adiabatic {
        arrays.push(real("u", column(&|r| r.u)));
    }
    if !uniform {
        arrays.push(real("pmass", column(&|r| r.m)));
    }
    arrays.push(real4("h", column(&|r| r.h)));
    arrays.push(real4("alpha", vec![sim.cfg.viscosity.alpha; n]));
    if sim.cfg.timestep.individual {
        arrays.push(real4("dt", column(&|r| r.dt)));
    }
    if sim.gravity.is_some() {
        arrays.push(real4("poten", column(&|r| r.poten)));
    }
    let sinks = sink_arrays(sim);
    let header = header_of(sim, index, &count, &mass, n)?;
    let mut physics = String::from("hydro");
    if sim.gravity.is_some() {
        physics.push_str("+grav");
    }
    if n_species > 0 {
        physics.push_str("+dust");
    }
    Ok(Dump {
        file_id: file_id(&physics, &timestamp()),
        header,
        particles: arrays,
        n_sinks: sim.sinks.len(),
        sinks,
        n_particles: n,
    })
}

/// Block 2: Phantom's 30 sink columns and the velocities.
fn sink_arrays(sim: &Simulation) -> Vec<Tagged> {
    let s = &sim.sinks;
    let col = |tag: &str| -> Vec<f64> {
        (0..s.len())
            .map(|k| match tag {
                "x" => s.x[k][0],
                "y" => s.x[k][1],
                "z" => s.x[k][2],
                "m" => s.m[k],
                "h" => s.r_acc[k],
                "hsoft" => s.softening[k],
                "maccreted" => s.accreted_mass[k],
                "spinx" => s.spin[k][0],
                "spiny" => s.spin[k][1],
                "spinz" => s.spin[k][2],
                "vx" => s.v[k][0],
                "vy" => s.v[k][1],
                "vz" => s.v[k][2],
                _ => 0.0,
            })
            .collect()
    };
    SINK_COLUMNS
        .iter()
        .chain(["vx", "vy", "vz"].iter())
        .map(|tag| Tagged { tag: (*tag).into(), values: Values::Real(Kind::Real, col(tag)) })
        .collect()
}

/// The eight header blocks, tag for tag as Phantom writes them for a two-fluid dusty disc.
fn header_of(
    sim: &Simulation,
    index: usize,
    count: &[i64; NTYPES],
    mass: &[f64; NTYPES],
    n: usize,
) -> Result<Header, String> {
    let cfg = &sim.cfg;
    let units = cfg.unit_system().map_err(|e| e.to_string())?;
    let n_species = sim.dust.len();
    let mut h = Header::default();
    let version: Vec<i64> = env!("CARGO_PKG_VERSION").split('.').map(|s| s.parse().unwrap_or(0)).collect();
    h.push_int(Kind::Int, "nparttot", n as i64);
    h.push_int(Kind::Int, "ntypes", NTYPES as i64);
    for &c in count {
        h.push_int(Kind::Int, "npartoftype", c);
    }
    for (tag, v) in [
        ("nblocks", 1),
        ("nptmass", sim.sinks.len() as i64),
        ("ndustlarge", n_species as i64),
        ("ndustsmall", 0),
        ("idust", IDUST),
        ("idtmax_n", 1),
        ("idtmax_frac", 0),
        ("idumpfile", index as i64),
        ("majorv", version.first().copied().unwrap_or(0)),
        ("minorv", version.get(1).copied().unwrap_or(0)),
        ("microv", version.get(2).copied().unwrap_or(0)),
        ("isink", 0),
    ] {
        h.push_int(Kind::Int, tag, v);
    }
    h.push_int(Kind::Int4, "iexternalforce", 0);
    h.push_int(Kind::Int4, "ieos", ieos(cfg.eos.r#type));
    h.push_int(Kind::Int4, "iradius", i64::from(cfg.eos.radius == RadiusKind::Cylindrical));
    for p in sim.domain.periodic {
        h.push_int(Kind::Int4, "iperiodic", i64::from(p));
    }
    h.push_int(Kind::Int8, "nparttot", n as i64);
    h.push_int(Kind::Int8, "ntypes", NTYPES as i64);
    for &c in count {
        h.push_int(Kind::Int8, "npartoftype", c);
    }
    // the EOS options of write_headeropts_eos: c_s² = polyk r^(-2 qfacdisc), RK2 = 1.5 polyk
    let e = &cfg.eos;
    let (gamma, polyk, q) = match e.r#type {
        EosKind::Isothermal => (1.0, e.cs0 * e.cs0, 0.0),
        EosKind::LocallyIsothermal => (1.0, e.cs0 * e.cs0 * e.r0.powf(2.0 * e.q), e.q),
        EosKind::Adiabatic => (e.gamma, 0.0, 0.0),
    };
    let tot = sim.totals();
    let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    for (tag, v) in [
        ("gamma", gamma),
        ("RK2", 1.5 * polyk),
        ("polyk2", 0.0),
        ("qfacdisc", q),
        ("qfacdisc2", 0.0),
        ("cs_min", 0.0),
        ("time", sim.t),
        ("dtmax", cfg.run.dt_output),
        ("rhozero", 0.0),
        ("hfact", cfg.sph.hfact),
        ("tolh", cfg.sph.tolh),
        ("C_cour", cfg.timestep.C_cour),
        ("C_force", cfg.timestep.C_force),
        ("alpha", cfg.viscosity.alpha),
        ("alphau", cfg.viscosity.alpha_u),
        ("alphaB", 0.0),
    ] {
        h.push_real(Kind::Real, tag, v);
    }
    for &m in mass {
        h.push_real(Kind::Real, "massoftype", m);
    }
    for tag in ["Bextx", "Bexty", "Bextz", "dum"] {
        h.push_real(Kind::Real, tag, 0.0);
    }
    if sim.domain.periodic.iter().any(|&p| p) {
        let d = &sim.domain;
        for (tag, v) in [
            ("xmin", d.lo[0]),
            ("xmax", d.hi[0]),
            ("ymin", d.lo[1]),
            ("ymax", d.hi[1]),
            ("zmin", d.lo[2]),
            ("zmax", d.hi[2]),
        ] {
            h.push_real(Kind::Real, tag, v);
        }
    }
    for (tag, v) in [
        ("get_conserv", 1.0),
        ("mtot_in", tot.mass),
        ("etot_in", tot.ekin + tot.etherm + tot.epot),
        ("angtot_in", norm(tot.angular_momentum)),
        ("totmom_in", norm(tot.momentum)),
    ] {
        h.push_real(Kind::Real, tag, v);
    }
    for m in &tot.dust_mass {
        h.push_real(Kind::Real, "mdust_in", *m);
    }
    for d in &sim.dust {
        h.push_real(Kind::Real, "grainsize", d.grain.size);
    }
    for d in &sim.dust {
        h.push_real(Kind::Real, "graindens", d.grain.density);
    }
    h.push_real(Kind::Real, "cs0", e.cs0);
    h.push_real(Kind::Real, "r0", e.r0);
    let umagfd = (4.0 * std::f64::consts::PI * units.umass / units.udist).sqrt() / units.utime;
    for (tag, v) in [("udist", units.udist), ("umass", units.umass), ("utime", units.utime), ("umagfd", umagfd)] {
        h.push_real(Kind::Real8, tag, v);
    }
    Ok(h)
}

/// Write `sim` as the full dump `path` (atomically).
pub fn write(path: &std::path::Path, sim: &Simulation, index: usize) -> Result<(), String> {
    let dump = dump_of(sim, index)?;
    // an MPI run writes one block per rank, as Phantom's MPI runs do
    let ranks = sim.team.size();
    let per_rank = (ranks > 1).then(|| dump.n_particles.div_ceil(ranks));
    let per_block = Some(sim.cfg.output.phantom_max_block).filter(|&n| n > 0).or(per_rank);
    super::phantom::write(path, &dump, per_block).map_err(|e| format!("{}: {e}", path.display()))
}

/// What a dump gives a run: its initial conditions (ids kept), its time, and the settings it
/// fixes (units, grains, EOS, sinks), already applied to the configuration.
pub struct FromDump {
    /// Particles, sinks and box.
    pub ic: InitialConditions,
    /// The dump's time [code time].
    pub time: f64,
    /// One line per setting taken from the dump, for the log.
    pub taken: Vec<String>,
}

/// Read the Phantom full dump `path` and take its initial conditions (`initial_conditions`),
/// checking the configuration they leave.
pub fn read_initial_conditions(path: &std::path::Path, cfg: &mut Config) -> Result<FromDump, String> {
    let dump = super::phantom::read(path).map_err(|e| e.to_string())?;
    let from = initial_conditions(&dump, cfg, &path.display().to_string())?;
    cfg.validate().map_err(|e| e.to_string())?;
    Ok(from)
}

/// Initial conditions from a Phantom full dump; `cfg` takes the dump's units, grains, EOS and
/// sinks (everything else stays as configured). `name` names the file in errors.
pub fn initial_conditions(dump: &Dump, cfg: &mut Config, name: &str) -> Result<FromDump, String> {
    let err = |m: String| format!("{name}: {m}");
    let hd = &dump.header;
    let mut taken = Vec::new();
    // units: G must be 1 with Phantom's G (units.f90 G_is_unity)
    let udist = hd.real("udist").ok_or_else(|| err("header lacks udist".into()))?;
    let umass = hd.real("umass").ok_or_else(|| err("header lacks umass".into()))?;
    let utime = hd.real("utime").ok_or_else(|| err("header lacks utime".into()))?;
    let g = Constants::PHANTOM.g;
    let g_code = g * umass * utime * utime / udist.powi(3);
    if (g_code - 1.0).abs() > 1e-10 {
        return Err(err(format!(
            "its units give G = {g_code:.12} in code units with Phantom's G = {g:e}; dustysph needs G = 1 \
             (udist = {udist:e} cm, umass = {umass:e} g, utime = {utime:e} s)"
        )));
    }
    cfg.units.length = format!("{udist:e} cm");
    cfg.units.mass = format!("{umass:e} g");
    cfg.units.constants = crate::config::ConstantsKind::Phantom;
    taken.push(format!("units: udist = {udist:e} cm, umass = {umass:e} g"));
    let time = hd.real("time").unwrap_or(0.0);
    eos_from(hd, cfg, &mut taken).map_err(&err)?;
    let n_species = hd.int("ndustlarge").unwrap_or(0).max(0) as usize;
    if hd.int("ndustsmall").unwrap_or(0) > 0 {
        return Err(err("one-fluid dust (ndustsmall > 0) cannot be read: dustysph's dust is two-fluid".into()));
    }
    let sizes = hd.reals_of("grainsize");
    let dens = hd.reals_of("graindens");
    if sizes.len() < n_species || dens.len() < n_species {
        return Err(err(format!(
            "ndustlarge = {n_species} but the header has {} grainsize and {} graindens values",
            sizes.len(),
            dens.len()
        )));
    }
    cfg.dust.species =
        (0..n_species).map(|k| SpeciesConfig { grain_size: sizes[k], grain_density: Some(dens[k]) }).collect();
    if n_species > 0 {
        let udens = umass / udist.powi(3);
        let list: Vec<String> =
            (0..n_species).map(|k| format!("{:e} cm at {:e} g/cm^3", sizes[k] * udist, dens[k] * udens)).collect();
        taken.push(format!("dust species: {}", list.join(", ")));
    }
    let (gas, dust) = particles_from(dump, n_species).map_err(&err)?;
    cfg.sinks = sinks_from(dump).map_err(&err)?;
    if !cfg.sinks.is_empty() {
        taken.push(format!("{} sinks", cfg.sinks.len()));
    }
    let domain = domain_from(hd, &gas, &dust);
    let mut ic = InitialConditions::new(gas, dust, domain);
    ic.keep_ids = true;
    taken.push(format!("time {time:e}"));
    Ok(FromDump { ic, time, taken })
}

fn eos_from(hd: &Header, cfg: &mut Config, taken: &mut Vec<String>) -> Result<(), String> {
    let ieos = hd.int("ieos").unwrap_or(1);
    let polyk = hd.real("RK2").map(|r| r / 1.5).unwrap_or(0.0);
    let e = &mut cfg.eos;
    match ieos {
        1 => {
            e.r#type = EosKind::Isothermal;
            e.cs0 = hd.real("cs0").unwrap_or(polyk.sqrt());
        }
        2 => {
            e.r#type = EosKind::Adiabatic;
            e.gamma = hd.real("gamma").ok_or("ieos = 2 (adiabatic) but the header lacks gamma")?;
        }
        3 => {
            e.r#type = EosKind::LocallyIsothermal;
            e.q = hd.real("qfacdisc").ok_or("ieos = 3 but the header lacks qfacdisc")?;
            match (hd.real("cs0"), hd.real("r0")) {
                (Some(c), Some(r)) => (e.cs0, e.r0) = (c, r),
                _ => (e.cs0, e.r0) = (polyk.sqrt(), 1.0),
            }
            e.radius = if hd.int("iradius") == Some(1) { RadiusKind::Cylindrical } else { RadiusKind::Spherical };
        }
        other => {
            return Err(format!("ieos = {other} is not supported (1 isothermal, 2 adiabatic, 3 locally isothermal)"))
        }
    }
    if e.cs0.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) && e.r#type != EosKind::Adiabatic {
        return Err(format!("ieos = {ieos}: the sound speed from RK2 = {polyk:e} x 1.5 must be > 0"));
    }
    taken.push(format!("eos: {:?} (ieos = {ieos})", e.r#type));
    Ok(())
}

/// Gas and dust particles by `itype`; accreted or dead particles (h < 0) are skipped.
fn particles_from(dump: &Dump, n_species: usize) -> Result<(Particles, Vec<Particles>), String> {
    let n = dump.n_particles;
    let need = |tag: &str| dump.particle_array(tag).map(Values::to_f64).ok_or(format!("the dump has no `{tag}` array"));
    let [x, y, z, vx, vy, vz, h] = ["x", "y", "z", "vx", "vy", "vz", "h"].map(need);
    let (x, y, z, vx, vy, vz, h) = (x?, y?, z?, vx?, vy?, vz?, h?);
    let itype = dump.particle_array("itype").map(Values::to_i64).unwrap_or_else(|| vec![IGAS; n]);
    let ids = dump.particle_array("iorig").map(Values::to_i64);
    let u = dump.particle_array("u").map(Values::to_f64);
    let pmass = dump.particle_array("pmass").map(Values::to_f64);
    let massoftype = dump.header.reals_of("massoftype");
    if massoftype.is_empty() && pmass.is_none() {
        return Err("the header has no massoftype".into());
    }
    let mut gas = Particles::default();
    let mut dust = vec![Particles::default(); n_species];
    for i in 0..n {
        if h[i] < 0.0 {
            continue;
        }
        let t = itype[i];
        let (target, fixed) = match t {
            IGAS => (None, false),
            IBOUNDARY => (None, true),
            t if (IDUST..IDUST + n_species as i64).contains(&t) => (Some((t - IDUST) as usize), false),
            t if (IDUSTBOUND..IDUSTBOUND + n_species as i64).contains(&t) => (Some((t - IDUSTBOUND) as usize), true),
            other => {
                return Err(format!(
                    "particle {} has itype {other}: only gas (1), gas boundary (3), dust (7..{}) and dust \
                     boundary (18..) particles can be read",
                    i + 1,
                    IDUST + n_species as i64 - 1
                ))
            }
        };
        let m = match &pmass {
            Some(pm) => pm[i],
            None => *massoftype.get((t - 1) as usize).ok_or(format!("no massoftype for itype {t}"))?,
        };
        if !(m > 0.0 && m.is_finite()) {
            return Err(format!("particle {} (itype {t}) has mass {m:e}; expected > 0", i + 1));
        }
        let np = NewParticle {
            x: [x[i], y[i], z[i]],
            v: [vx[i], vy[i], vz[i]],
            m,
            h: h[i],
            u: u.as_ref().map_or(0.0, |u| u[i]),
            fixed,
        };
        let phase = match target {
            None => &mut gas,
            Some(s) => &mut dust[s],
        };
        phase.push(np);
        // the dump's id, not the position of insertion that `push` gives
        if let Some(id) = phase.id.last_mut() {
            *id = ids.as_ref().map_or(i as u64 + 1, |v| v[i] as u64);
        }
    }
    let mut seen = std::collections::HashSet::new();
    for id in gas.id.iter().chain(dust.iter().flat_map(|d| d.id.iter())) {
        if !seen.insert(*id) {
            return Err(format!("particle id (iorig) {id} appears twice"));
        }
    }
    Ok((gas, dust))
}

fn sinks_from(dump: &Dump) -> Result<Vec<SinkConfig>, String> {
    let col = |tag: &str| -> Result<Vec<f64>, String> {
        dump.sink_array(tag).map(Values::to_f64).ok_or(format!("the sink block has no `{tag}` column"))
    };
    if dump.n_sinks == 0 {
        return Ok(Vec::new());
    }
    let [x, y, z, m, h] = ["x", "y", "z", "m", "h"].map(col);
    let (x, y, z, m, h) = (x?, y?, z?, m?, h?);
    let opt = |tag: &str| col(tag).unwrap_or_else(|_| vec![0.0; dump.n_sinks]);
    let (vx, vy, vz, hsoft) = (opt("vx"), opt("vy"), opt("vz"), opt("hsoft"));
    let (sx, sy, sz) = (opt("spinx"), opt("spiny"), opt("spinz"));
    Ok((0..dump.n_sinks)
        .map(|k| SinkConfig {
            mass: m[k],
            position: [x[k], y[k], z[k]],
            velocity: [vx[k], vy[k], vz[k]],
            accretion_radius: h[k],
            softening: hsoft[k],
            spin: [sx[k], sy[k], sz[k]],
        })
        .collect())
}

/// The box: the dump's periodic bounds, else an open box around the particles.
fn domain_from(hd: &Header, gas: &Particles, dust: &[Particles]) -> Domain {
    let bounds: Vec<Option<f64>> =
        ["xmin", "xmax", "ymin", "ymax", "zmin", "zmax"].iter().map(|t| hd.real(t)).collect();
    if bounds.iter().all(Option::is_some) {
        let b: Vec<f64> = bounds.into_iter().flatten().collect();
        let periodic = hd.ints_of("iperiodic");
        let mut d = Domain::periodic([b[0], b[2], b[4]], [b[1], b[3], b[5]]);
        if periodic.len() == 3 {
            d.periodic = [periodic[0] == 1, periodic[1] == 1, periodic[2] == 1];
        }
        return d;
    }
    let all: Vec<crate::vec3::Vec3> = gas.x.iter().chain(dust.iter().flat_map(|d| d.x.iter())).copied().collect();
    let (mut lo, mut hi) = crate::tree::bounding_box(&all);
    if !lo[0].is_finite() {
        (lo, hi) = ([-1.0; 3], [1.0; 3]);
    }
    Domain::open(lo, hi)
}
