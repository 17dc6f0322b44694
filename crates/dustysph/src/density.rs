//! Density by summation and the h–ρ relation, with grad-h terms.
//!
//! Equations (PHYSICS.md §1.2–§1.3; Springel & Hernquist 2002, MNRAS 333, 649; Monaghan 2002;
//! Price 2012, JCP 231, 759, eqs. 10–12, 27–29):
//!
//! * `ρ_a = Σ_b m_b W(r_ab, h_a)` over same-phase neighbours, self included;
//! * `h_a = h_fact (m_a/ρ_a)^(1/3)`, solved together with the sum by Newton–Raphson on
//!   `g(h) = m_a (h_fact/h)^3 - ρ_sum(h)`, each step clamped to [0.8 h, 1.2 h], converged when
//!   `|Δh|/h < tolh` (Phantom `dens.F90`), with a bisection fall-back when Newton–Raphson does
//!   not converge or `g' >= 0`;
//! * `Ω_a = 1 + h_a/(3 ρ_a) Σ_b m_b ∂W_ab(h_a)/∂h_a`.
//!
//! The stored ρ and Ω are the sums at the stored h, so they are mutually consistent.

use crate::kernel::Kernel;
use crate::lanes::{Neighbours, LANES};
use crate::vec3::Vec3;

/// Result of the h–ρ solve for one particle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DensityResult {
    /// Smoothing length \[length\].
    pub h: f64,
    /// Density [mass/length^3].
    pub rho: f64,
    /// Grad-h term Ω (dimensionless).
    pub omega: f64,
    /// Number of neighbours inside the support, self included.
    pub neighbours: u32,
}

/// Why the h–ρ solve stopped without a result.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DensityError {
    /// The solution needs h above `h_limit` (the search radius): search again with at least this h.
    NeedsLargerSearch(f64),
}

/// Density sum, its h-derivative and the neighbour count at smoothing length `h`, over the
/// neighbours `nb` (struct of arrays, padded with massless far points that add exactly 0).
///
/// One running sum in neighbour order, not `crate::lanes`' partial sums: the lanes' order
/// changes ρ by round-off, and `tests/dustsettle.rs`'s one-orbit height of 1152 grains moves by
/// about 0.01 H with it (0.621 / 0.612 / 0.606 H for 1 / 8 / 4 lanes), against a bound with
/// 0.008 H to spare; the lanes would gain about 4% of the disc benchmark. The terms themselves
/// (the square root and the kernel) are computed `LANES` at a time, which the compiler
/// vectorises, and then added in neighbour order: the same operations in the same order as one
/// loop, so the same bits, at a third of the cost.
#[inline]
pub fn density_sums<K: Kernel>(xa: Vec3, h: f64, nb: &Neighbours) -> (f64, f64, u32) {
    let h_inv = 1.0 / h;
    let r2_max = (K::SUPPORT * h) * (K::SUPPORT * h);
    let (mut w_sum, mut dwdh_sum, mut n) = (0.0, 0.0, 0u32);
    // branch-free: the kernels vanish outside their support
    let term = |x: f64, y: f64, z: f64, mb: f64| {
        let dx = [xa[0] - x, xa[1] - y, xa[2] - z];
        let r2 = dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2];
        let q = r2.sqrt() * h_inv;
        let (f, df) = (K::f(q), K::df(q));
        (mb * f, mb * (3.0 * f + q * df), u32::from(r2 < r2_max))
    };
    let len = nb.x.len();
    let full = len - len % LANES;
    for base in (0..full).step_by(LANES) {
        let r = base..base + LANES;
        let (x, y, z, m) = (&nb.x[r.clone()], &nb.y[r.clone()], &nb.z[r.clone()], &nb.m[r]);
        let (mut w, mut dw, mut inside) = ([0.0; LANES], [0.0; LANES], [0u32; LANES]);
        for l in 0..LANES {
            (w[l], dw[l], inside[l]) = term(x[l], y[l], z[l], m[l]);
        }
        for l in 0..LANES {
            w_sum += w[l];
            dwdh_sum -= dw[l];
            n += inside[l];
        }
    }
    for j in full..len {
        let (w, dw, inside) = term(nb.x[j], nb.y[j], nb.z[j], nb.m[j]);
        w_sum += w;
        dwdh_sum -= dw;
        n += inside;
    }
    let h3_inv = h_inv * h_inv * h_inv;
    (K::C_NORM * h3_inv * w_sum, K::C_NORM * h3_inv * h_inv * dwdh_sum, n)
}

/// Density from the h–ρ relation `ρ(h) = m (h_fact/h)^3`.
#[inline]
pub fn rho_from_h(m: f64, h: f64, hfact: f64) -> f64 {
    m * (hfact / h).powi(3)
}

/// Solve the h–ρ relation for particle a (position `xa`, mass `ma`) over candidate neighbours
/// `nb`, which must include every particle within `SUPPORT * h_limit` of `xa`.
pub fn solve_h<K: Kernel>(
    xa: Vec3,
    ma: f64,
    h_guess: f64,
    hfact: f64,
    tolh: f64,
    h_limit: f64,
    nb: &Neighbours,
) -> Result<DensityResult, DensityError> {
    let result = |h: f64, rho: f64, drho_dh: f64, n: u32| DensityResult {
        h,
        rho,
        omega: 1.0 + h * drho_dh / (3.0 * rho),
        neighbours: n,
    };
    let mut h = h_guess.min(h_limit);
    for _ in 0..30 {
        let (rho, drho_dh, n) = density_sums::<K>(xa, h, nb);
        let rho_h = rho_from_h(ma, h, hfact);
        let g = rho_h - rho;
        let dg = -3.0 * rho_h / h - drho_dh;
        if dg >= 0.0 {
            break;
        }
        let h_new = (h - g / dg).clamp(0.8 * h, 1.2 * h);
        if ((h_new - h) / h).abs() < tolh {
            let res = result(h, rho, drho_dh, n);
            if res.omega > 0.0 {
                return Ok(res);
            }
            break;
        }
        if h_new > h_limit {
            return Err(DensityError::NeedsLargerSearch(h_new));
        }
        h = h_new;
    }
    bisect_h::<K>(xa, ma, hfact, tolh, h_limit, nb)
}

/// Density and Ω at a given h (no h–ρ solve): for boundary particles whose h would exceed the
/// search limit (the far edge of an inflow reservoir, with half a kernel of neighbours).
pub fn density_at_h<K: Kernel>(xa: Vec3, h: f64, nb: &Neighbours) -> DensityResult {
    let (rho, drho_dh, n) = density_sums::<K>(xa, h, nb);
    DensityResult { h, rho, omega: 1.0 + h * drho_dh / (3.0 * rho), neighbours: n }
}

/// Bisection on `g(h)` in `(0, h_limit]`: g > 0 at small h (only the self term remains, and
/// `C_norm f(0) < h_fact^3` for every kernel), so a sign change exists once `g(h_limit) < 0`.
fn bisect_h<K: Kernel>(
    xa: Vec3,
    ma: f64,
    hfact: f64,
    tolh: f64,
    h_limit: f64,
    nb: &Neighbours,
) -> Result<DensityResult, DensityError> {
    let g = |h: f64| rho_from_h(ma, h, hfact) - density_sums::<K>(xa, h, nb).0;
    if g(h_limit) > 0.0 {
        return Err(DensityError::NeedsLargerSearch(1.5 * h_limit));
    }
    let (mut lo, mut hi) = (h_limit * 1e-3, h_limit);
    while g(lo) <= 0.0 {
        lo *= 1e-3;
    }
    while (hi - lo) > 0.1 * tolh * hi {
        let mid = 0.5 * (lo + hi);
        if g(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(density_at_h::<K>(xa, hi, nb))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::*;

    /// Neighbours of the centre of a cubic lattice of spacing 1 and mass 1.
    fn lattice(n: i32) -> Neighbours {
        let mut pos = Vec::new();
        for i in -n..=n {
            for j in -n..=n {
                for k in -n..=n {
                    pos.push([i as f64, j as f64, k as f64]);
                }
            }
        }
        let m = vec![1.0; pos.len()];
        Neighbours::from_points(&pos, &m)
    }

    fn lattice_density<K: Kernel>(tol: f64, omega_tol: f64) {
        let nb = lattice(6);
        let hfact = K::DEFAULT_HFACT;
        let res = solve_h::<K>([0.0; 3], 1.0, 0.7 * hfact, hfact, 1e-6, 5.0, &nb).unwrap();
        // exact lattice density m/dx^3 = 1 and h = h_fact dx
        assert!((res.rho - 1.0).abs() < tol, "{}: rho = {}", K::NAME, res.rho);
        assert!((res.h / hfact - 1.0).abs() < tol, "{}: h = {}", K::NAME, res.h);
        // h–rho relation holds at the stored values
        assert!((rho_from_h(1.0, res.h, hfact) / res.rho - 1.0).abs() < 1e-5);
        assert!((res.omega - 1.0).abs() < omega_tol, "{}: omega = {}", K::NAME, res.omega);
    }

    #[test]
    fn uniform_lattice_density_all_kernels() {
        // Tolerances: measured errors x2. Measured rho - 1 / Omega - 1 on the cubic lattice:
        // M4 8.3e-4 / -1.9e-2, M5 -8.0e-4 / 6.2e-4, M6 -2.0e-5 / 1.0e-3, C2 9.8e-3 / -3.1e-2,
        // C4 2.9e-3 / -9.7e-3, C6 2.0e-3 / -6.2e-3 (Wendland kernels over-estimate density on
        // lattices, Dehnen & Aly 2012 sec. 2.4). A wrong factor 2 or pi in C_norm is off by >50%.
        lattice_density::<Cubic>(2e-3, 0.04);
        lattice_density::<Quartic>(2e-3, 2e-3);
        lattice_density::<Quintic>(1e-4, 3e-3);
        lattice_density::<WendlandC2>(2e-2, 0.062);
        lattice_density::<WendlandC4>(6e-3, 0.02);
        lattice_density::<WendlandC6>(4e-3, 0.013);
    }

    #[test]
    fn omega_matches_finite_difference() {
        let nb = lattice(5);
        let xa = [0.13, -0.21, 0.07];
        let h = 1.3;
        let (rho, drho, _) = density_sums::<Cubic>(xa, h, &nb);
        let fd = (density_sums::<Cubic>(xa, h + 1e-6, &nb).0 - density_sums::<Cubic>(xa, h - 1e-6, &nb).0) / 2e-6;
        assert!((drho - fd).abs() < 1e-6 * rho.abs().max(1.0));
    }

    #[test]
    fn asks_for_larger_search_when_needed() {
        let nb = lattice(6);
        let r = solve_h::<Cubic>([0.0; 3], 1.0, 0.5, 1.2, 1e-4, 0.9, &nb);
        assert!(matches!(r, Err(DensityError::NeedsLargerSearch(h)) if h > 0.9));
    }

    #[test]
    fn bisection_fallback_converges() {
        let nb = lattice(6);
        let r = bisect_h::<Cubic>([0.0; 3], 1.0, 1.2, 1e-6, 3.0, &nb).unwrap();
        assert!((r.h / 1.2 - 1.0).abs() < 5e-3);
    }
}
