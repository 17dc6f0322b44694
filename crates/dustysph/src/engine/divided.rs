//! Divided memory across MPI ranks (issue 7, stage 2; `run.mpi_memory = "divided"`): each rank
//! holds its own segment of the space-filling curve and a halo, as in GADGET-2 (Springel 2005,
//! MNRAS 364, 1105, §5) and Phantom's MPI build, instead of every particle.
//!
//! At every sort (where the single process re-sorts) each phase is cut along the Morton curve
//! of its global box (`partition::common_keys`; the last cuts are kept while every rank's work,
//! 2^bin per particle, stays within `CUT_TOLERANCE` of the mean, else `balanced_cuts`), and
//! each particle moves with its whole state to the rank that owns its key. Ties of equal keys
//! are broken by the particle's place in the global order before the sort, as the
//! single-process sort breaks them by index, so the ranks' own segments, concatenated in rank
//! order, are the single-process arrays. Between sorts each rank keeps its own particles in
//! their order. At every step end each rank publishes one query per query group of its own
//! active particles of every phase (box and `run.mpi_halo_margin` × support × h_max) and
//! receives, from every other rank, the whole state of that rank's particles that a query
//! finds (gather–scatter reach, with the same margin on their own h): its halo. The halo from
//! lower ranks precedes the own particles and the halo from higher ranks follows them, which
//! is the global curve order, so every neighbour list is the single-process list in the
//! single-process order (`halo`). With the implicit drag, whose pairs act when either member
//! is active, each query group with inactive particles also asks for the other ranks' active
//! particles within its reach (the reverses of their pairs complete the inactive rows).
//!
//! The loops compute the groups that hold own particles (`comm::Team::share` with the tree's
//! `halo::Plan`), and `Team::complete` sends the own particles' results to the ranks that hold
//! them as halo. Every other pass (kicks, drifts, the EOS, corrections, bins, the limiter's
//! wake-ups by id) runs on own and halo particles alike and gives the copies the owners' bits.
//! The time step, the tolv test and the particle counts are reduced over the ranks (min and
//! max are exact), and so are the `.ev` rows' totals and the drag solvers' inner products, as
//! ordered sums (`comm::Team::ordered_sums`, the single process's order); the snapshots and
//! checkpoints are written by rank 0 from the gathered state (`with_whole`). So all are the
//! single-process files.
//!
//! After every density loop `halo_short` checks that the halo still holds every neighbour
//! (h grown or particles moved since it was found); if not, it is exchanged again from the
//! larger h and the density loop (with block steps, the step end) starts again.

use super::{Accreted, Simulation};
use crate::comm::{SumPieces, Words};
use crate::config::DragIntegration;
use crate::halo::{mark_exports, Plan, Query};
use crate::particles::{Particles, RecordShape};
use crate::partition::Cuts;
use crate::tree::{Reach, Tree};
use std::ops::Range;
use std::sync::Arc;

/// The density search's widening of h (`loops::density_pass`), which the halo must cover.
const WIDENING: f64 = 1.1;

/// How far above the mean a rank's work may rise before the curve is cut again.
pub const CUT_TOLERANCE: f64 = 0.05;

/// Words before a particle's record in the migration and halo messages: its key and its place
/// on the global curve.
const HEAD: usize = 2;

/// One phase's own particles after the migration, in global curve order.
struct Owned {
    p: Particles,
    keys: Vec<u64>,
    /// Each particle's place in the global order before the build (the tie-break).
    order: Vec<u64>,
    /// The smoothing lengths the halo's reach is measured from (the particles' own, or more
    /// where a density loop found them larger: [`Simulation::widen_halo`]).
    reach_h: Vec<f64>,
    /// The tree over the own particles alone, with `reach_h` (for the queries and the exports).
    tree: Tree,
    shape: RecordShape,
    /// The per-particle arrays the engine keeps beside the particles ([`Simulation::side_columns`]),
    /// in the same order.
    side: Vec<Vec<f64>>,
}

/// This rank's part of a sum over every phase ([`Simulation::sum_layout`]): per phase, the
/// place of its first member in the summed sequence and how many (and every rank's, where the
/// ranks hold different parts).
#[derive(Clone, Debug, Default)]
pub(super) struct SumLayout {
    pieces: SumPieces,
}

impl SumLayout {
    /// The layout of `held[k]` members of every phase `k`, all held here.
    pub(super) fn local(held: &[usize]) -> Self {
        let mine = Self::runs(&[held.to_vec()]).swap_remove(0);
        SumLayout { pieces: SumPieces { mine, all: None } }
    }

    /// Every rank's runs, for `counts[r][k]` members of phase `k` on rank `r`: phase after
    /// phase, each from a chunk boundary, and within a phase the ranks in rank order.
    fn runs(counts: &[Vec<usize>]) -> Vec<Vec<(usize, usize)>> {
        let mut all = vec![Vec::new(); counts.len()];
        let mut base = 0;
        for k in 0..counts.first().map_or(0, Vec::len) {
            let mut at = base;
            for (r, c) in counts.iter().enumerate() {
                all[r].push((at, c[k]));
                at += c[k];
            }
            base += (at - base).div_ceil(crate::comm::SUM_CHUNK) * crate::comm::SUM_CHUNK;
        }
        all
    }

    /// Whether every term is held here (one process, or every rank holding every particle).
    pub(super) fn is_local(&self) -> bool {
        self.pieces.all.is_none()
    }

    /// Phase `k`'s piece alone (its sums as they are within the whole: each phase starts at a
    /// chunk boundary).
    pub(super) fn piece(&self, k: usize) -> SumPieces {
        let all = self.pieces.all.as_ref().map(|all| all.iter().map(|r| vec![r[k]]).collect());
        SumPieces { mine: vec![self.pieces.mine[k]], all }
    }

    /// Whether the ranks hold different parts (the sums are then collective).
    pub(super) fn shared(&self) -> bool {
        self.pieces.all.is_some()
    }
}

/// One query per query group of `o` with an inactive particle: the box of its inactive
/// particles and `reach` times their largest reach h (answered with the active particles only).
fn idle_group_queries(o: &Owned, reach: f64) -> Vec<Query> {
    let inactive: Vec<bool> = o.p.active.iter().map(|a| !a).collect();
    let extent = |&g: &u32| o.tree.active_extent(g as usize, &o.p.x, &o.reach_h, &inactive);
    o.tree.groups.iter().filter_map(extent).map(|(lo, hi, h_max)| (lo, hi, reach * h_max)).collect()
}

/// Rank `rank`'s slice of `n` particles held whole by every rank.
fn even_slice(n: usize, rank: usize, size: usize) -> Range<usize> {
    n * rank / size..n * (rank + 1) / size
}

impl Simulation {
    /// Whether the ranks divide the particles between them now (`run.mpi_memory`, from the
    /// first step of a divided run on).
    pub fn divided(&self) -> bool {
        self.dividing
    }

    /// Hold the particles as `run.mpi_memory` says, from the next step on (at the end of the
    /// setup, and after a restart, which may change it). Collective.
    pub fn follow_mpi_memory(&mut self) {
        let divides = self.cfg.run.mpi_memory.divides(self.team.size());
        if divides && !self.dividing && self.sort_keys.len() != 1 + self.dust.len() {
            // the keys of the order the particles are in (a checkpoint's: a Morton order)
            self.rebuild_whole_trees();
        }
        self.dividing = divides;
    }

    /// This rank's own particles of phase `k`: all of them without divided memory; with it, the
    /// tree's plan, or this rank's even slice while every rank holds the whole set (before the
    /// first divided build).
    pub fn own_particles(&self, k: usize) -> Range<usize> {
        if !self.divided() {
            return 0..self.phase(k).len();
        }
        match &self.phase_tree(k).halo {
            Some(plan) => plan.own.clone(),
            None => even_slice(self.phase(k).len(), self.team.rank(), self.team.size()),
        }
    }

    /// Divide every phase along the curve (with `resort`; otherwise keep each rank's own
    /// particles in their order since the last sort, as a refit keeps them), exchange the halos
    /// and build the trees.
    pub(super) fn rebuild_divided(&mut self, resort: bool) {
        self.divide(resort, None);
    }

    /// [`Self::rebuild_divided`], the halo's reach measured from `reach_h` (per phase, the own
    /// particles') where given.
    fn divide(&mut self, resort: bool, reach_h: Option<Vec<Vec<f64>>>) {
        let reach = self.cfg.run.mpi_halo_margin * self.cfg.sph.kernel.support();
        let n_phases = 1 + self.dust.len();
        // from the whole set, the order of its last sort can be kept only if its keys were
        let resort = resort || (self.phase_tree(0).halo.is_none() && self.sort_keys.len() != n_phases);
        let owned: Vec<Owned> = (0..n_phases)
            .map(|k| match resort {
                true => self.migrate_phase(k),
                false => self.keep_phase(k, reach_h.as_ref().map(|r| &r[k][..])),
            })
            .collect();
        // the neighbours of the active particles only (all of them where the velocity gradients
        // of every particle are found: the drag reconstruction)
        let all = self.cfg.dust.reconstruct && self.has_drag();
        let queries: Vec<Query> = owned
            .iter()
            .flat_map(|o| {
                let active = if all { &[][..] } else { &o.p.active[..] };
                let extent = move |&g: &u32| o.tree.active_extent(g as usize, &o.p.x, &o.reach_h, active);
                o.tree.groups.iter().filter_map(extent).map(move |(lo, hi, h_max)| (lo, hi, reach * h_max))
            })
            .collect();
        let theirs = self.team.gather_lists(&queries);
        // the implicit drag acts on every pair with an active member, so an inactive particle
        // needs its active partners too: each group with inactive particles asks the other
        // ranks for their active particles within the reach of those
        let partners = self.has_drag() && self.cfg.dust.integration == DragIntegration::Implicit && !all;
        let partner_queries: Vec<Query> = match partners {
            false => Vec::new(),
            true => owned.iter().flat_map(|o| idle_group_queries(o, reach)).collect(),
        };
        let theirs_partners = match partners {
            true => self.team.gather_lists(&partner_queries),
            false => vec![Vec::new(); self.team.size()],
        };
        for (k, o) in owned.into_iter().enumerate() {
            let (p, tree, side) = self.with_halo(o, &theirs, &theirs_partners, reach);
            *self.phase_mut(k) = p;
            *self.phase_tree_mut(k) = tree;
            self.set_side_columns(k, side);
        }
    }

    /// The record shape every rank uses for phase `k` (the optional arrays are held alike on
    /// every rank that has particles).
    fn agreed_shape(&self, k: usize) -> RecordShape {
        let p = self.phase(k);
        let mine = if p.is_empty() { [0.0; 3] } else { [1.0, p.shape().flags()[0], p.shape().flags()[1]] };
        let all = self.team.all_gather(&mine);
        let first = all.iter().find(|w| w[0] > 0.0).map_or([0.0; 3], |w| [w[0], w[1], w[2]]);
        RecordShape { grad_v: first[1] > 0.0, site: first[2] > 0.0 }
    }

    /// Send phase `k`'s own particles to the ranks that own their keys now, and sort what this
    /// rank receives into the global curve order.
    fn migrate_phase(&self, k: usize) -> Owned {
        let team = &self.team;
        let (p, own) = (self.phase(k), self.own_particles(k));
        let shape = self.agreed_shape(k);
        let offset = self.global_offset(own.len());
        let keys = crate::partition::common_keys(team, &p.x[own.clone()]);
        let cuts = self.cuts_for(k, &keys, own.clone());
        let mut to_each = vec![Vec::new(); team.size()];
        let columns = self.side_columns(k);
        for (j, i) in own.enumerate() {
            let out = &mut to_each[cuts.owner(keys[j])];
            out.extend([f64::from_bits(keys[j]), f64::from_bits((offset + j) as u64)]);
            p.put_record(i, shape, out);
            out.extend(columns.iter().map(|c| c[i]));
        }
        let got = team.all_to_all(&to_each);
        let width = HEAD + shape.words() + columns.len();
        let mut records: Vec<&[f64]> = got.iter().flat_map(|w| w.chunks_exact(width)).collect();
        records.sort_unstable_by_key(|r| (r[0].to_bits(), r[1].to_bits()));
        let mut mine = Particles::default();
        records.iter().for_each(|r| mine.push_record(&r[HEAD..], shape));
        let side_at = HEAD + shape.words();
        let side = (0..columns.len()).map(|c| records.iter().map(|r| r[side_at + c]).collect()).collect();
        let keys: Vec<u64> = records.iter().map(|r| r[0].to_bits()).collect();
        let order = records.iter().map(|r| r[1].to_bits()).collect();
        let (bucket, group) = (self.cfg.sph.bucket_size, self.cfg.sph.group_size);
        let tree = Tree::build_with_keys(&keys, &mine.x, &mine.h, &mine.m, bucket, group);
        Owned { reach_h: mine.h.clone(), p: mine, keys, order, tree, shape, side }
    }

    /// The cuts of phase `k`'s curve for this sort (collective): the last ones while they
    /// keep every rank's work within `CUT_TOLERANCE` of the mean, else cuts that balance it.
    /// A particle's work is the number of its steps per block, `2^bin` (the measured cost of
    /// individual time steps; 1 with a global step); boundary particles weigh one step.
    fn cuts_for(&self, k: usize, keys: &[u64], own: Range<usize>) -> Cuts {
        let p = self.phase(k);
        let weights: Vec<f64> = own.map(|i| if p.fixed[i] { 1.0 } else { 2f64.powi(i32::from(p.bin[i])) }).collect();
        let last = self.cuts.lock().expect("the cuts").get(k).cloned();
        if let Some(cuts) = last.filter(|c| c.at.len() == self.team.size()) {
            let mut share = vec![0.0; self.team.size()];
            keys.iter().zip(&weights).for_each(|(&key, w)| share[cuts.owner(key)] += w);
            let all = self.team.all_gather(&share);
            let per_rank: Vec<f64> = (0..share.len()).map(|r| all.iter().map(|w| w[r]).sum()).collect();
            let mean = per_rank.iter().sum::<f64>() / per_rank.len() as f64;
            if per_rank.iter().all(|&w| w <= (1.0 + CUT_TOLERANCE) * mean) {
                return cuts;
            }
        }
        let cuts = crate::partition::balanced_cuts(&self.team, keys, &weights);
        let mut stored = self.cuts.lock().expect("the cuts");
        stored.resize(k + 1, Cuts { at: Vec::new() });
        stored[k] = cuts.clone();
        cuts
    }

    /// Phase `k`'s own particles as they are, in their order since the last sort (the halo's
    /// reach from `reach_h` where given).
    fn keep_phase(&self, k: usize, reach_h: Option<&[f64]>) -> Owned {
        let (p, own) = (self.phase(k), self.own_particles(k));
        let shape = self.agreed_shape(k);
        let offset = self.global_offset(own.len()) as u64;
        let mut mine = Particles::default();
        own.clone().for_each(|i| mine.push_from(p, i, shape));
        let keys = match &self.phase_tree(k).halo {
            Some(plan) => plan.keys[own.clone()].to_vec(),
            None => self.sort_keys[k][own.clone()].to_vec(),
        };
        let order = (0..own.len() as u64).map(|j| offset + j).collect();
        let reach_h = reach_h.map_or_else(|| mine.h.clone(), <[f64]>::to_vec);
        let (bucket, group) = (self.cfg.sph.bucket_size, self.cfg.sph.group_size);
        let tree = Tree::build_with_keys(&keys, &mine.x, &reach_h, &mine.m, bucket, group);
        let side = self.side_columns(k).into_iter().map(|c| c[own.clone()].to_vec()).collect();
        Owned { p: mine, keys, order, reach_h, tree, shape, side }
    }

    /// Phase `o` with its halo: the particles of `o` that every other rank's queries
    /// (`theirs`, in rank order) find go to that rank, and the halo from each rank arrives in
    /// its curve order; returns the local particles and their tree with its plan.
    fn with_halo(
        &self,
        o: Owned,
        theirs: &[Vec<Query>],
        theirs_partners: &[Vec<Query>],
        reach: f64,
    ) -> (Particles, Tree, Vec<Vec<f64>>) {
        let (team, me) = (&self.team, self.team.rank());
        let width = HEAD + o.shape.words() + o.side.len();
        let side_at = HEAD + o.shape.words();
        let mut side: Vec<Vec<f64>> = vec![Vec::new(); o.side.len()];
        let gather = Reach::Symmetric { support: reach };
        let mut send: Vec<Vec<u32>> = vec![Vec::new(); team.size()];
        let mut to_each = vec![Vec::new(); team.size()];
        for (r, queries) in theirs.iter().enumerate().filter(|&(r, _)| r != me) {
            let mut wanted = vec![false; o.p.len()];
            let (x, h, domain) = (&o.p.x, &o.reach_h, &self.domain);
            mark_exports(&o.tree, x, h, domain, queries, gather, |_| true, &mut wanted);
            let active = |b: usize| o.p.active[b];
            mark_exports(&o.tree, x, h, domain, &theirs_partners[r], gather, active, &mut wanted);
            send[r] = (0..o.p.len() as u32).filter(|&b| wanted[b as usize]).collect();
            for &b in &send[r] {
                to_each[r].extend([f64::from_bits(o.keys[b as usize]), f64::from_bits(o.order[b as usize])]);
                o.p.put_record(b as usize, o.shape, &mut to_each[r]);
                to_each[r].extend(o.side.iter().map(|c| c[b as usize]));
            }
        }
        let got = team.all_to_all(&to_each);
        let (mut local, mut keys) = (Particles::default(), Vec::new());
        let mut recv: Vec<Vec<u32>> = vec![Vec::new(); team.size()];
        let mut add_halo = |r: usize, local: &mut Particles, keys: &mut Vec<u64>, side: &mut Vec<Vec<f64>>| {
            for rec in got[r].chunks_exact(width) {
                recv[r].push(local.len() as u32);
                keys.push(rec[0].to_bits());
                local.push_record(&rec[HEAD..side_at], o.shape);
                side.iter_mut().enumerate().for_each(|(c, col)| col.push(rec[side_at + c]));
            }
        };
        (0..me).for_each(|r| add_halo(r, &mut local, &mut keys, &mut side));
        let lower = local.len();
        (0..o.p.len()).for_each(|i| local.push_from(&o.p, i, o.shape));
        keys.extend_from_slice(&o.keys);
        side.iter_mut().zip(&o.side).for_each(|(col, mine)| col.extend_from_slice(mine));
        let own = lower..local.len();
        (me + 1..team.size()).for_each(|r| add_halo(r, &mut local, &mut keys, &mut side));
        send.iter_mut().for_each(|list| list.iter_mut().for_each(|b| *b += lower as u32));
        let (bucket, group) = (self.cfg.sph.bucket_size, self.cfg.sph.group_size);
        let mut tree = Tree::build_with_keys(&keys, &local.x, &local.h, &local.m, bucket, group);
        let offset = self.global_offset(own.len());
        let mut h_built = local.h.clone();
        h_built[own.clone()].copy_from_slice(&o.reach_h);
        let x_built = local.x.clone();
        tree.halo = Some(Arc::new(Plan { own, send, recv, h_built, keys, offset, x_built }));
        (local, tree, side)
    }

    /// The per-particle arrays of phase `k` that the engine keeps beside the particles (the
    /// gas's pressure, sound speed and stopping time per species, a dust species' stopping
    /// times): they travel with the particles (∞ or 0 where one is not held yet).
    fn side_columns(&self, k: usize) -> Vec<Vec<f64>> {
        let n = self.phase(k).len();
        let fit = |v: &[f64], fill: f64| if v.len() == n { v.to_vec() } else { vec![fill; n] };
        match k {
            0 => [fit(&self.pressure, 0.0), fit(&self.sound_speed, 0.0)]
                .into_iter()
                .chain(self.gas_t_s.iter().map(|t| fit(t, f64::INFINITY)))
                .collect(),
            _ => vec![fit(&self.dust[k - 1].t_s, f64::INFINITY)],
        }
    }

    /// Take phase `k`'s arrays of [`Self::side_columns`] out as they are (for
    /// [`Self::set_side_columns`] to put back).
    pub(super) fn take_side_columns(&mut self, k: usize) -> Vec<Vec<f64>> {
        match k {
            0 => [std::mem::take(&mut self.pressure), std::mem::take(&mut self.sound_speed)]
                .into_iter()
                .chain(std::mem::take(&mut self.gas_t_s))
                .collect(),
            _ => vec![std::mem::take(&mut self.dust[k - 1].t_s)],
        }
    }

    /// Put back the arrays of [`Self::side_columns`] for phase `k`'s new local particles.
    pub(super) fn set_side_columns(&mut self, k: usize, mut side: Vec<Vec<f64>>) {
        if k == 0 {
            self.gas_t_s = side.split_off(2);
            self.sound_speed = side.pop().expect("the sound speed");
            self.pressure = side.pop().expect("the pressure");
        } else {
            self.dust[k - 1].t_s = side.pop().expect("the stopping times");
        }
    }

    /// After phase `k` kept only the particles with `keep` (accretion, on every rank alike: a
    /// halo copy goes with its owner), its plan's own particles and per-particle arrays; the
    /// exchange lists wait for the next tree build, which follows at once.
    pub(super) fn shrink_plan(&mut self, k: usize, keep: &[bool]) {
        let Some(plan) = self.phase_tree(k).halo.clone() else { return };
        let count = |r: Range<usize>| keep[r].iter().filter(|&&k| k).count();
        let start = count(0..plan.own.start);
        let own = start..start + count(plan.own.clone());
        let offset = self.global_offset(own.len());
        let (h_built, keys, x_built) = (kept(&plan.h_built, keep), kept(&plan.keys, keep), kept(&plan.x_built, keep));
        let shrunk = Plan { own, send: Vec::new(), recv: Vec::new(), h_built, keys, offset, x_built };
        self.phase_tree_mut(k).halo = Some(Arc::new(shrunk));
    }

    /// After a density loop: whether the halo may miss a neighbour (collective). It holds
    /// every particle b of another rank with `|x_a - x_b| < M R max(h_a, h_b)` at its build
    /// (M `run.mpi_halo_margin`, R the kernel's support, h as then); since then every particle
    /// has moved by at most D (the largest displacement on any rank). So it still holds every
    /// neighbour within `1.1 R h` (the density search's widening) of every particle if each
    /// has `1.1 R h + 2 D <= M R h_built`.
    pub(super) fn halo_short(&self) -> bool {
        let (margin, support) = (self.cfg.run.mpi_halo_margin, self.cfg.sph.kernel.support());
        let phases =
            || (0..1 + self.dust.len()).filter_map(|k| Some((self.phase(k), self.phase_tree(k).halo.as_ref()?)));
        let moved = phases()
            .flat_map(|(p, plan)| {
                plan.own.clone().map(move |i| crate::vec3::norm(crate::vec3::sub(p.x[i], plan.x_built[i])))
            })
            .fold(0.0f64, f64::max);
        let [d] = self.max_over_ranks([moved]);
        let short = phases().any(|(p, plan)| {
            plan.own.clone().any(|i| WIDENING * support * p.h[i] + 2.0 * d > margin * support * plan.h_built[i])
        });
        self.any_over_ranks(short)
    }

    /// Exchange the halos again, keeping the own particles in their order, with each own
    /// particle's reach measured from the larger of its h in `before` (per phase, every local
    /// particle's, as before a density loop) and its h now; then put `before` back, for the
    /// density loop to start again from it.
    pub(super) fn widen_halo(&mut self, before: Vec<Vec<f64>>) {
        let mut reach_h = Vec::new();
        for (k, h0) in before.iter().enumerate() {
            let own = self.own_particles(k);
            let p = self.phase_mut(k);
            reach_h.push(own.clone().map(|i| p.h[i].max(h0[i])).collect::<Vec<_>>());
            p.h.copy_from_slice(h0);
        }
        self.divide(false, Some(reach_h));
    }

    /// The sum over the ranks of `mine` (collective; in rank order).
    pub(super) fn sum_over_ranks(&self, mine: f64) -> f64 {
        if !self.divided() || self.team.size() == 1 {
            return mine;
        }
        self.team.all_gather(&[mine]).iter().map(|w| w[0]).sum()
    }

    /// Whether `mine` holds on any rank (collective).
    pub(super) fn any_over_ranks(&self, mine: bool) -> bool {
        self.min_over_ranks([if mine { 0.0 } else { 1.0 }])[0] == 0.0
    }

    /// The elementwise maximum over the ranks of `mine` (collective; exact).
    pub(super) fn max_over_ranks<const N: usize>(&self, mine: [f64; N]) -> [f64; N] {
        self.min_over_ranks(mine.map(|x| -x)).map(|x| -x)
    }

    /// Where this rank's members of a sum over every phase lie in the sequence that
    /// [`crate::comm::Team::ordered_sum`] sums: phase after phase, each from a chunk boundary,
    /// and within a phase every rank's members in rank order (the single-process order). This
    /// rank holds `held[k]` members of phase `k`: with divided memory its own, otherwise all
    /// of them (collective with divided memory).
    pub(super) fn sum_layout(&self, held: &[usize]) -> SumLayout {
        let shared = self.divided() && self.team.size() > 1;
        if !shared {
            return SumLayout::local(held);
        }
        let mine: Vec<f64> = held.iter().map(|&n| n as f64).collect();
        let counts: Vec<Vec<usize>> =
            self.team.all_gather(&mine).iter().map(|w| w.iter().map(|&n| n as usize).collect()).collect();
        let all = SumLayout::runs(&counts);
        SumLayout { pieces: SumPieces { mine: all[self.team.rank()].clone(), all: Some(all) } }
    }

    /// `Σ term(k, j)` over this rank's members `j` of every phase `k` of `layout`, in the
    /// single-process order (collective with divided memory): the same bits on any number of
    /// ranks or threads.
    pub(super) fn ordered_sum(&self, layout: &SumLayout, term: impl Fn(usize, usize) -> f64 + Sync) -> f64 {
        self.team.ordered_sum(&layout.pieces, term)
    }

    /// The place of this rank's first own particle in the global order, its `n_own` particles
    /// following every lower rank's (collective).
    fn global_offset(&self, n_own: usize) -> usize {
        let counts = self.team.all_gather(&[n_own as f64]);
        counts[..self.team.rank()].iter().map(|w| w[0]).sum::<f64>() as usize
    }

    /// The elementwise minimum over the ranks of `mine` (collective; exact).
    pub(super) fn min_over_ranks<const N: usize>(&self, mine: [f64; N]) -> [f64; N] {
        if !self.divided() || self.team.size() == 1 {
            return mine;
        }
        let all = self.team.all_gather(&mine);
        std::array::from_fn(|i| all.iter().fold(f64::INFINITY, |m, w| m.min(w[i])))
    }

    /// Run `f` on the whole state: with divided memory, rank 0 gathers every rank's own
    /// particles (in rank order: the single-process arrays) and their per-particle arrays,
    /// runs `f` on them and returns to its own; the other ranks run `f` on their local state
    /// (they write nothing). Collective with divided memory.
    pub fn with_whole<R>(&mut self, f: impl FnOnce(&Simulation) -> R) -> R {
        if !self.divided() || self.team.size() == 1 || self.phase_tree(0).halo.is_none() {
            return f(self);
        }
        let whole = self.gather_whole();
        match whole {
            None => f(self),
            Some(mut w) => {
                self.swap_whole(&mut w);
                let r = f(self);
                self.swap_whole(&mut w);
                r
            }
        }
    }

    /// Every rank's own particles and per-particle arrays, on rank 0 (collective).
    fn gather_whole(&self) -> Option<Whole> {
        let root = self.team.is_root();
        let mut whole = Whole::default();
        for k in 0..1 + self.dust.len() {
            let (p, own) = (self.phase(k), self.own_particles(k));
            let (shape, columns) = (self.agreed_shape(k), self.side_columns(k));
            let width = shape.words() + columns.len();
            let mut mine = Vec::with_capacity(own.len() * width);
            for i in own {
                p.put_record(i, shape, &mut mine);
                mine.extend(columns.iter().map(|c| c[i]));
            }
            let all = self.team.all_gather(&mine);
            let (mut set, mut side) = (Particles::default(), vec![Vec::new(); columns.len()]);
            if root {
                for r in all.iter().flat_map(|w| w.chunks_exact(width)) {
                    set.push_record(&r[..shape.words()], shape);
                    side.iter_mut().zip(&r[shape.words()..]).for_each(|(col, &v)| col.push(v));
                }
            }
            whole.phases.push(set);
            whole.side.push(side);
        }
        root.then_some(whole)
    }

    /// Exchange this rank's arrays with `w`'s.
    fn swap_whole(&mut self, w: &mut Whole) {
        for k in 0..1 + self.dust.len() {
            std::mem::swap(self.phase_mut(k), &mut w.phases[k]);
            let mine = self.take_side_columns(k);
            self.set_side_columns(k, std::mem::replace(&mut w.side[k], mine));
        }
    }
}

impl Words for (Accreted, Option<usize>) {
    const WORDS: usize = 11;
    fn put(&self, out: &mut Vec<f64>) {
        let (a, sink) = self;
        out.extend([f64::from_bits(a.id), a.phase as f64, a.x[0], a.x[1], a.x[2], a.v[0], a.v[1], a.v[2], a.m, a.h]);
        out.push(sink.map_or(-1.0, |s| s as f64));
    }
    fn get(w: &[f64]) -> Self {
        let a = Accreted {
            id: w[0].to_bits(),
            phase: w[1] as usize,
            x: [w[2], w[3], w[4]],
            v: [w[5], w[6], w[7]],
            m: w[8],
            h: w[9],
        };
        (a, (w[10] >= 0.0).then_some(w[10] as usize))
    }
}

/// The whole state of every phase, gathered on rank 0 ([`Simulation::with_whole`]).
#[derive(Default)]
struct Whole {
    phases: Vec<Particles>,
    /// Each phase's [`Simulation::side_columns`].
    side: Vec<Vec<Vec<f64>>>,
}

/// The entries of `v` whose `keep` holds, in order (`v` as it is where its length is not
/// `keep`'s: an array not held yet).
pub(super) fn kept<T: Copy>(v: &[T], keep: &[bool]) -> Vec<T> {
    if v.len() != keep.len() {
        return v.to_vec();
    }
    v.iter().zip(keep).filter(|(_, &k)| k).map(|(x, _)| *x).collect()
}

#[cfg(test)]
mod tests {
    use super::even_slice;

    #[test]
    fn even_slices_tile_the_particles() {
        for n in [0, 1, 7, 100] {
            for size in 1..6 {
                let mut next = 0;
                for r in 0..size {
                    let s = even_slice(n, r, size);
                    assert_eq!(s.start, next);
                    next = s.end;
                }
                assert_eq!(next, n);
            }
        }
    }
}
