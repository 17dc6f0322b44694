//! Exact solution of the Riemann problem for an ideal gas (Toro 2009, *Riemann Solvers and
//! Numerical Methods for Fluid Dynamics*, 3rd ed., ch. 4): the reference for the Sod test
//! (PHYSICS.md §8.6).
//!
//! The star-region pressure solves `f_L(p) + f_R(p) + (v_R - v_L) = 0` (Toro eq. 4.5) with
//! `f_K = (p - P_K) sqrt(A_K / (p + B_K))` for a shock (`A_K = 2/((γ+1) ρ_K)`,
//! `B_K = (γ-1) P_K/(γ+1)`) and `f_K = (2 c_K/(γ-1)) [(p/P_K)^((γ-1)/(2γ)) - 1]` for a
//! rarefaction; `v* = (v_L + v_R)/2 + (f_R - f_L)/2`. The solution is sampled in `ξ = x/t`
//! (Toro §4.5).

/// One side of the initial discontinuity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct State {
    /// Density.
    pub rho: f64,
    /// Velocity along the tube.
    pub v: f64,
    /// Pressure.
    pub p: f64,
}

/// The solved Riemann problem.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Riemann {
    /// Left state.
    pub left: State,
    /// Right state.
    pub right: State,
    /// Adiabatic index.
    pub gamma: f64,
    /// Star-region pressure.
    pub p_star: f64,
    /// Star-region velocity.
    pub v_star: f64,
}

impl Riemann {
    /// Solve for the star region by Newton–Raphson on the pressure function.
    pub fn solve(left: State, right: State, gamma: f64) -> Riemann {
        let f = |p: f64, s: &State| -> (f64, f64) {
            let c = (gamma * s.p / s.rho).sqrt();
            if p > s.p {
                let a = 2.0 / ((gamma + 1.0) * s.rho);
                let b = (gamma - 1.0) / (gamma + 1.0) * s.p;
                let sq = (a / (p + b)).sqrt();
                ((p - s.p) * sq, sq * (1.0 - 0.5 * (p - s.p) / (b + p)))
            } else {
                let e = (gamma - 1.0) / (2.0 * gamma);
                (
                    2.0 * c / (gamma - 1.0) * ((p / s.p).powf(e) - 1.0),
                    (p / s.p).powf(-(gamma + 1.0) / (2.0 * gamma)) / (s.rho * c),
                )
            }
        };
        let mut p = 0.5 * (left.p + right.p);
        for _ in 0..100 {
            let (fl, dl) = f(p, &left);
            let (fr, dr) = f(p, &right);
            let p_new = (p - (fl + fr + right.v - left.v) / (dl + dr)).max(1e-12 * p);
            let done = ((p_new - p) / (p_new + p)).abs() < 1e-15;
            p = p_new;
            if done {
                break;
            }
        }
        let (fl, _) = f(p, &left);
        let (fr, _) = f(p, &right);
        Riemann { left, right, gamma, p_star: p, v_star: 0.5 * (left.v + right.v) + 0.5 * (fr - fl) }
    }

    /// Density, velocity and pressure at similarity coordinate `xi = (x - x_0)/t`.
    pub fn sample(&self, xi: f64) -> State {
        let g = self.gamma;
        let (gp, gm) = (g + 1.0, g - 1.0);
        let star_density = |s: &State| -> f64 {
            let ratio = self.p_star / s.p;
            if ratio > 1.0 {
                s.rho * (ratio + gm / gp) / (gm / gp * ratio + 1.0)
            } else {
                s.rho * ratio.powf(1.0 / g)
            }
        };
        // sign = -1 for the left wave, +1 for the right wave (Toro §4.5 with mirrored formulae)
        let side = |s: &State, sign: f64| -> State {
            let c = (g * s.p / s.rho).sqrt();
            let xi_s = sign * xi;
            let v_s = sign * s.v;
            let v_star_s = sign * self.v_star;
            if self.p_star > s.p {
                let shock = v_s + c * (gp / (2.0 * g) * self.p_star / s.p + gm / (2.0 * g)).sqrt();
                if xi_s > shock {
                    *s
                } else {
                    State { rho: star_density(s), v: self.v_star, p: self.p_star }
                }
            } else {
                let head = v_s + c;
                let c_star = c * (self.p_star / s.p).powf(gm / (2.0 * g));
                let tail = v_star_s + c_star;
                if xi_s > head {
                    *s
                } else if xi_s < tail {
                    State { rho: star_density(s), v: self.v_star, p: self.p_star }
                } else {
                    let cf = 2.0 / gp * (c - gm / 2.0 * (v_s - xi_s));
                    let vf = 2.0 / gp * (-c + gm / 2.0 * v_s + xi_s);
                    let rho = s.rho * (cf / c).powf(2.0 / gm);
                    State { rho, v: sign * vf, p: s.p * (cf / c).powf(2.0 * g / gm) }
                }
            }
        };
        if xi < self.v_star {
            side(&self.left, -1.0)
        } else {
            side(&self.right, 1.0)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sod(gamma: f64) -> Riemann {
        Riemann::solve(State { rho: 1.0, v: 0.0, p: 1.0 }, State { rho: 0.125, v: 0.0, p: 0.1 }, gamma)
    }

    /// Star-region values of PHYSICS.md §8.6 (Toro's Test 1 for γ = 1.4).
    #[test]
    fn sod_star_region() {
        for (gamma, p, v, rl, rr) in
            [(1.4, 0.30313, 0.92745, 0.42632, 0.26557), (5.0 / 3.0, 0.29395, 0.84119, 0.47969, 0.22981)]
        {
            let r = sod(gamma);
            assert!((r.p_star - p).abs() < 1e-5, "p* {}", r.p_star);
            assert!((r.v_star - v).abs() < 1e-5, "v* {}", r.v_star);
            assert!((r.sample(r.v_star - 1e-9).rho - rl).abs() < 1e-5);
            assert!((r.sample(r.v_star + 1e-9).rho - rr).abs() < 1e-5);
        }
    }

    #[test]
    fn sod_wave_positions() {
        let r = sod(1.4);
        assert!((r.sample(1.752).rho - 0.26557).abs() < 1e-4);
        assert_eq!(r.sample(1.7522).rho, 0.125);
        assert_eq!(r.sample(-1.1833).rho, 1.0);
        assert!(r.sample(-1.1831).rho < 1.0);
        let tail = r.sample(-0.0702);
        assert!((tail.rho - 0.42632).abs() < 1e-4 && (tail.v - 0.92745).abs() < 1e-3);
        // rarefaction fan is continuous and monotone
        let mut prev = 1.0;
        for i in 0..100 {
            let xi = -1.18322 + i as f64 * (1.18322 - 0.07027) / 100.0;
            let s = r.sample(xi);
            assert!(s.rho <= prev + 1e-12, "xi {xi}: {} after {prev}", s.rho);
            prev = s.rho;
        }
    }
}
