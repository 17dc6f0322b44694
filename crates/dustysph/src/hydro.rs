//! Gas momentum and energy equations with grad-h terms, artificial viscosity and conductivity.
//!
//! Momentum and energy (PHYSICS.md §1.4; Price 2012, JCP 231, 759, eqs. 35, 37; Price et al.
//! 2018, PASA 35, e031, eqs. 34–40):
//!
//! ```text
//! dv_a/dt = -Σ_b m_b [ (P_a + q^a_ab)/(Ω_a ρ_a²) F_ab(h_a) + (P_b + q^b_ab)/(Ω_b ρ_b²) F_ab(h_b) ] r̂_ab
//! du_a/dt =  Σ_b m_b (P_a + q^a_ab)/(Ω_a ρ_a²) (v_ab·r̂_ab) F_ab(h_a)  + conductivity
//! ```
//!
//! with `F_ab(h) = ∂W/∂r ≤ 0`. Two artificial-viscosity forms ([`Viscosity`]):
//!
//! * **signal velocity** (Monaghan 1997, JCP 136, 298; Phantom): for approaching pairs
//!   `q^a_ab = -½ ρ_a v_sig,a (v_ab·r̂_ab)`, `v_sig,a = α c_a + β |v_ab·r̂_ab|`; the du/dt term
//!   above then contains the shock heating `Λ_shock` exactly;
//! * **Monaghan–Gingold** (Monaghan & Gingold 1983; Monaghan 1992, ARA&A 30, 543, eq. 4.1):
//!   `Π_ab = (-α c̄ μ_ab + β μ_ab²)/ρ̄_ab` for `v_ab·r_ab < 0`, `μ_ab = h̄ v_ab·r_ab/(r_ab² + η² h̄²)`,
//!   η² = 0.01, with the mean kernel gradient `½ (F_ab(h_a) + F_ab(h_b)) r̂_ab`.
//!
//! Artificial conductivity (Price 2008, JCP 227, 10040; Phantom `force.F90`), for evolved u only:
//! `du_a/dt += Σ_b m_b α_u v_sig,u (u_a - u_b) ½ [F_ab(h_a)/(Ω_a ρ_a) + F_ab(h_b)/(Ω_b ρ_b)]`,
//! `v_sig,u = sqrt(|P_a - P_b| / ρ̄_ab)`.
//!
//! With adaptive gravitational softening the self-gravity correction of Price & Monaghan (2007,
//! MNRAS 374, 1347; PHYSICS.md §6.1), `-(G/2) Σ_b m_b [ζ_a/Ω_a F_ab(h_a) + ζ_b/Ω_b F_ab(h_b)] r̂_ab`,
//! has the pressure term's form and is added to it (`HydroView::soft_term` = `G ζ/(2Ω)`); it
//! does no work on u.
//!
//! Every term is antisymmetric in a ↔ b once multiplied by the masses, so linear and angular
//! momentum and (for evolved u) total energy are conserved to round-off by the pair sums.

use crate::kernel::Kernel;
use crate::lanes::{for_each_chunk, LANES};
use crate::vec3::Vec3;
use serde::{Deserialize, Serialize};

/// The artificial viscosity form.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Viscosity {
    /// Monaghan (1997) signal-velocity form (Phantom's), default α = 1, β = 2.
    #[default]
    SignalVelocity,
    /// Monaghan & Gingold (1983) Π_ab form, as in the original disc code (α = 0.1, β = 0).
    MonaghanGingold,
}

/// Parameters of the force loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HydroParams {
    /// Viscosity form.
    pub viscosity: Viscosity,
    /// Linear viscosity coefficient α.
    pub alpha: f64,
    /// Quadratic viscosity coefficient β.
    pub beta: f64,
    /// Conductivity coefficient α_u (0 switches conductivity off).
    pub alpha_u: f64,
    /// Whether du/dt is wanted (adiabatic gas).
    pub evolve_u: bool,
    /// Apply the viscosity to receding pairs too (the "disc viscosity" of Lodato & Price 2010:
    /// a shear viscosity with α_SS ≈ α h/(10 H) for the cubic kernel).
    pub all_pairs: bool,
}

/// Monaghan–Gingold softening η² of μ_ab.
pub const ETA2: f64 = 0.01;

/// What the force loop needs to know about one particle (gathered per leaf into a local buffer).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct HydroView {
    /// Position (periodic image already applied) \[length\].
    pub x: Vec3,
    /// Velocity [length/time].
    pub v: Vec3,
    /// Mass \[mass\].
    pub m: f64,
    /// Smoothing length \[length\].
    pub h: f64,
    /// Density [mass/length^3].
    pub rho: f64,
    /// Grad-h term Ω.
    pub omega: f64,
    /// Pressure \[pressure\].
    pub p: f64,
    /// Sound speed \[velocity\].
    pub c_s: f64,
    /// Specific internal energy [energy/mass].
    pub u: f64,
    /// `1/h` [1/length] (precomputed: divisions dominate the pair loop otherwise).
    pub h_inv: f64,
    /// `P/(Ω ρ²)`.
    pub p_term: f64,
    /// `1/(Ω ρ)`.
    pub omega_rho_inv: f64,
    /// `G ζ/(2Ω)`: the adaptive-softening correction of self-gravity (PHYSICS.md §6.1), which
    /// enters the pair force exactly as the pressure term does (0 without it).
    pub soft_term: f64,
}

impl HydroView {
    /// A view with its derived terms filled in.
    #[allow(clippy::too_many_arguments)]
    pub fn new(x: Vec3, v: Vec3, m: f64, h: f64, rho: f64, omega: f64, p: f64, c_s: f64, u: f64) -> Self {
        HydroView {
            x,
            v,
            m,
            h,
            rho,
            omega,
            p,
            c_s,
            u,
            h_inv: 1.0 / h,
            p_term: p / (omega * rho * rho),
            omega_rho_inv: 1.0 / (omega * rho),
            soft_term: 0.0,
        }
    }
}

/// Sums accumulated over the neighbours of one particle.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct HydroSums {
    /// Acceleration [length/time^2].
    pub a: Vec3,
    /// du/dt [energy/mass/time].
    pub du_dt: f64,
    /// Largest `max(c_a, c_b) + β max(-v_ab·r̂_ab, 0)` over neighbours \[velocity\] (Courant
    /// condition; `max(c_a, c_b)` rather than Phantom's `c_a` so that a cold particle next to hot
    /// gas, as at a blast front, sees the signal coming).
    pub v_sig_max: f64,
}

/// Accumulate the force on particle `a` over neighbours `nb` (a itself may be among them, and
/// particles out of both kernels' reach are skipped).
///
/// The neighbours are taken `LANES` at a time: each pair's terms are computed for the whole chunk
/// in a pass the compiler vectorises, then added in neighbour order. Every value
/// is the same expression as in a single loop, so the sums are the same to the bit.
#[inline]
pub fn force_sums<'a, K: Kernel>(
    a: &HydroView,
    nb: impl IntoIterator<Item = &'a HydroView>,
    prm: &HydroParams,
) -> HydroSums {
    let mut s = HydroSums { v_sig_max: a.c_s, ..Default::default() };
    for_each_chunk(nb, &PADDING, |chunk, count| PairTerms::new::<K>(a, chunk, count, prm).add_to(&mut s, count, prm));
    s
}

/// The terms of `LANES` pairs of one particle, computed lane by lane without branches.
struct PairTerms {
    /// Not the particle itself.
    valid: [bool; LANES],
    /// `max(c_a, c_b) - β min(v_ab·r̂, 0)`.
    v_sig: [f64; LANES],
    /// The acceleration terms `fm r̂`.
    acc: [Vec3; LANES],
    /// `m_b du`.
    du: [f64; LANES],
}

impl PairTerms {
    fn new<K: Kernel>(a: &HydroView, chunk: &[&HydroView; LANES], count: usize, prm: &HydroParams) -> Self {
        // the neighbours' fields, lane by lane (a far massless point past `count`)
        let mut b = [[0.0; 15]; LANES];
        for (l, row) in b.iter_mut().enumerate() {
            let v = if l < count { chunk[l] } else { &PADDING };
            *row = [
                v.x[0],
                v.x[1],
                v.x[2],
                v.v[0],
                v.v[1],
                v.v[2],
                v.m,
                v.h,
                v.h_inv,
                v.rho,
                v.p,
                v.c_s,
                v.u,
                v.p_term + v.soft_term,
                v.omega_rho_inv,
            ];
        }
        let mut out =
            PairTerms { valid: [false; LANES], v_sig: [0.0; LANES], acc: [[0.0; 3]; LANES], du: [0.0; LANES] };
        let grad_a = K::C_NORM * a.h_inv.powi(4);
        for l in 0..LANES {
            let [bx, by, bz, bvx, bvy, bvz, bm, bh, bh_inv, brho, bp, bc, bu, b_force_term, b_omega_rho_inv] = b[l];
            let dx = [a.x[0] - bx, a.x[1] - by, a.x[2] - bz];
            let r2 = dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2];
            out.valid[l] = r2 != 0.0;
            let r = r2.sqrt();
            let r_inv = 1.0 / r;
            let rhat = [dx[0] * r_inv, dx[1] * r_inv, dx[2] * r_inv];
            // F_ab(h_a), F_ab(h_b): zero outside each kernel's support (truncated-power kernels)
            let f_a = grad_a * K::df(r * a.h_inv);
            let f_b = K::C_NORM * bh_inv.powi(4) * K::df(r * bh_inv);
            let dv = [a.v[0] - bvx, a.v[1] - bvy, a.v[2] - bvz];
            let proj = dv[0] * rhat[0] + dv[1] * rhat[1] + dv[2] * rhat[2];
            // v_ab·r̂_ab for approaching pairs, 0 for receding ones: the viscosity terms vanish
            // for receding pairs without a branch
            let proj_in = proj.min(0.0);
            out.v_sig[l] = a.c_s.max(bc) - prm.beta * proj_in;
            // with disc viscosity the linear term acts on receding pairs too
            let proj_in = if prm.all_pairs { proj } else { proj_in };
            // pressure (+ signal-velocity viscosity) terms: eq. in the module doc
            let (mut term_a, mut term_b) = ((a.p_term + a.soft_term) * f_a, b_force_term * f_b);
            let mut du = a.p_term * f_a * proj;
            match prm.viscosity {
                Viscosity::SignalVelocity => {
                    // q^a_ab / (Ω_a ρ_a²) = -½ v_sig,a (v_ab·r̂_ab) / (Ω_a ρ_a)
                    let vsig_a = prm.alpha * a.c_s - prm.beta * proj_in.min(0.0);
                    let vsig_b = prm.alpha * bc - prm.beta * proj_in.min(0.0);
                    let qa_term = -0.5 * vsig_a * proj_in * a.omega_rho_inv * f_a;
                    term_a += qa_term;
                    term_b += -0.5 * vsig_b * proj_in * b_omega_rho_inv * f_b;
                    du += qa_term * proj;
                }
                Viscosity::MonaghanGingold => {
                    let h_bar = 0.5 * (a.h + bh);
                    let mu = h_bar * proj_in * r / (r2 + ETA2 * h_bar * h_bar);
                    let c_bar = 0.5 * (a.c_s + bc);
                    let rho_bar = 0.5 * (a.rho + brho);
                    let pi_ab = (-prm.alpha * c_bar * mu + prm.beta * mu * mu) / rho_bar;
                    let f_bar = 0.5 * (f_a + f_b);
                    term_a += 0.5 * pi_ab * f_bar;
                    term_b += 0.5 * pi_ab * f_bar;
                    du += 0.5 * pi_ab * f_bar * proj;
                }
            }
            let fm = -bm * (term_a + term_b);
            out.acc[l] = [fm * rhat[0], fm * rhat[1], fm * rhat[2]];
            if prm.alpha_u > 0.0 {
                let v_sig_u = ((a.p - bp).abs() / (0.5 * (a.rho + brho))).sqrt();
                du += prm.alpha_u * v_sig_u * (a.u - bu) * 0.5 * (f_a * a.omega_rho_inv + f_b * b_omega_rho_inv);
            }
            out.du[l] = bm * du;
        }
        out
    }

    /// Add the first `count` terms to `s`, in neighbour order.
    #[inline]
    fn add_to(&self, s: &mut HydroSums, count: usize, prm: &HydroParams) {
        for l in 0..count {
            if !self.valid[l] {
                continue; // self
            }
            s.v_sig_max = s.v_sig_max.max(self.v_sig[l]);
            for d in 0..3 {
                s.a[d] += self.acc[l][d];
            }
            if prm.evolve_u {
                s.du_dt += self.du[l];
            }
        }
    }
}

/// A massless point far away, for the lanes past a chunk's last neighbour.
const PADDING: HydroView = HydroView {
    x: [crate::lanes::FAR; 3],
    v: [0.0; 3],
    m: 0.0,
    h: 1.0,
    rho: 1.0,
    omega: 1.0,
    p: 0.0,
    c_s: 0.0,
    u: 0.0,
    h_inv: 1.0,
    p_term: 0.0,
    omega_rho_inv: 1.0,
    soft_term: 0.0,
};

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::Cubic;

    fn view(x: Vec3, v: Vec3, h: f64, rho: f64, p: f64, u: f64) -> HydroView {
        HydroView::new(x, v, 0.3, h, rho, 0.97, p, (p / rho).sqrt(), u)
    }

    /// The pair force on a from b equals minus the force on b from a (m_a a_a = -m_b a_b), and
    /// the energy exchanged balances the work done (total energy conserved pairwise).
    #[test]
    fn pair_terms_are_antisymmetric() {
        for visc in [Viscosity::SignalVelocity, Viscosity::MonaghanGingold] {
            let prm =
                HydroParams { viscosity: visc, alpha: 1.0, beta: 2.0, alpha_u: 1.0, evolve_u: true, all_pairs: false };
            let a = view([0.1, 0.2, -0.1], [1.0, 0.0, 0.5], 0.8, 1.2, 1.0, 1.25);
            let b = view([0.5, -0.3, 0.4], [-0.5, 0.2, -0.1], 1.1, 0.9, 0.5, 0.83);
            let sa = force_sums::<Cubic>(&a, &[b], &prm);
            let sb = force_sums::<Cubic>(&b, &[a], &prm);
            for d in 0..3 {
                assert!((a.m * sa.a[d] + b.m * sb.a[d]).abs() < 1e-15, "{visc:?} momentum");
            }
            let de = a.m * (crate::vec3::dot(a.v, sa.a) + sa.du_dt) + b.m * (crate::vec3::dot(b.v, sb.a) + sb.du_dt);
            assert!(de.abs() < 1e-14, "{visc:?} energy {de}");
            // approaching pair: viscosity heats both
            assert!(sa.du_dt.is_finite() && sa.v_sig_max > a.c_s);
        }
    }
}
