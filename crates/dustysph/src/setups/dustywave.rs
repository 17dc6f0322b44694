//! DUSTYWAVE (Laibe & Price 2011, MNRAS 418, 1491; 2012a; PHYSICS.md §8.2): a linear sound wave
//! in a dusty gas with constant drag, in a periodic box x ∈ [-0.5, 0.5) thin in y and z.
//!
//! Initial state (one wavelength, k = 2π): `ρ_g = ρ_g0 (1 + A sin kx)`, `ρ_d = ρ_d0 (1 + A sin kx)`,
//! `v_g = v_d = A c_s sin kx`, isothermal sound speed `c_s` (default 1), `ρ_g0 = setup.rho0`,
//! `ρ_d0 = setup.dust_to_gas ρ_g0`, amplitude `A = setup.amplitude`.
//!
//! Exact solution: for the amplitudes `X = (ρ̂_g, v̂_g, ρ̂_d, v̂_d)` of `e^{ikx}`, `dX/dt = M X`,
//!
//! ```text
//! M = [[ 0,            -i k ρ_g0,   0,   0        ],
//!      [ -i k c²/ρ_g0,  -K/ρ_g0,    0,   K/ρ_g0   ],
//!      [ 0,             0,          0,  -i k ρ_d0 ],
//!      [ 0,             K/ρ_d0,     0,  -K/ρ_d0   ]]
//! ```
//!
//! so `X(t) = exp(M t) X(0)` (here by scaling and squaring of a Taylor series) and
//! `f(x, t) = f0 + Im[X(t) e^{ikx}]`. Its eigenvalues `-iω` are the roots of the dispersion
//! relation `ω³ + iK(1/ρ_g0 + 1/ρ_d0)ω² - k²c²ω - ik²c²K/ρ_d0 = 0` (plus ω = 0).

use super::lattice::fill_box;
use super::InitialConditions;
use crate::config::{Config, ConfigError, DragIntegration, EosKind, Lattice, SpeciesConfig};
use crate::domain::Domain;
use crate::drag::DragLaw;
use crate::particles::{NewParticle, Particles};
use std::f64::consts::PI;

/// A complex number (just what the exact solution needs).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct C(pub f64, pub f64);

impl C {
    fn add(self, o: C) -> C {
        C(self.0 + o.0, self.1 + o.1)
    }
    fn mul(self, o: C) -> C {
        C(self.0 * o.0 - self.1 * o.1, self.0 * o.1 + self.1 * o.0)
    }
    fn scale(self, s: f64) -> C {
        C(self.0 * s, self.1 * s)
    }
    fn abs(self) -> f64 {
        self.0.hypot(self.1)
    }
}

type M4 = [[C; 4]; 4];

fn matmul(a: &M4, b: &M4) -> M4 {
    let mut c = [[C::default(); 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            for k in 0..4 {
                c[i][j] = c[i][j].add(a[i][k].mul(b[k][j]));
            }
        }
    }
    c
}

/// `exp(A)` by scaling and squaring with a degree-24 Taylor series.
pub fn expm(a: &M4) -> M4 {
    let norm = a.iter().map(|r| r.iter().map(|x| x.abs()).sum::<f64>()).fold(0.0, f64::max);
    let s = if norm > 0.25 { (norm / 0.25).log2().ceil() as i32 } else { 0 };
    let scaled: M4 = a.map(|r| r.map(|x| x.scale(0.5f64.powi(s))));
    let mut result = [[C::default(); 4]; 4];
    for (i, row) in result.iter_mut().enumerate() {
        row[i] = C(1.0, 0.0);
    }
    let mut term = result;
    for n in 1..=24 {
        term = matmul(&term, &scaled).map(|r| r.map(|x| x.scale(1.0 / n as f64)));
        for i in 0..4 {
            for j in 0..4 {
                result[i][j] = result[i][j].add(term[i][j]);
            }
        }
    }
    for _ in 0..s {
        result = matmul(&result, &result);
    }
    result
}

/// The wave's parameters: (k, c_s, ρ_g0, ρ_d0, K, A).
fn parameters(cfg: &Config) -> (f64, f64, f64, f64, f64, f64) {
    let rho_g = cfg.setup.rho0;
    let rho_d = cfg.setup.rho0 * cfg.setup.dust_to_gas;
    let k = match cfg.dust.drag {
        DragLaw::ConstantTs => rho_g * rho_d / (cfg.dust.t_s * (rho_g + rho_d)),
        DragLaw::Off => 0.0,
        _ => cfg.dust.K,
    };
    (2.0 * PI, cfg.eos.cs0, rho_g, rho_d, k, cfg.setup.amplitude)
}

/// The evolution matrix M of the module doc.
pub fn matrix(kw: f64, c: f64, rho_g: f64, rho_d: f64, k: f64) -> M4 {
    let z = C::default();
    [
        [z, C(0.0, -kw * rho_g), z, z],
        [C(0.0, -kw * c * c / rho_g), C(-k / rho_g, 0.0), z, C(k / rho_g, 0.0)],
        [z, z, z, C(0.0, -kw * rho_d)],
        [z, C(k / rho_d, 0.0), z, C(-k / rho_d, 0.0)],
    ]
}

/// Exact (ρ_g, v_g, ρ_d, v_d) at position x and time t for this config (drag constant K or t_s).
pub fn exact(cfg: &Config, x: f64, t: f64) -> [f64; 4] {
    let (kw, c, rho_g, rho_d, k, amp) = parameters(cfg);
    let m = matrix(kw, c, rho_g, rho_d, k).map(|r| r.map(|v| v.scale(t)));
    let e = expm(&m);
    let x0 = [amp * rho_g, amp * c, amp * rho_d, amp * c];
    let phase = C((kw * x).cos(), (kw * x).sin());
    let mut out = [rho_g, 0.0, rho_d, 0.0];
    for i in 0..4 {
        let mut xi = C::default();
        for (j, &x0j) in x0.iter().enumerate() {
            xi = xi.add(e[i][j].scale(x0j));
        }
        out[i] += xi.mul(phase).1;
    }
    out
}

/// The three non-trivial roots ω of the dispersion relation (Durand–Kerner on the cubic in
/// y = -iω, `y³ + K(1/ρ_d + 1/ρ_g) y² + k²c² y + k²c² K/ρ_d = 0`).
pub fn dispersion_roots(kw: f64, c: f64, rho_g: f64, rho_d: f64, k: f64) -> [C; 3] {
    let (a, b, cc) = (k * (1.0 / rho_d + 1.0 / rho_g), kw * kw * c * c, kw * kw * c * c * k / rho_d);
    let poly = |y: C| y.mul(y).mul(y).add(y.mul(y).scale(a)).add(y.scale(b)).add(C(cc, 0.0));
    let scale = 1.0 + a + b.sqrt();
    let mut r = [
        C(0.4, 0.9).scale(scale),
        C(0.4, 0.9).mul(C(0.4, 0.9)).scale(scale),
        C(0.4, 0.9).mul(C(0.4, 0.9)).mul(C(0.4, 0.9)).scale(scale),
    ];
    let div = |p: C, q: C| {
        let d = q.0 * q.0 + q.1 * q.1;
        C((p.0 * q.0 + p.1 * q.1) / d, (p.1 * q.0 - p.0 * q.1) / d)
    };
    for _ in 0..500 {
        for i in 0..3 {
            let mut den = C(1.0, 0.0);
            for j in 0..3 {
                if i != j {
                    den = den.mul(r[i].add(r[j].scale(-1.0)));
                }
            }
            r[i] = r[i].add(div(poly(r[i]), den).scale(-1.0));
        }
    }
    // ω = i y
    r.map(|y| C(-y.1, y.0))
}

/// Defaults: Phantom's `setup_wave` (ρ_g = 1, dust-to-gas 1, c_s = 1, A = 1e-4, K = 1000).
pub fn defaults(cfg: &mut Config) {
    cfg.run.name = "dustywave".into();
    cfg.run.t_end = 1.0;
    cfg.run.dt_output = 0.1;
    cfg.setup.nx = 64;
    cfg.setup.lattice = Lattice::Fcc;
    cfg.setup.cross_section = 8;
    cfg.setup.dust_to_gas = 1.0;
    cfg.eos.r#type = EosKind::Isothermal;
    cfg.eos.cs0 = 1.0;
    cfg.viscosity.alpha = 0.0;
    cfg.viscosity.beta = 0.0;
    cfg.dust.drag = DragLaw::ConstantK;
    cfg.dust.K = 1000.0;
    cfg.dust.integration = DragIntegration::Implicit;
    cfg.dust.species = vec![SpeciesConfig { grain_size: 0.1 / 1.496e13, grain_density: None }];
}

/// Build the wave: lattices displaced along x so that the number density is ∝ 1 + A sin kx.
pub fn build(cfg: &Config) -> Result<InitialConditions, ConfigError> {
    if cfg.dust.species.len() != 1 {
        return Err(ConfigError {
            key: "dust.species".into(),
            value: format!("{} species", cfg.dust.species.len()),
            message: "the dustywave has exactly one dust species".into(),
        });
    }
    let (kw, c, rho_g, rho_d, _, amp) = parameters(cfg);
    let dx = 1.0 / cfg.setup.nx as f64;
    let width = cfg.setup.cross_section as f64 * dx;
    let domain = Domain::periodic([-0.5, 0.0, 0.0], [0.5, width, width]);
    let (pts, vol) = fill_box(domain.lo, domain.hi, cfg.setup.nx, cfg.setup.lattice);
    // x0 = x - (A/k)(cos kx - 1) maps the uniform lattice onto density ∝ 1 + A sin kx
    let displace = |x0: f64| {
        let mut x = x0;
        for _ in 0..50 {
            let f = x - amp / kw * ((kw * x).cos() - 1.0) - x0;
            x -= f / (1.0 + amp * (kw * x).sin());
        }
        x
    };
    let h = cfg.sph.hfact * vol.cbrt();
    let phase = |m: f64| {
        let mut p = Particles::default();
        for q in &pts {
            let x = displace(q[0]);
            let v = amp * c * (kw * x).sin();
            p.push(NewParticle { x: [x, q[1], q[2]], v: [v, 0.0, 0.0], m, h, u: 0.0, fixed: false });
        }
        p
    };
    Ok(InitialConditions::new(phase(rho_g * vol), vec![phase(rho_d * vol)], domain))
}

/// L2 errors of (v_g, v_d) against the exact solution at the simulation's time, relative to A.
pub fn velocity_l2(sim: &crate::Simulation) -> (f64, f64) {
    let cfg = &sim.cfg;
    let amp = cfg.setup.amplitude;
    let l2 = |p: &Particles, idx: usize| {
        let s: f64 = (0..p.len()).map(|i| (p.v[i][0] - exact(cfg, p.x[i][0], sim.t)[idx]).powi(2)).sum();
        (s / p.len() as f64).sqrt() / amp
    };
    (l2(&sim.particles, 1), l2(&sim.dust[0].particles, 3))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The roots of PHYSICS.md §8.2's table (ρ_g0 = ρ_d0 = c = 1, k = 2π).
    #[test]
    #[allow(clippy::approx_constant)]
    fn dispersion_table() {
        let table = [
            (0.01, 6.28318, -0.00500, -0.01000),
            (1.0, 6.18400, -0.48701, -1.02597),
            (10.0, 4.52976, -0.49216, -19.01568),
            (100.0, 4.44371, -0.04935, -199.90130),
            (1000.0, 4.44289, -0.00493, -1999.99013),
        ];
        for (k, wr, wi, w_stat) in table {
            let roots = dispersion_roots(2.0 * PI, 1.0, 1.0, 1.0, k);
            let prop = roots.iter().find(|w| w.0 > 1.0).expect("a propagating root");
            let stat = roots.iter().find(|w| w.0.abs() < 1e-6).expect("a non-propagating root");
            assert!((prop.0 - wr).abs() < 2e-5 && (prop.1 - wi).abs() < 2e-5, "K = {k}: {prop:?}");
            assert!((stat.1 - w_stat).abs() < 2e-5 * w_stat.abs().max(1.0), "K = {k}: {stat:?}");
            assert!(roots.iter().any(|w| (w.0 + wr).abs() < 2e-5 && (w.1 - wi).abs() < 2e-5), "K = {k}: mirror root");
        }
    }

    /// The matrix exponential evolves each eigenmode by e^{-iωt}: the propagating mode's
    /// amplitude decays at the table's rate.
    #[test]
    fn exact_solution_damps_at_the_dispersion_rate() {
        let mut cfg = crate::setups::default_config(crate::config::SetupName::Dustywave);
        // K = 10 and 100: the non-propagating mode (ω = -19i, -200i) is gone by t = 1
        for k in [10.0, 100.0] {
            cfg.dust.K = k;
            let roots = dispersion_roots(2.0 * PI, 1.0, 1.0, 1.0, k);
            let prop = roots.iter().find(|w| w.0 > 1.0).unwrap();
            // the standing wave's envelope repeats after a whole number of periods
            let amp_at =
                |t: f64| (0..400).map(|i| exact(&cfg, -0.5 + i as f64 / 400.0, t)[1].abs()).fold(0.0, f64::max);
            let (t1, t2) = (1.0, 1.0 + 2.0 * 2.0 * PI / prop.0);
            let measured = (amp_at(t2) / amp_at(t1)).ln() / (t2 - t1);
            assert!((measured - prop.1).abs() < 1e-3 * prop.1.abs() + 1e-5, "K = {k}: decay {measured} vs {}", prop.1);
        }
        // t = 0 reproduces the initial conditions
        let x = 0.13;
        let e = exact(&cfg, x, 0.0);
        assert!((e[1] - 1e-4 * (2.0 * PI * x).sin()).abs() < 1e-15);
        assert!((e[0] - (1.0 + 1e-4 * (2.0 * PI * x).sin())).abs() < 1e-15);
    }
}
