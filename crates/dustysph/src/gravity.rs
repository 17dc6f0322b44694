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
use crate::schedule::for_each_group;
use crate::tree::{box_distance2, point_box_distance2, GroupWork, Node, NodeKind, Tree};
use crate::vec3::Vec3;
use std::f64::consts::PI;

/// Tabulated dimensionless softened force and potential of a unit-mass kernel with h = 1.
#[derive(Clone, Debug)]
pub struct SofteningTable {
    /// Support radius in units of h.
    pub support: f64,
    dq: f64,
    /// Per table point `q = i dq`, side by side so that one lookup reads one or two cache lines:
    /// `[m(q)/q³, φ̃(q), G₂(q), G₃(q)]` (the force per unit separation, `4π C f(0)/3` at 0; the
    /// potential; and `G₂ = G₁'/q`, `G₃ = G₂'/q` with `G₁ = m(q)/q³`, the radial derivatives of
    /// the softened potential that its Taylor expansion about a node's centre of mass needs,
    /// [`softened_multipole_field`]).
    points: Box<Points>,
}

/// Column of [`SofteningTable`]'s points: `m(q)/q³`.
const FORCE: usize = 0;
/// Column: `φ̃(q)`.
const POTENTIAL: usize = 1;
/// Column: `G₂(q)`.
const G2: usize = 2;
/// Column: `G₃(q)`.
const G3: usize = 3;

/// Table points across the support.
const TABLE_POINTS: usize = 4096;

/// The points of a [`SofteningTable`], `q = 0` to the support. Its length is in its type, so
/// that an interpolation at a clamped index needs no bounds check (and vectorises).
type Points = [[f64; 4]; TABLE_POINTS + 1];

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
        // G₂ = (4π ρ̂ - 3 G₁)/q², G₃ = (4π ρ̂'/q - 5 G₂)/q² with ρ̂ the unit-mass kernel density;
        // at q = 0 (0/0) extrapolated from the next two points
        let (mut g2, mut g3) = (vec![0.0; TABLE_POINTS + 1], vec![0.0; TABLE_POINTS + 1]);
        for i in 1..=TABLE_POINTS {
            let q = i as f64 * dq;
            let (rho, drho) = (K::C_NORM * K::f(q) / total, K::C_NORM * K::df(q) / total);
            g2[i] = (4.0 * PI * rho - 3.0 * force[i]) / (q * q);
            g3[i] = (4.0 * PI * drho / q - 5.0 * g2[i]) / (q * q);
        }
        g2[0] = 2.0 * g2[1] - g2[2];
        g3[0] = 2.0 * g3[1] - g3[2];
        let points: Vec<[f64; 4]> = (0..=TABLE_POINTS).map(|i| [force[i], potential[i], g2[i], g3[i]]).collect();
        SofteningTable { support, dq, points: points.into_boxed_slice().try_into().expect("a row per table point") }
    }

    /// `(G₁, G₂, G₃, φ̃)` at `q` for a unit-mass kernel with h = 1: the potential `φ̃` and its
    /// radial derivatives `G₁ = φ̃'/q`, `G₂ = G₁'/q`, `G₃ = G₂'/q` (Newtonian `1/q³, -3/q⁵, 15/q⁷,
    /// -1/q` beyond the support).
    #[inline]
    pub fn derivatives(&self, q: f64) -> [f64; 4] {
        if q >= self.support {
            return newtonian_derivatives(q);
        }
        let lerp = self.interpolation(q);
        [lerp(FORCE), lerp(G2), lerp(G3), lerp(POTENTIAL)]
    }

    /// [`SofteningTable::derivatives`] of `LANES` values at once, as four lanes `[G₁, G₂, G₃, φ̃]`,
    /// without branches (both sides of the support are evaluated and one is kept), so that the
    /// compiler vectorises it: the same expressions, so the same bits.
    #[inline(always)]
    pub fn derivatives_lanes(&self, q: &[f64; LANES]) -> [[f64; LANES]; 4] {
        let mut out = [[0.0; LANES]; 4];
        for l in 0..LANES {
            let lerp = self.interpolation(q[l]);
            let far = newtonian_derivatives(q[l]);
            let inside = q[l] < self.support;
            let pick = |c: usize, k: usize| if inside { lerp(c) } else { far[k] };
            (out[0][l], out[1][l], out[2][l], out[3][l]) =
                (pick(FORCE, 0), pick(G2, 1), pick(G3, 2), pick(POTENTIAL, 3));
        }
        out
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
        let lerp = self.interpolation(q);
        (lerp(FORCE), lerp(POTENTIAL))
    }

    /// [`SofteningTable::eval`] of `LANES` values at once, without branches, so that the
    /// compiler vectorises it (the table reads become gathers): the same expressions, so the
    /// same bits.
    #[inline]
    pub fn eval_lanes(&self, q: &[f64; LANES]) -> ([f64; LANES], [f64; LANES]) {
        let (mut g, mut p) = ([0.0; LANES], [0.0; LANES]);
        for l in 0..LANES {
            let lerp = self.interpolation(q[l]);
            let inside = q[l] < self.support;
            g[l] = if inside { lerp(FORCE) } else { 1.0 / (q[l] * q[l] * q[l]) };
            p[l] = if inside { lerp(POTENTIAL) } else { -1.0 / q[l] };
        }
        (g, p)
    }

    /// `(m(q)/q³, φ̃(q))` of `LANES` values inside the support (a value just beyond it by
    /// rounding takes the last interval's line, continuous with the Newtonian values there),
    /// for pairs known to lie inside.
    #[inline]
    pub fn eval_inside_lanes(&self, q: &[f64; LANES]) -> ([f64; LANES], [f64; LANES]) {
        let (mut g, mut p) = ([0.0; LANES], [0.0; LANES]);
        for l in 0..LANES {
            let lerp = self.interpolation(q[l]);
            (g[l], p[l]) = (lerp(FORCE), lerp(POTENTIAL));
        }
        (g, p)
    }

    /// Linear interpolation in table column `c` at `q` inside the support (beyond it, the last
    /// interval's line).
    #[inline]
    fn interpolation(&self, q: f64) -> impl Fn(usize) -> f64 + '_ {
        let f = q / self.dq;
        let i = (f as usize).min(TABLE_POINTS - 1);
        let w = f - i as f64;
        let (lo, hi) = (&self.points[i], &self.points[i + 1]);
        move |c: usize| lo[c] + w * (hi[c] - lo[c])
    }
}

/// The Newtonian `(G₁, G₂, G₃, φ̃) = (1/q³, -3/q⁵, 15/q⁷, -1/q)` of a unit mass, from one
/// division.
#[inline(always)]
fn newtonian_derivatives(q: f64) -> [f64; 4] {
    let inv = 1.0 / q;
    let inv2 = inv * inv;
    let inv3 = inv2 * inv;
    [inv3, -3.0 * inv3 * inv2, 15.0 * inv3 * inv2 * inv2, -inv]
}

/// How pairs are softened.
#[derive(Clone, Debug)]
pub enum Softening {
    /// Kernel softening with each particle's own h (adaptive) or a fixed h: the tree's `h` array
    /// holds the softening length of each particle in kernel units.
    Kernel(SofteningTable),
    /// Plummer with a fixed ε \[length\].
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
                    scaled_to(h, g, p)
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

impl GravitySums {
    /// Add `other`'s acceleration and potential.
    #[inline]
    fn add(&mut self, other: GravitySums) {
        for c in 0..3 {
            self.a[c] += other.a[c];
        }
        self.phi += other.phi;
    }
}

/// `(Q d, dᵀ Q d)` of a quadrupole stored as (xx, yy, zz, xy, xz, yz).
#[inline]
fn quadrupole_contractions(quad: &[f64; 6], d: Vec3) -> (Vec3, f64) {
    let [qxx, qyy, qzz, qxy, qxz, qyz] = *quad;
    let qd = [
        qxx * d[0] + qxy * d[1] + qxz * d[2],
        qxy * d[0] + qyy * d[1] + qyz * d[2],
        qxz * d[0] + qyz * d[1] + qzz * d[2],
    ];
    (qd, d[0] * qd[0] + d[1] * qd[1] + d[2] * qd[2])
}

/// Field of a node's monopole + quadrupole at separation `d = x - x_c`.
#[inline]
pub fn multipole_field(g: f64, mass: f64, quad: &[f64; 6], d: Vec3) -> GravitySums {
    let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    let r_inv = 1.0 / r2.sqrt();
    let r_inv2 = r_inv * r_inv;
    let r_inv3 = r_inv * r_inv2;
    let r_inv5 = r_inv3 * r_inv2;
    let (qd, dqd) = quadrupole_contractions(quad, d);
    let mut a = [0.0; 3];
    for k in 0..3 {
        a[k] = g * (-mass * r_inv3 * d[k] + qd[k] * r_inv5 - 2.5 * dqd * r_inv5 * r_inv2 * d[k]);
    }
    GravitySums { a, phi: -g * (mass * r_inv + 0.5 * dqd * r_inv5) }
}

/// Field of a node's monopole and quadrupole at `d = x - x_c` with every pair kernel-softened
/// with the same length `h` (a fixed softening): the potential `G Σ m φ(|d - δ|)` to second
/// order in the particles' offsets `δ` from the centre of mass,
/// `Φ = G [M φ + ½ S_ij ∂_i∂_j φ]`, with the second moment `S = (Q + tr S · 1)/3` (the trace
/// survives because `∇²φ ≠ 0` inside the kernel) and, for a radial `φ`, `∂_iφ = g₁ d_i`,
/// `∂_i∂_jφ = g₁ δ_ij + g₂ d_i d_j`, `∂_i∂_j∂_kφ = g₂ (δ_ij d_k + δ_ik d_j + δ_jk d_i) + g₃ d_i d_j d_k`:
/// `a = -G [M g₁ d + g₂ (Q d/3 + (5/6) tr S d) + g₃ (dᵀQd + tr S r²) d/6]`,
/// `Φ = G [M φ + ½ g₁ tr S + g₂ (dᵀQd + tr S r²)/6]`.
/// Beyond the support it is [`multipole_field`] (the trace terms cancel); the remainder is third
/// order in the node's size over `max(r, h)`.
#[inline]
pub fn softened_multipole_field(
    table: &SofteningTable,
    g: f64,
    mo: &crate::tree::Moments,
    d: Vec3,
    h: f64,
) -> GravitySums {
    let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    let h_inv = 1.0 / h;
    let unit = table.derivatives(r2.sqrt() * h_inv);
    softened_field_from(unit, g, (mo.mass, &mo.quad, mo.trace), d, r2, h_inv)
}

/// [`softened_multipole_field`] from the unit kernel's derivatives `unit` at `q = r/h`
/// ([`SofteningTable::derivatives`]), for a node of (mass, traceless quadrupole, trace) at
/// `d` with `r2 = d²` and `h_inv = 1/h`: the one expression that the per-target and the lane
/// evaluations share, so that they give the same bits.
#[inline(always)]
fn softened_field_from(
    unit: [f64; 4],
    g: f64,
    (mass, quad, trace): (f64, &[f64; 6], f64),
    d: Vec3,
    r2: f64,
    h_inv: f64,
) -> GravitySums {
    let [g1, g2, g3, phi] = unit;
    let h2_inv = h_inv * h_inv;
    let (g1, g2, g3, phi) =
        (g1 * h2_inv * h_inv, g2 * h2_inv * h2_inv * h_inv, g3 * h2_inv * h2_inv * h2_inv * h_inv, phi * h_inv);
    let (qd, dqd) = quadrupole_contractions(quad, d);
    let s = dqd + trace * r2;
    let radial = mass * g1 + g2 * (5.0 / 6.0) * trace + g3 * s / 6.0;
    let mut a = [0.0; 3];
    for k in 0..3 {
        a[k] = -g * (radial * d[k] + g2 * qd[k] / 3.0);
    }
    GravitySums { a, phi: g * (mass * phi + 0.5 * g1 * trace + g2 * s / 6.0) }
}

/// The interaction list of one query group in one source tree.
#[derive(Default)]
struct InteractionList {
    /// Accepted nodes beyond the softening: Newtonian multipoles.
    nodes: Vec<u32>,
    /// Accepted nodes inside the softening support (fixed kernel softening only):
    /// [`softened_multipole_field`].
    softened: Vec<u32>,
    /// Particle ranges summed pair by pair.
    ranges: Vec<(u32, u32)>,
    stack: Vec<u32>,
}

/// Walk `src` for the target group with bounding box `[lo, hi]` and largest softening `h_max`:
/// accepted nodes (multipoles) and the particle ranges to sum directly. With a fixed kernel
/// softening every pair has the same softened potential, so a node that passes the opening
/// criterion inside the softening support is accepted too, as a softened multipole (GADGET-2
/// likewise evaluates accepted nodes with the softened kernel): the pairs summed directly are then
/// those of the geometric criterion alone, whose number does not grow with the resolution,
/// instead of every pair within the fixed support.
fn interaction_list(src: &Source, prm: &GravityParams, lo: Vec3, hi: Vec3, h_max: f64, list: &mut InteractionList) {
    let InteractionList { nodes, softened, ranges, stack } = list;
    nodes.clear();
    softened.clear();
    ranges.clear();
    let soften_nodes = prm.softens_nodes();
    if src.tree.nodes.is_empty() {
        return;
    }
    stack.clear();
    stack.push(0);
    while let Some(ni) = stack.pop() {
        let n = &src.tree.nodes[ni as usize];
        match opening(n, prm, soften_nodes, lo, hi, h_max) {
            Opening::Empty => {}
            Opening::Newtonian => nodes.push(ni),
            Opening::Softened => softened.push(ni),
            Opening::Open => match n.kind {
                NodeKind::Internal { first_child, n_children } => {
                    stack.extend((first_child..first_child + n_children as u32).rev());
                }
                NodeKind::Leaf => ranges.push((n.start, n.end)),
            },
        }
    }
}

/// What a walk for the targets in `[lo, hi]` with softening lengths up to `h_max` does with a
/// node (the opening criterion of the module's doc).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Opening {
    /// No mass: nothing.
    Empty,
    /// Accepted beyond the softening: a Newtonian multipole.
    Newtonian,
    /// Accepted inside the softening support (fixed kernel softening): a softened multipole.
    Softened,
    /// Opened: its children, or a leaf's particles pair by pair.
    Open,
}

/// The opening criterion, shared by the walk and by the locally essential trees
/// (`crate::essential`). It is monotone in the target box and `h_max`: a node accepted for a
/// box is accepted for every box inside it and every smaller `h_max`.
#[inline(always)]
pub(crate) fn opening(n: &Node, prm: &GravityParams, soften_nodes: bool, lo: Vec3, hi: Vec3, h_max: f64) -> Opening {
    if n.moments.mass == 0.0 {
        return Opening::Empty;
    }
    let side = (0..3).map(|d| n.hi[d] - n.lo[d]).fold(0.0, f64::max);
    let d_com2 = point_box_distance2(n.moments.com, lo, hi);
    let d_box2 = box_distance2(lo, hi, n.lo, n.hi);
    let soft = prm.softening.newtonian_beyond(prm.fixed_h.unwrap_or(h_max.max(n.h_max)));
    let geometric = d_box2 > 0.0 && side * side < prm.theta * prm.theta * d_com2;
    if geometric && d_box2 > soft * soft {
        Opening::Newtonian
    } else if geometric && soften_nodes {
        Opening::Softened
    } else {
        Opening::Open
    }
}

impl GravityParams {
    /// Whether accepted nodes inside the softening support are taken as softened multipoles
    /// (a fixed kernel softening) rather than opened.
    pub(crate) fn softens_nodes(&self) -> bool {
        self.fixed_h.is_some() && matches!(self.softening, Softening::Kernel(_))
    }
}

/// Fewest active targets in a query group for which the far nodes go through a
/// [`LocalExpansion`]: building one costs about three multipole evaluations per node.
pub const TAYLOR_MIN_TARGETS: usize = 4;

/// A node enters the local expansion when the group's radius is below `TAYLOR_F θ r`.
const TAYLOR_F: f64 = 0.35;

/// The field of far nodes as a Taylor series about a query group's centre `x0` (cell–group
/// interactions, as in Phantom after Dehnen 2000, and in FMM codes): each node's monopole to
/// second order in `δ = x - x0` and its quadrupole to first order,
/// `a_i(x0 + δ) = A_i + J_ij δ_j + ½ T_ijk δ_j δ_k`, `Φ = Φ0 - A·δ - ½ δ·J·δ`, with, at
/// `d = x0 - x_c`, the monopole's
/// `J_ij = -GM (δ_ij/r³ - 3 d_i d_j/r⁵)`,
/// `T_ijk = 3GM [(δ_ij d_k + δ_ik d_j + δ_jk d_i)/r⁵ - 5 d_i d_j d_k/r⁷]`,
/// and the quadrupole's `J_ij = G [Q_ij/r⁵ - 5((Qd)_i d_j + (Qd)_j d_i)/r⁷
/// - (5/2)(dᵀQd) δ_ij/r⁷ + (35/2)(dᵀQd) d_i d_j/r⁹]`. Both remainders are third order in the
/// node's size and the group's radius over r, as is the multipole's own truncation. A node is
/// expanded only when the group's radius is below `TAYLOR_F θ r`.
#[derive(Clone, Copy, Debug, Default)]
pub struct LocalExpansion {
    /// Expansion centre.
    pub x0: Vec3,
    /// Acceleration at `x0`.
    pub a: Vec3,
    /// Potential at `x0`.
    pub phi: f64,
    /// `J` as (xx, yy, zz, xy, xz, yz).
    pub j: [f64; 6],
    /// `T` as (xxx, xxy, xxz, xyy, xyz, xzz, yyy, yyz, yzz, zzz).
    pub t: [f64; 10],
}

impl LocalExpansion {
    /// An empty expansion about `x0`.
    pub fn about(x0: Vec3) -> Self {
        LocalExpansion { x0, ..Default::default() }
    }

    /// Add the field of a node (mass, quadrupole, centre of mass `com`), with G = `g`.
    pub fn add(&mut self, g: f64, mass: f64, quad: &[f64; 6], com: Vec3) {
        let d = [self.x0[0] - com[0], self.x0[1] - com[1], self.x0[2] - com[2]];
        let f = multipole_field(g, mass, quad, d);
        for c in 0..3 {
            self.a[c] += f.a[c];
        }
        self.phi += f.phi;
        let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        let r_inv = 1.0 / r2.sqrt();
        let r_inv2 = r_inv * r_inv;
        let gm3 = g * mass * r_inv * r_inv2;
        let gm5 = 3.0 * gm3 * r_inv2;
        let gm7 = 5.0 * gm5 * r_inv2;
        let [x, y, z] = d;
        self.j[0] += gm5 * x * x - gm3;
        self.j[1] += gm5 * y * y - gm3;
        self.j[2] += gm5 * z * z - gm3;
        self.j[3] += gm5 * x * y;
        self.j[4] += gm5 * x * z;
        self.j[5] += gm5 * y * z;
        // the quadrupole's gradient
        let [qxx, qyy, qzz, qxy, qxz, qyz] = *quad;
        let qd = [qxx * x + qxy * y + qxz * z, qxy * x + qyy * y + qyz * z, qxz * x + qyz * y + qzz * z];
        let dqd = x * qd[0] + y * qd[1] + z * qd[2];
        let r_inv5 = r_inv * r_inv2 * r_inv2;
        let (c5, c7, c9) = (g * r_inv5, 5.0 * g * r_inv5 * r_inv2, 17.5 * g * dqd * r_inv5 * r_inv2 * r_inv2);
        let diag = 2.5 * g * dqd * r_inv5 * r_inv2;
        let jq = |qij: f64, i: usize, j: usize, delta: f64| {
            c5 * qij - c7 * (qd[i] * d[j] + qd[j] * d[i]) - diag * delta + c9 * d[i] * d[j]
        };
        self.j[0] += jq(qxx, 0, 0, 1.0);
        self.j[1] += jq(qyy, 1, 1, 1.0);
        self.j[2] += jq(qzz, 2, 2, 1.0);
        self.j[3] += jq(qxy, 0, 1, 0.0);
        self.j[4] += jq(qxz, 0, 2, 0.0);
        self.j[5] += jq(qyz, 1, 2, 0.0);
        // T_ijk = gm5 (δ_ij d_k + δ_ik d_j + δ_jk d_i) - gm7 d_i d_j d_k
        self.t[0] += 3.0 * gm5 * x - gm7 * x * x * x;
        self.t[1] += gm5 * y - gm7 * x * x * y;
        self.t[2] += gm5 * z - gm7 * x * x * z;
        self.t[3] += gm5 * x - gm7 * x * y * y;
        self.t[4] += -gm7 * x * y * z;
        self.t[5] += gm5 * x - gm7 * x * z * z;
        self.t[6] += 3.0 * gm5 * y - gm7 * y * y * y;
        self.t[7] += gm5 * z - gm7 * y * y * z;
        self.t[8] += gm5 * y - gm7 * y * z * z;
        self.t[9] += 3.0 * gm5 * z - gm7 * z * z * z;
    }

    /// The field at `x`.
    pub fn at(&self, x: Vec3) -> GravitySums {
        let [dx, dy, dz] = [x[0] - self.x0[0], x[1] - self.x0[1], x[2] - self.x0[2]];
        let (j, t) = (&self.j, &self.t);
        let jd =
            [j[0] * dx + j[3] * dy + j[4] * dz, j[3] * dx + j[1] * dy + j[5] * dz, j[4] * dx + j[5] * dy + j[2] * dz];
        // ½ T_ijk δ_j δ_k for i = x, y, z
        let (xx, yy, zz, xy, xz, yz) = (dx * dx, dy * dy, dz * dz, dx * dy, dx * dz, dy * dz);
        let tdd = [
            0.5 * (t[0] * xx + t[3] * yy + t[5] * zz) + t[1] * xy + t[2] * xz + t[4] * yz,
            0.5 * (t[1] * xx + t[6] * yy + t[8] * zz) + t[3] * xy + t[4] * xz + t[7] * yz,
            0.5 * (t[2] * xx + t[7] * yy + t[9] * zz) + t[4] * xy + t[5] * xz + t[8] * yz,
        ];
        let a = [self.a[0] + jd[0] + tdd[0], self.a[1] + jd[1] + tdd[1], self.a[2] + jd[2] + tdd[2]];
        let phi = self.phi
            - (self.a[0] * dx + self.a[1] * dy + self.a[2] * dz)
            - 0.5 * (jd[0] * dx + jd[1] * dy + jd[2] * dz);
        GravitySums { a, phi }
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
    /// Softening lengths.
    h: Vec<f64>,
    is_near: Vec<bool>,
    near: Vec<u32>,
}

impl DirectSources {
    fn load(&mut self, src: &Source, ranges: &[(u32, u32)]) {
        self.x.clear();
        self.y.clear();
        self.z.clear();
        self.m.clear();
        self.h.clear();
        for &(b0, b1) in ranges {
            for b in b0 as usize..b1 as usize {
                self.x.push(src.x[b][0]);
                self.y.push(src.x[b][1]);
                self.z.push(src.x[b][2]);
                self.m.push(src.m[b]);
                self.h.push(src.h[b]);
            }
        }
        for _ in 0..padding(self.x.len()) {
            self.x.push(FAR);
            self.y.push(FAR);
            self.z.push(FAR);
            self.m.push(0.0);
            self.h.push(0.0);
        }
        self.is_near.resize(self.x.len(), false);
        self.near.resize(self.x.len(), 0);
    }

    /// Field at `xa` (softening length `ha`) of every loaded source; coincident points (the
    /// target itself) contribute nothing.
    fn sum(&mut self, prm: &GravityParams, xa: Vec3, ha: f64) -> GravitySums {
        let n = self.x.len();
        let (x, y, z, m, h) = (&self.x[..n], &self.y[..n], &self.z[..n], &self.m[..n], &self.h[..n]);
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
                    let (x, y, z, m, h) = (&x[r.clone()], &y[r.clone()], &z[r.clone()], &m[r.clone()], &h[r.clone()]);
                    // the flags go through a local array: storing them into the slice from the
                    // lane loop kept the whole loop scalar
                    let mut near_l = [false; LANES];
                    for l in 0..LANES {
                        let (dx, dy, dz) = (xa[0] - x[l], xa[1] - y[l], xa[2] - z[l]);
                        let r2 = dx * dx + dy * dy + dz * dz;
                        // inside either softening radius (or the target itself): the table, below
                        let near = r2 < r2_soft * ha2.max(h[l] * h[l]);
                        let w = if near { 0.0 } else { m[l] };
                        let s = 1.0 / (if near { 1.0 } else { r2 }).sqrt();
                        let g = w * s * s * s;
                        sx[l] -= g * dx;
                        sy[l] -= g * dy;
                        sz[l] -= g * dz;
                        sp[l] -= w * s;
                        near_l[l] = near;
                    }
                    is_near[r].copy_from_slice(&near_l);
                }
                (ax, ay, az, phi) = (total(&sx), total(&sy), total(&sz), total(&sp));
                let mut count = 0;
                for j in 0..n {
                    self.near[count] = j as u32;
                    count += usize::from(is_near[j]);
                }
                // the pairs inside a softening radius: `Softening::pair` of `LANES` pairs at a
                // time (`softened_pairs`), then the sums in pair order
                for chunk in self.near[..count].chunks(LANES) {
                    let (mut d, mut mb, mut hb) = ([[0.0; 3]; LANES], [0.0; LANES], [ha; LANES]);
                    for (l, &j) in chunk.iter().enumerate() {
                        let j = j as usize;
                        d[l] = [xa[0] - x[j], xa[1] - y[j], xa[2] - z[j]];
                        (mb[l], hb[l]) = (m[j], h[j]);
                    }
                    let (mut r2, mut r) = ([0.0; LANES], [0.0; LANES]);
                    for l in 0..LANES {
                        r2[l] = d[l][0] * d[l][0] + d[l][1] * d[l][1] + d[l][2] * d[l][2];
                        r[l] = r2[l].sqrt();
                    }
                    let (g, p) = softened_pairs(table, &r, ha, &hb);
                    for (l, dl) in d.iter().enumerate().take(chunk.len()) {
                        if r2[l] == 0.0 {
                            continue; // self (or coincident): no force, no self energy
                        }
                        ax -= mb[l] * g[l] * dl[0];
                        ay -= mb[l] * g[l] * dl[1];
                        az -= mb[l] * g[l] * dl[2];
                        phi += mb[l] * p[l];
                    }
                }
            }
        }
        GravitySums { a: [prm.g * ax, prm.g * ay, prm.g * az], phi: prm.g * phi }
    }
}

/// [`Softening::pair`] (kernel softening) of `LANES` pairs at separations `r` with softening
/// lengths `h_a` and `h_b`, each inside the support of the longer: the same expressions,
/// evaluated for every lane, except where every length is `h_a` (a fixed softening), where
/// one reciprocal of `h_a` replaces the divisions by it (equal to rounding).
#[inline]
fn softened_pairs(
    table: &SofteningTable,
    r: &[f64; LANES],
    h_a: f64,
    h_b: &[f64; LANES],
) -> ([f64; LANES], [f64; LANES]) {
    let (mut g, mut p) = ([0.0; LANES], [0.0; LANES]);
    if h_b.iter().all(|&h| h == h_a) {
        // a fixed softening gives every pair one length: the mean of two equal terms is the
        // term itself, and every pair lies inside that length's support (they were picked so),
        // so one reciprocal of h serves all, with the table alone
        let h_inv = 1.0 / h_a;
        let h_inv3 = h_inv * h_inv * h_inv;
        let q: [f64; LANES] = std::array::from_fn(|l| r[l] * h_inv);
        let (gq, pq) = table.eval_inside_lanes(&q);
        for l in 0..LANES {
            (g[l], p[l]) = (gq[l] * h_inv3, pq[l] * h_inv);
        }
        return (g, p);
    }
    let qa: [f64; LANES] = std::array::from_fn(|l| r[l] / h_a);
    let (ga, pa) = table.eval_lanes(&qa);
    let qb: [f64; LANES] = std::array::from_fn(|l| r[l] / h_b[l]);
    let (gb, pb) = table.eval_lanes(&qb);
    for l in 0..LANES {
        let (ga, pa) = scaled_to(h_a, ga[l], pa[l]);
        let (gb, pb) = scaled_to(h_b[l], gb[l], pb[l]);
        g[l] = 0.5 * (ga + gb);
        p[l] = 0.5 * (pa + pb);
    }
    (g, p)
}

/// The unit kernel's `(m(q)/q³, φ̃(q))` ([`SofteningTable::eval`]) for softening length `h`.
#[inline(always)]
fn scaled_to(h: f64, g: f64, p: f64) -> (f64, f64) {
    (g / (h * h * h), p / h)
}

/// The softened nodes of a query group's interaction list (fixed kernel softening only),
/// struct-of-arrays, loaded once per group and padded with massless nodes far away, so that
/// [`softened_multipole_field`] of every node is evaluated `LANES` at a time; the fields are
/// then summed in list order, so the result is that of the node-by-node sum.
#[derive(Default)]
struct SoftenedNodes {
    /// Mass, centre of mass and quadrupole, as for the Newtonian nodes.
    nodes: NodeSources,
    trace: Vec<f64>,
    /// Real nodes (the rest is padding).
    count: usize,
}

impl SoftenedNodes {
    fn load(&mut self, src: &Source, nodes: &[u32]) {
        self.nodes.load(src, nodes);
        self.trace.clear();
        self.trace.extend(nodes.iter().map(|&ni| src.tree.nodes[ni as usize].moments.trace));
        self.trace.extend(std::iter::repeat_n(0.0, padding(nodes.len())));
        self.count = nodes.len();
    }

    /// Field at `xa` of every loaded node (G = `g`, fixed softening length `h`): the table
    /// lookups lane by lane, then the arithmetic of [`softened_field_from`] on whole lanes
    /// (struct of arrays, which the compiler vectorises), then the sum in list order.
    fn sum(&self, table: &SofteningTable, g: f64, h: f64, xa: Vec3) -> GravitySums {
        let mut f = GravitySums::default();
        let (c, q) = (&self.nodes.com, &self.nodes.quad);
        let h_inv = 1.0 / h;
        for base in (0..self.count).step_by(LANES) {
            let r = base..base + LANES;
            let (x, y, z, m, trace) =
                (&c.x[r.clone()], &c.y[r.clone()], &c.z[r.clone()], &c.m[r.clone()], &self.trace[r.clone()]);
            let quad: [&[f64]; 6] = std::array::from_fn(|k| &q[k][r.clone()]);
            let (mut d, mut r2, mut unit_q) = ([[0.0; LANES]; 3], [0.0; LANES], [0.0; LANES]);
            for l in 0..LANES {
                d[0][l] = xa[0] - x[l];
                d[1][l] = xa[1] - y[l];
                d[2][l] = xa[2] - z[l];
                r2[l] = d[0][l] * d[0][l] + d[1][l] * d[1][l] + d[2][l] * d[2][l];
                unit_q[l] = r2[l].sqrt() * h_inv;
            }
            let unit = table.derivatives_lanes(&unit_q);
            let (mut a, mut phi) = ([[0.0; LANES]; 3], [0.0; LANES]);
            for l in 0..LANES {
                let node = (m[l], &std::array::from_fn(|k| quad[k][l]), trace[l]);
                let u = [unit[0][l], unit[1][l], unit[2][l], unit[3][l]];
                let field = softened_field_from(u, g, node, [d[0][l], d[1][l], d[2][l]], r2[l], h_inv);
                (a[0][l], a[1][l], a[2][l], phi[l]) = (field.a[0], field.a[1], field.a[2], field.phi);
            }
            for l in 0..LANES.min(self.count - base) {
                f.add(GravitySums { a: [a[0][l], a[1][l], a[2][l]], phi: phi[l] });
            }
        }
        f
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
    let mut result = vec![GravitySums::default(); tgt_x.len()];
    let groups = tgt_tree.active_groups(&mut result, tgt_x, tgt_h, tgt_active);
    gravity_on_groups(tgt_tree, groups, tgt_x, tgt_h, tgt_active, sources, prm);
    result
}

/// [`tree_gravity`] on the given query groups of `tgt_tree` only (a subset of
/// `Tree::active_groups`, each with its piece of the output), writing into their pieces.
pub fn gravity_on_groups(
    tgt_tree: &Tree,
    groups: Vec<GroupWork<GravitySums>>,
    tgt_x: &[Vec3],
    tgt_h: &[f64],
    tgt_active: &[bool],
    sources: &[Source],
    prm: &GravityParams,
) {
    // the softened nodes' kernel and length (a fixed kernel softening; no such nodes otherwise)
    let softened_kernel = match (&prm.softening, prm.fixed_h) {
        (Softening::Kernel(table), Some(h)) => Some((table, h)),
        _ => None,
    };
    for_each_group(
        groups,
        tgt_tree,
        tgt_active,
        || {
            (
                InteractionList::default(),
                Vec::new(),
                NodeSources::default(),
                SoftenedNodes::default(),
                DirectSources::default(),
            )
        },
        |(list, near_nodes, multipoles, softened, direct), (gi, (lo, hi, h_max), out)| {
            let g = &tgt_tree.nodes[gi as usize];
            let (start, end) = (g.start as usize, g.end as usize);
            let is_active = |a: usize| tgt_active.is_empty() || tgt_active[a];
            let n_targets = (start..end).filter(|&a| is_active(a)).count();
            let x0 = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.5 * (lo[2] + hi[2])];
            let r_g2 = 0.25 * ((hi[0] - lo[0]).powi(2) + (hi[1] - lo[1]).powi(2) + (hi[2] - lo[2]).powi(2));
            for src in sources {
                interaction_list(src, prm, lo, hi, h_max, list);
                // far nodes into the group's local expansion, the others per target
                let mut local = LocalExpansion::about(x0);
                near_nodes.clear();
                for &ni in list.nodes.iter() {
                    let mo = &src.tree.nodes[ni as usize].moments;
                    let far = n_targets >= TAYLOR_MIN_TARGETS
                        && r_g2
                            < TAYLOR_F * TAYLOR_F * prm.theta * prm.theta * {
                                let d = crate::vec3::sub(x0, mo.com);
                                crate::vec3::dot(d, d)
                            };
                    if far {
                        local.add(prm.g, mo.mass, &mo.quad, mo.com);
                    } else {
                        near_nodes.push(ni);
                    }
                }
                multipoles.load(src, near_nodes);
                softened.load(src, &list.softened);
                direct.load(src, &list.ranges);
                for (k, a) in (start..end).enumerate() {
                    if !is_active(a) {
                        continue;
                    }
                    let xa = tgt_x[a];
                    let s = &mut out[k];
                    let softened = softened_kernel
                        .map_or_else(GravitySums::default, |(table, h)| softened.sum(table, prm.g, h, xa));
                    for f in [local.at(xa), multipoles.sum(prm.g, xa), softened, direct.sum(prm, xa, tgt_h[a])] {
                        s.add(f);
                    }
                }
            }
        },
    );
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Largest error of the local expansion about `x0` against the exact multipole field of
    /// the node, over points at distance `delta` from `x0` (relative to |a| and |Φ|).
    fn expansion_error(delta: f64) -> (f64, f64) {
        let (mass, quad, com) = (2.0, [0.3, -0.1, -0.2, 0.05, -0.04, 0.02], [0.1, -0.2, 0.3]);
        let x0 = [6.0, 4.0, -5.0];
        let mut local = LocalExpansion::about(x0);
        local.add(1.5, mass, &quad, com);
        let (mut ea, mut ep) = (0.0f64, 0.0f64);
        for dir in [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [0.6, 0.48, -0.64], [-0.36, 0.8, 0.48]] {
            let x = [x0[0] + delta * dir[0], x0[1] + delta * dir[1], x0[2] + delta * dir[2]];
            let exact = multipole_field(1.5, mass, &quad, [x[0] - com[0], x[1] - com[1], x[2] - com[2]]);
            let got = local.at(x);
            let da = crate::vec3::norm(crate::vec3::sub(got.a, exact.a)) / crate::vec3::norm(exact.a);
            ea = ea.max(da);
            ep = ep.max((got.phi - exact.phi).abs() / exact.phi.abs());
        }
        (ea, ep)
    }

    #[test]
    fn local_expansion_is_exact_at_its_centre_and_converges_at_third_order() {
        let (e0, p0) = expansion_error(0.0);
        assert!(e0 < 1e-14 && p0 < 1e-14, "{e0} {p0}");
        // the monopole is expanded to second order: the remainder falls as δ³ (a missing or
        // wrong second-order term would leave δ², a wrong first-order one δ); the quadrupole,
        // taken at x0 only, leaves a δ term of relative size |Q|/(M r²) ~ 1e-3, so compare
        // with the quadrupole-free part small
        let (e1, _) = expansion_error(1.0);
        let (e2, _) = expansion_error(0.5);
        assert!(e1 < 0.02, "error at r_g/r = 0.1: {e1}");
        assert!(e1 / e2 > 3.0, "error ratio {}: not converging", e1 / e2);
    }

    #[test]
    fn local_expansion_of_a_quadrupole_converges_at_second_order() {
        // a massless node: only the quadrupole, expanded to first order (remainder δ²: ratio 4;
        // without its gradient the remainder would be δ, ratio 2)
        let (quad, x0) = ([0.3, -0.1, -0.2, 0.05, -0.04, 0.02], [6.0, 4.0, -5.0]);
        let mut local = LocalExpansion::about(x0);
        local.add(1.0, 0.0, &quad, [0.0; 3]);
        let err = |delta: f64| {
            let x = [x0[0] + 0.6 * delta, x0[1] + 0.48 * delta, x0[2] - 0.64 * delta];
            let exact = multipole_field(1.0, 0.0, &quad, x);
            crate::vec3::norm(crate::vec3::sub(local.at(x).a, exact.a)) / crate::vec3::norm(exact.a)
        };
        let ratio = err(0.4) / err(0.2);
        assert!(ratio > 3.5 && ratio < 4.5, "quadrupole remainder ratio {ratio}");
    }

    #[test]
    fn local_expansion_of_a_point_mass_converges_at_third_order() {
        let x0 = [3.0, -4.0, 12.0]; // r = 13
        let mut local = LocalExpansion::about(x0);
        local.add(1.0, 1.0, &[0.0; 6], [0.0; 3]);
        let err = |delta: f64| {
            let x = [x0[0] + 0.6 * delta, x0[1] + 0.48 * delta, x0[2] - 0.64 * delta];
            let exact = multipole_field(1.0, 1.0, &[0.0; 6], x);
            let got = local.at(x);
            let ea = crate::vec3::norm(crate::vec3::sub(got.a, exact.a)) / crate::vec3::norm(exact.a);
            let ep = (got.phi - exact.phi).abs() / exact.phi.abs();
            (ea, ep)
        };
        let (a1, p1) = err(2.0);
        let (a2, p2) = err(1.0);
        // acceleration to second order (remainder δ³: ratio 8), potential to second order
        // (remainder δ³ as well)
        assert!(a1 / a2 > 7.0 && a1 / a2 < 9.0, "acceleration ratio {}", a1 / a2);
        assert!(p1 / p2 > 7.0 && p1 / p2 < 9.0, "potential ratio {}", p1 / p2);
        // and its size: the δ³ term of 1/|r - δ|² is at most 4 (δ/r)³
        assert!(a1 < 4.0 * (2.0f64 / 13.0).powi(3), "{a1}");
    }

    /// Largest relative error of [`softened_multipole_field`] against the softened pair sum of
    /// a fixed cluster of 24 particles scaled to size `size` (h = 1, quintic: support 3), over
    /// targets at distances from 0.5 to 5 (inside the core, across the support, and beyond).
    /// Positions and masses in Morton order (`Tree::build` needs it).
    fn morton_sorted(x: Vec<Vec3>, m: Vec<f64>) -> (Vec<Vec3>, Vec<f64>) {
        let order = crate::tree::morton_order(&x);
        (order.iter().map(|&i| x[i as usize]).collect(), order.iter().map(|&i| m[i as usize]).collect())
    }

    fn softened_node_error(size: f64) -> (f64, f64) {
        let table = SofteningTable::new::<crate::kernel::Quintic>();
        let prm = GravityParams { g: 1.3, theta: 0.5, softening: Softening::Kernel(table.clone()), fixed_h: Some(1.0) };
        let mut rng = crate::setups::uniform::SplitMix::new(11);
        let x: Vec<Vec3> = (0..24)
            .map(|_| [size * (rng.uniform() - 0.5), size * (rng.uniform() - 0.3), size * (rng.uniform() - 0.6)])
            .collect();
        let m: Vec<f64> = (0..24).map(|_| 0.5 + rng.uniform()).collect();
        let (x, m) = morton_sorted(x, m);
        let h = vec![1.0; x.len()];
        let tree = Tree::build(&x, &h, &m, 64, 64);
        let mo = tree.nodes[0].moments;
        let (mut ea, mut ep) = (0.0f64, 0.0f64);
        for r in [0.5, 1.0, 1.7, 2.9, 5.0] {
            for dir in [[0.6, 0.48, -0.64], [-0.36, 0.8, 0.48], [0.0, 0.0, 1.0]] {
                let xa = [mo.com[0] + r * dir[0], mo.com[1] + r * dir[1], mo.com[2] + r * dir[2]];
                let (mut exact, mut phi) = ([0.0; 3], 0.0);
                for (&xb, &mb) in x.iter().zip(&m) {
                    let d = crate::vec3::sub(xa, xb);
                    let (g, p) = prm.softening.pair(crate::vec3::dot(d, d), 1.0, 1.0);
                    for k in 0..3 {
                        exact[k] -= prm.g * mb * g * d[k];
                    }
                    phi += prm.g * mb * p;
                }
                let got = softened_multipole_field(&table, prm.g, &mo, crate::vec3::sub(xa, mo.com), 1.0);
                ea = ea.max(crate::vec3::norm(crate::vec3::sub(got.a, exact)) / crate::vec3::norm(exact));
                ep = ep.max((got.phi - phi).abs() / phi.abs());
            }
        }
        (ea, ep)
    }

    #[test]
    fn softened_node_field_converges_at_third_order_inside_and_beyond_the_softening() {
        let (a1, p1) = softened_node_error(0.4);
        let (a2, p2) = softened_node_error(0.2);
        eprintln!("size 0.4: {a1:.2e} {p1:.2e}; size 0.2: {a2:.2e} {p2:.2e}");
        // the quadrupole and trace terms remove the second order: the remainder falls as
        // size³ (ratio 8; a monopole-only or wrong second-order term would leave size², ratio 4;
        // the potential's third-order term is small here, so its ratio is 10.6)
        assert!(a1 / a2 > 6.5 && a1 / a2 < 10.0, "acceleration ratio {}", a1 / a2);
        assert!(p1 / p2 > 6.5, "potential ratio {}", p1 / p2);
        assert!(a1 < 0.01 && p1 < 0.01, "{a1} {p1}");
    }

    #[test]
    fn softened_node_field_is_the_multipole_field_beyond_the_support() {
        let table = SofteningTable::new::<crate::kernel::Quintic>();
        let mut rng = crate::setups::uniform::SplitMix::new(5);
        let x: Vec<Vec3> = (0..10).map(|_| [rng.uniform(), rng.uniform(), rng.uniform()]).collect();
        let (x, m) = morton_sorted(x, vec![1.0; 10]);
        let tree = Tree::build(&x, &m, &m, 64, 64);
        let mo = tree.nodes[0].moments;
        for d in [[3.5, 0.0, 0.0], [2.0, -2.5, 1.0], [0.0, 0.1, -7.0]] {
            let (s, n) =
                (softened_multipole_field(&table, 2.0, &mo, d, 1.0), multipole_field(2.0, mo.mass, &mo.quad, d));
            assert!(
                crate::vec3::norm(crate::vec3::sub(s.a, n.a)) < 1e-12 * crate::vec3::norm(n.a),
                "{:?} {:?}",
                s.a,
                n.a
            );
            assert!((s.phi - n.phi).abs() < 1e-12 * n.phi.abs());
        }
    }

    /// The lane evaluation of the softened nodes ([`SoftenedNodes::sum`]: lookups lane by lane,
    /// arithmetic on whole lanes, padding) gives the bits of the node-by-node sum of
    /// [`softened_multipole_field`], for 0 to 19 nodes (empty, partial and full chunks) inside
    /// the support, across its edge and beyond it.
    #[test]
    fn softened_nodes_in_lanes_are_the_node_by_node_sum() {
        let table = SofteningTable::new::<crate::kernel::Quintic>();
        let mut rng = crate::setups::uniform::SplitMix::new(5);
        let x: Vec<Vec3> = (0..400).map(|_| [8.0 * rng.uniform(), 8.0 * rng.uniform(), 2.0 * rng.uniform()]).collect();
        let m: Vec<f64> = (0..x.len()).map(|_| 0.5 + rng.uniform()).collect();
        let (x, m) = morton_sorted(x, m);
        let h = vec![1.0; x.len()];
        let tree = Tree::build(&x, &h, &m, 8, 8);
        let src = Source { tree: &tree, x: &x, m: &m, h: &h };
        let mut lanes = SoftenedNodes::default();
        for count in 0..20 {
            let nodes: Vec<u32> = (1..tree.nodes.len() as u32).step_by(3).take(count).collect();
            lanes.load(&src, &nodes);
            for xa in [[4.0, 4.0, 1.0], [0.3, 7.1, 1.9], [12.0, -3.0, 0.5]] {
                let mut serial = GravitySums::default();
                for &ni in &nodes {
                    let mo = &tree.nodes[ni as usize].moments;
                    serial.add(softened_multipole_field(&table, 1.3, mo, crate::vec3::sub(xa, mo.com), 1.1));
                }
                assert_eq!(lanes.sum(&table, 1.3, 1.1, xa), serial, "{count} nodes, target {xa:?}");
            }
        }
        let q: [f64; LANES] = std::array::from_fn(|l| 0.45 * l as f64);
        let lanes = table.derivatives_lanes(&q);
        for (l, &q) in q.iter().enumerate() {
            assert_eq!([lanes[0][l], lanes[1][l], lanes[2][l], lanes[3][l]], table.derivatives(q), "q = {q}");
        }
    }

    /// With one softening length for every pair, [`softened_pairs`] (one reciprocal of h, the
    /// table alone) agrees with [`Softening::pair`] (divisions by h, both branches) to rounding,
    /// from the centre to the support's edge, for lengths 0.3, 1 and 7; with two lengths it is
    /// `Softening::pair` itself.
    #[test]
    fn softened_pairs_with_one_length_are_softening_pair_to_rounding() {
        let table = SofteningTable::new::<crate::kernel::Quintic>();
        let soft = Softening::Kernel(table.clone());
        for h in [0.3, 1.0, 7.0] {
            for first in (0..400).step_by(LANES) {
                // 0 to just inside the support 3h
                let r: [f64; LANES] = std::array::from_fn(|l| (first + l) as f64 / 400.0 * (3.0 * h) * (1.0 - 1e-15));
                let (g, p) = softened_pairs(&table, &r, h, &[h; LANES]);
                for l in 0..LANES {
                    let (g0, p0) = soft.pair(r[l] * r[l], h, h);
                    assert!((g[l] - g0).abs() <= 1e-14 * g0.abs(), "h = {h}, r = {}: g {} vs {g0}", r[l], g[l]);
                    assert!((p[l] - p0).abs() <= 1e-14 * p0.abs(), "h = {h}, r = {}: phi {} vs {p0}", r[l], p[l]);
                }
            }
        }
        let r: [f64; LANES] = std::array::from_fn(|l| 0.2 + 0.3 * l as f64);
        let hb: [f64; LANES] = std::array::from_fn(|l| 0.8 + 0.1 * l as f64);
        let (g, p) = softened_pairs(&table, &r, 1.0, &hb);
        for l in 0..LANES {
            assert_eq!((g[l], p[l]), soft.pair(r[l] * r[l], 1.0, hb[l]), "r = {}", r[l]);
        }
    }
}
