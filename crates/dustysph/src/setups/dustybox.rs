//! DUSTYBOX (Laibe & Price 2011, MNRAS 418, 1491; PHYSICS.md §8.1; Phantom `test_dustybox`):
//! uniform gas and dust in a periodic box, the dust moving at `setup.dv0` along x, the gas at
//! rest, no pressure gradients. With `N` identical species of density `ρ_s` each and a constant
//! drag coefficient K per species (or a constant t_s, `K = ρ_g ρ_s / (t_s (ρ_g + ρ_s))`):
//!
//! `Δv(t) = Δv0 exp(-λ t)`, `λ = K (1/ρ_s + N/ρ_g)`, `v_cm` conserved,
//! `v_g = v_cm - (N ρ_s/ρ) Δv`, `v_s = v_cm + (ρ_g/ρ) Δv`, `ρ = ρ_g + N ρ_s`.
//!
//! Gas and dust sit on the same close-packed lattice (24 particles across x by default): the
//! `q² f(q)` drag kernel vanishes at r = 0, so coincident pairs exert no force.

use super::lattice::fill_box;
use super::InitialConditions;
use crate::config::{Config, ConfigError, EosKind, Lattice, SpeciesConfig};
use crate::domain::Domain;
use crate::drag::DragLaw;
use crate::particles::{NewParticle, Particles};

/// One millimetre in au (the default species; its size does not matter for constant K).
const ONE_MM_IN_AU: f64 = 0.1 / 1.496e13;

/// Defaults of the dustybox (Phantom's test parameters).
pub fn defaults(cfg: &mut Config) {
    cfg.run.name = "dustybox".into();
    cfg.run.t_end = 0.1;
    cfg.run.dt_output = 0.05;
    cfg.setup.nx = 24;
    cfg.setup.lattice = Lattice::ClosePacked;
    cfg.setup.dust_to_gas = 1.0;
    cfg.setup.dv0 = 1.0;
    cfg.eos.r#type = EosKind::Isothermal;
    cfg.eos.cs0 = 1.0;
    cfg.viscosity.alpha = 0.0;
    cfg.viscosity.beta = 0.0;
    cfg.dust.drag = DragLaw::ConstantK;
    cfg.dust.K = 0.35;
    cfg.dust.species = vec![SpeciesConfig { grain_size: ONE_MM_IN_AU, grain_density: None }];
    cfg.timestep.dt_fixed = Some(1e-3);
}

/// The box: x in [-0.5, 0.5]; y about [-0.25, 0.25] and z about ±2√6/24 (Phantom's), each
/// rounded to a whole, even number of close-packed rows and layers so that the lattice is
/// undistorted (a squeezed lattice biases the drag sums).
fn domain(nx: usize) -> Domain {
    let dx = 1.0 / nx as f64;
    let fit = |target: f64, spacing: f64| ((target / spacing / 2.0).round().max(1.0) * 2.0) * spacing;
    let ly = fit(0.5, dx * 3f64.sqrt() / 2.0);
    let lz = fit(4.0 * 6f64.sqrt() / 24.0, dx * (2.0f64 / 3.0).sqrt());
    Domain::periodic([-0.5, -0.5 * ly, -0.5 * lz], [0.5, 0.5 * ly, 0.5 * lz])
}

/// Gas density and the density of each species.
fn densities(cfg: &Config) -> (f64, f64) {
    let n = cfg.dust.species.len().max(1) as f64;
    (cfg.setup.rho0, cfg.setup.rho0 * cfg.setup.dust_to_gas / n)
}

/// Build the box.
pub fn build(cfg: &Config) -> Result<InitialConditions, ConfigError> {
    if cfg.dust.species.is_empty() {
        return Err(ConfigError {
            key: "dust.species".into(),
            value: "[]".into(),
            message: "the dustybox needs at least one dust species".into(),
        });
    }
    let d = domain(cfg.setup.nx);
    let (pts, vol) = fill_box(d.lo, d.hi, cfg.setup.nx, cfg.setup.lattice);
    let (rho_g, rho_s) = densities(cfg);
    let h = cfg.sph.hfact * vol.cbrt();
    let mut gas = Particles::default();
    for &x in &pts {
        gas.push(NewParticle { x, v: [0.0; 3], m: rho_g * vol, h, u: 0.0, fixed: false });
    }
    let dust = cfg
        .dust
        .species
        .iter()
        .map(|_| {
            let mut p = Particles::default();
            for &x in &pts {
                p.push(NewParticle { x, v: [cfg.setup.dv0, 0.0, 0.0], m: rho_s * vol, h, u: 0.0, fixed: false });
            }
            p
        })
        .collect();
    Ok(InitialConditions::new(gas, dust, d))
}

/// The drag coefficient K of one species.
fn drag_coefficient(cfg: &Config) -> f64 {
    let (rho_g, rho_s) = densities(cfg);
    match cfg.dust.drag {
        DragLaw::ConstantK => cfg.dust.K,
        DragLaw::ConstantTs => rho_g * rho_s / (cfg.dust.t_s * (rho_g + rho_s)),
        _ => 0.0,
    }
}

/// Exact solution at time t: (gas velocity, dust velocity, gas acceleration, dust acceleration)
/// along x. Exact for constant K or constant t_s; other laws get K = 0 (no drag), which the
/// simulation will not match — the dustybox check is only meaningful for those two.
pub fn exact(cfg: &Config, t: f64) -> (f64, f64, f64, f64) {
    let (rho_g, rho_s) = densities(cfg);
    let n = cfg.dust.species.len() as f64;
    let rho = rho_g + n * rho_s;
    let k = if cfg.dust.drag == DragLaw::Off { 0.0 } else { drag_coefficient(cfg) };
    let lambda = k * (1.0 / rho_s + n / rho_g);
    let dv0 = cfg.setup.dv0;
    let v_cm = n * rho_s * dv0 / rho;
    let dv = dv0 * (-lambda * t).exp();
    let (v_g, v_d) = (v_cm - n * rho_s / rho * dv, v_cm + rho_g / rho * dv);
    (v_g, v_d, n * k * dv / rho_g, -k * dv / rho_s)
}

/// Largest relative errors over every particle: (gas v, dust v, gas a, dust a, kinetic energy),
/// each relative to the exact value's scale (`dv0`, `|a_d(0)|`, E_kin(0)).
pub fn errors(sim: &crate::Simulation) -> [f64; 5] {
    let cfg = &sim.cfg;
    let (vg, vd, ag, ad) = exact(cfg, sim.t);
    let (_, _, ag0, ad0) = exact(cfg, 0.0);
    let v_scale = cfg.setup.dv0.abs();
    let a_scale = ad0.abs().max(ag0.abs()).max(1e-300);
    let mut e = [0.0f64; 5];
    let p = &sim.particles;
    for i in 0..p.len() {
        e[0] = e[0].max((p.v[i][0] - vg).abs() / v_scale);
        e[2] = e[2].max((p.a[i][0] - ag).abs() / a_scale);
    }
    let mut ekin_exact = 0.5 * p.m.iter().sum::<f64>() * vg * vg;
    for d in &sim.dust {
        let q = &d.particles;
        for i in 0..q.len() {
            e[1] = e[1].max((q.v[i][0] - vd).abs() / v_scale);
            e[3] = e[3].max((q.a[i][0] - ad).abs() / a_scale);
        }
        ekin_exact += 0.5 * q.m.iter().sum::<f64>() * vd * vd;
    }
    let m_dust: f64 = sim.dust.iter().map(|d| d.particles.m.iter().sum::<f64>()).sum();
    let ekin0 = 0.5 * m_dust * v_scale * v_scale;
    e[4] = (sim.totals().ekin - ekin_exact).abs() / ekin0;
    e
}
