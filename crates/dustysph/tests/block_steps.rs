//! Individual block time steps against global steps on the same problems: the answers agree
//! within a stated tolerance and the particle-update counts show the saving.
mod common;
use common::*;
use dustysph::config::SetupName;
use dustysph::setups::{dustybox, sod};
use dustysph::Simulation;

fn run(setup: SetupName, sets: &[&str], t_end: f64) -> Simulation {
    let cfg = config(setup, sets);
    let mut sim = simulation(&cfg);
    run_to(&mut sim, t_end);
    sim
}

/// Sod (nx = 32): L1(ρ) against the exact solution with both schemes. The steps of Sod span
/// only a factor ~3, so rounding each down to a power of two costs more updates than the
/// spread saves (measured 267k individual vs 235k global); the saving shows on collapses and
/// discs below.
#[test]
fn sod_individual_matches_global() {
    let global = run(SetupName::Sod, &["setup.nx=32"], 0.2);
    let indiv = run(SetupName::Sod, &["setup.nx=32", "timestep.individual=true"], 0.2);
    let cfg = config(SetupName::Sod, &["setup.nx=32"]);
    let (lg, li) = (sod::density_l1(&cfg, &global.particles, 0.2, 0.5), sod::density_l1(&cfg, &indiv.particles, 0.2, 0.5));
    eprintln!(
        "Sod: L1(rho) global {lg:.5} ({} updates), individual {li:.5} ({} updates, {} blocks, {} step ends)",
        global.updates, indiv.updates, indiv.step, indiv.block_substeps
    );
    assert!((li - lg).abs() < 0.1 * lg, "individual steps change L1 from {lg} to {li}");
    let e = |s: &Simulation| energy(s);
    let e0 = e(&simulation(&cfg));
    eprintln!("Sod energy error: global {:.2e}, individual {:.2e}", e(&global) / e0 - 1.0, e(&indiv) / e0 - 1.0);
    assert!((e(&indiv) / e0 - 1.0).abs() < 2e-3);
}

/// Evrard (N = 3029) to t = 1.5, through the bounce: energies of the two schemes agree (measured:
/// E_pot within 0.3%, E_th 0.5%, E_kin 1.3%), both conserve energy (8e-5 global, 2.7e-3
/// individual, whose kicks of neighbours with different steps are not pairwise symmetric), and
/// individual steps need 0.66 of the updates (410k vs 624k).
#[test]
fn evrard_individual_matches_global() {
    let sets = ["setup.nx=16"];
    let e0 = energy(&simulation(&config(SetupName::Evrard, &sets)));
    let global = run(SetupName::Evrard, &sets, 1.5);
    let indiv = run(SetupName::Evrard, &["setup.nx=16", "timestep.individual=true"], 1.5);
    let (tg, ti) = (global.totals(), indiv.totals());
    eprintln!(
        "Evrard t = 1.5: global E_kin {:.4} E_th {:.4} E_pot {:.4} dE/E {:.2e} ({} updates); individual {:.4} {:.4} {:.4} dE/E {:.2e} ({} updates)",
        tg.ekin, tg.etherm, tg.epot, energy(&global) / e0 - 1.0, global.updates,
        ti.ekin, ti.etherm, ti.epot, energy(&indiv) / e0 - 1.0, indiv.updates
    );
    assert!((ti.epot / tg.epot - 1.0).abs() < 0.01);
    assert!((ti.etherm / tg.etherm - 1.0).abs() < 0.03);
    assert!((ti.ekin - tg.ekin).abs() < 0.03 * (tg.ekin + tg.etherm));
    assert!((energy(&indiv) / e0 - 1.0).abs() < 0.01);
    assert!(indiv.updates * 5 < global.updates * 4, "saving too small: {} vs {}", indiv.updates, global.updates);
}
