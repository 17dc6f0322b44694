//! The engine: owns the particles, the tree and the parallel loops, and advances the system.
//!
//! Life of one step (PHYSICS.md §1.7; Phantom `step_leapfrog.f90`), kick–drift–kick leapfrog
//! written so that velocity-dependent forces (viscosity) see predicted velocities:
//!
//! 1. `x ← x + Δt (v + ½Δt a)`, predicted `v* = v + Δt a`, `u* = u + Δt du/dt` (one pass);
//! 2. rebuild the tree: Morton sort, permute particles, build nodes;
//! 3. density loop: h–ρ solve per particle over its leaf's candidates;
//! 4. ghost: pressure and sound speed from the EOS;
//! 5. force loop: acceleration, du/dt and signal speed from `(x, v*, u*)`;
//! 6. correct `v ← v* + ½Δt (a_new - a_old)` (= `v + ½Δt (a_old + a_new)`), same for u;
//!    while the correction exceeds `timestep.tolv` (relative to the largest |v|, |u|), take
//!    `v* = v` and redo 4–6 (Phantom's reversibility iteration): at convergence the energy
//!    error of velocity-dependent forces telescopes and stays O(Δt²);
//! 7. next Δt = min over particles of the Courant and force limits (or `dt_fixed`).
//!
//! Loops run with rayon over the tree's query groups (nodes of up to `sph.group_size` particles); each particle's result is computed by one task from
//! its leaf's candidate list in tree order, and every reduction is sequential, so results are
//! bit-for-bit independent of the number of threads. Individual block steps (a later issue)
//! will run the same loops over the active leaves only.

use crate::config::Config;
use crate::density::{solve_h, DensityError, DensityResult};
use crate::domain::Domain;
use crate::eos::Eos;
use crate::hydro::{force_sums, HydroParams, HydroSums, HydroView};
use crate::kernel::Kernel;
use crate::particles::Particles;
use crate::setups::InitialConditions;
use crate::timestep::{courant_dt, force_dt};
use crate::tree::{bounding_box, morton_sort, Candidates, Reach, Tree};
use crate::vec3::{cross, dot, Vec3};
use rayon::prelude::*;
use std::fmt;
use std::time::{Duration, Instant};

/// An error that stops a run.
#[derive(Clone, Debug, PartialEq)]
pub enum EngineError {
    /// A NaN or infinity appeared.
    NonFinite {
        /// Particle id.
        id: u64,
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
        /// The largest h allowed (half the smallest periodic box side / kernel support).
        h_limit: f64,
    },
}

impl fmt::Display for EngineError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EngineError::NonFinite { id, quantity, step } => {
                write!(f, "non-finite {quantity} of particle {id} at step {step}")
            }
            EngineError::SmoothingLength { id, h, h_limit } => write!(
                f,
                "particle {id} needs h = {h:.4e} but at most {h_limit:.4e} is allowed (too few neighbours, or the periodic box is smaller than two kernel radii)"
            ),
        }
    }
}

impl std::error::Error for EngineError {}

/// Wall time spent in each loop since the last reset.
#[derive(Clone, Copy, Debug, Default)]
pub struct LoopTimings {
    /// Tree build (sort, permute, nodes).
    pub tree: Duration,
    /// Density loop.
    pub density: Duration,
    /// Force loop.
    pub force: Duration,
    /// Number of force evaluations timed.
    pub evaluations: u64,
}

/// Conserved and monitored totals.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Totals {
    /// Kinetic energy [energy].
    pub ekin: f64,
    /// Thermal energy [energy].
    pub etherm: f64,
    /// Linear momentum [mass length/time].
    pub momentum: Vec3,
    /// Angular momentum about the origin [mass length²/time].
    pub angular_momentum: Vec3,
    /// Maximum density.
    pub rho_max: f64,
    /// Mean density.
    pub rho_mean: f64,
    /// rms velocity.
    pub v_rms: f64,
    /// Centre of mass.
    pub com: Vec3,
    /// Total mass.
    pub mass: f64,
}

/// The simulation state: configuration, particles, box, tree and time.
pub struct Simulation {
    /// The resolved configuration.
    pub cfg: Config,
    /// Gas particles (in tree order).
    pub particles: Particles,
    /// The box.
    pub domain: Domain,
    /// Equation of state.
    pub eos: Eos,
    /// Force-loop parameters.
    pub hydro: HydroParams,
    /// Current time.
    pub t: f64,
    /// Steps taken.
    pub step: u64,
    /// The time step the criteria allow next.
    pub dt_next: f64,
    /// Loop timings.
    pub timings: LoopTimings,
    /// Pressure of each particle at the last force evaluation.
    pub pressure: Vec<f64>,
    /// Sound speed of each particle at the last force evaluation.
    pub sound_speed: Vec<f64>,
    /// Largest relative change of v (or u) made by the last corrector (PHYSICS.md §1.7 step 5).
    pub correction_error: f64,
    /// Force re-evaluations made for `tolv` so far.
    pub reevaluations: u64,
    tree: Tree,
}

/// Headroom of the density search radius over the leaf's largest h from the last step.
const H_SEARCH_MARGIN: f64 = 1.05;

/// A group's candidates in struct-of-arrays form, for a vectorisable distance pass per particle
/// followed by a branch-free compaction (most candidates of a group are not neighbours of a
/// given particle, so this pass dominates the cost when written as a branchy loop).
#[derive(Default)]
struct CandidateSoa {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    h2: Vec<f64>,
    m: Vec<f64>,
    r2: Vec<f64>,
    selected: Vec<u32>,
}

impl CandidateSoa {
    fn load(&mut self, cand: &Candidates, h: &[f64], m: &[f64]) {
        self.x.clear();
        self.y.clear();
        self.z.clear();
        self.h2.clear();
        self.m.clear();
        for (&b, p) in cand.idx.iter().zip(&cand.pos) {
            self.x.push(p[0]);
            self.y.push(p[1]);
            self.z.push(p[2]);
            self.h2.push(h[b as usize] * h[b as usize]);
            self.m.push(m[b as usize]);
        }
        let n = cand.idx.len();
        self.r2.resize(n, 0.0);
        self.selected.resize(n, 0);
    }

    /// Indices (into the candidates) with `r² < r2_max` or `r² < scale_b h_b²`; returns how many
    /// were written to `selected`, in candidate order.
    #[inline]
    fn select(&mut self, xa: Vec3, r2_max: f64, scale_b: f64) -> usize {
        let n = self.x.len();
        let (x, y, z, h2, r2) = (&self.x[..n], &self.y[..n], &self.z[..n], &self.h2[..n], &mut self.r2[..n]);
        for j in 0..n {
            let (dx, dy, dz) = (xa[0] - x[j], xa[1] - y[j], xa[2] - z[j]);
            let d2 = dx * dx + dy * dy + dz * dz;
            // a value that passes the r2_max test exactly when either condition holds
            r2[j] = if d2 < scale_b * h2[j] { 0.0 } else { d2 };
        }
        let mut count = 0;
        for j in 0..n {
            self.selected[count] = j as u32;
            count += usize::from(r2[j] < r2_max);
        }
        count
    }
}

/// Split `s` into the consecutive pieces that the tree's query groups own.
fn split_by_groups<'a, T>(mut s: &'a mut [T], tree: &Tree) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(tree.groups.len());
    for &l in &tree.groups {
        let node = &tree.nodes[l as usize];
        let (head, tail) = s.split_at_mut((node.end - node.start) as usize);
        out.push(head);
        s = tail;
    }
    out
}

impl Simulation {
    /// Set up from initial conditions and compute the forces at t = 0.
    pub fn new(cfg: Config, ic: InitialConditions) -> Result<Self, EngineError> {
        let n = ic.particles.len();
        let mut sim = Simulation {
            eos: cfg.eos(),
            hydro: cfg.hydro_params(),
            cfg,
            particles: ic.particles,
            domain: ic.domain,
            t: 0.0,
            step: 0,
            dt_next: 0.0,
            timings: LoopTimings::default(),
            pressure: vec![0.0; n],
            sound_speed: vec![0.0; n],
            correction_error: 0.0,
            reevaluations: 0,
            tree: Tree::default(),
        };
        sim.particles.x = sim.particles.x.iter().map(|&x| sim.domain.wrap(x)).collect();
        sim.derivatives(None)?;
        Ok(sim)
    }

    /// The largest h the neighbour search allows.
    fn h_limit(&self) -> f64 {
        let support = self.cfg.sph.kernel.support();
        let periodic = self.domain.min_periodic_size();
        if periodic.is_finite() {
            0.5 * periodic / support * (1.0 - 1e-12)
        } else {
            let (lo, hi) = bounding_box(&self.particles.x);
            let diag = ((0..3).map(|d| (hi[d] - lo[d]).powi(2)).sum::<f64>()).sqrt();
            10.0 * diag.max(1e-300) / support
        }
    }

    /// Advance by one step of length `dt` (step 1–7 of the module doc).
    pub fn step(&mut self, dt: f64) -> Result<(), EngineError> {
        self.check_finite()?;
        let evolve_u = self.eos.evolves_u();
        let domain = self.domain;
        let p = &mut self.particles;
        (&mut p.x, &mut p.v, &p.a, &p.fixed).into_par_iter().for_each(|(x, v, a, &fixed)| {
            if !fixed {
                for d in 0..3 {
                    x[d] += dt * (v[d] + 0.5 * dt * a[d]);
                    v[d] += dt * a[d];
                }
                *x = domain.wrap(*x);
            }
        });
        if evolve_u {
            (&mut p.u, &p.du_dt, &p.fixed).into_par_iter().for_each(|(u, du, &fixed)| {
                if !fixed {
                    *u += dt * du;
                }
            });
        }
        self.check_finite()?;
        self.derivatives(Some(dt))?;
        // step 5: re-evaluate the forces with v* = v until the prediction error is below tolv
        for _ in 0..self.cfg.timestep.max_iterations {
            if self.correction_error <= self.cfg.timestep.tolv {
                break;
            }
            self.forces(Some(dt));
            self.reevaluations += 1;
        }
        self.t += dt;
        self.step += 1;
        self.check_finite()
    }

    /// Rebuild the tree and compute densities and forces. With `Some(dt)` the velocities and
    /// energies are corrected from the predicted values (step 6).
    fn derivatives(&mut self, correct: Option<f64>) -> Result<(), EngineError> {
        let t0 = Instant::now();
        self.rebuild_tree();
        let t1 = Instant::now();
        crate::with_kernel!(self.cfg.sph.kernel, K => self.density_loop::<K>())?;
        self.timings.tree += t1 - t0;
        self.timings.density += t1.elapsed();
        self.timings.evaluations += 1;
        self.forces(correct);
        Ok(())
    }

    /// Steps 4–7 at fixed positions and densities.
    fn forces(&mut self, correct: Option<f64>) {
        let t0 = Instant::now();
        self.prepare_forces();
        let sums = crate::with_kernel!(self.cfg.sph.kernel, K => self.force_loop::<K>());
        self.timings.force += t0.elapsed();
        self.apply_forces(&sums, correct);
    }

    /// Morton-sort the particles and build the tree over them.
    fn rebuild_tree(&mut self) {
        let (order, keys) = morton_sort(&self.particles.x);
        self.particles.permute(&order);
        let p = &self.particles;
        self.tree = Tree::build_with_keys(&keys, &p.x, &p.h, &p.m, self.cfg.sph.bucket_size, self.cfg.sph.group_size);
    }

    /// Density loop: h, ρ, Ω of every particle.
    fn density_loop<K: Kernel>(&mut self) -> Result<(), EngineError> {
        let n = self.particles.len();
        let h_limit = self.h_limit();
        let (hfact, tolh) = (self.cfg.sph.hfact, self.cfg.sph.tolh);
        let mut out = vec![DensityResult { h: 0.0, rho: 0.0, omega: 1.0, neighbours: 0 }; n];
        let p = &self.particles;
        let (tree, domain) = (&self.tree, &self.domain);
        let chunks = split_by_groups(&mut out, tree);
        let failures: Vec<EngineError> = tree
            .groups
            .par_iter()
            .zip(chunks)
            .map_init(
                || (Candidates::default(), CandidateSoa::default(), Vec::<Vec3>::new(), Vec::<f64>::new()),
                |(cand, soa, pos, masses), (&leaf, chunk)| {
                    let node = tree.nodes[leaf as usize];
                    // headroom: h changes little per step, so one walk usually suffices
                    let mut h_search = (H_SEARCH_MARGIN * node.h_max).min(h_limit);
                    loop {
                        let r_search = K::SUPPORT * h_search;
                        tree.candidates(leaf as usize, r_search, Reach::Gather, &p.x, &p.h, domain, cand);
                        soa.load(cand, &p.h, &p.m);
                        let mut need: Option<(u64, f64)> = None;
                        for (k, a) in (node.start as usize..node.end as usize).enumerate() {
                            // this particle's neighbours within the search radius, gathered once
                            // for all Newton-Raphson iterations
                            let n = soa.select(p.x[a], r_search * r_search, 0.0);
                            pos.clear();
                            masses.clear();
                            for &j in &soa.selected[..n] {
                                pos.push(cand.pos[j as usize]);
                                masses.push(soa.m[j as usize]);
                            }
                            match solve_h::<K>(p.x[a], p.m[a], p.h[a], hfact, tolh, h_search, pos, masses) {
                                Ok(r) => chunk[k] = r,
                                Err(DensityError::NeedsLargerSearch(h)) => {
                                    if need.is_none_or(|(_, hn)| h > hn) {
                                        need = Some((p.id[a], h));
                                    }
                                }
                            }
                        }
                        match need {
                            None => return None,
                            Some((id, h)) if h_search >= h_limit => {
                                return Some(EngineError::SmoothingLength { id, h, h_limit })
                            }
                            Some((_, h)) => h_search = (1.1 * h).min(h_limit),
                        }
                    }
                },
            )
            .flatten()
            .collect();
        if let Some(e) = failures.into_iter().next() {
            return Err(e);
        }
        let p = &mut self.particles;
        for (i, r) in out.iter().enumerate() {
            p.h[i] = r.h;
            p.rho[i] = r.rho;
            p.omega[i] = r.omega;
        }
        // the tree's h_max must bound the new h for the force search
        self.tree.refresh_h_max(&p.h);
        Ok(())
    }

    /// The ghost stage: pressure and sound speed of every particle.
    fn prepare_forces(&mut self) {
        let eos = self.eos;
        let p = &self.particles;
        let (pr, cs): (Vec<f64>, Vec<f64>) =
            (0..p.len()).into_par_iter().map(|i| eos.pressure_sound_speed(p.rho[i], p.u[i], p.x[i])).unzip();
        self.pressure = pr;
        self.sound_speed = cs;
    }

    /// Force loop: acceleration, du/dt and signal speed of every particle.
    fn force_loop<K: Kernel>(&self) -> Vec<HydroSums> {
        let p = &self.particles;
        let views: Vec<HydroView> = (0..p.len())
            .into_par_iter()
            .map(|i| {
                HydroView::new(
                    p.x[i],
                    p.v[i],
                    p.m[i],
                    p.h[i],
                    p.rho[i],
                    p.omega[i],
                    self.pressure[i],
                    self.sound_speed[i],
                    p.u[i],
                )
            })
            .collect();
        let mut out = vec![HydroSums::default(); p.len()];
        let (tree, domain, prm) = (&self.tree, &self.domain, &self.hydro);
        let chunks = split_by_groups(&mut out, tree);
        tree.groups.par_iter().zip(chunks).for_each_init(
            || (Candidates::default(), CandidateSoa::default(), Vec::<HydroView>::new()),
            |(cand, soa, nb), (&leaf, chunk)| {
                let node = tree.nodes[leaf as usize];
                let reach = Reach::Symmetric { support: K::SUPPORT };
                tree.candidates(leaf as usize, K::SUPPORT * node.h_max, reach, &p.x, &p.h, domain, cand);
                soa.load(cand, &p.h, &p.m);
                // the group's candidates, gathered once into a contiguous buffer
                nb.clear();
                nb.extend(cand.idx.iter().zip(&cand.pos).map(|(&b, &x)| HydroView { x, ..views[b as usize] }));
                let support2 = K::SUPPORT * K::SUPPORT;
                for (k, a) in (node.start as usize..node.end as usize).enumerate() {
                    // this particle's interacting neighbours: r < R max(h_a, h_b)
                    let n = soa.select(p.x[a], support2 * p.h[a] * p.h[a], support2);
                    let neighbours = soa.selected[..n].iter().map(|&j| &nb[j as usize]);
                    chunk[k] = force_sums::<K>(&views[a], neighbours, prm);
                }
            },
        );
        out
    }

    /// Store the new derivatives, correct predicted v and u, and find the next time step.
    fn apply_forces(&mut self, sums: &[HydroSums], correct: Option<f64>) {
        let evolve_u = self.eos.evolves_u();
        let tcfg = &self.cfg.timestep;
        let alpha = self.cfg.viscosity.alpha;
        let p = &mut self.particles;
        let mut dt_min = f64::INFINITY;
        let (mut dv_max, mut v_max, mut du_max, mut u_max) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for i in 0..p.len() {
            if p.fixed[i] {
                p.a[i] = [0.0; 3];
                p.du_dt[i] = 0.0;
                continue;
            }
            let s = &sums[i];
            if let Some(dt) = correct {
                let mut dv2 = 0.0;
                for d in 0..3 {
                    let dv = 0.5 * dt * (s.a[d] - p.a[i][d]);
                    p.v[i][d] += dv;
                    dv2 += dv * dv;
                }
                dv_max = dv_max.max(dv2.sqrt());
                v_max = v_max.max(dot(p.v[i], p.v[i]).sqrt());
                if evolve_u {
                    let du = 0.5 * dt * (s.du_dt - p.du_dt[i]);
                    p.u[i] += du;
                    du_max = du_max.max(du.abs());
                    u_max = u_max.max(p.u[i].abs());
                }
            }
            p.a[i] = s.a;
            p.du_dt[i] = if evolve_u { s.du_dt } else { 0.0 };
            let dt_c = courant_dt(p.h[i], self.sound_speed[i], s.v_sig_max, alpha, tcfg.C_cour);
            let dt_f = force_dt(p.h[i], s.a, tcfg.C_force);
            dt_min = dt_min.min(dt_c).min(dt_f);
        }
        self.dt_next = tcfg.dt_fixed.unwrap_or(dt_min);
        let rel = |d: f64, scale: f64| if scale > 0.0 { d / scale } else { 0.0 };
        self.correction_error = rel(dv_max, v_max).max(rel(du_max, u_max));
    }

    /// Stop with the first particle (in id order) holding a NaN or infinity.
    pub fn check_finite(&self) -> Result<(), EngineError> {
        let p = &self.particles;
        let bad3 = |v: &Vec3| !(v[0].is_finite() && v[1].is_finite() && v[2].is_finite());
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
            return Err(EngineError::NonFinite { id: p.id[i], quantity, step: self.step });
        }
        Ok(())
    }

    /// Totals over all particles, summed sequentially in id order (thread-count independent).
    pub fn totals(&self) -> Totals {
        let p = &self.particles;
        let mut t = Totals { rho_max: 0.0, ..Default::default() };
        let mut v2 = 0.0;
        for i in p.order_by_id() {
            let m = p.m[i];
            t.mass += m;
            t.ekin += 0.5 * m * dot(p.v[i], p.v[i]);
            t.etherm += m * self.eos.thermal_energy(p.rho[i], p.u[i], p.x[i]);
            let l = cross(p.x[i], p.v[i]);
            for d in 0..3 {
                t.momentum[d] += m * p.v[i][d];
                t.angular_momentum[d] += m * l[d];
                t.com[d] += m * p.x[i][d];
            }
            t.rho_max = t.rho_max.max(p.rho[i]);
            t.rho_mean += p.rho[i];
            v2 += dot(p.v[i], p.v[i]);
        }
        let n = p.len().max(1) as f64;
        t.rho_mean /= n;
        t.v_rms = (v2 / n).sqrt();
        for d in 0..3 {
            t.com[d] /= t.mass.max(1e-300);
        }
        t
    }

    /// Number of particle updates per force evaluation (all particles are active for now).
    pub fn active(&self) -> usize {
        self.particles.len()
    }

    /// Recompute density and forces without moving anything (used by benchmarks).
    pub fn recompute(&mut self) -> Result<(), EngineError> {
        self.derivatives(None)
    }
}
