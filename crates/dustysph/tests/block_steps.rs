//! Individual block time steps against global steps on the same problems: the answers agree
//! within a stated tolerance and the particle-update counts show the saving.
mod common;
use common::*;
use dustysph::config::SetupName;
use dustysph::setups::sod;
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
    let (lg, li) =
        (sod::density_l1(&cfg, &global.particles, 0.2, 0.5), sod::density_l1(&cfg, &indiv.particles, 0.2, 0.5));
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

/// The dusty shock tube (K = 10, nx = 24) with individual steps, implicit and explicit drag,
/// against the mixture's exact solution: the same L1 errors as with a global step. Measured
/// L1 (ρ_g, ρ_d, v_g, v_d): implicit global 0.0364/0.0440/0.0561/0.0581, individual
/// 0.0357/0.0415/0.0546/0.0550; explicit identical in both (0.0355/0.0417/0.0550/0.0587: the
/// drag limit 0.9 t_s puts every particle in one bin). Before dust particles were limited to
/// their gas partners' bin (they have no step criterion of their own with implicit drag), their
/// densities went stale and ρ_d was off by 0.10.
#[test]
fn dustyshock_individual_steps_with_both_drag_schemes() {
    use dustysph::setups::dustyshock;
    for scheme in ["implicit", "explicit"] {
        let base = ["dust.K=10".to_string(), format!("dust.integration={scheme}"), "setup.nx=24".to_string()];
        let sets = |ind: bool| {
            let mut s: Vec<String> = base.to_vec();
            s.push(format!("timestep.individual={ind}"));
            s
        };
        let go = |ind: bool| {
            let s = sets(ind);
            let refs: Vec<&str> = s.iter().map(String::as_str).collect();
            let sim = run(SetupName::Dustyshock, &refs, 0.2);
            (dustyshock::l1_errors(&sim), sim.updates, common::energy(&sim))
        };
        let (eg, ug, _) = go(false);
        let (ei, ui, _) = go(true);
        eprintln!("dustyshock {scheme}: L1 global {eg:.4?} ({ug} updates), individual {ei:.4?} ({ui} updates)");
        for k in 0..4 {
            assert!((ei[k] - eg[k]).abs() < 0.1 * eg[k] + 2e-3, "{scheme}: L1 {k} {} vs {}", ei[k], eg[k]);
        }
    }
}

/// A Keplerian gas disc (3000 particles, R = 1-5, H/R = 0.05 at R = 1) around a sink for one
/// orbit at R = 1: particle by particle, the two schemes end within a small fraction of how far
/// the particles moved radially (the disc's own evolution), total angular momentum (gas + sink)
/// is conserved, and individual steps need far fewer updates.
#[test]
fn keplerian_disc_individual_matches_global() {
    let sets = ["setup.n_gas=3000", "sinks=[{mass=1.0, accretion_radius=0.5}]"];
    let t_end = 2.0 * std::f64::consts::PI;
    let cfg = config(SetupName::Kepler, &sets);
    let start = simulation(&cfg);
    let l0 = start.totals().angular_momentum[2];
    let global = run(SetupName::Kepler, &sets, t_end);
    let indiv = run(
        SetupName::Kepler,
        &["setup.n_gas=3000", "sinks=[{mass=1.0, accretion_radius=0.5}]", "timestep.individual=true"],
        t_end,
    );
    // cylindrical radius of every particle by id
    let radii = |s: &Simulation| -> std::collections::HashMap<u64, f64> {
        s.particles.id.iter().zip(&s.particles.x).map(|(&id, x)| (id, (x[0] * x[0] + x[1] * x[1]).sqrt())).collect()
    };
    let (r0, rg, ri) = (radii(&start), radii(&global), radii(&indiv));
    let (mut moved, mut differ, mut n) = (0.0, 0.0, 0);
    for (id, r) in &rg {
        if let (Some(a), Some(b)) = (r0.get(id), ri.get(id)) {
            moved += (r - a).powi(2);
            differ += (r - b).powi(2);
            n += 1;
        }
    }
    let (moved, differ) = ((moved / n as f64).sqrt(), (differ / n as f64).sqrt());
    let dl = |s: &Simulation| s.totals().angular_momentum[2] / l0 - 1.0;
    eprintln!(
        "Keplerian disc: rms radial displacement {moved:.3e}, rms difference between schemes {differ:.3e}; accreted {} / {}; dLz/Lz global {:.2e}, individual {:.2e}; updates {} vs {} (ratio {:.2})",
        3000 - global.particles.len(), 3000 - indiv.particles.len(),
        dl(&global), dl(&indiv), global.updates, indiv.updates, global.updates as f64 / indiv.updates as f64
    );
    assert!(differ < 0.2 * moved, "schemes differ by {differ} for a displacement of {moved}");
    assert!(dl(&global).abs() < 1e-6 && dl(&indiv).abs() < 1e-4);
    assert!(indiv.updates * 3 < global.updates, "saving below 3x: {} vs {}", indiv.updates, global.updates);
}
