//! # dustysph
//!
//! A two-fluid (gas + dust) smoothed particle hydrodynamics code with tree self-gravity, written for
//! the study of dust settling, drift and concentration in protoplanetary discs.
//!
//! This crate holds everything but the command line: pure physics modules (one per term, each
//! headed by the equations it implements and the paper they come from), the tree, the engine that
//! owns the parallel loops, the built-in setups with their exact solutions, and I/O.
//!
//! Conventions (PHYSICS.md §0): 3D, `f64`, code units with G = 1 (default length au, mass Msun,
//! time unit yr/2π); the smoothing length `h` is the Phantom one (the cubic kernel has support 2h).
//! See `ARCHITECTURE.md` at the repository root for the map of modules and the life of one step.
#![deny(missing_docs)]
// physics loops index several arrays with one particle index; pair functions take the pair
#![allow(clippy::needless_range_loop, clippy::too_many_arguments)]

pub mod comm;
pub mod config;
pub mod density;
pub mod domain;
pub mod drag;
pub mod driver;
pub mod engine;
pub mod eos;
pub mod essential;
pub mod gravity;
pub mod halo;
pub mod hydro;
pub mod io;
pub mod kernel;
pub mod lanes;
pub mod particles;
pub mod partition;
pub mod riemann;
pub mod schedule;
pub mod setups;
pub mod sinks;
pub mod special;
pub mod timestep;
pub mod tree;
pub mod units;
pub mod vec3;

pub use config::Config;
pub use engine::Simulation;
pub use particles::Particles;
