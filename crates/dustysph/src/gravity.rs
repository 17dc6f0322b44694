//! Self-gravity: softened pair forces and a Barnes & Hut (1986) octree walk with quadrupoles,
//! one walk per query group (cell–group interaction lists; PHYSICS.md §6).
//!
//! **Softening** (§6.1). Kernel softening (Price & Monaghan 2007): the potential of a particle is
//! that of its SPH kernel's mass distribution, for every kernel of [`crate::kernel`] (not only
//! the cubic spline): `m(q) = 4π C_norm ∫_0^q f(s) s² ds` is tabulated once per kernel, the
//! acceleration from b on a is `-G m_b m(q)/(q³ h³) r_ab` and the potential `G m_b φ̃(q)/h`,
//! `φ̃(q) = -1/R - ∫_q^R m(s)/s² ds`, both exactly Newtonian beyond the support `R h`. Pairs use
//! the mean of the forces at `h_a` and `h_b` (Phantom), so they are antisymmetric; with a fixed
//! softening every particle has the same h. Plummer softening `-G m/sqrt(r² + ε²)` is the option.
//!
//! **Tree.** Node moments about the centre of mass: mass and the traceless quadrupole
//! `Q_ij = Σ m (3 δx_i δx_j - δx² δ_ij)`; a node's field at `d = x - x_c`:
//! `a = -G M d/r³ + G [Q d/r⁵ - (5/2)(dᵀQd) d/r⁷]`, `Φ = -G [M/r + dᵀQd/(2r⁵)]`.
//! For a query group with bounding box B, a node of side `s` is accepted when
//! `s < θ d_min` (`d_min` the distance from its centre of mass to B, the group's closest point,
//! so the criterion holds for every particle of the group), when its box does not touch B, and
//! when every pair between them is beyond the softening support; otherwise it is opened, down to
//! leaves whose particles interact pairwise with softening. Open boundaries only.

use crate::kernel::Kernel;
use crate::lanes::{padding, total, Neighbours, FAR, LANES};
use crate::tree::{box_distance2, point_box_distance2, NodeKind, Tree};
use crate::vec3::Vec3;
use rayon::prelude::*;
use std::f64::consts::PI;

/// Tabulated dimensionless softened force and potential of a unit-mass kernel with h = 1.
#[derive(Clone, Debug)]
pub struct SofteningTable {
    /// Support radius in units of h.
    pub support: f64,
    dq: f64,
    /// `m(q)/q³` at `q = i dq` (the force per unit separation; `4π C f(0)/3` at 0).
    force: Vec<f64>,
    /// `φ̃(q)` at `q = i dq`.
    potential: Vec<f64>,
}

/// Table points across the support.
const TABLE_POINTS: usize = 4096;

impl SofteningTable {
    /// Tabulate kernel `K` (Simpson integration of the enclosed mass on a grid 8× finer).
    pub fn new<K: Kernel>() -> Self {
        let support = K::SUPPORT;
        let dq = support / TABLE_POINTS as f64;
        let fine = 8;
        let dqf = dq / fine as f64;
        let density = |q: f64| 4.0 * PI * K::C_NORM * K::f(q) * q * q;
        // enclosed mass at every table point
        let mut mass = vec![0.0; TABLE_POINTS + 1];
        for i in 0..TABLE_POINTS {
            let q0 = i as f64 * dq;
            let mut s = 0.0;
            for k in 0..fine {
                let a = q0 + k as f64 * dqf;
                s += dqf / 6.0 * (density(a) + 4.0 * density(a + 0.5 * dqf) + density(a + dqf));
            }
            mass[i + 1] = mass[i] + s;
        }
        let total = mass[TABLE_POINTS];
        let force: Vec<f64> = (0..=TABLE_POINTS)
            .map(|i| {
                if i == 0 {
                    4.0 * PI * K::C_NORM * K::f(0.0) / 3.0
                } else {
                    mass[i] / total / (i as f64 * dq).powi(3)
                }
            })
            .collect();
        // φ̃ from the outside in: φ̃(R) = -1/R, dφ̃/dq = m(q)/q² (trapezoid on the table, whose
        // integrand m/q² = force q is smooth)
        let mut potential = vec![0.0; TABLE_POINTS + 1];
        potential[TABLE_POINTS] = -1.0 / support;
        for i in (0..TABLE_POINTS).rev() {
            let g = |j: usize| force[j] * j as f64 * dq;
            potential[i] = potential[i + 1] - 0.5 * dq * (g(i) + g(i + 1));
        }
        SofteningTable { support, dq, force, potential }
    }

    /// `h² ∂φ/∂h = -(φ̃(q) + q² m(q)/q³)` of the unit-mass potential `φ = φ̃(r/h)/h` (zero beyond
    /// the support), for the adaptive-softening correction ζ.
    #[inline]
    pub fn dphi_dh(&self, q: f64) -> f64 {
        if q >= self.support {
            return 0.0;
        }
        let (g, p) = self.eval(q);
        -(p + q * q * g)
    }

    /// `(m(q)/q³, φ̃(q))`, Newtonian `(1/q³, -1/q)` beyond the support.
    #[inline]
    pub fn eval(&self, q: f64) -> (f64, f64) {
        if q >= self.support {
            return (1.0 / (q * q * q), -1.0 / q);
        }
        let f = q / self.dq;
        let i = (f as usize).min(TABLE_POINTS - 1);
        let w = f - i as f64;
        (
            self.force[i] + w * (self.force[i + 1] - self.force[i]),
            self.potential[i] + w * (self.potential[i + 1] - self.potential[i]),
        )
    }
}

/// How pairs are softened.
#[derive(Clone, Debug)]
pub enum Softening {
    /// Kernel softening with each particle's own h (adaptive) or a fixed h: the tree's `h` array
    /// holds the softening length of each particle in kernel units.
    Kernel(SofteningTable),
    /// Plummer with a fixed ε [length].
    Plummer(f64),
}

impl Softening {
    /// Acceleration factor `g` (a = -G m g r_ab) and potential `φ` (Φ = G m φ) of a pair.
    #[inline]
    pub fn pair(&self, r2: f64, h_a: f64, h_b: f64) -> (f64, f64) {
        match self {
            Softening::Plummer(eps) => {
                let s = 1.0 / (r2 + eps * eps).sqrt();
                (s * s * s, -s)
            }
            Softening::Kernel(t) => {
                let r = r2.sqrt();
                let one = |h: f64| {
                    let (g, p) = t.eval(r / h);
                    (g / (h * h * h), p / h)
                };
                let (ga, pa) = one(h_a);
                let (gb, pb) = if h_b == h_a { (ga, pa) } else { one(h_b) };
                (0.5 * (ga + gb), 0.5 * (pa + pb))
            }
        }
    }

    /// Distance beyond which pairs with softening lengths up to `h_max` may use the multipoles:
    /// the kernel support (exactly Newtonian beyond it); Plummer is never exactly Newtonian, so
    /// 10 ε, where its relative force error is below 1.5%·(ε/r)² ≤ 1.5e-4.
    fn newtonian_beyond(&self, h_max: f64) -> f64 {
        match self {
            Softening::Kernel(t) => t.support * h_max,
            Softening::Plummer(eps) => 10.0 * eps,
        }
    }
}

/// Gravity parameters.
#[derive(Clone, Debug)]
pub struct GravityParams {
    /// Gravitational constant in code units.
    pub g: f64,
    /// Opening angle θ.
    pub theta: f64,
    /// Pair softening.
    pub softening: Softening,
    /// The softening length of every particle when it is fixed (None: each particle's own h,
    /// bounded per node by the tree's `h_max`).
    pub fixed_h: Option<f64>,
}

/// A set of gravitating particles with its tree (nodes carry mass, centre of mass, quadrupole).
#[derive(Clone, Copy)]
pub struct Source<'a> {
    /// Tree over `x`.
    pub tree: &'a Tree,
    /// Positions (tree order).
    pub x: &'a [Vec3],
    /// Masses.
    pub m: &'a [f64],
    /// Softening lengths (kernel softening).
    pub h: &'a [f64],
}

/// Acceleration and potential of one target.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GravitySums {
    /// Acceleration [length/time²].
    pub a: Vec3,
    /// Potential per unit mass [energy/mass].
    pub phi: f64,
}

/// Field of a node's monopole + quadrupole at separation `d = x - x_c`.
#[inline]
pub fn multipole_field(g: f64, mass: f64, quad: &[f64; 6], d: Vec3) -> GravitySums {
    let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    let r_inv = 1.0 / r2.sqrt();
    let r_inv2 = r_inv * r_inv;
    let r_inv3 = r_inv * r_inv2;
    let r_inv5 = r_inv3 * r_inv2;
    let [qxx, qyy, qzz, qxy, qxz, qyz] = *quad;
    let qd = [
        qxx * d[0] + qxy * d[1] + qxz * d[2],
        qxy * d[0] + qyy * d[1] + qyz * d[2],
        qxz * d[0] + qyz * d[1] + qzz * d[2],
    ];
    let dqd = d[0] * qd[0] + d[1] * qd[1] + d[2] * qd[2];
    let mut a = [0.0; 3];
    for k in 0..3 {
        a[k] = g * (-mass * r_inv3 * d[k] + qd[k] * r_inv5 - 2.5 * dqd * r_inv5 * r_inv2 * d[k]);
    }
    GravitySums { a, phi: -g * (mass * r_inv + 0.5 * dqd * r_inv5) }
}

/// Walk `src` for the target group with bounding box `[lo, hi]` and largest softening `h_max`:
/// accepted nodes (multipoles) and the particle ranges to sum directly.
fn interaction_list(
    src: &Source,
    prm: &GravityParams,
    lo: Vec3,
    hi: Vec3,
    h_max: f64,
    nodes: &mut Vec<u32>,
    ranges: &mut Vec<(u32, u32)>,
    stack: &mut Vec<u32>,
) {
    nodes.clear();
    ranges.clear();
    if src.tree.nodes.is_empty() {
        return;
    }
    stack.clear();
    stack.push(0);
    while let Some(ni) = stack.pop() {
        let n = &src.tree.nodes[ni as usize];
        if n.moments.mass == 0.0 {
            continue;
        }
        let side = (0..3).map(|d| n.hi[d] - n.lo[d]).fold(0.0, f64::max);
        let d_com2 = point_box_distance2(n.moments.com, lo, hi);
        let d_box2 = box_distance2(lo, hi, n.lo, n.hi);
        let soft = prm.softening.newtonian_beyond(prm.fixed_h.unwrap_or(h_max.max(n.h_max)));
        let accept = d_box2 > 0.0 && side * side < prm.theta * prm.theta * d_com2 && d_box2 > soft * soft;
        if accept {
            nodes.push(ni);
            continue;
        }
        match n.kind {
            NodeKind::Internal { first_child, n_children } => {
                stack.extend((first_child..first_child + n_children as u32).rev());
            }
            NodeKind::Leaf => ranges.push((n.start, n.end)),
        }
    }
}

/// The accepted nodes of a query group's interaction list, struct-of-arrays (loaded once per
/// group and padded with massless nodes far away, `crate::lanes`), so that the multipole sum
/// of each target is one vectorised pass.
#[derive(Default)]
struct NodeSources {
    com: Neighbours,
    quad: [Vec<f64>; 6],
}

impl NodeSources {
    fn load(&mut self, src: &Source, nodes: &[u32]) {
        self.com.clear();
        self.quad.iter_mut().for_each(Vec::clear);
        for &ni in nodes {
            let mo = &src.tree.nodes[ni as usize].moments;
            self.com.push(mo.com, mo.mass);
            for (q, &v) in self.quad.iter_mut().zip(&mo.quad) {
                q.push(v);
            }
        }
        for _ in 0..padding(nodes.len()) {
            self.com.push([FAR; 3], 0.0);
            self.quad.iter_mut().for_each(|q| q.push(0.0));
        }
    }

    /// Field at `xa` of every loaded node's monopole and quadrupole ([`multipole_field`], lane
    /// by lane).
    fn sum(&self, g: f64, xa: Vec3) -> GravitySums {
        let (mut ax, mut ay, mut az, mut phi) = ([0.0; LANES], [0.0; LANES], [0.0; LANES], [0.0; LANES]);
        let c = &self.com;
        let q = &self.quad;
        let n = c.len();
        for base in (0..n).step_by(LANES) {
            let r = base..base + LANES;
            let (x, y, z, m) = (&c.x[r.clone()], &c.y[r.clone()], &c.z[r.clone()], &c.m[r.clone()]);
            let (qxx, qyy, qzz) = (&q[0][r.clone()], &q[1][r.clone()], &q[2][r.clone()]);
            let (qxy, qxz, qyz) = (&q[3][r.clone()], &q[4][r.clone()], &q[5][r]);
            for l in 0..LANES {
                let d = [xa[0] - x[l], xa[1] - y[l], xa[2] - z[l]];
                let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                let r_inv = 1.0 / r2.sqrt();
                let r_inv2 = r_inv * r_inv;
                let r_inv3 = r_inv * r_inv2;
                let r_inv5 = r_inv3 * r_inv2;
                let qd = [
                    qxx[l] * d[0] + qxy[l] * d[1] + qxz[l] * d[2],
                    qxy[l] * d[0] + qyy[l] * d[1] + qyz[l] * d[2],
                    qxz[l] * d[0] + qyz[l] * d[1] + qzz[l] * d[2],
                ];
                let dqd = d[0] * qd[0] + d[1] * qd[1] + d[2] * qd[2];
                let radial = -m[l] * r_inv3 - 2.5 * dqd * r_inv5 * r_inv2;
                ax[l] += radial * d[0] + qd[0] * r_inv5;
                ay[l] += radial * d[1] + qd[1] * r_inv5;
                az[l] += radial * d[2] + qd[2] * r_inv5;
                phi[l] -= m[l] * r_inv + 0.5 * dqd * r_inv5;
            }
        }
        GravitySums { a: [g * total(&ax), g * total(&ay), g * total(&az)], phi: g * total(&phi) }
    }
}

/// The particles a query group sums directly, struct-of-arrays (loaded once per group, padded
/// for `crate::lanes`), so that the Newtonian bulk of the pairs is one vectorised pass and only
/// the pairs inside the softening radius take the table.
#[derive(Default)]
struct DirectSources {
    x: Vec<f64>,
    y: Vec<f64>,
    z: Vec<f64>,
    m: Vec<f64>,
    h2: Vec<f64>,
    is_near: Vec<bool>,
    near: Vec<u32>,
}

impl DirectSources {
    fn load(&mut self, src: &Source, ranges: &[(u32, u32)]) {
        self.x.clear();
        self.y.clear();
        self.z.clear();
        self.m.clear();
        self.h2.clear();
        for &(b0, b1) in ranges {
            for b in b0 as usize..b1 as usize {
                self.x.push(src.x[b][0]);
                self.y.push(src.x[b][1]);
                self.z.push(src.x[b][2]);
                self.m.push(src.m[b]);
                self.h2.push(src.h[b] * src.h[b]);
            }
        }
        for _ in 0..padding(self.x.len()) {
            self.x.push(FAR);
            self.y.push(FAR);
            self.z.push(FAR);
            self.m.push(0.0);
            self.h2.push(0.0);
        }
        self.is_near.resize(self.x.len(), false);
        self.near.resize(self.x.len(), 0);
    }

    /// Field at `xa` (softening length `ha`) of every loaded source; coincident points (the
    /// target itself) contribute nothing.
    fn sum(&mut self, prm: &GravityParams, xa: Vec3, ha: f64) -> GravitySums {
        let n = self.x.len();
        let (x, y, z, m, h2) = (&self.x[..n], &self.y[..n], &self.z[..n], &self.m[..n], &self.h2[..n]);
        let (mut ax, mut ay, mut az, mut phi): (f64, f64, f64, f64);
        match &prm.softening {
            Softening::Plummer(eps) => {
                let e2 = eps * eps;
                let (mut sx, mut sy, mut sz, mut sp) = ([0.0; LANES], [0.0; LANES], [0.0; LANES], [0.0; LANES]);
                for base in (0..n).step_by(LANES) {
                    let r = base..base + LANES;
                    let (x, y, z, m) = (&x[r.clone()], &y[r.clone()], &z[r.clone()], &m[r]);
                    for l in 0..LANES {
                        let (dx, dy, dz) = (xa[0] - x[l], xa[1] - y[l], xa[2] - z[l]);
                        let r2 = dx * dx + dy * dy + dz * dz;
                        let w = if r2 > 0.0 { m[l] } else { 0.0 };
                        let s = 1.0 / (r2 + e2).sqrt();
                        let g = w * s * s * s;
                        sx[l] -= g * dx;
                        sy[l] -= g * dy;
                        sz[l] -= g * dz;
                        sp[l] -= w * s;
                    }
                }
                (ax, ay, az, phi) = (total(&sx), total(&sy), total(&sz), total(&sp));
            }
            Softening::Kernel(table) => {
                let (r2_soft, ha2) = (table.support * table.support, ha * ha);
                let is_near = &mut self.is_near[..n];
                let (mut sx, mut sy, mut sz, mut sp) = ([0.0; LANES], [0.0; LANES], [0.0; LANES], [0.0; LANES]);
                for base in (0..n).step_by(LANES) {
                    let r = base..base + LANES;
                    let (x, y, z, m, h2) = (&x[r.clone()], &y[r.clone()], &z[r.clone()], &m[r.clone()], &h2[r.clone()]);
                    let is_near = &mut is_near[r];
                    for l in 0..LANES {
                        let (dx, dy, dz) = (xa[0] - x[l], xa[1] - y[l], xa[2] - z[l]);
                        let r2 = dx * dx + dy * dy + dz * dz;
                        // inside either softening radius (or the target itself): the table, below
                        let near = r2 < r2_soft * ha2.max(h2[l]);
                        let w = if near { 0.0 } else { m[l] };
                        let s = 1.0 / (if near { 1.0 } else { r2 }).sqrt();
                        let g = w * s * s * s;
                        sx[l] -= g * dx;
                        sy[l] -= g * dy;
                        sz[l] -= g * dz;
                        sp[l] -= w * s;
                        is_near[l] = near;
                    }
                }
                (ax, ay, az, phi) = (total(&sx), total(&sy), total(&sz), total(&sp));
                let mut count = 0;
                for j in 0..n {
                    self.near[count] = j as u32;
                    count += usize::from(is_near[j]);
                }
                for &j in &self.near[..count] {
                    let j = j as usize;
                    let (dx, dy, dz) = (xa[0] - x[j], xa[1] - y[j], xa[2] - z[j]);
                    let r2 = dx * dx + dy * dy + dz * dz;
                    if r2 == 0.0 {
                        continue; // self (or coincident): no force, no self energy
                    }
                    let (g, p) = prm.softening.pair(r2, ha, h2[j].sqrt());
                    ax -= m[j] * g * dx;
                    ay -= m[j] * g * dy;
                    az -= m[j] * g * dz;
                    phi += m[j] * p;
                }
            }
        }
        GravitySums { a: [prm.g * ax, prm.g * ay, prm.g * az], phi: prm.g * phi }
    }
}

/// Gravity on every target of `targets` (tree order of `tgt_tree`) from every source set,
/// walked once per query group of the target tree. Potential includes no self term. With a
/// non-empty `tgt_active`, only active targets are computed (the others get zeros), groups
/// without an active target are skipped, and the walk opens nodes for the box of the group's
/// active targets only.
pub fn tree_gravity(
    tgt_tree: &Tree,
    tgt_x: &[Vec3],
    tgt_h: &[f64],
    tgt_active: &[bool],
    sources: &[Source],
    prm: &GravityParams,
) -> Vec<GravitySums> {
    let per_group: Vec<Vec<GravitySums>> = tgt_tree
        .groups
        .par_iter()
        .map_init(
            || (Vec::new(), Vec::new(), Vec::new(), NodeSources::default(), DirectSources::default()),
            |(nodes, ranges, stack, multipoles, direct), &gi| {
                let g = &tgt_tree.nodes[gi as usize];
                let (start, end) = (g.start as usize, g.end as usize);
                let mut out = vec![GravitySums::default(); end - start];
                let is_active = |a: usize| tgt_active.is_empty() || tgt_active[a];
                let Some((lo, hi, h_max)) = tgt_tree.active_extent(gi as usize, tgt_x, tgt_h, tgt_active) else {
                    return out;
                };
                for src in sources {
                    interaction_list(src, prm, lo, hi, h_max, nodes, ranges, stack);
                    multipoles.load(src, nodes);
                    direct.load(src, ranges);
                    for (k, a) in (start..end).enumerate() {
                        if !is_active(a) {
                            continue;
                        }
                        let xa = tgt_x[a];
                        let s = &mut out[k];
                        for f in [multipoles.sum(prm.g, xa), direct.sum(prm, xa, tgt_h[a])] {
                            for c in 0..3 {
                                s.a[c] += f.a[c];
                            }
                            s.phi += f.phi;
                        }
                    }
                }
                out
            },
        )
        .collect();
    per_group.into_iter().flatten().collect()
}

/// Reference O(N²) sum over `x, m, h` for the targets `idx`.
pub fn direct_gravity(idx: &[usize], x: &[Vec3], m: &[f64], h: &[f64], prm: &GravityParams) -> Vec<GravitySums> {
    idx.iter()
        .map(|&a| {
            let mut s = GravitySums::default();
            for b in 0..x.len() {
                let d = [x[a][0] - x[b][0], x[a][1] - x[b][1], x[a][2] - x[b][2]];
                let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                if r2 == 0.0 {
                    continue;
                }
                let (gf, pot) = prm.softening.pair(r2, h[a], h[b]);
                for c in 0..3 {
                    s.a[c] -= prm.g * m[b] * gf * d[c];
                }
                s.phi += prm.g * m[b] * pot;
            }
            s
        })
        .collect()
}
