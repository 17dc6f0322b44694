//! Dust settling in a vertical disc column against the single-grain trajectories (PHYSICS.md
//! §8.4; Price & Laibe 2015).
mod common;
use common::*;
use dustysph::config::SetupName;
use dustysph::setups::dustsettle::{column, single_grain_height};

/// Mean |y| of the dust released in the band 1.5H < |y| < 2.5H, against the mean of the
/// single-grain trajectories from the same starting heights, at 0.5, 1 and 1.5 orbits.
fn settle(sets: &[&str]) -> Vec<(f64, f64, f64)> {
    let cfg = config(SetupName::Dustsettle, sets);
    let mut sim = simulation(&cfg);
    let (omega, h, _) = column(&cfg);
    let (grain, prm) = (cfg.grains()[0], cfg.drag_params());
    let d = &sim.dust[0].particles;
    let band: Vec<(u64, f64)> =
        (0..d.len()).filter(|&i| (1.5 * h..2.5 * h).contains(&d.x[i][1].abs())).map(|i| (d.id[i], d.x[i][1])).collect();
    let orbit = 2.0 * std::f64::consts::PI / omega;
    let mut out = Vec::new();
    for f in [0.5, 1.0, 1.5] {
        run_to(&mut sim, f * orbit);
        let d = &sim.dust[0].particles;
        let pos: std::collections::HashMap<u64, f64> = d.id.iter().zip(&d.x).map(|(&id, x)| (id, x[1])).collect();
        let measured = band.iter().map(|(id, _)| pos[id].abs()).sum::<f64>() / band.len() as f64 / h;
        let exact =
            band.iter().map(|&(_, y0)| single_grain_height(&cfg, &grain, &prm, y0, f * orbit).abs()).sum::<f64>()
                / band.len() as f64
                / h;
        eprintln!("{sets:?}: t = {f} orbits: mean |y| of the 2H band {measured:.4} H, single grains {exact:.4} H ({} particles)", band.len());
        out.push((f, measured, exact));
    }
    out
}

/// 1 cm grains (St = 0.084 at the midplane, 0.62 at 2H), 24 particles across 2H (h/(c_s t_s)
/// ≈ 0.3 at 2H: resolved; ≈ 1.2 at the midplane). Measured mean |y| of the band, dust vs
/// single grains: 0.936 / 0.966 H at 0.5 orbit, 0.621 / 0.663 H at 1, 0.527 / 0.483 H at 1.5
/// (settling slows where h > c_s t_s near the midplane: the two-fluid over-damping of
/// PHYSICS.md §2.5). Bound: 0.05 H. Grains of twice the size (twice t_s) would be at a
/// distinctly different height (asserted below).
#[test]
fn dust_settles_like_single_grains() {
    let results = settle(&[]);
    for &(f, measured, exact) in &results {
        assert!((measured - exact).abs() < 0.05, "t = {f} orbits: {measured:.4} H vs {exact:.4} H");
    }
    // the test discriminates: the single-grain height of 2 cm grains from 2H after one orbit
    let cfg = config(SetupName::Dustsettle, &[]);
    let (_, h, _) = column(&cfg);
    let mut grain = cfg.grains()[0];
    grain.size *= 2.0;
    let orbit = 2.0 * std::f64::consts::PI / column(&cfg).0;
    let double = single_grain_height(&cfg, &grain, &cfg.drag_params(), 2.0 * h, orbit) / h;
    let single = single_grain_height(&cfg, &cfg.grains()[0], &cfg.drag_params(), 2.0 * h, orbit) / h;
    eprintln!("from 2H after one orbit: 1 cm {single:.3} H, 2 cm {double:.3} H");
    assert!((double - single).abs() > 0.15);
}
