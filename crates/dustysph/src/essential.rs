//! Locally essential trees: tree gravity across ranks that each hold only their own particles
//! (Salmon 1991, PhD thesis, Caltech; Warren & Salmon 1993, Supercomputing '93, 12; as in
//! GADGET-2's and PKDGRAV's exports, and in Phantom's MPI tree).
//!
//! The gravity walk (`crate::gravity`, PHYSICS.md §6) opens a node for a query group with
//! bounding box B and largest softening `h_max` unless the node passes the opening criterion
//! `s < θ d_min(com, B)`, its box does not touch B, and (unless nodes inside the softening
//! support are taken as softened multipoles) every pair is beyond the softening support. That
//! criterion is monotone: a node accepted for a box is accepted for every box inside it and every
//! smaller `h_max` ([`crate::gravity`]'s `opening`). So a rank that knows boxes covering another
//! rank's query groups can send it exactly what that rank's walks would touch:
//!
//! - the nodes opened for some box, with their children;
//! - the nodes first accepted for every box that reaches them, as *closed* leaves that keep
//!   their box, `h_max` and moments but no particles;
//! - the particles of the opened leaves.
//!
//! Walking that [`EssentialTree`] instead of the whole remote tree gives every group the same
//! interaction list in the same order, hence the same forces bit for bit (tested below). The
//! forces of a distributed run then differ from one process's only because each rank's tree is
//! built over its own particles: to the tree's own accuracy.
//!
//! The boxes a rank sends ([`target_boxes`]) are the tight boxes of its trees' nodes of about
//! `N / BOXES_PER_TREE` particles, never smaller than its query groups: each group lies inside
//! one of them, and a group's active extent inside its box. Open boundaries only, as the
//! gravity.

use crate::comm::Team;
use crate::gravity::{opening, GravityParams, Opening, Source};
use crate::tree::{Node, NodeKind, Tree};
use crate::vec3::Vec3;

/// The most boxes [`target_boxes`] makes for one target tree. More boxes fit the targets more
/// tightly (fewer nodes opened for empty space) and cost more box tests per exported node.
pub const BOXES_PER_TREE: usize = 1024;

/// A box of targets: lower corner, upper corner \[length\] and their largest softening length
/// \[length\].
pub type TargetBox = (Vec3, Vec3, f64);

/// The part of a source tree that walks for given target boxes need, with its particles: a
/// [`Source`] for [`crate::gravity::gravity_on_groups`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EssentialTree {
    /// Nodes in the source tree's layout (root first, children contiguous); closed nodes are
    /// leaves with an empty particle range.
    pub tree: Tree,
    /// Positions of the opened leaves' particles \[length\].
    pub x: Vec<Vec3>,
    /// Their masses \[mass\].
    pub m: Vec<f64>,
    /// Their softening lengths \[length\].
    pub h: Vec<f64>,
}

/// Words per node in [`EssentialTree::put`]: box 6, range 2, `h_max` 1, children 2, mass 1,
/// centre of mass 3, quadrupole 6, trace 1.
const NODE_WORDS: usize = 22;
/// Words per particle: position 3, mass 1, softening length 1.
const PARTICLE_WORDS: usize = 5;

impl EssentialTree {
    /// What walks of `src` for targets inside `boxes` touch (empty when `src` or `boxes` is).
    pub fn of(src: &Source, prm: &GravityParams, boxes: &[TargetBox]) -> EssentialTree {
        let mut out = EssentialTree::default();
        if src.tree.nodes.is_empty() || boxes.is_empty() {
            return out;
        }
        let all: Vec<u32> = (0..boxes.len() as u32).collect();
        out.tree.nodes.push(src.tree.nodes[0]);
        out.fill(src, prm, boxes, 0, 0, &all);
        out.tree.leaves.sort_by_key(|&l| out.tree.nodes[l as usize].start);
        out
    }

    /// Copy node `old` of `src` into slot `new`, opened for the boxes `open_for` (those whose
    /// walks reach it): opened for any of them, its children (or particles) follow; otherwise it
    /// is closed.
    fn fill(&mut self, src: &Source, prm: &GravityParams, boxes: &[TargetBox], old: u32, new: usize, open_for: &[u32]) {
        let n = src.tree.nodes[old as usize];
        let soften_nodes = prm.softens_nodes();
        let still_open: Vec<u32> = open_for
            .iter()
            .copied()
            .filter(|&b| {
                let (lo, hi, h_max) = boxes[b as usize];
                opening(&n, prm, soften_nodes, lo, hi, h_max) == Opening::Open
            })
            .collect();
        let mut copy = n;
        copy.start = self.x.len() as u32;
        match n.kind {
            _ if still_open.is_empty() => copy.kind = NodeKind::Leaf,
            NodeKind::Internal { first_child, n_children } => {
                let first = self.tree.nodes.len();
                let children = first_child as usize..first_child as usize + n_children as usize;
                self.tree.nodes.extend_from_slice(&src.tree.nodes[children]);
                copy.kind = NodeKind::Internal { first_child: first as u32, n_children };
                for c in 0..n_children as u32 {
                    self.fill(src, prm, boxes, first_child + c, first + c as usize, &still_open);
                }
            }
            NodeKind::Leaf => {
                let range = n.start as usize..n.end as usize;
                self.x.extend_from_slice(&src.x[range.clone()]);
                self.m.extend_from_slice(&src.m[range.clone()]);
                self.h.extend_from_slice(&src.h[range]);
                self.tree.leaves.push(new as u32);
            }
        }
        copy.end = self.x.len() as u32;
        self.tree.nodes[new] = copy;
    }

    /// This tree as a gravity source.
    pub fn source(&self) -> Source<'_> {
        Source { tree: &self.tree, x: &self.x, m: &self.m, h: &self.h }
    }

    /// Append this tree to `out` as words: node and particle counts, then the nodes, then the
    /// particles (every value exact: indices below 2⁵³ are exact in f64).
    pub fn put(&self, out: &mut Vec<f64>) {
        out.extend([self.tree.nodes.len() as f64, self.x.len() as f64]);
        for n in &self.tree.nodes {
            let (first, count) = match n.kind {
                NodeKind::Leaf => (0, 0),
                NodeKind::Internal { first_child, n_children } => (first_child, n_children),
            };
            out.extend_from_slice(&n.lo);
            out.extend_from_slice(&n.hi);
            out.extend([n.start as f64, n.end as f64, n.h_max, first as f64, count as f64, n.moments.mass]);
            out.extend_from_slice(&n.moments.com);
            out.extend_from_slice(&n.moments.quad);
            out.push(n.moments.trace);
        }
        for i in 0..self.x.len() {
            out.extend_from_slice(&self.x[i]);
            out.extend([self.m[i], self.h[i]]);
        }
    }

    /// Read one tree written by [`EssentialTree::put`] from the front of `w`; returns it and
    /// the words after it.
    pub fn get(w: &[f64]) -> (EssentialTree, &[f64]) {
        let (n_nodes, n_particles) = (w[0] as usize, w[1] as usize);
        let (nodes, rest) = w[2..].split_at(n_nodes * NODE_WORDS);
        let (particles, rest) = rest.split_at(n_particles * PARTICLE_WORDS);
        let v3 = |s: &[f64]| [s[0], s[1], s[2]];
        let mut out = EssentialTree::default();
        for (i, c) in nodes.chunks_exact(NODE_WORDS).enumerate() {
            let kind = match c[10] as u8 {
                0 => NodeKind::Leaf,
                n_children => NodeKind::Internal { first_child: c[9] as u32, n_children },
            };
            let moments = crate::tree::Moments {
                mass: c[11],
                com: v3(&c[12..15]),
                quad: std::array::from_fn(|k| c[15 + k]),
                trace: c[21],
            };
            let node = Node {
                lo: v3(&c[0..3]),
                hi: v3(&c[3..6]),
                start: c[6] as u32,
                end: c[7] as u32,
                h_max: c[8],
                kind,
                moments,
            };
            if kind == NodeKind::Leaf && node.end > node.start {
                out.tree.leaves.push(i as u32);
            }
            out.tree.nodes.push(node);
        }
        out.tree.leaves.sort_by_key(|&l| out.tree.nodes[l as usize].start);
        for c in particles.chunks_exact(PARTICLE_WORDS) {
            out.x.push(v3(c));
            out.m.push(c[3]);
            out.h.push(c[4]);
        }
        (out, rest)
    }
}

/// Boxes covering every query group of `tree` over the targets `x` with softening lengths
/// `h`: the tree's nodes, from the root down, each taken whole once it holds at most
/// `N / BOXES_PER_TREE` particles (or is a query group or a leaf), as the tight box of its
/// particles with their largest `h`. Tree nodes are compact, so the boxes are (merging runs of
/// groups along the curve instead would join groups on either side of a jump of the curve
/// into one large box). Every query group is one of these nodes or lies inside one.
pub fn target_boxes(tree: &Tree, x: &[Vec3], h: &[f64]) -> Vec<TargetBox> {
    let Some(root) = tree.nodes.first() else { return Vec::new() };
    let group_size = tree.groups.iter().map(|&g| tree.nodes[g as usize].end - tree.nodes[g as usize].start).max();
    let whole = ((root.end - root.start) as usize).div_ceil(BOXES_PER_TREE).max(group_size.unwrap_or(0) as usize);
    let mut boxes = Vec::new();
    let mut stack = vec![0u32];
    while let Some(ni) = stack.pop() {
        let n = &tree.nodes[ni as usize];
        match n.kind {
            NodeKind::Internal { first_child, n_children } if (n.end - n.start) as usize > whole => {
                stack.extend((first_child..first_child + n_children as u32).rev());
            }
            _ => boxes.push(extent(n.start as usize..n.end as usize, x, h)),
        }
    }
    boxes
}

/// The bounding box of the particles `range` and their largest `h`.
fn extent(range: std::ops::Range<usize>, x: &[Vec3], h: &[f64]) -> TargetBox {
    let (lo, hi) = crate::tree::bounding_box(&x[range.clone()]);
    (lo, hi, h[range].iter().copied().fold(0.0, f64::max))
}

/// Send every other rank the essential trees of `sources` for its target boxes, and receive
/// theirs (collective): `boxes` are this rank's target boxes (every target tree's
/// [`target_boxes`], concatenated). Returns the other ranks' trees, rank by rank and in their
/// sources' order, and how many words this rank sent.
pub fn exchange(
    team: &Team,
    sources: &[Source],
    prm: &GravityParams,
    boxes: &[TargetBox],
) -> (Vec<EssentialTree>, usize) {
    let (received, sent) = team.answer_requests(boxes, |theirs| {
        let mut out = Vec::new();
        for src in sources {
            EssentialTree::of(src, prm, theirs).put(&mut out);
        }
        out
    });
    let mut trees = Vec::new();
    for words in &received {
        let mut rest = &words[..];
        while !rest.is_empty() {
            let (t, r) = EssentialTree::get(rest);
            trees.push(t);
            rest = r;
        }
    }
    (trees, sent)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::comm::InProcess;
    use crate::gravity::{direct_gravity, tree_gravity, GravitySums, Softening, SofteningTable};
    use crate::kernel::Cubic;
    use crate::tree::morton_sort;

    /// A Plummer-like clump of `n` particles (scale 1, deterministic), Morton-sorted, with
    /// smoothing lengths from the local density and equal masses.
    fn clump(n: usize, seed: u64, centre: Vec3) -> (Vec<Vec3>, Vec<f64>, Vec<f64>) {
        let mut s = seed;
        let mut uniform = move || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let x: Vec<Vec3> = (0..n)
            .map(|_| {
                let r = 1.0 / (uniform().powf(-2.0 / 3.0) - 1.0).sqrt().clamp(0.25, 1e3); // r ≤ 4
                let (cz, phi) = (2.0 * uniform() - 1.0, 2.0 * std::f64::consts::PI * uniform());
                let sz = (1.0 - cz * cz).sqrt();
                [centre[0] + r * sz * phi.cos(), centre[1] + r * sz * phi.sin(), centre[2] + r * cz]
            })
            .collect();
        let (order, _) = morton_sort(&x);
        let x: Vec<Vec3> = order.iter().map(|&i| x[i as usize]).collect();
        let h = x
            .iter()
            .map(|p| {
                let r2 = p.iter().zip(&centre).map(|(a, b)| (a - b) * (a - b)).sum::<f64>();
                0.1 * (1.0 + r2).powf(0.625) * (1000.0 / n as f64).cbrt()
            })
            .collect();
        (x, vec![1.0 / n as f64; n], h)
    }

    fn params(fixed_h: Option<f64>, plummer: bool) -> GravityParams {
        let softening =
            if plummer { Softening::Plummer(0.05) } else { Softening::Kernel(SofteningTable::new::<Cubic>()) };
        GravityParams { g: 1.0, theta: 0.5, softening, fixed_h }
    }

    fn build(x: &[Vec3], h: &[f64], m: &[f64]) -> Tree {
        Tree::build(x, h, m, 8, 32)
    }

    /// The particles `idx` of `x, m, h` in their own Morton order, with their tree: what one
    /// rank holds.
    struct Local {
        idx: Vec<usize>,
        x: Vec<Vec3>,
        m: Vec<f64>,
        h: Vec<f64>,
        tree: Tree,
    }

    fn local(idx: impl Iterator<Item = usize>, x: &[Vec3], m: &[f64], h: &[f64]) -> Local {
        let idx: Vec<usize> = idx.collect();
        let (order, keys) = morton_sort(&idx.iter().map(|&i| x[i]).collect::<Vec<_>>());
        let idx: Vec<usize> = order.iter().map(|&k| idx[k as usize]).collect();
        let (x, m, h): (Vec<Vec3>, Vec<f64>, Vec<f64>) = (
            idx.iter().map(|&i| x[i]).collect(),
            idx.iter().map(|&i| m[i]).collect(),
            idx.iter().map(|&i| h[i]).collect(),
        );
        let tree = Tree::build_with_keys(&keys, &x, &h, &m, 8, 32);
        Local { idx, x, m, h, tree }
    }

    impl Local {
        fn source(&self) -> Source<'_> {
            Source { tree: &self.tree, x: &self.x, m: &self.m, h: &self.h }
        }
    }

    /// Gravity on the targets from the source `src` alone.
    fn field(tgt: &Tree, x: &[Vec3], h: &[f64], src: Source, prm: &GravityParams) -> Vec<GravitySums> {
        tree_gravity(tgt, x, h, &[], &[src], prm)
    }

    #[test]
    fn walking_an_essential_tree_gives_the_forces_of_the_whole_tree_bit_for_bit() {
        let (xs, ms, hs) = clump(3000, 1, [0.0; 3]);
        let src_tree = build(&xs, &hs, &ms);
        let src = Source { tree: &src_tree, x: &xs, m: &ms, h: &hs };
        // overlapping, nearby and distant target sets
        for (centre, n) in [([0.3, -0.2, 0.1], 800), ([2.5, 0.0, 0.0], 600), ([12.0, 3.0, -4.0], 500)] {
            let (xt, mt, ht) = clump(n, 7, centre);
            let tgt = build(&xt, &ht, &mt);
            let boxes = target_boxes(&tgt, &xt, &ht);
            for prm in [params(None, false), params(Some(0.08), false), params(None, true)] {
                let et = EssentialTree::of(&src, &prm, &boxes);
                let whole = field(&tgt, &xt, &ht, src, &prm);
                let essential = field(&tgt, &xt, &ht, et.source(), &prm);
                assert_eq!(whole, essential, "targets at {centre:?}, {:?}", prm.softening);
                // and it is smaller the farther the targets are
                if centre[0] > 10.0 {
                    assert!(et.x.len() < xs.len() / 20, "{} of {} particles sent", et.x.len(), xs.len());
                    assert!(et.tree.nodes.len() < src_tree.nodes.len() / 5);
                }
            }
        }
    }

    #[test]
    fn active_extents_inside_the_boxes_find_the_same_forces_too() {
        let (xs, ms, hs) = clump(2000, 3, [0.0; 3]);
        let src_tree = build(&xs, &hs, &ms);
        let src = Source { tree: &src_tree, x: &xs, m: &ms, h: &hs };
        let (xt, mt, ht) = clump(1000, 9, [1.0, 1.0, 0.0]);
        let tgt = build(&xt, &ht, &mt);
        let active: Vec<bool> = (0..xt.len()).map(|i| i % 7 == 3).collect();
        let prm = params(None, false);
        let et = EssentialTree::of(&src, &prm, &target_boxes(&tgt, &xt, &ht));
        let whole = tree_gravity(&tgt, &xt, &ht, &active, &[src], &prm);
        let essential = tree_gravity(&tgt, &xt, &ht, &active, &[et.source()], &prm);
        assert_eq!(whole, essential);
    }

    #[test]
    fn essential_trees_round_trip_through_words_exactly() {
        let (xs, ms, hs) = clump(1500, 5, [0.0; 3]);
        let src_tree = build(&xs, &hs, &ms);
        let src = Source { tree: &src_tree, x: &xs, m: &ms, h: &hs };
        let (xt, mt, ht) = clump(300, 11, [3.0, 0.0, 0.0]);
        let tgt = build(&xt, &ht, &mt);
        let prm = params(None, false);
        let a = EssentialTree::of(&src, &prm, &target_boxes(&tgt, &xt, &ht));
        let b = EssentialTree::of(&src, &prm, &target_boxes(&tgt, &xt, &ht)[..1]);
        let mut w = Vec::new();
        a.put(&mut w);
        b.put(&mut w);
        let (a2, rest) = EssentialTree::get(&w);
        let (b2, rest) = EssentialTree::get(rest);
        assert!(rest.is_empty());
        assert_eq!(a2, a);
        assert_eq!(b2, b);
        assert!(!a.x.is_empty() && a.x.len() < xs.len());
    }

    /// One clump split along the Morton curve over `size` ranks, gas-like and dust-like halves
    /// as two source sets: gravity on each rank's particles from its own trees and the others'
    /// essential trees.
    fn distributed(size: usize, x: &[Vec3], m: &[f64], h: &[f64], prm: &GravityParams) -> Vec<GravitySums> {
        let per_rank: Vec<Vec<(usize, GravitySums)>> = InProcess::run(size, |team| {
            let n = x.len();
            let mine = n * team.rank() / size..n * (team.rank() + 1) / size;
            // two phases on each rank: alternate particles
            let phases = [0, 1].map(|k| local(mine.clone().filter(|i| i % 2 == k), x, m, h));
            let own: Vec<Source> = phases.iter().map(Local::source).collect();
            let boxes: Vec<TargetBox> = phases.iter().flat_map(|p| target_boxes(&p.tree, &p.x, &p.h)).collect();
            let (imported, _) = exchange(&team, &own, prm, &boxes);
            let mut sources = own.clone();
            sources.extend(imported.iter().map(EssentialTree::source));
            let mut out = Vec::new();
            for p in &phases {
                let a = tree_gravity(&p.tree, &p.x, &p.h, &[], &sources, prm);
                out.extend(p.idx.iter().copied().zip(a));
            }
            out
        });
        let mut all = vec![GravitySums::default(); x.len()];
        for (i, s) in per_rank.into_iter().flatten() {
            all[i] = s;
        }
        all
    }

    #[test]
    fn gravity_across_ranks_matches_one_process_to_the_trees_accuracy() {
        let (x, m, h) = clump(6000, 21, [0.0; 3]);
        let prm = params(None, false);
        let tree = build(&x, &h, &m);
        let single = tree_gravity(&tree, &x, &h, &[], &[Source { tree: &tree, x: &x, m: &m, h: &h }], &prm);
        let sample: Vec<usize> = (0..x.len()).step_by(13).collect();
        let exact = direct_gravity(&sample, &x, &m, &h, &prm);
        let norm = |v: Vec3| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        let errors = |a: &[GravitySums]| -> (f64, f64) {
            let mut e: Vec<f64> =
                sample.iter().zip(&exact).map(|(&i, d)| norm(crate::vec3::sub(a[i].a, d.a)) / norm(d.a)).collect();
            e.sort_by(f64::total_cmp);
            (e[e.len() / 2], e[e.len() * 99 / 100])
        };
        let (median_1, p99_1) = errors(&single);
        assert!(p99_1 < 1e-2, "the tree itself: p99 {p99_1}");
        for size in [1, 2, 3, 4] {
            let many = distributed(size, &x, &m, &h, &prm);
            let (median, p99) = errors(&many);
            // each rank's trees are built over its own particles, so the errors differ from the
            // single tree's, but stay of its size: a lost or doubled piece of a remote tree
            // would give errors of order its mass fraction, 1e-1
            assert!(median < 2.0 * median_1 && p99 < 2.0 * p99_1, "{size} ranks: {median} {p99} vs {median_1} {p99_1}");
            // the potential as well
            for (&i, d) in sample.iter().zip(&exact) {
                assert!((many[i].phi - d.phi).abs() < 1e-2 * d.phi.abs(), "{size} ranks, particle {i}");
            }
        }
    }

    #[test]
    fn the_exchange_sends_each_rank_exactly_its_essential_trees() {
        // on 3 ranks, what each rank receives walks like the others' whole trees, bit for bit
        let (x, m, h) = clump(3000, 33, [0.0; 3]);
        let prm = params(Some(0.05), false);
        let size = 3;
        let ranks: Vec<Local> =
            (0..size).map(|r| local(x.len() * r / size..x.len() * (r + 1) / size, &x, &m, &h)).collect();
        let results = InProcess::run(size, |team| {
            let r = team.rank();
            let me = &ranks[r];
            let (imported, sent) = exchange(&team, &[me.source()], &prm, &target_boxes(&me.tree, &me.x, &me.h));
            let mut via_essential = vec![me.source()];
            via_essential.extend(imported.iter().map(EssentialTree::source));
            let mut via_whole = vec![me.source()];
            via_whole.extend((0..size).filter(|&q| q != r).map(|q| ranks[q].source()));
            let a = tree_gravity(&me.tree, &me.x, &me.h, &[], &via_essential, &prm);
            let b = tree_gravity(&me.tree, &me.x, &me.h, &[], &via_whole, &prm);
            // less than the whole tree and particles to each other rank
            let everything = (size - 1) * (me.tree.nodes.len() * NODE_WORDS + me.x.len() * PARTICLE_WORDS);
            (a == b, imported.len(), sent, everything)
        });
        for (r, (same, n, sent, everything)) in results.into_iter().enumerate() {
            assert!(same, "rank {r}");
            assert_eq!(n, size - 1);
            assert!(sent > 0 && sent < everything, "rank {r} sent {sent} words of {everything}");
        }
    }
}
