//! Orbits about a central sink: test particles on circular and eccentric Kepler orbits, and an
//! optional thin gas disc (the time-step test bed of a Keplerian disc).
//!
//! **Test particles** are massless sinks (point particles without hydrodynamics) around the
//! star (`[[sinks]]` 0, mass 1 at rest): one on a circular orbit at R = 1 and one with
//! semi-major axis 1 and eccentricity 0.5 starting at apocentre. Exact invariants: specific
//! energy `-GM/(2a)` and angular momentum `sqrt(GM a (1 - e²))`; period 2π.
//!
//! **Gas disc** (`setup.n_gas` > 0): Σ ∝ R^-1 between `setup.R_in` and `setup.R_out`, mass
//! `setup.disc_mass`, locally isothermal `c_s = eos.cs0 (R/eos.r0)^-q`, Gaussian vertical profile
//! with `H = c_s/Ω`, rotation `v_φ² = GM/R - (p + q + 3/2) c_s²` (midplane pressure gradient),
//! positions random (`setup.seed`).

use super::uniform::SplitMix;
use super::InitialConditions;
use crate::config::{Config, ConfigError, EosKind, SinkConfig};
use crate::domain::Domain;
use crate::particles::{NewParticle, Particles};
use std::f64::consts::PI;

/// Defaults: star, two test particles, no gas, 100 orbits.
pub fn defaults(cfg: &mut Config) {
    cfg.run.name = "kepler".into();
    cfg.run.t_end = 200.0 * PI;
    cfg.run.dt_output = 20.0 * PI;
    cfg.eos.r#type = EosKind::LocallyIsothermal;
    cfg.eos.cs0 = 0.05;
    cfg.eos.r0 = 1.0;
    cfg.eos.q = 0.25;
    cfg.viscosity.alpha = 0.1;
    cfg.viscosity.beta = 2.0;
    cfg.setup.R_in = 1.0;
    cfg.setup.R_out = 5.0;
    cfg.timestep.C_ext = 0.002;
    let e: f64 = 0.5;
    let v_apo = ((1.0 - e) / (1.0 + e)).sqrt();
    let sink = |m: f64, x: [f64; 3], v: [f64; 3], r_acc: f64| SinkConfig {
        mass: m,
        position: x,
        velocity: v,
        accretion_radius: r_acc,
        softening: 0.0,
        spin: [0.0; 3],
    };
    cfg.sinks = vec![
        sink(1.0, [0.0; 3], [0.0; 3], 0.5),
        sink(0.0, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], 0.0),
        sink(0.0, [-(1.0 + e), 0.0, 0.0], [0.0, -v_apo, 0.0], 0.0),
    ];
}

/// Build the optional gas disc around the first sink's position.
pub fn build(cfg: &Config) -> Result<InitialConditions, ConfigError> {
    let s = &cfg.setup;
    let mut particles = Particles::default();
    if s.n_gas > 0 {
        if s.R_out <= s.R_in {
            return Err(ConfigError {
                key: "setup.R_out".into(),
                value: s.R_out.to_string(),
                message: format!("must exceed setup.R_in = {}", s.R_in),
            });
        }
        let m_star = cfg.sinks.first().map_or(cfg.gravity.external_mass, |k| k.mass);
        if m_star <= 0.0 {
            return Err(ConfigError {
                key: "sinks".into(),
                value: String::new(),
                message:
                    "the kepler disc needs a central mass: a first [[sinks]] with mass > 0 or gravity.external_mass"
                        .into(),
            });
        }
        let (p_idx, q) = (1.0, cfg.eos.q);
        let m = s.disc_mass / s.n_gas as f64;
        let mut rng = SplitMix::new(s.seed as u64);
        for _ in 0..s.n_gas {
            // Σ ∝ 1/R: uniform in R
            let r = s.R_in + (s.R_out - s.R_in) * rng.uniform();
            let phi = 2.0 * PI * rng.uniform();
            let omega = (m_star / (r * r * r)).sqrt();
            let cs = cfg.eos.cs0 * (r / cfg.eos.r0).powf(-q);
            let hz = cs / omega;
            let z = hz * rng.normal();
            let v_phi = (m_star / r - (p_idx + q + 1.5) * cs * cs).max(0.0).sqrt();
            let sigma = s.disc_mass / (2.0 * PI * r * (s.R_out - s.R_in));
            let rho = sigma / ((2.0 * PI).sqrt() * hz);
            particles.push(NewParticle {
                x: [r * phi.cos(), r * phi.sin(), z],
                v: [-v_phi * phi.sin(), v_phi * phi.cos(), 0.0],
                m,
                h: cfg.sph.hfact * (m / rho).cbrt(),
                u: 0.0,
                fixed: false,
            });
        }
    }
    let l = 2.0 * s.R_out;
    Ok(InitialConditions::new(particles, Vec::new(), Domain::open([-l; 3], [l; 3])))
}
