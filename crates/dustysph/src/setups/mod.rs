//! Built-in setups: initial conditions plus the exact or reference solution of each problem.
//!
//! A setup sets its own defaults on a [`Config`] (run name, end time, EOS, resolution) and builds
//! [`InitialConditions`] from a resolved config. Setups are pure: no threads, no files.
//! To add one: a file here with `defaults` and `build`, and one entry in [`REGISTRY`].

pub mod collapse;
pub mod disc;
pub mod dustsettle;
pub mod dustybox;
pub mod dustyshock;
pub mod dustywave;
pub mod kepler;
pub mod lattice;
pub mod plummer;
pub mod sedov;
pub mod sod;
pub mod steady_shock;
pub mod uniform;

use crate::config::{Config, ConfigError, SetupName, SinkConfig};
use crate::domain::{Domain, FlowBoundary};
use crate::particles::Particles;

/// Particles and the box they live in.
#[derive(Clone, Debug)]
pub struct InitialConditions {
    /// The gas particles.
    pub particles: Particles,
    /// The dust particles of each species, in `dust.species` order.
    pub dust: Vec<Particles>,
    /// The box and its periodicity.
    pub domain: Domain,
    /// Inflow and outflow planes, for steady flows (none: boundary particles stay boundary).
    pub flow: Option<FlowBoundary>,
    /// Sinks the setup places (the disc's star), added after any `[[sinks]]` of the config.
    pub sinks: Vec<SinkConfig>,
    /// A fixed point mass at the origin the setup asks for instead of a sink: (mass, accretion
    /// radius); it sets `gravity.external_mass` and `gravity.external_accretion_radius`.
    pub external: Option<(f64, f64)>,
    /// The rotating equilibrium the gas is relaxed into before the run (the disc).
    pub equilibrium: Option<disc::Equilibrium>,
    /// Keep the particles' ids as given (a dump read back): false numbers each phase from 1 and
    /// the engine makes them unique by continuing each phase after the last.
    pub keep_ids: bool,
}

impl InitialConditions {
    /// Gas and dust in a box, with no flow boundary, no sinks or external mass and no
    /// equilibrium to relax into (set those fields where a setup has them).
    pub fn new(particles: Particles, dust: Vec<Particles>, domain: Domain) -> Self {
        InitialConditions {
            particles,
            dust,
            domain,
            flow: None,
            sinks: Vec::new(),
            external: None,
            equilibrium: None,
            keep_ids: false,
        }
    }
}

/// One registered setup.
pub struct SetupEntry {
    /// Which setup.
    pub name: SetupName,
    /// Its CLI name.
    pub key: &'static str,
    /// One line for `dustysph setups`.
    pub summary: &'static str,
    /// Set the setup's defaults on a config.
    pub defaults: fn(&mut Config),
    /// Build the initial conditions.
    pub build: fn(&Config) -> Result<InitialConditions, ConfigError>,
}

/// Every built-in setup.
pub const REGISTRY: [SetupEntry; 13] = [
    SetupEntry {
        name: SetupName::Disc,
        key: "disc",
        summary: "the science case: dusty protoplanetary disc around a 1 Msun star (2 x 12,500 particles, 1e4 yr)",
        defaults: disc::defaults,
        build: disc::build,
    },
    SetupEntry {
        name: SetupName::Sod,
        key: "sod",
        summary: "3D Sod shock tube along x in [-0.5, 0.5], periodic in y and z, fixed-particle ends (exact Riemann solution)",
        defaults: sod::defaults,
        build: sod::build,
    },
    SetupEntry {
        name: SetupName::Sedov,
        key: "sedov",
        summary: "Sedov-Taylor blast wave in a periodic box (self-similar shock radius)",
        defaults: sedov::defaults,
        build: sedov::build,
    },
    SetupEntry {
        name: SetupName::Uniform,
        key: "uniform",
        summary: "relaxed uniform periodic box of gas, for benchmarks and conservation tests",
        defaults: uniform::defaults,
        build: uniform::build,
    },
    SetupEntry {
        name: SetupName::Dustybox,
        key: "dustybox",
        summary: "uniform gas and dust with a relative velocity, any number of species (exact exponential decay)",
        defaults: dustybox::defaults,
        build: dustybox::build,
    },
    SetupEntry {
        name: SetupName::Dustywave,
        key: "dustywave",
        summary: "linear sound wave in a dusty gas with constant drag (exact solution by matrix exponential)",
        defaults: dustywave::defaults,
        build: dustywave::build,
    },
    SetupEntry {
        name: SetupName::Dustyshock,
        key: "dustyshock",
        summary: "Sod tube of gas and dust with strong drag (exact solution of the coupled mixture)",
        defaults: dustyshock::defaults,
        build: dustyshock::build,
    },
    SetupEntry {
        name: SetupName::DustyshockSteady,
        key: "dustyshock_steady",
        summary: "steady isothermal dusty shock with finite drag, inflow/outflow in the shock frame (exact ODE profile)",
        defaults: steady_shock::defaults,
        build: steady_shock::build,
    },
    SetupEntry {
        name: SetupName::Dustsettle,
        key: "dustsettle",
        summary: "dust settling in a vertical disc column at 50 au (Price & Laibe 2015; single-grain reference)",
        defaults: dustsettle::defaults,
        build: dustsettle::build,
    },
    SetupEntry {
        name: SetupName::ColdCollapse,
        key: "cold_collapse",
        summary: "pressureless uniform sphere (M = R = G = 1) collapsing under self-gravity (exact Lagrangian radii)",
        defaults: collapse::cold_collapse_defaults,
        build: collapse::build_cold_collapse,
    },
    SetupEntry {
        name: SetupName::Evrard,
        key: "evrard",
        summary: "Evrard (1988) adiabatic collapse of a cold 1/r gas sphere (energy curves, 1D reference)",
        defaults: collapse::evrard_defaults,
        build: collapse::build_evrard,
    },
    SetupEntry {
        name: SetupName::Kepler,
        key: "kepler",
        summary: "test particles on circular and eccentric orbits about a sink, optional gas disc (Kepler invariants)",
        defaults: kepler::defaults,
        build: kepler::build,
    },
    SetupEntry {
        name: SetupName::Plummer,
        key: "plummer",
        summary: "Plummer sphere in virial equilibrium, gravity only (constant Lagrangian radii)",
        defaults: plummer::defaults,
        build: plummer::build,
    },
];

/// The registry entry of a setup.
pub fn entry(name: SetupName) -> &'static SetupEntry {
    REGISTRY.iter().find(|e| e.name == name).expect("every SetupName is registered")
}

/// Find a setup by its CLI name.
pub fn find(key: &str) -> Option<&'static SetupEntry> {
    REGISTRY.iter().find(|e| e.key == key)
}

/// The default configuration of a setup.
pub fn default_config(name: SetupName) -> Config {
    let mut cfg = Config::default();
    cfg.setup.name = name;
    (entry(name).defaults)(&mut cfg);
    cfg
}

/// The fully resolved configuration of a TOML table (a file, `--set` overrides): the defaults of
/// the setup it names (`setup.name`, else the science case's disc), then the table.
pub fn resolve(table: &toml::Table) -> Result<Config, ConfigError> {
    use crate::config::ConfigValue;
    let name = match table.get("setup").and_then(|s| s.get("name")) {
        Some(v) => SetupName::from_toml(v, crate::units::Dim::NONE, &crate::units::UnitSystem::default())
            .map_err(|m| ConfigError { key: "setup.name".into(), value: v.to_string(), message: m })?,
        None => SetupName::Disc,
    };
    let mut cfg = default_config(name);
    cfg.apply_table(table)?;
    Ok(cfg)
}

/// Build the initial conditions the config asks for.
pub fn build(cfg: &Config) -> Result<InitialConditions, ConfigError> {
    (entry(cfg.setup.name).build)(cfg)
}
