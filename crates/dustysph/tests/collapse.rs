//! Self-gravitating collapses: the cold uniform sphere against its exact Lagrangian radii
//! (PHYSICS.md §8.9) and the Evrard collapse's energy (§8.8).
mod common;
use common::*;
use dustysph::config::SetupName;
use dustysph::setups::collapse::{cold_collapse_radius_factor, free_fall_time, lagrangian_radii};
use dustysph::Simulation;

const FRACTIONS: [f64; 3] = [0.1, 0.5, 0.9];

fn radii(sim: &Simulation) -> Vec<f64> {
    let t = sim.totals();
    lagrangian_radii(&sim.particles.x, &sim.particles.m, t.com, &FRACTIONS)
}

/// Worst relative error of the 10/50/90% radii against the exact collapse at the times
/// `t/t_ff`, and the largest relative energy error, for `sets`.
fn cold_collapse(sets: &[&str], times: &[f64]) -> (Vec<[f64; 3]>, f64) {
    let cfg = config(SetupName::ColdCollapse, sets);
    let mut sim = simulation(&cfg);
    let r0 = radii(&sim);
    let e0 = energy(&sim);
    let t_ff = free_fall_time(1.0, 1.0);
    let mut errors = Vec::new();
    let mut de: f64 = 0.0;
    for &f in times {
        run_to(&mut sim, f * t_ff);
        let s = cold_collapse_radius_factor(f);
        let r = radii(&sim);
        let e: [f64; 3] = std::array::from_fn(|k| (r[k] / (r0[k] * s) - 1.0).abs());
        de = de.max((energy(&sim) / e0 - 1.0).abs());
        eprintln!(
            "N = {}: t = {f:.2} t_ff: r10/r50/r90 = {:.4}/{:.4}/{:.4}, exact {:.4}/{:.4}/{:.4}, rel err {:.2e}/{:.2e}/{:.2e}, dE/E {de:.2e}",
            sim.particles.len(), r[0], r[1], r[2], r0[0] * s, r0[1] * s, r0[2] * s, e[0], e[1], e[2]
        );
        errors.push(e);
    }
    (errors, de)
}

/// N = 10578 (nx = 24), fixed kernel softening 0.01 (h ≈ 0.1 of the lattice would soften the
/// ragged edge: with adaptive softening the 90% shell lags by 7% at 0.9 t_ff). Measured
/// errors of r10/r50/r90: 1.9e-4/6.7e-4/1.3e-3 at 0.5 t_ff, 6.5e-3/7.4e-3/2.1e-2 at 0.9 t_ff;
/// energy 2.4e-4. The outer shell's lag is the lattice surface's discreteness (its particles
/// feel 1.5% less than G M(<r)/r² at t = 0, and a force deficit δ delays a shell by δ/2 of
/// t_ff, which at 0.9 t_ff is 3δ in radius); at N = 24135 the errors at 0.9 t_ff are
/// 3.1e-3/1.7e-3/3.7e-3 (`cold_collapse_study`). A factor 2 in G moves r50 by 40% at 0.5 t_ff.
#[test]
fn cold_collapse_lagrangian_radii() {
    let sets = ["setup.nx=24", "gravity.softening=0.01", "timestep.C_force=0.05"];
    let (errors, de) = cold_collapse(&sets, &[0.5, 0.9]);
    for (e, bound) in errors.iter().zip([[3e-3, 3e-3, 3e-3], [1e-2, 1e-2, 3e-2]]) {
        for k in 0..3 {
            assert!(e[k] < bound[k], "Lagrangian radius {} off by {:.3e} > {}", FRACTIONS[k], e[k], bound[k]);
        }
    }
    assert!(de < 1e-3, "energy error {de:.2e}");
}

/// Evrard collapse, N = 3029: total energy through the bounce with adaptive softening and the
/// ζ terms (measured |ΔE/E| ≤ 3e-4 to t = 3; without the ζ terms it drifts by 2%), and the
/// energy curves against the 1D reference of PHYSICS.md §8.8 (3D SPH at this N under-resolves
/// the bounce: peak E_th lower and later).
#[test]
fn evrard_energy() {
    let cfg = config(SetupName::Evrard, &["setup.nx=16"]);
    let mut sim = simulation(&cfg);
    let e0 = energy(&sim);
    let t0 = sim.totals();
    assert!((t0.epot + 2.0 / 3.0).abs() < 0.02, "E_pot(0) = {} vs -2/3", t0.epot);
    assert!((t0.etherm - 0.05).abs() < 1e-12);
    let reference = [(0.5, 0.128, 0.076, -0.821), (0.8, 0.412, 0.467, -1.496), (1.0, 0.273, 1.579, -2.468), (1.2, 0.119, 1.427, -2.162), (1.5, 0.243, 0.764, -1.623)];
    let mut de: f64 = 0.0;
    let mut eth_max: f64 = 0.0;
    for &(t, ek, eth, ep) in &reference {
        while sim.t < t {
            let dt = sim.dt_next.min(t - sim.t);
            sim.step(dt).unwrap();
            de = de.max((energy(&sim) / e0 - 1.0).abs());
            eth_max = eth_max.max(sim.totals().etherm);
        }
        let tot = sim.totals();
        eprintln!(
            "t = {t}: E_kin {:.3} (ref {ek}), E_th {:.3} (ref {eth}), E_pot {:.3} (ref {ep}); max |dE/E| so far {de:.2e}",
            tot.ekin, tot.etherm, tot.epot
        );
        if t <= 0.5 {
            // before the bounce the collapse is resolved: within 15%
            assert!((tot.epot / ep - 1.0).abs() < 0.15 && (tot.ekin / ek - 1.0).abs() < 0.25, "t = {t}");
        }
    }
    eprintln!("peak E_th {eth_max:.3} (1D reference 1.76)");
    assert!(de < 0.01, "energy not conserved to 1%: {de:.2e}");
    assert!(eth_max > 1.0 && eth_max < 1.8, "peak thermal energy {eth_max}");
}

#[test]
#[ignore]
fn cold_collapse_study() {
    for sets in [
        vec!["setup.nx=24", "timestep.C_force=0.05"],
        vec!["setup.nx=32", "gravity.softening=0.01", "timestep.C_force=0.05"],
    ] {
        eprintln!("{sets:?}");
        cold_collapse(&sets, &[0.5, 0.9]);
    }
}

#[test]
#[ignore]
fn cold_collapse_force_profile() {
    let cfg = config(SetupName::ColdCollapse, &["setup.nx=16", "gravity.softening=0.01"]);
    let sim = simulation(&cfg);
    let p = &sim.particles;
    let mut idx: Vec<usize> = (0..p.len()).collect();
    let r = |i: usize| dustysph::vec3::norm(p.x[i]);
    idx.sort_by(|&a, &b| r(a).total_cmp(&r(b)));
    let mut enclosed = 0.0;
    let mut bins = vec![(0.0, 0usize); 10];
    for &i in &idx {
        let ri = r(i);
        let ar = -dustysph::vec3::dot(p.a[i], p.x[i]) / ri;
        let ratio = ar * ri * ri / (enclosed + 0.5 * p.m[i]);
        enclosed += p.m[i];
        let b = ((ri * 10.0) as usize).min(9);
        bins[b].0 += ratio;
        bins[b].1 += 1;
    }
    for (k, (s, n)) in bins.iter().enumerate() {
        eprintln!("r in [{:.1},{:.1}): a_r r^2 / M(<r) = {:.4} ({n})", k as f64 / 10.0, (k + 1) as f64 / 10.0, s / *n as f64);
    }
}
