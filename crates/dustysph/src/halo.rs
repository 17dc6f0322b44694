//! Halo (ghost) particles: what a rank that holds only its own particles must import from the
//! others before a neighbour loop (issue 7, stage 2; as in GADGET-2's and Phantom's MPI
//! exports, Springel 2005, MNRAS 364, 1105, §5).
//!
//! A neighbour loop walks the tree once per query group, for the box of the group's active
//! particles and a search radius (`Tree::candidates_near_box`): within `radius` of the box for
//! the density's gather (PHYSICS.md §1.2), within `max(radius, support h_b)` for the forces'
//! gather–scatter (§2). The particles of another rank that such a walk would find are exactly
//! those that the same query finds in that rank's tree, whatever the tree: so each rank sends
//! its queries (one all-gather of 7 words each), every rank answers each other rank's queries
//! over its own tree ([`exports`]), and one all-to-all brings each rank its halo ([`exchange`]).
//!
//! With the halo merged into the rank's own particles in the global order of the
//! space-filling curve, every neighbour list holds the single-process neighbours in the
//! single-process order, with extra candidates beyond the kernel's support only; those add an
//! exact zero to the density's running sums. So the density is the single-process density bit
//! for bit (tested below on 1 to 4 ranks, open and periodic), as long as each particle's
//! Newton–Raphson iteration for h stays inside the search radius (the loop widens the search
//! and repeats it otherwise; its bisection fall-back, rare, brackets with the search radius).

use crate::comm::{Team, Words};
use crate::density::{solve_h, DensityError, DensityResult};
use crate::domain::Domain;
use crate::kernel::Kernel;
use crate::lanes::Neighbours;
use crate::tree::{Candidates, Reach, Tree};
use crate::vec3::Vec3;

/// Where a rank's particles of one phase come from, when it holds its own segment of the curve
/// and a halo: its arrays are the halo from lower ranks, its own particles, then the halo from
/// higher ranks (all in the global curve order, since every rank owns a contiguous range of
/// keys). A loop computes the groups that hold own particles; the results of the own particles
/// that other ranks hold as halo are then sent to them (`comm::Team::complete`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Plan {
    /// This rank's own particles.
    pub own: std::ops::Range<usize>,
    /// Per rank, the own particles it holds as halo (ascending; its copies are in this order).
    pub send: Vec<Vec<u32>>,
    /// Per rank, this rank's halo particles that it owns (ascending).
    pub recv: Vec<Vec<u32>>,
    /// Every particle's h when the halo was found (what its reach was measured from).
    pub h_built: Vec<f64>,
    /// Every particle's Morton key at the last sort (the order of the arrays until the next).
    pub keys: Vec<u64>,
    /// The place of the first own particle in the global order (every rank's own particles,
    /// in rank order).
    pub offset: usize,
    /// Every particle's position when the halo was found (how far it has moved since).
    pub x_built: Vec<Vec3>,
}

impl Plan {
    /// Whether particle `i` is this rank's own.
    pub fn owns(&self, i: usize) -> bool {
        self.own.contains(&i)
    }
}

/// One neighbour query: the lower and upper corners of a group's active particles \[length\]
/// and the search radius \[length\].
pub type Query = (Vec3, Vec3, f64);

/// The particles of `tree` (tree order, over `x` with smoothing lengths `h`) that any of
/// `queries` finds under `reach` in `domain`, each once, in ascending order.
pub fn exports(tree: &Tree, x: &[Vec3], h: &[f64], domain: &Domain, queries: &[Query], reach: Reach) -> Vec<u32> {
    let mut wanted = vec![false; x.len()];
    mark_exports(tree, x, h, domain, queries, reach, |_| true, &mut wanted);
    (0..x.len() as u32).filter(|&b| wanted[b as usize]).collect()
}

/// Mark in `wanted` (one flag per particle of `tree`) the particles `b` with `keep(b)` that
/// any of `queries` finds under `reach` in `domain` ([`exports`], filtered).
#[allow(clippy::too_many_arguments)]
pub fn mark_exports(
    tree: &Tree,
    x: &[Vec3],
    h: &[f64],
    domain: &Domain,
    queries: &[Query],
    reach: Reach,
    keep: impl Fn(usize) -> bool,
    wanted: &mut [bool],
) {
    let mut cand = Candidates::default();
    for &(lo, hi, radius) in queries {
        tree.candidates_near_box(lo, hi, radius, reach, x, h, domain, &mut cand);
        cand.idx.iter().filter(|&&b| keep(b as usize)).for_each(|&b| wanted[b as usize] = true);
    }
}

/// Send every other rank the records of the particles its `queries` find here, and receive
/// this rank's halo (collective): `queries` are this rank's, `find` answers another rank's
/// over this rank's particles (usually [`exports`]), `record` makes the record of particle
/// `b`. Returns the records received, rank by rank in rank order, each rank's in its order.
pub fn exchange<T: Words>(
    team: &Team,
    queries: &[Query],
    find: impl Fn(&[Query]) -> Vec<u32>,
    record: impl Fn(u32) -> T,
) -> Vec<T> {
    let (received, _) = team.answer_requests(queries, |theirs| {
        let mut out = Vec::new();
        find(theirs).into_iter().for_each(|b| record(b).put(&mut out));
        out
    });
    received.iter().flat_map(|words| words.chunks_exact(T::WORDS).map(T::get)).collect()
}

/// One query per query group of `tree` over `x` with smoothing lengths `h`: the group's box
/// and `reach` times its largest h as the radius (`support × 1.05` for the density's first
/// search, `support` for the forces', more where h may grow before the loop).
pub fn group_queries(tree: &Tree, x: &[Vec3], h: &[f64], reach: f64) -> Vec<Query> {
    tree.groups
        .iter()
        .filter_map(|&g| tree.active_extent(g as usize, x, h, &[]))
        .map(|(lo, hi, h_max)| (lo, hi, reach * h_max))
        .collect()
}

/// A particle as a halo or migration record for the density: its place on the global curve
/// (any order all ranks agree on), position, h and mass.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ghost {
    /// Place on the curve (sorting by it gives the single-process order).
    pub order: u64,
    /// Position \[length\].
    pub x: Vec3,
    /// Smoothing length \[length\].
    pub h: f64,
    /// Mass \[mass\].
    pub m: f64,
}

impl Words for Ghost {
    const WORDS: usize = 6;
    fn put(&self, out: &mut Vec<f64>) {
        out.extend([f64::from_bits(self.order), self.x[0], self.x[1], self.x[2], self.h, self.m]);
    }
    fn get(w: &[f64]) -> Self {
        Ghost { order: w[0].to_bits(), x: [w[1], w[2], w[3]], h: w[4], m: w[5] }
    }
}

/// The engine's density loop (`engine::loops`), reduced to one phase and one thread, for
/// checking halos: for each query group of `tree` with a particle that `computes`, the
/// candidates within `support × 1.05 h_max` of the group's box (widened and repeated while a
/// particle needs more), then each particle's h–ρ solve (`density::solve_h`). Its results
/// are the engine's bits for the same particles and first guesses of h.
pub fn densities<K: Kernel>(
    tree: &Tree,
    x: &[Vec3],
    h: &[f64],
    m: &[f64],
    domain: &Domain,
    (hfact, tolh): (f64, f64),
    computes: impl Fn(usize) -> bool,
) -> Vec<Option<DensityResult>> {
    let mut out = vec![None; x.len()];
    let (mut cand, mut nb) = (Candidates::default(), Neighbours::default());
    for &g in &tree.groups {
        let node = tree.nodes[g as usize];
        let range = node.start as usize..node.end as usize;
        if !range.clone().any(&computes) {
            continue;
        }
        let (lo, hi, h_max) = tree.active_extent(g as usize, x, h, &[]).expect("a group has particles");
        let mut h_search = 1.05 * h_max;
        'search: loop {
            let r = K::SUPPORT * h_search;
            tree.candidates_near_box(lo, hi, r, Reach::Gather, x, h, domain, &mut cand);
            for a in range.clone().filter(|&a| computes(a)) {
                nb.clear();
                for (&b, p) in cand.idx.iter().zip(&cand.pos) {
                    let d = [x[a][0] - p[0], x[a][1] - p[1], x[a][2] - p[2]];
                    if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < r * r {
                        nb.push(*p, m[b as usize]);
                    }
                }
                nb.pad();
                match solve_h::<K>(x[a], m[a], h[a], hfact, tolh, h_search, &nb) {
                    Ok(res) => out[a] = Some(res),
                    Err(DensityError::NeedsLargerSearch(hn)) => {
                        h_search = 1.1 * hn;
                        continue 'search;
                    }
                }
            }
            break;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::comm::InProcess;
    use crate::kernel::Quintic;
    use crate::tree::morton_sort;

    /// A clumpy cloud of `n` particles in the unit box, in Morton order, with keys, unequal
    /// masses and a first guess of h.
    fn cloud(n: usize) -> (Vec<Vec3>, Vec<u64>, Vec<f64>, Vec<f64>) {
        let mut s = 12345u64;
        let mut u = move || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let x: Vec<Vec3> = (0..n)
            .map(|i| {
                if i % 3 == 0 {
                    // a denser clump
                    [0.3 + 0.2 * u(), 0.6 + 0.2 * u(), 0.4 + 0.2 * u()]
                } else {
                    [u(), u(), u()]
                }
            })
            .collect();
        let (order, keys) = morton_sort(&x);
        let x: Vec<Vec3> = order.iter().map(|&i| x[i as usize]).collect();
        let m: Vec<f64> = (0..n).map(|i| (1.0 + 0.5 * (i % 5) as f64) / n as f64).collect();
        let h = vec![1.2 * (1.0 / n as f64).cbrt(); n];
        (x, keys, m, h)
    }

    /// The density of every particle computed on `size` ranks, each holding a contiguous
    /// piece of the curve plus its halo.
    fn on_ranks(size: usize, domain: &Domain, reach: f64) -> (Vec<DensityResult>, Vec<usize>) {
        let (x, keys, m, h) = cloud(20000);
        let results = InProcess::run(size, |team| {
            let mine = x.len() * team.rank() / size..x.len() * (team.rank() + 1) / size;
            let (xo, ho, mo) = (&x[mine.clone()], &h[mine.clone()], &m[mine.clone()]);
            let tree = Tree::build_with_keys(&keys[mine.clone()], xo, ho, mo, 8, 32);
            // this rank's queries: its groups' boxes, with a radius of `reach` h_max supports
            // (generous: h may grow)
            let queries = group_queries(&tree, xo, ho, Quintic::SUPPORT * reach);
            let halo = exchange(
                &team,
                &queries,
                |q| exports(&tree, xo, ho, domain, q, Reach::Gather),
                |b| Ghost {
                    order: (mine.start + b as usize) as u64,
                    x: xo[b as usize],
                    h: ho[b as usize],
                    m: mo[b as usize],
                },
            );
            // own and halo particles merged in the global order of the curve
            let mut all: Vec<Ghost> =
                mine.clone().map(|i| Ghost { order: i as u64, x: x[i], h: h[i], m: m[i] }).collect();
            all.extend(halo.iter().copied());
            all.sort_by_key(|g| g.order);
            let (xa, ha, ma): (Vec<Vec3>, Vec<f64>, Vec<f64>) = (
                all.iter().map(|g| g.x).collect(),
                all.iter().map(|g| g.h).collect(),
                all.iter().map(|g| g.m).collect(),
            );
            let ka: Vec<u64> = all.iter().map(|g| keys[g.order as usize]).collect();
            let merged = Tree::build_with_keys(&ka, &xa, &ha, &ma, 8, 32);
            let own = |a: usize| mine.contains(&(all[a].order as usize));
            let res = densities::<Quintic>(&merged, &xa, &ha, &ma, domain, (1.0, 1e-6), own);
            let got: Vec<(usize, DensityResult)> =
                all.iter().zip(res).filter_map(|(g, r)| r.map(|r| (g.order as usize, r))).collect();
            (got, halo.len())
        });
        let mut out = vec![DensityResult { h: 0.0, rho: 0.0, omega: 0.0, neighbours: 0 }; x.len()];
        let mut seen = vec![0u32; x.len()];
        let mut halo_sizes = Vec::new();
        for (got, halo) in results {
            for (i, r) in got {
                out[i] = r;
                seen[i] += 1;
            }
            halo_sizes.push(halo);
        }
        assert!(seen.iter().all(|&s| s == 1), "every particle computed once");
        (out, halo_sizes)
    }

    #[test]
    fn densities_with_halos_are_the_single_process_densities_bit_for_bit() {
        for domain in [Domain::open([0.0; 3], [1.0; 3]), Domain::periodic([0.0; 3], [1.0; 3])] {
            let (single, none) = on_ranks(1, &domain, 1.5);
            assert_eq!(none, vec![0]);
            let mut counts: Vec<u32> = single.iter().map(|r| r.neighbours).collect();
            counts.sort_unstable();
            assert!(single.iter().all(|r| r.rho > 0.0 && r.omega > 0.0), "{:?}", domain.periodic);
            assert!(
                counts[counts.len() / 2] > 80 && counts[0] > 0,
                "neighbours: {} .. {}",
                counts[0],
                counts[counts.len() - 1]
            );
            for size in [2, 3, 4] {
                let (many, halos) = on_ranks(size, &domain, 1.5);
                let n = single.len();
                // a halo is a part of the others' particles, not all of them
                assert!(halos.iter().all(|&k| k > 0 && k < n - n / size), "{size} ranks: halos {halos:?}");
                for (i, (a, b)) in single.iter().zip(&many).enumerate() {
                    assert!(
                        a.h.to_bits() == b.h.to_bits()
                            && a.rho.to_bits() == b.rho.to_bits()
                            && a.omega.to_bits() == b.omega.to_bits()
                            && a.neighbours == b.neighbours,
                        "{size} ranks, periodic {:?}, particle {i}: {a:?} vs {b:?}",
                        domain.periodic
                    );
                }
            }
        }
    }

    #[test]
    fn a_halo_short_of_the_support_changes_the_densities() {
        // the test above can fail: with queries reaching only half a support the imported
        // particles miss neighbours, and the particles near the cuts get other densities
        let domain = Domain::open([0.0; 3], [1.0; 3]);
        let (single, _) = on_ranks(1, &domain, 1.5);
        let (short, _) = on_ranks(2, &domain, 0.5);
        let differ = single.iter().zip(&short).filter(|(a, b)| a.rho != b.rho).count();
        assert!(differ > 10, "{differ} densities differ");
    }
}
