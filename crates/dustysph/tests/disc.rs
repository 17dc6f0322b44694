//! The science-case disc: equilibrium of the gas disc, and the dust's radial drift against the
//! Nakagawa–Sekiya–Hayashi solution (PHYSICS.md §8.5).
mod common;
use common::*;
use dustysph::config::SetupName;
use dustysph::setups::disc::DiscModel;
use dustysph::Particles;

/// Mass and rms height of the particles in each annulus `[edges[k], edges[k+1])`.
fn annuli(p: &Particles, edges: &[f64]) -> Vec<(f64, f64)> {
    let mut out = vec![(0.0, 0.0, 0usize); edges.len() - 1];
    for i in 0..p.len() {
        let r = (p.x[i][0].powi(2) + p.x[i][1].powi(2)).sqrt();
        if let Some(k) = (0..edges.len() - 1).find(|&k| r >= edges[k] && r < edges[k + 1]) {
            out[k].0 += p.m[i];
            out[k].1 += p.x[i][2].powi(2);
            out[k].2 += 1;
        }
    }
    out.into_iter().map(|(m, z2, n)| (m, (z2 / n.max(1) as f64).sqrt())).collect()
}

/// The disc starts in force balance, annulus by annulus, against the same particles' SPH
/// forces (12,500 gas particles, as the default run): the mean radial residual
/// `a_R + v_φ²/R` against the pressure term `(p + q + 3/2) c_s²/R` that the rotation curve
/// corrects for, and the vertical residual `Σ z a_z / Σ z² Ω²` (0 in hydrostatic balance, -1
/// without pressure). Measured after the default relaxation (50 iterations; median residual
/// force 0.76 → 0.04 c_s²/h): radial +0.03 / +0.006 / -0.12 of the pressure term in the annuli
/// 30–45 / 45–65 / 65–90 au (without the correction the residual is +1, with a factor 2 in it
/// ±0.5); vertical +0.005 / +0.003 / +0.001 (unrelaxed: -0.13 each, the SPH density of a
/// Gaussian smoothed over h ≈ 0.6–1 H being flatter at the midplane). Unrelaxed, the
/// per-particle force error of the placement has an rms of about c_s²/h, as large as Ω²H.
#[test]
fn gas_disc_starts_in_force_balance() {
    let cfg = config(SetupName::Disc, &["setup.n_gas=12500", "setup.n_dust=0", "dust.species=[]"]);
    let sim = simulation(&cfg);
    let model = DiscModel::from_config(&cfg);
    let p = &sim.particles;
    for (a, b) in [(30.0, 45.0), (45.0, 65.0), (65.0, 90.0)] {
        let (mut rad, mut press, mut za, mut zg, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for i in 0..p.len() {
            let r = (p.x[i][0].powi(2) + p.x[i][1].powi(2)).sqrt();
            if !(a..b).contains(&r) {
                continue;
            }
            let (c, s) = (p.x[i][0] / r, p.x[i][1] / r);
            let v_phi = -p.v[i][0] * s + p.v[i][1] * c;
            let a_r = (p.a[i][0] + p.a_ext[i][0]) * c + (p.a[i][1] + p.a_ext[i][1]) * s;
            let cs = model.sound_speed(r);
            rad += a_r + v_phi * v_phi / r;
            press += (model.p + 1.5 + model.q) * cs * cs / r;
            let z = p.x[i][2];
            za += z * (p.a[i][2] + p.a_ext[i][2]);
            zg += z * z * model.omega(r).powi(2);
            n += 1.0;
        }
        let (radial, vertical) = (rad / press, za / zg);
        eprintln!("R in [{a}, {b}): {n} particles, radial residual / pressure term {radial:+.3}, vertical residual {vertical:+.3}");
        assert!(radial.abs() < 0.2, "radial balance off by {radial} of the pressure term");
        assert!(vertical.abs() < 0.03, "vertical balance off by {vertical} of gravity");
    }
    let (before, after) = sim.relaxation.expect("the disc relaxes by default");
    assert!(after < 0.1 * before, "relaxation: median residual {before} -> {after}");
}

/// The gas disc over two orbits at 100 au with the quadratic viscosity term β = 2 (6000
/// particles, relaxed): a study. Measured: β = 2 damps the SPH particle noise of the shear
/// flow (vertical dispersion 0.15 c_s, thickness within 2% of H after one orbit at 8000
/// particles), but at this resolution its viscosity (∝ β h² |∇v|, α_SS of order β (h/H)²)
/// drains the inner disc into the star: the 30–45 au annulus loses 17.5% of its mass in two
/// orbits (+0.10 H thicker). With the original code's β = 0 (the default) the noise is not
/// damped: vertical velocity dispersions reach 0.5–0.7 c_s within one orbit and the annuli
/// thicken by 10–25% per orbit, with global and individual steps alike and more at higher
/// resolution (8000 particles, one orbit: β = 0 +22/+17/+8%, β = 2 +2/+2/-1%, α = 0.5 with
/// β = 0 +5/+6/+1% in 30–45/45–65/65–90 au). Neither the time step (C_cour 0.1, C_ext 0.005),
/// the star (sink or potential), self-gravity nor the viscosity form changes this; the disc
/// viscosity does (`gas_disc_stays_in_equilibrium_with_disc_viscosity`).
#[test]
#[ignore]
fn gas_disc_two_orbits_with_beta_2_study() {
    two_orbits(&["viscosity.beta=2.0"]);
}

/// A gas-only disc stays in vertical equilibrium over two orbits at 100 au (63 at the inner
/// edge) with the disc viscosity of Lodato & Price (2010): the linear term on all pairs,
/// α = 0.3, β = 0 (α_SS ≈ α h/(10 H) ≈ 0.02–0.04). 6000 particles, relaxed start, annuli 30–45
/// and 45–65 au. Measured: thickness +0.065 / +0.058 H, mass -5.8% / -4.2%; with the original
/// viscosity (α = 0.1, β = 0, approaching pairs) +0.39 / +0.32 H and -8.3% / -4.5%. Both lose
/// mass to the inner edge, whose rarefaction and drain into the sink cross the disc at c_s
/// within these 63 inner orbits; the disc viscosity must not drain more (β = 2 drains 17.5%).
/// Bounds: thickness within 0.1 H, at most 0.3 of the original's thickening, mass change no
/// worse than the original's + 1%.
#[test]
fn gas_disc_stays_in_equilibrium_with_disc_viscosity() {
    let disc = two_orbits(&["viscosity.all_pairs=true", "viscosity.alpha=0.3"]);
    let original = two_orbits(&[]);
    eprintln!("disc viscosity {disc:.3?}; original {original:.3?}");
    for (k, (d, o)) in disc.iter().zip(&original).enumerate() {
        assert!(d.1.abs() < 0.1, "annulus {k}: thickness changes by {:.3} H", d.1);
        assert!(d.1.abs() < 0.3 * o.1.abs(), "annulus {k}: thickening {:.3} H vs original {:.3} H", d.1, o.1);
        assert!(d.0.abs() <= o.0.abs() + 0.01, "annulus {k}: mass change {:.3} vs original {:.3}", d.0, o.0);
    }
}

/// Mass change and rms-thickness change (in H) of the annuli 30–45 and 45–65 au over two
/// orbits at 100 au, gas only, 6000 particles, with `extra` settings.
fn two_orbits(extra: &[&str]) -> Vec<(f64, f64)> {
    let mut sets = vec!["setup.n_gas=6000", "setup.n_dust=0", "dust.species=[]"];
    sets.extend_from_slice(extra);
    let cfg = config(SetupName::Disc, &sets);
    let mut sim = simulation(&cfg);
    let model = DiscModel::from_config(&cfg);
    let edges = [30.0, 45.0, 65.0];
    let before = annuli(&sim.particles, &edges);
    run_to(&mut sim, 2.0 * 2.0 * std::f64::consts::PI * 1000.0);
    let after = annuli(&sim.particles, &edges);
    let mut results = Vec::new();
    for k in 0..before.len() {
        let h = model.scale_height(0.5 * (edges[k] + edges[k + 1]));
        let (dm, dz) = (after[k].0 / before[k].0 - 1.0, (after[k].1 - before[k].1) / h);
        eprintln!(
            "R in [{}, {}): mass {dm:+.3}, rms z change {dz:+.3} H ({} updates)",
            edges[k],
            edges[k + 1],
            sim.updates
        );
        results.push((dm, dz));
    }
    results
}
