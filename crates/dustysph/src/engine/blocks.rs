//! Individual block time steps (PHYSICS.md §1.7; Aarseth 1985; Saitoh & Makino 2009; Phantom
//! `step_leapfrog.f90` with `IND_TIMESTEPS`).
//!
//! A block of length Δ (all particles synchronised at both ends: outputs land on block ends)
//! is divided into `2^max_bins` ticks. Particle `i` sits in bin `b_i`, step `Δ/2^b_i`, the
//! largest power-of-two fraction of Δ below its criteria. Its step `[t0, t1]` is kick–drift–kick:
//! `v += ½Δt_i a` at t0; every particle drifts (with the point masses' substeps) from one step
//! end to the next; at t1 the particles ending a step ("active") get new densities and forces,
//! computed with every neighbour's velocity predicted to the present,
//! `v* = v + (t - (t0 + t1)/2) a` (for the active ones this is `v + ½Δt_i a`), then the closing
//! kick `v += ½Δt_i a_new` (Phantom's `tolv` iteration included) and, with implicit drag, a
//! backward-Euler drag step over their own Δt_i with the other particles' velocities held at
//! their predicted values. A particle may move to a shorter bin at the end of any step and to
//! a longer one (one bin at a time) only where that bin is synchronised.
//!
//! Limiter (Saitoh & Makino 2009): an active particle takes at least the largest bin of its
//! neighbours minus one, and wakes every inactive neighbour more than one bin longer than
//! itself: the neighbour's step is cut to end at the next tick of the bin `b_a - 1`, and its
//! opening kick is reduced to the shortened step, so that its kick–drift–kick stays
//! consistent. Only active particles are recomputed (densities, hydro, drag, self-gravity
//! targets); the tree is rebuilt at every step end, since every particle has moved.

use super::loops::{limiter_bins, neighbour_bins, refresh_limiter_bins, Bins};
use super::{per_phase, EngineError, Simulation, PARTICLES_PER_TASK};
use crate::config::DragIntegration;
use crate::vec3::Vec3;
use rayon::prelude::*;

/// Velocities and internal energies at the last kick of every phase (gas first).
struct KickState {
    v: Vec<Vec<Vec3>>,
    u: Vec<f64>,
}

/// The bin whose step `block / 2^bin` is the longest not above `dt`, within `0..=max_bins`.
fn bin_for(dt: f64, block: f64, max_bins: u32) -> u8 {
    if dt.is_nan() || dt >= block {
        return 0;
    }
    let mut b = (block / dt).log2().ceil().max(0.0) as u32;
    // guard against rounding of the logarithm
    while b > 0 && block / 2f64.powi(b as i32 - 1) <= dt {
        b -= 1;
    }
    while block / 2f64.powi(b as i32) > dt && b < max_bins {
        b += 1;
    }
    b.min(max_bins) as u8
}

/// Step ends refit rather than rebuild the trees for at most this many in a row.
const MAX_REFITS: u32 = 8;

/// A step end with at least 1/`REBUILD_ACTIVE_FRACTION` of the particles active rebuilds the trees.
const REBUILD_ACTIVE_FRACTION: usize = 8;

impl Simulation {
    /// Step length in ticks of bin `b`.
    fn ticks_of(&self, b: u8) -> u64 {
        1u64 << (self.cfg.timestep.max_bins as u32 - b as u32)
    }

    /// The block length the particles' criteria allow next: the longest particle step, but at
    /// most `2^max_bins` times the shortest and at most `timestep.dt_max`.
    pub(super) fn next_block_length(&self) -> f64 {
        let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
        for p in self.phases() {
            for i in 0..p.len() {
                if !p.fixed[i] {
                    lo = lo.min(p.dt_want[i]);
                    hi = hi.max(p.dt_want[i]);
                }
            }
        }
        // with divided memory, over every rank's particles
        let ([lo], [hi]) = (self.min_over_ranks([lo]), self.max_over_ranks([hi]));
        let span = 2f64.powi(self.cfg.timestep.max_bins as i32);
        let block = if hi > 0.0 { hi.min(lo * span) } else { lo };
        block.min(self.cfg.timestep.dt_max.unwrap_or(f64::INFINITY))
    }

    /// Bins of every live particle for a block of length `dt`, with the limiter applied until
    /// no neighbour pair differs by more than one bin; every step starts at tick 0.
    fn assign_bins(&mut self, dt: f64) {
        let nb = self.cfg.timestep.max_bins as u32;
        for p in self.phases_mut() {
            for i in 0..p.len() {
                p.bin[i] = bin_for(p.dt_want[i], dt, nb);
                p.active[i] = !p.fixed[i];
            }
        }
        for _ in 0..=nb {
            if !self.apply_limiter(None) {
                break;
            }
        }
        let steps: Vec<Vec<[u64; 2]>> =
            self.phases().map(|p| p.bin.iter().map(|&b| [0, self.ticks_of(b)]).collect()).collect();
        for (p, s) in self.phases_mut().zip(steps) {
            p.step_ticks = s;
        }
    }

    /// Raise every active particle's bin to its neighbours' largest minus one, over its own
    /// phase and, with drag, over its drag partners in the other phase (Phantom's rule: at most
    /// twice any neighbour's step; the explicit drag limit 0.9 t_s already binds both members of
    /// a stiff pair, so dust need not take its gas partners' Courant steps, which cost a third
    /// of the disc's first 20 yr of updates); with `wake = Some((tick, τ))` also wake
    /// the inactive neighbours more than one bin longer than it (Saitoh & Makino 2009): cut
    /// their step to end at the next tick of the required bin and reduce their opening kick to
    /// match. Returns whether an active particle's bin changed.
    fn apply_limiter(&mut self, wake: Option<(u64, f64)>) -> bool {
        let domain = self.domain;
        let kernel = self.cfg.sph.kernel;
        let team = self.team.clone();
        let n_phases = 1 + self.dust.len();
        // the limiter's bins per node of every phase, kept up to date as its bins change
        let mut nodes: Vec<Vec<Bins>> =
            per_phase(&team, (0..n_phases).collect(), |k| limiter_bins(self.phase(k), self.phase_tree(k)));
        let bins = |sim: &Simulation, nodes: &[Vec<Bins>], (t, s): (usize, usize)| {
            let (tp, tt) = (sim.phase(t), sim.phase_tree(t));
            let (sp, st) = (sim.phase(s), sim.phase_tree(s));
            crate::with_kernel!(kernel, K => neighbour_bins::<K>(tp, tt, sp, st, &nodes[s], &domain, 1, &team))
        };
        let cross: Vec<(usize, usize)> = match self.has_drag() {
            true => (1..n_phases).flat_map(|k| [(0, k), (k, 0)]).collect(),
            false => Vec::new(),
        };
        // within each phase first: these read and change only their own phase, so they are
        // found together; then gas with each species and back, each after the one before
        let own: Vec<(usize, usize)> = (0..n_phases).map(|k| (k, k)).collect();
        let found = per_phase(&team, own.clone(), |ts| bins(self, &nodes, ts));
        let mut changed = false;
        for ((t, s), (limited, wakes)) in own.into_iter().zip(found) {
            changed |= self.limit_and_wake(t, s, limited, wakes, wake, (!cross.is_empty()).then_some(&mut nodes));
        }
        let last = cross.len().saturating_sub(1);
        for (n, (t, s)) in cross.iter().copied().enumerate() {
            let (limited, wakes) = bins(self, &nodes, (t, s));
            changed |= self.limit_and_wake(t, s, limited, wakes, wake, (n < last).then_some(&mut nodes));
        }
        // with divided memory, on any rank
        if self.divided() {
            return self.any_over_ranks(changed);
        }
        changed
    }

    /// Give phase `t` the bins `limited`, and with `wake = Some((tick, τ))` wake the particles
    /// `wakes` of phase `s` to their new bins, as [`Self::apply_limiter`] describes; with
    /// `nodes`, refresh the limiter's bins per node of both phases. Returns whether a bin of `t`
    /// changed.
    fn limit_and_wake(
        &mut self,
        t: usize,
        s: usize,
        limited: Vec<u8>,
        wakes: Vec<(u32, u8)>,
        wake: Option<(u64, f64)>,
        nodes: Option<&mut Vec<Vec<Bins>>>,
    ) -> bool {
        let evolve_u = self.eos.evolves_u();
        let tp = self.phase_mut(t);
        let raised: Vec<usize> = (0..limited.len()).filter(|&i| limited[i] != tp.bin[i]).collect();
        let changed = !raised.is_empty();
        tp.bin = limited;
        let mut woken = Vec::new();
        if let Some((tick, tau)) = wake {
            let ticks_of: Vec<u64> = (0..=self.cfg.timestep.max_bins as u8).map(|b| self.ticks_of(b)).collect();
            let mut required: Vec<(usize, u8)> = wakes.into_iter().map(|(j, b)| (j as usize, b)).collect();
            required.sort_unstable();
            let p = self.phase_mut(s);
            for (j, b) in required {
                if b <= p.bin[j] {
                    continue;
                }
                woken.push(j);
                let [t0, t1] = p.step_ticks[j];
                let len = ticks_of[b as usize];
                let t_new = (tick / len + 1) * len;
                p.bin[j] = b;
                if t_new >= t1 {
                    continue;
                }
                // the opening kick was ½ (t1 - t0) τ a; the step is now (t_new - t0) τ
                let cut = 0.5 * (t1 - t_new) as f64 * tau;
                for d in 0..3 {
                    p.v[j][d] -= cut * p.a[j][d];
                }
                if evolve_u && s == 0 {
                    p.u[j] -= cut * p.du_dt[j];
                }
                p.step_ticks[j] = [t0, t_new];
            }
        }
        if let Some(nodes) = nodes {
            let mut moved = [(t, raised), (s, woken)];
            if t == s {
                let woken = std::mem::take(&mut moved[1].1);
                moved[0].1.extend(woken);
                moved[0].1.sort_unstable();
                moved[0].1.dedup();
            }
            for (k, moved) in moved {
                refresh_limiter_bins(self.phase(k), self.phase_tree(k), &mut nodes[k], &moved);
            }
        }
        changed
    }

    /// The earliest step end of any live particle.
    fn next_step_end(&self, ticks: u64) -> u64 {
        let mut next = ticks;
        for p in self.phases() {
            for i in 0..p.len() {
                if !p.fixed[i] {
                    next = next.min(p.step_ticks[i][1]);
                }
            }
        }
        // with divided memory, over every rank's particles (ticks below 2^53: exact)
        self.min_over_ranks([next as f64])[0] as u64
    }

    /// Opening kick `v += ½Δt_i a` (and u) of the active live particles.
    fn open_steps(&mut self, tau: f64) {
        let evolve_u = self.eos.evolves_u();
        for (k, p) in self.phases_mut().enumerate() {
            for i in 0..p.len() {
                if p.active[i] && !p.fixed[i] {
                    let [t0, t1] = p.step_ticks[i];
                    let half = 0.5 * (t1 - t0) as f64 * tau;
                    for d in 0..3 {
                        p.v[i][d] += half * p.a[i][d];
                    }
                    if evolve_u && k == 0 {
                        p.u[i] += half * p.du_dt[i];
                    }
                }
            }
        }
    }

    /// Save the kicked state and replace it by the prediction at `tick`:
    /// `v* = v + (tick - (t0 + t1)/2) τ a`.
    fn predict(&mut self, tick: u64, tau: f64) -> KickState {
        let evolve_u = self.eos.evolves_u();
        let saved = KickState { v: self.velocity_field(), u: self.particles.u.clone() };
        let lead = |ticks: &[u64; 2]| (tick as f64 - 0.5 * (ticks[0] + ticks[1]) as f64) * tau;
        for (k, p) in self.phases_mut().enumerate() {
            (&mut p.v, &p.a, &p.step_ticks, &p.fixed).into_par_iter().with_min_len(PARTICLES_PER_TASK).for_each(
                |(v, a, ticks, &fixed)| {
                    if !fixed {
                        let lead = lead(ticks);
                        for d in 0..3 {
                            v[d] += lead * a[d];
                        }
                    }
                },
            );
            if evolve_u && k == 0 {
                (&mut p.u, &p.du_dt, &p.step_ticks, &p.fixed)
                    .into_par_iter()
                    .with_min_len(PARTICLES_PER_TASK)
                    .for_each(|(u, du, ticks, &fixed)| {
                        if !fixed {
                            *u += lead(ticks) * du;
                        }
                    });
            }
        }
        saved
    }

    /// [`Self::predict`], then densities and forces; with divided memory a halo found too short
    /// after the density loop is widened and the step end starts again from the kicked state.
    fn predict_and_evaluate(&mut self, tick: u64, tau: f64) -> Result<KickState, EngineError> {
        loop {
            let saved = self.predict(tick, tau);
            match self.evaluate(None) {
                Err(EngineError::HaloShort) => {
                    for (k, p) in self.phases_mut().enumerate() {
                        p.v.copy_from_slice(&saved.v[k]);
                        if k == 0 {
                            p.u.copy_from_slice(&saved.u);
                        }
                    }
                    let before = self.pending_widen.take().expect("the h of the short halo");
                    self.widen_halo(before);
                }
                r => return r.map(|()| saved),
            }
        }
    }

    /// Closing kick of the active particles from the saved state with their new derivatives,
    /// `v = v_kick + ½Δt_i a_new`; returns the largest relative change from the prediction
    /// (for tolv). Inactive particles are not touched.
    fn close_steps(&mut self, saved: &KickState, tau: f64) -> f64 {
        let evolve_u = self.eos.evolves_u();
        let half = |ticks: &[u64; 2]| 0.5 * (ticks[1] - ticks[0]) as f64 * tau;
        let larger = |x: (f64, f64), y: (f64, f64)| (x.0.max(y.0), x.1.max(y.1));
        let (mut dv_max, mut v_max, mut du_max, mut u_max) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for (k, p) in self.phases_mut().enumerate() {
            // (largest change from the prediction, largest new value): maxima, in any order
            let (dv, v) = (&mut p.v, &saved.v[k], &p.a, &p.step_ticks, &p.active, &p.fixed)
                .into_par_iter()
                .with_min_len(PARTICLES_PER_TASK)
                .map(|(v, v_kick, a, ticks, &active, &fixed)| {
                    if !active || fixed {
                        return (0.0, 0.0);
                    }
                    let half = half(ticks);
                    let mut dv2 = 0.0;
                    for d in 0..3 {
                        let new = v_kick[d] + half * a[d];
                        dv2 += (new - v[d]).powi(2);
                        v[d] = new;
                    }
                    (dv2.sqrt(), crate::vec3::norm(*v))
                })
                .reduce(|| (0.0, 0.0), larger);
            (dv_max, v_max) = larger((dv_max, v_max), (dv, v));
            if evolve_u && k == 0 {
                let (du, u) = (&mut p.u, &saved.u, &p.du_dt, &p.step_ticks, &p.active, &p.fixed)
                    .into_par_iter()
                    .with_min_len(PARTICLES_PER_TASK)
                    .map(|(u, u_kick, du_dt, ticks, &active, &fixed)| {
                        if !active || fixed {
                            return (0.0, 0.0);
                        }
                        let new = u_kick + half(ticks) * du_dt;
                        let change = (new - *u).abs();
                        *u = new;
                        (change, new.abs())
                    })
                    .reduce(|| (0.0, 0.0), larger);
                (du_max, u_max) = larger((du_max, u_max), (du, u));
            }
        }
        v_max = self.sound_speed.iter().fold(v_max, |m, &c| m.max(c));
        // with divided memory, over every rank's particles (maxima: exact)
        let [dv_max, v_max, du_max, u_max] = self.max_over_ranks([dv_max, v_max, du_max, u_max]);
        let rel = |d: f64, s: f64| if s > 0.0 { d / s } else { 0.0 };
        rel(dv_max, v_max).max(rel(du_max, u_max))
    }

    /// Put the saved kicked state back on the inactive particles.
    /// (With `velocities` false only the internal energies.)
    fn restore_inactive(&mut self, saved: &KickState, velocities: bool) {
        for (k, p) in self.phases_mut().enumerate() {
            let keep = |active: bool, fixed: bool| !active && !fixed;
            if velocities {
                (&mut p.v, &saved.v[k], &p.active, &p.fixed).into_par_iter().with_min_len(PARTICLES_PER_TASK).for_each(
                    |(v, v_saved, &active, &fixed)| {
                        if keep(active, fixed) {
                            *v = *v_saved;
                        }
                    },
                );
            }
            if k == 0 {
                (&mut p.u, &saved.u, &p.active, &p.fixed).into_par_iter().with_min_len(PARTICLES_PER_TASK).for_each(
                    |(u, u_saved, &active, &fixed)| {
                        if keep(active, fixed) {
                            *u = *u_saved;
                        }
                    },
                );
            }
        }
    }

    /// New bins and steps of the active particles at `tick` (shorter at once, longer by one
    /// bin where synchronised), the limiter, and the wake-up of their neighbours.
    fn rebin_active(&mut self, tick: u64, block: f64, tau: f64) {
        let nb = self.cfg.timestep.max_bins as u32;
        let ticks_of: Vec<u64> = (0..=nb as u8).map(|b| self.ticks_of(b)).collect();
        for p in self.phases_mut() {
            for i in 0..p.len() {
                if !p.active[i] || p.fixed[i] {
                    continue;
                }
                let want = bin_for(p.dt_want[i], block, nb);
                let b = p.bin[i];
                if want > b {
                    p.bin[i] = want;
                } else if want < b && tick.is_multiple_of(ticks_of[b as usize - 1]) {
                    p.bin[i] = b - 1;
                }
            }
        }
        self.apply_limiter(Some((tick, tau)));
        for p in self.phases_mut() {
            for i in 0..p.len() {
                if p.active[i] && !p.fixed[i] {
                    p.step_ticks[i] = [tick, tick + ticks_of[p.bin[i] as usize]];
                }
            }
        }
    }

    /// Sort and rebuild the trees at the end of a block, when many particles are active (the
    /// sort pays for itself in their loops) or after `MAX_REFITS` step ends; otherwise refit
    /// them to the drifted particles. Either way the trees are exact; the rule depends only on
    /// the state, so results stay independent of the thread count, and a checkpoint (written
    /// between blocks) always follows a build.
    ///
    /// With divided memory the counts are every rank's own particles; between sorts each rank
    /// keeps its own particles in their order and exchanges the halo of the step end's active
    /// particles (`engine/divided.rs`).
    fn update_trees(&mut self, block_end: bool, n_active: usize) {
        let own: usize = (0..1 + self.dust.len()).map(|k| self.own_particles(k).len()).sum();
        let (n, n_active) = (self.sum_over_ranks(own as f64) as usize, self.sum_over_ranks(n_active as f64) as usize);
        let rebuild = block_end || n_active * REBUILD_ACTIVE_FRACTION >= n || self.refits_since_build >= MAX_REFITS;
        if rebuild {
            self.rebuild_trees();
        } else if self.divided() {
            // the halo of this step end's active particles (a disc's inner orbits cross several
            // h per step: a halo kept from the last sort would rarely still cover them)
            let t0 = std::time::Instant::now();
            self.rebuild_divided(false);
            self.timings.tree += t0.elapsed();
            self.refits_since_build += 1;
        } else {
            self.refit_trees();
        }
    }

    /// The own active live particles (this step end's updates), and of them those whose wanted
    /// step is their explicit drag limit (none without explicit drag), in one pass.
    fn updated_and_drag_limited(&self) -> (u64, u64) {
        let explicit = self.explicit_drag();
        let (mut updated, mut limited) = (0u64, 0u64);
        for k in 0..1 + self.dust.len() {
            let p = self.phase(k);
            for i in self.own_particles(k).filter(|&i| p.active[i] && !p.fixed[i]) {
                updated += 1;
                limited += u64::from(explicit && self.wants_drag_limit(k, i));
            }
        }
        (updated, limited)
    }

    /// Advance every particle by one block of length `dt` with individual steps.
    pub(super) fn block_step(&mut self, dt: f64) -> Result<(), EngineError> {
        let ticks = 1u64 << self.cfg.timestep.max_bins;
        let tau = dt / ticks as f64;
        let t_start = self.t;
        self.assign_bins(dt);
        for p in self.phases_mut() {
            p.active.iter_mut().zip(&p.fixed).for_each(|(a, &f)| *a = !f);
        }
        self.open_steps(tau);
        let implicit = self.cfg.dust.integration == DragIntegration::Implicit && self.has_drag();
        let mut tick = 0;
        while tick < ticks {
            let next = self.next_step_end(ticks);
            let t_drift = std::time::Instant::now();
            self.drift_with_substeps((next - tick) as f64 * tau);
            self.timings.substeps += t_drift.elapsed();
            tick = next;
            self.t = if tick == ticks { t_start + dt } else { t_start + tick as f64 * tau };
            let mut n_active = 0;
            let own: Vec<_> = (0..1 + self.dust.len()).map(|k| self.own_particles(k)).collect();
            for (p, own) in self.phases_mut().zip(&own) {
                for i in 0..p.len() {
                    // boundary particles keep their densities current for their neighbours
                    p.active[i] = p.fixed[i] || p.step_ticks[i][1] == tick;
                    n_active += usize::from(p.active[i] && own.contains(&i));
                }
            }
            self.update_trees(tick == ticks, n_active);
            self.check_finite()?;
            let saved = self.predict_and_evaluate(tick, tau)?;
            let mut err = self.close_steps(&saved, tau);
            for _ in 0..self.cfg.timestep.max_iterations {
                if err <= self.cfg.timestep.tolv {
                    break;
                }
                self.forces(None);
                self.reevaluations += 1;
                err = self.close_steps(&saved, tau);
            }
            self.correction_error = err;
            if implicit {
                // the drag acts on the present velocities (the inactive particles' predicted
                // ones) and heats the kicked energies; inactive particles keep their kicked
                // velocities plus the drag impulse
                self.restore_inactive(&saved, false);
                let predicted = self.velocity_field();
                let t_drag = std::time::Instant::now();
                let mut v = self.implicit_drag_pairs(tick, tau, &predicted)?;
                self.timings.drag += t_drag.elapsed();
                for (k, p) in self.phases().enumerate() {
                    let (kicked, predicted) = (&saved.v[k], &predicted[k]);
                    v[k].par_iter_mut().enumerate().with_min_len(PARTICLES_PER_TASK).for_each(|(i, vi)| {
                        if !p.active[i] && !p.fixed[i] {
                            for d in 0..3 {
                                vi[d] = kicked[i][d] + (vi[d] - predicted[i][d]);
                            }
                        }
                    });
                }
                self.store_velocity_field(v);
            } else {
                self.restore_inactive(&saved, true);
            }
            let (updated, limited) = self.updated_and_drag_limited();
            self.updates += self.sum_over_ranks(updated as f64) as u64;
            if self.explicit_drag() {
                self.drag_limited_updates += self.sum_over_ranks(limited as f64) as u64;
            }
            self.block_substeps += 1;
            if tick < ticks {
                let t_bins = std::time::Instant::now();
                self.rebin_active(tick, dt, tau);
                self.open_steps(tau);
                self.timings.bins += t_bins.elapsed();
            }
            if self.accrete() {
                self.fast_forces();
                // the limiter's next neighbour pass needs trees of the remaining particles
                self.rebuild_trees();
            }
        }
        for p in self.phases_mut() {
            p.active.iter_mut().for_each(|a| *a = true);
        }
        self.dt_next = self.next_block_length();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::bin_for;

    #[test]
    fn bins_are_the_longest_power_of_two_fraction_below_the_criterion() {
        assert_eq!(bin_for(1.0, 1.0, 20), 0);
        assert_eq!(bin_for(2.0, 1.0, 20), 0);
        assert_eq!(bin_for(0.5, 1.0, 20), 1);
        assert_eq!(bin_for(0.49, 1.0, 20), 2);
        assert_eq!(bin_for(0.26, 1.0, 20), 2);
        assert_eq!(bin_for(0.25, 1.0, 20), 2);
        assert_eq!(bin_for(1e-9, 1.0, 20), 20);
        assert_eq!(bin_for(f64::INFINITY, 1.0, 20), 0);
    }
}
