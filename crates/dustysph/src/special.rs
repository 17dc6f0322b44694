//! Special functions and numerics the setups and tests need: the error function, the inverse
//! of the normal distribution function, and a fourth-order Runge–Kutta step for the
//! single-grain reference trajectories.

use std::f64::consts::PI;

/// `erf(x)`: the Taylor series below |x| = 3 (200 terms, double precision there) and the
/// asymptotic expansion of `erfc` above (Abramowitz & Stegun 7.1.5 and 7.1.23).
pub fn erf(x: f64) -> f64 {
    if x.abs() < 3.0 {
        let mut sum = x;
        let mut term = x;
        for n in 1..200 {
            term *= -x * x / n as f64;
            sum += term / (2 * n + 1) as f64;
        }
        2.0 / PI.sqrt() * sum
    } else {
        let mut t = 1.0;
        let mut sum = 1.0;
        for n in 1..10 {
            t *= -((2 * n - 1) as f64) / (2.0 * x * x);
            sum += t;
        }
        x.signum() * (1.0 - (-x * x).exp() / (x.abs() * PI.sqrt()) * sum)
    }
}

/// Inverse of the standard normal CDF (Acklam's rational approximation, |error| < 1.2e-9).
pub fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.38357751867269e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] =
        [-5.447609879822406e1, 1.615858368580409e2, -1.556989798598866e2, 6.680131188771972e1, -1.328068155288572e1];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [7.784695709041462e-3, 3.224671290700398e-1, 2.445134137142996, 3.754408661907416];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// `erf⁻¹(x)` for |x| < 1.
pub fn erf_inv(x: f64) -> f64 {
    normal_quantile(0.5 * (x + 1.0)) / std::f64::consts::SQRT_2
}

/// Integrate `y'' = f(y, y')` (as `rhs(y, v) = (v, a)`) from `(y0, v0)` over time `t` in `n`
/// classical Runge–Kutta steps; returns `(y, v)` at the end (the single-grain settling
/// references of the dust tests).
pub fn rk4(rhs: impl Fn(f64, f64) -> (f64, f64), y0: f64, v0: f64, t: f64, n: usize) -> (f64, f64) {
    let dt = t / n.max(1) as f64;
    let (mut y, mut v) = (y0, v0);
    for _ in 0..n.max(1) {
        let (k1y, k1v) = rhs(y, v);
        let (k2y, k2v) = rhs(y + 0.5 * dt * k1y, v + 0.5 * dt * k1v);
        let (k3y, k3v) = rhs(y + 0.5 * dt * k2y, v + 0.5 * dt * k2v);
        let (k4y, k4v) = rhs(y + dt * k3y, v + dt * k3v);
        y += dt / 6.0 * (k1y + 2.0 * k2y + 2.0 * k3y + k4y);
        v += dt / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
    }
    (y, v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn erf_and_quantile() {
        assert!((erf(1.0) - 0.8427007929497149).abs() < 1e-15);
        assert!((erf(3.5) - 0.9999992569016276).abs() < 1e-11); // asymptotic series: ~5e-12
        assert!((erf(-0.5) + 0.5204998778130465).abs() < 1e-15);
        for (p, z) in [(0.5, 0.0), (0.8413447460685429, 1.0), (0.022750131948179195, -2.0), (0.9986501019683699, 3.0)] {
            assert!((normal_quantile(p) - z).abs() < 1e-8, "{p}");
        }
        assert!((erf(erf_inv(0.7)) - 0.7).abs() < 1e-8);
    }

    #[test]
    fn rk4_integrates_the_harmonic_oscillator() {
        // y'' = -y from (1, 0): y(t) = cos t; the error falls 16-fold when the step halves
        let err = |n| (rk4(|y, v| (v, -y), 1.0, 0.0, 10.0, n).0 - 10f64.cos()).abs();
        let (coarse, fine) = (err(500), err(1000));
        assert!(fine < 2e-9 && (coarse / fine - 16.0).abs() < 1.0, "{coarse} {fine}");
    }
}
