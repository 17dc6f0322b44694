//! DUSTYWAVE against the exact linear solution (PHYSICS.md §8.2).
mod common;
use common::*;
use dustysph::config::SetupName;
use dustysph::setups::dustywave;

/// L2 errors of (v_g, v_d) relative to the amplitude at t = `t_end`, and h/(c t_s).
fn wave_l2(k: f64, nx: usize, scheme: &str, t_end: f64, kernel: &str, reconstruct: bool) -> (f64, f64, f64) {
    let cfg = config(
        SetupName::Dustywave,
        &[
            &format!("dust.K={k}"),
            &format!("setup.nx={nx}"),
            &format!("dust.integration={scheme}"),
            &format!("sph.kernel={kernel}"),
            &format!("dust.reconstruct={reconstruct}"),
        ],
    );
    let mut sim = simulation(&cfg);
    let start = std::time::Instant::now();
    run_to(&mut sim, t_end);
    let (eg, ed) = dustywave::velocity_l2(&sim);
    let h = sim.particles.h.iter().sum::<f64>() / sim.particles.len() as f64;
    let t_s = 0.5 / k;
    eprintln!(
        "dustywave K = {k}, nx = {nx}, {scheme}, {kernel}, reconstruct = {reconstruct}: L2(v_g)/A = {eg:.4}, L2(v_d)/A = {ed:.4}, h/(c t_s) = {:.2}, {} steps, {:.2} s",
        h / t_s,
        sim.step,
        start.elapsed().as_secs_f64()
    );
    (eg, ed, h / t_s)
}

/// Where the drag is resolved (h < c_s t_s: K = 1 and 10), the wave converges to the exact
/// solution. Measured L2(v_g)/A, L2(v_d)/A at t = 1 with the quintic kernel and implicit drag:
/// K = 1: nx = 32: 0.0242, 0.0092; nx = 64: 0.0119, 0.0044.
/// K = 10: nx = 32: 0.0880, 0.1043; nx = 64: 0.0308, 0.0363.
/// Bounds: measured + 30%, and the error must fall with resolution. (With the cubic kernel the
/// gas error stays near 0.11 at both resolutions: its effective sound speed on the fcc lattice
/// at h_fact = 1.2 is ~4% low, a phase error that dominates — see `gaswave_study`.)
#[test]
fn dustywave_converges_where_resolved() {
    for (k, bounds) in [(1.0, [0.032, 0.012, 0.016, 0.0058]), (10.0, [0.115, 0.136, 0.040, 0.047])] {
        let (g32, d32, r32) = wave_l2(k, 32, "implicit", 1.0, "quintic", false);
        let (g64, d64, r64) = wave_l2(k, 64, "implicit", 1.0, "quintic", false);
        assert!(r32 < 1.0 && r64 < 1.0, "K = {k} should be resolved (h < c t_s)");
        let ok = g32 < bounds[0] && d32 < bounds[1] && g64 < bounds[2] && d64 < bounds[3];
        assert!(ok, "K = {k}: nx = 32: {g32:.4}, {d32:.4}; nx = 64: {g64:.4}, {d64:.4}");
        assert!(g64 < 0.6 * g32 && d64 < 0.6 * d32, "K = {k}: no convergence");
    }
}

/// The Laibe & Price (2012a) over-damping: with h ≫ c_s t_s (K = 1000: h/(c t_s) ≈ 80) the
/// two-fluid wave is damped far too fast (measured L2/A = 0.54 at nx = 32, 0.53 at nx = 64,
/// against a few per cent where resolved), and the run says so.
#[test]
fn dustywave_overdamped_when_h_exceeds_cs_ts() {
    let (g, d, ratio) = wave_l2(1000.0, 32, "implicit", 1.0, "quintic", false);
    assert!(ratio > 10.0);
    assert!(g > 0.4 && d > 0.4, "expected the over-damping artefact, got {g:.3}, {d:.3}");
    let cfg = config(SetupName::Dustywave, &["dust.K=1000", "setup.nx=32"]);
    assert_eq!(simulation(&cfg).overdamped_fraction(), vec![1.0]);
    let cfg = config(SetupName::Dustywave, &["dust.K=1", "setup.nx=32"]);
    assert_eq!(simulation(&cfg).overdamped_fraction(), vec![0.0]);
}

/// The full study quoted in the notes (slow).
#[test]
#[ignore]
fn dustywave_study() {
    for kernel in ["quintic", "cubic"] {
        for k in [1.0, 10.0, 100.0, 1000.0] {
            for nx in [32, 64] {
                wave_l2(k, nx, "implicit", 1.0, kernel, false);
            }
        }
    }
}

/// A pure gas wave (drag off): phase and L2 error per kernel and lattice.
#[test]
#[ignore]
fn gaswave_study() {
    for (nx, extra) in
        [(32usize, "sph.hfact=1.2"), (64, "sph.hfact=1.2"), (64, "setup.lattice=cubic"), (64, "sph.kernel=quintic")]
    {
        for t_end in [0.25, 1.0] {
            let cfg = config(SetupName::Dustywave, &["dust.drag=off", &format!("setup.nx={nx}"), extra]);
            let mut sim = simulation(&cfg);
            run_to(&mut sim, t_end);
            let (eg, _) = dustywave::velocity_l2(&sim);
            // phase: fit v_g ~ a sin kx + b cos kx
            let (mut s, mut c) = (0.0, 0.0);
            for i in 0..sim.particles.len() {
                let x = sim.particles.x[i][0];
                s += sim.particles.v[i][0] * (2.0 * std::f64::consts::PI * x).sin();
                c += sim.particles.v[i][0] * (2.0 * std::f64::consts::PI * x).cos();
            }
            let n = sim.particles.len() as f64 / 2.0;
            let e = dustywave::exact(&cfg, 0.25, t_end);
            eprintln!(
                "gas wave nx={nx} {extra} t={t_end}: L2/A = {eg:.4}; fit sin {:.4e} cos {:.4e}; exact v(0.25) {:.4e}",
                s / n,
                c / n,
                e[1]
            );
        }
    }
}

/// Mid-point reconstruction (Price & Laibe 2020) removes most of the over-damping where
/// h > c_s t_s. Measured L2/A (v_g, v_d) at nx = 32, t = 1, quintic:
/// analytic, K = 100: 0.265, 0.272 without, 0.0296, 0.0283 with; K = 1000: 0.296, 0.296
/// without, 0.0318, 0.0316 with. Implicit (S frozen over the step), K = 100: 0.432, 0.439
/// without, 0.077, 0.078 with; K = 1000: 0.539 without, 0.305 with.
#[test]
fn dustywave_reconstruction_removes_overdamping() {
    let l2 = |k: f64, scheme: &str, rec: bool| {
        let (g, d, _) = wave_l2(k, 32, scheme, 1.0, "quintic", rec);
        (g, d)
    };
    let (g0, d0) = l2(1000.0, "analytic", false);
    let (g1, d1) = l2(1000.0, "analytic", true);
    eprintln!("K = 1000, analytic: L2/A without reconstruction {g0:.4}, {d0:.4}; with {g1:.4}, {d1:.4}");
    assert!(g0 > 0.2 && d0 > 0.2, "the over-damping should show without reconstruction");
    assert!(g1 < 0.042 && d1 < 0.042, "reconstructed: {g1:.4}, {d1:.4}");
    assert!(g1 < 0.2 * g0 && d1 < 0.2 * d0);
    let (g0, d0) = l2(100.0, "implicit", false);
    let (g1, d1) = l2(100.0, "implicit", true);
    eprintln!("K = 100, implicit: L2/A without reconstruction {g0:.4}, {d0:.4}; with {g1:.4}, {d1:.4}");
    assert!(g1 < 0.3 * g0 && d1 < 0.3 * d0, "implicit: reconstruction should help");
}

#[test]
#[ignore]
fn reconstruction_study() {
    for (k, scheme) in [(1000.0, "implicit"), (100.0, "implicit"), (100.0, "analytic"), (1000.0, "analytic")] {
        for rec in [false, true] {
            wave_l2(k, 32, scheme, 1.0, "quintic", rec);
        }
    }
}
