//! The ranks of a run and what they exchange: the engine's communication interface.
//!
//! Parallelism across processes (MPI, feature `mpi`) is organised as *replicated particles,
//! distributed work*: every rank holds the whole particle state and advances it identically,
//! and every loop over the tree's query groups is shared out along the space-filling curve
//! that orders the particles. The active groups of a loop, in tree (Morton) order, are cut into
//! `size` contiguous runs holding equal numbers of active particles (the work of individual
//! time steps: only the particles whose step ends now are computed), rank `r` computes the
//! `r`-th run, and one all-gather gives every rank the results of the others' active particles.
//! Since each particle's result is computed by the same code from the same neighbours in the
//! same order whichever rank computes it, the run is bit for bit the single-process run for any
//! number of ranks (and any number of threads per rank).
//!
//! The cut is recomputed for every loop from the active flags the ranks share, so the work is
//! rebalanced at every step end with no communication; its measure (active particles per
//! group) is deterministic, so all ranks agree on it. What this design does not do is divide
//! the memory: each rank holds all N particles, so it serves runs that fit one node's memory
//! (2 × 1.25 M particles take about 1.6 GB) on as many ranks as the work per step end keeps
//! busy. Halo exchange and a locally essential tree, for runs larger than one node's memory,
//! are the next stage (docs/mpi.md).
//!
//! Physics code does not see ranks: the loops in `engine::loops` take a [`Team`], ask it for
//! their share of the groups ([`Team::share`]) and hand it their results ([`Team::complete`]).
//! Only the thread that called [`install`] (the main thread) talks to MPI; the rayon workers
//! inside each rank never do.

use crate::density::DensityResult;
use crate::drag::DragSums;
use crate::gravity::GravitySums;
use crate::hydro::HydroSums;
use crate::tree::{GroupWork, Tree};
use crate::vec3::Vec3;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};

/// Terms per chunk of [`Team::ordered_sum`].
pub const SUM_CHUNK: usize = 1024;

/// A group of ranks that can all-gather words.
pub trait Comm: Send + Sync {
    /// This process's rank, 0-based.
    fn rank(&self) -> usize;
    /// The number of ranks.
    fn size(&self) -> usize;
    /// Every rank's `mine`, in rank order (a collective call: every rank must make it).
    fn all_gather(&self, mine: &[f64]) -> Vec<Vec<f64>>;
    /// What every rank sent to this one, in rank order, when rank r sends `to_each[s]` to
    /// rank s (a collective call; `to_each` has `size` entries, this rank's own included). The
    /// default goes through [`Comm::all_gather`] of everything; MPI uses `MPI_Alltoallv`.
    fn all_to_all(&self, to_each: &[Vec<f64>]) -> Vec<Vec<f64>> {
        let (rank, size) = (self.rank(), self.size());
        // lengths first, then the messages, so that each rank can find its own
        let mut mine: Vec<f64> = to_each.iter().map(|m| m.len() as f64).collect();
        to_each.iter().for_each(|m| mine.extend_from_slice(m));
        self.all_gather(&mine)
            .iter()
            .map(|w| {
                let lengths: Vec<usize> = w[..size].iter().map(|&l| l as usize).collect();
                let start = size + lengths[..rank].iter().sum::<usize>();
                w[start..start + lengths[rank]].to_vec()
            })
            .collect()
    }
}

/// One process alone.
#[derive(Clone, Copy, Debug, Default)]
pub struct Serial;

impl Comm for Serial {
    fn rank(&self) -> usize {
        0
    }
    fn size(&self) -> usize {
        1
    }
    fn all_gather(&self, mine: &[f64]) -> Vec<Vec<f64>> {
        vec![mine.to_vec()]
    }
}

/// A value that travels as a fixed number of `f64` words (integers by their bit pattern, so
/// every value arrives exactly).
pub trait Words: Sized {
    /// How many words one value takes.
    const WORDS: usize;
    /// Append the value's words.
    fn put(&self, out: &mut Vec<f64>);
    /// The value from its words (`w.len() == WORDS`).
    fn get(w: &[f64]) -> Self;
}

impl Words for f64 {
    const WORDS: usize = 1;
    fn put(&self, out: &mut Vec<f64>) {
        out.push(*self);
    }
    fn get(w: &[f64]) -> Self {
        w[0]
    }
}

impl Words for u64 {
    const WORDS: usize = 1;
    fn put(&self, out: &mut Vec<f64>) {
        out.push(f64::from_bits(*self));
    }
    fn get(w: &[f64]) -> Self {
        w[0].to_bits()
    }
}

impl Words for u8 {
    const WORDS: usize = 1;
    fn put(&self, out: &mut Vec<f64>) {
        u64::from(*self).put(out);
    }
    fn get(w: &[f64]) -> Self {
        u64::get(w) as u8
    }
}

/// A limiter wake-up: (particle, bin).
impl Words for (u32, u8) {
    const WORDS: usize = 1;
    fn put(&self, out: &mut Vec<f64>) {
        ((u64::from(self.0) << 8) | u64::from(self.1)).put(out);
    }
    fn get(w: &[f64]) -> Self {
        let v = u64::get(w);
        ((v >> 8) as u32, v as u8)
    }
}

/// A box and a length \[length\]: a neighbour query with its radius (`crate::halo::Query`), or
/// a box of gravity targets with their largest softening (`crate::essential::TargetBox`).
impl Words for (u64, u8) {
    const WORDS: usize = 2;
    fn put(&self, out: &mut Vec<f64>) {
        self.0.put(out);
        out.push(f64::from(self.1));
    }
    fn get(w: &[f64]) -> Self {
        (u64::get(w), w[1] as u8)
    }
}

impl Words for (Vec3, Vec3, f64) {
    const WORDS: usize = 7;
    fn put(&self, out: &mut Vec<f64>) {
        out.extend_from_slice(&self.0);
        out.extend_from_slice(&self.1);
        out.push(self.2);
    }
    fn get(w: &[f64]) -> Self {
        ([w[0], w[1], w[2]], [w[3], w[4], w[5]], w[6])
    }
}

impl Words for Vec3 {
    const WORDS: usize = 3;
    fn put(&self, out: &mut Vec<f64>) {
        out.extend_from_slice(self);
    }
    fn get(w: &[f64]) -> Self {
        [w[0], w[1], w[2]]
    }
}

impl Words for [[f64; 3]; 3] {
    const WORDS: usize = 9;
    fn put(&self, out: &mut Vec<f64>) {
        for row in self {
            out.extend_from_slice(row);
        }
    }
    fn get(w: &[f64]) -> Self {
        [[w[0], w[1], w[2]], [w[3], w[4], w[5]], [w[6], w[7], w[8]]]
    }
}

/// Words exchanged and collective calls made by this process so far (for `bench`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Traffic {
    /// Collective calls.
    pub calls: u64,
    /// Words this rank sent (8 bytes each).
    pub words_sent: u64,
    /// Words this rank received from the others.
    pub words_received: u64,
    /// Seconds spent in collectives (transfer, and waiting for slower ranks).
    pub seconds: f64,
}

impl Traffic {
    /// The traffic between `earlier` and this.
    pub fn since(&self, earlier: &Traffic) -> Traffic {
        Traffic {
            calls: self.calls - earlier.calls,
            words_sent: self.words_sent - earlier.words_sent,
            words_received: self.words_received - earlier.words_received,
            seconds: self.seconds - earlier.seconds,
        }
    }
}

static CALLS: AtomicU64 = AtomicU64::new(0);
static WORDS_SENT: AtomicU64 = AtomicU64::new(0);
static WORDS_RECEIVED: AtomicU64 = AtomicU64::new(0);
static NANOS: AtomicU64 = AtomicU64::new(0);

/// The traffic of this process so far.
pub fn traffic() -> Traffic {
    Traffic {
        calls: CALLS.load(Ordering::Relaxed),
        words_sent: WORDS_SENT.load(Ordering::Relaxed),
        words_received: WORDS_RECEIVED.load(Ordering::Relaxed),
        seconds: NANOS.load(Ordering::Relaxed) as f64 * 1e-9,
    }
}

/// The ranks a simulation runs on, and the rules by which they share the work.
#[derive(Clone)]
pub struct Team(Arc<dyn Comm>);

impl std::fmt::Debug for Team {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Team(rank {} of {})", self.rank(), self.size())
    }
}

/// Where the terms of a [`Team::ordered_sum`] lie in the summed sequence.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SumPieces {
    /// This rank's runs of the sequence: (place of the first term, number of terms).
    pub mine: Vec<(usize, usize)>,
    /// Every rank's runs, in rank order, where the ranks hold different parts of the sequence
    /// (None: this rank holds all of it).
    pub all: Option<Vec<Vec<(usize, usize)>>>,
}

/// `s + t`, component by component.
fn add<const N: usize>(mut s: [f64; N], t: &[f64]) -> [f64; N] {
    s.iter_mut().zip(t).for_each(|(a, b)| *a += b);
    s
}

/// The sums of the chunks of `entries` (chunk, place, values: a whole chunk's `N` sums or a
/// part's terms, `N` each), each from zero in the order of the places, in chunk order.
fn chunk_sums<const N: usize>(mut entries: Vec<(usize, usize, Vec<f64>)>) -> Vec<(usize, [f64; N])> {
    entries.sort_unstable_by_key(|e| (e.0, e.1));
    let mut out: Vec<(usize, [f64; N])> = Vec::new();
    for (chunk, _, v) in entries {
        if out.last().is_none_or(|c| c.0 != chunk) {
            out.push((chunk, [0.0; N]));
        }
        let sum = &mut out.last_mut().expect("a chunk").1;
        *sum = v.chunks_exact(N).fold(*sum, add);
    }
    out
}

/// The rank that holds each place of a sequence that `all` (every rank's runs) cover.
fn chunk_owners(all: &[Vec<(usize, usize)>]) -> impl Fn(usize) -> usize {
    let mut runs: Vec<(usize, usize)> = all
        .iter()
        .enumerate()
        .flat_map(|(r, ps)| ps.iter().filter(|p| p.1 > 0).map(move |&(start, _)| (start, r)))
        .collect();
    runs.sort_unstable();
    move |place| runs[runs.partition_point(|&(start, _)| start <= place).saturating_sub(1)].1
}

impl Default for Team {
    fn default() -> Self {
        Team::serial()
    }
}

impl Team {
    /// One process alone: every loop computes everything.
    pub fn serial() -> Team {
        Team(Arc::new(Serial))
    }

    /// A team over `comm`.
    pub fn new(comm: Arc<dyn Comm>) -> Team {
        Team(comm)
    }

    /// This process's rank.
    pub fn rank(&self) -> usize {
        self.0.rank()
    }

    /// The number of ranks.
    pub fn size(&self) -> usize {
        self.0.size()
    }

    /// Whether this rank writes the output (rank 0).
    pub fn is_root(&self) -> bool {
        self.rank() == 0
    }

    /// Every rank's words, in rank order (collective).
    pub fn all_gather(&self, mine: &[f64]) -> Vec<Vec<f64>> {
        if self.size() == 1 {
            return vec![mine.to_vec()];
        }
        CALLS.fetch_add(1, Ordering::Relaxed);
        WORDS_SENT.fetch_add(mine.len() as u64, Ordering::Relaxed);
        let t0 = std::time::Instant::now();
        let all = self.0.all_gather(mine);
        NANOS.fetch_add(t0.elapsed().as_nanos() as u64, Ordering::Relaxed);
        WORDS_RECEIVED
            .fetch_add(all.iter().map(|w| w.len() as u64).sum::<u64>() - mine.len() as u64, Ordering::Relaxed);
        all
    }

    /// What every rank sent to this one, in rank order, when each sends `to_each[s]` to rank
    /// s (collective; `to_each.len()` is `size`). Counted in [`traffic`] without the words a
    /// rank sends itself.
    pub fn all_to_all(&self, to_each: &[Vec<f64>]) -> Vec<Vec<f64>> {
        assert_eq!(to_each.len(), self.size(), "all_to_all needs one message per rank");
        if self.size() == 1 {
            return to_each.to_vec();
        }
        let me = self.rank();
        CALLS.fetch_add(1, Ordering::Relaxed);
        let sent: usize = to_each.iter().enumerate().filter(|&(r, _)| r != me).map(|(_, m)| m.len()).sum();
        WORDS_SENT.fetch_add(sent as u64, Ordering::Relaxed);
        let t0 = std::time::Instant::now();
        let got = self.0.all_to_all(to_each);
        NANOS.fetch_add(t0.elapsed().as_nanos() as u64, Ordering::Relaxed);
        let received: usize = got.iter().enumerate().filter(|&(r, _)| r != me).map(|(_, m)| m.len()).sum();
        WORDS_RECEIVED.fetch_add(received as u64, Ordering::Relaxed);
        got
    }

    /// Every rank's values, concatenated in rank order (collective).
    pub fn concat<T: Words + Clone>(&self, mine: &[T]) -> Vec<T> {
        if self.size() == 1 {
            return mine.to_vec();
        }
        self.gather_lists(mine).concat()
    }

    /// Every rank's list, in rank order (collective).
    pub fn gather_lists<T: Words>(&self, mine: &[T]) -> Vec<Vec<T>> {
        let mut w = Vec::with_capacity(mine.len() * T::WORDS);
        mine.iter().for_each(|v| v.put(&mut w));
        self.all_gather(&w).iter().map(|r| r.chunks_exact(T::WORDS).map(T::get).collect()).collect()
    }

    /// Requests and answers (collective): every rank publishes its `requests` (one
    /// all-gather), answers each other rank's with one message (`answer`), and receives the
    /// others' answers to its own (one all-to-all). Returns those answers in rank order,
    /// leaving out this rank's own, and how many words this rank sent.
    pub fn answer_requests<R: Words>(
        &self,
        requests: &[R],
        answer: impl Fn(&[R]) -> Vec<f64>,
    ) -> (Vec<Vec<f64>>, usize) {
        let me = self.rank();
        let to_each: Vec<Vec<f64>> = self
            .gather_lists(requests)
            .iter()
            .enumerate()
            .map(|(rank, theirs)| if rank == me { Vec::new() } else { answer(theirs) })
            .collect();
        let sent = to_each.iter().map(Vec::len).sum();
        let mut received = self.all_to_all(&to_each);
        received.remove(me);
        (received, sent)
    }

    /// Rank 0's `x`, on every rank (collective).
    pub fn from_root(&self, x: &[f64]) -> Vec<f64> {
        self.all_gather(x).swap_remove(0)
    }

    /// For each active query group of `tree` (tree order, as [`Tree::active_groups`] lists
    /// them), the rank that computes it: the active groups cut into `size` contiguous runs of
    /// about equal active-particle count. `active` empty means every particle.
    pub fn owners(&self, tree: &Tree, active: &[bool]) -> Vec<(u32, usize)> {
        let (groups, weights): (Vec<u32>, Vec<u64>) = tree
            .groups
            .iter()
            .map(|&g| {
                let node = &tree.nodes[g as usize];
                let range = node.start as usize..node.end as usize;
                let w = if active.is_empty() { range.len() } else { active[range].iter().filter(|&&a| a).count() };
                (g, w as u64)
            })
            .filter(|&(_, w)| w > 0)
            .unzip();
        let groups = &groups;
        self.cut(&weights)
            .into_iter()
            .enumerate()
            .flat_map(|(rank, r)| groups[r].iter().map(move |&g| (g, rank)))
            .collect()
    }

    /// This rank's share of a loop's active groups (`work` from [`Tree::active_groups`] with the
    /// same `tree` and `active`): all of them on a single rank.
    pub fn share<'a, T>(&self, work: Vec<GroupWork<'a, T>>, tree: &Tree, active: &[bool]) -> Vec<GroupWork<'a, T>> {
        if let Some(plan) = &tree.halo {
            // divided memory: the groups with own particles (those with halo particles too are
            // computed whole; `complete` then overwrites the halo's results)
            return work
                .into_iter()
                .filter(|(g, _, _)| {
                    let node = &tree.nodes[*g as usize];
                    (node.start as usize) < plan.own.end && plan.own.start < node.end as usize
                })
                .collect();
        }
        if self.size() == 1 {
            return work;
        }
        let owners = self.owners(tree, active);
        debug_assert_eq!(owners.len(), work.len());
        work.into_iter().zip(owners).filter(|(_, (_, r))| *r == self.rank()).map(|(w, _)| w).collect()
    }

    /// Contiguous index ranges of `weights`, one per rank in rank order, of about equal total
    /// weight (an entry goes to the rank whose share holds its middle): the cut of a loop over
    /// plain arrays (the implicit drag's pair lists) rather than tree groups.
    pub fn cut(&self, weights: &[u64]) -> Vec<std::ops::Range<usize>> {
        let size = self.size() as u64;
        let total: u64 = weights.iter().sum::<u64>().max(1);
        let mut bounds = vec![0usize; self.size() + 1];
        let mut before = 0u64;
        for (i, &w) in weights.iter().enumerate() {
            let owner = (((2 * before + w) * size) / (2 * total)).min(size - 1) as usize;
            // every rank after `owner` starts after this entry
            for b in &mut bounds[owner + 1..] {
                *b = i + 1;
            }
            before += w;
        }
        bounds[self.size()] = weights.len();
        bounds.windows(2).map(|w| w[0]..w[1]).collect()
    }

    /// Give every rank the entries the others computed: `out[i]` for `i` in `ranges[r]` was
    /// computed by rank `r`; entries of zero weight are not sent (every rank knows them: the
    /// implicit drag's particles without pairs) (collective).
    pub fn complete_ranges<T: Words>(&self, ranges: &[std::ops::Range<usize>], weights: &[u64], out: &mut [T]) {
        if self.size() == 1 {
            return;
        }
        self.exchange(out, |r| ranges[r].clone().filter(|&i| weights[i] > 0));
    }

    /// Give every rank the results the others computed: `out` (one entry per particle in tree
    /// order) holds this rank's share of the active particles of `tree` (`active` empty: all);
    /// on return it holds everyone's (collective).
    pub fn complete<T: Words>(&self, tree: &Tree, active: &[bool], out: &mut [T]) {
        if let Some(plan) = &tree.halo {
            return self.complete_halo(plan, active, out);
        }
        if self.size() == 1 {
            return;
        }
        let owners = self.owners(tree, active);
        self.exchange(out, |rank| {
            owners.iter().filter(move |(_, r)| *r == rank).flat_map(|&(g, _)| {
                let node = &tree.nodes[g as usize];
                (node.start as usize..node.end as usize).filter(|&i| active.is_empty() || active[i])
            })
        });
    }

    /// With divided memory: send the results of the own particles to the ranks that hold them
    /// as halo, and receive the halo's from their owners (collective). `active` (empty: all)
    /// is the same on every copy of a particle, so both sides skip the same entries.
    pub fn complete_halo<T: Words>(&self, plan: &crate::halo::Plan, active: &[bool], out: &mut [T]) {
        if self.size() == 1 {
            return;
        }
        let is_active = |i: &&u32| active.is_empty() || active[**i as usize];
        let to_each: Vec<Vec<f64>> = plan
            .send
            .iter()
            .map(|list| {
                let mut w = Vec::new();
                list.iter().filter(is_active).for_each(|&i| out[i as usize].put(&mut w));
                w
            })
            .collect();
        let got = self.all_to_all(&to_each);
        for (list, words) in plan.recv.iter().zip(&got) {
            for (&i, w) in list.iter().filter(is_active).zip(words.chunks_exact(T::WORDS)) {
                out[i as usize] = T::get(w);
            }
        }
    }

    /// The sum of a sequence of terms in one fixed order, whatever the ranks hold of it:
    /// chunks of [`SUM_CHUNK`] consecutive terms, each summed from zero in order, then the
    /// chunks' sums in chunk order. `pieces` says which runs of the sequence this rank holds
    /// (and, shared between ranks, every rank's), and `term(piece, j)` is the `j`-th term of
    /// this rank's piece. Shared, the sum is collective: the rank that holds a chunk's first
    /// term sums it, receiving the chunk's other parts from the ranks that hold them (one
    /// sparse all-to-all), and one all-gather of the chunks' sums gives every rank the total.
    /// One process and any number of ranks give the same bits, and the whole chunks are summed
    /// in parallel.
    pub fn ordered_sum(&self, pieces: &SumPieces, term: impl Fn(usize, usize) -> f64 + Sync) -> f64 {
        self.ordered_sums(pieces, |p, j| [term(p, j)])[0]
    }

    /// `N` ordered sums at once ([`Team::ordered_sum`], with the same messages): `term` gives
    /// the `N` components of a term, and each component is summed on its own in that order.
    pub fn ordered_sums<const N: usize>(
        &self,
        pieces: &SumPieces,
        term: impl Fn(usize, usize) -> [f64; N] + Sync,
    ) -> [f64; N] {
        use rayon::prelude::*;
        // (piece, first term of the piece's part, its length, chunk), split at chunk bounds
        let mut parts = Vec::new();
        for (p, &(start, len)) in pieces.mine.iter().enumerate() {
            let mut at = start;
            while at < start + len {
                let chunk = at / SUM_CHUNK;
                let end = ((chunk + 1) * SUM_CHUNK).min(start + len);
                parts.push((p, at - start, end - at, chunk));
                at = end;
            }
        }
        // a whole chunk by its sum (one entry, summed in parallel), a part by its terms
        let values: Vec<Vec<f64>> = parts
            .par_iter()
            .map(|&(p, from, len, _)| match len == SUM_CHUNK {
                true => (from..from + len).fold([0.0; N], |s, j| add(s, &term(p, j))).to_vec(),
                false => (from..from + len).flat_map(|j| term(p, j)).collect(),
            })
            .collect();
        let entry =
            |(&(p, from, _, chunk), v): (&(usize, usize, usize, usize), Vec<f64>)| (chunk, pieces.mine[p].0 + from, v);
        let mine: Vec<(usize, usize, Vec<f64>)> = parts.iter().zip(values).map(entry).collect();
        let sums = match &pieces.all {
            None => chunk_sums::<N>(mine),
            Some(all) => {
                let owner = chunk_owners(all);
                let mut to_each = vec![Vec::new(); self.size()];
                let mut kept = Vec::new();
                for (chunk, place, v) in mine {
                    match owner(chunk * SUM_CHUNK) {
                        r if r == self.rank() => kept.push((chunk, place, v)),
                        r => {
                            to_each[r].extend([chunk as f64, place as f64, (v.len() / N) as f64]);
                            to_each[r].extend(v);
                        }
                    }
                }
                for w in self.all_to_all(&to_each) {
                    let mut at = 0;
                    while at < w.len() {
                        let (chunk, place, len) = (w[at] as usize, w[at + 1] as usize, w[at + 2] as usize);
                        kept.push((chunk, place, w[at + 3..at + 3 + len * N].to_vec()));
                        at += 3 + len * N;
                    }
                }
                let words: Vec<f64> = chunk_sums::<N>(kept)
                    .into_iter()
                    .flat_map(|(chunk, s)| std::iter::once(chunk as f64).chain(s))
                    .collect();
                let mut all_sums: Vec<(usize, [f64; N])> = Vec::new();
                for w in self.all_gather(&words) {
                    for c in w.chunks_exact(1 + N) {
                        all_sums.push((c[0] as usize, std::array::from_fn(|i| c[1 + i])));
                    }
                }
                all_sums.sort_unstable_by_key(|c| c.0);
                all_sums
            }
        };
        sums.iter().fold([0.0; N], |t, (_, s)| add(t, s))
    }

    /// Send this rank's entries of `out` (the indices `computed_by(rank)` lists, in order) to
    /// every rank, and fill in everyone else's (collective).
    fn exchange<T: Words, I: Iterator<Item = usize>>(&self, out: &mut [T], computed_by: impl Fn(usize) -> I) {
        let mut mine = Vec::new();
        for i in computed_by(self.rank()) {
            out[i].put(&mut mine);
        }
        for (rank, words) in self.all_gather(&mine).iter().enumerate() {
            if rank != self.rank() {
                for (i, w) in computed_by(rank).zip(words.chunks_exact(T::WORDS)) {
                    out[i] = T::get(w);
                }
            }
        }
    }
}

impl Words for DensityResult {
    const WORDS: usize = 4;
    fn put(&self, out: &mut Vec<f64>) {
        out.extend_from_slice(&[self.h, self.rho, self.omega]);
        u64::from(self.neighbours).put(out);
    }
    fn get(w: &[f64]) -> Self {
        DensityResult { h: w[0], rho: w[1], omega: w[2], neighbours: u64::get(&w[3..]) as u32 }
    }
}

impl Words for HydroSums {
    const WORDS: usize = 5;
    fn put(&self, out: &mut Vec<f64>) {
        out.extend_from_slice(&[self.a[0], self.a[1], self.a[2], self.du_dt, self.v_sig_max]);
    }
    fn get(w: &[f64]) -> Self {
        HydroSums { a: [w[0], w[1], w[2]], du_dt: w[3], v_sig_max: w[4] }
    }
}

impl Words for DragSums {
    const WORDS: usize = 5;
    fn put(&self, out: &mut Vec<f64>) {
        out.extend_from_slice(&[self.a[0], self.a[1], self.a[2], self.du_dt, self.t_s_min]);
    }
    fn get(w: &[f64]) -> Self {
        DragSums { a: [w[0], w[1], w[2]], du_dt: w[3], t_s_min: w[4] }
    }
}

impl Words for GravitySums {
    const WORDS: usize = 4;
    fn put(&self, out: &mut Vec<f64>) {
        out.extend_from_slice(&[self.a[0], self.a[1], self.a[2], self.phi]);
    }
    fn get(w: &[f64]) -> Self {
        GravitySums { a: [w[0], w[1], w[2]], phi: w[3] }
    }
}

/// Ranks as threads of one process: a [`Comm`] for tests, and for trying the distributed
/// algorithms without MPI. [`InProcess::run`] starts one thread per rank.
pub struct InProcess {
    rank: usize,
    shared: Arc<Exchange>,
}

/// The mailboxes of an [`InProcess`] team: each collective call fills them, waits for every
/// rank, reads, and waits again before the next call may refill them.
struct Exchange {
    size: usize,
    posted: std::sync::Mutex<Vec<Vec<Vec<f64>>>>,
    barrier: std::sync::Barrier,
}

impl InProcess {
    /// Run `f` on `size` ranks, one thread each, and return each rank's result in rank order.
    pub fn run<R: Send>(size: usize, f: impl Fn(Team) -> R + Sync) -> Vec<R> {
        let shared = Arc::new(Exchange {
            size,
            posted: std::sync::Mutex::new(vec![Vec::new(); size]),
            barrier: std::sync::Barrier::new(size),
        });
        std::thread::scope(|s| {
            let handles: Vec<_> = (0..size)
                .map(|rank| {
                    let team = Team::new(Arc::new(InProcess { rank, shared: shared.clone() }));
                    let f = &f;
                    s.spawn(move || f(team))
                })
                .collect();
            handles.into_iter().map(|h| h.join().expect("a rank panicked")).collect()
        })
    }

    /// Post this rank's messages (one per rank), then read what each rank posted for `pick`.
    fn exchange(&self, mine: Vec<Vec<f64>>, pick: impl Fn(&[Vec<f64>]) -> Vec<f64>) -> Vec<Vec<f64>> {
        let ex = &self.shared;
        ex.posted.lock().unwrap()[self.rank] = mine;
        ex.barrier.wait();
        let got = ex.posted.lock().unwrap().iter().map(|m| pick(m)).collect();
        ex.barrier.wait();
        got
    }
}

impl Comm for InProcess {
    fn rank(&self) -> usize {
        self.rank
    }
    fn size(&self) -> usize {
        self.shared.size
    }
    fn all_gather(&self, mine: &[f64]) -> Vec<Vec<f64>> {
        self.exchange(vec![mine.to_vec()], |m| m[0].clone())
    }
    fn all_to_all(&self, to_each: &[Vec<f64>]) -> Vec<Vec<f64>> {
        self.exchange(to_each.to_vec(), |m| m[self.rank].clone())
    }
}

static WORLD: OnceLock<Team> = OnceLock::new();

/// Make `team` the team of every simulation this process creates from now on (once, before
/// the first; the CLI does it right after starting MPI). Returns false if one was installed.
pub fn install(team: Team) -> bool {
    WORLD.set(team).is_ok()
}

/// The installed team, or a single process.
pub fn world() -> Team {
    WORLD.get().cloned().unwrap_or_default()
}

/// MPI through rsmpi: `MPI_COMM_WORLD`.
#[cfg(feature = "mpi")]
pub mod mpi_world {
    use super::Comm;
    use mpi::datatype::{Partition, PartitionMut};
    use mpi::topology::SimpleCommunicator;
    use mpi::traits::*;
    use mpi::Count;

    /// `MPI_COMM_WORLD` of an initialised MPI (keep the `mpi::environment::Universe` alive as
    /// long as this is used). Holds only its rank and size, so that it is `Send + Sync`; the
    /// handle is made per call.
    #[derive(Clone, Copy, Debug)]
    pub struct World {
        rank: usize,
        size: usize,
    }

    impl World {
        /// The world of the initialised MPI.
        pub fn new() -> World {
            let w = SimpleCommunicator::world();
            World { rank: w.rank() as usize, size: w.size() as usize }
        }
    }

    /// An initialised MPI, finalised when dropped (keep it alive until the program ends).
    pub struct Started {
        _universe: mpi::environment::Universe,
    }

    /// Start MPI and install `MPI_COMM_WORLD` as the team of every simulation
    /// ([`super::install`]). None if MPI was started already.
    pub fn start() -> Option<Started> {
        let universe = mpi::initialize()?;
        super::install(super::Team::new(std::sync::Arc::new(World::new())));
        Some(Started { _universe: universe })
    }

    /// How many ranks share this node, from the launcher's environment (Open MPI, MPICH,
    /// Slurm), if it says.
    pub fn ranks_on_this_node() -> Option<usize> {
        ["OMPI_COMM_WORLD_LOCAL_SIZE", "MPI_LOCALNRANKS", "SLURM_NTASKS_PER_NODE"]
            .iter()
            .find_map(|k| std::env::var(k).ok()?.parse().ok())
    }

    impl Default for World {
        fn default() -> Self {
            World::new()
        }
    }

    impl Comm for World {
        fn rank(&self) -> usize {
            self.rank
        }
        fn size(&self) -> usize {
            self.size
        }
        fn all_gather(&self, mine: &[f64]) -> Vec<Vec<f64>> {
            let world = SimpleCommunicator::world();
            let mut counts = vec![0 as Count; self.size];
            world.all_gather_into(&(mine.len() as Count), &mut counts[..]);
            let displs = displacements(&counts);
            let total: usize = counts.iter().map(|&c| c as usize).sum();
            let mut buf = vec![0.0f64; total];
            {
                let mut partition = PartitionMut::new(&mut buf[..], &counts[..], &displs[..]);
                world.all_gather_varcount_into(mine, &mut partition);
            }
            counts.iter().zip(&displs).map(|(&c, &d)| buf[d as usize..(d + c) as usize].to_vec()).collect()
        }
        fn all_to_all(&self, to_each: &[Vec<f64>]) -> Vec<Vec<f64>> {
            let world = SimpleCommunicator::world();
            let send_counts: Vec<Count> = to_each.iter().map(|m| m.len() as Count).collect();
            let mut recv_counts = vec![0 as Count; self.size];
            world.all_to_all_into(&send_counts[..], &mut recv_counts[..]);
            let send: Vec<f64> = to_each.concat();
            let (send_displs, recv_displs) = (displacements(&send_counts), displacements(&recv_counts));
            let total: usize = recv_counts.iter().map(|&c| c as usize).sum();
            let mut buf = vec![0.0f64; total];
            {
                let outgoing = Partition::new(&send[..], &send_counts[..], &send_displs[..]);
                let mut incoming = PartitionMut::new(&mut buf[..], &recv_counts[..], &recv_displs[..]);
                world.all_to_all_varcount_into(&outgoing, &mut incoming);
            }
            recv_counts.iter().zip(&recv_displs).map(|(&c, &d)| buf[d as usize..(d + c) as usize].to_vec()).collect()
        }
    }

    /// The offsets of consecutive pieces of the given lengths.
    fn displacements(counts: &[Count]) -> Vec<Count> {
        counts
            .iter()
            .scan(0, |acc, &c| {
                let d = *acc;
                *acc += c;
                Some(d)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A team of `size` ranks seen from `rank`, whose all-gather repeats this rank's words for
    /// every rank (enough to test the cut, which needs no data from the others).
    struct Pretend {
        rank: usize,
        size: usize,
    }

    impl Comm for Pretend {
        fn rank(&self) -> usize {
            self.rank
        }
        fn size(&self) -> usize {
            self.size
        }
        fn all_gather(&self, mine: &[f64]) -> Vec<Vec<f64>> {
            vec![mine.to_vec(); self.size]
        }
    }

    fn tree(n: usize) -> (Tree, Vec<Vec3>) {
        let x: Vec<Vec3> = (0..n).map(|i| [(i as f64 * 0.618).fract(), (i as f64 * 0.414).fract(), 0.5]).collect();
        let (order, keys) = crate::tree::morton_sort(&x);
        let x: Vec<Vec3> = order.iter().map(|&i| x[i as usize]).collect();
        let t = Tree::build_with_keys(&keys, &x, &vec![0.01; n], &vec![1.0; n], 8, 16);
        (t, x)
    }

    #[test]
    fn every_active_group_has_exactly_one_owner_and_shares_are_balanced() {
        let (t, _) = tree(2000);
        let active: Vec<bool> = (0..2000).map(|i| i % 3 == 0 || i > 1500).collect();
        for size in [1, 2, 3, 4, 7] {
            let team = Team::new(Arc::new(Pretend { rank: 0, size }));
            let owners = team.owners(&t, &active);
            let active_groups = t.groups.iter().filter(|&&g| {
                let n = &t.nodes[g as usize];
                active[n.start as usize..n.end as usize].iter().any(|&a| a)
            });
            assert_eq!(owners.len(), active_groups.count());
            // contiguous runs, ranks in order, every rank used
            assert!(owners.windows(2).all(|w| w[0].1 <= w[1].1));
            let mut load = vec![0usize; size];
            for &(g, r) in &owners {
                let n = &t.nodes[g as usize];
                load[r] += active[n.start as usize..n.end as usize].iter().filter(|&&a| a).count();
            }
            let mean = load.iter().sum::<usize>() as f64 / size as f64;
            let largest_group = 16.0;
            for l in &load {
                assert!((*l as f64 - mean).abs() <= largest_group, "size {size}: loads {load:?}");
            }
        }
    }

    #[test]
    fn the_shares_of_all_ranks_partition_the_work() {
        let (t, x) = tree(1000);
        let active: Vec<bool> = (0..1000).map(|i| i % 5 != 1).collect();
        let h = vec![0.01; 1000];
        let size = 3;
        let mut seen = vec![0u32; t.groups.len()];
        for rank in 0..size {
            let team = Team::new(Arc::new(Pretend { rank, size }));
            let mut out = vec![0.0f64; 1000];
            for (g, _, _) in team.share(t.active_groups(&mut out, &x, &h, &active), &t, &active) {
                seen[t.groups.iter().position(|&q| q == g).unwrap()] += 1;
            }
        }
        assert!(seen.iter().all(|&s| s == 1), "{seen:?}");
    }

    #[test]
    fn cuts_are_contiguous_cover_everything_and_balance_the_weight() {
        let weights: Vec<u64> = (0..1000u64).map(|i| if i % 7 == 0 { 0 } else { 1 + (i * 37) % 50 }).collect();
        for size in [1, 2, 3, 4, 16] {
            let team = Team::new(Arc::new(Pretend { rank: 0, size }));
            let cut = team.cut(&weights);
            assert_eq!(cut.len(), size);
            assert_eq!(cut[0].start, 0);
            assert_eq!(cut[size - 1].end, weights.len());
            assert!(cut.windows(2).all(|w| w[0].end == w[1].start));
            let total: u64 = weights.iter().sum();
            for r in &cut {
                let w: u64 = weights[r.clone()].iter().sum();
                assert!((w as f64 - total as f64 / size as f64).abs() <= 50.0, "size {size}: {cut:?}");
            }
        }
        assert_eq!(Team::serial().cut(&[]), vec![0..0]);
    }

    /// The ordered sum of a sequence cut into pieces at any places, held by 1 to 4 ranks, is
    /// the single process's sum bit for bit, and differs from a plain running sum (so the
    /// order is really fixed, not just close).
    #[test]
    fn ordered_sums_are_the_same_bits_on_any_ranks() {
        let n = 5 * SUM_CHUNK + 77;
        let terms: Vec<f64> = (0..n).map(|i| ((i as f64 * 0.7548).sin() * 1e3).powi(3) + 1e-7 * i as f64).collect();
        let alone = SumPieces { mine: vec![(0, n)], all: None };
        let whole = Team::serial().ordered_sum(&alone, |_, j| terms[j]);
        let plain = terms.iter().fold(0.0, |s, t| s + t);
        let chunked: f64 = terms.chunks(SUM_CHUNK).map(|c| c.iter().fold(0.0, |s, t| s + t)).fold(0.0, |s, c| s + c);
        assert_eq!(whole.to_bits(), chunked.to_bits());
        assert_ne!(whole.to_bits(), plain.to_bits(), "the test's terms must tell the orders apart");
        assert!((whole - plain).abs() < 1e-9 * terms.iter().map(|t| t.abs()).sum::<f64>());
        for size in [1, 2, 3, 4, 7] {
            // uneven cuts, two pieces per rank, none on chunk bounds (some ranks hold nothing)
            let cut = |r: usize| (n * r * r / (size * size)).min(n);
            let pieces_of = |r: usize| {
                let (lo, hi) = (cut(r), cut(r + 1));
                let mid = (lo + hi) / 2;
                vec![(lo, mid - lo), (mid, hi - mid)]
            };
            let all: Vec<_> = (0..size).map(pieces_of).collect();
            let got = InProcess::run(size, |team| {
                let pieces = SumPieces { mine: pieces_of(team.rank()), all: Some(all.clone()) };
                let two = team.ordered_sums(&pieces, |p, j| {
                    let t = terms[pieces.mine[p].0 + j];
                    [t, 2.0 * t]
                });
                (team.ordered_sum(&pieces, |p, j| terms[pieces.mine[p].0 + j]), two)
            });
            for (r, (g, two)) in got.iter().enumerate() {
                assert_eq!(g.to_bits(), whole.to_bits(), "{size} ranks, rank {r}");
                assert_eq!([two[0].to_bits(), two[1].to_bits()], [whole.to_bits(), (2.0 * whole).to_bits()]);
            }
        }
    }

    #[test]
    fn words_round_trip_exactly() {
        let team = Team::serial();
        let v = vec![[1.0, -0.0, f64::MIN_POSITIVE]; 3];
        assert_eq!(team.concat(&v), v);
        let ids = vec![u64::MAX, 0, 12345678901234567];
        assert_eq!(team.concat(&ids), ids);
        let bins: Vec<u8> = vec![0, 7, 255];
        assert_eq!(team.concat(&bins), bins);
    }
}
