//! DUSTYSHOCK (a): the strong-coupling dusty Riemann problem (Laibe & Price 2012a; PHYSICS.md
//! §8.3a). The Sod tube of [`super::sod`] with dust at a uniform dust-to-gas ratio D in both
//! states and strong drag. For K → ∞ the mixture obeys the Euler equations of an ideal gas of
//! density `ρ = (1 + D) ρ_g`, the gas pressure and the same γ (the dust carries no internal
//! energy), so the reference is the exact Sod solution with the densities multiplied by 1 + D;
//! gas and dust densities are its `1/(1+D)` and `D/(1+D)` parts, both moving at its velocity.
//! Finite K relaxes the dust over ~v t_s behind the gas shock.

use super::{sod, InitialConditions};
use crate::config::{Config, ConfigError, DragIntegration, SpeciesConfig};
use crate::drag::DragLaw;
use crate::particles::Particles;
use crate::riemann::{Riemann, State};

/// Defaults: Sod's, with dust-to-gas 1, K = 1000 and implicit drag.
pub fn defaults(cfg: &mut Config) {
    sod::defaults(cfg);
    cfg.run.name = "dustyshock".into();
    cfg.setup.nx = 32;
    cfg.setup.dust_to_gas = 1.0;
    cfg.dust.drag = DragLaw::ConstantK;
    cfg.dust.K = 1000.0;
    cfg.dust.integration = DragIntegration::Implicit;
    cfg.dust.species = vec![SpeciesConfig { grain_size: 0.1 / 1.496e13, grain_density: None }];
}

/// The mixture's exact Riemann solution.
pub fn exact(cfg: &Config) -> Riemann {
    let d = 1.0 + cfg.setup.dust_to_gas;
    Riemann::solve(
        State { rho: d * cfg.setup.rho_left, v: 0.0, p: cfg.setup.p_left },
        State { rho: d * cfg.setup.rho_right, v: 0.0, p: cfg.setup.p_right },
        cfg.eos.gamma,
    )
}

/// Build: the Sod tube, and a dust particle of mass D m on every gas particle (boundary
/// particles included, held fixed likewise).
pub fn build(cfg: &Config) -> Result<InitialConditions, ConfigError> {
    if cfg.dust.species.len() != 1 {
        return Err(ConfigError {
            key: "dust.species".into(),
            value: format!("{} species", cfg.dust.species.len()),
            message: "the dustyshock has exactly one dust species".into(),
        });
    }
    let mut ic = sod::build(cfg)?;
    let mut dust: Particles = ic.particles.clone();
    for m in dust.m.iter_mut() {
        *m *= cfg.setup.dust_to_gas;
    }
    dust.u.iter_mut().for_each(|u| *u = 0.0);
    ic.dust = vec![dust];
    Ok(ic)
}

/// L1 errors of (gas density, dust density, gas velocity, dust velocity) against the mixture
/// solution at time t, over live particles with |x| < 0.5.
pub fn l1_errors(sim: &crate::Simulation) -> [f64; 4] {
    let cfg = &sim.cfg;
    let r = exact(cfg);
    let d = cfg.setup.dust_to_gas;
    let part = |p: &Particles, share: f64| -> (f64, f64) {
        let (mut er, mut ev, mut n) = (0.0, 0.0, 0usize);
        for i in 0..p.len() {
            let x = p.x[i][0];
            if !p.fixed[i] && x.abs() < 0.5 {
                let s = r.sample(x / sim.t);
                er += (p.rho[i] - share * s.rho).abs();
                ev += (p.v[i][0] - s.v).abs();
                n += 1;
            }
        }
        (er / n.max(1) as f64, ev / n.max(1) as f64)
    };
    let (rg, vg) = part(&sim.particles, 1.0 / (1.0 + d));
    let (rd, vd) = part(&sim.dust[0].particles, d / (1.0 + d));
    [rg, rd, vg, vd]
}
