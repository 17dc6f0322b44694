//! A uniform periodic box of gas on a lattice (a relaxed state: every particle feels zero net
//! force), optionally with random velocities: the benchmark and conservation-test setup.
//! Reference solution: the lattice density `ρ0` is exact and stays so when `v_rms = 0`.

use super::lattice::fill_box;
use super::InitialConditions;
use crate::config::{Config, ConfigError, EosKind, Lattice};
use crate::domain::Domain;
use crate::particles::{NewParticle, Particles};

/// Defaults of the uniform box.
pub fn defaults(cfg: &mut Config) {
    cfg.run.name = "uniform".into();
    cfg.run.t_end = 0.1;
    cfg.run.dt_output = 0.05;
    cfg.setup.nx = 32;
    cfg.setup.lattice = Lattice::Fcc;
    cfg.eos.r#type = EosKind::Isothermal;
    cfg.eos.cs0 = 1.0;
}

/// A SplitMix64 generator: deterministic, portable random numbers for initial conditions.
pub struct SplitMix(u64);

impl SplitMix {
    /// Seeded generator.
    pub fn new(seed: u64) -> Self {
        SplitMix(seed)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// Build the box.
pub fn build(cfg: &Config) -> Result<InitialConditions, ConfigError> {
    let s = &cfg.setup;
    let l = s.box_size;
    let (pts, vol) = fill_box([-0.5 * l; 3], [0.5 * l; 3], s.nx, s.lattice);
    let m = s.rho0 * vol;
    let mut rng = SplitMix::new(s.seed as u64);
    let gm1 = (cfg.eos.gamma - 1.0).max(1e-12);
    let u = cfg.eos.cs0 * cfg.eos.cs0 / (cfg.eos.gamma * gm1);
    let mut particles = Particles::default();
    for x in pts {
        let v = [s.v_rms * rng.normal(), s.v_rms * rng.normal(), s.v_rms * rng.normal()];
        particles.push(NewParticle { x, v, m, h: cfg.sph.hfact * vol.cbrt(), u, fixed: false });
    }
    Ok(InitialConditions::new(particles, Vec::new(), Domain::periodic([-0.5 * l; 3], [0.5 * l; 3])))
}
