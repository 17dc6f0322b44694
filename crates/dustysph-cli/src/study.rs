//! `dustysph study grain-sizes`: the science case's study (PHYSICS.md §9). One disc per grain
//! size (`--mode runs`, as the original study ran them) or one disc with every size as a
//! species (`--mode species`), then the figures (`dustysph plot sigma/rz/column`) and a table of
//! what the dust did: half-mass radius, thickness of the dust layer, mass accreted.

use crate::{bad_input, figures, resolve, run_config, Failure};
use dustysph::setups::disc::DiscModel;
use dustysph::{setups, Particles};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The studies.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum StudyKind {
    /// Six grain sizes in the science-case disc.
    GrainSizes,
}

/// One disc per size, or one disc with all sizes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    /// One disc per grain size (the original study).
    Runs,
    /// One disc with every grain size as a dust species.
    Species,
}

/// Options of `dustysph study`.
#[derive(clap::Args, Debug)]
pub struct StudyArgs {
    /// Gas particles of each disc.
    #[arg(long, default_value_t = 12_500)]
    pub n_gas: usize,
    /// Dust particles of each species (default: as many as gas).
    #[arg(long)]
    pub n_dust: Option<usize>,
    /// End time, e.g. "1e4 yr" or "10 orbits @ 100 au" (default: the disc's, 1e4 yr).
    #[arg(long)]
    pub t_end: Option<String>,
    /// Output directory (one subdirectory per run, figures and summary.txt at the top).
    #[arg(long, default_value = "grain-sizes")]
    pub out: PathBuf,
    /// Grain sizes, comma separated, with units.
    #[arg(long, default_value = "1 m, 10 cm, 1 cm, 1 mm, 0.1 mm, 10 um")]
    pub sizes: String,
    /// runs: one disc per size; species: one disc with every size.
    #[arg(long, value_enum, default_value = "runs")]
    pub mode: Mode,
    /// Grain material density.
    #[arg(long, default_value = "2.4 g/cm^3")]
    pub grain_density: String,
    /// Number of threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Override a config key of every disc, as for `run`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Figure format: png or pdf.
    #[arg(long, default_value = "png")]
    pub format: String,
    /// Runs and summary only.
    #[arg(long)]
    pub no_figures: bool,
    /// No progress output from the runs.
    #[arg(long)]
    pub quiet: bool,
}

/// What one species did between the start and the end of a run.
struct DustChange {
    label: String,
    start: DustState,
    end: DustState,
}

/// Half-mass radius (accreted mass counted at R = 0), rms height over the gas scale height of
/// the live dust, and live mass.
#[derive(Clone, Copy)]
struct DustState {
    half_mass_r: f64,
    thickness: f64,
    mass: f64,
}

/// The state of `p`, out of an initial mass `m0` (the rest accreted).
fn dust_state(p: &Particles, model: &DiscModel, m0: f64) -> DustState {
    let (mut m, mut mz) = (0.0, 0.0);
    let mut radii: Vec<(f64, f64)> = Vec::with_capacity(p.len());
    for i in 0..p.len() {
        let r = (p.x[i][0].powi(2) + p.x[i][1].powi(2)).sqrt();
        m += p.m[i];
        mz += p.m[i] * (p.x[i][2] / model.scale_height(r)).powi(2);
        radii.push((r, p.m[i]));
    }
    radii.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut below = (m0 - m).max(0.0);
    let mut half_mass_r = 0.0;
    for (r, mi) in radii {
        if below >= 0.5 * m0 {
            break;
        }
        below += mi;
        half_mass_r = r;
    }
    let m_safe = if m > 0.0 { m } else { 1.0 };
    DustState { half_mass_r, thickness: (mz / m_safe).sqrt(), mass: m }
}

/// A directory name of a grain size: "1 m" -> "1m", "10 µm" -> "10um".
fn dir_label(size: &str) -> String {
    size.replace('µ', "u").chars().filter(|c| c.is_ascii_alphanumeric() || *c == '.').collect()
}

/// Run the study.
pub fn run(which: StudyKind, a: &StudyArgs) -> Result<(), Failure> {
    let StudyKind::GrainSizes = which;
    if !matches!(a.format.as_str(), "png" | "pdf") {
        return Err(bad_input(format!("--format = {}: must be png or pdf", a.format)));
    }
    let sizes: Vec<String> = a.sizes.split(',').map(|s| s.trim().to_string()).filter(|s| !s.is_empty()).collect();
    if sizes.is_empty() {
        return Err(bad_input(format!("--sizes = \"{}\": give at least one grain size, e.g. \"1 cm, 1 mm\"", a.sizes)));
    }
    let species = |list: &[String]| {
        let items: Vec<String> =
            list.iter().map(|s| format!("{{grain_size=\"{s}\", grain_density=\"{}\"}}", a.grain_density)).collect();
        format!("dust.species=[{}]", items.join(", "))
    };
    let mut base = vec![format!("setup.n_gas={}", a.n_gas), format!("setup.n_dust={}", a.n_dust.unwrap_or(a.n_gas))];
    if let Some(t) = &a.t_end {
        base.push(format!("run.t_end=\"{t}\""));
    }
    let runs: Vec<(String, Vec<String>)> = match a.mode {
        Mode::Runs => sizes.iter().map(|s| (format!("s_{}", dir_label(s)), vec![s.clone()])).collect(),
        Mode::Species => vec![("species".to_string(), sizes.clone())],
    };
    // resolve every configuration before running anything: bad input stops here
    let mut configs = Vec::new();
    for (dir, list) in &runs {
        let mut sets = base.clone();
        sets.push(species(list));
        sets.extend(a.set.iter().cloned());
        let cfg = resolve(Some("disc"), &sets)?;
        setups::build(&cfg)?;
        configs.push((dir.clone(), list.clone(), cfg));
    }
    std::fs::create_dir_all(&a.out)
        .map_err(|e| Failure { message: format!("{}: cannot create: {e}", a.out.display()), status: 1 })?;
    let mut changes = Vec::new();
    let mut t_end_years = 0.0;
    for (dir, list, cfg) in configs {
        let out = a.out.join(&dir);
        say!("study grain-sizes: {} into {}", list.join(", "), out.display());
        let model = DiscModel::from_config(&cfg);
        let ic = setups::build(&cfg)?;
        let starts: Vec<DustState> = ic.dust.iter().map(|p| dust_state(p, &model, p.m.iter().sum())).collect();
        let units = cfg.unit_system()?;
        t_end_years = cfg.run.t_end * units.utime / units.constants.year;
        let sim = run_config(cfg, &out, a.quiet)?;
        for (k, d) in sim.dust.iter().enumerate() {
            let end = dust_state(&d.particles, &model, starts[k].mass);
            changes.push(DustChange { label: list[k].clone(), start: starts[k], end });
        }
        if !a.no_figures {
            if let Some(last) = last_snapshot(&out) {
                for kind in ["rz", "column"] {
                    let file = out.join(format!("{kind}.{}", a.format));
                    figure(&[kind, &last.display().to_string(), "--out", &file.display().to_string()])?;
                }
            }
        }
    }
    let summary = summary_table(&changes, t_end_years);
    print!("{summary}");
    write_atomic(&a.out.join("summary.txt"), &summary)?;
    if !a.no_figures {
        let file = a.out.join(format!("sigma.{}", a.format));
        figure(&["sigma", &a.out.display().to_string(), "--out", &file.display().to_string()])?;
    }
    Ok(())
}

fn figure(args: &[&str]) -> Result<(), Failure> {
    let args: Vec<String> = args.iter().map(|s| s.to_string()).collect();
    figures::plot(&args).map_err(|message| Failure { message, status: 1 })
}

/// The snapshot of a run directory with the largest number.
fn last_snapshot(dir: &Path) -> Option<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "h5"))
        .collect();
    files.sort();
    files.pop()
}

fn summary_table(changes: &[DustChange], t_end_years: f64) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# grain-size study: the dust at t = 0 and t = {t_end_years:.0} yr");
    let _ = writeln!(
        s,
        "# R_half: radius holding half the dust mass, accreted mass counted at R = 0 [au]; thickness: rms of z/H(R) of the live dust (1 = the gas's; started overlaid); live: mass not accreted"
    );
    let _ = writeln!(
        s,
        "{:<10} {:>12} {:>12} {:>9} {:>14} {:>14} {:>8}",
        "grain", "R_half 0", "R_half end", "change", "thickness 0", "thickness end", "live"
    );
    for c in changes {
        let live = if c.start.mass > 0.0 { c.end.mass / c.start.mass } else { 0.0 };
        let _ = writeln!(
            s,
            "{:<10} {:>12.3} {:>12.3} {:>+8.1}% {:>14.3} {:>14.3} {:>7.1}%",
            c.label,
            c.start.half_mass_r,
            c.end.half_mass_r,
            100.0 * (c.end.half_mass_r / c.start.half_mass_r - 1.0),
            c.start.thickness,
            c.end.thickness,
            100.0 * live
        );
    }
    s
}

fn write_atomic(path: &Path, text: &str) -> Result<(), Failure> {
    let tmp = path.with_extension("txt.tmp");
    std::fs::write(&tmp, text)
        .and_then(|_| std::fs::rename(&tmp, path))
        .map_err(|e| Failure { message: format!("{}: cannot write: {e}", path.display()), status: 1 })
}
