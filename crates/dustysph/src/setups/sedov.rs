//! Sedov–Taylor blast wave (Sedov 1959; Taylor 1950; PHYSICS.md §8.7).
//!
//! Energy E deposited at the centre of a uniform medium of density ρ0 drives a shock at
//! `R_s(t) = ξ0 (E t²/ρ0)^(1/5)`, with ξ0 = 1.15167 for γ = 5/3 and 1.03275 for γ = 1.4
//! (Kamm & Timmes 2007); the post-shock density is `ρ0 (γ+1)/(γ-1)`.
//! As in Phantom's `test_sedov`, the energy goes as a top hat in u into the particles within
//! `r_blast = 2 h_fact Δx` of the centre of a periodic box [-0.5, 0.5]^3; the rest has
//! `u = setup.u_ambient` (default 0).

use super::lattice::fill_box;
use super::InitialConditions;
use crate::config::{Config, ConfigError, EosKind, Lattice};
use crate::domain::Domain;
use crate::particles::{NewParticle, Particles};
use crate::vec3::norm;

/// Defaults of the Sedov test.
pub fn defaults(cfg: &mut Config) {
    cfg.run.name = "sedov".into();
    cfg.run.t_end = 0.1;
    cfg.run.dt_output = 0.02;
    cfg.setup.nx = 32;
    cfg.setup.lattice = Lattice::Cubic;
    cfg.eos.r#type = EosKind::Adiabatic;
    cfg.eos.gamma = 5.0 / 3.0;
}

/// The dimensionless constant ξ0 of the self-similar solution, where tabulated.
pub fn xi0(gamma: f64) -> Option<f64> {
    if (gamma - 5.0 / 3.0).abs() < 1e-9 {
        Some(1.15167)
    } else if (gamma - 1.4).abs() < 1e-9 {
        Some(1.03275)
    } else {
        None
    }
}

/// Analytic shock radius at time t (None where ξ0 is not tabulated).
pub fn shock_radius(cfg: &Config, t: f64) -> Option<f64> {
    xi0(cfg.eos.gamma).map(|x| x * (cfg.setup.blast_energy * t * t / cfg.setup.rho0).powf(0.2))
}

/// Build the blast.
pub fn build(cfg: &Config) -> Result<InitialConditions, ConfigError> {
    if cfg.eos.r#type != EosKind::Adiabatic {
        return Err(ConfigError {
            key: "eos.type".into(),
            value: String::new(),
            message: "the sedov setup needs eos.type = \"adiabatic\"".into(),
        });
    }
    let s = &cfg.setup;
    let (pts, vol) = fill_box([-0.5; 3], [0.5; 3], s.nx, s.lattice);
    let m = s.rho0 * vol;
    let dx = vol.cbrt();
    let r_blast = 2.0 * cfg.sph.hfact * dx;
    let n_blast = pts.iter().filter(|x| norm(**x) < r_blast).count();
    let u_blast = s.blast_energy / (n_blast as f64 * m);
    let mut particles = Particles::default();
    for x in pts {
        let u = if norm(x) < r_blast { u_blast } else { s.u_ambient };
        particles.push(NewParticle { x, v: [0.0; 3], m, h: cfg.sph.hfact * dx, u, fixed: false });
    }
    Ok(InitialConditions::new(particles, Vec::new(), Domain::periodic([-0.5; 3], [0.5; 3])))
}

/// Radius of the peak of the mass-weighted radial density profile (bins of width `dr`).
pub fn density_peak_radius(particles: &Particles, dr: f64) -> f64 {
    let nbins = (0.5 / dr) as usize;
    let mut rho = vec![0.0; nbins];
    let mut mass = vec![0.0; nbins];
    for i in 0..particles.len() {
        let b = (norm(particles.x[i]) / dr) as usize;
        if b < nbins {
            rho[b] += particles.m[i] * particles.rho[i];
            mass[b] += particles.m[i];
        }
    }
    let (mut best, mut best_rho) = (0, 0.0);
    for b in 0..nbins {
        if mass[b] > 0.0 && rho[b] / mass[b] > best_rho {
            best_rho = rho[b] / mass[b];
            best = b;
        }
    }
    (best as f64 + 0.5) * dr
}
