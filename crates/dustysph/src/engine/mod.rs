//! The engine: owns the particles, the tree and the parallel loops, and advances the system.
//!
//! Life of one step (PHYSICS.md §1.7; Phantom `step_leapfrog.f90`), kick–drift–kick leapfrog
//! written so that velocity-dependent forces (viscosity) see predicted velocities:
//!
//! 1. `x ← x + Δt (v + ½Δt a)`, predicted `v* = v + Δt a`, `u* = u + Δt du/dt` (one pass);
//! 2. rebuild the tree: Morton sort, permute particles, build nodes;
//!    (the gas and each dust species have a tree of their own);
//! 3. density loops: h–ρ solve per particle over its group's candidates of the same phase;
//! 4. ghost: pressure and sound speed from the EOS;
//! 5. force loops from `(x, v*, u*)`: gas hydro (acceleration, du/dt, signal speed), then drag
//!    for each dust species, gas ← dust and dust ← gas (explicit, `drag`);
//!    with `dust.integration = "analytic"` the drag is instead one impulse per step, the
//!    Lorén-Aguilar & Bate mean drag over the step times Δt, applied at the start of the step
//!    before step 1 (with several species, or `dust.analytic_form = "operator"`, the exact
//!    exponential of the coupled drag system instead, `engine/exponential.rs`);
//!    with `"implicit"` a converged backward-Euler drag step after step 6
//!    (operator splitting, `engine/implicit.rs`); either way step 7 has no drag limit;
//! 6. correct `v ← v* + ½Δt (a_new - a_old)` (= `v + ½Δt (a_old + a_new)`), same for u;
//!    while the correction exceeds `timestep.tolv` (relative to the largest |v| or sound speed, and |u|), take
//!    `v* = v` and redo 4–6 (Phantom's reversibility iteration): at convergence the energy
//!    error of velocity-dependent forces telescopes and stays O(Δt²);
//! 7. next Δt = min over particles of the Courant, force and explicit-drag (0.9 t_s) limits
//!    (or `dt_fixed`).
//!
//! Loops run with rayon over the tree's query groups (nodes of up to `sph.group_size` particles); each particle's result is computed by one task from
//! its leaf's candidate list in tree order, and every reduction is sequential, so results are
//! bit-for-bit independent of the number of threads. Individual block steps (a later issue)
//! will run the same loops over the active leaves only.

mod blocks;
mod divided;
mod exponential;
mod gravity;
mod implicit;
mod loops;
mod relax;
mod splitting;
mod state;

use crate::comm::Team;
use crate::config::{AnalyticForm, Config, DragIntegration};
use crate::domain::{Domain, FlowBoundary};
use crate::drag::{DragLaw, DragParams, DragScheme, DragSums, Grain};
use crate::eos::Eos;
use crate::gravity::{GravityParams, SofteningTable};
use crate::hydro::{HydroParams, HydroSums};
use crate::particles::Particles;
use crate::setups::InitialConditions;
use crate::sinks::Sinks;
use crate::timestep::{courant_dt, force_dt};
use crate::tree::{bounding_box, Tree};
use crate::vec3::{cross, dot, Vec3};
use loops::DragSide;
use rayon::prelude::*;
use std::fmt;
use std::time::{Duration, Instant};

/// Safety factor of the explicit drag time step, `Δt ≤ 0.9 t_s` (Phantom; PHYSICS.md §2.6).
pub const DRAG_DT_FACTOR: f64 = 0.9;

/// An error that stops a run.
#[derive(Clone, Debug, PartialEq)]
pub enum EngineError {
    /// A NaN or infinity appeared.
    NonFinite {
        /// Particle id (unique over gas and dust).
        id: u64,
        /// "gas" or "dust species N".
        phase: String,
        /// Quantity name.
        quantity: &'static str,
        /// Step number.
        step: u64,
    },
    /// The h–ρ solve could not find enough neighbours inside the allowed search radius.
    SmoothingLength {
        /// Particle id.
        id: u64,
        /// The h it needed.
        h: f64,
        /// The largest h allowed (the smallest periodic box side / kernel support).
        h_limit: f64,
    },
    /// The initial conditions do not match the configuration.
    Setup(String),
    /// With divided memory, a step end of individual steps found its halo too short after its
    /// density loop; the block step widens it and repeats the step end (never leaves a step).
    HaloShort,
}

impl fmt::Display for EngineError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EngineError::NonFinite { id, phase, quantity, step } => {
                write!(f, "non-finite {quantity} of {phase} particle {id} at step {step}")
            }
            EngineError::SmoothingLength { id, h, h_limit } => write!(
                f,
                "particle {id} needs h = {h:.4e} but at most {h_limit:.4e} is allowed (too few neighbours, or the periodic box is smaller than one kernel radius)"
            ),
            EngineError::Setup(m) => write!(f, "{m}"),
            EngineError::HaloShort => write!(f, "the halo of divided memory was too short (internal)"),
        }
    }
}

impl std::error::Error for EngineError {}

/// Wall time spent in each loop since the last reset.
#[derive(Clone, Copy, Debug, Default)]
pub struct LoopTimings {
    /// Tree builds (sort, permute, nodes).
    pub tree: Duration,
    /// Density loops.
    pub density: Duration,
    /// Hydro force loop.
    pub force: Duration,
    /// Drag loops.
    pub drag: Duration,
    /// Self-gravity tree walks.
    pub gravity: Duration,
    /// Drifts with the point masses' substeps.
    pub substeps: Duration,
    /// Block-step bookkeeping: new bins, limiter and wake-up.
    pub bins: Duration,
    /// Number of density evaluations timed.
    pub evaluations: u64,
}

/// Conserved and monitored totals (gas and dust together unless said otherwise).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Totals {
    /// Kinetic energy \[energy\].
    pub ekin: f64,
    /// Thermal energy of the gas \[energy\].
    pub etherm: f64,
    /// Gravitational potential energy: self-gravity (½ Σ m φ), particles in the sinks' and the
    /// external mass's field, and the sinks' mutual energy \[energy\].
    pub epot: f64,
    /// Linear momentum [mass length/time].
    pub momentum: Vec3,
    /// Angular momentum about the origin, sinks' spins included [mass length²/time].
    pub angular_momentum: Vec3,
    /// Maximum gas density.
    pub rho_max: f64,
    /// Mean gas density.
    pub rho_mean: f64,
    /// rms gas velocity.
    pub v_rms: f64,
    /// Centre of mass.
    pub com: Vec3,
    /// Total mass (particles and sinks).
    pub mass: f64,
    /// Mass in sinks \[mass\].
    pub sink_mass: f64,
    /// Mass of each dust species.
    pub dust_mass: Vec<f64>,
    /// Momentum of each dust species.
    pub dust_momentum: Vec<Vec3>,
    /// Number of particles of every phase (boundary particles included).
    pub particles: usize,
    /// Mean sound speed of the gas \[length/time\] (0 before the first force evaluation).
    pub c_s_mean: f64,
}

/// One dust species: its grains, particles and tree.
pub struct DustSpecies {
    /// Grain size and material density.
    pub grain: Grain,
    /// The dust particles (in tree order).
    pub particles: Particles,
    /// Smallest pair stopping time of each particle at the last force evaluation \[time\].
    pub t_s: Vec<f64>,
    tree: Tree,
}

/// A particle as it was when a sink or the external mass accreted it: Phantom keeps such
/// particles in its dumps with h < 0, and so do dustysph's (`io::phantom_sim`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Accreted {
    /// Its id.
    pub id: u64,
    /// Its phase: 0 gas, k + 1 dust species k.
    pub phase: usize,
    /// Position at accretion \[length\].
    pub x: Vec3,
    /// Velocity at accretion [length/time].
    pub v: Vec3,
    /// Mass \[mass\].
    pub m: f64,
    /// Smoothing length at accretion (> 0) \[length\].
    pub h: f64,
}

/// The simulation state: configuration, particles, box, trees and time.
pub struct Simulation {
    /// The resolved configuration.
    pub cfg: Config,
    /// Gas particles (in tree order).
    pub particles: Particles,
    /// Dust species.
    pub dust: Vec<DustSpecies>,
    /// The box.
    pub domain: Domain,
    /// Inflow and outflow planes of a steady flow.
    pub flow: Option<FlowBoundary>,
    /// Equation of state.
    pub eos: Eos,
    /// Force-loop parameters.
    pub hydro: HydroParams,
    /// Drag parameters.
    pub drag: DragParams,
    /// Current time.
    pub t: f64,
    /// Steps taken.
    pub step: u64,
    /// The time step the criteria allow next.
    pub dt_next: f64,
    /// Loop timings.
    pub timings: LoopTimings,
    /// Pressure of each gas particle at the last force evaluation.
    pub pressure: Vec<f64>,
    /// Sound speed of each gas particle at the last force evaluation.
    pub sound_speed: Vec<f64>,
    /// Largest relative change of v (or u) made by the last corrector (PHYSICS.md §1.7 step 5).
    pub correction_error: f64,
    /// Force re-evaluations made for `tolv` so far.
    pub reevaluations: u64,
    /// The explicit drag limit `0.9 min t_s` at the last force evaluation \[time\].
    pub dt_drag: f64,
    /// Smallest pair stopping time of each gas particle with each dust species \[time\].
    pub gas_t_s: Vec<Vec<f64>>,
    /// Sink particles.
    pub sinks: Sinks,
    /// Self-gravity parameters (None: off).
    pub gravity: Option<GravityParams>,
    /// Mass removed by the external point mass's accretion radius \[mass\].
    pub external_accreted: f64,
    /// Every particle accreted so far, in order of accretion.
    pub accreted: Vec<Accreted>,
    /// Operator-split substeps of the point-mass gravity taken so far.
    pub substeps: u64,
    /// Particle updates (force evaluations of live particles, tolv repeats not counted) so far.
    pub updates: u64,
    /// Of [`Self::updates`], those whose step the explicit drag limit `0.9 t_s` set (PHYSICS.md
    /// §2.6): with individual steps, the particle's own wanted step was its drag limit; with a
    /// global step, the step was. Zero without explicit drag. A diagnostic, counted from the
    /// start of this process (not kept in checkpoints).
    pub drag_limited_updates: u64,
    /// Step ends (force evaluations of some particles) of individual block steps so far.
    pub block_substeps: u64,
    /// Live particles whose h was capped at the periodic box's limit at the last density
    /// evaluation (too few neighbours within one box length: tenuous gas).
    pub h_capped: usize,
    /// The implicit drag's pair storage, kept from one solve to the next (no state).
    spare_rows: implicit::SpareRows,
    /// The median residual acceleration (units of c_s²/h) at the first and last iteration of
    /// the relaxation of the initial gas, if there was one.
    pub relaxation: Option<(f64, f64)>,
    /// The spheroid start's spin-down, if there was one: its duration and particle updates.
    pub spun_down: Option<(f64, u64)>,
    softening_table: SofteningTable,
    /// Largest orbital frequency about a point mass at the last fast-force evaluation [1/time].
    omega_max: f64,
    /// Self-gravity acceleration of every phase (gas first) at the last density evaluation.
    a_grav: Vec<Vec<Vec3>>,
    tree: Tree,
    /// Step ends since the last tree build (block steps refit in between; 0 at every block end).
    refits_since_build: u32,
    /// The ranks that share the loops (`crate::comm`): the installed one at construction.
    pub team: Team,
    /// Whether the ranks hold divided memory now (`run.mpi_memory = "divided"` once the setup,
    /// relaxation included, is done: `engine/divided.rs`).
    dividing: bool,
    /// Each phase's Morton keys at the last sort while every rank holds every particle (with
    /// `run.mpi_memory = "divided"` only: the first divided step may keep that order).
    sort_keys: Vec<Vec<u64>>,
    /// With divided memory, each phase's last cuts of the curve (kept while they balance the
    /// work; no state: any cuts give the same bits).
    cuts: std::sync::Mutex<Vec<crate::partition::Cuts>>,
    /// The h a density loop started from when it found the halo short ([`EngineError::HaloShort`]).
    pending_widen: Option<Vec<Vec<f64>>>,
}

/// `v += dt a` with the slow accelerations on every live particle.
fn kick_slow(p: &mut Particles, dt: f64) {
    (&mut p.v, &p.a, &p.fixed).into_par_iter().for_each(|(v, a, &fixed)| {
        if !fixed {
            for d in 0..3 {
                v[d] += dt * a[d];
            }
        }
    });
}

/// `u += dt du/dt` on every live particle.
fn predict_u(p: &mut Particles, dt: f64) {
    (&mut p.u, &p.du_dt, &p.fixed).into_par_iter().for_each(|(u, du, &fixed)| {
        if !fixed {
            *u += dt * du;
        }
    });
}

/// Apply a drag impulse `dt a` (and heating `dt du/dt`) at the current positions: every pair's
/// impulses are equal, opposite and central, so momentum and angular momentum are exact.
fn kick_drag(p: &mut Particles, dt: f64, drag: &[DragSums], evolve_u: bool) {
    for i in 0..p.len() {
        if !p.fixed[i] {
            for d in 0..3 {
                p.v[i][d] += dt * drag[i].a[d];
            }
            if evolve_u {
                p.u[i] += dt * drag[i].du_dt;
            }
        }
    }
}

/// Velocities of every phase: index 0 the gas, k + 1 dust species k.
type Field = Vec<Vec<Vec3>>;

/// Mid-step velocities `(a + b)/2` of every phase.
fn midpoint(a: &Field, b: &Field) -> Field {
    a.iter()
        .zip(b)
        .map(|(a, b)| {
            a.iter().zip(b).map(|(x, y)| [0.5 * (x[0] + y[0]), 0.5 * (x[1] + y[1]), 0.5 * (x[2] + y[2])]).collect()
        })
        .collect()
}

/// What the corrector changed, for the tolv test.
#[derive(Default)]
struct Correction {
    dv_max: f64,
    v_max: f64,
    du_max: f64,
    u_max: f64,
}

impl Correction {
    fn error(&self) -> f64 {
        let rel = |d: f64, scale: f64| if scale > 0.0 { d / scale } else { 0.0 };
        rel(self.dv_max, self.v_max).max(rel(self.du_max, self.u_max))
    }
}

/// Fewest particles per task of the engine's parallel passes over every particle (the step
/// end's kicks and restores, the force bookkeeping, the self-gravity write-back). A pass over
/// fewer runs on the calling thread alone: at the bench disc's 12,500 per phase, waking a
/// second thread for a pass of a few microseconds cost more than it saved (its "other" phase
/// 1.83 s with 4096, 1.56–1.64 s with 16384, 2 threads; docs/performance.md).
const PARTICLES_PER_TASK: usize = 16384;

/// `f` on each of `items` (one per phase or per pair of phases, gas first), the results in
/// their order. On a single rank the items run concurrently: each loop reads the shared state
/// and writes only its own item, so the results are the same bits as in order. A step end with
/// a few active particles has one query group per phase, and this keeps the second thread
/// busy with the other phase (docs/performance.md). On many ranks they run in order, since each
/// loop's [`Team::share`] and [`Team::complete`] are collectives that only the main thread
/// calls, in the same order on every rank.
fn per_phase<I: Send, R: Send>(team: &Team, items: Vec<I>, f: impl Fn(I) -> R + Sync + Send) -> Vec<R> {
    if team.size() > 1 || items.len() < 2 {
        return items.into_iter().map(f).collect();
    }
    items.into_par_iter().with_max_len(1).map(f).collect()
}

/// A particle's new derivatives and time-step criteria.
struct Derivatives {
    /// Acceleration.
    a: Vec3,
    /// du/dt (0 for dust).
    du_dt: f64,
    /// The step its criteria allow.
    dt_want: f64,
    /// Its explicit drag limit `0.9 t_s` (∞ without drag).
    dt_drag: f64,
}

/// Store the derivatives `new(p, i)` of the active live particles of one phase, and their
/// wanted steps, correcting predicted v and u (step 6) when `correct` gives the step (u and
/// du/dt only with `evolve_u`); fixed particles get no acceleration. Only the active
/// particles' derivatives are computed. Returns the smallest drag limit among them.
fn apply_derivatives(
    p: &mut Particles,
    new: impl Fn(&Particles, usize) -> Derivatives,
    evolve_u: bool,
    correct: Option<f64>,
    c: &mut Correction,
) -> f64 {
    let mut dt_drag = f64::INFINITY;
    for i in 0..p.len() {
        if p.fixed[i] {
            p.a[i] = [0.0; 3];
            p.du_dt[i] = 0.0;
            continue;
        }
        if !p.active[i] {
            continue;
        }
        let got = new(p, i);
        p.dt_want[i] = got.dt_want;
        dt_drag = dt_drag.min(got.dt_drag);
        if let Some(dt) = correct {
            let mut dv2 = 0.0;
            for d in 0..3 {
                let dv = 0.5 * dt * (got.a[d] - p.a[i][d]);
                p.v[i][d] += dv;
                dv2 += dv * dv;
            }
            c.dv_max = c.dv_max.max(dv2.sqrt());
            c.v_max = c.v_max.max(dot(p.v[i], p.v[i]).sqrt());
            if evolve_u {
                let d = 0.5 * dt * (got.du_dt - p.du_dt[i]);
                p.u[i] += d;
                c.du_max = c.du_max.max(d.abs());
                c.u_max = c.u_max.max(p.u[i].abs());
            }
        }
        p.a[i] = got.a;
        p.du_dt[i] = if evolve_u { got.du_dt } else { 0.0 };
    }
    dt_drag
}

/// First particle (in id order) of `p` holding a NaN or infinity, with the quantity.
fn first_non_finite(p: &Particles) -> Option<(u64, &'static str)> {
    let bad3 = |v: &Vec3| !(v[0].is_finite() && v[1].is_finite() && v[2].is_finite());
    // fast path: one parallel scan; the ordered search only when something is wrong
    let any_bad = (0..p.len()).into_par_iter().any(|i| {
        bad3(&p.x[i])
            || bad3(&p.v[i])
            || bad3(&p.a[i])
            || !(p.h[i].is_finite() && p.rho[i].is_finite() && p.u[i].is_finite() && p.du_dt[i].is_finite())
    });
    if !any_bad {
        return None;
    }
    for i in p.order_by_id() {
        let quantity = if bad3(&p.x[i]) {
            "position"
        } else if bad3(&p.v[i]) {
            "velocity"
        } else if bad3(&p.a[i]) {
            "acceleration"
        } else if !p.h[i].is_finite() {
            "smoothing length"
        } else if !p.rho[i].is_finite() {
            "density"
        } else if !p.u[i].is_finite() {
            "internal energy"
        } else if !p.du_dt[i].is_finite() {
            "du/dt"
        } else {
            continue;
        };
        return Some((p.id[i], quantity));
    }
    None
}

impl Simulation {
    /// Set up from initial conditions and compute the forces at t = 0, on the installed team
    /// (`comm::world`).
    pub fn new(cfg: Config, ic: InitialConditions) -> Result<Self, EngineError> {
        Self::new_on(cfg, ic, crate::comm::world())
    }

    /// [`Simulation::new`] on the ranks of `team` (collective): e.g. `comm::InProcess` ranks.
    pub fn new_on(mut cfg: Config, ic: InitialConditions, team: Team) -> Result<Self, EngineError> {
        if let Some(sd) = ic.equilibrium.and_then(|e| e.spin_down) {
            return Self::after_spin_down(cfg, ic, sd, team);
        }
        // the setup's star joins the configuration (and so the snapshots' /Parameters)
        cfg.sinks.extend(ic.sinks.iter().cloned());
        if let Some((m, r_acc)) = ic.external {
            cfg.gravity.external_mass = m;
            cfg.gravity.external_accretion_radius = r_acc;
        }
        let grains = cfg.grains();
        if ic.dust.len() != grains.len() {
            return Err(EngineError::Setup(format!(
                "the initial conditions have {} dust species but dust.species lists {}",
                ic.dust.len(),
                grains.len()
            )));
        }
        let n = ic.particles.len();
        let mut next_id = if ic.keep_ids { ic.particles.id.iter().copied().max().unwrap_or(0) } else { n as u64 };
        let dust = ic
            .dust
            .into_iter()
            .zip(grains)
            .map(|(mut particles, grain)| {
                if ic.keep_ids {
                    next_id = next_id.max(particles.id.iter().copied().max().unwrap_or(0));
                } else {
                    // ids are unique over all phases: dust continues after the gas
                    for id in particles.id.iter_mut() {
                        *id += next_id;
                    }
                    next_id += particles.len() as u64;
                }
                let t_s = vec![f64::INFINITY; particles.len()];
                DustSpecies { grain, particles, t_s, tree: Tree::default() }
            })
            .collect();
        let mut sim = Simulation {
            eos: cfg.eos(),
            hydro: cfg.hydro_params(),
            drag: cfg.drag_params(),
            cfg,
            particles: ic.particles,
            dust,
            domain: ic.domain,
            flow: ic.flow,
            t: 0.0,
            step: 0,
            dt_next: 0.0,
            timings: LoopTimings::default(),
            pressure: vec![0.0; n],
            sound_speed: vec![0.0; n],
            correction_error: 0.0,
            reevaluations: 0,
            gas_t_s: Vec::new(),
            dt_drag: f64::INFINITY,
            sinks: Sinks::default(),
            gravity: None,
            external_accreted: 0.0,
            accreted: Vec::new(),
            substeps: 0,
            updates: 0,
            drag_limited_updates: 0,
            block_substeps: 0,
            relaxation: None,
            spun_down: None,
            h_capped: 0,
            spare_rows: Default::default(),
            softening_table: SofteningTable::new::<crate::kernel::Cubic>(),
            omega_max: 0.0,
            a_grav: Vec::new(),
            tree: Tree::default(),
            refits_since_build: 0,
            team,
            dividing: false,
            sort_keys: Vec::new(),
            cuts: Default::default(),
            pending_widen: None,
        };
        sim.gravity = sim.cfg.gravity_params();
        sim.softening_table = sim.cfg.softening_table();
        for sc in &sim.cfg.sinks {
            next_id += 1;
            sim.sinks.push(next_id, sc.mass, sc.position, sc.velocity, sc.accretion_radius, sc.softening, sc.spin);
        }
        sim.check_gravity_domain()?;
        let domain = sim.domain;
        for p in sim.phases_mut() {
            p.x = p.x.iter().map(|&x| domain.wrap(x)).collect();
        }
        sim.fast_forces();
        sim.derivatives(None)?;
        if let Some(eq) = &ic.equilibrium {
            sim.relaxation = Some(sim.relax(eq)?);
        }
        sim.check_fixed_step()?;
        // the setup ran with every rank holding every particle; from the first step they divide
        sim.follow_mpi_memory();
        if sim.cfg.timestep.individual {
            sim.dt_next = sim.next_block_length();
        }
        Ok(sim)
    }

    /// Every phase's particles, gas first.
    pub fn phases(&self) -> impl Iterator<Item = &Particles> {
        std::iter::once(&self.particles).chain(self.dust.iter().map(|d| &d.particles))
    }

    /// Phase `k`: 0 the gas, k + 1 dust species k.
    fn phase(&self, k: usize) -> &Particles {
        if k == 0 {
            &self.particles
        } else {
            &self.dust[k - 1].particles
        }
    }

    /// Phase `k`, mutable.
    fn phase_mut(&mut self, k: usize) -> &mut Particles {
        if k == 0 {
            &mut self.particles
        } else {
            &mut self.dust[k - 1].particles
        }
    }

    /// The tree of phase `k`.
    fn phase_tree(&self, k: usize) -> &Tree {
        if k == 0 {
            &self.tree
        } else {
            &self.dust[k - 1].tree
        }
    }

    /// Every phase's particles, gas first, mutable.
    pub fn phases_mut(&mut self) -> impl Iterator<Item = &mut Particles> {
        std::iter::once(&mut self.particles).chain(self.dust.iter_mut().map(|d| &mut d.particles))
    }

    /// The tree of phase `k`, mutable.
    fn phase_tree_mut(&mut self, k: usize) -> &mut Tree {
        match k {
            0 => &mut self.tree,
            _ => &mut self.dust[k - 1].tree,
        }
    }

    /// Every phase's particles with its tree, gas first, mutable.
    fn phases_with_trees_mut(&mut self) -> Vec<(&mut Particles, &mut Tree)> {
        std::iter::once((&mut self.particles, &mut self.tree))
            .chain(self.dust.iter_mut().map(|d| (&mut d.particles, &mut d.tree)))
            .collect()
    }

    /// The tree gravity and point masses assume open boundaries: refuse periodic boxes.
    fn check_gravity_domain(&self) -> Result<(), EngineError> {
        let periodic = self.domain.min_periodic_size().is_finite();
        let point_mass = !self.sinks.is_empty() || (self.cfg.gravity.external_mass > 0.0 && self.column().is_none());
        if periodic && (self.gravity.is_some() || point_mass) {
            return Err(EngineError::Setup(format!(
                "gravity.self_gravity, [[sinks]] and gravity.external_mass need open boundaries, but setup `{}` \
                 has a periodic box (Ewald summation is not implemented)",
                crate::setups::entry(self.cfg.setup.name).key
            )));
        }
        Ok(())
    }

    /// A fixed step above the explicit drag limit would be unstable: refuse it.
    fn check_fixed_step(&self) -> Result<(), EngineError> {
        match self.cfg.timestep.dt_fixed {
            Some(dt) if self.explicit_drag() && dt > self.dt_drag => Err(EngineError::Setup(format!(
                "timestep.dt_fixed = {dt:e} exceeds the explicit drag limit 0.9 min t_s = {:e}: \
                     the explicit drag would be unstable; use a smaller timestep.dt_fixed or leave it unset",
                self.dt_drag
            ))),
            _ => Ok(()),
        }
    }

    /// The largest h the neighbour search allows.
    fn h_limit(&self) -> f64 {
        let support = self.cfg.sph.kernel.support();
        let periodic = self.domain.min_periodic_size();
        if periodic.is_finite() {
            // the neighbour search tries the images -L, 0, +L of every periodic dimension, which
            // holds every image within one box length: kernels up to that radius are summed
            // exactly (a pair may then interact through two images)
            periodic / support * (1.0 - 1e-12)
        } else {
            let (lo, hi) = bounding_box(&self.particles.x);
            // with divided memory, the box of every rank's particles
            let (lo, hi) = (self.min_over_ranks(lo), self.max_over_ranks(hi));
            let diag = ((0..3).map(|d| (hi[d] - lo[d]).powi(2)).sum::<f64>()).sqrt();
            10.0 * diag.max(1e-300) / support
        }
    }

    /// True if any dust species feels drag.
    fn has_drag(&self) -> bool {
        !self.dust.is_empty() && self.drag.law != DragLaw::Off
    }

    /// True if the drag is integrated explicitly, under its step limit `0.9 t_s`.
    fn explicit_drag(&self) -> bool {
        self.has_drag() && self.cfg.dust.integration == DragIntegration::Explicit
    }

    /// Whether particle `i` of phase `k` (gas first) wants the step its explicit drag limit sets:
    /// its wanted step is `0.9` times its smallest pair stopping time at the last evaluation
    /// (`dt_want` is the minimum of its criteria, so it is then that limit exactly).
    fn wants_drag_limit(&self, k: usize, i: usize) -> bool {
        let t_s = match k {
            0 => self.gas_t_s.iter().fold(f64::INFINITY, |t, species| t.min(species[i])),
            _ => self.dust[k - 1].t_s[i],
        };
        DRAG_DT_FACTOR * t_s <= self.phase(k).dt_want[i]
    }

    /// Advance by one step of length `dt`: a global step (steps 1–7 of the module doc) or, with
    /// `timestep.individual`, one block of individual steps (`engine/blocks.rs`).
    pub fn step(&mut self, dt: f64) -> Result<(), EngineError> {
        self.check_finite()?;
        if self.cfg.timestep.individual {
            self.block_step(dt)?;
            self.step += 1;
            self.update_flow_boundary();
            return self.check_finite();
        }
        let live = self.live_count();
        self.updates += live;
        if self.explicit_drag() && self.dt_drag <= dt {
            self.drag_limited_updates += live;
        }
        let evolve_u = self.eos.evolves_u();
        // analytic drag: the whole step's drag impulse from the state at its start, applied
        // before the leapfrog of the other forces (operator splitting)
        if self.cfg.dust.integration == DragIntegration::Analytic {
            self.split_drag_step(dt)?;
        }
        // kick, drift (with the point masses' substeps), predict v* = v + ½dt a (PHYSICS.md §1.7)
        for p in self.phases_mut() {
            kick_slow(p, 0.5 * dt);
        }
        let t_drift = Instant::now();
        self.drift_with_substeps(dt);
        self.timings.substeps += t_drift.elapsed();
        for p in self.phases_mut() {
            kick_slow(p, 0.5 * dt);
        }
        if evolve_u {
            predict_u(&mut self.particles, dt);
        }
        self.check_finite()?;
        self.derivatives(Some(dt))?;
        // step 6: re-evaluate the forces with v* = v until the prediction error is below tolv
        for _ in 0..self.cfg.timestep.max_iterations {
            if self.correction_error <= self.cfg.timestep.tolv {
                break;
            }
            self.forces(Some(dt));
            self.reevaluations += 1;
        }
        // implicit drag last (force kick, then drag): the relative velocity left at the end of
        // the step is then relaxed, and its fixed point is the terminal drift t_s Δa
        if self.cfg.dust.integration == DragIntegration::Implicit && self.has_drag() {
            let t0 = Instant::now();
            self.implicit_drag(dt)?;
            self.timings.drag += t0.elapsed();
        }
        self.t += dt;
        self.step += 1;
        self.update_flow_boundary();
        if self.accrete() {
            // the forces of the remaining particles, without the accreted ones
            self.fast_forces();
            self.derivatives(None)?;
        }
        self.check_finite()
    }

    /// Particles that crossed an inflow or outflow plane change between live and boundary (a
    /// particle turning boundary keeps its velocity and stops feeling forces).
    fn update_flow_boundary(&mut self) {
        let Some(flow) = self.flow else { return };
        for p in std::iter::once(&mut self.particles).chain(self.dust.iter_mut().map(|d| &mut d.particles)) {
            for i in 0..p.len() {
                p.fixed[i] = !flow.is_live(p.x[i]);
                if p.fixed[i] {
                    p.a[i] = [0.0; 3];
                    p.du_dt[i] = 0.0;
                }
            }
        }
    }

    /// The operator-split drag of one step of length `dt` alone (implicit or analytic
    /// integration; nothing for explicit drag, which is part of the forces): velocities and gas
    /// energies change, positions do not. `step` applies the analytic drag at the start of the
    /// step (it accounts for the other forces through Δa) and the implicit drag at its end.
    pub fn split_drag_step(&mut self, dt: f64) -> Result<(), EngineError> {
        if !self.has_drag() {
            return Ok(());
        }
        let t0 = Instant::now();
        let evolve_u = self.eos.evolves_u();
        match self.cfg.dust.integration {
            DragIntegration::Explicit => {}
            DragIntegration::Implicit => self.implicit_drag(dt)?,
            DragIntegration::Analytic if self.exponential_form() => self.exponential_drag(dt)?,
            DragIntegration::Analytic => self.analytic_drag(dt, evolve_u),
        }
        self.timings.drag += t0.elapsed();
        Ok(())
    }

    /// True if the analytic drag relaxes the coupled system exactly (`engine/exponential.rs`)
    /// rather than pair by pair: `dust.analytic_form`, "auto" choosing it for several species.
    fn exponential_form(&self) -> bool {
        match self.cfg.dust.analytic_form {
            AnalyticForm::Pair => false,
            AnalyticForm::Operator => true,
            AnalyticForm::Auto => self.dust.len() > 1,
        }
    }

    /// The Lorén-Aguilar & Bate kick, then (adiabatic gas) the heating that balances exactly the
    /// kinetic energy it removed.
    fn analytic_drag(&mut self, dt: f64, evolve_u: bool) {
        let (gas_drag, dust_drag) = self.drag_forces(DragScheme::Analytic { dt, exact_heating: false });
        let v0 = self.velocity_field();
        if let Some(total) = Self::sum_species(&gas_drag, self.particles.len()) {
            kick_drag(&mut self.particles, dt, &total, false);
        }
        for (d, sums) in self.dust.iter_mut().zip(&dust_drag) {
            kick_drag(&mut d.particles, dt, sums, false);
        }
        if evolve_u {
            let v_mid = midpoint(&v0, &self.velocity_field());
            let heat = self.gas_drag_heating(&v0, &v0, &v_mid, DragScheme::Analytic { dt, exact_heating: true });
            self.heat_gas(dt, &heat);
        }
    }

    /// Velocities of every phase.
    fn velocity_field(&self) -> Field {
        std::iter::once(self.particles.v.clone()).chain(self.dust.iter().map(|d| d.particles.v.clone())).collect()
    }

    /// Isothermal sound speed of every gas particle (`c_s/√γ` for adiabatic gas), for t_s
    /// (the sound speeds themselves, not a copy, for isothermal gas).
    fn gas_c_iso(&self) -> std::borrow::Cow<'_, [f64]> {
        match self.eos {
            Eos::Adiabatic { gamma } => self.sound_speed.iter().map(|c| c / gamma.sqrt()).collect(),
            _ => std::borrow::Cow::Borrowed(&self.sound_speed[..]),
        }
    }

    /// The gas and every dust species as drag sides acting on the velocity fields `v` (force),
    /// `v_ref` (t_s) and `v_mid` (heating), phase by phase.
    fn drag_sides<'a>(
        &'a self,
        c_iso: &'a [f64],
        v: &'a Field,
        v_ref: &'a Field,
        v_mid: &'a Field,
    ) -> (DragSide<'a>, Vec<DragSide<'a>>) {
        let side = |particles, tree, c_iso, rho_gas_site, k: usize| DragSide {
            particles,
            tree,
            c_iso,
            v: &v[k],
            v_ref: &v_ref[k],
            v_mid: &v_mid[k],
            rho_gas_site,
        };
        let gas = side(&self.particles, &self.tree, c_iso, &[], 0);
        let dust = self
            .dust
            .iter()
            .enumerate()
            .map(|(k, d)| side(&d.particles, &d.tree, &[], &d.particles.rho_gas_site[..], k + 1))
            .collect();
        (gas, dust)
    }

    /// Drag heating rate of every gas particle, summed over species, for the velocity fields
    /// `v` (the force), `v_ref` (t_s) and `v_mid` (the heating schemes' mid-step velocities).
    fn gas_drag_heating(&self, v: &Field, v_ref: &Field, v_mid: &Field, scheme: DragScheme) -> Vec<f64> {
        let c_iso = self.gas_c_iso();
        let (gas, dust_sides) = self.drag_sides(&c_iso, v, v_ref, v_mid);
        let mut heat = vec![0.0; self.particles.len()];
        crate::with_kernel!(self.cfg.sph.kernel, K => {
            for (d, dust) in self.dust.iter().zip(&dust_sides) {
                for (h, s) in heat.iter_mut().zip(loops::drag_pass::<K>(&gas, dust, true, &self.domain, &d.grain, &self.drag, scheme, &self.team)) {
                    *h += s.du_dt;
                }
            }
        });
        heat
    }

    /// `u += dt du/dt` on the movable gas particles.
    fn heat_gas(&mut self, dt: f64, du_dt: &[f64]) {
        for (i, du) in du_dt.iter().enumerate() {
            if !self.particles.fixed[i] {
                self.particles.u[i] += dt * du;
            }
        }
    }

    /// Rebuild the trees and compute densities and forces. With `Some(dt)` the velocities and
    /// energies are corrected from the predicted values (step 6).
    fn derivatives(&mut self, correct: Option<f64>) -> Result<(), EngineError> {
        self.rebuild_trees();
        self.evaluate(correct)
    }

    /// Morton-sort every phase and rebuild its tree (with divided memory, cut the curve between
    /// the ranks and exchange the halos first: `engine/divided.rs`).
    fn rebuild_trees(&mut self) {
        if !self.divided() {
            return self.rebuild_whole_trees();
        }
        let t0 = Instant::now();
        self.rebuild_divided(true);
        self.timings.tree += t0.elapsed();
        self.refits_since_build = 0;
    }

    /// Morton-sort every phase as this rank holds it and rebuild its tree.
    fn rebuild_whole_trees(&mut self) {
        let t0 = Instant::now();
        let (bucket, group) = (self.cfg.sph.bucket_size, self.cfg.sph.group_size);
        let team = self.team.clone();
        let trees = per_phase(&team, self.phases_mut().collect(), |p| loops::rebuild_tree(p, bucket, group));
        // divided memory, once it starts, keeps this order until the next sort
        let divides = self.cfg.run.mpi_memory.divides(self.team.size());
        self.sort_keys.clear();
        for (k, (tree, keys)) in trees.into_iter().enumerate() {
            *self.phase_tree_mut(k) = tree;
            if divides {
                self.sort_keys.push(keys);
            }
        }
        self.timings.tree += t0.elapsed();
        self.refits_since_build = 0;
    }

    /// Refit every phase's tree to the drifted particles (no re-sort).
    pub(super) fn refit_trees(&mut self) {
        let t0 = Instant::now();
        let team = self.team.clone();
        per_phase(&team, self.phases_with_trees_mut(), |(p, tree)| tree.refit(&p.x, &p.h, &p.m));
        self.timings.tree += t0.elapsed();
        self.refits_since_build += 1;
    }

    /// Densities, self-gravity and forces of the active particles on the current trees.
    fn evaluate(&mut self, correct: Option<f64>) -> Result<(), EngineError> {
        let t1 = Instant::now();
        let h_limit = self.h_limit();
        let (hfact, tolh, domain) = (self.cfg.sph.hfact, self.cfg.sph.tolh, self.domain);
        // with divided memory, the h the loop starts from, to start again with a wider halo
        let mut before: Option<Vec<Vec<f64>>> = self.divided().then(|| self.phases().map(|p| p.h.clone()).collect());
        loop {
            crate::with_kernel!(self.cfg.sph.kernel, K => {
                let cap = domain.min_periodic_size().is_finite();
                let team = self.team.clone();
                let capped = per_phase(&team, self.phases_with_trees_mut(), |(p, tree)| {
                    loops::density_pass::<K>(p, tree, &domain, h_limit, hfact, tolh, cap, &team)
                });
                // the first failure in phase order, as if the phases ran in order
                self.h_capped = capped.into_iter().sum::<Result<usize, EngineError>>()?;
            });
            match before.take() {
                // a block step's saved kicked state holds the halo as it is: the step end
                // starts again (`block_step`)
                Some(h) if self.halo_short() && self.cfg.timestep.individual => {
                    self.pending_widen = Some(h);
                    return Err(EngineError::HaloShort);
                }
                Some(h) if self.halo_short() => {
                    self.widen_halo(h);
                    before = Some(self.phases().map(|p| p.h.clone()).collect());
                }
                Some(_) => break self.h_capped = self.sum_over_ranks(self.h_capped as f64) as usize,
                None => break,
            }
        }
        if self.cfg.dust.reconstruct && self.has_drag() {
            crate::with_kernel!(self.cfg.sph.kernel, K => {
                let team = self.team.clone();
                let grad_v = per_phase(&team, self.phases_with_trees_mut(), |(p, tree)| {
                    loops::velocity_gradient_pass::<K>(p, tree, &domain, &team)
                });
                for (p, g) in self.phases_mut().zip(grad_v) {
                    p.grad_v = g;
                }
            });
        }
        self.update_gas_density_at_dust();
        self.timings.density += t1.elapsed();
        self.timings.evaluations += 1;
        let t2 = Instant::now();
        self.a_grav = self.self_gravity_pass();
        let soft = self.softening_terms();
        if !soft.is_empty() {
            self.particles.soft = soft;
        }
        self.timings.gravity += t2.elapsed();
        self.forces(correct);
        Ok(())
    }

    /// The gas density at the active dust particles, for `dust.gas_density = "dust_site"`;
    /// the inactive ones keep theirs from their last density evaluation, as they keep h and ρ.
    fn update_gas_density_at_dust(&mut self) {
        if self.drag.gas_density != crate::drag::GasDensity::DustSite || !self.has_drag() {
            return;
        }
        let gas = DragSide::new(&self.particles, &self.tree, &[], &[]);
        let domain = self.domain;
        let sites: Vec<Vec<f64>> = crate::with_kernel!(self.cfg.sph.kernel, K => {
            self.dust
                .iter()
                .map(|d| {
                    let all = d.particles.rho_gas_site.len() != d.particles.len();
                    loops::gas_density_at::<K>(&DragSide::new(&d.particles, &d.tree, &[], &[]), &gas, &domain, all, &self.team)
                })
                .collect()
        });
        for (d, s) in self.dust.iter_mut().zip(sites) {
            let p = &mut d.particles;
            if p.rho_gas_site.len() != p.len() {
                p.rho_gas_site = s;
                continue;
            }
            for (i, rho) in s.into_iter().enumerate() {
                if p.active[i] {
                    p.rho_gas_site[i] = rho;
                }
            }
        }
    }

    /// Steps 4–7 at fixed positions and densities.
    fn forces(&mut self, correct: Option<f64>) {
        let t0 = Instant::now();
        self.prepare_forces();
        let hydro = crate::with_kernel!(self.cfg.sph.kernel, K => loops::hydro_pass::<K>(
            &self.particles, &self.tree, &self.domain, &self.hydro, &self.pressure, &self.sound_speed, &self.team));
        let t1 = Instant::now();
        // explicit drag enters the accelerations; the analytic scheme applies its own kick in
        // `step` and needs only the stopping times here; the implicit scheme needs them only as
        // diagnostics, at block ends (`stopping_times_wanted`)
        let (gas_drag, dust_drag) = if self.stopping_times_wanted() {
            self.drag_forces(DragScheme::Explicit)
        } else {
            (Vec::new(), Vec::new())
        };
        self.timings.force += t1 - t0;
        self.timings.drag += t1.elapsed();
        self.apply_forces(&hydro, &gas_drag, &dust_drag, correct);
    }

    /// Whether this force evaluation must find the pair stopping times: always, except for
    /// implicit drag in the middle of a block of individual steps. There they are only
    /// diagnostics (the solve finds its own), and their readers (snapshots, checkpoints,
    /// [`Self::overdamped_fraction`]) see them at block ends, where every particle is active;
    /// in between they read ∞ (unknown), as an inactive particle's always did.
    fn stopping_times_wanted(&self) -> bool {
        self.cfg.dust.integration != DragIntegration::Implicit || self.phases().all(|p| p.active.iter().all(|&a| a))
    }

    /// The drag on the gas summed over species (None without dust).
    fn sum_species(per_species: &[Vec<DragSums>], n: usize) -> Option<Vec<DragSums>> {
        let first = per_species.first()?;
        let mut total = first.clone();
        for sp in &per_species[1..] {
            for i in 0..n {
                for d in 0..3 {
                    total[i].a[d] += sp[i].a[d];
                }
                total[i].du_dt += sp[i].du_dt;
                total[i].t_s_min = total[i].t_s_min.min(sp[i].t_s_min);
            }
        }
        Some(total)
    }

    /// Drag on the gas from each species, and on each species from the gas.
    fn drag_forces(&self, scheme: DragScheme) -> (Vec<Vec<DragSums>>, Vec<Vec<DragSums>>) {
        if !self.has_drag() {
            return (Vec::new(), Vec::new());
        }
        let c_iso = self.gas_c_iso();
        let gas = DragSide::new(&self.particles, &self.tree, &c_iso, &[]);
        // (species, on the gas) for every species: the drag on the gas, then on the dust
        let passes: Vec<(usize, bool)> = (0..self.dust.len()).flat_map(|k| [(k, true), (k, false)]).collect();
        let mut sums = crate::with_kernel!(self.cfg.sph.kernel, K => per_phase(&self.team, passes, |(k, on_gas)| {
            let d = &self.dust[k];
            let dust = DragSide::new(&d.particles, &d.tree, &[], &d.particles.rho_gas_site);
            let (targets, sources) = if on_gas { (&gas, &dust) } else { (&dust, &gas) };
            loops::drag_pass::<K>(targets, sources, on_gas, &self.domain, &d.grain, &self.drag, scheme, &self.team)
        }))
        .into_iter();
        let (mut on_gas, mut on_dust) = (Vec::new(), Vec::new());
        while let (Some(g), Some(d)) = (sums.next(), sums.next()) {
            on_gas.push(g);
            on_dust.push(d);
        }
        (on_gas, on_dust)
    }

    /// The ghost stage: pressure and sound speed of every gas particle.
    fn prepare_forces(&mut self) {
        let eos = self.eos;
        let p = &self.particles;
        let (pr, cs): (Vec<f64>, Vec<f64>) =
            (0..p.len()).into_par_iter().map(|i| eos.pressure_sound_speed(p.rho[i], p.u[i], p.x[i])).unzip();
        self.pressure = pr;
        self.sound_speed = cs;
    }

    /// Store the new derivatives of every phase, correct predicted v and u, and find the next
    /// time step.
    fn apply_forces(
        &mut self,
        hydro: &[HydroSums],
        gas_drag: &[Vec<DragSums>],
        dust_drag: &[Vec<DragSums>],
        correct: Option<f64>,
    ) {
        let evolve_u = self.eos.evolves_u();
        let tcfg = self.cfg.timestep.clone();
        let explicit_drag = self.cfg.dust.integration == DragIntegration::Explicit;
        let alpha = self.cfg.viscosity.alpha;
        let mut dt_min = f64::INFINITY;
        let mut dt_drag = f64::INFINITY;
        let mut c = Correction::default();
        // gas: hydro plus drag from every species, summed in the order hydro, self-gravity,
        // species
        let n = self.particles.len();
        let grav = self.a_grav.first();
        self.gas_t_s = match gas_drag.is_empty() && self.has_drag() {
            // not evaluated (`stopping_times_wanted`): unknown
            true => vec![vec![f64::INFINITY; n]; self.dust.len()],
            false => gas_drag.iter().map(|sp| sp.iter().map(|s| s.t_s_min).collect()).collect(),
        };
        let sound_speed = &self.sound_speed;
        let gas = |p: &Particles, i: usize| {
            let (mut a, mut du) = (hydro[i].a, hydro[i].du_dt);
            if let Some(g) = grav {
                for d in 0..3 {
                    a[d] += g[i][d];
                }
            }
            if explicit_drag {
                for species in gas_drag {
                    for d in 0..3 {
                        a[d] += species[i].a[d];
                    }
                    du += species[i].du_dt;
                }
            }
            let dt_c = courant_dt(p.h[i], sound_speed[i], hydro[i].v_sig_max, alpha, tcfg.C_cour);
            let dt_f = force_dt(p.h[i], a, tcfg.C_force);
            let dt_d = DRAG_DT_FACTOR * gas_drag.iter().fold(f64::INFINITY, |t, sp| t.min(sp[i].t_s_min));
            let dt_want = dt_c.min(dt_f).min(if explicit_drag { dt_d } else { f64::INFINITY });
            Derivatives { a, du_dt: du, dt_want, dt_drag: dt_d }
        };
        dt_drag = dt_drag.min(apply_derivatives(&mut self.particles, gas, evolve_u, correct, &mut c));
        // dust: drag and self-gravity
        for (k, d) in self.dust.iter_mut().enumerate() {
            let (drag, grav) = (dust_drag.get(k), self.a_grav.get(k + 1));
            let dust = |p: &Particles, i: usize| {
                let (mut a, t_s) = match drag {
                    Some(s) => (if explicit_drag { s[i].a } else { [0.0; 3] }, s[i].t_s_min),
                    None => ([0.0; 3], f64::INFINITY),
                };
                if let Some(g) = grav {
                    for c in 0..3 {
                        a[c] += g[i][c];
                    }
                }
                let dt_d = DRAG_DT_FACTOR * t_s;
                let dt_want = force_dt(p.h[i], a, tcfg.C_force).min(if explicit_drag { dt_d } else { f64::INFINITY });
                Derivatives { a, du_dt: 0.0, dt_want, dt_drag: dt_d }
            };
            dt_drag = dt_drag.min(apply_derivatives(&mut d.particles, dust, false, correct, &mut c));
            // (inactive particles of a block step get ∞ until their next evaluation)
            d.t_s = match drag {
                Some(s) => s.iter().map(|s| s.t_s_min).collect(),
                None => vec![f64::INFINITY; d.particles.len()],
            };
        }
        if let Some(dt) = tcfg.dt_fixed {
            for p in self.phases_mut() {
                p.dt_want.iter_mut().for_each(|w| *w = dt);
            }
        }
        for p in self.phases() {
            for i in 0..p.len() {
                if !p.fixed[i] {
                    dt_min = dt_min.min(p.dt_want[i]);
                }
            }
        }
        // velocity scale of the tolv test: the fastest particle or the sound speed, so that a
        // fluid at rest (round-off velocities) does not look unconverged
        c.v_max = self.sound_speed.iter().fold(c.v_max, |m, &cs| m.max(cs));
        // with divided memory, over every rank's particles (min and max: exact)
        let [dt_min, dt_drag] = self.min_over_ranks([dt_min, dt_drag]);
        [c.dv_max, c.v_max, c.du_max, c.u_max] = self.max_over_ranks([c.dv_max, c.v_max, c.du_max, c.u_max]);
        self.dt_drag = dt_drag;
        self.dt_next = dt_min;
        self.correction_error = c.error();
    }

    /// For each dust species, the fraction of gas particles with drag partners whose h exceeds
    /// `c_s t_s`: the Laibe & Price (2012a) resolution criterion, above which the relative
    /// gas–dust motion is over-damped (PHYSICS.md §2.5).
    pub fn overdamped_fraction(&self) -> Vec<f64> {
        let p = &self.particles;
        self.gas_t_s
            .iter()
            .map(|ts| {
                let (mut with_partners, mut over) = (0usize, 0usize);
                for i in 0..p.len() {
                    if ts[i].is_finite() && !p.fixed[i] {
                        with_partners += 1;
                        over += usize::from(p.h[i] > self.sound_speed[i] * ts[i]);
                    }
                }
                if with_partners == 0 {
                    0.0
                } else {
                    over as f64 / with_partners as f64
                }
            })
            .collect()
    }

    /// Stop with the first particle (in id order, gas first) holding a NaN or infinity.
    /// With divided memory, the first such particle of the lowest rank that holds one, on every
    /// rank (collective).
    pub fn check_finite(&self) -> Result<(), EngineError> {
        let phases = std::iter::once(("gas".to_string(), &self.particles))
            .chain(self.dust.iter().enumerate().map(|(k, d)| (format!("dust species {k}"), &d.particles)));
        let mut found = None;
        for (k, (phase, p)) in phases.enumerate() {
            if let Some((id, quantity)) = first_non_finite(p) {
                found = Some((k, EngineError::NonFinite { id, phase, quantity, step: self.step }));
                break;
            }
        }
        if !self.divided() || self.team.size() == 1 {
            return found.map_or(Ok(()), |(_, e)| Err(e));
        }
        let mine: Vec<f64> = match &found {
            Some((k, EngineError::NonFinite { id, .. })) => vec![*k as f64, f64::from_bits(*id)],
            _ => Vec::new(),
        };
        let all = self.team.all_gather(&mine);
        match (found, all.iter().position(|w| !w.is_empty())) {
            (_, None) => Ok(()),
            (Some((_, e)), Some(r)) if r == self.team.rank() => Err(e),
            (_, Some(r)) => Err(EngineError::NonFinite {
                id: all[r][1].to_bits(),
                phase: if all[r][0] == 0.0 { "gas".into() } else { format!("dust species {}", all[r][0] as usize - 1) },
                quantity: "a quantity (found on another rank)",
                step: self.step,
            }),
        }
    }

    /// Totals over every particle this process holds (with divided memory, inside
    /// [`Self::with_whole`] on rank 0: all of them), summed in the order of
    /// [`Team::ordered_sums`], which depends only on the particle data, never on the number of
    /// threads or ranks.
    pub fn totals(&self) -> Totals {
        let held: Vec<std::ops::Range<usize>> = self.phases().map(|p| 0..p.len()).collect();
        let layout = divided::SumLayout::local(&held.iter().map(|r| r.len()).collect::<Vec<_>>());
        self.totals_over(&held, &layout)
    }

    /// [`Self::totals`] over every rank's own particles (collective with divided memory): the
    /// same bits as the totals of the gathered whole state, without gathering it.
    pub fn totals_over_ranks(&self) -> Totals {
        let held: Vec<std::ops::Range<usize>> = (0..1 + self.dust.len()).map(|k| self.own_particles(k)).collect();
        let layout = self.sum_layout(&held.iter().map(|r| r.len()).collect::<Vec<_>>());
        self.totals_over(&held, &layout)
    }

    /// The totals of the particles `held[k]` of every phase `k`, laid out as `layout` says.
    fn totals_over(&self, held: &[std::ops::Range<usize>], layout: &divided::SumLayout) -> Totals {
        let pm = self.has_point_masses().then(|| self.point_masses());
        let column = self.column();
        let mut t = Totals { rho_max: 0.0, ..Default::default() };
        let (mut rho_sum, mut v2_sum, mut c_sum, mut gas_n) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for (k, own) in held.iter().enumerate() {
            let terms = |_, j| self.total_terms(k, own.start + j, pm.as_deref(), column);
            let s = self.team.ordered_sums(&layout.piece(k), terms);
            t.mass += s[0];
            for d in 0..3 {
                t.momentum[d] += s[1 + d];
                t.angular_momentum[d] += s[6 + d];
                t.com[d] += s[9 + d];
            }
            t.ekin += s[4];
            t.etherm += s[5];
            t.epot += s[12] + s[13];
            t.particles += s[17] as usize;
            if k == 0 {
                (rho_sum, v2_sum, c_sum, gas_n) = (s[14], s[15], s[16], s[17]);
                let rho_max = self.particles.rho[own.clone()].iter().fold(0.0f64, |a, &b| a.max(b));
                t.rho_max = if layout.shared() { self.max_over_ranks([rho_max])[0] } else { rho_max };
            } else {
                t.dust_mass.push(s[0]);
                t.dust_momentum.push([s[1], s[2], s[3]]);
            }
        }
        self.add_sink_totals(&mut t);
        if let Some(pm) = &pm {
            t.epot += self.sink_pair_energy(pm);
        }
        let n = gas_n.max(1.0);
        t.rho_mean = rho_sum / n;
        t.v_rms = (v2_sum / n).sqrt();
        t.c_s_mean = c_sum / n;
        for d in 0..3 {
            t.com[d] /= t.mass.max(1e-300);
        }
        t
    }

    /// Particle `i` of phase `k`'s terms of the totals: m, m v, ½ m v², its thermal energy,
    /// m x × v, m x, ½ m φ, its energy in the point masses' field (`pm`, with the external
    /// `column`), then for the gas ρ, v² and c_s, and a count.
    fn total_terms(
        &self,
        k: usize,
        i: usize,
        pm: Option<&[splitting::PointMass]>,
        column: Option<splitting::Column>,
    ) -> [f64; 18] {
        let (p, gas) = (self.phase(k), k == 0);
        let (m, v, x) = (p.m[i], p.v[i], p.x[i]);
        let (l, v2) = (cross(x, v), dot(v, v));
        let e_th = if gas { m * self.eos.thermal_energy(p.rho[i], p.u[i], x) } else { 0.0 };
        let phi = if self.gravity.is_some() { 0.5 * m * p.phi[i] } else { 0.0 };
        let e_pm = pm.map_or(0.0, |pm| Self::point_mass_energy_of(pm, column, &self.softening_table, x, m));
        let (rho, c) = match gas {
            true => (p.rho[i], self.sound_speed.get(i).copied().unwrap_or(0.0)),
            false => (0.0, 0.0),
        };
        let (mv, ml, mx) = (v.map(|c| m * c), l.map(|c| m * c), x.map(|c| m * c));
        let gas_v2 = if gas { v2 } else { 0.0 };
        [
            m,
            mv[0],
            mv[1],
            mv[2],
            0.5 * m * v2,
            e_th,
            ml[0],
            ml[1],
            ml[2],
            mx[0],
            mx[1],
            mx[2],
            phi,
            e_pm,
            rho,
            gas_v2,
            c,
            1.0,
        ]
    }

    /// Add the sinks' mass, kinetic energy, momentum, angular momentum (spins included) and
    /// mass moment to `t`.
    fn add_sink_totals(&self, t: &mut Totals) {
        let sk = &self.sinks;
        for s in 0..sk.len() {
            let m = sk.m[s];
            t.mass += m;
            t.sink_mass += m;
            t.ekin += 0.5 * m * dot(sk.v[s], sk.v[s]);
            let l = cross(sk.x[s], sk.v[s]);
            for d in 0..3 {
                t.momentum[d] += m * sk.v[s][d];
                t.angular_momentum[d] += m * l[d] + sk.spin[s][d];
                t.com[d] += m * sk.x[s][d];
            }
        }
    }

    /// Number of particles of all phases.
    pub fn active(&self) -> usize {
        self.particles.len() + self.dust.iter().map(|d| d.particles.len()).sum::<usize>()
    }

    /// Number of live (non-boundary) particles of all phases.
    /// With divided memory, over every rank's own particles (collective).
    pub fn live_count(&self) -> u64 {
        let own: u64 = (0..1 + self.dust.len())
            .map(|k| self.phase(k).fixed[self.own_particles(k)].iter().filter(|&&f| !f).count() as u64)
            .sum();
        self.sum_over_ranks(own as f64) as u64
    }

    /// Recompute density and forces without moving anything (used by benchmarks).
    pub fn recompute(&mut self) -> Result<(), EngineError> {
        self.derivatives(None)
    }
}
