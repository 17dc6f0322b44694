//! Results are bit-for-bit independent of the number of threads.
mod common;
use common::*;
use dustysph::config::SetupName;
use dustysph::Particles;

fn run_with_threads(threads: usize, setup: SetupName, sets: &[&str], t_end: f64) -> Particles {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| {
        let cfg = config(setup, sets);
        let mut sim = simulation(&cfg);
        run_to(&mut sim, t_end);
        sim.particles
    })
}

fn assert_bitwise_equal(a: &Particles, b: &Particles) {
    let bits3 = |v: &Vec<[f64; 3]>| v.iter().flat_map(|x| x.map(f64::to_bits)).collect::<Vec<_>>();
    let bits = |v: &Vec<f64>| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(a.id, b.id);
    assert_eq!(bits3(&a.x), bits3(&b.x), "positions differ");
    assert_eq!(bits3(&a.v), bits3(&b.v), "velocities differ");
    assert_eq!(bits(&a.u), bits(&b.u), "energies differ");
    assert_eq!(bits(&a.h), bits(&b.h), "smoothing lengths differ");
    assert_eq!(bits(&a.rho), bits(&b.rho), "densities differ");
}

#[test]
fn sod_identical_with_1_and_2_threads() {
    let a = run_with_threads(1, SetupName::Sod, &["setup.nx=32"], 0.05);
    let b = run_with_threads(2, SetupName::Sod, &["setup.nx=32"], 0.05);
    assert_bitwise_equal(&a, &b);
}

#[test]
fn sedov_identical_with_1_and_3_threads() {
    let a = run_with_threads(1, SetupName::Sedov, &["setup.nx=16"], 0.02);
    let b = run_with_threads(3, SetupName::Sedov, &["setup.nx=16"], 0.02);
    assert_bitwise_equal(&a, &b);
}

#[test]
fn dust_identical_with_1_and_2_threads() {
    for scheme in ["explicit", "implicit", "analytic"] {
        let sets = [&format!("dust.integration={scheme}")[..], "eos.type=adiabatic", "eos.gamma=1.4"];
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let cfg = config(SetupName::Dustybox, &sets);
                let mut sim = simulation(&cfg);
                run_to(&mut sim, 0.005);
                (sim.particles, sim.dust.into_iter().map(|d| d.particles).collect::<Vec<_>>())
            })
        };
        let (g1, d1) = run(1);
        let (g2, d2) = run(2);
        assert_bitwise_equal(&g1, &g2);
        for (a, b) in d1.iter().zip(&d2) {
            assert_bitwise_equal(a, b);
        }
    }
}

/// Four phases (gas and three species) whose loops run concurrently on one rank
/// (`engine::per_phase`): the disc with a sink, self-gravity, explicit drag and individual
/// steps (the limiter within and across phases).
#[test]
fn three_species_disc_identical_with_1_2_and_3_threads() {
    let sets = [
        "setup.n_gas=1500",
        "setup.n_dust=1500",
        "setup.relax_iterations=0",
        "dust.species=[{grain_size=\"1 mm\"}, {grain_size=\"1 cm\"}, {grain_size=\"10 cm\"}]",
        "dust.integration=\"explicit\"",
    ];
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let cfg = config(SetupName::Disc, &sets);
            assert!(cfg.timestep.individual && cfg.gravity.self_gravity);
            let mut sim = simulation(&cfg);
            run_to(&mut sim, 5.0 * std::f64::consts::TAU);
            assert!(sim.block_substeps > 10, "too few step ends to test anything");
            (sim.particles, sim.dust.into_iter().map(|d| d.particles).collect::<Vec<_>>())
        })
    };
    let (g1, d1) = run(1);
    assert_eq!(d1.len(), 3);
    for threads in [2, 3] {
        let (g, d) = run(threads);
        assert_bitwise_equal(&g1, &g);
        for (a, b) in d1.iter().zip(&d) {
            assert_bitwise_equal(a, b);
        }
    }
}

#[test]
fn gravity_sinks_and_individual_steps_identical_with_1_and_2_threads() {
    let sets = [
        "setup.n_gas=1500",
        "sinks=[{mass=1.0, accretion_radius=0.5}]",
        "gravity.self_gravity=true",
        "gravity.softening=0.05",
        "timestep.individual=true",
    ];
    let a = run_with_threads(1, SetupName::Kepler, &sets, 0.5);
    let b = run_with_threads(2, SetupName::Kepler, &sets, 0.5);
    assert_bitwise_equal(&a, &b);
    let sets = ["setup.nx=12"];
    let a = run_with_threads(1, SetupName::Evrard, &sets, 0.1);
    let b = run_with_threads(2, SetupName::Evrard, &sets, 0.1);
    assert_bitwise_equal(&a, &b);
}
