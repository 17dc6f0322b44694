//! Sod (1978) shock tube in 3D (PHYSICS.md §8.6): left ρ = 1, P = 1, right ρ = 0.125, P = 0.1,
//! v = 0, interface at x = 0, t_end = 0.2, γ = 5/3 (default) or 1.4.
//!
//! The tube spans x in [-0.5, 0.5]; y and z are periodic with a cross-section of
//! `setup.cross_section` right-hand particle spacings. Beyond each end, layers of particles of the
//! same lattice, deep enough to give the outermost live particles a full kernel, are held fixed.
//! Both sides are lattices of equal particle spacing in y, z multiples, so the masses are equal
//! for the default density ratio of 8. Reference solution: [`crate::riemann`].

use super::lattice::fill_box;
use super::InitialConditions;
use crate::config::{Config, ConfigError, EosKind, Lattice};
use crate::domain::Domain;
use crate::particles::{NewParticle, Particles};
use crate::riemann::{Riemann, State};

/// Defaults of the Sod test.
pub fn defaults(cfg: &mut Config) {
    cfg.run.name = "sod".into();
    cfg.run.t_end = 0.2;
    cfg.run.dt_output = 0.05;
    cfg.setup.nx = 64;
    // a cubic lattice stretched along x by the rarefaction biases the SPH density by ~10% in the
    // star region (h < the x spacing); the close-packed lattice does not (measured, see tests/sod.rs)
    cfg.setup.lattice = Lattice::Fcc;
    cfg.setup.cross_section = 8;
    cfg.eos.r#type = EosKind::Adiabatic;
    cfg.eos.gamma = 5.0 / 3.0;
}

/// The exact solution for this config.
pub fn exact(cfg: &Config) -> Riemann {
    Riemann::solve(
        State { rho: cfg.setup.rho_left, v: 0.0, p: cfg.setup.p_left },
        State { rho: cfg.setup.rho_right, v: 0.0, p: cfg.setup.p_right },
        cfg.eos.gamma,
    )
}

/// Number of fixed layers at each end: two kernel radii plus one.
fn boundary_layers(cfg: &Config) -> usize {
    (2.0 * cfg.sph.kernel.support() * cfg.sph.hfact).ceil() as usize + 1
}

/// Build the tube.
pub fn build(cfg: &Config) -> Result<InitialConditions, ConfigError> {
    let s = &cfg.setup;
    if cfg.eos.r#type != EosKind::Adiabatic {
        return Err(ConfigError {
            key: "eos.type".into(),
            value: "\"isothermal\"".into(),
            message: "the sod setup needs eos.type = \"adiabatic\"".into(),
        });
    }
    let dx_l = 0.5 / s.nx as f64;
    let dx_r = dx_l * (s.rho_left / s.rho_right).cbrt();
    let width = s.cross_section as f64 * dx_r;
    // an even number of layers keeps the close-packed lattice whole
    let nb = boundary_layers(cfg).next_multiple_of(2);
    let n_r = ((0.5 / dx_r).round() as usize).max(1);
    let x_lo = -0.5 - nb as f64 * dx_l;
    let x_hi = (n_r + nb) as f64 * dx_r;
    let gm1 = cfg.eos.gamma - 1.0;
    let mut particles = Particles::default();
    let mut add_side = |lo: f64, hi: f64, n: usize, rho: f64, p: f64| {
        let (pts, vol) = fill_box([lo, 0.0, 0.0], [hi, width, width], n, s.lattice);
        let m = rho * vol;
        let h = cfg.sph.hfact * vol.cbrt();
        for x in pts {
            let fixed = x[0] < -0.5 || x[0] > 0.5;
            particles.push(NewParticle { x, v: [0.0; 3], m, h, u: p / (gm1 * rho), fixed });
        }
    };
    add_side(x_lo, 0.0, s.nx + nb, s.rho_left, s.p_left);
    add_side(0.0, x_hi, n_r + nb, s.rho_right, s.p_right);
    let domain = Domain { lo: [x_lo, 0.0, 0.0], hi: [x_hi, width, width], periodic: [false, true, true] };
    Ok(InitialConditions::new(particles, Vec::new(), domain))
}

/// L1 norm of the density error against the exact solution at time `t`, over live particles
/// with |x| < `x_max`: `Σ |ρ_a - ρ_exact(x_a)| / N`.
pub fn density_l1(cfg: &Config, particles: &Particles, t: f64, x_max: f64) -> f64 {
    let r = exact(cfg);
    let (mut sum, mut n) = (0.0, 0usize);
    for i in 0..particles.len() {
        let x = particles.x[i][0];
        if !particles.fixed[i] && x.abs() < x_max {
            sum += (particles.rho[i] - r.sample(x / t).rho).abs();
            n += 1;
        }
    }
    sum / n.max(1) as f64
}
