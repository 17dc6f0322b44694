//! Pairwise symmetry: linear and angular momentum conserved by the force sums to round-off, and
//! total energy by the adiabatic equations (per force evaluation).
mod common;
use common::*;
use dustysph::config::SetupName;
use dustysph::domain::Domain;
use dustysph::particles::{NewParticle, Particles};
use dustysph::setups::uniform::SplitMix;
use dustysph::setups::InitialConditions;
use dustysph::vec3::norm;
use dustysph::Simulation;

/// A non-periodic cloud of random particles with random velocities and energies.
fn random_cloud(n: usize, seed: u64) -> InitialConditions {
    let mut rng = SplitMix::new(seed);
    let mut particles = Particles::default();
    while particles.len() < n {
        let x = [2.0 * rng.uniform() - 1.0, 2.0 * rng.uniform() - 1.0, 2.0 * rng.uniform() - 1.0];
        if norm(x) < 1.0 {
            let v = [rng.normal(), rng.normal(), rng.normal()];
            let m = 1.0 / n as f64 * (0.5 + rng.uniform());
            particles.push(NewParticle { x, v, m, h: 0.1, u: 1.0 + rng.uniform(), fixed: false });
        }
    }
    InitialConditions::new(particles, Vec::new(), Domain::open([-1.0; 3], [1.0; 3]))
}

fn check_pair_sums(visc: &str) {
    let cfg = config(SetupName::Uniform, &["eos.type=adiabatic", &format!("viscosity.form={visc}")]);
    let sim = Simulation::new(cfg, random_cloud(3000, 5)).unwrap();
    let Balance {
        force: f,
        force_scale: f_scale,
        torque,
        torque_scale: t_scale,
        energy_rate: de,
        energy_scale: e_scale,
    } = balance(&sim);
    eprintln!(
        "{visc}: |sum F|/sum|F| = {:.2e}, |sum torque|/sum|torque| = {:.2e}, dE/dt rel = {:.2e}",
        norm(f) / f_scale,
        norm(torque) / t_scale,
        de.abs() / e_scale
    );
    assert!(norm(f) < 1e-13 * f_scale, "{visc}: net force {f:?}");
    assert!(norm(torque) < 1e-13 * t_scale, "{visc}: net torque {torque:?}");
    assert!(de.abs() < 1e-13 * e_scale, "{visc}: dE/dt {de}");
}

#[test]
fn forces_conserve_momentum_angular_momentum_and_energy() {
    check_pair_sums("signal_velocity");
    check_pair_sums("monaghan_gingold");
}

/// Over a run of a periodic box with random velocities, total momentum stays at round-off.
#[test]
fn periodic_box_conserves_momentum_over_a_run() {
    let cfg = config(SetupName::Uniform, &["setup.nx=12", "setup.v_rms=0.3", "run.t_end=0.05"]);
    let mut sim = simulation(&cfg);
    let p0 = sim.totals().momentum;
    let scale: f64 = (0..sim.particles.len()).map(|i| sim.particles.m[i] * norm(sim.particles.v[i])).sum();
    run_to(&mut sim, 0.05);
    let p1 = sim.totals().momentum;
    let dp = norm([p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]]);
    eprintln!("periodic box: |dP| / sum m|v| = {:.2e} after {} steps", dp / scale, sim.step);
    assert!(dp < 1e-13 * scale, "momentum drift {dp}");
    assert!(sim.step > 5);
}

/// A uniform lattice at rest stays at rest with the exact lattice density (a relaxed state).
#[test]
fn uniform_lattice_is_in_equilibrium() {
    let cfg = config(SetupName::Uniform, &["setup.nx=8"]);
    let sim = simulation(&cfg);
    let p = &sim.particles;
    for i in 0..p.len() {
        assert!((p.rho[i] - 1.0).abs() < 3e-3, "rho = {}", p.rho[i]);
        assert!(norm(p.a[i]) < 1e-10, "a = {:?}", p.a[i]);
        assert!((p.omega[i] - 1.0).abs() < 0.05, "omega = {}", p.omega[i]);
    }
}
