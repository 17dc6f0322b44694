//! Sod shock tube against the exact Riemann solution (PHYSICS.md §8.6).
mod common;
use common::*;
use dustysph::config::SetupName;
use dustysph::setups::sod;

fn l1_at(nx: usize, gamma: f64) -> f64 {
    let cfg = config(SetupName::Sod, &[&format!("setup.nx={nx}"), &format!("eos.gamma={gamma}")]);
    let mut sim = simulation(&cfg);
    run_to(&mut sim, 0.2);
    let l1 = sod::density_l1(&cfg, &sim.particles, sim.t, 0.5);
    eprintln!("Sod gamma={gamma:.4} nx={nx}: L1(rho) = {l1:.5}, N = {}, steps = {}", sim.particles.len(), sim.step);
    l1
}

/// Measured L1(rho) (close-packed lattice, 8 spacings across, t = 0.2, |x| < 0.5):
/// gamma = 5/3: nx = 32: 0.01421, 64: 0.00876, 128: 0.00632;
/// gamma = 1.4: nx = 32: 0.01303, 64: 0.00948, 128: 0.00756.
/// Thresholds are the measured values + 20%; the ratio bound (measured 0.62 and 0.73) asks
/// for convergence at no less than order ~0.4. A wrong gamma in the EOS or a factor 2 in the
/// pressure force moves the shock by > 0.05 and the L1 error above 0.03.
const L1_COARSE: [f64; 2] = [0.0171, 0.0157];
const L1_FINE: [f64; 2] = [0.0105, 0.0114];

fn check_convergence(gamma: f64, k: usize) {
    let coarse = l1_at(32, gamma);
    let fine = l1_at(64, gamma);
    assert!(coarse < L1_COARSE[k], "gamma {gamma}: L1 at nx=32 is {coarse}");
    assert!(fine < L1_FINE[k], "gamma {gamma}: L1 at nx=64 is {fine}");
    assert!(fine < 0.8 * coarse, "gamma {gamma}: no convergence: {coarse} -> {fine}");
}

#[test]
fn sod_converges_gamma_5_3() {
    check_convergence(5.0 / 3.0, 0);
}

#[test]
fn sod_converges_gamma_1_4() {
    check_convergence(1.4, 1);
}

/// The plateaus of the star region hold the exact values within a few per cent (no
/// post-shock ringing), and the fixed boundary particles never move.
#[test]
fn sod_star_plateaus() {
    let cfg = config(SetupName::Sod, &["setup.nx=64"]);
    let mut sim = simulation(&cfg);
    let fixed_before: Vec<_> = (0..sim.particles.len())
        .filter(|&i| sim.particles.fixed[i])
        .map(|i| (sim.particles.id[i], sim.particles.x[i]))
        .collect();
    run_to(&mut sim, 0.2);
    let r = sod::exact(&cfg);
    for (lo, hi) in [(0.0, 0.12), (0.2, 0.32)] {
        let idx: Vec<usize> = (0..sim.particles.len()).filter(|&i| (lo..hi).contains(&sim.particles.x[i][0])).collect();
        let mean = idx.iter().map(|&i| sim.particles.rho[i]).sum::<f64>() / idx.len() as f64;
        let max_dev = idx.iter().map(|&i| (sim.particles.rho[i] / mean - 1.0).abs()).fold(0.0, f64::max);
        let exact = r.sample(0.5 * (lo + hi) / 0.2).rho;
        eprintln!("plateau [{lo}, {hi}]: mean rho {mean:.4} (exact {exact:.4}), max deviation {max_dev:.3}");
        assert!((mean / exact - 1.0).abs() < 0.04, "plateau [{lo}, {hi}]: {mean} vs {exact}");
        assert!(max_dev < 0.08, "ringing in [{lo}, {hi}]: {max_dev}");
    }
    for (id, x) in fixed_before {
        let i = sim.particles.id.iter().position(|&j| j == id).unwrap();
        assert_eq!(sim.particles.x[i], x, "boundary particle {id} moved");
    }
}

#[test]
#[ignore]
fn sod_profile_debug() {
    for nx in [32usize, 64] {
        let cfg = config(SetupName::Sod, &[&format!("setup.nx={nx}")]);
        let mut sim = simulation(&cfg);
        run_to(&mut sim, 0.2);
        let r = sod::exact(&cfg);
        let mut bins = vec![(0.0, 0.0, 0usize, 0.0); 20];
        for i in 0..sim.particles.len() {
            let x = sim.particles.x[i][0];
            if sim.particles.fixed[i] || x.abs() >= 0.5 {
                continue;
            }
            let b = ((x + 0.5) * 20.0) as usize;
            let ex = r.sample(x / sim.t).rho;
            bins[b].0 += sim.particles.rho[i];
            bins[b].1 += ex;
            bins[b].2 += 1;
            bins[b].3 += (sim.particles.rho[i] - ex).abs();
        }
        for (k, b) in bins.iter().enumerate() {
            let n = b.2.max(1) as f64;
            let xc = -0.5 + (k as f64 + 0.5) / 20.0;
            let ex = r.sample(xc / sim.t);
            let (mut pv, mut pp, mut cnt) = (0.0, 0.0, 0.0);
            for i in 0..sim.particles.len() {
                if ((sim.particles.x[i][0] + 0.5) * 20.0) as usize == k && !sim.particles.fixed[i] {
                    pv += sim.particles.v[i][0];
                    pp += sim.pressure[i];
                    cnt += 1.0;
                }
            }
            eprintln!(
                "nx={nx} x={xc:+.3} rho={:.4} exact={:.4} v={:.4} ({:.4}) P={:.4} ({:.4}) n={}",
                b.0 / n,
                b.1 / n,
                pv / cnt,
                ex.v,
                pp / cnt,
                ex.p,
                b.2
            );
        }
    }
}

/// The resolution study quoted in the notes (slow: `cargo test --release -- --ignored`).
#[test]
#[ignore]
fn sod_resolution_study() {
    for gamma in [5.0 / 3.0, 1.4] {
        for nx in [32, 64, 128] {
            l1_at(nx, gamma);
        }
    }
}
