//! Octree over Morton-ordered particles with leaf buckets: neighbour search now, gravity later.
//!
//! Build (Warren & Salmon 1993 style): particles get 63-bit Morton keys (21 bits per dimension)
//! in the cube enclosing them, are sorted by key (the caller permutes its arrays with the
//! returned order, so every node covers a contiguous index range), and the octree is cut from
//! the sorted keys top-down until a node holds at most `bucket` particles. Cost O(N log N).
//!
//! Each node carries its tight bounding box, the largest h inside it and its mass moments
//! (mass, centre of mass, traceless quadrupole), which tree gravity ([`crate::gravity`]) uses.
//!
//! Queries work by leaf group: the candidate neighbours of a whole leaf are found once, by one
//! walk with the leaf's bounding box, and then shared by all its particles. Periodic images are
//! handled by walking once per image shift whose translated root box reaches the leaf; the
//! candidate positions are returned already shifted, so pair loops never apply minimum images.
//! Correct when every search radius is below half the smallest periodic box side.

use crate::domain::Domain;
use crate::vec3::Vec3;
use rayon::prelude::*;

/// Mass moments of a node, about its centre of mass.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Moments {
    /// Total mass \[mass\].
    pub mass: f64,
    /// Centre of mass \[length\].
    pub com: Vec3,
    /// Traceless quadrupole `Q_ij = Σ m (3 δx_i δx_j - δx² δ_ij)` as (xx, yy, zz, xy, xz, yz)
    /// [mass length²].
    pub quad: [f64; 6],
    /// Trace of the second moment `Σ m δx²` [mass length²], which the traceless `Q` drops: it
    /// is needed where the potential is softened (`∇²φ ≠ 0`).
    pub trace: f64,
}

/// Add the traceless quadrupole of a point mass `m` at offset `d` to `q`, and its `m d²` to
/// `trace`.
#[inline]
fn add_point_quadrupole(q: &mut [f64; 6], trace: &mut f64, m: f64, d: Vec3) {
    let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    *trace += m * d2;
    q[0] += m * (3.0 * d[0] * d[0] - d2);
    q[1] += m * (3.0 * d[1] * d[1] - d2);
    q[2] += m * (3.0 * d[2] * d[2] - d2);
    q[3] += m * 3.0 * d[0] * d[1];
    q[4] += m * 3.0 * d[0] * d[2];
    q[5] += m * 3.0 * d[1] * d[2];
}

/// What a node is: a leaf (its particles are `start..end`) or an internal node with children.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum NodeKind {
    /// A bucket of at most `bucket` particles.
    Leaf,
    /// Children are `first_child .. first_child + n_children` in the node array.
    Internal {
        /// Index of the first child node.
        first_child: u32,
        /// Number of (non-empty) children, 1 to 8.
        n_children: u8,
    },
}

/// One tree node.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Node {
    /// Tight bounding box, lower corner \[length\].
    pub lo: Vec3,
    /// Tight bounding box, upper corner \[length\].
    pub hi: Vec3,
    /// First particle index.
    pub start: u32,
    /// One past the last particle index.
    pub end: u32,
    /// Largest smoothing length inside \[length\].
    pub h_max: f64,
    /// Leaf or internal.
    pub kind: NodeKind,
    /// Mass moments.
    pub moments: Moments,
}

/// The tree: nodes (root first, children of a node contiguous), the leaf list and the query
/// groups, both in particle order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Tree {
    /// All nodes; `nodes[0]` is the root.
    pub nodes: Vec<Node>,
    /// Indices of leaf nodes, ordered by their particle ranges (they tile `0..N`).
    pub leaves: Vec<u32>,
    /// Query groups: the largest nodes holding at most `group_size` particles, ordered by their
    /// particle ranges (they tile `0..N`). Octree leaves hold a few particles each (an octant
    /// split of a full bucket leaves ~bucket/8 per child), too few to share a neighbour walk;
    /// groups of tens of particles amortise it.
    pub groups: Vec<u32>,
    /// With divided memory (`halo`): which of the particles are this rank's own and who holds
    /// copies of them; None when the tree holds the whole phase.
    pub halo: Option<std::sync::Arc<crate::halo::Plan>>,
}

/// Spread the low 21 bits of `v` so that there are two zero bits between each.
fn spread_bits(v: u64) -> u64 {
    let mut x = v & 0x1f_ffff;
    x = (x | x << 32) & 0x001f_0000_0000_ffff;
    x = (x | x << 16) & 0x001f_0000_ff00_00ff;
    x = (x | x << 8) & 0x100f_00f0_0f00_f00f;
    x = (x | x << 4) & 0x10c3_0c30_c30c_30c3;
    x = (x | x << 2) & 0x1249_2492_4924_9249;
    x
}

/// A query group's id, the extent of its active particles (`Tree::active_extent`) and its
/// piece of a loop's output: one item of [`Tree::active_groups`].
pub type GroupWork<'a, T> = (u32, (Vec3, Vec3, f64), &'a mut [T]);

/// The Morton key of every position within the cube enclosing all of them.
pub fn morton_keys(x: &[Vec3]) -> Vec<u64> {
    let (lo, hi) = bounding_box(x);
    morton_keys_in(x, lo, hi)
}

/// The Morton key of every position within the cube of side `max(hi - lo)` from `lo` (a box
/// that may be larger than the positions': one common to several ranks, `crate::partition`).
pub fn morton_keys_in(x: &[Vec3], lo: Vec3, hi: Vec3) -> Vec<u64> {
    let side = (0..3).map(|d| hi[d] - lo[d]).fold(0.0, f64::max).max(1e-300);
    let scale = ((1u64 << 21) - 1) as f64 / side;
    x.par_iter()
        .map(|p| {
            let c = |d: usize| (((p[d] - lo[d]) * scale) as u64).min((1 << 21) - 1);
            spread_bits(c(0)) << 2 | spread_bits(c(1)) << 1 | spread_bits(c(2))
        })
        .collect()
}

/// Bounding box of a set of points.
pub fn bounding_box(x: &[Vec3]) -> (Vec3, Vec3) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in x {
        for d in 0..3 {
            lo[d] = lo[d].min(p[d]);
            hi[d] = hi[d].max(p[d]);
        }
    }
    (lo, hi)
}

/// The permutation that sorts particles by Morton key (ties broken by index: deterministic).
pub fn morton_order(x: &[Vec3]) -> Vec<u32> {
    morton_sort(x).0
}

/// Fewest groups per task of [`Tree::active_groups`]'s parallel extent pass.
const EXTENT_GROUPS_PER_TASK: usize = 32;

/// Fewest leaves per task of [`Tree::fold_nodes`]'s parallel leaf pass.
const FOLD_LEAVES_PER_TASK: usize = 128;

/// Below this many particles the Morton sort runs on one thread (a parallel sort of a nearly
/// sorted small set costs more in its merges than it saves).
const PARALLEL_SORT_MIN: usize = 200_000;

/// The Morton-sorting permutation and the keys in sorted order.
pub fn morton_sort(x: &[Vec3]) -> (Vec<u32>, Vec<u64>) {
    // (key, index) pairs are distinct, so every sort gives this one order; particles re-sorted a
    // few steps ago are nearly in order, which pattern-defeating quicksort finishes by insertion
    let mut pairs: Vec<(u64, u32)> = morton_keys(x).into_iter().zip(0..x.len() as u32).collect();
    if pairs.len() < PARALLEL_SORT_MIN {
        pairs.sort_unstable();
    } else {
        pairs.par_sort_unstable();
    }
    pairs.into_iter().map(|(k, i)| (i, k)).unzip()
}

/// Squared distance between two boxes (0 if they overlap).
#[inline(always)]
pub(crate) fn box_distance2(alo: Vec3, ahi: Vec3, blo: Vec3, bhi: Vec3) -> f64 {
    let mut d2 = 0.0;
    for d in 0..3 {
        let gap = (blo[d] - ahi[d]).max(alo[d] - bhi[d]).max(0.0);
        d2 += gap * gap;
    }
    d2
}

/// Squared distance from a point to a box.
#[inline(always)]
pub(crate) fn point_box_distance2(p: Vec3, lo: Vec3, hi: Vec3) -> f64 {
    let mut d2 = 0.0;
    for d in 0..3 {
        let gap = (lo[d] - p[d]).max(p[d] - hi[d]).max(0.0);
        d2 += gap * gap;
    }
    d2
}

/// How a neighbour query treats the neighbours' own smoothing lengths.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Reach {
    /// Gather: b is a candidate if it lies within `radius` of the leaf (density loop).
    Gather,
    /// Gather–scatter: b is a candidate if within `max(radius, support h_b)` (force loop).
    Symmetric {
        /// Kernel support in units of h.
        support: f64,
    },
}

/// Candidate neighbours of one leaf: indices and (image-shifted) positions.
#[derive(Clone, Debug, Default)]
pub struct Candidates {
    /// Particle indices.
    pub idx: Vec<u32>,
    /// Positions, shifted by the periodic image so that they are nearest to the leaf.
    pub pos: Vec<Vec3>,
    /// Walk stack, kept to avoid allocating per leaf.
    stack: Vec<u32>,
}

impl Candidates {
    /// Forget all candidates, keeping the allocations.
    pub fn clear(&mut self) {
        self.idx.clear();
        self.pos.clear();
    }
}

impl Tree {
    /// Build the tree over particles already in Morton order (see [`morton_order`]).
    pub fn build(x: &[Vec3], h: &[f64], m: &[f64], bucket: usize, group_size: usize) -> Tree {
        Self::build_with_keys(&morton_keys(x), x, h, m, bucket, group_size)
    }

    /// As [`Tree::build`], with the (sorted) Morton keys of the particles already known.
    ///
    /// Panics if the keys are not sorted: a tree over unsorted particles gives the right
    /// forces, but its nodes are not compact, and its walks were measured 5× slower (the
    /// ninth session's `bench gravity` on many ranks). The check costs one pass over the keys.
    pub fn build_with_keys(keys: &[u64], x: &[Vec3], h: &[f64], m: &[f64], bucket: usize, group_size: usize) -> Tree {
        assert!(
            keys.windows(2).all(|w| w[0] <= w[1]),
            "Tree::build: the particles must be in Morton order of their own keys (tree::morton_sort)"
        );
        let mut tree = Tree { nodes: Vec::with_capacity(2 * x.len() / bucket.max(1) + 8), ..Default::default() };
        if x.is_empty() {
            return tree;
        }
        tree.nodes.push(Self::empty_node(0, x.len()));
        tree.split(0, 0, keys, bucket.max(1));
        tree.leaves = (0..tree.nodes.len() as u32).filter(|&i| tree.nodes[i as usize].kind == NodeKind::Leaf).collect();
        tree.leaves.sort_unstable_by_key(|&i| tree.nodes[i as usize].start);
        tree.compute_moments(x, h, m);
        tree.groups = tree.make_groups(group_size.max(1));
        tree
    }

    /// The largest nodes with at most `group_size` particles (or leaves), in particle order.
    fn make_groups(&self, group_size: usize) -> Vec<u32> {
        let mut groups = Vec::new();
        let mut stack = vec![0u32];
        while let Some(n) = stack.pop() {
            let node = &self.nodes[n as usize];
            match node.kind {
                NodeKind::Internal { first_child, n_children } if (node.end - node.start) as usize > group_size => {
                    stack.extend((first_child..first_child + n_children as u32).rev());
                }
                _ => groups.push(n),
            }
        }
        groups
    }

    fn empty_node(start: usize, end: usize) -> Node {
        Node {
            lo: [0.0; 3],
            hi: [0.0; 3],
            start: start as u32,
            end: end as u32,
            h_max: 0.0,
            kind: NodeKind::Leaf,
            moments: Moments::default(),
        }
    }

    /// Boxes, h_max and moments: leaves from their particles (in parallel), then internal nodes
    /// from their children (children come after their parent in `nodes`).
    fn compute_moments(&mut self, x: &[Vec3], h: &[f64], m: &[f64]) {
        let leaf_nodes: Vec<Node> = self
            .leaves
            .par_iter()
            .map(|&l| {
                let n = &self.nodes[l as usize];
                Self::leaf_node(n.start as usize, n.end as usize, x, h, m)
            })
            .collect();
        for (&l, node) in self.leaves.iter().zip(leaf_nodes) {
            self.nodes[l as usize] = node;
        }
        for n in (0..self.nodes.len()).rev() {
            if let NodeKind::Internal { first_child, n_children } = self.nodes[n].kind {
                let children = &self.nodes[first_child as usize..(first_child + n_children as u32) as usize];
                let mut merged = self.nodes[n];
                merged.lo = [f64::INFINITY; 3];
                merged.hi = [f64::NEG_INFINITY; 3];
                merged.h_max = 0.0;
                let (mut mass, mut com) = (0.0, [0.0; 3]);
                for c in children {
                    for d in 0..3 {
                        merged.lo[d] = merged.lo[d].min(c.lo[d]);
                        merged.hi[d] = merged.hi[d].max(c.hi[d]);
                        com[d] += c.moments.mass * c.moments.com[d];
                    }
                    merged.h_max = merged.h_max.max(c.h_max);
                    mass += c.moments.mass;
                }
                let inv = if mass > 0.0 { 1.0 / mass } else { 0.0 };
                let com = [com[0] * inv, com[1] * inv, com[2] * inv];
                // parallel-axis shift of each child's quadrupole to the parent's centre of mass
                let (mut quad, mut trace) = ([0.0; 6], 0.0);
                for c in children {
                    for k in 0..6 {
                        quad[k] += c.moments.quad[k];
                    }
                    trace += c.moments.trace;
                    let d = [c.moments.com[0] - com[0], c.moments.com[1] - com[1], c.moments.com[2] - com[2]];
                    add_point_quadrupole(&mut quad, &mut trace, c.moments.mass, d);
                }
                merged.moments = Moments { mass, com, quad, trace };
                self.nodes[n] = merged;
            }
        }
    }

    fn leaf_node(start: usize, end: usize, x: &[Vec3], h: &[f64], m: &[f64]) -> Node {
        let (lo, hi) = bounding_box(&x[start..end]);
        let h_max = h[start..end].iter().cloned().fold(0.0, f64::max);
        let mass: f64 = m[start..end].iter().sum();
        let mut com = [0.0; 3];
        for i in start..end {
            for d in 0..3 {
                com[d] += m[i] * x[i][d];
            }
        }
        let inv = if mass > 0.0 { 1.0 / mass } else { 0.0 };
        let com = [com[0] * inv, com[1] * inv, com[2] * inv];
        let (mut quad, mut trace) = ([0.0; 6], 0.0);
        for i in start..end {
            add_point_quadrupole(&mut quad, &mut trace, m[i], [x[i][0] - com[0], x[i][1] - com[1], x[i][2] - com[2]]);
        }
        Node {
            lo,
            hi,
            start: start as u32,
            end: end as u32,
            h_max,
            kind: NodeKind::Leaf,
            moments: Moments { mass, com, quad, trace },
        }
    }

    /// Split node `n` (at octree `level`) into its non-empty octants, recursively.
    fn split(&mut self, n: usize, level: u32, keys: &[u64], bucket: usize) {
        let (start, end) = (self.nodes[n].start as usize, self.nodes[n].end as usize);
        if end - start <= bucket || level > 20 {
            return;
        }
        let shift = 60 - 3 * level;
        let octant = |i: usize| (keys[i] >> shift) & 7;
        let mut ranges = Vec::with_capacity(8);
        let mut s = start;
        while s < end {
            let o = octant(s);
            let e = s + keys[s..end].partition_point(|&k| (k >> shift) & 7 == o);
            ranges.push((s, e));
            s = e;
        }
        if ranges.len() == 1 {
            // all particles in one octant: descend without creating a node
            return self.split(n, level + 1, keys, bucket);
        }
        let first = self.nodes.len();
        for &(s, e) in &ranges {
            self.nodes.push(Self::empty_node(s, e));
        }
        self.nodes[n].kind = NodeKind::Internal { first_child: first as u32, n_children: ranges.len() as u8 };
        for c in first..first + ranges.len() {
            self.split(c, level + 1, keys, bucket);
        }
    }

    /// Recompute every node's box, h_max and moments for moved particles, keeping the nodes'
    /// particle ranges (no re-sort): the tree stays exact for every query (boxes are tight
    /// boxes of their particles), only less compact as the particles drift from Morton order.
    pub fn refit(&mut self, x: &[Vec3], h: &[f64], m: &[f64]) {
        if !self.nodes.is_empty() {
            self.compute_moments(x, h, m);
        }
    }

    /// Recompute every node's `h_max` from new smoothing lengths (children come after parents).
    pub fn refresh_h_max(&mut self, h: &[f64]) {
        let h_max = self.fold_nodes(|r| h[r].iter().cloned().fold(0.0, f64::max), f64::max);
        for (node, h) in self.nodes.iter_mut().zip(h_max) {
            node.h_max = h;
        }
    }

    /// A value per node, folded over its particles: `leaf(start..end)` for the leaves (in
    /// parallel), `merge` of the children for internal nodes (children come after their parent).
    pub fn fold_nodes<T: Copy + Default + Send + Sync>(
        &self,
        leaf: impl Fn(std::ops::Range<usize>) -> T + Sync,
        merge: impl Fn(T, T) -> T,
    ) -> Vec<T> {
        let mut out = vec![T::default(); self.nodes.len()];
        let leaf_values: Vec<T> = self
            .leaves
            .par_iter()
            .with_min_len(FOLD_LEAVES_PER_TASK)
            .map(|&l| {
                let node = &self.nodes[l as usize];
                leaf(node.start as usize..node.end as usize)
            })
            .collect();
        for (&l, v) in self.leaves.iter().zip(leaf_values) {
            out[l as usize] = v;
        }
        self.merge_internal(&mut out, merge);
        out
    }

    /// Bring `out`, a [`Self::fold_nodes`] of the same `leaf` and `merge`, up to date after
    /// the particles `moved` changed: their leaves are folded anew and every internal node is
    /// merged again, which gives the same values as a fresh fold.
    pub fn refold_nodes<T: Copy>(
        &self,
        out: &mut [T],
        moved: &[usize],
        leaf: impl Fn(std::ops::Range<usize>) -> T,
        merge: impl Fn(T, T) -> T,
    ) {
        let mut leaves: Vec<usize> = moved.iter().map(|&i| self.leaf_holding(i)).collect();
        leaves.dedup(); // `moved` in particle order holds each leaf in one run
        for k in leaves {
            let l = self.leaves[k] as usize;
            let node = &self.nodes[l];
            out[l] = leaf(node.start as usize..node.end as usize);
        }
        self.merge_internal(out, merge);
    }

    /// The position in `leaves` of the leaf that holds particle `i`.
    fn leaf_holding(&self, i: usize) -> usize {
        self.leaves.partition_point(|&l| self.nodes[l as usize].end as usize <= i)
    }

    /// Every internal node's value merged from its children's (children come after parents).
    fn merge_internal<T: Copy>(&self, out: &mut [T], merge: impl Fn(T, T) -> T) {
        for n in (0..self.nodes.len()).rev() {
            if let NodeKind::Internal { first_child, n_children } = self.nodes[n].kind {
                let c = first_child as usize;
                out[n] = out[c + 1..c + n_children as usize].iter().fold(out[c], |acc, &v| merge(acc, v));
            }
        }
    }

    /// The bounding box and largest h of the active particles of node `n` (all of its
    /// particles when `active` is empty), or None if none is active. A block step's query
    /// groups often hold a few active particles: walking for their box instead of the group's
    /// finds the same neighbours of each, in the same order, among far fewer candidates.
    pub fn active_extent(&self, n: usize, x: &[Vec3], h: &[f64], active: &[bool]) -> Option<(Vec3, Vec3, f64)> {
        let node = &self.nodes[n];
        if active.is_empty() {
            return Some((node.lo, node.hi, node.h_max));
        }
        let (mut lo, mut hi, mut h_max, mut any) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3], 0.0f64, false);
        for i in node.start as usize..node.end as usize {
            if !active[i] {
                continue;
            }
            any = true;
            for d in 0..3 {
                lo[d] = lo[d].min(x[i][d]);
                hi[d] = hi[d].max(x[i][d]);
            }
            h_max = h_max.max(h[i]);
        }
        any.then_some((lo, hi, h_max))
    }

    /// The query groups with an active particle (every group when `active` is empty), each with
    /// its [`Tree::active_extent`] and its consecutive piece of `out` (one entry per particle in
    /// tree order). Parallel loops share out only these: late in a block step a few dozen of
    /// several hundred groups, which an even split over all groups would leave on one thread.
    pub fn active_groups<'a, T>(
        &self,
        mut out: &'a mut [T],
        x: &[Vec3],
        h: &[f64],
        active: &[bool],
    ) -> Vec<GroupWork<'a, T>> {
        let extents: Vec<Option<(Vec3, Vec3, f64)>> = self
            .groups
            .par_iter()
            .with_min_len(EXTENT_GROUPS_PER_TASK)
            .map(|&g| self.active_extent(g as usize, x, h, active))
            .collect();
        let mut work = Vec::with_capacity(self.groups.len());
        for (&g, extent) in self.groups.iter().zip(extents) {
            let node = &self.nodes[g as usize];
            let (head, tail) = out.split_at_mut((node.end - node.start) as usize);
            if let Some(extent) = extent {
                work.push((g, extent, head));
            }
            out = tail;
        }
        work
    }

    /// Candidate neighbours of node `leaf` (a leaf or a group): every particle b (with its periodic
    /// image) whose distance to the leaf's bounding box is below `radius` (or, with
    /// [`Reach::Symmetric`], below `max(radius, support h_b)`).
    pub fn candidates(
        &self,
        leaf: usize,
        radius: f64,
        reach: Reach,
        x: &[Vec3],
        h: &[f64],
        domain: &Domain,
        out: &mut Candidates,
    ) {
        let ln = &self.nodes[leaf];
        self.candidates_near_box(ln.lo, ln.hi, radius, reach, x, h, domain, out);
    }

    /// Candidate neighbours of the box `[lo, hi]`, which may come from another tree (a group of
    /// gas particles querying a dust tree), with the rules of [`Tree::candidates`].
    pub fn candidates_near_box(
        &self,
        lo: Vec3,
        hi: Vec3,
        radius: f64,
        reach: Reach,
        x: &[Vec3],
        h: &[f64],
        domain: &Domain,
        out: &mut Candidates,
    ) {
        self.candidates_near_box_where(lo, hi, radius, reach, x, h, domain, |_| true, out);
    }

    /// [`Tree::candidates_near_box`] skipping every node `n` with `!keep(n)` (and its
    /// subtree): the candidates that remain keep their order.
    pub fn candidates_near_box_where(
        &self,
        lo: Vec3,
        hi: Vec3,
        radius: f64,
        reach: Reach,
        x: &[Vec3],
        h: &[f64],
        domain: &Domain,
        keep: impl Fn(usize) -> bool,
        out: &mut Candidates,
    ) {
        out.clear();
        if self.nodes.is_empty() {
            return;
        }
        let root = &self.nodes[0];
        let mut stack = std::mem::take(&mut out.stack);
        for shift in domain.image_shifts() {
            // walking with the query box moved by -shift is walking nodes moved by +shift
            let llo = [lo[0] - shift[0], lo[1] - shift[1], lo[2] - shift[2]];
            let lhi = [hi[0] - shift[0], hi[1] - shift[1], hi[2] - shift[2]];
            let node_radius = |n: &Node| match reach {
                Reach::Gather => radius,
                Reach::Symmetric { support } => radius.max(support * n.h_max),
            };
            let r = node_radius(root);
            if box_distance2(llo, lhi, root.lo, root.hi) >= r * r {
                continue;
            }
            stack.clear();
            stack.push(0);
            while let Some(ni) = stack.pop() {
                let node = &self.nodes[ni as usize];
                let r = node_radius(node);
                if box_distance2(llo, lhi, node.lo, node.hi) >= r * r || !keep(ni as usize) {
                    continue;
                }
                match node.kind {
                    NodeKind::Internal { first_child, n_children } => {
                        for c in (first_child..first_child + n_children as u32).rev() {
                            stack.push(c);
                        }
                    }
                    NodeKind::Leaf => {
                        for b in node.start as usize..node.end as usize {
                            let rb = match reach {
                                Reach::Gather => radius,
                                Reach::Symmetric { support } => radius.max(support * h[b]),
                            };
                            if point_box_distance2(x[b], llo, lhi) < rb * rb {
                                out.idx.push(b as u32);
                                out.pos.push([x[b][0] + shift[0], x[b][1] + shift[1], x[b][2] + shift[2]]);
                            }
                        }
                    }
                }
            }
        }
        out.stack = stack;
    }
}

/// Reference O(N²) search: indices of all b within `radius` of particle `a` (minimum image).
pub fn brute_force_neighbours(a: usize, radius: f64, x: &[Vec3], domain: &Domain) -> Vec<u32> {
    (0..x.len())
        .filter(|&b| {
            let s = domain.separation(x[a], x[b]);
            s[0] * s[0] + s[1] * s[1] + s[2] * s[2] < radius * radius
        })
        .map(|b| b as u32)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::setups::uniform::SplitMix as Rng;

    fn check_against_brute_force(x: Vec<Vec3>, domain: Domain, radius: f64, bucket: usize) {
        let order = morton_order(&x);
        let x: Vec<Vec3> = order.iter().map(|&i| x[i as usize]).collect();
        let h = vec![radius / 2.0; x.len()];
        let m = vec![1.0; x.len()];
        let tree = Tree::build(&x, &h, &m, bucket, 4 * bucket);
        // leaves and groups tile 0..N
        for list in [&tree.leaves, &tree.groups] {
            let mut next = 0;
            for &l in list.iter() {
                assert_eq!(tree.nodes[l as usize].start, next);
                next = tree.nodes[l as usize].end;
            }
            assert_eq!(next as usize, x.len());
        }
        assert!(tree.groups.len() < tree.leaves.len());
        assert!((tree.nodes[0].moments.mass - x.len() as f64).abs() < 1e-9);
        let mut cand = Candidates::default();
        let mut checked = 0;
        for &l in tree.leaves.iter().chain(&tree.groups) {
            tree.candidates(l as usize, radius, Reach::Gather, &x, &h, &domain, &mut cand);
            let node = tree.nodes[l as usize];
            for a in node.start as usize..node.end as usize {
                let mut found: Vec<u32> = cand
                    .idx
                    .iter()
                    .zip(&cand.pos)
                    .filter(|(_, p)| {
                        let s = [x[a][0] - p[0], x[a][1] - p[1], x[a][2] - p[2]];
                        s[0] * s[0] + s[1] * s[1] + s[2] * s[2] < radius * radius
                    })
                    .map(|(&i, _)| i)
                    .collect();
                found.sort_unstable();
                let n_found = found.len();
                found.dedup();
                assert_eq!(n_found, found.len(), "a neighbour was found twice");
                assert_eq!(found, brute_force_neighbours(a, radius, &x, &domain), "particle {a}");
                checked += found.len();
            }
        }
        assert!(checked > 10 * x.len(), "too few neighbours to be a meaningful test");
    }

    #[test]
    fn a_refold_after_changes_equals_a_fresh_fold() {
        let mut rng = Rng::new(3);
        let x: Vec<Vec3> = (0..5000).map(|_| [rng.uniform(), rng.uniform(), rng.uniform()]).collect();
        let order = morton_order(&x);
        let x: Vec<Vec3> = order.iter().map(|&i| x[i as usize]).collect();
        let (h, m) = (vec![0.01; x.len()], vec![1.0; x.len()]);
        let tree = Tree::build(&x, &h, &m, 16, 64);
        let mut value: Vec<u64> = (0..x.len()).map(|_| (rng.uniform() * 1000.0) as u64).collect();
        // the largest and the smallest value of each node
        let leaf =
            |v: &[u64], r: std::ops::Range<usize>| (v[r.clone()].iter().max().copied(), v[r].iter().min().copied());
        let merge =
            |a: (Option<u64>, Option<u64>), b: (Option<u64>, Option<u64>)| (a.0.max(b.0), a.1.min(b.1).or(a.1).or(b.1));
        let mut folded = tree.fold_nodes(|r| leaf(&value, r), merge);
        for round in 0..4 {
            // raise some values and lower others: the maxima and the minima of their nodes move
            let mut moved: Vec<usize> =
                (0..40 * round + 1).map(|_| (rng.uniform() * x.len() as f64) as usize).collect();
            moved.sort_unstable();
            for &i in &moved {
                value[i] = if rng.uniform() < 0.5 { value[i] + 5000 } else { 0 };
            }
            tree.refold_nodes(&mut folded, &moved, |r| leaf(&value, r), merge);
            assert_eq!(folded, tree.fold_nodes(|r| leaf(&value, r), merge), "round {round}");
        }
        assert_ne!(folded[0].0, Some(999), "the changes reached the root");
    }

    #[test]
    fn random_open_and_periodic() {
        let mut rng = Rng::new(1);
        let x: Vec<Vec3> = (0..3000).map(|_| [rng.uniform(), rng.uniform(), rng.uniform()]).collect();
        check_against_brute_force(x.clone(), Domain::open([0.0; 3], [1.0; 3]), 0.12, 16);
        check_against_brute_force(x.clone(), Domain::periodic([0.0; 3], [1.0; 3]), 0.12, 8);
        let mixed = Domain { lo: [0.0; 3], hi: [1.0; 3], periodic: [true, false, true] };
        check_against_brute_force(x, mixed, 0.2, 32);
    }

    #[test]
    fn clustered_open_and_periodic() {
        // a Plummer-like clump plus a uniform background, with duplicate positions
        let mut rng = Rng::new(7);
        let mut x: Vec<Vec3> = Vec::new();
        for _ in 0..2000 {
            let r = 0.05 * (rng.uniform().powf(-2.0 / 3.0) - 1.0).powf(-0.5);
            let (ct, ph) = (2.0 * rng.uniform() - 1.0, 2.0 * std::f64::consts::PI * rng.uniform());
            let st = (1.0 - ct * ct).sqrt();
            let p = [0.5 + r * st * ph.cos(), 0.5 + r * st * ph.sin(), 0.5 + r * ct];
            if p.iter().all(|&c| (0.0..1.0).contains(&c)) {
                x.push(p);
            }
        }
        for _ in 0..500 {
            x.push([rng.uniform(), rng.uniform(), rng.uniform()]);
        }
        x.push(x[0]);
        x.push(x[0]);
        check_against_brute_force(x.clone(), Domain::open([0.0; 3], [1.0; 3]), 0.05, 16);
        check_against_brute_force(x, Domain::periodic([0.0; 3], [1.0; 3]), 0.05, 16);
    }

    #[test]
    fn thin_periodic_slab() {
        // box much thinner than the leaf size in y and z (as in the Sod tube)
        let mut rng = Rng::new(3);
        let x: Vec<Vec3> = (0..2000).map(|_| [rng.uniform(), 0.1 * rng.uniform(), 0.1 * rng.uniform()]).collect();
        let d = Domain { lo: [0.0; 3], hi: [1.0, 0.1, 0.1], periodic: [false, true, true] };
        check_against_brute_force(x, d, 0.045, 64);
    }
}
