//! Sink particles and the external point-mass potential (Bate, Bonnell & Price 1995;
//! PHYSICS.md §7).
//!
//! **Gravity.** A sink of mass `M` at `x_s` pulls a particle at `x` with the unsoftened
//! `a = -G M (x - x_s)/|x - x_s|³`, or, within its softening radius `R_soft`, with the SPH
//! kernel's softened force of `h = R_soft / R_kernel` (exactly Newtonian beyond `R_soft`), and
//! the particle pulls the sink back with `-m a / M`: the pair is equal and opposite, so the sink
//! and the particles together conserve linear and angular momentum. Sinks attract each other by
//! direct summation, softened with the larger of the two radii.
//!
//! **Accretion** (§7.2, Phantom `ptmass_accrete`): a particle within `f_acc h_acc` (`f_acc` =
//! 0.8) of a sink is accreted; one within `h_acc` only if it is bound (`|Δv|²/2 - G M/r < 0`),
//! has too little angular momentum to orbit outside `h_acc` (`|r × Δv|² < G M h_acc`), and is
//! most bound to this sink. The sink takes the particle's mass, momentum and mass-weighted
//! position, and the spin that keeps the total angular momentum (orbital + spin) exact.

use crate::gravity::SofteningTable;
use crate::vec3::{cross, dot, Vec3};

/// Particles within this fraction of the accretion radius are accreted unconditionally.
pub const F_ACC: f64 = 0.8;

/// The sink particles, struct-of-arrays, in code units.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Sinks {
    /// Unique id (continuing after the gas and dust ids).
    pub id: Vec<u64>,
    /// Mass \[mass\].
    pub m: Vec<f64>,
    /// Position \[length\].
    pub x: Vec<Vec3>,
    /// Velocity [length/time].
    pub v: Vec<Vec3>,
    /// Acceleration from particles and other sinks [length/time²].
    pub a: Vec<Vec3>,
    /// Spin angular momentum [mass length²/time].
    pub spin: Vec<Vec3>,
    /// Accretion radius h_acc \[length\].
    pub r_acc: Vec<f64>,
    /// Radius of kernel softening of its gravity \[length\] (0: unsoftened).
    pub softening: Vec<f64>,
    /// Mass accreted so far \[mass\].
    pub accreted_mass: Vec<f64>,
    /// Particles accreted so far.
    pub accreted_count: Vec<u64>,
}

impl Sinks {
    /// Number of sinks.
    pub fn len(&self) -> usize {
        self.m.len()
    }

    /// True if there are none.
    pub fn is_empty(&self) -> bool {
        self.m.is_empty()
    }

    /// Add a sink.
    pub fn push(&mut self, id: u64, m: f64, x: Vec3, v: Vec3, r_acc: f64, softening: f64, spin: Vec3) {
        self.id.push(id);
        self.m.push(m);
        self.x.push(x);
        self.v.push(v);
        self.a.push([0.0; 3]);
        self.spin.push(spin);
        self.r_acc.push(r_acc);
        self.softening.push(softening);
        self.accreted_mass.push(0.0);
        self.accreted_count.push(0);
    }
}

/// Acceleration factor `g` (a = -G M g d) and potential `φ` (Φ = G M φ) of a point mass at
/// separation `r² = d²`, kernel-softened within `radius` (0: Newtonian).
#[inline]
pub fn point_mass_pair(table: &SofteningTable, r2: f64, radius: f64) -> (f64, f64) {
    if outside_softening(r2, radius) {
        return newtonian_pair(r2);
    }
    let h = radius / table.support;
    let (g, p) = table.eval(r2.sqrt() / h);
    (g / (h * h * h), p / h)
}

/// Whether separation `r² = d²` lies outside the softening `radius` (0: Newtonian everywhere),
/// where [`point_mass_pair`] is [`newtonian_pair`].
#[inline]
pub fn outside_softening(r2: f64, radius: f64) -> bool {
    radius <= 0.0 || r2 >= radius * radius
}

/// [`point_mass_pair`] unsoftened: `(1/r³, -1/r)`.
#[inline]
pub fn newtonian_pair(r2: f64) -> (f64, f64) {
    let r_inv = 1.0 / r2.sqrt();
    (r_inv * r_inv * r_inv, -r_inv)
}

/// What an accretion check decided for one particle and one sink.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Capture {
    /// Not accreted by this sink.
    No,
    /// Accreted, with this specific orbital energy about the sink (lower = more bound).
    Yes(f64),
}

/// The Bate, Bonnell & Price (1995) test of a particle at separation `d = x - x_s` with relative
/// velocity `dv` against a sink of mass `m_s` and accretion radius `r_acc`.
pub fn capture(g: f64, m_s: f64, r_acc: f64, d: Vec3, dv: Vec3) -> Capture {
    let r2 = dot(d, d);
    if r_acc <= 0.0 || r2 >= r_acc * r_acc {
        return Capture::No;
    }
    let r = r2.sqrt();
    let energy = 0.5 * dot(dv, dv) - g * m_s / r;
    if r < F_ACC * r_acc {
        return Capture::Yes(energy);
    }
    let l = cross(d, dv);
    if energy < 0.0 && dot(l, l) < g * m_s * r_acc {
        Capture::Yes(energy)
    } else {
        Capture::No
    }
}

/// Sink `s` takes a particle of mass `m` at `x` with velocity `v`: mass, momentum and the
/// centre of mass are added, and the spin grows by exactly the orbital angular momentum that
/// the merger removes, so total mass, linear and angular momentum are unchanged.
pub fn accrete(sinks: &mut Sinks, s: usize, m: f64, x: Vec3, v: Vec3) {
    let (ms, xs, vs) = (sinks.m[s], sinks.x[s], sinks.v[s]);
    let mt = ms + m;
    let mut x_new = [0.0; 3];
    let mut v_new = [0.0; 3];
    for d in 0..3 {
        x_new[d] = (ms * xs[d] + m * x[d]) / mt;
        v_new[d] = (ms * vs[d] + m * v[d]) / mt;
    }
    let (l_s, l_p, l_new) = (cross(xs, vs), cross(x, v), cross(x_new, v_new));
    for d in 0..3 {
        sinks.spin[s][d] += ms * l_s[d] + m * l_p[d] - mt * l_new[d];
    }
    sinks.m[s] = mt;
    sinks.x[s] = x_new;
    sinks.v[s] = v_new;
    sinks.accreted_mass[s] += m;
    sinks.accreted_count[s] += 1;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::Cubic;

    #[test]
    fn accretion_conserves_mass_momentum_and_angular_momentum() {
        let mut s = Sinks::default();
        s.push(1, 1.0, [0.1, -0.2, 0.05], [0.3, 0.1, -0.2], 0.5, 0.0, [0.01, 0.0, 0.02]);
        let (m, x, v) = (1e-3, [0.4, 0.1, -0.1], [-0.5, 0.9, 0.2]);
        let total = |s: &Sinks, with_p: bool| {
            let (mut mass, mut p, mut l) = (s.m[0], [0.0; 3], cross(s.x[0], s.v[0]));
            for d in 0..3 {
                p[d] = s.m[0] * s.v[0][d];
                l[d] = s.m[0] * l[d] + s.spin[0][d];
            }
            if with_p {
                mass += m;
                let lp = cross(x, v);
                for d in 0..3 {
                    p[d] += m * v[d];
                    l[d] += m * lp[d];
                }
            }
            (mass, p, l)
        };
        let before = total(&s, true);
        accrete(&mut s, 0, m, x, v);
        let after = total(&s, false);
        assert_eq!(after.0, before.0);
        for d in 0..3 {
            assert!((after.1[d] - before.1[d]).abs() < 1e-16, "momentum {d}");
            assert!((after.2[d] - before.2[d]).abs() < 1e-16, "angular momentum {d}");
        }
        assert_eq!(s.accreted_mass[0], m);
    }

    #[test]
    fn capture_criteria() {
        let (g, m, r_acc) = (1.0, 1.0, 1.0);
        // inside 0.8 h_acc: always, even unbound
        assert!(matches!(capture(g, m, r_acc, [0.5, 0.0, 0.0], [10.0, 0.0, 0.0]), Capture::Yes(_)));
        // outside h_acc: never
        assert_eq!(capture(g, m, r_acc, [1.01, 0.0, 0.0], [0.0; 3]), Capture::No);
        // between: bound and radial -> yes; unbound -> no; bound with enough angular momentum
        // to orbit outside h_acc (|r × v|² = 1.37 > G M h_acc) -> no; a circular orbit at
        // 0.9 h_acc has too little (0.9) -> yes
        assert!(matches!(capture(g, m, r_acc, [0.9, 0.0, 0.0], [-0.1, 0.0, 0.0]), Capture::Yes(_)));
        assert_eq!(capture(g, m, r_acc, [0.9, 0.0, 0.0], [-1.6, 0.0, 0.0]), Capture::No);
        assert_eq!(capture(g, m, r_acc, [0.9, 0.0, 0.0], [0.0, 1.3, 0.0]), Capture::No);
        let v_circ = (g * m / 0.9f64).sqrt();
        assert!(matches!(capture(g, m, r_acc, [0.9, 0.0, 0.0], [0.0, v_circ, 0.0]), Capture::Yes(_)));
    }

    #[test]
    fn softened_point_mass_is_newtonian_outside_its_radius() {
        let t = SofteningTable::new::<Cubic>();
        let (g, p) = point_mass_pair(&t, 4.0, 1.0);
        assert_eq!((g, p), (0.125, -0.5));
        // just inside: continuous to 1e-3; at the centre finite
        let (g_in, p_in) = point_mass_pair(&t, 0.999 * 0.999, 1.0);
        assert!((g_in - 1.0 / 0.999f64.powi(3)).abs() < 1e-2 && (p_in + 1.0 / 0.999).abs() < 1e-3);
        let (g0, p0) = point_mass_pair(&t, 0.0, 1.0);
        assert!(g0.is_finite() && p0.is_finite());
        // the cubic spline: phi(0) = -7/5 / h, h = R/2
        assert!((p0 + 1.4 * 2.0).abs() < 1e-6, "{p0}");
    }
}
