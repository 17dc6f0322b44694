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

/// Total energy (kinetic + thermal).
pub fn energy(sim: &Simulation) -> f64 {
    let t = sim.totals();
    t.ekin + t.etherm
}
