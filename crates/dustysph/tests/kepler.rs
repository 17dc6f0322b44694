//! Sinks and the operator-split point-mass gravity: Kepler orbits of test particles over 100
//! orbits, and accretion that conserves mass, momentum and angular momentum exactly.
mod common;
use common::*;
use dustysph::config::SetupName;
use dustysph::particles::{NewParticle, Particles};
use dustysph::setups::InitialConditions;
use dustysph::vec3::{cross, dot, norm, sub};
use dustysph::Simulation;

/// Specific orbital energy and angular momentum of sink `k` about sink 0.
fn invariants(sim: &Simulation, k: usize) -> (f64, f64) {
    let s = &sim.sinks;
    let (d, dv) = (sub(s.x[k], s.x[0]), sub(s.v[k], s.v[0]));
    (0.5 * dot(dv, dv) - s.m[0] / norm(d), norm(cross(d, dv)))
}

/// Test particles on a circular orbit and on an e = 0.5 orbit (a = 1) for 100 orbits with
/// C_ext = 0.002 (the substep follows the fastest orbit: 4009 per orbit, set at the eccentric
/// orbit's pericentre). Measured relative errors after 100 orbits: circular energy 1.2e-8 and
/// angular momentum 5e-14, eccentric 3.8e-7 and 1.5e-14 (with C_ext = 0.005: 4.7e-7 and 5.9e-6;
/// leapfrog errors scale as C_ext², and angular momentum is exact for central forces).
#[test]
fn kepler_orbits_keep_energy_and_angular_momentum() {
    let cfg = config(SetupName::Kepler, &[]);
    let mut sim = simulation(&cfg);
    let exact = [(-0.5, 1.0), (-0.5, (1.0f64 - 0.25).sqrt())];
    for (k, &(e, l)) in exact.iter().enumerate() {
        let (e0, l0) = invariants(&sim, k + 1);
        assert!((e0 / e - 1.0).abs() < 1e-14 && (l0 / l - 1.0).abs() < 1e-14, "set-up orbit {k}");
    }
    let t_orbit = 2.0 * std::f64::consts::PI;
    for _ in 0..100 {
        let t = sim.t + t_orbit;
        run_to(&mut sim, t);
    }
    for (k, &(e, l)) in exact.iter().enumerate() {
        let (e1, l1) = invariants(&sim, k + 1);
        let (de, dl) = ((e1 / e - 1.0).abs(), (l1 / l - 1.0).abs());
        eprintln!("orbit {k}: after 100 orbits |dE/E| = {de:.2e}, |dL/L| = {dl:.2e} ({} substeps)", sim.substeps);
        assert!(de < 1e-6 && dl < 1e-6, "orbit {k}: dE/E {de:.2e}, dL/L {dl:.2e}");
    }
    // the circular orbit is back where it started (phase error of the leapfrog)
    let phase = sim.sinks.x[1][1].atan2(sim.sinks.x[1][0]);
    eprintln!("circular orbit phase after 100 orbits: {phase:.2e} rad");
    assert!(phase.abs() < 1e-3);
}

/// A gas cloud thrown at a star: accretion conserves total mass, linear and angular momentum
/// (sink spin included) to round-off, and records the accreted mass.
#[test]
fn accretion_conserves_mass_and_momentum() {
    let mut cfg = config(SetupName::Kepler, &["eos.type=isothermal", "eos.cs0=0.05", "run.t_end=3.0"]);
    cfg.sinks.truncate(1); // the star only (mass 1, accretion radius 0.5)
    let mut particles = Particles::default();
    let (n_side, r_cloud) = (12, 0.3);
    let dx = 2.0 * r_cloud / n_side as f64;
    let m = 1e-3 / 1000.0;
    for i in 0..n_side {
        for j in 0..n_side {
            for k in 0..n_side {
                let off =
                    [(i as f64 + 0.5) * dx - r_cloud, (j as f64 + 0.5) * dx - r_cloud, (k as f64 + 0.5) * dx - r_cloud];
                if norm(off) < r_cloud {
                    let x = [1.5 + off[0], off[1], off[2]];
                    particles.push(NewParticle { x, v: [-1.0, 0.3, 0.0], m, h: 1.2 * dx, u: 0.0, fixed: false });
                }
            }
        }
    }
    let n0 = particles.len();
    let domain = dustysph::domain::Domain::open([-3.0; 3], [3.0; 3]);
    let ic = InitialConditions::new(particles, Vec::new(), domain);
    let mut sim = Simulation::new(cfg, ic).unwrap();
    let t0 = sim.totals();
    let p_scale = t0.mass * 1.0;
    run_to(&mut sim, 3.0);
    let t1 = sim.totals();
    let accreted = n0 - sim.particles.len();
    eprintln!(
        "accreted {accreted} of {n0} particles ({:.3e} of mass); dM {:.1e}, dP {:?}, dL {:?}",
        sim.sinks.accreted_mass[0],
        t1.mass - t0.mass,
        sub(t1.momentum, t0.momentum),
        sub(t1.angular_momentum, t0.angular_momentum)
    );
    assert!(accreted > n0 / 10, "only {accreted} accreted");
    assert!((sim.sinks.accreted_mass[0] - accreted as f64 * m).abs() < 1e-15);
    // each merger rounds m_s + m once (ε = 2.2e-16 relative): measured 7.5e-14 after 912
    assert!((t1.mass - t0.mass).abs() < accreted as f64 * f64::EPSILON * t0.mass);
    for d in 0..3 {
        assert!((t1.momentum[d] - t0.momentum[d]).abs() < 1e-13 * p_scale, "momentum {d}");
        assert!((t1.angular_momentum[d] - t0.angular_momentum[d]).abs() < 1e-13 * p_scale, "angular momentum {d}");
    }
    assert!(norm(sim.sinks.spin[0]) > 0.0);
}

/// The same circular orbit in the fixed external point-mass potential instead of a live sink.
#[test]
fn external_point_mass_orbit() {
    let mut cfg = config(SetupName::Kepler, &["gravity.external_mass=1.0"]);
    cfg.sinks.remove(0);
    let mut sim = simulation(&cfg);
    let inv = |sim: &Simulation| {
        let (x, v) = (sim.sinks.x[0], sim.sinks.v[0]);
        (0.5 * dot(v, v) - 1.0 / norm(x), norm(cross(x, v)))
    };
    let (e0, l0) = inv(&sim);
    assert_eq!((e0, l0), (-0.5, 1.0));
    run_to(&mut sim, 20.0 * std::f64::consts::PI);
    let (e1, l1) = inv(&sim);
    eprintln!("external potential, 10 orbits: dE/E {:.2e}, dL/L {:.2e}", e1 / e0 - 1.0, l1 / l0 - 1.0);
    assert!((e1 / e0 - 1.0).abs() < 1e-7 && (l1 / l0 - 1.0).abs() < 1e-12);
    let t = sim.totals();
    assert!((t.epot - 0.0).abs() < 1e-300, "test particles carry no potential energy: {}", t.epot);
}
