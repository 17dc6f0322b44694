//! Sedov–Taylor blast wave (PHYSICS.md §8.7): total energy conservation and shock radius.
mod common;
use common::*;
use dustysph::config::SetupName;
use dustysph::setups::sedov;
use dustysph::vec3::norm;

/// Relative total-energy error at t = 0.1 in Phantom's `test_sedov` configuration (16^3 cubic
/// lattice, blast energy 1 in r < 2 h_fact dx, tolv = 1e-3, tolh = 1e-5) at Courant number `c`.
fn sedov_energy_error(c: f64) -> (f64, f64) {
    let cfg = config(
        SetupName::Sedov,
        &[
            "setup.nx=16",
            "setup.blast_energy=1.0",
            "timestep.tolv=1e-3",
            "sph.tolh=1e-5",
            &format!("timestep.C_cour={c}"),
        ],
    );
    let mut sim = simulation(&cfg);
    let e0 = energy(&sim);
    run_to(&mut sim, 0.1);
    let rel = (energy(&sim) - e0).abs() / e0;
    let p = norm(sim.totals().momentum);
    let p_scale: f64 = (0..sim.particles.len()).map(|i| sim.particles.m[i] * norm(sim.particles.v[i])).sum();
    eprintln!("Sedov 16^3, C_cour = {c}: |dE|/E = {rel:.3e}, |P|/sum m|v| = {:.3e}, steps = {}", p / p_scale, sim.step);
    (rel, p / p_scale)
}

/// Energy to 2e-4 (PHYSICS.md §8.7) and linear momentum to round-off. Measured |dE|/E:
/// 6.4e-4 at C_cour = 0.15 (Phantom's test value; its current bound is 4.7e-4), 1.0e-4 at 0.075. The error is second order in dt and comes mostly from the first steps of
/// the top-hat blast, so the test runs at 0.075 and also checks the order.
#[test]
fn sedov_conserves_energy_and_momentum() {
    let (fine, p_fine) = sedov_energy_error(0.075);
    let (coarse, _) = sedov_energy_error(0.15);
    assert!(fine < 2e-4, "energy error {fine}");
    assert!(coarse / fine > 3.0, "energy error not second order in dt: {coarse} -> {fine}");
    assert!(p_fine < 1e-13, "momentum {p_fine}");
}

/// Shock radius: the peak of the radial density profile against R_s = xi0 (E t^2/rho0)^(1/5).
#[test]
fn sedov_shock_radius() {
    let cfg = config(SetupName::Sedov, &["setup.nx=32"]);
    let mut sim = simulation(&cfg);
    run_to(&mut sim, 0.1);
    let exact = sedov::shock_radius(&cfg, sim.t).unwrap();
    let r_peak = sedov::density_peak_radius(&sim.particles, 0.01);
    let err = (r_peak - exact).abs() / exact;
    let rho_max = sim.particles.rho.iter().cloned().fold(0.0, f64::max);
    eprintln!(
        "Sedov 32^3: R_peak = {r_peak:.4}, R_s = {exact:.4}, error = {err:.4}, rho_max = {rho_max:.3}, steps = {}",
        sim.step
    );
    assert!(err < 0.05, "shock radius {r_peak} vs {exact}");
    // a compressed shell (1.67 measured at 32^3, smoothed over ~2h) below the strong-shock limit 4
    assert!(rho_max > 1.4 && rho_max < 4.5, "peak density {rho_max}");
}
