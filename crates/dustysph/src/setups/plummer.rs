//! A Plummer (1911) sphere in virial equilibrium, gravity only (Aarseth, Hénon & Wielen 1974).
//!
//! `ρ(r) = 3M/(4π a³) (1 + r²/a²)^{-5/2}`, `M(<r) = M r³/(r² + a²)^{3/2}`; positions from the
//! inverse of M(<r) (truncated at 20 a, 99.6% of the mass), speeds `v = q v_esc` with
//! `v_esc = sqrt(2GM) (r² + a²)^{-1/4}` and q drawn from `q² (1 - q²)^{7/2}` by rejection, isotropic
//! directions; then the centre of mass and its velocity are removed. The particles are gas with a
//! negligible sound speed and no artificial viscosity, so only gravity acts; the equilibrium
//! keeps every Lagrangian radius constant and the virial ratio 2T/|W| = 1 (E = -3π GM²/(64 a)).

use super::uniform::SplitMix;
use super::InitialConditions;
use crate::config::{Config, ConfigError, EosKind};
use crate::domain::Domain;
use crate::particles::{NewParticle, Particles};
use std::f64::consts::PI;

/// Defaults of the Plummer sphere: a = 1, M = 1.
pub fn defaults(cfg: &mut Config) {
    cfg.run.name = "plummer".into();
    cfg.run.t_end = 10.0;
    cfg.run.dt_output = 1.0;
    cfg.setup.n_gas = 4000;
    cfg.setup.seed = 1;
    cfg.eos.r#type = EosKind::Isothermal;
    cfg.eos.cs0 = 1e-4;
    cfg.viscosity.alpha = 0.0;
    cfg.viscosity.beta = 0.0;
    cfg.gravity.self_gravity = true;
}

/// Truncation radius in units of a (M(<20a) = 0.9963 M; the mass is renormalised).
pub const R_MAX: f64 = 20.0;

/// Total energy of the (untruncated) Plummer sphere of mass `m` and scale `a` (G = 1).
pub fn total_energy(m: f64, a: f64) -> f64 {
    -3.0 * PI * m * m / (64.0 * a)
}

/// A random unit vector.
fn direction(rng: &mut SplitMix) -> [f64; 3] {
    let z = 2.0 * rng.uniform() - 1.0;
    let phi = 2.0 * PI * rng.uniform();
    let s = (1.0 - z * z).sqrt();
    [s * phi.cos(), s * phi.sin(), z]
}

/// Build the sphere with `setup.n_gas` particles.
pub fn build(cfg: &Config) -> Result<InitialConditions, ConfigError> {
    let n = cfg.setup.n_gas;
    if n < 100 {
        return Err(ConfigError {
            key: "setup.n_gas".into(),
            value: n.to_string(),
            message: "the plummer setup needs at least 100 particles".into(),
        });
    }
    let (m_tot, a) = (1.0, 1.0);
    let m = m_tot / n as f64;
    let mut rng = SplitMix::new(cfg.setup.seed as u64);
    let mut x = Vec::with_capacity(n);
    let mut v = Vec::with_capacity(n);
    while x.len() < n {
        let f = rng.uniform();
        if f <= 0.0 {
            continue;
        }
        let r = a / (f.powf(-2.0 / 3.0) - 1.0).sqrt();
        if r > R_MAX * a {
            continue;
        }
        let q = loop {
            let (q, y) = (rng.uniform(), 0.1 * rng.uniform());
            if y < q * q * (1.0 - q * q).powf(3.5) {
                break q;
            }
        };
        let v_esc = (2.0 * m_tot).sqrt() * (r * r + a * a).powf(-0.25);
        let (dx, dv) = (direction(&mut rng), direction(&mut rng));
        x.push([r * dx[0], r * dx[1], r * dx[2]]);
        v.push([q * v_esc * dv[0], q * v_esc * dv[1], q * v_esc * dv[2]]);
    }
    for field in [&mut x, &mut v] {
        let mut mean = [0.0; 3];
        for p in field.iter() {
            for d in 0..3 {
                mean[d] += p[d] / n as f64;
            }
        }
        for p in field.iter_mut() {
            for d in 0..3 {
                p[d] -= mean[d];
            }
        }
    }
    let mut particles = Particles::default();
    for (x, v) in x.into_iter().zip(v) {
        let r2 = x[0] * x[0] + x[1] * x[1] + x[2] * x[2];
        let rho = 3.0 * m_tot / (4.0 * PI * a * a * a) * (1.0 + r2 / (a * a)).powf(-2.5);
        particles.push(NewParticle { x, v, m, h: cfg.sph.hfact * (m / rho).cbrt(), u: 0.0, fixed: false });
    }
    Ok(InitialConditions::new(particles, Vec::new(), Domain::open([-R_MAX; 3], [R_MAX; 3])))
}
