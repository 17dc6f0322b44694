//! The exact exponential drag step for several dust species: the analytic scheme of
//! Lorén-Aguilar & Bate (2014; PHYSICS.md §4.2) relaxes each gas–dust pair as if it were alone,
//! which is exact for one species in a uniform mixture but not when the gas is pulled by several
//! species at once (the gas's coupling to the others is missing from each pair's rate). Here the
//! whole linear drag system is relaxed exactly instead.
//!
//! With `G = M⁻¹L` the pairwise drag operator of [`super::implicit`] (t_s frozen at the start of
//! the step), `f` the non-drag accelerations and `R` the reconstruction's constant part, the
//! velocities obey `v' = -G v + f + R`, whose exact solution over Δt gives the drag impulse
//!
//! ```text
//! Δv_drag = v(Δt) - v0 - Δt f = Δt R - Δt G u,    u = φ1(-ΔtG) v0 + Δt φ2(-ΔtG) (f + R),
//! φ1(z) = (e^z - 1)/z,   φ2(z) = (e^z - 1 - z)/z²
//! ```
//!
//! (the same `Δa` coupling as the pair scheme, for the coupled system). `G u` is applied with the
//! pair lists, so the impulse is a sum of equal and opposite central pair impulses: momentum
//! and angular momentum are exact whatever the accuracy of `u`. The `φ` products are Lanczos
//! (Krylov) approximations in the mass-weighted inner product, where `G` is self-adjoint and
//! positive semi-definite (Hochbruck & Lubich 1997): the tridiagonal `T_m` is diagonalised by
//! Jacobi rotations and `φ(-Δt T_m) e1` evaluated on its eigenvalues; the iteration stops when
//! the coefficients change by less than [`KRYLOV_TOL`]. The basis is not stored: a second
//! Lanczos pass regenerates it to assemble `u` (two operator products per iteration instead of
//! `m` stored fields). The gas is heated by each pair's share of the kinetic energy removed
//! (`Δt c w_u w̄`, as in the implicit scheme), so kinetic + thermal energy is conserved.

use super::implicit::{axpy, Operator};
use super::{EngineError, Field, Simulation};

/// Relative change of the Krylov coefficients below which the Lanczos iteration stops.
pub const KRYLOV_TOL: f64 = 1e-12;
/// Most Lanczos iterations.
pub const KRYLOV_MAX_ITER: usize = 400;

/// `φ1(z) = (e^z - 1)/z` for z ≤ 0.
pub fn phi1(z: f64) -> f64 {
    if z.abs() < 1e-8 {
        1.0 + 0.5 * z
    } else {
        z.exp_m1() / z
    }
}

/// `φ2(z) = (e^z - 1 - z)/z²` for z ≤ 0 (series near 0).
pub fn phi2(z: f64) -> f64 {
    if z.abs() < 1e-3 {
        0.5 + z * (1.0 / 6.0 + z * (1.0 / 24.0 + z / 120.0))
    } else {
        (z.exp_m1() - z) / (z * z)
    }
}

/// Eigenvalues and eigenvectors (columns of the returned row-major matrix) of a symmetric
/// tridiagonal matrix with diagonal `alpha` and off-diagonal `beta`, by cyclic Jacobi rotations.
fn tridiagonal_eigen(alpha: &[f64], beta: &[f64]) -> (Vec<f64>, Vec<Vec<f64>>) {
    let m = alpha.len();
    let mut a = vec![vec![0.0; m]; m];
    for i in 0..m {
        a[i][i] = alpha[i];
        if i + 1 < m {
            a[i][i + 1] = beta[i];
            a[i + 1][i] = beta[i];
        }
    }
    let mut v: Vec<Vec<f64>> = (0..m).map(|i| (0..m).map(|j| if i == j { 1.0 } else { 0.0 }).collect()).collect();
    let norm: f64 = alpha.iter().chain(beta).map(|x| x * x).sum::<f64>().sqrt().max(1e-300);
    for _sweep in 0..100 {
        let off: f64 = (0..m)
            .flat_map(|i| (0..m).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i][j] * a[i][j])
            .sum();
        if off.sqrt() <= 1e-15 * norm {
            break;
        }
        for p in 0..m {
            for q in p + 1..m {
                if a[p][q].abs() <= 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..m {
                    let (akp, akq) = (a[k][p], a[k][q]);
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for k in 0..m {
                    let (apk, aqk) = (a[p][k], a[q][k]);
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for row in v.iter_mut() {
                    let (vp, vq) = (row[p], row[q]);
                    row[p] = c * vp - s * vq;
                    row[q] = s * vp + c * vq;
                }
            }
        }
    }
    ((0..m).map(|i| a[i][i]).collect(), v)
}

/// `f(T) e1` for the tridiagonal `T = (alpha, beta)`.
fn function_times_e1(alpha: &[f64], beta: &[f64], f: impl Fn(f64) -> f64) -> Vec<f64> {
    let (lambda, v) = tridiagonal_eigen(alpha, beta);
    let m = alpha.len();
    (0..m).map(|i| (0..m).map(|k| v[i][k] * f(lambda[k]) * v[0][k]).sum()).collect()
}

impl Simulation {
    /// `y ↦ G y = -a_drag(y)`.
    fn apply_g(&self, op: &Operator, y: &Field) -> Field {
        let zero: Field = y.iter().map(|v| vec![[0.0; 3]; v.len()]).collect();
        axpy(&zero, -1.0, &self.apply_operator(op, y))
    }

    /// One Lanczos run from `b`: the tridiagonal coefficients, then (second pass) `φ(-Δt G) b`.
    fn krylov_phi(&self, op: &Operator, b: &Field, dt: f64, phi: fn(f64) -> f64) -> Result<Field, EngineError> {
        let zero: Field = b.iter().map(|v| vec![[0.0; 3]; v.len()]).collect();
        let b_norm = self.dot(op, b, b).sqrt();
        if b_norm == 0.0 {
            return Ok(zero);
        }
        let f = |lambda: f64| phi(-dt * lambda.max(0.0));
        // pass 1: coefficients until f(T_m) e1 settles
        let (mut alpha, mut beta): (Vec<f64>, Vec<f64>) = (Vec::new(), Vec::new());
        let mut q_prev = zero.clone();
        let mut q = axpy(&zero, 1.0 / b_norm, b);
        let mut coef_prev: Vec<f64> = Vec::new();
        let mut converged = false;
        for it in 0..KRYLOV_MAX_ITER {
            let w = self.apply_g(op, &q);
            let a = self.dot(op, &q, &w);
            let mut w = axpy(&w, -a, &q);
            if let Some(&b_last) = beta.last() {
                w = axpy(&w, -b_last, &q_prev);
            }
            alpha.push(a);
            let b_next = self.dot(op, &w, &w).sqrt();
            let coef = function_times_e1(&alpha, &beta, f);
            let size = coef.iter().map(|c| c * c).sum::<f64>().sqrt();
            let change = coef
                .iter()
                .enumerate()
                .map(|(i, c)| (c - coef_prev.get(i).copied().unwrap_or(0.0)).powi(2))
                .sum::<f64>()
                .sqrt();
            let invariant = b_next <= 1e-14 * a.abs().max(1e-300) * (it + 1) as f64;
            if invariant || (it > 0 && change <= KRYLOV_TOL * size) {
                converged = true;
                break;
            }
            coef_prev = coef;
            beta.push(b_next);
            q_prev = std::mem::replace(&mut q, axpy(&zero, 1.0 / b_next, &w));
        }
        if !converged {
            return Err(EngineError::Setup(format!(
                "the exponential drag step did not converge in {KRYLOV_MAX_ITER} Lanczos iterations; use dust.integration = \"implicit\""
            )));
        }
        let beta = &beta[..alpha.len() - 1];
        let coef = function_times_e1(&alpha, beta, f);
        // pass 2: regenerate the basis and assemble b_norm Σ coef_i q_i
        let mut q_prev = zero.clone();
        let mut q = axpy(&zero, 1.0 / b_norm, b);
        let mut u = axpy(&zero, coef[0], &q);
        for i in 0..alpha.len() - 1 {
            let w = self.apply_g(op, &q);
            let mut w = axpy(&w, -alpha[i], &q);
            if i > 0 {
                w = axpy(&w, -beta[i - 1], &q_prev);
            }
            q_prev = std::mem::replace(&mut q, axpy(&zero, 1.0 / beta[i], &w));
            u = axpy(&u, coef[i + 1], &q);
        }
        Ok(axpy(&zero, b_norm, &u))
    }

    /// The exact exponential drag step of length `dt` (module doc), applied to every phase,
    /// with heating.
    pub(super) fn exponential_drag(&mut self, dt: f64) -> Result<(), EngineError> {
        let v0 = self.velocity_field();
        let op = self.operator(&v0);
        let accel: Field =
            std::iter::once(self.particles.a.clone()).chain(self.dust.iter().map(|d| d.particles.a.clone())).collect();
        let recon = self.drag.reconstruct.then(|| self.reconstruction_field(&op));
        let forcing = match &recon {
            Some(r) => axpy(&accel, 1.0, r),
            None => accel,
        };
        let u = axpy(&self.krylov_phi(&op, &v0, dt, phi1)?, dt, &self.krylov_phi(&op, &forcing, dt, phi2)?);
        let mut v_new = axpy(&v0, dt, &self.apply_operator(&op, &u));
        if let Some(r) = &recon {
            v_new = axpy(&v_new, dt, r);
        }
        self.finish_operator_drag(dt, &u, &v0, &v0, v_new);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phi_functions() {
        for z in [-1e-9, -1e-4, -0.01, -1.0, -30.0, -1e4] {
            let e = f64::exp(z);
            // direct formulas where they do not cancel, Taylor series where they would
            let (r1, r2) = if z.abs() >= 1e-2 {
                ((e - 1.0) / z, (e - 1.0 - z) / (z * z))
            } else {
                (1.0 + z / 2.0 + z * z / 6.0, 0.5 + z / 6.0 + z * z / 24.0)
            };
            assert!((phi1(z) - r1).abs() < 1e-12 * r1, "{z}: {} vs {r1}", phi1(z));
            assert!((phi2(z) - r2).abs() < 1e-9 * r2, "{z}: {} vs {r2}", phi2(z));
        }
        assert_eq!(phi1(0.0), 1.0);
        assert_eq!(phi2(0.0), 0.5);
    }

    /// The Jacobi diagonalisation reproduces `exp(T) e1` of a small tridiagonal matrix against
    /// its Taylor series.
    #[test]
    fn tridiagonal_function() {
        let (alpha, beta) = ([2.0, 1.0, 3.0, 0.5], [0.7, -0.4, 1.1]);
        let got = function_times_e1(&alpha, &beta, |x| (-0.3 * x).exp());
        // Taylor series of exp(-0.3 T) e1
        let mul = |x: &[f64]| -> Vec<f64> {
            (0..4)
                .map(|i| {
                    let mut s = alpha[i] * x[i];
                    if i > 0 {
                        s += beta[i - 1] * x[i - 1];
                    }
                    if i < 3 {
                        s += beta[i] * x[i + 1];
                    }
                    -0.3 * s
                })
                .collect()
        };
        let (mut term, mut sum) = (vec![1.0, 0.0, 0.0, 0.0], vec![1.0, 0.0, 0.0, 0.0]);
        for k in 1..40 {
            term = mul(&term).iter().map(|t| t / k as f64).collect();
            for i in 0..4 {
                sum[i] += term[i];
            }
        }
        for i in 0..4 {
            assert!((got[i] - sum[i]).abs() < 1e-12, "{i}: {} vs {}", got[i], sum[i]);
        }
    }
}
