//! DUSTYSHOCK (a): the strong-coupling dusty Sod tube against the mixture's exact solution.
mod common;
use common::*;
use dustysph::config::SetupName;
use dustysph::setups::dustyshock;

fn errors(sets: &[&str]) -> [f64; 4] {
    let cfg = config(SetupName::Dustyshock, sets);
    let mut sim = simulation(&cfg);
    let start = std::time::Instant::now();
    run_to(&mut sim, 0.2);
    let e = dustyshock::l1_errors(&sim);
    eprintln!(
        "dustyshock {sets:?}: L1 rho_g {:.4}, rho_d {:.4}, v_g {:.4}, v_d {:.4} ({} steps, {:.1} s)",
        e[0],
        e[1],
        e[2],
        e[3],
        sim.step,
        start.elapsed().as_secs_f64()
    );
    e
}

/// Strongly coupled and resolved (K = 10: t_s = 0.05 left, c_s t_s > h), the dusty tube follows
/// the mixture's Riemann solution. Measured L1 (ρ_g, ρ_d, v_g, v_d) at nx = 32, t = 0.2:
/// implicit 0.0338, 0.0400, 0.0487, 0.0550; analytic 0.0326, 0.0375, 0.0465, 0.0522 (at nx = 64:
/// 0.0295 and 0.0289 for ρ_g; the rest is the finite-K relaxation zone behind the shock, ~v t_s
/// wide). Bounds: measured + 20%. With the drag off the same check fails by far.
#[test]
fn dustyshock_follows_the_mixture() {
    let bounds = [0.041, 0.048, 0.059, 0.066];
    for scheme in ["implicit", "analytic"] {
        let e = errors(&["dust.K=10", &format!("dust.integration={scheme}")]);
        for k in 0..4 {
            assert!(e[k] < bounds[k], "{scheme}: L1 error {k} = {:.4} > {}", e[k], bounds[k]);
        }
    }
    let off = errors(&["dust.drag=off"]);
    // measured 0.105 and 0.142: 2.2x the bounds
    assert!(off[1] > 1.5 * bounds[1] && off[3] > 1.5 * bounds[3], "without drag the dust should not follow: {off:?}");
}

/// Over-damping (h > c_s t_s) at K = 100 and 1000 (quoted in the notes; slow).
#[test]
#[ignore]
fn dustyshock_study() {
    for sets in [
        &["setup.nx=64", "dust.K=10"][..],
        &["setup.nx=32", "dust.K=10", "dust.integration=analytic"][..],
        &["setup.nx=64", "dust.K=10", "dust.integration=analytic"][..],
        &["setup.nx=32", "dust.K=100"][..],
    ] {
        errors(sets);
    }
}
