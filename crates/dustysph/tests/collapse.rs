//! Self-gravitating collapses: the cold uniform sphere against its exact Lagrangian radii
//! (PHYSICS.md §8.9) and the Evrard collapse's energy (§8.8).
mod common;
use common::*;
use dustysph::config::SetupName;
use dustysph::setups::collapse::{cold_collapse_radius_factor, free_fall_time, lagrangian_radii};
use dustysph::Simulation;

const FRACTIONS: [f64; 3] = [0.1, 0.5, 0.9];

fn radii(sim: &Simulation) -> Vec<f64> {
    let t = sim.totals();
    lagrangian_radii(&sim.particles.x, &sim.particles.m, t.com, &FRACTIONS)
}

/// Worst relative error of the 10/50/90% radii against the exact collapse at the times
/// `t/t_ff`, and the largest relative energy error, for `sets`.
fn cold_collapse(sets: &[&str], times: &[f64]) -> (Vec<[f64; 3]>, f64) {
    let cfg = config(SetupName::ColdCollapse, sets);
    let mut sim = simulation(&cfg);
    let r0 = radii(&sim);
    let e0 = energy(&sim);
    let t_ff = free_fall_time(1.0, 1.0);
    let mut errors = Vec::new();
    let mut de: f64 = 0.0;
    for &f in times {
        run_to(&mut sim, f * t_ff);
        let s = cold_collapse_radius_factor(f);
        let r = radii(&sim);
        let e: [f64; 3] = std::array::from_fn(|k| (r[k] / (r0[k] * s) - 1.0).abs());
        de = de.max((energy(&sim) / e0 - 1.0).abs());
        eprintln!(
            "N = {}: t = {f:.2} t_ff: r10/r50/r90 = {:.4}/{:.4}/{:.4}, exact {:.4}/{:.4}/{:.4}, rel err {:.2e}/{:.2e}/{:.2e}, dE/E {de:.2e}",
            sim.particles.len(), r[0], r[1], r[2], r0[0] * s, r0[1] * s, r0[2] * s, e[0], e[1], e[2]
        );
        errors.push(e);
    }
    (errors, de)
}

/// N = 24135 (nx = 32), fixed kernel softening 0.01, against PHYSICS.md §8.9's 1% at 0.9 t_ff
/// for N ≳ 1e4. Measured errors of r10/r50/r90: 3.3e-4/5.1e-5/2.2e-5 at 0.5 t_ff,
/// 3.1e-3/1.7e-3/3.7e-3 at 0.9 t_ff; energy 4.3e-5. At N = 10578 the 90% shell is 2.1% off at
/// 0.9 t_ff (r10, r50: 0.7%): the lattice surface's particles feel 1.5% less than G M(<r)/r² at
/// t = 0, and a force deficit δ delays a shell by δ/2 of t_ff, which at 0.9 t_ff is 3δ in
/// radius. With adaptive softening (h ≈ 0.1 at this N) the ragged edge is softened and the 90%
/// shell lags by 7% (`cold_collapse_study`). A factor 2 in G moves r50 by 40% at 0.5 t_ff.
#[test]
fn cold_collapse_lagrangian_radii() {
    let sets = ["setup.nx=32", "gravity.softening=0.01", "timestep.C_force=0.05"];
    let (errors, de) = cold_collapse(&sets, &[0.5, 0.9]);
    for (e, bound) in errors.iter().zip([2e-3, 1e-2]) {
        for k in 0..3 {
            assert!(e[k] < bound, "Lagrangian radius {} off by {:.3e} > {bound}", FRACTIONS[k], e[k]);
        }
    }
    assert!(de < 1e-3, "energy error {de:.2e}");
}

/// Evrard collapse, N = 3029: total energy through the bounce with adaptive softening and the
/// ζ terms (measured |ΔE/E| ≤ 3e-4 to t = 3; without the ζ terms it drifts by 2%), and the
/// energy curves against the 1D reference of PHYSICS.md §8.8 (3D SPH at this N under-resolves
/// the bounce: peak E_th lower and later).
#[test]
fn evrard_energy() {
    let cfg = config(SetupName::Evrard, &["setup.nx=16"]);
    let mut sim = simulation(&cfg);
    let e0 = energy(&sim);
    let t0 = sim.totals();
    assert!((t0.epot + 2.0 / 3.0).abs() < 0.02, "E_pot(0) = {} vs -2/3", t0.epot);
    assert!((t0.etherm - 0.05).abs() < 1e-12);
    let reference = [
        (0.5, 0.128, 0.076, -0.821),
        (0.8, 0.412, 0.467, -1.496),
        (1.0, 0.273, 1.579, -2.468),
        (1.2, 0.119, 1.427, -2.162),
        (1.5, 0.243, 0.764, -1.623),
    ];
    let mut de: f64 = 0.0;
    let mut eth_max: f64 = 0.0;
    for &(t, ek, eth, ep) in &reference {
        while sim.t < t {
            let dt = sim.dt_next.min(t - sim.t);
            sim.step(dt).unwrap();
            de = de.max((energy(&sim) / e0 - 1.0).abs());
            eth_max = eth_max.max(sim.totals().etherm);
        }
        let tot = sim.totals();
        eprintln!(
            "t = {t}: E_kin {:.3} (ref {ek}), E_th {:.3} (ref {eth}), E_pot {:.3} (ref {ep}); max |dE/E| so far {de:.2e}",
            tot.ekin, tot.etherm, tot.epot
        );
        if t <= 0.5 {
            // before the bounce the collapse is resolved: within 15%
            assert!((tot.epot / ep - 1.0).abs() < 0.15 && (tot.ekin / ek - 1.0).abs() < 0.25, "t = {t}");
        }
    }
    eprintln!("peak E_th {eth_max:.3} (1D reference 1.76)");
    assert!(de < 0.01, "energy not conserved to 1%: {de:.2e}");
    assert!(eth_max > 1.0 && eth_max < 1.8, "peak thermal energy {eth_max}");
}

#[test]
#[ignore]
fn cold_collapse_study() {
    for sets in [
        vec!["setup.nx=24", "gravity.softening=0.01", "timestep.C_force=0.05"],
        vec!["setup.nx=24", "timestep.C_force=0.05"],
    ] {
        eprintln!("{sets:?}");
        cold_collapse(&sets, &[0.5, 0.9]);
    }
}

#[test]
#[ignore]
fn cold_collapse_force_profile() {
    let cfg = config(SetupName::ColdCollapse, &["setup.nx=16", "gravity.softening=0.01"]);
    let sim = simulation(&cfg);
    let p = &sim.particles;
    let mut idx: Vec<usize> = (0..p.len()).collect();
    let r = |i: usize| dustysph::vec3::norm(p.x[i]);
    idx.sort_by(|&a, &b| r(a).total_cmp(&r(b)));
    let mut enclosed = 0.0;
    let mut bins = [(0.0, 0usize); 10];
    for &i in &idx {
        let ri = r(i);
        let ar = -dustysph::vec3::dot(p.a[i], p.x[i]) / ri;
        let ratio = ar * ri * ri / (enclosed + 0.5 * p.m[i]);
        enclosed += p.m[i];
        let b = ((ri * 10.0) as usize).min(9);
        bins[b].0 += ratio;
        bins[b].1 += 1;
    }
    for (k, (s, n)) in bins.iter().enumerate() {
        eprintln!(
            "r in [{:.1},{:.1}): a_r r^2 / M(<r) = {:.4} ({n})",
            k as f64 / 10.0,
            (k + 1) as f64 / 10.0,
            s / *n as f64
        );
    }
}

/// A Plummer sphere (N = 2000, a = M = G = 1, adaptive softening) stays in equilibrium for
/// 10 time units (about 6 crossing times at the half-mass radius): measured worst drifts of
/// r10/r50/r90 3.8%/1.3%/2.6% (sampling noise of 2000 particles: the same radii differ by
/// 4–6% between seeds), virial ratio 0.99–1.003, energy conserved to 1.3e-4. The sampled
/// energy is within 5% of -3π/64 (1% at N = 20000, `plummer_sampling_study`).
#[test]
fn plummer_sphere_stays_in_equilibrium() {
    use dustysph::setups::plummer;
    let cfg = config(SetupName::Plummer, &["setup.n_gas=2000"]);
    let mut sim = simulation(&cfg);
    let r0 = radii(&sim);
    let e0 = energy(&sim);
    let t0 = sim.totals();
    eprintln!(
        "Plummer t = 0: E = {e0:.4} (analytic {:.4}), 2T/|W| = {:.3}",
        plummer::total_energy(1.0, 1.0),
        2.0 * t0.ekin / t0.epot.abs()
    );
    let mut worst = [0.0f64; 3];
    for t in [2.5, 5.0, 7.5, 10.0] {
        run_to(&mut sim, t);
        let r = radii(&sim);
        let tot = sim.totals();
        for k in 0..3 {
            worst[k] = worst[k].max((r[k] / r0[k] - 1.0).abs());
        }
        eprintln!(
            "t = {t}: r10/r50/r90 = {:.3}/{:.3}/{:.3} (t = 0: {:.3}/{:.3}/{:.3}), 2T/|W| = {:.3}, dE/E = {:.2e}",
            r[0],
            r[1],
            r[2],
            r0[0],
            r0[1],
            r0[2],
            2.0 * tot.ekin / tot.epot.abs(),
            energy(&sim) / e0 - 1.0
        );
    }
    assert!((e0 / plummer::total_energy(1.0, 1.0) - 1.0).abs() < 0.05);
    assert!((energy(&sim) / e0 - 1.0).abs() < 5e-3);
    for k in 0..3 {
        assert!(worst[k] < [0.12, 0.05, 0.05][k], "Lagrangian radius {} drifted by {:.3}", FRACTIONS[k], worst[k]);
    }
}

#[test]
#[ignore]
fn plummer_sampling_study() {
    for (n, seed) in [(2000, 1), (2000, 2), (2000, 3), (20000, 1)] {
        let cfg = config(SetupName::Plummer, &[&format!("setup.n_gas={n}"), &format!("setup.seed={seed}")]);
        let ic = dustysph::setups::build(&cfg).unwrap();
        let p = &ic.particles;
        let r = lagrangian_radii(&p.x, &p.m, [0.0; 3], &[0.1, 0.5, 0.9]);
        let t: f64 = p.v.iter().zip(&p.m).map(|(v, m)| 0.5 * m * dustysph::vec3::dot(*v, *v)).sum();
        eprintln!(
            "N = {n} seed {seed}: r10/r50/r90 = {:.3}/{:.3}/{:.3} (untruncated 0.524/1.305/3.706), T = {t:.4} (0.1473)",
            r[0], r[1], r[2]
        );
    }
}

/// Gas and dust (drag off) share a cold uniform sphere half and half: both collapse together on
/// the exact solution, so dust feels and sources gravity like gas (were dust not a source, the
/// gas would fall with half the mass, √2 slower; were it not feeling gravity, it would stay).
#[test]
fn gas_and_dust_collapse_together() {
    use dustysph::particles::{NewParticle, Particles};
    use dustysph::setups::InitialConditions;
    let mut cfg =
        config(SetupName::ColdCollapse, &["gravity.softening=0.02", "dust.drag=off", "timestep.C_force=0.05"]);
    let mut t = toml::Table::new();
    dustysph::config::apply_override(&mut t, "dust.species=[{grain_size=\"1 mm\"}]").unwrap();
    cfg.apply_table(&t).unwrap();
    let (pts, vol) =
        dustysph::setups::lattice::fill_box([-1.0; 3], [1.0; 3], 16, dustysph::config::Lattice::ClosePacked);
    let inside: Vec<_> = pts.into_iter().filter(|x| dustysph::vec3::norm(*x) < 1.0).collect();
    let m = 0.5 / inside.len() as f64;
    let (mut gas, mut dust) = (Particles::default(), Particles::default());
    let shift = 0.5 * vol.cbrt();
    for x in &inside {
        gas.push(NewParticle { x: *x, v: [0.0; 3], m, h: 1.2 * vol.cbrt(), u: 0.0, fixed: false });
        let xd = [x[0] + shift * 0.3, x[1] + shift * 0.2, x[2] + shift * 0.1];
        dust.push(NewParticle { x: xd, v: [0.0; 3], m, h: 1.2 * vol.cbrt(), u: 0.0, fixed: false });
    }
    let domain = dustysph::domain::Domain::open([-1.0; 3], [1.0; 3]);
    let ic = InitialConditions::new(gas, vec![dust], domain);
    let mut sim = Simulation::new(cfg, ic).unwrap();
    let centre = sim.totals().com;
    let r_of = |p: &Particles| lagrangian_radii(&p.x, &p.m, centre, &[0.5])[0];
    let (g0, d0) = (r_of(&sim.particles), r_of(&sim.dust[0].particles));
    let t_ff = free_fall_time(1.0, 1.0);
    run_to(&mut sim, 0.6 * t_ff);
    let s = cold_collapse_radius_factor(0.6);
    let (g1, d1) = (r_of(&sim.particles) / (g0 * s) - 1.0, r_of(&sim.dust[0].particles) / (d0 * s) - 1.0);
    eprintln!("gas + dust collapse at 0.6 t_ff: r50 error gas {g1:.2e}, dust {d1:.2e} (factor {s:.3})");
    assert!(g1.abs() < 5e-3 && d1.abs() < 5e-3);
}
