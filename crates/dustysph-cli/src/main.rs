//! `dustysph`: the command-line program. Thin: it parses arguments, resolves the configuration,
//! and hands over to the library's setups, engine and driver.

use clap::{Parser, Subcommand};
use dustysph::config::{apply_override, closest, Config, ConfigError};
use dustysph::{driver, setups, Simulation};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicUsize};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// `println!` on rank 0 only: in an MPI run every rank runs the same program on the same
/// state, and one copy of each line is enough.
macro_rules! say {
    ($($t:tt)*) => {
        if dustysph::comm::world().is_root() {
            println!($($t)*);
        }
    };
}

mod bench;
mod figures;
mod study;

#[derive(Parser)]
#[command(name = "dustysph", version, about = "Two-fluid (gas + dust) SPH for protoplanetary discs")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a built-in setup or a TOML file (default: the science case, `disc`).
    Run {
        /// A built-in setup name (see `dustysph setups`) or a FILE.toml.
        target: Option<String>,
        /// Output directory.
        #[arg(long, default_value = ".")]
        out: PathBuf,
        /// Override a config key by its dotted path, value in TOML syntax (e.g. run.t_end=0.2).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Number of threads (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// No progress bar; only the start and end lines.
        #[arg(long)]
        quiet: bool,
        /// Continue the run in DIR from its newest checkpoint (bit for bit as if it had never
        /// stopped); `--set` may change run.t_end, run.dt_output, run.max_steps,
        /// run.wallclock_limit, run.mpi_memory, run.mpi_halo_margin and output.* only.
        #[arg(long, value_name = "DIR", conflicts_with_all = ["target", "from"])]
        restart: Option<PathBuf>,
        /// Start from a Phantom full dump (Phantom's own or dustysph's): particles, sinks,
        /// time, units, grains and EOS from the dump; everything else from TARGET and --set.
        #[arg(long, value_name = "DUMP")]
        from: Option<PathBuf>,
    },
    /// List the built-in setups.
    Setups,
    /// Print the fully resolved, annotated configuration of a setup or a TOML file.
    Params {
        /// A built-in setup name or a FILE.toml (default: disc).
        target: Option<String>,
        /// Override a config key, as for `run`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
    },
    /// Draw a figure: `rz SNAPSHOT` (r-z cross section), `sigma DIR` (dust surface density of
    /// every run in DIR, start and end), `column SNAPSHOT` (face-on and edge-on column density).
    Plot {
        /// rz, sigma or column.
        #[arg(value_enum)]
        kind: PlotKind,
        /// A snapshot (rz, column) or a directory of runs (sigma).
        path: PathBuf,
        /// Output file (default: next to the input).
        #[arg(long)]
        out: Option<PathBuf>,
        /// png or pdf.
        #[arg(long, default_value = "png")]
        format: String,
    },
    /// Run a study and draw its figures: `grain-sizes` (the science case: one disc per grain
    /// size, or one disc with every size as a species).
    Study {
        /// The study: grain-sizes.
        #[arg(value_enum)]
        which: study::StudyKind,
        #[command(flatten)]
        args: study::StudyArgs,
    },
    /// Benchmarks: `disc` (the science case's disc against Phantom's figures, run for a fixed
    /// simulated time), `uniform` or any setup (the tree, density and force loops).
    Bench {
        #[command(flatten)]
        args: bench::BenchArgs,
    },
}

/// The figures of `dustysph plot`.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum PlotKind {
    /// r-z cross section of a snapshot, gas dots and dust density contours.
    Rz,
    /// Dust surface density against R of every run in a directory, start and end.
    Sigma,
    /// Face-on and edge-on column-density maps of gas and dust.
    Column,
}

/// A failure and the exit status it maps to (2: bad input, 1: the run failed).
pub(crate) struct Failure {
    message: String,
    status: u8,
}

impl From<ConfigError> for Failure {
    fn from(e: ConfigError) -> Self {
        Failure { message: e.to_string(), status: 2 }
    }
}

/// Engine errors at start-up that come from the configuration are bad input (exit 2).
pub(crate) fn engine_failure(e: dustysph::engine::EngineError) -> Failure {
    let status = if matches!(e, dustysph::engine::EngineError::Setup(_)) { 2 } else { 1 };
    Failure { message: e.to_string(), status }
}

pub(crate) fn bad_input(message: String) -> Failure {
    Failure { message, status: 2 }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // MPI, when built in, for the whole program (finalised when this guard drops)
    #[cfg(feature = "mpi")]
    let _mpi = dustysph::comm::mpi_world::start();
    let result = match cli.command {
        Command::Run { target, out, set, threads, quiet, restart, from } => {
            let quiet = quiet || !dustysph::comm::world().is_root();
            set_threads(threads).and_then(|_| match (restart, from) {
                (Some(dir), _) => restart_run(&dir, &set, quiet),
                (None, Some(dump)) => run_from_dump(target.as_deref(), &dump, &out, &set, quiet),
                (None, None) => run(target.as_deref(), &out, &set, quiet),
            })
        }
        Command::Setups => {
            for e in &setups::REGISTRY {
                say!("{:<10} {}", e.key, e.summary);
            }
            Ok(())
        }
        Command::Params { target, set } => resolve(target.as_deref(), &set).map(|cfg| {
            print!("{}", cfg.annotated_toml_with_defaults(&setups::default_config(cfg.setup.name)));
        }),
        Command::Plot { kind, path, out, format } => plot(kind, &path, out.as_deref(), &format),
        Command::Study { which, args } => set_threads(args.threads).and_then(|_| study::run(which, &args)),
        Command::Bench { args } => set_threads(args.threads).and_then(|_| bench::run(&args)),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            report_failure(&f);
            ExitCode::from(f.status)
        }
    }
}

/// Print a failure once per run: bad input (exit 2) fails alike on every rank of an MPI run,
/// so rank 0 alone says it; a failed run is said by every rank, with its rank where there are
/// several (it may have failed on one rank only).
fn report_failure(f: &Failure) {
    if f.message.is_empty() {
        return;
    }
    let world = dustysph::comm::world();
    match (world.size(), world.rank()) {
        (1, _) | (_, 0) => eprintln!("error: {}", f.message),
        (size, rank) if f.status != 2 => eprintln!("error (rank {rank} of {size}): {}", f.message),
        _ => {}
    }
}

/// The default threads per process: all cores, shared among the ranks of an MPI run that
/// share this node.
fn default_threads() -> Option<usize> {
    #[cfg(feature = "mpi")]
    {
        let ranks = dustysph::comm::mpi_world::ranks_on_this_node().unwrap_or(dustysph::comm::world().size());
        if ranks > 1 {
            let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
            return Some((cores / ranks).max(1));
        }
    }
    None
}

/// The global thread pool: `threads` (default: all cores, or their share under MPI), the main
/// thread being one of them. The main thread then runs its share of every parallel loop
/// instead of handing the loop to a sleeping worker and waiting, which with one thread costs
/// a cross-core hand-off per loop: 22% of the disc benchmark's time on 1 thread (8.5 s
/// against 6.65 s for its first 60 yr); the same on 2 threads.
fn set_threads(threads: Option<usize>) -> Result<(), Failure> {
    if threads == Some(0) {
        return Err(bad_input("--threads = 0: must be at least 1".into()));
    }
    let n =
        threads.or_else(default_threads).unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .use_current_thread()
        .build_global()
        .map_err(|e| Failure { message: format!("--threads: {e}"), status: 1 })?;
    Ok(())
}

/// The TOML table that a target (setup name or file) and `--set` overrides describe.
fn input_table(target: Option<&str>, sets: &[String]) -> Result<toml::Table, Failure> {
    let mut table = toml::Table::new();
    match target {
        None => {}
        Some(t) if t.ends_with(".toml") || Path::new(t).is_file() => {
            let text =
                std::fs::read_to_string(t).map_err(|e| bad_input(format!("{t}: cannot read config file: {e}")))?;
            table = toml::from_str(&text).map_err(|e| {
                bad_input(format!("{t}: not valid TOML: {}", e.to_string().lines().collect::<Vec<_>>().join(" ")))
            })?;
        }
        Some(t) => {
            if setups::find(t).is_none() {
                let keys = setups::REGISTRY.iter().map(|e| e.key);
                let hint = closest(t, keys).map(|k| format!(" (did you mean `{k}`?)")).unwrap_or_default();
                let all: Vec<&str> = setups::REGISTRY.iter().map(|e| e.key).collect();
                return Err(bad_input(format!(
                    "unknown setup `{t}`{hint}; built-in setups are {} (or give a FILE.toml)",
                    all.join(", ")
                )));
            }
            apply_override(&mut table, &format!("setup.name=\"{t}\""))?;
        }
    }
    for s in sets {
        apply_override(&mut table, s)?;
    }
    Ok(table)
}

/// The fully resolved configuration: setup defaults, then the file, then `--set`.
pub(crate) fn resolve(target: Option<&str>, sets: &[String]) -> Result<Config, Failure> {
    Ok(setups::resolve(&input_table(target, sets)?)?)
}

fn run(target: Option<&str>, out: &Path, sets: &[String], quiet: bool) -> Result<(), Failure> {
    run_config(resolve(target, sets)?, out, quiet).map(|_| ())
}

fn plot(kind: PlotKind, path: &Path, out: Option<&Path>, format: &str) -> Result<(), Failure> {
    if !matches!(format, "png" | "pdf") {
        return Err(bad_input(format!("--format = {format}: must be png or pdf")));
    }
    if !path.exists() {
        return Err(bad_input(format!("{}: no such file or directory", path.display())));
    }
    let kind = match kind {
        PlotKind::Rz => "rz",
        PlotKind::Sigma => "sigma",
        PlotKind::Column => "column",
    };
    let mut args = vec![kind.to_string(), path.display().to_string(), "--format".into(), format.into()];
    if let Some(o) = out {
        args.extend(["--out".into(), o.display().to_string()]);
    }
    figures::plot(&args).map_err(|message| Failure { message, status: 1 })
}

/// `dustysph run --from DUMP`: initial conditions from a Phantom full dump.
fn run_from_dump(target: Option<&str>, dump: &Path, out: &Path, sets: &[String], quiet: bool) -> Result<(), Failure> {
    let mut cfg = resolve(target, sets)?;
    let from = dustysph::io::phantom_sim::read_initial_conditions(dump, &mut cfg).map_err(bad_input)?;
    say!("from {}: {}", dump.display(), from.taken.join("; "));
    if from.time >= cfg.run.t_end {
        return Err(bad_input(format!(
            "run.t_end = {} is not after the dump's time {}: set a later run.t_end",
            cfg.run.t_end, from.time
        )));
    }
    announce(&cfg, from.ic.particles.len(), from.ic.dust.iter().map(|d| d.len()).sum(), out);
    let mut sim = Simulation::new(cfg, from.ic).map_err(engine_failure)?;
    sim.t = from.time;
    run_simulation(&mut sim, out, quiet, None)
}

/// The keys `--set` may change on a restart (they steer the loop, not the physics).
const RESTART_KEYS: [&str; 7] = [
    "run.t_end",
    "run.dt_output",
    "run.max_steps",
    "run.wallclock_limit",
    "run.mpi_memory",
    "run.mpi_halo_margin",
    "output.",
];

/// `dustysph run --restart DIR`: continue from the newest checkpoint in DIR.
fn restart_run(dir: &Path, sets: &[String], quiet: bool) -> Result<(), Failure> {
    let (mut sim, resume) = driver::resume(dir).map_err(bad_input)?;
    // every rank reads the checkpoints; one reports what it skipped
    if dustysph::comm::world().is_root() {
        for skipped in &resume.skipped {
            eprintln!("warning: skipped a damaged checkpoint: {skipped}");
        }
    }
    if !sets.is_empty() {
        let mut table = toml::Table::new();
        for s in sets {
            let key = s.split_once('=').map_or(s.as_str(), |(k, _)| k.trim());
            if !RESTART_KEYS.iter().any(|k| key == *k || (k.ends_with('.') && key.starts_with(k))) {
                return Err(bad_input(format!(
                    "--set {key}: a restart continues the stored physics; only {} may change",
                    RESTART_KEYS.map(|k| if k.ends_with('.') { format!("{k}*") } else { k.to_string() }).join(", ")
                )));
            }
            apply_override(&mut table, s)?;
        }
        sim.cfg.apply_table(&table)?;
        // the ranks may hold the particles otherwise from here on (the same bits)
        sim.follow_mpi_memory();
    }
    let ranks = match sim.team.size() {
        1 => String::new(),
        n => format!(", {n} ranks ({} memory)", if sim.divided() { "divided" } else { "replicated" }),
    };
    say!(
        "dustysph {}: restart of `{}` from {} at t = {}, step {}, t_end = {}, {} threads{ranks}",
        env!("CARGO_PKG_VERSION"),
        sim.cfg.run.name,
        resume.path.display(),
        sim.t,
        sim.step,
        sim.cfg.run.t_end,
        rayon::current_num_threads()
    );
    run_simulation(&mut sim, dir, quiet, Some(&resume))
}

fn announce(cfg: &Config, n: usize, n_dust: usize, out: &Path) {
    say!(
        "dustysph {}: run `{}` ({:?}), {n} gas + {n_dust} dust particles, t_end = {}, output in {}, {} threads",
        env!("CARGO_PKG_VERSION"),
        cfg.run.name,
        cfg.setup.name,
        cfg.run.t_end,
        out.display(),
        rayon::current_num_threads()
    );
}

/// A stop flag raised by SIGINT and SIGTERM (to the signal's number); a second signal ends the
/// process at once.
fn stop_flag() -> Option<Arc<AtomicUsize>> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let which = Arc::new(AtomicUsize::new(0));
    let again = Arc::new(AtomicBool::new(false));
    for sig in [SIGINT, SIGTERM] {
        signal_hook::flag::register_conditional_shutdown(sig, 128 + sig, Arc::clone(&again)).ok()?;
        signal_hook::flag::register(sig, Arc::clone(&again)).ok()?;
        signal_hook::flag::register_usize(sig, Arc::clone(&which), sig as usize).ok()?;
    }
    Some(which)
}

/// A flag raised by SIGCONT: the process was stopped and has been continued (a batch system's
/// suspension, or Ctrl-Z and `fg`), so the present step's wall time holds a pause.
fn resumed_flag() -> Option<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGCONT, Arc::clone(&flag)).ok()?;
    Some(flag)
}

/// Run a resolved configuration into `out`; the simulation at its end.
pub(crate) fn run_config(cfg: Config, out: &Path, quiet: bool) -> Result<Simulation, Failure> {
    let ic = setups::build(&cfg)?;
    let n = ic.particles.len();
    let n_dust: usize = ic.dust.iter().map(|d| d.len()).sum();
    announce(&cfg, n, n_dust, out);
    let mut sim = Simulation::new(cfg, ic).map_err(engine_failure)?;
    if let Some((t, updates)) = sim.spun_down {
        say!(
            "spun the gas spheroid down for t = {t} ({updates} particle updates), then added the dust; t = 0 from here"
        );
    }
    if let Some((before, after)) = sim.relaxation {
        say!("relaxed the initial gas: median residual force {before:.3} -> {after:.3} (units of c_s^2/h)");
    }
    run_simulation(&mut sim, out, quiet, None)?;
    Ok(sim)
}

/// The run loop with progress, checkpoints on signals, and the closing report.
fn run_simulation(
    sim: &mut Simulation,
    out: &Path,
    quiet: bool,
    resume: Option<&driver::Resume>,
) -> Result<(), Failure> {
    let bar = (!quiet && std::io::stderr().is_terminal()).then(|| {
        let b = indicatif::ProgressBar::new(1000);
        b.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} t = {msg} [{elapsed_precise}]").expect("valid template"),
        );
        b
    });
    let mut last_log = Instant::now();
    let report = |p: &driver::Progress| {
        let line = format!(
            "{:.6} / {:.6}, step {}, dt = {:.3e}, {:.3e} particle updates/s, ETA {:.0} s",
            p.t, p.t_end, p.step, p.dt, p.updates_per_second, p.eta_seconds
        );
        match &bar {
            Some(b) => {
                b.set_position((1000.0 * p.t / p.t_end) as u64);
                b.set_message(line);
            }
            None if !quiet && last_log.elapsed() > Duration::from_secs(2) => {
                say!("t = {line}");
                last_log = Instant::now();
            }
            None => {}
        }
    };
    let control = driver::RunControl { stop: stop_flag(), resumed: resumed_flag(), quiet };
    let result = driver::run_with(sim, out, &control, resume, report);
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let summary = result.map_err(|e| Failure { message: e.to_string(), status: 1 })?;
    say!(
        "done: {} steps ({} particle updates) in {:.2} s, {} snapshots, last {}",
        summary.steps,
        summary.updates,
        summary.wall_seconds,
        summary.snapshots.len(),
        summary.snapshots.last().map(|p| p.display().to_string()).unwrap_or_default()
    );
    let t = sim.timings;
    let status = print_timings(sim, &t);
    if let Some(why) = summary.stopped {
        let cp = summary.checkpoint.as_ref().map(|p| p.display().to_string()).unwrap_or_default();
        if sim.team.is_root() {
            eprintln!(
                "stopped at t = {}: {why}; checkpoint {cp}; continue with `dustysph run --restart {}`",
                sim.t,
                out.display()
            );
        }
        if let driver::Stop::Signal(n) = why {
            return Err(Failure { message: String::new(), status: 128 + n as u8 });
        }
    }
    status
}

fn print_timings(sim: &Simulation, t: &dustysph::engine::LoopTimings) -> Result<(), Failure> {
    say!(
        "time in: tree builds {:.2} s, density {:.2} s, self-gravity {:.2} s, hydro forces {:.2} s, drag {:.2} s, drifts and point-mass substeps {:.2} s, block-step bins {:.2} s; {} point-mass substeps, {} step ends",
        t.tree.as_secs_f64(),
        t.density.as_secs_f64(),
        t.gravity.as_secs_f64(),
        t.force.as_secs_f64(),
        t.drag.as_secs_f64(),
        t.substeps.as_secs_f64(),
        t.bins.as_secs_f64(),
        sim.substeps,
        sim.block_substeps
    );
    Ok(())
}
