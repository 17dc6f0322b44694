//! The run loop: time steps that land exactly on output times, snapshots, the `.ev` file,
//! progress reports, and the final snapshot when a run fails.

use crate::engine::{EngineError, Simulation};
use crate::io;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What a progress report says.
#[derive(Clone, Copy, Debug)]
pub struct Progress {
    /// Simulated time.
    pub t: f64,
    /// End time.
    pub t_end: f64,
    /// Steps so far.
    pub step: u64,
    /// Last step's length.
    pub dt: f64,
    /// Particle updates per wall-clock second so far.
    pub updates_per_second: f64,
    /// Estimated wall-clock seconds left.
    pub eta_seconds: f64,
}

/// Why a run stopped early.
#[derive(Debug)]
pub enum RunError {
    /// The physics failed (a final snapshot was written to `snapshot`).
    Engine {
        /// What went wrong.
        error: EngineError,
        /// The snapshot written for inspection.
        snapshot: Option<PathBuf>,
    },
    /// Writing output failed.
    Output(String),
}

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunError::Engine { error, snapshot: Some(s) } => {
                write!(f, "{error}; final snapshot written to {}", s.display())
            }
            RunError::Engine { error, snapshot: None } => write!(f, "{error}"),
            RunError::Output(e) => write!(f, "output failed: {e}"),
        }
    }
}

impl std::error::Error for RunError {}

/// Summary of a finished run.
#[derive(Clone, Debug, Default)]
pub struct RunSummary {
    /// Snapshots written, in order.
    pub snapshots: Vec<PathBuf>,
    /// Steps taken.
    pub steps: u64,
    /// Wall-clock seconds.
    pub wall_seconds: f64,
    /// Particle updates (force evaluations of live particles).
    pub updates: u64,
}

fn output_err(e: impl std::fmt::Display) -> RunError {
    RunError::Output(e.to_string())
}

/// Fraction of gas particles above which the over-damping warning is printed.
pub const OVERDAMPED_WARNING: f64 = 0.1;

/// Warn (on standard error, also with --quiet) about dust species whose drag is over-damped at
/// this resolution (h > c_s t_s for many gas particles; Laibe & Price 2012a).
pub fn report_resolution(sim: &Simulation) {
    if sim.h_capped > 0 {
        eprintln!(
            "warning: t = {}: {} particles have fewer neighbours than the h-rho relation asks for within one periodic box \
             length; their h is capped at that limit (tenuous gas; enlarge the periodic box to resolve it)",
            sim.t, sim.h_capped
        );
    }
    let fractions = sim.overdamped_fraction();
    if !fractions.is_empty() {
        let list: Vec<String> =
            fractions.iter().enumerate().map(|(k, f)| format!("species {k}: {:.1}%", 100.0 * f)).collect();
        println!("t = {}: gas particles with h > c_s t_s (Laibe & Price 2012a criterion): {}", sim.t, list.join(", "));
    }
    for (k, f) in fractions.iter().enumerate() {
        if *f > OVERDAMPED_WARNING {
            let udist = sim.cfg.unit_system().map(|u| u.udist).unwrap_or(f64::NAN);
            eprintln!(
                "warning: t = {}: dust species {k} (grain size {:.3e} cm): {:.0}% of gas particles have h > c_s t_s, \
                 so the gas-dust relative motion is over-damped at this resolution (Laibe & Price 2012a); \
                 set dust.reconstruct = true (Price & Laibe 2020), raise the resolution until h < c_s t_s, \
                 or treat these tightly coupled grains with a one-fluid method",
                sim.t,
                sim.dust[k].grain.size * udist,
                100.0 * f
            );
        }
    }
}

/// Write snapshot number `index` of `sim` into `dir`.
pub fn write_snapshot(sim: &Simulation, dir: &Path, index: usize) -> Result<PathBuf, RunError> {
    let path = io::snapshot_path(dir, &sim.cfg.run.name, index);
    #[cfg(feature = "hdf5")]
    io::snapshot::write(&path, sim).map_err(|e| output_err(format!("{}: {e}", path.display())))?;
    Ok(path)
}

/// The output times: multiples of `dt_output` below `t_end`, then `t_end`.
pub fn output_times(dt_output: f64, t_end: f64) -> Vec<f64> {
    let mut times = Vec::new();
    let mut k = 1u64;
    loop {
        let t = k as f64 * dt_output;
        if t >= t_end * (1.0 - 1e-12) {
            break;
        }
        times.push(t);
        k += 1;
    }
    times.push(t_end);
    times
}

/// Run `sim` to `run.t_end`, writing into `dir` and reporting progress to `report`.
pub fn run(sim: &mut Simulation, dir: &Path, mut report: impl FnMut(&Progress)) -> Result<RunSummary, RunError> {
    std::fs::create_dir_all(dir).map_err(|e| output_err(format!("{}: {e}", dir.display())))?;
    let start = Instant::now();
    let mut summary = RunSummary::default();
    let mut ev = io::ev::EvFile::create(&io::ev_path(dir, &sim.cfg.run.name, 1), sim.dust.len()).map_err(output_err)?;
    let mut sink_ev = (0..sim.sinks.len())
        .map(|k| io::ev::SinkEvFile::create(&io::sink_ev_path(dir, &sim.cfg.run.name, k + 1)))
        .collect::<Result<Vec<_>, _>>()
        .map_err(output_err)?;
    let mut write_ev = |ev: &mut io::ev::EvFile, sim: &Simulation, dt: f64| {
        let mean_c = sim.sound_speed.iter().sum::<f64>() / sim.sound_speed.len().max(1) as f64;
        ev.write_row(sim.t, dt, &sim.totals(), sim.active(), mean_c).map_err(output_err)?;
        for (k, f) in sink_ev.iter_mut().enumerate() {
            f.write_row(sim.t, &sim.sinks, k).map_err(output_err)?;
        }
        Ok::<(), RunError>(())
    };
    summary.snapshots.push(write_snapshot(sim, dir, 0)?);
    report_resolution(sim);
    write_ev(&mut ev, sim, 0.0)?;
    let (t_end, max_steps) = (sim.cfg.run.t_end, sim.cfg.run.max_steps);
    let updates_start = sim.updates;
    for t_out in output_times(sim.cfg.run.dt_output, t_end) {
        while sim.t < t_out {
            if max_steps > 0 && summary.steps >= max_steps as u64 {
                summary.wall_seconds = start.elapsed().as_secs_f64();
                summary.updates = sim.updates - updates_start;
                return Ok(summary);
            }
            let mut dt = sim.dt_next.min(t_out - sim.t);
            // land on t_out rather than leave a sliver of a step before it
            let landing = sim.t + dt >= t_out * (1.0 - 1e-14) || t_out - (sim.t + dt) < 1e-3 * dt;
            if landing {
                dt = t_out - sim.t;
            }
            if let Err(error) = sim.step(dt) {
                let index = summary.snapshots.len();
                let snapshot = write_snapshot(sim, dir, index).ok();
                return Err(RunError::Engine { error, snapshot });
            }
            if landing {
                sim.t = t_out;
            }
            summary.steps += 1;
            let updates = (sim.updates - updates_start) as f64;
            write_ev(&mut ev, sim, dt)?;
            let wall = start.elapsed().as_secs_f64().max(1e-9);
            report(&Progress {
                t: sim.t,
                t_end,
                step: sim.step,
                dt,
                updates_per_second: updates / wall,
                eta_seconds: wall * (t_end - sim.t) / sim.t.max(1e-300),
            });
        }
        summary.snapshots.push(write_snapshot(sim, dir, summary.snapshots.len())?);
        report_resolution(sim);
    }
    summary.wall_seconds = start.elapsed().as_secs_f64();
    summary.updates = sim.updates - updates_start;
    Ok(summary)
}
