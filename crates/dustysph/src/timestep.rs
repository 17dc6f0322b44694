//! Time-step criteria (PHYSICS.md §1.6; Monaghan 1997; Phantom `timestep.f90`).
//!
//! * Courant: `Δt_C = C_cour h_a / (max(v_sig,max, c_s,a) · max(α, 1))` with
//!   `v_sig,max = max_b (max(c_s,a, c_s,b) + β max(-v_ab·r̂_ab, 0))`;
//! * force: `Δt_f = C_force sqrt(h_a / |a_a|)`.
//!
//! These give one particle's limit; the integrator takes the minimum (global step now, the bin
//! of a block step later).

use crate::vec3::{norm, Vec3};

/// Courant limit \[time\].
#[inline]
pub fn courant_dt(h: f64, c_s: f64, v_sig_max: f64, alpha: f64, c_cour: f64) -> f64 {
    let v = v_sig_max.max(c_s) * alpha.max(1.0);
    if v > 0.0 {
        c_cour * h / v
    } else {
        f64::INFINITY
    }
}

/// Force limit \[time\].
#[inline]
pub fn force_dt(h: f64, a: Vec3, c_force: f64) -> f64 {
    let an = norm(a);
    if an > 0.0 {
        c_force * (h / an).sqrt()
    } else {
        f64::INFINITY
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn criteria() {
        assert!((courant_dt(0.1, 2.0, 1.0, 1.0, 0.3) - 0.015).abs() < 1e-15);
        assert!((force_dt(0.1, [0.0, 3.0, 4.0], 0.25) - 0.25 * (0.02f64).sqrt()).abs() < 1e-15);
        assert_eq!(force_dt(0.1, [0.0; 3], 0.25), f64::INFINITY);
    }
}
