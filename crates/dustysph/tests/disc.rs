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
/// force 0.76 → 0.04 c_s²/h) and the rotation balanced on the SPH forces in groups of 64:
/// radial +0.008 / +0.008 / +0.003 of the pressure term in the annuli 30–45 / 45–65 / 65–90 au
/// (with the model's rotation alone +0.03 / +0.006 / -0.12; without the pressure correction
/// +1, with a factor 2 in it ±0.5); vertical +0.005 / +0.003 / +0.001 (unrelaxed: -0.13 each,
/// the SPH density of a Gaussian smoothed over h ≈ 0.6–1 H being flatter at the midplane).
/// Unrelaxed, the per-particle force error of the placement has an rms of about c_s²/h, as
/// large as Ω²H.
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
        assert!(radial.abs() < 0.05, "radial balance off by {radial} of the pressure term");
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
/// α = 0.3, β = 0 (α_SS ≈ α h/(10 H) ≈ 0.02–0.04). 6000 particles, relaxed start with the
/// rotation balanced on the SPH forces, annuli 30–45 and 45–65 au. Measured: thickness
/// +0.060 / +0.072 H, mass -6.7% / +0.2%; with the original viscosity (α = 0.1, β = 0,
/// approaching pairs) +0.40 / +0.36 H and -3.3% / -1.5%. (Before the rotation was balanced on
/// the SPH forces: +0.065 / +0.058 H, -5.8% / -4.2% with the disc viscosity, -8.3% / -4.5%
/// with the original.) The mass changes are the drain into the sink at the inner edge (10 au),
/// whose rarefaction crosses the disc at c_s within these 63 inner orbits, not viscous
/// spreading: t / t_visc ≈ 0.01 at 37 au for α_SS = 0.03. Bounds: thickness within 0.1 H and
/// at most 0.3 of the original's thickening; mass within 10% (the drain).
#[test]
fn gas_disc_stays_in_equilibrium_with_disc_viscosity() {
    let disc = two_orbits(&["viscosity.all_pairs=true", "viscosity.alpha=0.3"]);
    let original = two_orbits(&[]);
    eprintln!("disc viscosity {disc:.3?}; original {original:.3?}");
    for (k, (d, o)) in disc.iter().zip(&original).enumerate() {
        assert!(d.1.abs() < 0.1, "annulus {k}: thickness changes by {:.3} H", d.1);
        assert!(d.1.abs() < 0.3 * o.1.abs(), "annulus {k}: thickening {:.3} H vs original {:.3} H", d.1, o.1);
        assert!(
            d.0.abs() < 0.1 && o.0.abs() < 0.1,
            "annulus {k}: mass change {:.3} (original viscosity {:.3})",
            d.0,
            o.0
        );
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

/// Radial position, radial velocity and height of particle i.
fn cylindrical(p: &Particles, i: usize) -> (f64, f64, f64) {
    let r = (p.x[i][0].powi(2) + p.x[i][1].powi(2)).sqrt();
    (r, (p.x[i][0] * p.v[i][0] + p.x[i][1] * p.v[i][1]) / r, p.x[i][2])
}

/// One measurement, annulus by annulus, of species k's radial drift: `[v_R,d, v_R,g, NSH with
/// the gas's measured state, NSH with the model's η, St, gas headwind / model]` (means).
///
/// The gas's state is measured on the gas particles of the annulus within H/2 of the midplane:
/// its mean radial velocity v_R,g (the viscous inflow and whatever the gas does) and its mean
/// azimuthal offset from the circular speed δv_φ,g (−η v_K/2 in the model). The prediction at
/// each dust particle, with its local Stokes number St (the stopping time in the model's gas at
/// its R and z) and dust-to-gas ratio D, is the steady linear solution of PHYSICS.md §8.5,
/// `v_R,d = [2 St δv_φ,g + (1 + D) v_R,g] / [St² + (1 + D)²]` (with the model: `δv_φ,g = −η v_K/2`
/// at the particle's height and `v_R,g` the measured inflow).
fn drift_sample(sim: &dustysph::Simulation, cfg: &dustysph::config::Config, k: usize, edges: &[f64]) -> Vec<[f64; 6]> {
    use dustysph::drag::stopping_time;
    let model = DiscModel::from_config(cfg);
    let annulus = |r: f64| (0..edges.len() - 1).find(|&a| r >= edges[a] && r < edges[a + 1]);
    // per annulus: Σ v_R,g, Σ δv_φ,g, Σ headwind / model headwind, count
    let mut gas = vec![[0.0f64; 4]; edges.len() - 1];
    let g = &sim.particles;
    for i in 0..g.len() {
        let (r, v_r, z) = cylindrical(g, i);
        if let Some(a) = annulus(r).filter(|_| z.abs() < 0.5 * model.scale_height(r)) {
            let v_phi = (g.x[i][0] * g.v[i][1] - g.x[i][1] * g.v[i][0]) / r;
            let v_c = model.circular_speed(r, z, false);
            let dv_phi = v_phi - v_c;
            gas[a] = [
                gas[a][0] + v_r,
                gas[a][1] + dv_phi,
                gas[a][2] + dv_phi / (-0.5 * model.eta_at(r, z, false) * v_c),
                gas[a][3] + 1.0,
            ];
        }
    }
    let (prm, grain) = (cfg.drag_params(), cfg.grains()[k]);
    let d_each = cfg.setup.dust_to_gas / cfg.dust.species.len() as f64;
    let p = &sim.dust[k].particles;
    let mut out = vec![[0.0; 7]; edges.len() - 1];
    for i in 0..p.len() {
        let (r, v_r, z) = cylindrical(p, i);
        let Some(a) = annulus(r) else { continue };
        let n_g = gas[a][3].max(1.0);
        let (v_rg, dv_phig) = (gas[a][0] / n_g, gas[a][1] / n_g);
        let d = model.dust_to_gas_at(r, z, d_each, cfg.setup.dust_height_ratio);
        let rho_g = model.density(r, z);
        let (t_s, _) = stopping_time(&prm, &grain, rho_g, d * rho_g, model.sound_speed(r), 0.0);
        let v_c = model.circular_speed(r, z, false);
        let st = t_s * v_c / r;
        let den = st * st + (1.0 + d).powi(2);
        let from_gas = (2.0 * st * dv_phig + (1.0 + d) * v_rg) / den;
        let from_model = (-st * model.eta_at(r, z, false) * v_c + (1.0 + d) * v_rg) / den;
        let o = &mut out[a];
        *o = [
            o[0] + v_r,
            o[1] + v_rg,
            o[2] + from_gas,
            o[3] + from_model,
            o[4] + st,
            o[5] + gas[a][2] / n_g,
            o[6] + 1.0,
        ];
    }
    out.iter().map(|o| std::array::from_fn(|c| o[c] / o[6])).collect()
}

/// Radial drift of dust against the Nakagawa–Sekiya–Hayashi solution (PHYSICS.md §8.5) for
/// Stokes numbers 0.1–10: three species (0.9 mm, 9 mm, 9 cm; Epstein drag; St ≈ 0.1, 1, 10 at
/// 60 au, rising ∝ R) in one gas disc (30–100 au, 8000 particles, Σ ∝ 1/R, star as a potential,
/// no self-gravity, disc viscosity α = 0.3 on all pairs), the dust in a settled layer (H_d =
/// 0.1 H, so that η is the midplane's) at a dust-to-gas ratio of 1e-3 per species (test
/// particles), started in the NSH equilibrium with the gas's relaxed rotation; the drag with
/// the gas density at the dust particle (`dust.gas_density = "dust_site"`) and the mid-point
/// reconstruction (`dust.reconstruct`). Means over 11 samples in one orbit at 60 au, in four
/// annuli 40–80 au, where the disc is resolved (h ≈ 0.8 H; more than 2h from the edges: in
/// 80–90 au, within 2h of the outer edge, all species drift 45–60% too fast as the edge's
/// rarefaction runs in).
///
/// Measured: the drift relative to the gas, `v_R,d − v_R,g`, against NSH with the gas's
/// measured headwind and inflow (see `drift_sample`) in 40–50 / 50–60 / 60–70 / 70–80 au:
/// St ≈ 0.1: −0.07 / +0.04 / +0.03 / −0.06; St ≈ 1: −0.05 / −0.05 / −0.09 / −0.13;
/// St ≈ 10: −0.10 / +0.01 / −0.05 / −0.09; against NSH with the model's η at the particles'
/// heights: within 0.11 everywhere (the gas's headwind is 1.07–1.15 of the model's).
/// Bounds 0.15 and 0.2; a factor 2 in St or η fails them.
///
/// Without the reconstruction the St ≈ 0.1 dust, over-damped (h/H ≈ 0.8 ≫ St, the two-fluid
/// resolution criterion of §2.5), drifts up to 29% too fast in 40–60 au (St ≈ 1 and 10 still
/// within 0.11). With the gas particle's own density in the pair (`"pair"`, Laibe & Price
/// 2012a, Phantom) the drift of St ≈ 1 and 10 is 15–40% too slow, and no better at 16,000 or
/// 32,000 particles within one orbit's noise: the pair weights are then the gas *masses*, and
/// in a radial density gradient the mass-weighted mean gas velocity over the kernel is that of
/// the inner, faster-rotating side (`drag::GasDensity`); with constant t_s, where the weights
/// are volumes, the drift of St ≈ 1 is within +0.07–0.27 of NSH with the same gas.
#[test]
fn dust_drifts_at_the_nsh_speed() {
    let cfg = config(
        SetupName::Disc,
        &[
        "setup.n_gas=8000",
        "setup.n_dust=3000",
        "setup.R_in=30.0",
        "setup.accretion_radius=1.0",
        "setup.star=\"potential\"",
        "gravity.self_gravity=false",
        "viscosity.all_pairs=true",
        "viscosity.alpha=0.3",
        "setup.dust_to_gas=0.003",
        "setup.dust_height_ratio=0.1",
        "setup.dust_velocity=\"nsh\"",
        "dust.gas_density=\"dust_site\"",
        "dust.reconstruct=true",
        "dust.species=[{grain_size=\"0.9 mm\", grain_density=\"2.4 g/cm^3\"}, {grain_size=\"9 mm\", grain_density=\"2.4 g/cm^3\"}, {grain_size=\"9 cm\", grain_density=\"2.4 g/cm^3\"}]",
        ],
    );
    let mut sim = simulation(&cfg);
    let edges = [40.0, 50.0, 60.0, 70.0, 80.0];
    let orbit = 2.0 * std::f64::consts::PI * 60f64.powf(1.5);
    let samples = 10;
    let mut sums = vec![vec![[0.0; 6]; edges.len() - 1]; 3];
    for s in 0..=samples {
        run_to(&mut sim, orbit * s as f64 / samples as f64);
        for (k, sum) in sums.iter_mut().enumerate() {
            for (a, v) in drift_sample(&sim, &cfg, k, &edges).iter().enumerate() {
                for c in 0..6 {
                    sum[a][c] += v[c] / (samples + 1) as f64;
                }
            }
        }
    }
    eprintln!("{} updates", sim.updates);
    let (mut worst, mut worst_model): (f64, f64) = (0.0, 0.0);
    for (k, sum) in sums.iter().enumerate() {
        for (a, v) in sum.iter().enumerate() {
            let (rel, rel_gas, rel_model) = (v[0] - v[1], v[2] - v[1], v[3] - v[1]);
            let (err, err_model) = (rel / rel_gas - 1.0, rel / rel_model - 1.0);
            eprintln!(
                "species {k} R [{}, {}): St {:.3}: v_R,d - v_R,g {rel:+.3e}; NSH with the gas {rel_gas:+.3e} (error {err:+.3}), with the model's eta {rel_model:+.3e} (error {err_model:+.3}); gas headwind / model {:.3}",
                edges[a], edges[a + 1], v[4], v[5]
            );
            worst = worst.max(err.abs());
            worst_model = worst_model.max(err_model.abs());
        }
    }
    assert!(worst < 0.15, "the drift relative to the gas is off by up to {worst:.3} of the NSH prediction");
    assert!(worst_model < 0.2, "the drift is off by up to {worst_model:.3} of NSH with the model's eta");
}

/// Height after time `t` of a single grain released at rest at height `z0` and radius `r` in
/// the model's gas (star's vertical gravity, Epstein/Stokes drag in ρ(R, z); RK4 with 200 steps
/// per stopping time or per 1/Ω, whichever is shorter).
fn settled_height(cfg: &dustysph::config::Config, k: usize, r: f64, z0: f64, t: f64) -> f64 {
    use dustysph::drag::stopping_time;
    let model = DiscModel::from_config(cfg);
    let (prm, grain) = (cfg.drag_params(), cfg.grains()[k]);
    let d = cfg.setup.dust_to_gas / cfg.dust.species.len() as f64;
    let t_s_at = |z: f64, v: f64| {
        let rho = model.density(r, z);
        stopping_time(&prm, &grain, rho, d * rho, model.sound_speed(r), v.abs()).0 * (1.0 + d)
    };
    let rhs = |z: f64, v: f64| (v, -model.m_star * z / (r * r + z * z).powf(1.5) - v / t_s_at(z, v));
    let dt = (t_s_at(0.0, 0.0).min(1.0 / model.omega(r))) / 200.0;
    dustysph::special::rk4(rhs, z0, 0.0, t, (t / dt).ceil() as usize).0
}

/// The dust layer of the disc thins as single grains settle (PHYSICS.md §8.4, §9.3): 1 cm grains
/// overlaid on the gas (St ≈ 0.3 at 10 au to 2.7 at 100 au; settling e-folding times 20–480 yr),
/// 6000 gas + 3000 dust particles, star as a potential, no self-gravity, the original's
/// viscosity. In annuli 20–35 / 35–55 / 55–80 au (by the particles' initial radius), the rms
/// height of the dust against the rms of each particle's single-grain settling height from its
/// own start (RK4 in the model's gas, `settled_height`), in units of H at the annulus centre.
/// Measured (dust / single grains, start 1.01 H):
/// 100 yr: 0.167 / 0.086, 0.147 / 0.128, 0.523 / 0.532;
/// 200 yr: 0.123 / 0.004, 0.232 / 0.218, 0.224 / 0.194;
/// 400 yr: 0.141 / 0.000, 0.088 / 0.051, 0.219 / 0.262 —
/// the St > 1 grains of 35–55 au overshoot the midplane and come back as single grains do.
/// Bound 0.06 H where the vertical structure is resolved; at 20–35 au (h ≈ 1.3 H) the layer
/// stops at 0.12–0.17 H, the floor that the gas's particle noise stirs it to at this
/// resolution (asserted: below 0.2 of the start).
#[test]
fn dust_layer_thins_as_single_grains_settle() {
    let cfg = config(
        SetupName::Disc,
        &["setup.n_gas=6000", "setup.n_dust=3000", "setup.star=\"potential\"", "gravity.self_gravity=false"],
    );
    let mut sim = simulation(&cfg);
    let model = DiscModel::from_config(&cfg);
    let d = &sim.dust[0].particles;
    let start: std::collections::HashMap<u64, (f64, f64)> =
        (0..d.len()).map(|i| (d.id[i], ((d.x[i][0].powi(2) + d.x[i][1].powi(2)).sqrt(), d.x[i][2]))).collect();
    let edges = [20.0, 35.0, 55.0, 80.0];
    for years in [100.0, 200.0, 400.0] {
        let t = years * 2.0 * std::f64::consts::PI;
        run_to(&mut sim, t);
        let mut sums = vec![[0.0f64; 4]; edges.len() - 1];
        let d = &sim.dust[0].particles;
        for i in 0..d.len() {
            let Some(&(r0, z0)) = start.get(&d.id[i]) else { continue };
            let Some(a) = (0..edges.len() - 1).find(|&a| r0 >= edges[a] && r0 < edges[a + 1]) else { continue };
            let z_ref = settled_height(&cfg, 0, r0, z0, t);
            sums[a] =
                [sums[a][0] + d.x[i][2].powi(2), sums[a][1] + z_ref * z_ref, sums[a][2] + z0 * z0, sums[a][3] + 1.0];
        }
        for (a, s) in sums.iter().enumerate() {
            let h = model.scale_height(0.5 * (edges[a] + edges[a + 1]));
            let (rms, rms_ref, rms0) = ((s[0] / s[3]).sqrt() / h, (s[1] / s[3]).sqrt() / h, (s[2] / s[3]).sqrt() / h);
            eprintln!("t {years} yr R0 in [{}, {}): {} grains, rms z {rms:.3} H (start {rms0:.3} H), single grains {rms_ref:.3} H", edges[a], edges[a + 1], s[3]);
            if a == 0 {
                // h ≈ 1.3 H here: the layer settles onto the resolution's floor
                assert!(rms < 0.2 * rms0, "t = {years} yr, annulus {a}: {rms:.3} H, not settled");
            } else {
                assert!(
                    (rms - rms_ref).abs() < 0.06,
                    "t = {years} yr, annulus {a}: dust layer {rms:.3} H vs single grains {rms_ref:.3} H"
                );
            }
        }
    }
}

/// Mass fraction, rms height / H and rms vertical velocity / c_s in annuli of the gas, and the
/// mass-weighted mean radius of species 0 of the dust relative to the gas's.
fn disc_profile(sim: &dustysph::Simulation, model: &DiscModel, edges: &[f64]) -> Vec<[f64; 3]> {
    let p = &sim.particles;
    let total: f64 = p.m.iter().sum();
    let mut out = vec![[0.0; 4]; edges.len() - 1];
    for i in 0..p.len() {
        let (r, _, z) = cylindrical(p, i);
        if let Some(a) = (0..edges.len() - 1).find(|&a| r >= edges[a] && r < edges[a + 1]) {
            out[a][0] += p.m[i];
            out[a][1] += (z / model.scale_height(r)).powi(2);
            out[a][2] += (p.v[i][2] / model.sound_speed(r)).powi(2);
            out[a][3] += 1.0;
        }
    }
    out.iter().map(|o| [o[0] / total, (o[1] / o[3].max(1.0)).sqrt(), (o[2] / o[3].max(1.0)).sqrt()]).collect()
}

/// The original study's start (`setup.relax = "spheroid"`): a rotating prolate spheroid of gas
/// (axis ratio 1.5, the disc's radial mass profile, each particle with the angular momentum of a
/// circular orbit at its cylindrical radius) around the star collapses and spins down for two
/// orbits at 100 au (α = 1, β = 2 for the collapse's shocks; with the original's α = 0.1 the
/// remnant stays 4 H thick with vertical dispersions of 2.5–2.9 c_s), then the dust is added on
/// it. 3000 gas particles, star as a sink, self-gravity on. How close it ends to the direct
/// setup, in annuli 10–20 / 20–40 / 40–60 / 60–90 / > 90 au — gas mass fraction 0.002 / 0.029
/// / 0.122 / 0.279 / 0.336 (direct 0.111 / 0.222 / 0.222 / 0.333 / 0.111), thickness 0.78 /
/// 0.78 / 1.11 / 1.20 / 2.99 H (direct 0.65 / 0.83 / 0.90 / 0.93 / 1.01), vertical dispersion
/// 0.34 / 0.43 / 0.51 / 0.52 / 2.8 c_s; 10% of the gas accreted by the star. The gas that
/// starts high above the inner disc falls nearly radially, passes inside the accretion radius
/// or shocks at the midplane and splashes outward: the spheroid start leaves the inner disc
/// nearly empty and a hot third of the gas beyond R_out, where the direct start keeps the
/// set-up Σ ∝ 1/R exactly. Asserted: the run starts at t = 0 with its dust and the original's
/// viscosity; star + gas mass conserved to 1e-12; 40–90 au spun down (dispersion < 0.6 c_s,
/// thickness within 35% of the direct disc's).
#[test]
fn spheroid_spins_down_to_a_disc() {
    let sets = ["setup.n_gas=3000", "setup.n_dust=1000"];
    let spheroid_cfg = config(SetupName::Disc, &[sets[0], sets[1], "setup.relax=\"spheroid\""]);
    let direct_cfg = config(SetupName::Disc, &sets);
    let spheroid = simulation(&spheroid_cfg);
    let direct = simulation(&direct_cfg);
    let model = DiscModel::from_config(&direct_cfg);
    let edges = [10.0, 20.0, 40.0, 60.0, 90.0, 1000.0];
    let (s, d) = (disc_profile(&spheroid, &model, &edges), disc_profile(&direct, &model, &edges));
    for a in 0..edges.len() - 1 {
        eprintln!(
            "R in [{}, {}): mass fraction {:.3} (direct {:.3}), thickness {:.3} H (direct {:.3}), vertical dispersion {:.3} c_s (direct {:.3})",
            edges[a], edges[a + 1], s[a][0], d[a][0], s[a][1], d[a][1], s[a][2], d[a][2]
        );
    }
    let (n_dust, t0) = (spheroid.dust[0].particles.len(), spheroid.t);
    let star = spheroid.sinks.m[0];
    let gas: f64 = spheroid.particles.m.iter().sum();
    eprintln!("spun down: {:?}; {n_dust} dust particles at t = {t0}; star {star}, gas {gas}", spheroid.spun_down);
    assert_eq!(
        (t0, n_dust, spheroid.cfg.viscosity.alpha),
        (0.0, 1000, 0.1),
        "the run starts at t = 0 with its dust and the original's viscosity"
    );
    // what the star took is what the gas lost
    assert!((star + gas - 1.01).abs() < 1e-12, "mass: star {star} + gas {gas}");
    for a in 2..4 {
        assert!(s[a][2] < 0.6, "annulus {a}: vertical dispersion {:.3} c_s: not spun down", s[a][2]);
        assert!(
            (s[a][1] / d[a][1] - 1.0).abs() < 0.35,
            "annulus {a}: thickness {:.3} H vs direct {:.3} H",
            s[a][1],
            d[a][1]
        );
    }
    // the dust lies on the gas, with 1% of its mass
    let dust: f64 = spheroid.dust[0].particles.m.iter().sum();
    assert!((dust / gas - 0.01).abs() < 1e-12);
}
