//! Helpers shared by the integration tests.
#![allow(dead_code)]

use dustysph::config::{apply_override, Config, SetupName};
use dustysph::{setups, Simulation};

/// The config of `setup` with `--set`-style overrides.
pub fn config(setup: SetupName, sets: &[&str]) -> Config {
    let mut table = toml::Table::new();
    for s in sets {
        apply_override(&mut table, s).unwrap();
    }
    let mut cfg = setups::default_config(setup);
    cfg.apply_table(&table).unwrap();
    cfg
}

/// A simulation of `cfg` at t = 0.
pub fn simulation(cfg: &Config) -> Simulation {
    Simulation::new(cfg.clone(), setups::build(cfg).unwrap()).unwrap()
}

/// Advance with the adaptive step to `t_end` exactly.
pub fn run_to(sim: &mut Simulation, t_end: f64) {
    while sim.t < t_end {
        let dt = sim.dt_next.min(t_end - sim.t);
        sim.step(dt).unwrap();
    }
}

/// Total energy (kinetic + thermal + gravitational).
pub fn energy(sim: &Simulation) -> f64 {
    let t = sim.totals();
    t.ekin + t.etherm + t.epot
}

/// Net force, torque and energy rate of the last force evaluation over every phase, each with a
/// scale (the sum of the magnitudes) for relative checks; the gas heating counts in the energy.
pub struct Balance {
    pub force: [f64; 3],
    pub force_scale: f64,
    pub torque: [f64; 3],
    pub torque_scale: f64,
    pub energy_rate: f64,
    pub energy_scale: f64,
}

pub fn balance(sim: &Simulation) -> Balance {
    use dustysph::vec3::{cross, dot, norm};
    let mut b = Balance {
        force: [0.0; 3],
        force_scale: 0.0,
        torque: [0.0; 3],
        torque_scale: 0.0,
        energy_rate: 0.0,
        energy_scale: 0.0,
    };
    let phases = std::iter::once(&sim.particles).chain(sim.dust.iter().map(|d| &d.particles));
    for (k, p) in phases.enumerate() {
        for i in 0..p.len() {
            let fi = [p.m[i] * p.a[i][0], p.m[i] * p.a[i][1], p.m[i] * p.a[i][2]];
            let ti = cross(p.x[i], fi);
            for d in 0..3 {
                b.force[d] += fi[d];
                b.torque[d] += ti[d];
            }
            b.force_scale += norm(fi);
            b.torque_scale += norm(ti);
            let work = p.m[i] * dot(p.v[i], p.a[i]);
            let heat = if k == 0 { p.m[i] * p.du_dt[i] } else { 0.0 };
            b.energy_rate += work + heat;
            b.energy_scale += work.abs() + heat.abs();
        }
    }
    b
}
