//! The parallel loops over query groups: tree rebuild, density, hydro forces and drag. Each is a
//! function of the particle data it reads, returning per-particle results in particle order;
//! the physics of each pair lives in `density`, `hydro` and `drag`.

use super::EngineError;
use super::PARTICLES_PER_TASK;
use crate::comm::Team;
use crate::density::{density_at_h, solve_h, DensityError, DensityResult};
use crate::domain::Domain;
use crate::drag::{drag_pairs, drag_sums, DragPair, DragParams, DragScheme, DragSums, DragView, Grain, PairState};
use crate::gravity::SofteningTable;
use crate::hydro::{force_sums, HydroParams, HydroSums, HydroView};
use crate::kernel::Kernel;
use crate::lanes::{for_each_chunk, Neighbours, LANES};
use crate::particles::Particles;
use crate::schedule::{for_each_group, map_groups};
use crate::tree::{morton_sort, Candidates, Reach, Tree};
use crate::vec3::Vec3;
use rayon::prelude::*;

/// Headroom of the density search radius over the group's largest h from the last step.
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

/// Morton-sort `p` and build its tree; also returns the keys, in the new order.
pub(super) fn rebuild_tree(p: &mut Particles, bucket: usize, group: usize) -> (Tree, Vec<u64>) {
    let (order, keys) = morton_sort(&p.x);
    p.permute(&order);
    (Tree::build_with_keys(&keys, &p.x, &p.h, &p.m, bucket, group), keys)
}

/// The particles a loop computes: the `active` ones, and with divided memory only this rank's
/// own (a halo particle lacks neighbours here; its owner computes it).
pub(super) fn computed<'a>(tree: &Tree, active: &'a [bool]) -> std::borrow::Cow<'a, [bool]> {
    match &tree.halo {
        Some(plan) => (0..active.len()).map(|i| plan.owns(i) && active[i]).collect::<Vec<_>>().into(),
        None => active.into(),
    }
}

/// Marks a density result whose h was capped at the limit.
const CAPPED: u32 = u32::MAX;

/// Density loop: h, ρ, Ω of every particle of one phase, over neighbours of that phase. With
/// `cap_live` (a periodic box sets the limit) a live particle that would need h beyond the
/// limit keeps h at it, like a boundary particle; returns how many live particles were capped.
pub(super) fn density_pass<K: Kernel>(
    p: &mut Particles,
    tree: &mut Tree,
    domain: &Domain,
    h_limit: f64,
    hfact: f64,
    tolh: f64,
    cap_live: bool,
    team: &Team,
) -> Result<usize, EngineError> {
    let mut out = vec![DensityResult { h: 0.0, rho: 0.0, omega: 1.0, neighbours: 0 }; p.len()];
    // with divided memory only the own particles: a halo particle has too few neighbours here
    let computes = computed(tree, &p.active);
    {
        let p = &*p;
        let tree = &*tree;
        let active = &computes[..];
        let work = team.share(tree.active_groups(&mut out, &p.x, &p.h, active), tree, active);
        let failures: Vec<Option<EngineError>> = map_groups(
            work,
            tree,
            active,
            || (Candidates::default(), CandidateSoa::default(), Neighbours::default()),
            |(cand, soa, nb), (group, (lo, hi, h_active), chunk)| {
                let node = tree.nodes[group as usize];
                // headroom: h changes little per step, so one walk usually suffices
                let mut h_search = (H_SEARCH_MARGIN * h_active).min(h_limit);
                loop {
                    let r_search = K::SUPPORT * h_search;
                    tree.candidates_near_box(lo, hi, r_search, Reach::Gather, &p.x, &p.h, domain, cand);
                    soa.load(cand, &p.h, &p.m);
                    let mut need: Option<(u64, f64)> = None;
                    for (k, a) in (node.start as usize..node.end as usize).enumerate() {
                        if !active[a] {
                            continue;
                        }
                        // this particle's neighbours within the search radius, gathered once
                        // for all Newton-Raphson iterations
                        let n = soa.select(p.x[a], r_search * r_search, 0.0);
                        nb.clear();
                        for &j in &soa.selected[..n] {
                            nb.push(cand.pos[j as usize], soa.m[j as usize]);
                        }
                        nb.pad();
                        match solve_h::<K>(p.x[a], p.m[a], p.h[a], hfact, tolh, h_search, nb) {
                            Ok(r) => chunk[k] = r,
                            // a boundary particle short of neighbours even at the limit
                            // (a reservoir's far edge) keeps h at the limit: only live
                            // particles must resolve their h-ρ relation
                            Err(DensityError::NeedsLargerSearch(_))
                                if (p.fixed[a] || cap_live) && h_search >= h_limit =>
                            {
                                chunk[k] = density_at_h::<K>(p.x[a], h_limit, nb);
                                chunk[k].neighbours = CAPPED;
                            }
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
        );
        if let Some(e) = first_failure(team, failures.into_iter().flatten().next()) {
            return Err(e);
        }
    }
    team.complete(tree, &p.active, &mut out);
    let mut capped = 0;
    for (i, r) in out.iter().enumerate() {
        if p.active[i] {
            p.h[i] = r.h;
            p.rho[i] = r.rho;
            p.omega[i] = r.omega;
            let own = tree.halo.as_ref().is_none_or(|plan| plan.owns(i));
            capped += usize::from(r.neighbours == CAPPED && !p.fixed[i] && own);
        }
    }
    // the tree's h_max must bound the new h for the force searches
    tree.refresh_h_max(&p.h);
    Ok(capped)
}

/// The first rank's failure of a density loop, on every rank (collective).
fn first_failure(team: &Team, mine: Option<EngineError>) -> Option<EngineError> {
    if team.size() == 1 {
        return mine;
    }
    let words = match mine {
        Some(EngineError::SmoothingLength { id, h, h_limit }) => vec![f64::from_bits(id), h, h_limit],
        Some(e) => unreachable!("the density loop fails only for want of neighbours: {e}"),
        None => Vec::new(),
    };
    team.all_gather(&words).into_iter().find(|w| w.len() == 3).map(|w| EngineError::SmoothingLength {
        id: w[0].to_bits(),
        h: w[1],
        h_limit: w[2],
    })
}

/// Hydro force loop over the gas: acceleration, du/dt and signal speed of every particle.
/// Only active particles (`p.active`) are computed; the others get zeros. `p.soft` carries the
/// adaptive-softening correction of self-gravity.
pub(super) fn hydro_pass<K: Kernel>(
    p: &Particles,
    tree: &Tree,
    domain: &Domain,
    prm: &HydroParams,
    pressure: &[f64],
    sound_speed: &[f64],
    team: &Team,
) -> Vec<HydroSums> {
    // built per candidate, not for every particle: a block step's few active particles see a
    // small part of the set
    let view = |i: usize| {
        let mut v =
            HydroView::new(p.x[i], p.v[i], p.m[i], p.h[i], p.rho[i], p.omega[i], pressure[i], sound_speed[i], p.u[i]);
        v.soft_term = p.soft[i];
        v
    };
    let mut out = vec![HydroSums::default(); p.len()];
    let work = team.share(tree.active_groups(&mut out, &p.x, &p.h, &p.active), tree, &p.active);
    for_each_group(
        work,
        tree,
        &p.active,
        || (Candidates::default(), CandidateSoa::default(), Vec::<HydroView>::new()),
        |(cand, soa, nb), (group, (lo, hi, h_active), chunk)| {
            let node = tree.nodes[group as usize];
            let reach = Reach::Symmetric { support: K::SUPPORT };
            tree.candidates_near_box(lo, hi, K::SUPPORT * h_active, reach, &p.x, &p.h, domain, cand);
            soa.load(cand, &p.h, &p.m);
            // the group's candidates, gathered once into a contiguous buffer
            nb.clear();
            nb.extend(cand.idx.iter().zip(&cand.pos).map(|(&b, &x)| HydroView { x, ..view(b as usize) }));
            let support2 = K::SUPPORT * K::SUPPORT;
            for (k, a) in (node.start as usize..node.end as usize).enumerate() {
                if !p.active[a] {
                    continue;
                }
                // this particle's interacting neighbours: r < R max(h_a, h_b)
                let n = soa.select(p.x[a], support2 * p.h[a] * p.h[a], support2);
                let neighbours = soa.selected[..n].iter().map(|&j| &nb[j as usize]);
                chunk[k] = force_sums::<K>(&view(a), neighbours, prm);
            }
        },
    );
    team.complete(tree, &p.active, &mut out);
    out
}

/// One phase's particles as seen by the drag loop.
pub(super) struct DragSide<'a> {
    pub particles: &'a Particles,
    pub tree: &'a Tree,
    /// Isothermal sound speed per particle (gas) or empty (dust).
    pub c_iso: &'a [f64],
    /// Velocity field the drag acts on (the particles' own, or an implicit iterate).
    pub v: &'a [Vec3],
    /// Velocities that set non-linear stopping times (implicit scheme).
    pub v_ref: &'a [Vec3],
    /// Mid-step velocities (implicit heating).
    pub v_mid: &'a [Vec3],
    /// Gas density at each particle (dust, with `dust.gas_density = "dust_site"`) or empty.
    pub rho_gas_site: &'a [f64],
}

impl<'a> DragSide<'a> {
    /// A side whose velocity fields are all the particles' own.
    pub fn new(particles: &'a Particles, tree: &'a Tree, c_iso: &'a [f64], rho_gas_site: &'a [f64]) -> Self {
        DragSide { particles, tree, c_iso, v: &particles.v, v_ref: &particles.v, v_mid: &particles.v, rho_gas_site }
    }

    fn view(&self, i: usize) -> DragView {
        let p = self.particles;
        DragView {
            x: p.x[i],
            v: self.v[i],
            m: p.m[i],
            h: p.h[i],
            rho: p.rho[i],
            c_iso: self.c_iso.get(i).copied().unwrap_or(0.0),
            a: p.a[i],
            v_ref: self.v_ref[i],
            v_mid: self.v_mid[i],
            grad_v: p.grad_v.get(i).copied().unwrap_or_default(),
            rho_gas_site: self.rho_gas_site.get(i).copied().unwrap_or(0.0),
        }
    }
}

/// For every particle of `targets`, call `f(scratch, view, partners)` with its drag partners
/// in `sources` (the other phase): pairs closer than `R max(h_a, h_j)` (PHYSICS.md §2.3), given
/// as (index in `sources`, view with the periodic image applied), and a scratch per thread made
/// by `scratch()`. Results in particle order, of `team`'s share of `targets` (the caller
/// completes them), or of every particle held here without a team.
#[allow(clippy::too_many_arguments)]
fn over_drag_partners<K: Kernel, V: Send, T: Clone + Send + Sync, S>(
    targets: &DragSide,
    sources: &DragSide,
    all: bool,
    domain: &Domain,
    team: Option<&Team>,
    empty: T,
    source_view: impl Fn(usize, Vec3) -> V + Sync,
    scratch: impl Fn() -> S + Sync,
    f: impl Fn(&mut S, &DragView, &mut dyn Iterator<Item = (u32, &V)>) -> T + Sync,
) -> Vec<T> {
    let (tp, sp) = (targets.particles, sources.particles);
    // in parallel: for the operator's pair lists, tens of bytes for every particle
    let mut out: Vec<T> =
        (0..tp.len()).into_par_iter().with_min_len(PARTICLES_PER_TASK).map(|_| empty.clone()).collect();
    if sp.is_empty() {
        return out;
    }
    let tree = targets.tree;
    let active = if all { &[] } else { &tp.active[..] };
    let work = tree.active_groups(&mut out, &tp.x, &tp.h, active);
    let work = match team {
        Some(team) => team.share(work, tree, active),
        None => work,
    };
    for_each_group(
        work,
        tree,
        active,
        || (Candidates::default(), CandidateSoa::default(), Vec::<V>::new(), scratch()),
        |(cand, soa, nb, mine), (group, (lo, hi, h_active), chunk)| {
            let node = tree.nodes[group as usize];
            let reach = Reach::Symmetric { support: K::SUPPORT };
            sources.tree.candidates_near_box(lo, hi, K::SUPPORT * h_active, reach, &sp.x, &sp.h, domain, cand);
            soa.load(cand, &sp.h, &sp.m);
            nb.clear();
            nb.extend(cand.idx.iter().zip(&cand.pos).map(|(&b, &x)| source_view(b as usize, x)));
            let support2 = K::SUPPORT * K::SUPPORT;
            for (k, a) in (node.start as usize..node.end as usize).enumerate() {
                if !all && !tp.active[a] {
                    continue;
                }
                let n = soa.select(tp.x[a], support2 * tp.h[a] * tp.h[a], support2);
                let mut partners = soa.selected[..n].iter().map(|&j| (cand.idx[j as usize], &nb[j as usize]));
                chunk[k] = f(mine, &targets.view(a), &mut partners);
            }
        },
    );
    out
}

/// Drag on every particle of `targets` from its partners in `sources`.
pub(super) fn drag_pass<K: Kernel>(
    targets: &DragSide,
    sources: &DragSide,
    targets_are_gas: bool,
    domain: &Domain,
    grain: &Grain,
    prm: &DragParams,
    scheme: DragScheme,
    team: &Team,
) -> Vec<DragSums> {
    let empty = DragSums { t_s_min: f64::INFINITY, ..Default::default() };
    let view = |b: usize, x: Vec3| DragView { x, ..sources.view(b) };
    let mut out = over_drag_partners::<K, _, _, _>(
        targets,
        sources,
        false,
        domain,
        Some(team),
        empty,
        view,
        || (),
        |_, a, partners| drag_sums::<K>(a, partners.map(|(_, b)| b), targets_are_gas, grain, prm, scheme),
    );
    team.complete(targets.tree, &targets.particles.active, &mut out);
    out
}

/// The gas density at the particles of `dust`, `Σ_j m_j W(r_aj, max(h_a, h_j))` over their
/// drag partners in `gas` (`dust.gas_density = "dust_site"`): at every particle with `all`,
/// else at the active ones (the others get 0).
pub(super) fn gas_density_at<K: Kernel>(
    dust: &DragSide,
    gas: &DragSide,
    domain: &Domain,
    all: bool,
    team: &Team,
) -> Vec<f64> {
    // the partners' position (periodic image applied), h and mass only
    let view = |b: usize, x: Vec3| (x, gas.particles.h[b], gas.particles.m[b]);
    let mut out = over_drag_partners::<K, _, _, _>(
        dust,
        gas,
        all,
        domain,
        Some(team),
        0.0,
        view,
        || (),
        |_, a, partners| {
            // the terms `LANES` partners at a time (vectorised), summed in partner order
            let term = |x: Vec3, h: f64, m: f64| m * K::w(crate::vec3::norm(crate::vec3::sub(a.x, x)), a.h.max(h));
            // -0.0, as `Iterator::sum` starts (a dust particle without partners keeps its sign)
            let mut sum = -0.0;
            for_each_chunk(partners.map(|(_, &b)| b), ([0.0; 3], 1.0, 0.0), |chunk, count| {
                let mut t = [0.0; LANES];
                for l in 0..LANES {
                    let (x, h, m) = chunk[l];
                    t[l] = term(x, h, m);
                }
                for &tl in &t[..count] {
                    sum += tl;
                }
            });
            sum
        },
    );
    team.complete(dust.tree, if all { &[] } else { &dust.particles.active }, &mut out);
    out
}

/// The linear drag operator's pairs of every particle of `targets` with partners in `sources`
/// (t_s from the sides' `v_ref`): the implicit solver's cached operator, built whole on every
/// rank (pair lists are not exchanged). The lists' storage is taken from `spare` where it has
/// some ([`PairLists::into_storage`]).
#[allow(clippy::too_many_arguments)]
pub(super) fn drag_pair_lists<K: Kernel>(
    targets: &DragSide,
    sources: &DragSide,
    targets_are_gas: bool,
    domain: &Domain,
    grain: &Grain,
    prm: &DragParams,
    spare: &std::sync::Mutex<Vec<PairArena>>,
) -> PairLists {
    let view = |b: usize, x: Vec3| DragView { x, ..sources.view(b) };
    let (made, next) = (std::sync::Mutex::new(Vec::new()), std::sync::atomic::AtomicU32::new(0));
    let scratch = || {
        let id = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let mut arena = spare.lock().expect("the spare pair storage").pop().unwrap_or_default();
        arena.clear();
        ArenaSlot { id, arena, made: &made }
    };
    let each = |slot: &mut ArenaSlot, a: &DragView, partners: &mut dyn Iterator<Item = (u32, &DragView)>| {
        let ar = &mut slot.arena;
        let first = ar.pairs.len();
        drag_pairs::<K>(a, partners, targets_are_gas, grain, prm, &mut ar.pairs, &mut ar.states, &mut ar.recon);
        (slot.id, first as u32, ar.pairs.len() as u32)
    };
    // every active particle's, the halo's too: with divided memory an inactive own particle's
    // row takes the reverses of its active partners' pairs, wherever they are owned
    let at = over_drag_partners::<K, _, _, _>(targets, sources, false, domain, None, (0, 0, 0), view, scratch, each);
    let mut made = made.into_inner().expect("the pair storage made");
    made.sort_by_key(|&(id, _)| id);
    PairLists { arenas: made.into_iter().map(|(_, a)| a).collect(), at }
}

/// The drag operator's pairs of every particle of one phase with one other (none for the
/// inactive particles), in one set of arrays per thread that found them: no allocation per
/// particle, and storage that the next step end reuses.
pub(super) struct PairLists {
    /// The arrays, by the number [`ArenaSlot`] gave them.
    arenas: Vec<PairArena>,
    /// Per particle, the arrays holding its pairs and their range there (empty where it has
    /// none; the arrays are then unspecified).
    at: Vec<(u32, u32, u32)>,
}

/// Pairs of the drag operator, particle after particle: the pairs, their refresh states and
/// (with the reconstruction only) their mid-point corrections.
#[derive(Default)]
pub(super) struct PairArena {
    pairs: Vec<DragPair>,
    states: Vec<PairState>,
    recon: Vec<f64>,
}

impl PairArena {
    fn clear(&mut self) {
        self.pairs.clear();
        self.states.clear();
        self.recon.clear();
    }
}

/// One thread's [`PairArena`] in [`drag_pair_lists`], numbered in the order the threads took
/// theirs; handed to `made` when the thread is done.
struct ArenaSlot<'a> {
    id: u32,
    arena: PairArena,
    made: &'a std::sync::Mutex<Vec<(u32, PairArena)>>,
}

impl Drop for ArenaSlot<'_> {
    fn drop(&mut self) {
        let arena = std::mem::take(&mut self.arena);
        self.made.lock().expect("the pair storage made").push((self.id, arena));
    }
}

impl PairLists {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.at.len()
    }

    /// Particle `i`'s pairs, their refresh states and mid-point corrections (empty without the
    /// reconstruction).
    pub fn of(&self, i: usize) -> (&[DragPair], &[PairState], &[f64]) {
        let (k, first, end) = self.at[i];
        if first == end {
            return (&[], &[], &[]);
        }
        let ar = &self.arenas[k as usize];
        let range = first as usize..end as usize;
        (&ar.pairs[range.clone()], &ar.states[range.clone()], ar.recon.get(range).unwrap_or(&[]))
    }

    /// The lists' storage, for the next ones.
    pub fn into_storage(self) -> Vec<PairArena> {
        self.arenas
    }
}

/// The time-step limiter's neighbour pass (Saitoh & Makino 2009) from the particles `t` (tree
/// `t_tree`) to their neighbours in `s` (tree `s_tree`; the same phase for hydro, the other
/// phase for drag partners), pairs closer than `R max(h_a, h_b)`: for every active particle of
/// `t` the bin it must at least take, its neighbours' largest minus `offset` (1: at most twice
/// their step; 0: no longer than theirs), and every inactive neighbour in `s` more than one
/// bin longer than the active particle's bin so limited, with the bin it must move to.
#[allow(clippy::too_many_arguments)]
pub(super) fn neighbour_bins<K: Kernel>(
    t: &Particles,
    t_tree: &Tree,
    s: &Particles,
    s_tree: &Tree,
    ranges: &[Bins],
    domain: &Domain,
    offset: u8,
    team: &Team,
) -> (Vec<u8>, Vec<(u32, u8)>) {
    let mut limited = t.bin.clone();
    if s.is_empty() {
        return (limited, Vec::new());
    }
    // with divided memory the own particles only: a halo particle's wakes would repeat its
    // owner's from fewer neighbours
    let computes = computed(t_tree, &t.active);
    let active = &computes[..];
    let work = team.share(t_tree.active_groups(&mut limited, &t.x, &t.h, active), t_tree, active);
    let wakes: Vec<Vec<(u32, u8)>> = map_groups(
        work,
        t_tree,
        active,
        || (Candidates::default(), CandidateSoa::default()),
        |(cand, soa), (group, (lo, hi, h_active), chunk)| {
            let node = t_tree.nodes[group as usize];
            let mut wake = Vec::new();
            let live =
                || (node.start as usize..node.end as usize).enumerate().filter(|&(_, a)| active[a] && !t.fixed[a]);
            let Some(lowest) = live().map(|(_, a)| t.bin[a]).min() else { return wake };
            let reach = Reach::Symmetric { support: K::SUPPORT };
            let support2 = K::SUPPORT * K::SUPPORT;
            // neighbours closer than R max(h_a, h_b), among the candidates `keep` leaves
            let walk = |keep: &dyn Fn(usize) -> bool, cand: &mut Candidates, soa: &mut CandidateSoa| {
                s_tree.candidates_near_box_where(lo, hi, K::SUPPORT * h_active, reach, &s.x, &s.h, domain, keep, cand);
                soa.load(cand, &s.h, &s.m);
            };
            // 1. each bin at least its neighbours' largest minus `offset`: only nodes with a
            //    bin above the group's lowest plus `offset` can raise one
            walk(&|n| ranges[n].most > lowest.saturating_add(offset), cand, soa);
            let mut highest = 0;
            for (k, a) in live() {
                let n = soa.select(t.x[a], support2 * t.h[a] * t.h[a], support2);
                let mx = soa.selected[..n].iter().map(|&j| s.bin[cand.idx[j as usize] as usize]).max().unwrap_or(0);
                chunk[k] = t.bin[a].max(mx.saturating_sub(offset));
                highest = highest.max(chunk[k]);
            }
            // 2. wake the inactive neighbours more than one bin longer: only nodes holding
            //    an inactive particle below the group's highest bin minus one can have one
            walk(&|n| ranges[n].least.saturating_add(1) < highest, cand, soa);
            for (k, a) in live() {
                let bin_a = chunk[k];
                let n = soa.select(t.x[a], support2 * t.h[a] * t.h[a], support2);
                for &j in &soa.selected[..n] {
                    let b = cand.idx[j as usize] as usize;
                    if !s.active[b] && !s.fixed[b] && s.bin[b] + 1 < bin_a {
                        wake.push((b as u32, bin_a - 1));
                    }
                }
            }
            wake
        },
    );
    team.complete(t_tree, &t.active, &mut limited);
    // every rank's wakes in rank order: the single-process order, as the shares are in tree order
    let wakes: Vec<(u32, u8)> = wakes.into_iter().flatten().collect();
    if s_tree.halo.is_some() {
        return (limited, wakes_by_id(s, &wakes, team));
    }
    (limited, team.concat(&wakes))
}

/// With divided memory: every rank's wakes of particles of `s` (local indices), as the local
/// indices of the particles this rank holds (own or halo) with those ids (collective).
fn wakes_by_id(s: &Particles, wakes: &[(u32, u8)], team: &Team) -> Vec<(u32, u8)> {
    let mine: Vec<(u64, u8)> = wakes.iter().map(|&(j, b)| (s.id[j as usize], b)).collect();
    let local: std::collections::HashMap<u64, u32> = s.id.iter().enumerate().map(|(i, &id)| (id, i as u32)).collect();
    team.concat(&mine).into_iter().filter_map(|(id, b)| local.get(&id).map(|&j| (j, b))).collect()
}

/// The bins of a node's particles that matter to the limiter.
#[derive(Clone, Copy, Default)]
pub(super) struct Bins {
    /// The largest bin.
    most: u8,
    /// The smallest bin of a live inactive particle (`u8::MAX` if none).
    least: u8,
}

impl Bins {
    /// Of the particles `r` of `p`.
    fn of(p: &Particles, r: std::ops::Range<usize>) -> Bins {
        let most = p.bin[r.clone()].iter().copied().max().unwrap_or(0);
        let least = r.filter(|&b| !p.active[b] && !p.fixed[b]).map(|b| p.bin[b]).min().unwrap_or(u8::MAX);
        Bins { most, least }
    }

    /// Of the particles of two nodes.
    fn merged(self, other: Bins) -> Bins {
        Bins { most: self.most.max(other.most), least: self.least.min(other.least) }
    }
}

/// Per node of `tree`, the bins of its particles in `p` that matter to [`neighbour_bins`]
/// with `p` as sources: the largest (who could raise a bin) and the smallest of a live
/// inactive particle (who could need waking). Neighbours in bins close to a group's, which the
/// limiter keeps nearly everywhere, are then skipped whole nodes at a time.
pub(super) fn limiter_bins(p: &Particles, tree: &Tree) -> Vec<Bins> {
    tree.fold_nodes(|r| Bins::of(p, r), Bins::merged)
}

/// [`limiter_bins`] brought up to date after the bins of the particles `moved` (in particle
/// order) changed.
pub(super) fn refresh_limiter_bins(p: &Particles, tree: &Tree, bins: &mut [Bins], moved: &[usize]) {
    if !moved.is_empty() {
        tree.refold_nodes(bins, moved, |r| Bins::of(p, r), Bins::merged);
    }
}

/// The adaptive-softening term `G ζ_a/(2Ω_a)` of every particle (Price & Monaghan 2007;
/// PHYSICS.md §6.1): `ζ_a = (∂h_a/∂ρ_a) Σ_b m_b ∂φ(r_ab, h_a)/∂h_a`, `∂h/∂ρ = -h/(3ρ)`, over the
/// same phase's neighbours within the kernel support (∂φ/∂h vanishes beyond it). Only active
/// particles are computed: the others keep the term of their last density evaluation (`p.soft`),
/// as they keep its h, ρ and Ω.
pub(super) fn softening_term_pass<K: Kernel>(
    p: &Particles,
    tree: &Tree,
    domain: &Domain,
    table: &SofteningTable,
    g: f64,
    team: &Team,
) -> Vec<f64> {
    let mut out = if p.soft.len() == p.len() { p.soft.clone() } else { vec![0.0; p.len()] };
    let work = team.share(tree.active_groups(&mut out, &p.x, &p.h, &p.active), tree, &p.active);
    for_each_group(work, tree, &p.active, Candidates::default, |cand, (group, (lo, hi, h_active), chunk)| {
        let node = tree.nodes[group as usize];
        tree.candidates_near_box(lo, hi, K::SUPPORT * h_active, Reach::Gather, &p.x, &p.h, domain, cand);
        for (k, a) in (node.start as usize..node.end as usize).enumerate() {
            if !p.active[a] {
                continue;
            }
            let h_inv = 1.0 / p.h[a];
            let mut sum = 0.0;
            for (&b, xb) in cand.idx.iter().zip(&cand.pos) {
                let dx = [p.x[a][0] - xb[0], p.x[a][1] - xb[1], p.x[a][2] - xb[2]];
                let r = (dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2]).sqrt();
                if r == 0.0 {
                    continue; // no self energy (as in the potential)
                }
                sum += p.m[b as usize] * table.dphi_dh(r * h_inv);
            }
            let zeta = -p.h[a] / (3.0 * p.rho[a]) * sum * h_inv * h_inv;
            chunk[k] = 0.5 * g * zeta / p.omega[a];
        }
    });
    team.complete(tree, &p.active, &mut out);
    out
}

/// Velocity gradient of every particle over its own phase:
/// `(∇v)_a = -(1/(Ω_a ρ_a)) Σ_b m_b (v_a - v_b) ⊗ ∇_a W_ab(h_a)` (Price 2012, eq. 79), for the
/// drag reconstruction.
pub(super) fn velocity_gradient_pass<K: Kernel>(
    p: &Particles,
    tree: &Tree,
    domain: &Domain,
    team: &Team,
) -> Vec<[[f64; 3]; 3]> {
    let mut out = vec![[[0.0; 3]; 3]; p.len()];
    let work = team.share(tree.active_groups(&mut out, &p.x, &p.h, &[]), tree, &[]);
    for_each_group(work, tree, &[], Candidates::default, |cand, (group, _, chunk)| {
        let node = tree.nodes[group as usize];
        tree.candidates(group as usize, K::SUPPORT * node.h_max, Reach::Gather, &p.x, &p.h, domain, cand);
        for (k, a) in (node.start as usize..node.end as usize).enumerate() {
            let mut g = [[0.0; 3]; 3];
            for (&b, xb) in cand.idx.iter().zip(&cand.pos) {
                let dx = [p.x[a][0] - xb[0], p.x[a][1] - xb[1], p.x[a][2] - xb[2]];
                let r = (dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2]).sqrt();
                if r == 0.0 || r >= K::SUPPORT * p.h[a] {
                    continue;
                }
                let f = K::grad(r, p.h[a]) / r; // ∇W = f dx
                let b = b as usize;
                for i in 0..3 {
                    let dv = p.v[a][i] - p.v[b][i];
                    for c in 0..3 {
                        g[i][c] -= p.m[b] * dv * f * dx[c];
                    }
                }
            }
            let norm = 1.0 / (p.omega[a] * p.rho[a]);
            chunk[k] = g.map(|row| row.map(|x| x * norm));
        }
    });
    team.complete(tree, &[], &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::Cubic;
    use crate::particles::NewParticle;
    use crate::setups::uniform::SplitMix;

    /// A clump of `n` particles with smoothing lengths varying by 3×, bins 0–7 in patches (so
    /// that whole nodes share bins, as the limiter leaves them) with scattered outliers, and
    /// some active.
    fn phase(n: usize, seed: u64) -> (Particles, Tree) {
        let mut rng = SplitMix::new(seed);
        let mut p = Particles::default();
        for _ in 0..n {
            let x = [rng.uniform(), rng.uniform(), 0.3 * rng.uniform()];
            let h = 0.04 * (1.0 + 2.0 * rng.uniform());
            p.push(NewParticle { x, v: [0.0; 3], m: 1.0, h, u: 0.0, fixed: false });
        }
        let (tree, _) = rebuild_tree(&mut p, 8, 32);
        for i in 0..n {
            let patch = ((4.0 * p.x[i][0]) as u8 + (4.0 * p.x[i][1]) as u8) % 6;
            p.bin[i] = if rng.uniform() < 0.05 { (8.0 * rng.uniform()) as u8 } else { patch };
            p.active[i] = rng.uniform() < 0.3;
            p.fixed[i] = rng.uniform() < 0.02;
        }
        (p, tree)
    }

    /// The limiter's pass by brute force over every pair.
    fn brute_force(t: &Particles, s: &Particles, offset: u8) -> (Vec<u8>, Vec<(u32, u8)>) {
        let support = Cubic::SUPPORT;
        let mut limited = t.bin.clone();
        let mut wakes = Vec::new();
        for a in 0..t.len() {
            if !t.active[a] || t.fixed[a] {
                continue;
            }
            let near: Vec<usize> = (0..s.len())
                .filter(|&b| {
                    let d = crate::vec3::sub(t.x[a], s.x[b]);
                    let r = support * t.h[a].max(s.h[b]);
                    crate::vec3::dot(d, d) < r * r
                })
                .collect();
            let mx = near.iter().map(|&b| s.bin[b]).max().unwrap_or(0);
            limited[a] = t.bin[a].max(mx.saturating_sub(offset));
            for &b in &near {
                if !s.active[b] && !s.fixed[b] && s.bin[b] + 1 < limited[a] {
                    wakes.push((b as u32, limited[a] - 1));
                }
            }
        }
        wakes.sort_unstable();
        (limited, wakes)
    }

    #[test]
    fn the_pruned_limiter_pass_finds_what_every_pair_gives() {
        let domain = Domain::open([-1.0; 3], [2.0; 3]);
        let (gas, gas_tree) = phase(3000, 1);
        let (dust, dust_tree) = phase(2000, 2);
        let team = Team::serial();
        let mut raised = 0;
        let mut woken = 0;
        for (t, tt, s, st) in [
            (&gas, &gas_tree, &gas, &gas_tree),
            (&gas, &gas_tree, &dust, &dust_tree),
            (&dust, &dust_tree, &gas, &gas_tree),
        ] {
            for offset in [0, 1] {
                let (limited, mut wakes) =
                    neighbour_bins::<Cubic>(t, tt, s, st, &limiter_bins(s, st), &domain, offset, &team);
                wakes.sort_unstable();
                let (want_limited, want_wakes) = brute_force(t, s, offset);
                assert_eq!(limited, want_limited, "offset {offset}");
                assert_eq!(wakes, want_wakes, "offset {offset}");
                raised += limited.iter().zip(&t.bin).filter(|(l, b)| l != b).count();
                woken += wakes.len();
            }
        }
        // the case exercises both halves of the pass
        assert!(raised > 100 && woken > 100, "raised {raised}, woken {woken}");
    }
}
