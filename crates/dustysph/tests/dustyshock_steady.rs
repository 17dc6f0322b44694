//! DUSTYSHOCK (b): the steady isothermal dusty shock with finite drag, held in its own frame by
//! inflow and outflow boundaries, against the exact ODE profile of PHYSICS.md §8.3b.
mod common;
use common::*;
use dustysph::config::SetupName;
use dustysph::setups::steady_shock;

fn errors_at(sets: &[&str], times: &[f64]) -> Vec<[f64; 4]> {
    let cfg = config(SetupName::DustyshockSteady, sets);
    let mut sim = simulation(&cfg);
    let start = std::time::Instant::now();
    let mut out = vec![steady_shock::l1_errors(&sim)];
    for &t in times {
        run_to(&mut sim, t);
        out.push(steady_shock::l1_errors(&sim));
    }
    for (t, e) in std::iter::once(0.0).chain(times.iter().copied()).zip(&out) {
        eprintln!(
            "dustyshock_steady {sets:?} t = {t}: L1 rho_g {:.4}, rho_d {:.4}, v_g {:.4}, v_d {:.4}",
            e[0], e[1], e[2], e[3]
        );
    }
    for (lo, hi) in [(-1.0, -0.3), (-0.3, 0.3), (0.3, 4.0), (0.3, 2.0), (2.0, 4.0)] {
        let e = steady_shock::l1_errors_within(&sim, lo, hi);
        eprintln!("  x in [{lo}, {hi}): L1 rho_g {:.4}, rho_d {:.4}, v_g {:.4}, v_d {:.4}", e[0], e[1], e[2], e[3]);
    }
    eprintln!(
        "  {} gas + {} dust, {} steps, {:.1} s",
        sim.particles.len(),
        sim.dust[0].particles.len(),
        sim.step,
        start.elapsed().as_secs_f64()
    );
    out
}

/// The steady shock stays on the exact profile (default: nx = 10 upstream particles per unit
/// length, i.e. 10 per upstream v0 t_s, explicit drag, K = 1, live region [-1, 5), compared over
/// [-1, 4) at t = 5, when the dust in the window has all streamed in through the inflow).
/// Measured relative L1 (ρ_g, ρ_d, v_g, v_d): whole window 0.0117, 0.0087, 0.0363, 0.0141;
/// relaxation zone [0.3, 4): 0.0088, 0.0087, 0.0197, 0.0159 (the gas sub-shock, smeared over
/// ~3 h, holds most of the v_g error). Bounds: measured + 20%, and the relaxation zone within
/// PHYSICS.md §8.3's 2% for every quantity but v_g (2.4%).
#[test]
fn steady_shock_holds_the_exact_profile() {
    let cfg = config(SetupName::DustyshockSteady, &[]);
    let mut sim = simulation(&cfg);
    run_to(&mut sim, 5.0);
    let whole = steady_shock::l1_errors(&sim);
    let zone = steady_shock::l1_errors_within(&sim, 0.3, 4.0);
    eprintln!("whole window {whole:.4?}, relaxation zone {zone:.4?}");
    let (b_whole, b_zone) = ([0.014, 0.0105, 0.044, 0.017], [0.0106, 0.0105, 0.024, 0.0191]);
    for k in 0..4 {
        assert!(whole[k] < b_whole[k], "window: L1 error {k} = {:.4} > {}", whole[k], b_whole[k]);
        assert!(zone[k] < b_zone[k], "relaxation zone: L1 error {k} = {:.4} > {}", zone[k], b_zone[k]);
    }
    // the sub-shock stays at x = 0: the mean gas density over [-0.3, 0.3) is the exact one
    let shock = steady_shock::l1_errors_within(&sim, -0.3, 0.3);
    assert!(shock[0] < 0.12, "sub-shock displaced: {shock:.4?}");
}

/// A factor 2 in K shows: run with K = 2, compare against the K = 1 profile (and the reverse
/// check: the K = 2 run matches its own profile). The dust relaxes twice as fast, so by t = 1.5
/// the dust in [0.3, 2) is far off the K = 1 profile. Measured L1 (ρ_g, ρ_d, v_g, v_d) against
/// K = 2: 0.014, 0.099, 0.021, 0.028 (the start-up transient of the dust is still in the window);
/// against K = 1: 0.16, 0.66, 0.13, 0.34.
#[test]
fn steady_shock_detects_a_factor_two_in_k() {
    let cfg = config(SetupName::DustyshockSteady, &["dust.K=2", "setup.x_downstream=2.5", "run.t_end=1.5"]);
    let mut sim = simulation(&cfg);
    run_to(&mut sim, 1.5);
    let own = steady_shock::l1_errors_within(&sim, 0.3, 2.0);
    sim.cfg.dust.K = 1.0;
    let wrong = steady_shock::l1_errors_within(&sim, 0.3, 2.0);
    eprintln!("K = 2 run against K = 2: {own:.4?}, against K = 1: {wrong:.4?}");
    assert!(own[3] < 0.034, "K = 2 against its own profile: {own:.4?}");
    assert!(wrong[3] > 0.15 && wrong[1] > 0.15, "K = 2 against the K = 1 profile should fail: {wrong:.4?}");
}

#[test]
#[ignore]
fn steady_shock_study() {
    errors_at(&["dust.integration=implicit", "run.t_end=5"], &[5.0]);
    errors_at(&["setup.nx=14", "run.t_end=5"], &[5.0]);
}
