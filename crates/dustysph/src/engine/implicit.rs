//! The implicit drag step: backward Euler for the pairwise drag (Monaghan 1997, J. Comput. Phys.
//! 138, 801; PHYSICS.md §4.1), solved to convergence (the fixed point that Laibe & Price 2012b
//! reach by iterating pairwise sweeps) rather than by one order-dependent sweep.
//!
//! Over a step Δt the drag alone obeys `M v' = M v - Δt L v'`, where `L` is the pairwise drag
//! operator (`(L v)_a = Σ_j c_aj ((v_a - v_j)·r̂) r̂`, `c_aj = ν m_a m_j D_aj/((ρ_a+ρ_j) t_s,aj)`),
//! symmetric and positive semi-definite with `1ᵀ L = 0`. `A = I + Δt M⁻¹L` is self-adjoint in
//! the mass-weighted inner product `<x, y> = Σ m x·y`, so conjugate gradients in that product
//! solve it; every CG direction has zero total momentum, so momentum is conserved at every
//! iteration, not only at convergence. Non-linear laws (Epstein with the Kwok factor, Stokes)
//! freeze t_s at the previous iterate and repeat (Picard) until the velocities stop changing.
//! The gas is then heated by each pair's exact share of the kinetic energy lost,
//! `Δt c_aj w'_aj w̄_aj / m_a` (`w'` new, `w̄` mid-step relative velocity along r̂), so kinetic
//! plus thermal energy is conserved too. Every sum is in a fixed order: the result does not
//! depend on the number of threads.
//!
//! With individual time steps each pair acts whenever one of its members ends a step, over the
//! time since the pair last acted, `Δt_aj = t - max(t0_a, t0_j)` (`t0` the start of each
//! member's current step; 0 when neither member is active): `L` takes `Δt_aj c_aj` for `Δt c_aj`,
//! stays symmetric, and the same CG solves `v' = v - M⁻¹ L_Δt v'` from the predicted velocities
//! of the inactive partners. Each pair's impulse is equal and opposite, so momentum stays exact
//! and strongly coupled pairs relax to their barycentre even when their members sit in
//! different bins; over a block every pair acts for exactly the block's length.
//!
//! With `dust.reconstruct`, each pair's relative velocity in the force is reduced by its limited
//! mid-point correction S (Price & Laibe 2020), frozen from the gradients of the step's force
//! evaluation: `-c (w - S) r̂` adds the constant, pairwise antisymmetric `c S r̂` to the system's
//! right-hand side (momentum still exact; the heating keeps the raw relative velocity, so energy
//! is then approximate, as in Phantom).
//!
//! Every inner product is a [`crate::comm::Team::ordered_sum`] (chunks of 1,024 terms in the
//! single-process order), so the iterations do not depend on the ranks or threads. With divided
//! memory (`engine/divided.rs`) each rank applies the operator to its own particles' rows, whose
//! partners its halo holds, and sends the results to the ranks that hold copies; a copy takes
//! its owner's support, so the CG vectors carry the owners' bits everywhere and the solve is the
//! single process's bit for bit.

use super::divided::SumLayout;
use super::loops;
use super::{midpoint, EngineError, Field, Simulation};
use crate::drag::{
    refreshed_coefficients, DragLaw, DragPair, DragScheme, DragSpeed, NonlinearSolver, PairMedium, PairState,
    RefreshLanes,
};
use crate::lanes::LANES;
use crate::particles::Particles;
use crate::vec3::Vec3;
use rayon::prelude::*;

/// Relative tolerance of the CG solve (mass-weighted residual norm over that of the velocities).
pub const CG_TOL: f64 = 1e-12;
/// Most CG iterations per solve.
pub const CG_MAX_ITER: usize = 2000;
/// CG tolerance of the first solve of a non-linear (Newton or Picard) iteration.
pub const PICARD_FIRST_TOL: f64 = 1e-6;
/// A Picard iteration's CG tolerance over the last relative change of the velocities.
pub const CG_FORCING: f64 = 1e-2;
/// Relative change of the velocities below which the non-linear (Picard) iteration stops.
pub const PICARD_TOL: f64 = 1e-10;
/// Most Picard iterations.
pub const PICARD_MAX_ITER: usize = 50;

/// The linear drag operator with frozen stopping times, as pair lists: for each species, every
/// gas particle's dust partners and every dust particle's gas partners (built once per solve,
/// so CG iterations need no tree walks).
pub(super) struct Operator {
    gas: Vec<PairRows>,
    dust: Vec<PairRows>,
    /// Per phase (gas first), who the operator acts on, made when first applied (the lists
    /// are complete by then).
    shares: std::sync::OnceLock<Shares>,
    /// Storage for a [`Jacobian`] (from the last solve's).
    spare_jac: Vec<Vec<f64>>,
    /// Storage for the next operator's pair lists (this one's).
    spare_lists: Vec<loops::PairArena>,
}

/// The pairs of every particle of one phase with its partners in one other, in compressed
/// rows (particle `i`'s pairs are `start[i]..start[i + 1]`) and one array per field: a CG
/// iteration streams the partner's place in the support ([`Shares::gas_partner`]), r̂ and one
/// coefficient of each pair and nothing else. The per-pair arrays hold at least `start[n]`
/// elements; any past it are stale storage ([`grow_for_overwrite`]).
#[derive(Default)]
struct PairRows {
    start: Vec<usize>,
    /// Partner index in its own phase.
    j: Vec<u32>,
    /// Unit vector from the partner to this particle.
    rhat: Vec<Vec3>,
    /// The pair's coefficient `c` [1/time] ([`DragPair::c`]).
    c: Vec<f64>,
    /// What refreshes a non-linear t_s ([`PairState::geom`]).
    geom: Vec<f64>,
    /// The reconstruction's mid-point correction (empty without it).
    recon: Vec<f64>,
}

/// Particles per task of the passes over the pairs' rows (their fill, the reverses, the
/// refreshes). A row holds tens of pairs, so these passes split finer than the engine's
/// per-particle passes (`PARTICLES_PER_TASK`): a phase of 12,500 still gives both threads work.
const ROW_PARTICLES_PER_TASK: usize = 4096;

/// `v` at least `len` long, for a caller that overwrites its first `len` elements and reads no
/// others: it never shrinks, so a storage whose use goes up and down between step ends (the
/// rows of a small block step after a large one) is not zeroed again each time it grows back
/// (a serial pass over tens of megabytes in a large disc); past its longest use only new
/// elements are initialised (to `zero`), and a storage that must grow is not copied first.
fn grow_for_overwrite<T: Clone>(v: &mut Vec<T>, len: usize, zero: T) {
    if v.len() < len {
        if v.capacity() < len {
            v.clear();
        }
        v.resize(len, zero);
    }
}

/// The storage of the last solve's operator, kept for the next one: the pair arrays of a
/// large disc are hundreds of megabytes, and fresh ones would cost their page faults again at
/// every step end.
#[derive(Default)]
pub(super) struct SpareRows {
    rows: Vec<PairRows>,
    /// The Newton coefficients' storage ([`Jacobian`]).
    jac: Vec<Vec<f64>>,
    /// The pair lists' storage ([`loops::drag_pair_lists`]).
    lists: Vec<loops::PairArena>,
}

impl PairRows {
    /// The rows of `lists` (one list per particle), each followed by the reverses aimed at it
    /// of the other side's pairs (`reverses` of `other`), into `self`'s storage (whatever it
    /// held is overwritten).
    fn fill(&mut self, lists: &loops::PairLists, other: &loops::PairLists, reverses: &Reverses, reconstruct: bool) {
        let n = lists.len();
        self.start.clear();
        self.start.push(0);
        for i in 0..n {
            let count = lists.of(i).0.len() + reverses.start[i + 1] - reverses.start[i];
            self.start.push(self.start[i] + count);
        }
        let total = self.start[n];
        // every element is written below
        grow_for_overwrite(&mut self.j, total, 0);
        grow_for_overwrite(&mut self.rhat, total, [0.0; 3]);
        grow_for_overwrite(&mut self.c, total, 0.0);
        grow_for_overwrite(&mut self.geom, total, 0.0);
        grow_for_overwrite(&mut self.recon, if reconstruct { total } else { 0 }, 0.0);
        let PairRows { start, j, rhat, c, geom, recon } = self;
        let blocks = row_blocks(start, j).into_iter().zip(row_blocks(start, rhat)).zip(row_blocks(start, c));
        let blocks = blocks.zip(row_blocks(start, geom)).zip(row_blocks(start, recon));
        let blocks: Vec<_> = blocks.collect();
        blocks.into_par_iter().for_each(|(((((rows, j), (_, rhat)), (_, c)), (_, geom)), (_, recon))| {
            let mut at = 0;
            for i in rows {
                let (pairs, states, corrections) = lists.of(i);
                let own = pairs.iter().zip(states).enumerate();
                let own = own.map(|(k, (p, st))| (*p, *st, if reconstruct { corrections[k] } else { 0.0 }));
                for (p, st, s) in own.chain(reverses.of_partner(other, i, reconstruct)) {
                    j[at] = p.j;
                    rhat[at] = p.rhat;
                    c[at] = p.c;
                    geom[at] = st.geom;
                    if let Some(x) = recon.get_mut(at) {
                        *x = s;
                    }
                    at += 1;
                }
            }
        });
    }

    /// Number of pairs (the per-pair arrays may be longer: [`grow_for_overwrite`]).
    fn pairs(&self) -> usize {
        self.start.last().copied().unwrap_or(0)
    }

    /// Number of particles.
    fn len(&self) -> usize {
        self.start.len().saturating_sub(1)
    }

    /// Particle `i`'s pairs.
    fn row(&self, i: usize) -> std::ops::Range<usize> {
        self.start[i]..self.start[i + 1]
    }

    /// Every pair's `(particle, partner)` with its coefficient and state (in parallel over
    /// blocks of rows: each pair on its own, so the same bits on any thread count).
    fn for_each_pair_mut(&mut self, f: impl Fn(usize, usize, &mut f64, &mut f64) + Sync) {
        let PairRows { start, j, c, geom, .. } = self;
        let blocks: Vec<_> = row_blocks(start, c).into_iter().zip(row_blocks(start, geom)).collect();
        blocks.into_par_iter().for_each(|((particles, c), (_, geom))| {
            let offset = start[particles.start];
            for i in particles {
                for r in start[i]..start[i + 1] {
                    f(i, j[r] as usize, &mut c[r - offset], &mut geom[r - offset]);
                }
            }
        });
    }
}

/// Who the operator acts on, phase by phase, and where the inner products over them lie.
struct Shares {
    phases: Vec<PhaseShare>,
    /// The inner products' terms ([`PhaseShare::summed`]) in the ordered sum.
    layout: SumLayout,
    /// Per phase, the particles this rank sums the inner products over every particle over
    /// (its own), and their layout.
    own: Vec<std::ops::Range<usize>>,
    own_layout: SumLayout,
    /// Per species, the place in the dust's support of every gas row's partner (pair by pair,
    /// as the rows' `j`), and in the gas's support of every dust row's ([`OUTSIDE`] for a
    /// partner without pairs, which only a halo copy's row can have with divided memory).
    gas_partner: Vec<Vec<u32>>,
    dust_partner: Vec<Vec<u32>>,
}

/// The particles of one phase that the operator acts on, and how the ranks share them.
struct PhaseShare {
    /// Pairs of each particle (with divided memory, a halo copy's as its owner counts them: its
    /// row here lacks the partners only its owner holds).
    weights: Vec<u64>,
    /// Whether each particle has pairs.
    paired: Vec<bool>,
    /// Each rank's contiguous range of the particles, by pair count (`comm::Team::cut`; with
    /// divided memory each rank computes its own particles instead).
    cut: Vec<std::ops::Range<usize>>,
    /// The particles with pairs, in index order: outside them the operator is zero, and a
    /// solve leaves the velocities as they are, so the solver's vectors ([`Compact`]) hold
    /// these only and its sums run over them (the same sums bit for bit: the terms left out
    /// are +0).
    support: Vec<u32>,
    /// This rank's part of `support`, which it computes the operator's products for.
    mine: Vec<u32>,
    /// The members of `support` this rank sums the inner products over: all of them where
    /// every rank holds every particle, its own (`mine`) with divided memory.
    summed: Vec<u32>,
    /// Each particle's place in `support` ([`OUTSIDE`] where it has no pairs): where its
    /// entry of a [`Compact`] vector lies.
    position: Vec<u32>,
    /// The places in `support` of `mine`'s members, and of `summed`'s.
    mine_at: Vec<u32>,
    summed_at: Vec<u32>,
}

/// [`PhaseShare::position`] of a particle outside the support.
const OUTSIDE: u32 = u32::MAX;

/// Values on the operator's support: per phase, one per member of [`PhaseShare::support`], in
/// its order. The solver's vectors live there: its residuals and directions vanish elsewhere,
/// and its iterates keep the starting velocities, so a step end with a few active particles
/// does not pass over every particle at each CG iteration.
type Compact = Vec<Vec<Vec3>>;

/// The pairs of one side's lists whose partner is inactive on the other side, grouped by that
/// partner: the reverses that complete the partner's row (`Simulation::build_operator`). For
/// partner `j`, `at[start[j]..start[j + 1]]` are `(particle, pair index)` in the lists, in
/// particle order (as a serial sweep would find them: the rows, and so every sum over them, do
/// not depend on the threads).
struct Reverses<'a> {
    start: Vec<usize>,
    at: Vec<(u32, u32)>,
    /// The lists' particles' masses, and their partners' (the reverse's coefficient takes the
    /// particle's mass for the partner's).
    m_from: &'a [f64],
    m_to: &'a [f64],
}

impl<'a> Reverses<'a> {
    /// None (every particle active: the lists are complete).
    fn none(n_to: usize) -> Self {
        Reverses { start: vec![0; n_to + 1], at: Vec::new(), m_from: &[], m_to: &[] }
    }

    /// The reverses of the pairs of `lists` (of the active particles of `from`) with a partner
    /// inactive in `to`.
    fn of(lists: &loops::PairLists, from: &'a Particles, to: &'a Particles) -> Self {
        let found: Vec<Vec<(u32, u32, u32)>> = (0..from.len())
            .into_par_iter()
            .step_by(ROW_PARTICLES_PER_TASK)
            .map(|first| {
                let mut out = Vec::new();
                for a in first..(first + ROW_PARTICLES_PER_TASK).min(from.len()) {
                    if !from.active[a] {
                        continue;
                    }
                    for (i, pair) in lists.of(a).0.iter().enumerate() {
                        if !to.active[pair.j as usize] {
                            out.push((pair.j, a as u32, i as u32));
                        }
                    }
                }
                out
            })
            .collect();
        // grouped by partner, keeping their order (a counting sort)
        let mut start = vec![0usize; to.len() + 1];
        for &(j, _, _) in found.iter().flatten() {
            start[j as usize + 1] += 1;
        }
        for j in 0..to.len() {
            start[j + 1] += start[j];
        }
        let mut at = vec![(0, 0); start[to.len()]];
        let mut next = start.clone();
        for &(j, a, i) in found.iter().flatten() {
            at[next[j as usize]] = (a, i);
            next[j as usize] += 1;
        }
        Reverses { start, at, m_from: &from.m, m_to: &to.m }
    }

    /// Particle `j`'s reverses: each as (pair, state, correction) seen from `j`.
    fn of_partner<'b>(
        &'b self,
        lists: &'b loops::PairLists,
        j: usize,
        reconstruct: bool,
    ) -> impl Iterator<Item = (DragPair, PairState, f64)> + 'b {
        self.at[self.start[j]..self.start[j + 1]].iter().map(move |&(a, i)| {
            let (a, i) = (a as usize, i as usize);
            let (pairs, states, corrections) = lists.of(a);
            let (rp, rs) = pairs[i].reversed(&states[i], a as u32, self.m_from[a], self.m_to[j]);
            (rp, rs, if reconstruct { corrections[i] } else { 0.0 })
        })
    }
}

/// [`crate::drag::refreshed_coefficient`] of every pair of the rows of `members` (ascending
/// particles of one side), `pair(i, s, j, r)` giving the medium and relative velocity of
/// member `i` (the `s`-th) with its partner `j` (pair `r` of the rows); with `jac`, each pair's
/// Newton coefficient into it (one per pair). Returns, per member, the drag acceleration at
/// those velocities with the new coefficients, `-Σ c (Δv·r̂) r̂` (the same sum, term for term
/// and in the same order, as [`pair_accel`] of the refreshed rows: the refresh has every term
/// at hand). Other rows keep their coefficients.
fn refresh_rows(
    rows: &mut PairRows,
    jac: Option<&mut Vec<f64>>,
    members: &[u32],
    grain: &crate::drag::Grain,
    prm: &crate::drag::DragParams,
    pair: impl Fn(usize, usize, usize, usize) -> (PairMedium, Vec3) + Sync,
) -> Vec<Vec3> {
    let mut accel = vec![[0.0; 3]; members.len()];
    let PairRows { start, j, rhat, c, geom, .. } = rows;
    let blocks = row_blocks(start, c).into_iter().zip(row_blocks(start, jac.map_or(&mut [][..], |j| &mut j[..])));
    // each block's members and their accelerations
    let mut rest = &mut accel[..];
    let mut done = 0;
    let mut work = Vec::new();
    for ((particles, c_out), (_, jac_out)) in blocks {
        let to = members.partition_point(|&i| (i as usize) < particles.end);
        let (mine, after) = std::mem::take(&mut rest).split_at_mut(to - done);
        work.push((particles.start, done..to, c_out, jac_out, mine));
        (rest, done) = (after, to);
    }
    work.into_par_iter().for_each(|(first_particle, at, c_out, jac_out, accel)| {
        let offset = start[first_particle];
        let mut lanes = RefreshLanes::default();
        let (mut c_l, mut jac_l) = ([0.0; LANES], [0.0; LANES]);
        for (s, acc) in at.zip(accel) {
            let i = members[s] as usize;
            // the coefficients `LANES` pairs at a time, then the acceleration pair by pair
            for first in (start[i]..start[i + 1]).step_by(LANES) {
                let count = LANES.min(start[i + 1] - first);
                for l in 0..count {
                    let r = first + l;
                    let (md, dv) = pair(i, s, j[r] as usize, r);
                    lanes.set(l, rhat[r], geom[r], &md, dv);
                }
                refreshed_coefficients(&lanes, count, grain, prm, &mut c_l, &mut jac_l);
                let out = first - offset..first - offset + count;
                c_out[out.clone()].copy_from_slice(&c_l[..count]);
                if let Some(x) = jac_out.get_mut(out) {
                    x.copy_from_slice(&jac_l[..count]);
                }
                for l in 0..count {
                    let rh = rhat[first + l];
                    let dv = [lanes.dv[0][l], lanes.dv[1][l], lanes.dv[2][l]];
                    let cw = c_l[l] * (dv[0] * rh[0] + dv[1] * rh[1] + dv[2] * rh[2]);
                    for d in 0..3 {
                        acc[d] -= cw * rh[d];
                    }
                }
            }
        }
    });
    accel
}

/// `values` (one per pair, or none: then every block is empty) cut at the rows of consecutive
/// blocks of [`ROW_PARTICLES_PER_TASK`] particles, each with its particles (for parallel
/// passes over disjoint rows).
fn row_blocks<'a, T>(start: &[usize], mut values: &'a mut [T]) -> Vec<(std::ops::Range<usize>, &'a mut [T])> {
    let n = start.len().saturating_sub(1);
    let absent = values.is_empty();
    let mut out = Vec::new();
    for first in (0..n).step_by(ROW_PARTICLES_PER_TASK) {
        let last = (first + ROW_PARTICLES_PER_TASK).min(n);
        let len = if absent { 0 } else { start[last] - start[first] };
        let (block, rest) = std::mem::take(&mut values).split_at_mut(len);
        out.push((first..last, block));
        values = rest;
    }
    out
}

/// `f(i, &mut x[i])` for every index `i` of `at` (ascending), in parallel over blocks of
/// [`ROW_PARTICLES_PER_TASK`] entries of `x`: an element-wise pass over the operator's support
/// (particle indices into a full field, or places into a [`Compact`] vector), the same bits on
/// any thread count.
fn for_each_at<T: Send>(at: &[u32], x: &mut [T], f: impl Fn(usize, &mut T) + Sync) {
    x.par_chunks_mut(ROW_PARTICLES_PER_TASK).enumerate().for_each(|(b, block)| {
        let first = b * ROW_PARTICLES_PER_TASK;
        let lo = at.partition_point(|&i| (i as usize) < first);
        let hi = at.partition_point(|&i| (i as usize) < first + block.len());
        for &i in &at[lo..hi] {
            f(i as usize, &mut block[i as usize - first]);
        }
    });
}

/// `Σ c S r̂` over the pairs `row` of `rows`: the constant part of the reconstructed drag
/// `-c ((v_a - v_j)·r̂ - S) r̂` (antisymmetric pair by pair, so momentum-free).
fn reconstruction_accel(rows: &PairRows, row: std::ops::Range<usize>) -> Vec3 {
    let mut acc = [0.0; 3];
    for ((c, s), rhat) in rows.c[row.clone()].iter().zip(&rows.recon[row.clone()]).zip(&rows.rhat[row]) {
        for d in 0..3 {
            acc[d] += c * s * rhat[d];
        }
    }
    acc
}

/// `-Σ c ((y_a - y_j)·r̂) r̂` over the pairs `row` of `rows`, with the coefficients `coef` (the
/// rows' own `c`, or Newton's; one per pair); `y_j` is `partner[at[r]]` (`at`: each pair's
/// partner's place in the partner phase's vector).
#[inline(always)]
fn pair_accel(
    rows: &PairRows,
    coef: &[f64],
    at: &[u32],
    row: std::ops::Range<usize>,
    ya: Vec3,
    partner: &[Vec3],
) -> Vec3 {
    let mut acc = [0.0; 3];
    let pairs = at[row.clone()].iter().zip(&rows.rhat[row.clone()]).zip(&coef[row]);
    for ((&j, rhat), c) in pairs {
        let yj = partner[j as usize];
        let w = (ya[0] - yj[0]) * rhat[0] + (ya[1] - yj[1]) * rhat[1] + (ya[2] - yj[2]) * rhat[2];
        let cw = c * w;
        for d in 0..3 {
            acc[d] -= cw * rhat[d];
        }
    }
    acc
}

/// Newton coefficients `c (1 + d ln c/d ln w)` of every pair of an [`Operator`], one per
/// pair of each species' rows (8 bytes a pair beside the rows' 4 + 24 + 8 + 8 and the
/// partner's 4-byte place).
struct Jacobian {
    gas: Vec<Vec<f64>>,
    dust: Vec<Vec<f64>>,
}

impl Jacobian {
    /// Storage for the Newton coefficients of `op`'s pairs, reusing its spare storage (the
    /// values are stale until a refresh writes them: those of the rows a rank refreshes, the
    /// only ones it reads).
    fn like(op: &mut Operator) -> Self {
        let mut spare = std::mem::take(&mut op.spare_jac).into_iter();
        let mut sized = |rows: &Vec<PairRows>| -> Vec<Vec<f64>> {
            let size = |r: &PairRows| {
                let mut v = spare.next().unwrap_or_default();
                grow_for_overwrite(&mut v, r.pairs(), 0.0);
                v
            };
            rows.iter().map(size).collect()
        };
        Jacobian { gas: sized(&op.gas), dust: sized(&op.dust) }
    }
}

/// `x + s y` of one particle.
fn axpy_one(x: Vec3, s: f64, y: Vec3) -> Vec3 {
    [x[0] + s * y[0], x[1] + s * y[1], x[2] + s * y[2]]
}

/// `x + s y` (in parallel: element by element, so the same bits on any thread count).
pub(super) fn axpy(x: &Field, s: f64, y: &Field) -> Field {
    let term = |a: &Vec3, b: &Vec3| axpy_one(*a, s, *b);
    x.iter()
        .zip(y)
        .map(|(xs, ys)| xs.par_iter().with_min_len(ROW_PARTICLES_PER_TASK).zip(ys).map(|(a, b)| term(a, b)).collect())
        .collect()
}

/// A field of `like`'s shape whose values are unspecified (here zero): storage for a result
/// that a pass writes where it is read.
fn field_like(like: &Field) -> Field {
    like.iter().map(|p| vec![[0.0; 3]; p.len()]).collect()
}

impl Simulation {
    /// The pair lists of the linear operator with t_s frozen at `v_ref`, for every particle
    /// (all active: a global step, or the exponential drag).
    pub(super) fn operator(&self, v_ref: &Field) -> Operator {
        self.build_operator(v_ref, false, SpareRows::default())
    }

    /// The pair lists of the linear operator with t_s frozen at `v_ref`. They are found for
    /// the active particles; with `complete`, every inactive particle is then given the
    /// reverse of its active partners' pairs (`r̂ → -r̂`, the partner's mass in the
    /// coefficient), so that the operator stays symmetric and every pair with an active member
    /// is present on both sides.
    /// The operator's storage is `spare`'s where it has some.
    fn build_operator(&self, v_ref: &Field, complete: bool, mut spare: SpareRows) -> Operator {
        let c_iso = self.gas_c_iso();
        let (gas, dust_sides) = self.drag_sides(&c_iso, v_ref, v_ref, v_ref);
        let spare_lists = std::sync::Mutex::new(spare.lists);
        let mut op = Operator {
            gas: Vec::new(),
            dust: Vec::new(),
            shares: Default::default(),
            spare_jac: spare.jac,
            spare_lists: Vec::new(),
        };
        let recon = self.drag.reconstruct;
        crate::with_kernel!(self.cfg.sph.kernel, K => {
            for (k, (d, dust)) in self.dust.iter().zip(&dust_sides).enumerate() {
                let (grain, prm) = (&d.grain, &self.drag);
                let g = loops::drag_pair_lists::<K>(&gas, dust, true, &self.domain, grain, prm, &spare_lists);
                let dd = loops::drag_pair_lists::<K>(dust, &gas, false, &self.domain, grain, prm, &spare_lists);
                let (gp, dp) = (&self.particles, &self.dust[k].particles);
                // the two sides side by side (each has serial parts)
                let (to_dust, to_gas) = match complete {
                    true => rayon::join(|| Reverses::of(&g, gp, dp), || Reverses::of(&dd, dp, gp)),
                    false => (Reverses::none(dp.len()), Reverses::none(gp.len())),
                };
                let mut gas_rows = spare.rows.pop().unwrap_or_default();
                let mut dust_rows = spare.rows.pop().unwrap_or_default();
                rayon::join(
                    || gas_rows.fill(&g, &dd, &to_gas, recon),
                    || dust_rows.fill(&dd, &g, &to_dust, recon),
                );
                op.gas.push(gas_rows);
                op.dust.push(dust_rows);
                let mut pool = spare_lists.lock().expect("the spare pair storage");
                pool.extend(g.into_storage().into_iter().chain(dd.into_storage()));
            }
        });
        op.spare_lists = spare_lists.into_inner().expect("the spare pair storage");
        op
    }

    /// Refresh the non-linear stopping time of every pair of this rank's members of the
    /// support (`PhaseShare::mine`: the only rows its products read) at the velocities `v_ref`,
    /// with no neighbour search (the pair lists keep their geometry), and with `jac` each such
    /// pair's Newton coefficient `c (1 + d ln c/d ln w)` ([`crate::drag::refreshed_coefficient`]). Returns the refreshed operator's drag
    /// accelerations of `v_ref`, the same bits as [`Self::apply_on_support`]`(op, v_ref)`, found
    /// in the same pass.
    fn refresh_operator(&self, op: &mut Operator, mut jac: Option<&mut Jacobian>, v_ref: &Compact) -> Compact {
        let c_iso = self.gas_c_iso();
        let gas = &self.particles;
        // the shares are taken out of `op` while its rows are refreshed (made first if need be)
        self.operator_shares(op);
        let shares = std::mem::take(&mut op.shares);
        let sh = shares.get().expect("the operator's shares, made just above");
        let mut accel = self.zero_on_support_of(sh);
        for k in 0..self.dust.len() {
            let (grain, dust) = (&self.dust[k].grain, &self.dust[k].particles);
            let site = |j: usize| dust.rho_gas_site.get(j).copied().unwrap_or(0.0);
            let medium = |a: usize, j: usize| PairMedium::of(&self.drag, gas.rho[a], c_iso[a], dust.rho[j], site(j));
            // gas a with dust partner j, then dust j with gas partner a
            let (to_dust, to_gas) = (&sh.gas_partner[k], &sh.dust_partner[k]);
            let gas_side = |a: usize, s: usize, j: usize, r: usize| {
                (medium(a, j), crate::vec3::sub(v_ref[0][s], v_ref[k + 1][to_dust[r] as usize]))
            };
            let dust_side = |j: usize, s: usize, a: usize, r: usize| {
                (medium(a, j), crate::vec3::sub(v_ref[k + 1][s], v_ref[0][to_gas[r] as usize]))
            };
            let (gas_share, dust_share) = (&sh.phases[0], &sh.phases[k + 1]);
            let jac_gas = jac.as_deref_mut().map(|j| &mut j.gas[k]);
            let on_gas = refresh_rows(&mut op.gas[k], jac_gas, &gas_share.mine, grain, &self.drag, |a, m, j, r| {
                gas_side(a, gas_share.mine_at[m] as usize, j, r)
            });
            // as `apply_operator_into` sums them: per gas particle, species by species from 0
            for (&s, x) in gas_share.mine_at.iter().zip(&on_gas) {
                let a = &mut accel[0][s as usize];
                for d in 0..3 {
                    a[d] += x[d];
                }
            }
            let jac_dust = jac.as_deref_mut().map(|j| &mut j.dust[k]);
            let on_dust = refresh_rows(&mut op.dust[k], jac_dust, &dust_share.mine, grain, &self.drag, |j, m, a, r| {
                dust_side(j, dust_share.mine_at[m] as usize, a, r)
            });
            for (&s, x) in dust_share.mine_at.iter().zip(on_dust) {
                accel[k + 1][s as usize] = x;
            }
        }
        op.shares = shares;
        // fixed particles feel no drag (`apply_operator_into`)
        for (k, field) in accel.iter_mut().enumerate() {
            let (share, fixed) = (&self.operator_shares(op).phases[k], &self.phase(k).fixed);
            for (&i, a) in share.support.iter().zip(field.iter_mut()) {
                if fixed[i as usize] {
                    *a = [0.0; 3];
                }
            }
            self.complete_on_support(op, k, field);
        }
        accel
    }

    /// Multiply every pair's coefficient, and the geometry its refreshes start from, by its
    /// individual-step length `Δt_aj` (see the module doc) at `tick` (ticks of `tau`), so that
    /// the solve takes a unit step.
    fn scale_by_pair_steps(&self, op: &mut Operator, tick: u64, tau: f64) {
        let live_active = |p: &crate::particles::Particles, i: usize| p.active[i] && !p.fixed[i];
        let pair_dt = |g: usize, d: &crate::particles::Particles, j: usize| {
            let gas = &self.particles;
            if live_active(gas, g) || live_active(d, j) {
                (tick - gas.step_ticks[g][0].max(d.step_ticks[j][0])) as f64 * tau
            } else {
                0.0
            }
        };
        for k in 0..self.dust.len() {
            let d = &self.dust[k].particles;
            op.gas[k].for_each_pair_mut(|a, j, c, geom| {
                let dt = pair_dt(a, d, j);
                *c *= dt;
                *geom *= dt;
            });
            op.dust[k].for_each_pair_mut(|j, a, c, geom| {
                let dt = pair_dt(a, d, j);
                *c *= dt;
                *geom *= dt;
            });
        }
    }

    /// `Δu` of the gas on the operator's support from its pairs (coefficients already
    /// multiplied by their step lengths): `Σ c w' w̄`, `w'` from `v_new`, `w̄` from `v_mid`
    /// (vectors on the support).
    fn pair_heating(&self, op: &Operator, v_new: &Compact, v_mid: &Compact) -> Vec<f64> {
        let proj = |x: Vec3, y: Vec3, r: Vec3| (x[0] - y[0]) * r[0] + (x[1] - y[1]) * r[1] + (x[2] - y[2]) * r[2];
        let shares = self.operator_shares(op);
        let gas = &shares.phases[0];
        let mut du = vec![0.0; gas.support.len()];
        for_each_at(&gas.mine_at, &mut du, |s, du| {
            let a = gas.support[s] as usize;
            for (k, rows) in op.gas.iter().enumerate() {
                for r in rows.row(a) {
                    let (j, rhat) = (shares.gas_partner[k][r] as usize, rows.rhat[r]);
                    *du +=
                        rows.c[r] * proj(v_new[0][s], v_new[k + 1][j], rhat) * proj(v_mid[0][s], v_mid[k + 1][j], rhat);
                }
            }
        });
        self.complete_on_support(op, 0, &mut du);
        du
    }

    /// The individual-step implicit drag at `tick`: every pair with an active member acts over
    /// its own `Δt_aj`, from the current velocities `v0` (the inactive particles' predicted
    /// ones: the caller's copy of every phase's); returns the new velocities and heats the gas.
    pub(super) fn implicit_drag_pairs(&mut self, tick: u64, tau: f64, v0: &Field) -> Result<Field, EngineError> {
        let spare = std::mem::take(&mut self.spare_rows);
        let mut op = self.build_operator(v0, true, spare);
        self.scale_by_pair_steps(&mut op, tick, tau);
        let (v_new, _) = self.backward_euler_solve(&mut op, 1.0, v0)?;
        if self.eos.evolves_u() {
            let du = self.pair_heating(&op, &v_new, &midpoint(&self.on_support(&op, v0), &v_new));
            for (&i, d) in self.operator_shares(&op).phases[0].support.iter().zip(&du) {
                if !self.particles.fixed[i as usize] {
                    self.particles.u[i as usize] += d;
                }
            }
        }
        let v_new = self.with_support(&op, &v_new, v0.clone());
        let rows = op.gas.into_iter().chain(op.dust).collect();
        self.spare_rows = SpareRows { rows, jac: op.spare_jac, lists: op.spare_lists };
        Ok(v_new)
    }

    /// Per phase, who the operator acts on and how the ranks share them (collective the
    /// first time, with divided memory).
    fn operator_shares<'a>(&self, op: &'a Operator) -> &'a Shares {
        op.shares.get_or_init(|| {
            let gas: Vec<u64> =
                (0..self.particles.len()).map(|a| op.gas.iter().map(|r| r.row(a).len() as u64).sum()).collect();
            let dust = op.dust.iter().map(|r| (0..r.len()).map(|j| r.row(j).len() as u64).collect());
            let phases: Vec<PhaseShare> = std::iter::once(gas)
                .chain(dust)
                .enumerate()
                .map(|(k, mut weights): (usize, Vec<u64>)| {
                    let plan = self.phase_tree(k).halo.clone();
                    if let Some(plan) = &plan {
                        self.team.complete_halo(plan, &[], &mut weights);
                    }
                    let cut = self.team.cut(&weights);
                    let with_pairs = |r: std::ops::Range<usize>| -> Vec<u32> {
                        r.filter(|&i| weights[i] > 0).map(|i| i as u32).collect()
                    };
                    let support = with_pairs(0..weights.len());
                    let mine =
                        with_pairs(plan.as_ref().map_or_else(|| cut[self.team.rank()].clone(), |p| p.own.clone()));
                    let summed = if plan.is_some() { mine.clone() } else { support.clone() };
                    let paired = weights.iter().map(|&w| w > 0).collect();
                    let mut position = vec![OUTSIDE; weights.len()];
                    for (s, &i) in support.iter().enumerate() {
                        position[i as usize] = s as u32;
                    }
                    let places = |list: &[u32]| list.iter().map(|&i| position[i as usize]).collect();
                    let (mine_at, summed_at) = (places(&mine), places(&summed));
                    PhaseShare { weights, paired, cut, support, mine, summed, position, mine_at, summed_at }
                })
                .collect();
            let layout = self.sum_layout(&phases.iter().map(|s| s.summed.len()).collect::<Vec<_>>());
            let own: Vec<_> = (0..phases.len()).map(|k| self.own_particles(k)).collect();
            let own_layout = self.sum_layout(&own.iter().map(|r| r.len()).collect::<Vec<_>>());
            let partners = |rows: &PairRows, to: &PhaseShare| -> Vec<u32> {
                let j = &rows.j[..rows.pairs()];
                j.par_iter().with_min_len(ROW_PARTICLES_PER_TASK).map(|&j| to.position[j as usize]).collect()
            };
            let gas_partner: Vec<Vec<u32>> =
                op.gas.iter().enumerate().map(|(k, r)| partners(r, &phases[k + 1])).collect();
            let dust_partner: Vec<Vec<u32>> = op.dust.iter().map(|r| partners(r, &phases[0])).collect();
            // the pair lists are symmetric, so the rows a rank reads have every partner in the support
            debug_assert!(op
                .gas
                .iter()
                .zip(&gas_partner)
                .all(|(r, at)| phases[0].mine.iter().all(|&i| { r.row(i as usize).all(|p| at[p] != OUTSIDE) })));
            debug_assert!(op.dust.iter().zip(&dust_partner).enumerate().all(|(k, (r, at))| {
                phases[k + 1].mine.iter().all(|&i| r.row(i as usize).all(|p| at[p] != OUTSIDE))
            }));
            Shares { phases, layout, own, own_layout, gas_partner, dust_partner }
        })
    }

    /// With more than one rank, give every rank the entries of `values` (phase `k`'s, on the
    /// operator's support) that the others computed: each rank computes its members of the
    /// support (`PhaseShare::mine`), and the others' are exchanged: with divided memory each
    /// halo copy receives its owner's entry, otherwise each rank's range is sent to every
    /// other (collective then).
    fn complete_on_support<T: crate::comm::Words + Copy + Default>(&self, op: &Operator, k: usize, values: &mut [T]) {
        if self.team.size() == 1 {
            return;
        }
        let s = &self.operator_shares(op).phases[k];
        let mut full = vec![T::default(); s.weights.len()];
        for (&i, v) in s.support.iter().zip(values.iter()) {
            full[i as usize] = *v;
        }
        match &self.phase_tree(k).halo {
            Some(plan) => self.team.complete_halo(plan, &s.paired, &mut full),
            None => self.team.complete_ranges(&s.cut, &s.weights, &mut full),
        }
        for (&i, v) in s.support.iter().zip(values.iter_mut()) {
            *v = full[i as usize];
        }
    }

    /// `values` of `op`'s support members, as [`Compact`] vectors.
    fn on_support(&self, op: &Operator, values: &Field) -> Compact {
        let shares = &self.operator_shares(op).phases;
        shares.iter().zip(values).map(|(s, v)| s.support.iter().map(|&i| v[i as usize]).collect()).collect()
    }

    /// Zero vectors on `op`'s support.
    fn zero_on_support(&self, op: &Operator) -> Compact {
        self.zero_on_support_of(self.operator_shares(op))
    }

    /// Zero vectors on the support of `shares`.
    fn zero_on_support_of(&self, shares: &Shares) -> Compact {
        shares.phases.iter().map(|s| vec![[0.0; 3]; s.support.len()]).collect()
    }

    /// `outside` with its entries on `op`'s support replaced by those of `on`.
    fn with_support(&self, op: &Operator, on: &Compact, mut outside: Field) -> Field {
        for (k, share) in self.operator_shares(op).phases.iter().enumerate() {
            for_each_at(&share.support, &mut outside[k], |i, x| *x = on[k][share.position[i] as usize]);
        }
        outside
    }

    /// Entry `i` of phase `k` of a vector that is `on` on `op`'s support and `outside` elsewhere.
    fn entry(&self, op: &Operator, on: &Compact, outside: &Field, k: usize, i: usize) -> Vec3 {
        match self.operator_shares(op).phases[k].position[i] {
            OUTSIDE => outside[k][i],
            s => on[k][s as usize],
        }
    }

    /// The drag accelerations of the velocity field `y` under the cached operator (zero
    /// outside its support).
    pub(super) fn apply_operator(&self, op: &Operator, y: &Field) -> Field {
        let on = self.apply_on_support(op, &self.on_support(op, y));
        self.with_support(op, &on, field_like(y))
    }

    /// The drag accelerations of `y` (on the support, where alone the operator acts).
    fn apply_on_support(&self, op: &Operator, y: &Compact) -> Compact {
        let mut out = self.zero_on_support(op);
        self.apply_operator_into(op, None, y, &mut out);
        out
    }

    /// [`Self::apply_on_support`] into `out`. Each rank computes its share of the support (by
    /// pair count), and one exchange per phase completes it (`crate::comm`).
    /// With `jac`, the pairs take its Newton coefficients.
    fn apply_operator_into(&self, op: &Operator, jac: Option<&Jacobian>, y: &Compact, out: &mut Compact) {
        let shares = self.operator_shares(op);
        let (gas_share, gas_fixed) = (&shares.phases[0], &self.particles.fixed);
        let gas_of = |s: usize| {
            let a = gas_share.support[s] as usize;
            let mut acc = [0.0; 3];
            if !gas_fixed[a] {
                for (k, rows) in op.gas.iter().enumerate() {
                    let coef = jac.map_or(&rows.c[..], |j| &j.gas[k][..]);
                    let s = pair_accel(rows, coef, &shares.gas_partner[k], rows.row(a), y[0][s], &y[k + 1]);
                    for d in 0..3 {
                        acc[d] += s[d];
                    }
                }
            }
            acc
        };
        for_each_at(&gas_share.mine_at, &mut out[0], |s, o| *o = gas_of(s));
        for (k, rows) in op.dust.iter().enumerate() {
            let (share, fixed) = (&shares.phases[k + 1], &self.dust[k].particles.fixed);
            let coef = jac.map_or(&rows.c[..], |jc| &jc.dust[k][..]);
            let partner = &shares.dust_partner[k];
            let dust_of = |s: usize| {
                let j = share.support[s] as usize;
                if fixed[j] {
                    [0.0; 3]
                } else {
                    pair_accel(rows, coef, partner, rows.row(j), y[k + 1][s], &y[0])
                }
            };
            for_each_at(&share.mine_at, &mut out[k + 1], |s, o| *o = dust_of(s));
        }
        for (k, field) in out.iter_mut().enumerate() {
            self.complete_on_support(op, k, field);
        }
    }

    /// `<x, y> = Σ m x·y` over every particle, in the order of [`Simulation::ordered_sum`]
    /// (with divided memory over each rank's own particles, put together: collective). The
    /// layout is `op`'s, found once per solve.
    pub(super) fn dot(&self, op: &Operator, x: &Field, y: &Field) -> f64 {
        let shares = self.operator_shares(op);
        self.ordered_sum(&shares.own_layout, |k, j| self.mass_weighted(k, shares.own[k].start + j, x, y))
    }

    /// `<x, y>` of vectors on the operator's support (equal to [`Self::dot`] of the fields
    /// that vanish outside it), in the order of [`Simulation::ordered_sum`] (collective with
    /// divided memory).
    fn dot_on_support(&self, op: &Operator, x: &Compact, y: &Compact) -> f64 {
        let shares = self.operator_shares(op);
        self.ordered_sum(&shares.layout, |k, j| {
            let (i, s) = (shares.phases[k].summed[j] as usize, shares.phases[k].summed_at[j] as usize);
            self.mass_weighted_of(k, i, x[k][s], y[k][s])
        })
    }

    /// Per phase, the sums of `term(k, i)` over each chunk of [`crate::comm::SUM_CHUNK`] own
    /// particles, each from zero in particle order: the chunks of [`Self::dot`]'s ordered sum
    /// on one process (the whole phase, in parallel).
    fn own_chunk_sums(&self, op: &Operator, term: impl Fn(usize, usize) -> f64 + Sync) -> Vec<Vec<f64>> {
        let own = &self.operator_shares(op).own;
        own.iter()
            .enumerate()
            .map(|(k, r)| {
                let chunks = r.len().div_ceil(crate::comm::SUM_CHUNK);
                (0..chunks).into_par_iter().map(|c| self.own_chunk_sum(op, k, c, &term)).collect()
            })
            .collect()
    }

    /// The sum of `term(k, i)` over chunk `c` of phase `k`'s own particles, from zero in order.
    fn own_chunk_sum(&self, op: &Operator, k: usize, c: usize, term: &impl Fn(usize, usize) -> f64) -> f64 {
        let own = &self.operator_shares(op).own[k];
        let first = own.start + c * crate::comm::SUM_CHUNK;
        (first..(first + crate::comm::SUM_CHUNK).min(own.end)).fold(0.0, |s, i| s + term(k, i))
    }

    /// `Σ term(k, i)` over every own particle, the same bits as [`Self::dot`]'s ordered sum,
    /// for terms that outside the chunks holding the operator's support are those `base`
    /// summed (its [`Self::own_chunk_sums`]), or zero without a base: only the chunks with a
    /// member of the support are summed again (a step end with few active particles does
    /// not pass over every particle). With divided memory, the ordered sum itself.
    fn dot_near_support(
        &self,
        op: &Operator,
        base: Option<&[Vec<f64>]>,
        term: impl Fn(usize, usize) -> f64 + Sync,
    ) -> f64 {
        let shares = self.operator_shares(op);
        if !shares.own_layout.is_local() {
            return self.ordered_sum(&shares.own_layout, |k, j| term(k, shares.own[k].start + j));
        }
        let chunk = crate::comm::SUM_CHUNK;
        let mut total = 0.0;
        for (k, own) in shares.own.iter().enumerate() {
            let mut touched: Vec<usize> = shares.phases[k]
                .support
                .iter()
                .filter(|&&i| own.contains(&(i as usize)))
                .map(|&i| (i as usize - own.start) / chunk)
                .collect();
            touched.dedup();
            let again: Vec<f64> = touched.par_iter().map(|&c| self.own_chunk_sum(op, k, c, &term)).collect();
            let mut next = touched.iter().zip(again).peekable();
            for c in 0..own.len().div_ceil(chunk) {
                let s = match next.next_if(|(&t, _)| t == c) {
                    Some((_, s)) => s,
                    None => base.map_or(0.0, |b| b[k][c]),
                };
                total += s;
            }
        }
        total
    }

    /// `m x·y` of particle `i` of phase `k`.
    fn mass_weighted(&self, k: usize, i: usize, x: &Field, y: &Field) -> f64 {
        self.mass_weighted_of(k, i, x[k][i], y[k][i])
    }

    /// `m a·b` of particle `i` of phase `k`, for vectors made on the fly.
    fn mass_weighted_of(&self, k: usize, i: usize, a: Vec3, b: Vec3) -> f64 {
        self.phase(k).m[i] * crate::vec3::dot(a, b)
    }

    /// `x ← x + s y` (vectors on the support).
    fn axpy_on_support(x: &mut Compact, s: f64, y: &Compact) {
        Self::update_on_support(x, y, |xi, yi| axpy_one(xi, s, yi));
    }

    /// `y ← x + s y` (vectors on the support).
    fn xpay_on_support(x: &Compact, s: f64, y: &mut Compact) {
        Self::update_on_support(y, x, |yi, xi| axpy_one(xi, s, yi));
    }

    /// `out_i ← f(out_i, other_i)` element by element (in parallel: the same bits on any
    /// thread count).
    fn update_on_support(out: &mut Compact, other: &Compact, f: impl Fn(Vec3, Vec3) -> Vec3 + Sync) {
        for (out, other) in out.iter_mut().zip(other) {
            let blocks = out.par_chunks_mut(ROW_PARTICLES_PER_TASK).zip(other.par_chunks(ROW_PARTICLES_PER_TASK));
            blocks.for_each(|(o, b)| o.iter_mut().zip(b).for_each(|(oi, bi)| *oi = f(*oi, *bi)));
        }
    }

    /// The reconstruction's constant accelerations (zero for fixed particles and outside the
    /// operator's support).
    pub(super) fn reconstruction_field(&self, op: &Operator) -> Field {
        let on = self.reconstruction_on_support(op);
        let zero: Field = (0..1 + self.dust.len()).map(|k| vec![[0.0; 3]; self.phase(k).len()]).collect();
        self.with_support(op, &on, zero)
    }

    /// [`Self::reconstruction_field`] on the operator's support.
    fn reconstruction_on_support(&self, op: &Operator) -> Compact {
        let shares = self.operator_shares(op);
        let mut out = self.zero_on_support(op);
        for (k, field) in out.iter_mut().enumerate() {
            let share = &shares.phases[k];
            let (fixed, rows) = (&self.phase(k).fixed, if k == 0 { &op.gas[..] } else { &op.dust[k - 1..k] });
            for_each_at(&share.mine_at, field, |s, o| {
                let a = share.support[s] as usize;
                if !fixed[a] {
                    for r in rows {
                        let s = reconstruction_accel(r, r.row(a));
                        for d in 0..3 {
                            o[d] += s[d];
                        }
                    }
                }
            });
            self.complete_on_support(op, k, field);
        }
        out
    }

    /// `A p = p - Δt a_drag(p)` into `ap` (vectors on the support).
    fn apply_a_into(&self, dt: f64, op: &Operator, jac: Option<&Jacobian>, p: &Compact, ap: &mut Compact) {
        self.apply_operator_into(op, jac, p, ap);
        Self::xpay_on_support(p, -dt, ap);
    }

    /// CG for `(I + Δt M⁻¹ L) v' = v0` (+ the reconstruction's constant part) with `L` = `op`,
    /// to the residual `tol · scale` (`scale` the norm of `v0`), on the operator's support
    /// (`v0` there; elsewhere the solution is `v0` itself).
    /// With `start`, CG starts from its vector (a Picard iteration's previous solution) instead
    /// of `v0`, whose drag accelerations come with it.
    fn solve_with_operator(
        &self,
        op: &Operator,
        dt: f64,
        v0: &Compact,
        start: Option<(&Compact, Compact)>,
        tol: f64,
        scale: f64,
    ) -> Result<Compact, EngineError> {
        // from x0 with its drag accelerations (given, or found here)
        let (x0, a_drag) = match start {
            Some((x0, a)) => (x0, a),
            None => (v0, self.apply_on_support(op, v0)),
        };
        let x = x0.clone();
        // A v' = b with b = v0 (+ Δt a_S, the reconstruction's constant part);
        // r = b - A x0 = (v0 - x0) + Δt (a_drag(x0) + a_S)
        let forcing = match self.drag.reconstruct {
            true => axpy(&a_drag, 1.0, &self.reconstruction_on_support(op)),
            false => a_drag,
        };
        let r = axpy(&axpy(v0, -1.0, x0), dt, &forcing);
        Ok(self.cg(op, None, dt, x, r, scale, tol)?.0)
    }

    /// CG for `(I + Δt M⁻¹ L) x' = b` with `L` = `op` (with `jac`, its Newton coefficients),
    /// from `x` with the residual `r = b - A x`, vectors on the operator's support, until
    /// `|r| <= tol · scale`; returns the solution and the iterations it took.
    #[allow(clippy::too_many_arguments)]
    fn cg(
        &self,
        op: &Operator,
        jac: Option<&Jacobian>,
        dt: f64,
        mut x: Compact,
        mut r: Compact,
        scale: f64,
        tol: f64,
    ) -> Result<(Compact, usize), EngineError> {
        let mut p = r.clone();
        let mut ap = field_like(&r);
        let mut rr = self.dot_on_support(op, &r, &r);
        for iterations in 0..CG_MAX_ITER {
            if rr.sqrt() <= tol * scale {
                return Ok((x, iterations));
            }
            self.apply_a_into(dt, op, jac, &p, &mut ap);
            let alpha = rr / self.dot_on_support(op, &p, &ap);
            Self::axpy_on_support(&mut x, alpha, &p);
            Self::axpy_on_support(&mut r, -alpha, &ap);
            let rr_new = self.dot_on_support(op, &r, &r);
            Self::xpay_on_support(&r, rr_new / rr, &mut p);
            rr = rr_new;
        }
        Err(EngineError::Setup(format!(
            "the implicit drag solve did not converge in {CG_MAX_ITER} iterations (residual {:.2e})",
            rr.sqrt() / scale
        )))
    }

    /// One backward-Euler drag step of length `dt`, applied to every phase (with heating).
    pub(super) fn implicit_drag(&mut self, dt: f64) -> Result<(), EngineError> {
        let v0 = self.velocity_field();
        let mut op = self.operator(&v0);
        let (v_new, v_ref) = self.backward_euler_solve(&mut op, dt, &v0)?;
        let (v_new, v_ref) = (self.with_support(&op, &v_new, v0.clone()), self.with_support(&op, &v_ref, v0.clone()));
        let w = v_new.clone();
        self.finish_operator_drag(dt, &w, &v_ref, &v0, v_new);
        Ok(())
    }

    /// The backward-Euler solve from `v0` with the operator (built at `v0`); for non-linear
    /// laws, iterated to the solution of the non-linear system by Newton's method or Picard
    /// iteration ([`Self::nonlinear_solve`]). Returns the solution and the velocities the
    /// final stopping times were taken at, on the operator's support (elsewhere both are `v0`).
    fn backward_euler_solve(&self, op: &mut Operator, dt: f64, v0: &Field) -> Result<(Compact, Compact), EngineError> {
        if matches!(self.drag.law, DragLaw::ConstantK | DragLaw::ConstantTs) {
            let scale = self.dot(op, v0, v0).sqrt().max(1e-300);
            let v0_on = self.on_support(op, v0);
            return Ok((self.solve_with_operator(op, dt, &v0_on, None, CG_TOL, scale)?, v0_on));
        }
        let newton = self.drag.nonlinear_solver == NonlinearSolver::Newton
            && self.drag.drag_speed == DragSpeed::Projected
            && !self.drag.reconstruct;
        self.nonlinear_solve(op, dt, v0, newton)
    }

    /// The non-linear backward-Euler system `v + Δt M⁻¹ L(v) v = v0`, from the solve with the
    /// stopping times at `v0`, by Newton's method or by Picard iteration; either way it stops
    /// when the velocities change by less than `PICARD_TOL`. The answer must solve the linear
    /// system of the operator's coefficients to `CG_TOL` (so that the heating's pair energies
    /// are exact for the velocities returned): the converged iterate when it already does
    /// (checked by one operator product: the usual case with Newton, whose last solve is to
    /// `CG_TOL` and whose linearisation differs from those coefficients by `d ln c/d ln w`
    /// times the last change), otherwise a last solve with the stopping times refreshed at
    /// the converged velocities.
    ///
    /// **Picard** freezes the stopping times at the last iterate `v_k` and solves
    /// `(I + Δt M⁻¹ L(v_k)) v_{k+1} = v0`: linear convergence, about a factor 20 per iteration
    /// in the disc. **Newton** linearises the pair drag `c(w) w` along r̂ about `w_k`: with the
    /// Jacobian `L_N` of coefficients `c (1 + d ln c/d ln w)` (symmetric and positive, so CG
    /// solves it as it does `L`), `(I + Δt M⁻¹ L_N) v_{k+1} = v0 + Δt M⁻¹ (L_N - L) v_k`, where
    /// `-M⁻¹ L y` is the operator's acceleration of `y`: quadratic convergence, three solves
    /// instead of eight. Every iterate of either keeps the total momentum of `v0` (each solve
    /// does, and the Newton right-hand side adds a pairwise, momentum-free term).
    ///
    /// The iterations are inexact (Dembo, Eisenstat & Steihaug 1982): a solve whose result
    /// is about to be refreshed need only be as accurate as the next change, so Picard takes
    /// `CG_FORCING` times the last change as its CG tolerance and Newton `CG_FORCING` times its
    /// square (Newton's next change), within `[CG_TOL, PICARD_FIRST_TOL]`; convergence needs a
    /// change below `PICARD_TOL` from a solve at least that tight (a loose solve may return at
    /// once). Should Newton's change ever grow (a Stokes regime boundary), the iteration
    /// continues by Picard. Once a Newton solve to `CG_TOL` takes no CG iteration, its start
    /// is the answer (the closing solve would return it unchanged).
    fn nonlinear_solve(
        &self,
        op: &mut Operator,
        dt: f64,
        v0: &Field,
        newton: bool,
    ) -> Result<(Compact, Compact), EngineError> {
        let mut jac = newton.then(|| Jacobian::like(op));
        let solved = self.nonlinear_iterations(op, jac.as_mut(), dt, v0, newton);
        if let Some(jac) = jac {
            op.spare_jac = jac.gas.into_iter().chain(jac.dust).collect();
        }
        solved
    }

    /// [`Self::nonlinear_solve`]'s iterations, with `jac` for Newton's.
    fn nonlinear_iterations(
        &self,
        op: &mut Operator,
        mut jac: Option<&mut Jacobian>,
        dt: f64,
        v0: &Field,
        newton: bool,
    ) -> Result<(Compact, Compact), EngineError> {
        let mut newton = newton;
        let v0_on = self.on_support(op, v0);
        let mut v_ref = v0_on.clone();
        let mut tol = PICARD_FIRST_TOL;
        // every iterate is v0 outside the support: its norms sum again only the chunks there
        let (v0_sums, v0_norm2) = match self.operator_shares(op).own_layout.is_local() {
            true => {
                let sums = self.own_chunk_sums(op, |k, i| self.mass_weighted(k, i, v0, v0));
                let norm2 = sums.iter().flatten().fold(0.0, |t, s| t + s);
                (sums, norm2)
            }
            false => (Vec::new(), self.dot(op, v0, v0)),
        };
        let scale = v0_norm2.sqrt().max(1e-300);
        let mut v_new = self.solve_with_operator(op, dt, &v0_on, None, tol, scale)?;
        let mut last_change = f64::INFINITY;
        for k in 0..PICARD_MAX_ITER {
            let change2 = self.dot_near_support(op, None, |k, i| {
                let d = axpy_one(self.entry(op, &v_new, v0, k, i), -1.0, self.entry(op, &v_ref, v0, k, i));
                self.mass_weighted_of(k, i, d, d)
            });
            let norm2 = self.dot_near_support(op, Some(&v0_sums), |k, i| {
                let v = self.entry(op, &v_new, v0, k, i);
                self.mass_weighted_of(k, i, v, v)
            });
            let change = change2.sqrt() / norm2.sqrt().max(1e-300);
            // a loose solve may stop at once (change 0) without being converged
            let converged = change <= PICARD_TOL && tol <= PICARD_TOL;
            newton &= change < last_change;
            last_change = change;
            if converged && self.solves_frozen_system(op, dt, &v0_on, &v_new, scale) {
                // the closing refresh and solve would change v_new by less than CG_TOL
                return Ok((v_new, v_ref));
            }
            v_ref = v_new;
            if converged || k + 1 == PICARD_MAX_ITER {
                let a = self.refresh_operator(op, None, &v_ref);
                v_new = self.solve_with_operator(op, dt, &v0_on, Some((&v_ref, a)), CG_TOL, scale)?;
                break;
            }
            match jac.as_deref_mut().filter(|_| newton) {
                Some(jac) => {
                    tol = (CG_FORCING * change * change).clamp(CG_TOL, tol);
                    let a = self.refresh_operator(op, Some(jac), &v_ref);
                    // from v_k the Newton residual is the non-linear one, v0 - v_k + Δt a(v_k)
                    let r = axpy(&axpy(&v0_on, -1.0, &v_ref), dt, &a);
                    let iterations;
                    (v_new, iterations) = self.cg(op, Some(jac), dt, v_ref.clone(), r, scale, tol)?;
                    if iterations == 0 && tol <= CG_TOL {
                        // v_ref solves the system to CG_TOL with its own stopping times: the
                        // closing refresh and solve would give back exactly v_ref
                        return Ok((v_new, v_ref));
                    }
                }
                None => {
                    tol = (CG_FORCING * change).clamp(CG_TOL, tol);
                    let a = self.refresh_operator(op, None, &v_ref);
                    v_new = self.solve_with_operator(op, dt, &v0_on, Some((&v_ref, a)), tol, scale)?;
                }
            }
        }
        Ok((v_new, v_ref))
    }

    /// Whether `v` (on the support; `v0` elsewhere) solves the backward-Euler system of `op`'s
    /// present coefficients (the stopping times of the last refresh) to the closing solve's
    /// tolerance, `|v0 - A v| <= CG_TOL · scale` (+ the reconstruction's constant part): then
    /// `v` is an answer as exact as that solve's, and consistent with the coefficients the
    /// heating takes. One operator product, where the closing refresh and solve would take a
    /// refresh and at least one.
    fn solves_frozen_system(&self, op: &Operator, dt: f64, v0_on: &Compact, v: &Compact, scale: f64) -> bool {
        let a_drag = self.apply_on_support(op, v);
        let forcing = match self.drag.reconstruct {
            true => axpy(&a_drag, 1.0, &self.reconstruction_on_support(op)),
            false => a_drag,
        };
        // r = (v0 - v) + Δt forcing on the support, zero elsewhere
        let r = axpy(&axpy(v0_on, -1.0, v), dt, &forcing);
        let r2 = self.dot_near_support(op, None, |k, i| match self.operator_shares(op).phases[k].position[i] {
            OUTSIDE => 0.0,
            s => self.mass_weighted_of(k, i, r[k][s as usize], r[k][s as usize]),
        });
        r2.sqrt() <= CG_TOL * scale
    }

    /// Set every phase's velocities from `v`.
    pub(super) fn store_velocity_field(&mut self, v: Field) {
        let mut phases = v.into_iter();
        self.particles.v = phases.next().expect("gas");
        for (d, v) in self.dust.iter_mut().zip(phases) {
            d.particles.v = v;
        }
    }

    /// End of an operator drag step whose pair impulses were `-Δt c (w·r̂) r̂` (`w` the field the
    /// operator acted on, t_s from `v_ref`): heat the gas by each pair's share of the kinetic
    /// energy lost (mid-step velocities from `v0` and `v_new`), then store `v_new`.
    pub(super) fn finish_operator_drag(&mut self, dt: f64, w: &Field, v_ref: &Field, v0: &Field, v_new: Field) {
        if self.eos.evolves_u() {
            let heat = self.gas_drag_heating(w, v_ref, &midpoint(v0, &v_new), DragScheme::ImplicitHeating);
            self.heat_gas(dt, &heat);
        }
        self.store_velocity_field(v_new);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SetupName;
    use crate::setups;

    /// The norms summed again only where the operator's support lies are the ordered sums'
    /// bits, for a field equal to the base outside the support and for one vanishing there;
    /// and the shortcut is taken (a base of another field gives another sum).
    #[test]
    fn sums_near_the_support_are_the_ordered_sums_bit_for_bit() {
        let mut cfg = setups::default_config(SetupName::Dustybox);
        cfg.setup.nx = 36;
        let ic = setups::build(&cfg).unwrap();
        let mut sim = Simulation::new(cfg, ic).unwrap();
        for p in sim.phases_mut() {
            let n = p.len();
            for (i, a) in p.active.iter_mut().enumerate() {
                *a = i == 3 || i == n / 2;
            }
        }
        let v0: Field = sim.velocity_field();
        let op = sim.build_operator(&v0, true, SpareRows::default());
        let shares = sim.operator_shares(&op);
        let (mut x, mut z) = (v0.clone(), field_like(&v0));
        for (k, share) in shares.phases.iter().enumerate() {
            let n = sim.phase(k).len();
            assert!(!share.support.is_empty() && share.support.len() < n / 4, "a small support");
            assert!(n > 4 * crate::comm::SUM_CHUNK, "several chunks");
            for &i in &share.support {
                let i = i as usize;
                let d = [(i as f64 * 0.37).sin(), 1e-3 * i as f64, -0.25];
                x[k][i] = axpy_one(x[k][i], 0.1, d);
                z[k][i] = d;
            }
        }
        let sim = &sim;
        fn norm<'a>(sim: &'a Simulation, f: &'a Field) -> impl Fn(usize, usize) -> f64 + Sync + 'a {
            move |k, i| sim.mass_weighted(k, i, f, f)
        }
        let base = sim.own_chunk_sums(&op, norm(sim, &v0));
        let whole = base.iter().flatten().fold(0.0, |t, s| t + s);
        assert_eq!(whole.to_bits(), sim.dot(&op, &v0, &v0).to_bits());
        let near = sim.dot_near_support(&op, Some(&base), norm(sim, &x));
        assert_eq!(near.to_bits(), sim.dot(&op, &x, &x).to_bits());
        let vanishing = sim.dot_near_support(&op, None, norm(sim, &z));
        assert_eq!(vanishing.to_bits(), sim.dot(&op, &z, &z).to_bits());
        let other = sim.own_chunk_sums(&op, norm(sim, &z));
        assert_ne!(
            sim.dot_near_support(&op, Some(&other), norm(sim, &x)).to_bits(),
            near.to_bits(),
            "the base is used"
        );
    }
}
