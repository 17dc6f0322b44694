//! The run loop: time steps that land exactly on output times, snapshots (HDF5 and Phantom
//! dumps), the `.ev` files, progress reports, checkpoints and restarts, and the final snapshot
//! when a run fails.
//!
//! A checkpoint (`io::checkpoint`, `engine/state.rs`) is written every
//! `output.checkpoint_every`, when `run.max_steps` or `run.wallclock_limit` stops the run, when
//! the stop flag of [`RunControl`] is raised (the CLI raises it on SIGINT and SIGTERM), and at
//! the end. [`resume`] continues from the newest one that reads back whole; the continued run is
//! bit for bit the uninterrupted one, because the checkpoint holds the whole state and the
//! loop's choice of step depends only on that state.
//!
//! With several ranks (`crate::comm`) every rank runs this loop on the same replicated state;
//! rank 0 alone writes files and prints, and the decisions that depend on a clock or a signal
//! (stop, checkpoint due) are taken together: a signal on any rank stops all, rank 0's clock
//! decides the rest. At every snapshot the ranks compare digests of their state, so that a
//! divergence (which the design excludes) would stop the run rather than pass unnoticed.

use crate::config::{Interval, OutputFormat};
use crate::engine::{EngineError, Simulation};
use crate::io;
use crate::io::checkpoint::{self, Checkpoint};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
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
    /// The ranks of an MPI run no longer hold the same state.
    Diverged(String),
}

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunError::Engine { error, snapshot: Some(s) } => {
                write!(f, "{error}; final snapshot written to {}", s.display())
            }
            RunError::Engine { error, snapshot: None } => write!(f, "{error}"),
            RunError::Output(e) => write!(f, "output failed: {e}"),
            RunError::Diverged(e) => write!(f, "the MPI ranks diverged: {e}"),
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
    /// Why the run stopped before `run.t_end` (None: it reached it).
    pub stopped: Option<Stop>,
    /// The last checkpoint written.
    pub checkpoint: Option<PathBuf>,
}

/// Why a run stopped before its end time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stop {
    /// `run.max_steps` steps were taken.
    MaxSteps,
    /// The next step would have overrun `run.wallclock_limit`.
    WallClock,
    /// The stop flag was raised with this value (the CLI: the signal number).
    Signal(usize),
}

impl std::fmt::Display for Stop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Stop::MaxSteps => write!(f, "run.max_steps reached"),
            Stop::WallClock => write!(f, "run.wallclock_limit reached"),
            Stop::Signal(2) => write!(f, "interrupted (SIGINT)"),
            Stop::Signal(15) => write!(f, "terminated (SIGTERM)"),
            Stop::Signal(n) => write!(f, "stopped by signal {n}"),
        }
    }
}

/// How the loop checkpoints and stops, besides the configuration.
#[derive(Clone, Debug, Default)]
pub struct RunControl {
    /// Raised (non-zero) from outside, e.g. by a signal handler: checkpoint and stop after the
    /// present step.
    pub stop: Option<Arc<AtomicUsize>>,
    /// Raised from outside when the process is continued after being stopped (the CLI raises
    /// it on SIGCONT: a batch system's suspension, a Ctrl-Z and `fg`). A step that held such a
    /// pause (or a checkpoint write that did) does not count towards `run.wallclock_limit`'s
    /// estimate of the next one's length.
    pub resumed: Option<Arc<AtomicBool>>,
    /// Print only warnings (no per-output information lines).
    pub quiet: bool,
}

/// The longest wall time \[s\] of a repeated task (a step, a checkpoint write), by which
/// `run.wallclock_limit` judges whether the next one fits. A time during which the process was
/// stopped and continued is left out: it holds the pause, which says nothing about the next
/// one (a 30-minute suspension would otherwise stop the run half an hour early). Should no
/// other time be known yet, it counts, so that the estimate errs long.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Longest {
    seconds: f64,
}

impl Longest {
    /// Take one time of `seconds`, `paused` when the process was stopped and continued during it.
    fn record(&mut self, seconds: f64, paused: bool) {
        if !paused || self.seconds == 0.0 {
            self.seconds = self.seconds.max(seconds);
        }
    }

    /// The longest time taken \[s\] (0 before the first).
    fn get(&self) -> f64 {
        self.seconds
    }
}

/// Whether `resumed` ([`RunControl::resumed`]) was raised since the last call, clearing it.
/// Steps and checkpoint writes never overlap, so each clears it when it starts and reads it
/// when it ends.
fn take_resumed(resumed: &Option<Arc<AtomicBool>>) -> bool {
    resumed.as_ref().is_some_and(|r| r.swap(false, Ordering::SeqCst))
}

/// Where a run left off: read from its checkpoint by [`resume`].
#[derive(Clone, Debug)]
pub struct Resume {
    /// Snapshots written before the checkpoint (the next one's index).
    pub snapshots: usize,
    /// The checkpoint's index (the next one gets index + 1).
    pub checkpoint: u64,
    /// The checkpoint resumed from.
    pub path: PathBuf,
    /// Newer checkpoints that were damaged and skipped, with the reason.
    pub skipped: Vec<String>,
}

fn output_err(e: impl std::fmt::Display) -> RunError {
    RunError::Output(e.to_string())
}

/// Fraction of gas particles above which the over-damping warning is printed.
pub const OVERDAMPED_WARNING: f64 = 0.1;

/// Warn (on standard error, also with --quiet) about dust species whose drag is over-damped at
/// this resolution (h > c_s t_s for many gas particles; Laibe & Price 2012a); unless `quiet`,
/// also print every species' fraction on standard output.
pub fn report_resolution(sim: &Simulation, quiet: bool) {
    if !sim.team.is_root() {
        return;
    }
    if sim.h_capped > 0 {
        eprintln!(
            "warning: t = {}: {} particles have fewer neighbours than the h-rho relation asks for within one periodic box \
             length; their h is capped at that limit (tenuous gas; enlarge the periodic box to resolve it)",
            sim.t, sim.h_capped
        );
    }
    let fractions = sim.overdamped_fraction();
    if !fractions.is_empty() && !quiet {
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

/// Share of an output interval's particle updates above which [`report_drag_limit`] warns.
pub const DRAG_LIMITED_WARNING: f64 = 0.5;

/// Warn (on standard error, rank 0, also with --quiet) when the explicit drag limit `0.9 t_s`
/// (PHYSICS.md §2.6) set the steps of more than [`DRAG_LIMITED_WARNING`] of the particle
/// updates since `since` (the counters [`Simulation::updates`] and
/// [`Simulation::drag_limited_updates`] then): the drag is stiff there, and the implicit drag
/// integrates it without that limit. Returns the share (0 when nothing was updated).
pub fn report_drag_limit(sim: &Simulation, since: (u64, u64)) -> f64 {
    let updates = sim.updates.saturating_sub(since.0);
    let limited = sim.drag_limited_updates.saturating_sub(since.1);
    let share = if updates > 0 { limited as f64 / updates as f64 } else { 0.0 };
    if share > DRAG_LIMITED_WARNING && sim.team.is_root() {
        eprintln!(
            "warning: t = {}: the explicit drag limit 0.9 t_s set the steps of {:.0}% of the {updates} particle updates \
             since the last output (0.9 t_s at the last evaluation: {:.3e} in code units); set dust.integration = \"implicit\" \
             to integrate the drag without it",
            sim.t,
            100.0 * share,
            sim.dt_drag
        );
    }
    share
}

/// Write snapshot number `index` of `sim` into `dir` in every format of `output.formats`; the
/// HDF5 path if it is one of them, else the Phantom dump's. Only rank 0 writes (the state is
/// replicated); every rank gets the path.
pub fn write_snapshot(sim: &Simulation, dir: &Path, index: usize) -> Result<PathBuf, RunError> {
    let name = &sim.cfg.run.name;
    let formats = &sim.cfg.output.formats;
    let root = sim.team.is_root();
    let mut first = None;
    if formats.contains(&OutputFormat::Phantom) {
        let path = io::dump_path(dir, name, index);
        if root {
            io::phantom_sim::write(&path, sim, index).map_err(output_err)?;
        }
        first = Some(path);
    }
    if formats.contains(&OutputFormat::Hdf5) {
        let path = io::snapshot_path(dir, name, index);
        if root {
            write_hdf5(&path, sim)?;
        }
        first = Some(path);
    }
    first.ok_or_else(|| output_err("output.formats is empty: nothing to write"))
}

#[cfg(feature = "hdf5")]
fn write_hdf5(path: &Path, sim: &Simulation) -> Result<(), RunError> {
    io::snapshot::write(path, sim).map_err(|e| output_err(format!("{}: {e}", path.display())))
}

#[cfg(not(feature = "hdf5"))]
fn write_hdf5(path: &Path, _: &Simulation) -> Result<(), RunError> {
    Err(output_err(format!("{}: this build has no HDF5 (feature `hdf5`)", path.display())))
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

/// One step toward `t_out`: the step the criteria allow, stretched or cut to land on `t_out`
/// exactly rather than leave a sliver of a step before it. Returns the step and whether it
/// landed.
pub fn step_toward(sim: &mut Simulation, t_out: f64) -> Result<(f64, bool), EngineError> {
    let mut dt = sim.dt_next.min(t_out - sim.t);
    let landing = sim.t + dt >= t_out * (1.0 - 1e-14) || t_out - (sim.t + dt) < 1e-3 * dt;
    if landing {
        dt = t_out - sim.t;
    }
    sim.step(dt)?;
    if landing {
        sim.t = t_out;
    }
    Ok((dt, landing))
}

/// Step to `t` exactly. Returns the steps.
pub fn advance_to(sim: &mut Simulation, t: f64) -> Result<u64, EngineError> {
    let mut steps = 0;
    while sim.t < t {
        step_toward(sim, t)?;
        steps += 1;
    }
    Ok(steps)
}

/// The simulation and loop state of the newest checkpoint in `dir` that reads back whole.
pub fn resume(dir: &Path) -> Result<(Simulation, Resume), String> {
    io::remove_stale_temporaries(dir);
    let (index, path, cp, skipped) = checkpoint::newest(dir)?;
    let (sim, snapshots) = simulation_of(&cp).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok((sim, Resume { snapshots, checkpoint: index, path, skipped }))
}

/// A checkpoint of `sim` with the run loop's position: `snapshots` written so far.
pub fn checkpoint_of(sim: &Simulation, snapshots: usize) -> Checkpoint {
    let mut cp = sim.to_checkpoint();
    cp.put_u64("driver.snapshots", vec![snapshots as u64]);
    cp
}

/// The simulation in a checkpoint and the snapshots written before it (`checkpoint_of`).
pub fn simulation_of(cp: &Checkpoint) -> Result<(Simulation, usize), String> {
    let sim = Simulation::from_checkpoint(cp)?;
    Ok((sim, cp.u64("driver.snapshots")? as usize))
}

/// Writes checkpoints and keeps the newest `output.checkpoints_kept`.
struct Checkpointer {
    next_index: u64,
    last: Instant,
    /// Longest wall time one checkpoint took.
    cost: Longest,
    /// [`RunControl::resumed`].
    resumed: Option<Arc<AtomicBool>>,
}

impl Checkpointer {
    fn write(&mut self, sim: &Simulation, dir: &Path, snapshots: usize) -> Result<PathBuf, RunError> {
        let t0 = Instant::now();
        take_resumed(&self.resumed);
        let cp = checkpoint_of(sim, snapshots);
        let path = checkpoint::checkpoint_path(dir, &sim.cfg.run.name, self.next_index);
        self.next_index += 1;
        if sim.team.is_root() {
            cp.write(&path).map_err(|e| output_err(format!("{}: {e}", path.display())))?;
            let all = checkpoint::list_of(dir, &sim.cfg.run.name);
            let keep = sim.cfg.output.checkpoints_kept.max(1);
            for (_, old) in all.iter().take(all.len().saturating_sub(keep)) {
                let _ = std::fs::remove_file(old);
            }
        }
        self.last = Instant::now();
        self.cost.record(t0.elapsed().as_secs_f64(), take_resumed(&self.resumed));
        Ok(path)
    }

    fn due(&self, sim: &Simulation) -> bool {
        match sim.cfg.output.checkpoint_every {
            Interval::Never => false,
            // rank 0's clock decides for all
            Interval::Wall(s) => {
                sim.team.from_root(&[f64::from(u8::from(self.last.elapsed().as_secs_f64() >= s))])[0] > 0.0
            }
            Interval::Steps(k) => sim.step.is_multiple_of(k),
        }
    }
}

/// The stop the ranks agree on: a signal raised on any rank (the largest number), else rank
/// 0's wall-clock verdict (collective; the local values with one rank). The same exchange
/// checks that the ranks are at the same step, time and next step length, so that a
/// divergence stops the run at the step it appears.
fn agreed_stop(sim: &Simulation, signal: usize, wall: bool) -> Result<(usize, bool), RunError> {
    if sim.team.size() == 1 {
        return Ok((signal, wall));
    }
    let clock = [f64::from_bits(sim.step), sim.t, sim.dt_next];
    let all = sim.team.all_gather(&[signal as f64, f64::from(u8::from(wall)), clock[0], clock[1], clock[2]]);
    if let Some(r) = all.iter().position(|w| w[2..].iter().zip(&clock).any(|(a, b)| a.to_bits() != b.to_bits())) {
        return Err(RunError::Diverged(format!(
            "rank {r} is at step {} (t = {}, next dt {}), rank {} at step {} (t = {}, next dt {})",
            all[r][2].to_bits(),
            all[r][3],
            all[r][4],
            sim.team.rank(),
            sim.step,
            sim.t,
            sim.dt_next
        )));
    }
    let signal = all.iter().map(|w| w[0] as usize).max().unwrap_or(0);
    Ok((signal, all[0][1] > 0.0))
}

/// Stop with an error unless every rank holds the same state (collective; nothing to check
/// with one rank).
fn check_ranks_agree(sim: &Simulation) -> Result<(), RunError> {
    // with divided memory each rank holds a different part
    if sim.team.size() == 1 || sim.divided() {
        return Ok(());
    }
    let digests: Vec<u64> = sim.team.concat(&[sim.digest()]);
    match digests.iter().position(|&d| d != digests[0]) {
        None => Ok(()),
        Some(r) => Err(RunError::Diverged(format!(
            "at step {} (t = {}) rank {r}'s state differs from rank 0's (digests {:016x} and {:016x})",
            sim.step, sim.t, digests[r], digests[0]
        ))),
    }
}

/// Run `sim` to `run.t_end`, writing into `dir` and reporting progress to `report`.
pub fn run(sim: &mut Simulation, dir: &Path, report: impl FnMut(&Progress)) -> Result<RunSummary, RunError> {
    run_with(sim, dir, &RunControl::default(), None, report)
}

/// Run `sim` (fresh, or continued from `resume`) to `run.t_end`, checkpointing and stopping as
/// `control` and the configuration say.
pub fn run_with(
    sim: &mut Simulation,
    dir: &Path,
    control: &RunControl,
    resume: Option<&Resume>,
    mut report: impl FnMut(&Progress),
) -> Result<RunSummary, RunError> {
    let root = sim.team.is_root();
    if root {
        std::fs::create_dir_all(dir).map_err(|e| output_err(format!("{}: {e}", dir.display())))?;
    }
    let start = Instant::now();
    let mut summary = RunSummary::default();
    let name = sim.cfg.run.name.clone();
    // every rank agrees on the numbering, then only rank 0 writes
    let ev_number = if resume.is_some() { io::next_ev_number(dir, &name) } else { 1 };
    let ev_number = sim.team.from_root(&[ev_number as f64])[0] as usize;
    let mut ev = match root {
        true => Some(io::ev::EvFile::create(&io::ev_path(dir, &name, ev_number), sim.dust.len()).map_err(output_err)?),
        false => None,
    };
    let mut sink_ev = (0..if root { sim.sinks.len() } else { 0 })
        .map(|k| io::ev::SinkEvFile::create(&io::sink_ev_path(dir, &name, k + 1, ev_number)))
        .collect::<Result<Vec<_>, _>>()
        .map_err(output_err)?;
    // the totals are reduced over the ranks (collective), without gathering the particles
    let mut write_ev = |ev: &mut Option<io::ev::EvFile>, sim: &Simulation, dt: f64| {
        let totals = sim.totals_over_ranks();
        let Some(ev) = ev else { return Ok(()) };
        ev.write_row(sim.t, dt, &totals, totals.particles, totals.c_s_mean).map_err(output_err)?;
        for (k, f) in sink_ev.iter_mut().enumerate() {
            f.write_row(sim.t, &sim.sinks, k).map_err(output_err)?;
        }
        Ok::<(), RunError>(())
    };
    let mut snapshots = match resume {
        Some(r) => r.snapshots,
        None => {
            summary.snapshots.push(sim.with_whole(|s| write_snapshot(s, dir, 0))?);
            sim.with_whole(|s| report_resolution(s, control.quiet));
            1
        }
    };
    write_ev(&mut ev, sim, 0.0)?;
    let mut ckpt = Checkpointer {
        next_index: resume.map_or(0, |r| r.checkpoint + 1),
        last: Instant::now(),
        cost: Longest::default(),
        resumed: control.resumed.clone(),
    };
    if resume.is_none() && sim.cfg.output.checkpoint_every != Interval::Never {
        // a run killed in its first interval restarts from its start
        sim.with_whole(|s| ckpt.write(s, dir, snapshots))?;
    }
    let (t_end, max_steps) = (sim.cfg.run.t_end, sim.cfg.run.max_steps);
    let wall_limit = sim.cfg.run.wallclock_limit.0;
    let updates_start = sim.updates;
    let mut counted = (sim.updates, sim.drag_limited_updates);
    let mut longest_step = Longest::default();
    let finish = |summary: &mut RunSummary, sim: &Simulation| {
        summary.wall_seconds = start.elapsed().as_secs_f64();
        summary.updates = sim.updates - updates_start;
    };
    let times: Vec<f64> = output_times(sim.cfg.run.dt_output, t_end).into_iter().filter(|&t| t > sim.t).collect();
    for t_out in times {
        while sim.t < t_out {
            let signal = control.stop.as_ref().map_or(0, |s| s.load(Ordering::SeqCst));
            let wall = wall_limit
                .is_some_and(|w| start.elapsed().as_secs_f64() + 1.5 * longest_step.get() + 2.0 * ckpt.cost.get() >= w);
            let (signal, wall) = agreed_stop(sim, signal, wall)?;
            let stop = if max_steps > 0 && summary.steps >= max_steps as u64 {
                Some(Stop::MaxSteps)
            } else if signal != 0 {
                Some(Stop::Signal(signal))
            } else if wall {
                Some(Stop::WallClock)
            } else {
                None
            };
            if let Some(why) = stop {
                summary.checkpoint = Some(sim.with_whole(|s| ckpt.write(s, dir, snapshots))?);
                summary.stopped = Some(why);
                finish(&mut summary, sim);
                return Ok(summary);
            }
            let step_start = Instant::now();
            take_resumed(&control.resumed);
            let (dt, landing) = match step_toward(sim, t_out) {
                Ok(s) => s,
                Err(error) => {
                    let snapshot = sim.with_whole(|s| write_snapshot(s, dir, snapshots)).ok();
                    return Err(RunError::Engine { error, snapshot });
                }
            };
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
            if landing {
                check_ranks_agree(sim)?;
                summary.snapshots.push(sim.with_whole(|s| write_snapshot(s, dir, snapshots))?);
                snapshots += 1;
                sim.with_whole(|s| report_resolution(s, control.quiet));
                report_drag_limit(sim, counted);
                counted = (sim.updates, sim.drag_limited_updates);
            }
            longest_step.record(step_start.elapsed().as_secs_f64(), take_resumed(&control.resumed));
            if ckpt.due(sim) && sim.t < t_end {
                summary.checkpoint = Some(sim.with_whole(|s| ckpt.write(s, dir, snapshots))?);
            }
        }
    }
    summary.checkpoint = Some(sim.with_whole(|s| ckpt.write(s, dir, snapshots))?);
    finish(&mut summary, sim);
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::Longest;

    /// A step that held a pause (SIGSTOP … SIGCONT) leaves the estimate alone, unless it is
    /// the only step known; every other step raises it to its length.
    #[test]
    fn a_paused_step_does_not_lengthen_the_step_estimate() {
        let mut clock = Longest::default();
        clock.record(30.0, false);
        clock.record(1800.0, true);
        assert_eq!(clock.get(), 30.0);
        clock.record(45.0, false);
        assert_eq!(clock.get(), 45.0);
        clock.record(40.0, false);
        assert_eq!(clock.get(), 45.0);
        let mut first = Longest::default();
        first.record(600.0, true);
        assert_eq!(first.get(), 600.0, "with no other step known, a paused one counts");
    }
}
