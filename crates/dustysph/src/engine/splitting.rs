//! Operator splitting of the sinks' and the external point mass's gravity (PHYSICS.md §1.7,
//! §7.1; Tuckerman, Berne & Martyna 1992; Phantom `substepping.F90`).
//!
//! The "fast" forces (sink–particle, sink–sink, external point mass) are integrated by their
//! own kick–drift–kick substeps inside each step of the "slow" forces (SPH, drag,
//! self-gravity): `v += ½δ a_ext; x += δ v; a_ext(x); v += ½δ a_ext`, with
//! `δ = C_ext / max ω`, `ω = sqrt(G M/r³)` the largest orbital frequency about any point mass
//! (≈ 2π/C_ext substeps per local orbit). Every sink–particle pair acts equally and oppositely,
//! so sinks and particles together conserve linear and angular momentum to round-off; the
//! fixed external potential does not (it is an infinitely heavy star).
//!
//! Accretion (`crate::sinks::capture`) is checked at the end of each step; accreted particles
//! leave their phase and their mass, momentum and angular momentum go to the sink.

use super::{Accreted, Simulation};
use crate::lanes::LANES;
use crate::sinks::{accrete, capture, newtonian_pair, outside_softening, point_mass_pair, Capture};
use crate::vec3::{dot, Vec3};
use rayon::prelude::*;
use std::ops::Range;

/// Particles per chunk of the parallel sink-reaction sums (fixed, so that the sequential sum of
/// chunk totals does not depend on the thread count).
const CHUNK: usize = 1024;

/// The vertical pull of a star of mass `m` on a column of gas at distance `r0` (along y).
#[derive(Clone, Copy)]
pub(super) struct Column {
    m: f64,
    r0: f64,
}

impl Column {
    /// Acceleration along y, potential, and the vertical oscillation frequency.
    #[inline]
    fn field(&self, y: f64) -> (f64, f64, f64) {
        let d2 = self.r0 * self.r0 + y * y;
        let inv = 1.0 / d2.sqrt();
        (-self.m * y * inv * inv * inv, -self.m * inv, (self.m / (self.r0 * self.r0 * self.r0)).sqrt())
    }
}

/// A point mass acting on particles: position, mass, softening radius.
#[derive(Clone, Copy)]
pub(super) struct PointMass {
    x: Vec3,
    m: f64,
    softening: f64,
}

/// The point masses' acceleration of a particle of mass `m` at `x`; adds the particle's pull
/// on each sink (`m g d`, per unit sink mass) to `back` and the squares of its orbital
/// frequencies to `w2_max`.
#[inline]
fn particle_field(
    pm: &[PointMass],
    column: Option<Column>,
    table: &crate::gravity::SofteningTable,
    x: Vec3,
    m: f64,
    n_sinks: usize,
    back: &mut [Vec3],
    w2_max: &mut f64,
) -> Vec3 {
    let mut a = [0.0; 3];
    for (s, q) in pm.iter().enumerate() {
        let d = [x[0] - q.x[0], x[1] - q.x[1], x[2] - q.x[2]];
        let r2 = dot(d, d);
        let (g, _) = point_mass_pair(table, r2, q.softening);
        for c in 0..3 {
            a[c] -= q.m * g * d[c];
            if s < n_sinks {
                back[s][c] += m * g * d[c];
            }
        }
        // the local orbital frequency squared, G M g (G M/r³ outside the softening)
        *w2_max = w2_max.max(q.m * g);
    }
    if let Some(c) = column {
        let (ay, _, w) = c.field(x[1]);
        a[1] += ay;
        *w2_max = w2_max.max(w * w);
    }
    a
}

/// [`particle_field`] of `LANES` particles at once (positions `x`, masses `m`; the lanes with
/// `live` false are left out and get zero), the same bits lane by lane and the reactions added
/// to `back` in lane order, as one call per particle in turn would. Where every live lane lies
/// outside every point mass's softening (the disc's case), the square roots and divisions run
/// side by side as SIMD; otherwise, or with a column field, it calls [`particle_field`] per
/// lane.
#[allow(clippy::too_many_arguments)]
fn particle_field_lanes(
    pm: &[PointMass],
    column: Option<Column>,
    table: &crate::gravity::SofteningTable,
    x: &[Vec3; LANES],
    m: &[f64; LANES],
    live: &[bool; LANES],
    n_sinks: usize,
    back: &mut [Vec3],
    w2_max: &mut f64,
) -> [Vec3; LANES] {
    let mut a = [[0.0; 3]; LANES];
    let newtonian = |q: &PointMass| {
        let mut all = true;
        for l in 0..LANES {
            let d = [x[l][0] - q.x[0], x[l][1] - q.x[1], x[l][2] - q.x[2]];
            all &= !live[l] || outside_softening(dot(d, d), q.softening);
        }
        all
    };
    if column.is_some() || !pm.iter().all(newtonian) {
        for l in (0..LANES).filter(|&l| live[l]) {
            a[l] = particle_field(pm, column, table, x[l], m[l], n_sinks, back, w2_max);
        }
        return a;
    }
    for (s, q) in pm.iter().enumerate() {
        // `particle_field` with `point_mass_pair`'s Newtonian branch
        let mut g = [0.0; LANES];
        let mut d = [[0.0; 3]; LANES];
        for l in 0..LANES {
            d[l] = [x[l][0] - q.x[0], x[l][1] - q.x[1], x[l][2] - q.x[2]];
            g[l] = newtonian_pair(dot(d[l], d[l])).0;
            for c in 0..3 {
                a[l][c] -= q.m * g[l] * d[l][c];
            }
        }
        for l in (0..LANES).filter(|&l| live[l]) {
            if s < n_sinks {
                for c in 0..3 {
                    back[s][c] += m[l] * g[l] * d[l][c];
                }
            }
            *w2_max = w2_max.max(q.m * g[l]);
        }
    }
    for (a, &live) in a.iter_mut().zip(live) {
        if !live {
            *a = [0.0; 3];
        }
    }
    a
}

/// A particle's first half kick (when `kicked`: fixed particles only drift) and its drift
/// over `h`: its new position.
#[inline(always)]
fn kick_drift(
    domain: &crate::domain::Domain,
    mut x: Vec3,
    v: &mut Vec3,
    a: Vec3,
    kicked: bool,
    h: f64,
    hh: f64,
) -> Vec3 {
    for d in 0..3 {
        if kicked {
            v[d] += hh * a[d];
        }
        x[d] += h * v[d];
    }
    domain.wrap(x)
}

/// Add the chunks' sink reactions to `reaction` and their squared orbital frequencies to
/// `omega_max` (a square), in chunk order (so the sums do not depend on the thread count).
fn merge_partials(partial: Vec<(Vec<Vec3>, f64)>, reaction: &mut [Vec3], omega_max: &mut f64) {
    for (back, w) in partial {
        *omega_max = omega_max.max(w);
        for (r, b) in reaction.iter_mut().zip(&back) {
            for c in 0..3 {
                r[c] += b[c];
            }
        }
    }
}

/// A run of particles of one phase that one task of a fast substep updates.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Segment {
    /// First particle (local index) and count.
    start: usize,
    len: usize,
    /// `SUM`: a whole chunk of the single process, its reaction summed in order; `EACH`: part
    /// of one, each particle's reaction kept (summed once the chunk's other parts arrive);
    /// `HALO`: another rank's particles, whose reactions that rank sums.
    kind: u8,
    /// The single process's chunk (with divided memory).
    chunk: usize,
}

impl Segment {
    const SUM: u8 = 0;
    const EACH: u8 = 1;
    const HALO: u8 = 2;
}

/// What one task of a fast substep found.
struct ChunkPiece {
    seg: Segment,
    back: Vec<Vec3>,
    each: Vec<Vec3>,
    w_max: f64,
}

/// The tasks of a fast substep over `n` particles: chunks of `CHUNK`, or with divided memory
/// (`cut`: the own particles and the global index of the first) the halo below, the own
/// particles cut at the single process's chunk boundaries, and the halo above.
fn segments(n: usize, cut: Option<&(Range<usize>, usize)>) -> Vec<Segment> {
    let Some((own, offset)) = cut else {
        let whole =
            |c: usize| Segment { start: c * CHUNK, len: CHUNK.min(n - c * CHUNK), kind: Segment::SUM, chunk: c };
        return (0..n.div_ceil(CHUNK)).map(whole).collect();
    };
    let mut out = Vec::new();
    let halo = |start: usize, end: usize| Segment { start, len: end - start, kind: Segment::HALO, chunk: 0 };
    if own.start > 0 {
        out.push(halo(0, own.start));
    }
    let mut i = own.start;
    while i < own.end {
        let g = offset + (i - own.start);
        let chunk = g / CHUNK;
        let end = (own.start + (chunk + 1) * CHUNK - offset).min(own.end);
        let whole = g == chunk * CHUNK && end - i == CHUNK;
        out.push(Segment { start: i, len: end - i, kind: if whole { Segment::SUM } else { Segment::EACH }, chunk });
        i = end;
    }
    if own.end < n {
        out.push(halo(own.end, n));
    }
    out
}

impl Simulation {
    /// With divided memory, phase `k`'s own particles and the global index of the first (for
    /// the fast substeps' chunks); None otherwise.
    fn divided_chunks(&self, k: usize) -> Option<(Range<usize>, usize)> {
        let plan = self.phase_tree(k).halo.as_ref()?;
        Some((plan.own.clone(), plan.offset))
    }

    /// The single process's chunk partials of one phase from every rank's pieces (collective):
    /// whole chunks as summed, split ones summed here over their particles in global order.
    fn chunk_partials(&self, done: Vec<ChunkPiece>, n_sinks: usize) -> Vec<(Vec<Vec3>, f64)> {
        let mut words = Vec::new();
        for c in done.iter().filter(|c| c.seg.kind != Segment::HALO) {
            let data = if c.seg.kind == Segment::SUM { &c.back } else { &c.each };
            words.extend([c.seg.chunk as f64, f64::from(c.seg.kind), c.w_max, data.len() as f64]);
            data.iter().for_each(|v| words.extend_from_slice(v));
        }
        let w_halo = done.iter().filter(|c| c.seg.kind == Segment::HALO).fold(0.0f64, |m, c| m.max(c.w_max));
        let mut chunks: Vec<(usize, Vec<Vec3>, f64)> = Vec::new();
        for w in self.team.all_gather(&words) {
            let mut at = 0;
            while at < w.len() {
                let (chunk, kind, w_max, len) = (w[at] as usize, w[at + 1] as u8, w[at + 2], w[at + 3] as usize);
                let data: Vec<Vec3> = w[at + 4..at + 4 + 3 * len].chunks_exact(3).map(|v| [v[0], v[1], v[2]]).collect();
                at += 4 + 3 * len;
                if chunks.last().is_none_or(|c| c.0 != chunk) {
                    chunks.push((chunk, vec![[0.0; 3]; n_sinks], 0.0));
                }
                let last = chunks.last_mut().expect("a chunk");
                last.2 = last.2.max(w_max);
                if kind == Segment::SUM {
                    last.1 = data;
                } else if n_sinks > 0 {
                    // each particle's reaction in the chunk's order, as the single process sums it
                    for one in data.chunks_exact(n_sinks) {
                        for (b, c) in last.1.iter_mut().zip(one) {
                            for d in 0..3 {
                                b[d] += c[d];
                            }
                        }
                    }
                }
            }
        }
        // the halo's orbital frequencies are their owners' (maxima: any order)
        match chunks.first_mut() {
            Some(first) => first.2 = first.2.max(w_halo),
            None => chunks.push((0, vec![[0.0; 3]; n_sinks], w_halo)),
        }
        chunks.into_iter().map(|(_, back, w)| (back, w)).collect()
    }

    /// True if there are fast forces to substep.
    pub fn has_point_masses(&self) -> bool {
        !self.sinks.is_empty() || self.cfg.gravity.external_mass > 0.0
    }

    /// Sinks and the external mass (last) as point masses (the external mass only when it is a
    /// point mass, not a column field).
    pub(super) fn point_masses(&self) -> Vec<PointMass> {
        let mut pm: Vec<PointMass> = (0..self.sinks.len())
            .map(|s| PointMass { x: self.sinks.x[s], m: self.sinks.m[s], softening: self.sinks.softening[s] })
            .collect();
        if self.cfg.gravity.external_mass > 0.0 && self.column().is_none() {
            pm.push(PointMass { x: [0.0; 3], m: self.cfg.gravity.external_mass, softening: 0.0 });
        }
        pm
    }

    /// The column field `(M, R0)`: the star's pull along y on a column at distance R0.
    pub(super) fn column(&self) -> Option<Column> {
        let g = &self.cfg.gravity;
        (g.external_mass > 0.0 && g.external_column_radius > 0.0)
            .then_some(Column { m: g.external_mass, r0: g.external_column_radius })
    }

    /// One substep of length `h` of the fast forces in a single pass over the particles: the
    /// sinks kick and drift first, then each particle kicks, drifts, gets its new `a_ext`
    /// from the sinks' new positions (its reaction summed for the sinks) and kicks again; last
    /// the sinks take their new accelerations and kick. With `h = 0` it only evaluates the
    /// fields ([`Simulation::fast_forces`]).
    fn fast_substep(&mut self, h: f64) {
        let hh = 0.5 * h;
        for s in 0..self.sinks.len() {
            for d in 0..3 {
                self.sinks.v[s][d] += hh * self.sinks.a[s][d];
                self.sinks.x[s][d] += h * self.sinks.v[s][d];
            }
        }
        let pm = self.point_masses();
        let column = self.column();
        let n_sinks = self.sinks.len();
        let table = &self.softening_table;
        let domain = self.domain;
        let mut reaction = vec![[0.0; 3]; n_sinks];
        let mut omega_max: f64 = 0.0;
        // with divided memory: each rank's own particles split at the single process's chunks
        let cuts: Vec<Option<(Range<usize>, usize)>> =
            (0..1 + self.dust.len()).map(|k| self.divided_chunks(k)).collect();
        let mut pieces: Vec<Vec<ChunkPiece>> = Vec::new();
        let phases = std::iter::once(&mut self.particles).chain(self.dust.iter_mut().map(|d| &mut d.particles));
        for (p, cut) in phases.zip(&cuts) {
            let (m, fixed) = (&p.m, &p.fixed);
            let segments = segments(p.len(), cut.as_ref());
            let mut parts = Vec::with_capacity(segments.len());
            let (mut xs, mut vs, mut as_) = (&mut p.x[..], &mut p.v[..], &mut p.a_ext[..]);
            for seg in &segments {
                let (x0, x1) = std::mem::take(&mut xs).split_at_mut(seg.len);
                let (v0, v1) = std::mem::take(&mut vs).split_at_mut(seg.len);
                let (a0, a1) = std::mem::take(&mut as_).split_at_mut(seg.len);
                parts.push((*seg, x0, v0, a0));
                (xs, vs, as_) = (x1, v1, a1);
            }
            let done: Vec<ChunkPiece> = parts
                .into_par_iter()
                .map(|(seg, xs, vs, as_)| {
                    let mut back = vec![[0.0; 3]; n_sinks];
                    let mut each = Vec::new();
                    let mut w_max: f64 = 0.0;
                    let lanes = if seg.kind == Segment::EACH { 0 } else { xs.len() / LANES * LANES };
                    for first in (0..lanes).step_by(LANES) {
                        // kick and drift `LANES` particles, their fields side by side, and kick
                        let mut live = [false; LANES];
                        let (mut xl, mut ml) = ([[0.0; 3]; LANES], [0.0; LANES]);
                        for l in 0..LANES {
                            let (k, i) = (first + l, seg.start + first + l);
                            live[l] = !fixed[i];
                            (xs[k], ml[l]) = (kick_drift(&domain, xs[k], &mut vs[k], as_[k], live[l], h, hh), m[i]);
                            xl[l] = xs[k];
                        }
                        let al =
                            particle_field_lanes(&pm, column, table, &xl, &ml, &live, n_sinks, &mut back, &mut w_max);
                        for l in (0..LANES).filter(|&l| live[l]) {
                            let (v, a) = (&mut vs[first + l], &mut as_[first + l]);
                            *a = al[l];
                            for d in 0..3 {
                                v[d] += hh * a[d];
                            }
                        }
                    }
                    for k in lanes..xs.len() {
                        let i = seg.start + k;
                        let (x, v, a) = (&mut xs[k], &mut vs[k], &mut as_[k]);
                        *x = kick_drift(&domain, *x, v, *a, !fixed[i], h, hh);
                        if fixed[i] {
                            continue;
                        }
                        if seg.kind == Segment::EACH {
                            // one particle's reaction alone, to be summed in the chunk's order
                            let mut mine = vec![[0.0; 3]; n_sinks];
                            *a = particle_field(&pm, column, table, *x, m[i], n_sinks, &mut mine, &mut w_max);
                            each.extend(mine);
                        } else {
                            *a = particle_field(&pm, column, table, *x, m[i], n_sinks, &mut back, &mut w_max);
                        }
                        for d in 0..3 {
                            v[d] += hh * a[d];
                        }
                    }
                    ChunkPiece { seg, back, each, w_max }
                })
                .collect();
            pieces.push(done);
        }
        for (done, cut) in pieces.into_iter().zip(&cuts) {
            let partial = match cut {
                None => done.into_iter().map(|c| (c.back, c.w_max)).collect(),
                Some(_) => self.chunk_partials(done, n_sinks),
            };
            merge_partials(partial, &mut reaction, &mut omega_max);
        }
        self.finish_sink_forces(&pm, reaction, omega_max);
        for s in 0..self.sinks.len() {
            for d in 0..3 {
                self.sinks.v[s][d] += hh * self.sinks.a[s][d];
            }
        }
    }

    /// The sinks' accelerations from the particles' summed `reaction` and from each other and
    /// the external mass; stores the largest orbital frequency (`w2_max` its square so far).
    fn finish_sink_forces(&mut self, pm: &[PointMass], reaction: Vec<Vec3>, mut w2_max: f64) {
        let table = &self.softening_table;
        for s in 0..self.sinks.len() {
            let mut a = reaction[s];
            for (t, q) in pm.iter().enumerate() {
                if t == s {
                    continue;
                }
                let d = [self.sinks.x[s][0] - q.x[0], self.sinks.x[s][1] - q.x[1], self.sinks.x[s][2] - q.x[2]];
                let r2 = dot(d, d);
                let soft = q.softening.max(self.sinks.softening[s]);
                let (g, _) = point_mass_pair(table, r2, soft);
                for c in 0..3 {
                    a[c] -= q.m * g * d[c];
                }
                w2_max = w2_max.max((q.m + self.sinks.m[s]) * g);
            }
            self.sinks.a[s] = a;
        }
        self.omega_max = w2_max.sqrt();
    }

    /// Recompute the fast accelerations: every live particle's `a_ext`, every sink's `a`, and
    /// the largest orbital frequency (for the substep).
    pub(super) fn fast_forces(&mut self) {
        // a substep of length 0: kicks and drifts by exactly zero, the fields evaluated anew
        self.fast_substep(0.0);
    }

    /// The potential energy of one particle (mass `m` at `x`) in the point masses' field
    /// ([`Self::point_masses`], `pm`) and the external column's (`column`) \[energy\].
    pub(super) fn point_mass_energy_of(
        pm: &[PointMass],
        column: Option<Column>,
        table: &crate::gravity::SofteningTable,
        x: Vec3,
        m: f64,
    ) -> f64 {
        let mut e = 0.0;
        for q in pm {
            let d = [x[0] - q.x[0], x[1] - q.x[1], x[2] - q.x[2]];
            e += m * q.m * point_mass_pair(table, dot(d, d), q.softening).1;
        }
        if let Some(c) = column {
            e += m * c.field(x[1]).1;
        }
        e
    }

    /// The sinks' mutual potential energy, and the sinks' in the external mass's field
    /// \[energy\].
    pub(super) fn sink_pair_energy(&self, pm: &[PointMass]) -> f64 {
        let table = &self.softening_table;
        let mut e = 0.0;
        for s in 0..self.sinks.len() {
            for q in pm.iter().skip(s + 1) {
                let d = [self.sinks.x[s][0] - q.x[0], self.sinks.x[s][1] - q.x[1], self.sinks.x[s][2] - q.x[2]];
                let soft = q.softening.max(self.sinks.softening[s]);
                e += self.sinks.m[s] * q.m * point_mass_pair(table, dot(d, d), soft).1;
            }
        }
        e
    }

    /// `x += dt v` for every particle (boundary particles too: they move at constant velocity)
    /// and every sink.
    fn drift_all(&mut self, dt: f64) {
        let domain = self.domain;
        for p in std::iter::once(&mut self.particles).chain(self.dust.iter_mut().map(|d| &mut d.particles)) {
            (&mut p.x, &p.v).into_par_iter().for_each(|(x, v)| {
                for d in 0..3 {
                    x[d] += dt * v[d];
                }
                *x = domain.wrap(*x);
            });
        }
        for s in 0..self.sinks.len() {
            for d in 0..3 {
                self.sinks.x[s][d] += dt * self.sinks.v[s][d];
            }
        }
    }

    /// Drift everything by `dt`, with the fast forces integrated by substeps (one plain drift
    /// without point masses). Returns the number of substeps.
    pub(super) fn drift_with_substeps(&mut self, dt: f64) -> u64 {
        if !self.has_point_masses() {
            self.drift_all(dt);
            return 1;
        }
        let c_ext = self.cfg.timestep.C_ext;
        let (mut done, mut n) = (0.0, 0u64);
        while done < dt {
            let left = dt - done;
            let mut h = if self.omega_max > 0.0 { (c_ext / self.omega_max).min(left) } else { left };
            if left - h < 1e-3 * h {
                h = left; // land on the end of the step rather than leave a sliver
            }
            self.fast_substep(h);
            done = if h == left { dt } else { done + h };
            n += 1;
        }
        self.substeps += n;
        n
    }

    /// Accrete every live particle that a sink captures (the most bound sink wins) or that
    /// entered the external accretion radius. Returns whether anything was accreted.
    pub(super) fn accrete(&mut self) -> bool {
        let r_ext = self.cfg.gravity.external_accretion_radius;
        let ext = self.cfg.gravity.external_mass > 0.0 && r_ext > 0.0 && self.column().is_none();
        if self.sinks.is_empty() && !ext {
            return false;
        }
        let mut any = false;
        let n_phases = 1 + self.dust.len();
        for k in 0..n_phases {
            let p = self.phase(k);
            let sinks = &self.sinks;
            // (particle, capturing sink; None: the external mass), in particle order
            let hits: Vec<(usize, Option<usize>)> = (0..p.len())
                .into_par_iter()
                .with_min_len(1024)
                .filter_map(|i| {
                    if p.fixed[i] {
                        return None;
                    }
                    if ext && dot(p.x[i], p.x[i]) < r_ext * r_ext {
                        return Some((i, None));
                    }
                    let mut best: Option<(usize, f64)> = None;
                    for s in 0..sinks.len() {
                        let d = [p.x[i][0] - sinks.x[s][0], p.x[i][1] - sinks.x[s][1], p.x[i][2] - sinks.x[s][2]];
                        let dv = [p.v[i][0] - sinks.v[s][0], p.v[i][1] - sinks.v[s][1], p.v[i][2] - sinks.v[s][2]];
                        if let Capture::Yes(e) = capture(1.0, sinks.m[s], sinks.r_acc[s], d, dv) {
                            if best.is_none_or(|(_, b)| e < b) {
                                best = Some((s, e));
                            }
                        }
                    }
                    best.map(|(s, _)| (i, Some(s)))
                })
                .collect();
            let mut keep = vec![true; p.len()];
            let mut taken: Vec<(f64, Vec3, Vec3, Option<usize>)> = Vec::new();
            let mut gone = Vec::new();
            for &(i, sink) in &hits {
                keep[i] = false;
                taken.push((p.m[i], p.x[i], p.v[i], sink));
                gone.push(Accreted { id: p.id[i], phase: k, x: p.x[i], v: p.v[i], m: p.m[i], h: p.h[i] });
            }
            if self.divided() {
                // every rank's own captures in rank order: the single process's order (a halo
                // copy is captured with its owner, which counts it)
                let own = self.own_particles(k);
                let mine: Vec<(Accreted, Option<usize>)> =
                    hits.iter().zip(gone).filter(|((i, _), _)| own.contains(i)).map(|(&(_, s), g)| (g, s)).collect();
                (gone, taken) = self.team.concat(&mine).into_iter().map(|(g, s)| (g, (g.m, g.x, g.v, s))).unzip();
            }
            if taken.is_empty() {
                continue;
            }
            any = true;
            self.accreted.extend(gone);
            for (m, x, v, sink) in taken {
                match sink {
                    Some(s) => accrete(&mut self.sinks, s, m, x, v),
                    None => self.external_accreted += m,
                }
            }
            self.phase_mut(k).retain(&keep);
            self.shrink_plan(k, &keep);
            // the arrays beside the particles follow them (read before the next forces:
            // snapshots, the tolv scale, the over-damping report)
            let side = self.take_side_columns(k).iter().map(|c| super::divided::kept(c, &keep)).collect();
            self.set_side_columns(k, side);
        }
        any
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn particle_fields_in_lanes_are_one_particle_at_a_time_bit_for_bit() {
        let table = crate::gravity::SofteningTable::new::<crate::kernel::Quintic>();
        // a star and a planet (sinks, the planet softened) and an external mass (no reaction)
        let star = PointMass { x: [0.01, -0.02, 0.0], m: 1.0, softening: 0.0 };
        let planet = PointMass { x: [3.0, 1.0, 0.1], m: 1e-3, softening: 0.5 };
        let external = PointMass { x: [-0.3, 0.2, 0.05], m: 0.5, softening: 0.0 };
        let at = |l: usize, near: bool| {
            let t = l as f64;
            let r = if near && l.is_multiple_of(3) { 0.2 } else { 1.0 + 0.7 * t };
            [r * t.cos() + if near { 3.0 } else { 0.0 }, r * t.sin() + if near { 1.0 } else { 0.0 }, 0.05 * t]
        };
        for (pm, n_sinks) in [(vec![star], 1), (vec![star, planet], 2), (vec![star, external], 1)] {
            for near in [false, true] {
                for dead in [None, Some(2)] {
                    let x: [Vec3; LANES] = std::array::from_fn(|l| at(l, near));
                    let m: [f64; LANES] = std::array::from_fn(|l| 1e-6 * (1.0 + l as f64));
                    let live: [bool; LANES] = std::array::from_fn(|l| Some(l) != dead);
                    let (mut back, mut w2) = (vec![[0.1, 0.2, 0.3]; n_sinks], 0.0);
                    let a = particle_field_lanes(&pm, None, &table, &x, &m, &live, n_sinks, &mut back, &mut w2);
                    let (mut back1, mut w21) = (vec![[0.1, 0.2, 0.3]; n_sinks], 0.0);
                    for l in 0..LANES {
                        let a1 = match live[l] {
                            true => particle_field(&pm, None, &table, x[l], m[l], n_sinks, &mut back1, &mut w21),
                            false => [0.0; 3],
                        };
                        let what = format!("{} point masses, near {near}, lane {l}", pm.len());
                        assert!(!live[l] || a1[0] != 0.0, "{what}: no field");
                        assert_eq!(a[l].map(f64::to_bits), a1.map(f64::to_bits), "{what}: {:?} vs {a1:?}", a[l]);
                    }
                    let bits = |b: &[Vec3]| b.iter().flat_map(|v| v.map(f64::to_bits)).collect::<Vec<_>>();
                    assert_eq!(bits(&back), bits(&back1), "the reactions on the sinks");
                    assert!(w2 > 0.0 && w2.to_bits() == w21.to_bits(), "orbital frequency {w2} vs {w21}");
                }
            }
        }
    }
}
