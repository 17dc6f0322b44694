//! DUSTYBOX against its exact solution, every particle and every step (PHYSICS.md §8.1).
mod common;
use common::*;
use dustysph::config::SetupName;
use dustysph::setups::dustybox;

/// Tolerances for the cubic kernel. The dust lattice slides through the gas lattice (by ~3
/// spacings in 100 steps), and the drag sum over a close-packed lattice at h_fact = 1.2 depends
/// on the offset by ±0.55% (`dustybox_offset_study`, confirmed by a direct lattice sum), on top
/// of the 0.3% SPH density bias of the lattice. Measured worst errors over all cases below:
/// velocities 3.0e-4 (dust at dust-to-gas 0.01), accelerations 1.12e-2, kinetic energy 6.2e-4.
/// Phantom's cubic bounds (1e-4, 3e-3, 1e-4) are therefore not met; its quintic bounds are (see
/// `dustybox_quintic_kernel`). A missing factor 3 or 2 in the drag is off by > 50%.
const TOL: [f64; 5] = [5e-4, 5e-4, 1.5e-2, 1.5e-2, 1e-3];
const NAMES: [&str; 5] = ["gas velocity", "dust velocity", "gas acceleration", "dust acceleration", "kinetic energy"];

/// Run 100 steps of dt = 1e-3; return the largest error of each quantity over all steps.
fn worst_errors(sets: &[&str]) -> [f64; 5] {
    let mut all: Vec<&str> = Vec::new();
    all.extend_from_slice(sets);
    let cfg = config(SetupName::Dustybox, &all);
    let mut sim = simulation(&cfg);
    let mut worst = dustybox::errors(&sim);
    for _ in 0..100 {
        sim.step(1e-3).unwrap();
        let e = dustybox::errors(&sim);
        for k in 0..5 {
            worst[k] = worst[k].max(e[k]);
        }
    }
    eprintln!("dustybox {sets:?}: worst errors {:?}", worst.map(|x| format!("{x:.2e}")));
    worst
}

fn assert_within(worst: [f64; 5], what: &str) {
    for k in 0..5 {
        assert!(worst[k] < TOL[k], "{what}: {} error {:.3e} > {:.1e}", NAMES[k], worst[k], TOL[k]);
    }
}

#[test]
fn dustybox_explicit_constant_k() {
    assert_within(worst_errors(&[]), "explicit, K = 0.35");
}

#[test]
fn dustybox_explicit_constant_ts_and_low_dust_to_gas() {
    assert_within(worst_errors(&["dust.drag=constant_ts", "dust.t_s=0.5", "setup.dust_to_gas=0.01"]), "constant t_s");
}

#[test]
fn dustybox_explicit_three_species() {
    let sets = ["dust.species=[{grain_size=\"1 um\"}, {grain_size=\"1 mm\"}, {grain_size=\"1 m\", grain_density=\"2.4 g/cm^3\"}]"];
    assert_within(worst_errors(&sets), "three species");
}

#[test]
fn dustybox_quintic_kernel() {
    // Phantom's tighter quintic tolerances
    let worst = worst_errors(&["sph.kernel=quintic"]);
    let tol = [2.5e-5, 1e-5, 3.3e-4, 3.3e-4, 1e-5];
    for k in 0..5 {
        assert!(worst[k] < tol[k], "quintic: {} error {:.3e}", NAMES[k], worst[k]);
    }
}

/// The negative twin: with the drag switched off in the code but not in the reference, the
/// check must fail.
#[test]
fn dustybox_check_fails_without_drag() {
    let cfg = config(SetupName::Dustybox, &[]);
    let mut off = cfg.clone();
    off.dust.drag = dustysph::drag::DragLaw::Off;
    let ic = dustysph::setups::build(&off).unwrap();
    let mut sim = dustysph::Simulation::new(off, ic).unwrap();
    for _ in 0..100 {
        sim.step(1e-3).unwrap();
    }
    sim.cfg = cfg; // judge against the solution with drag
    let e = dustybox::errors(&sim);
    assert!(e[1] > 10.0 * TOL[1], "dust velocity error {:.3e} should fail the check without drag", e[1]);
}

/// The drag on the dust at t = 0 as the dust lattice is offset along x through one spacing.
#[test]
#[ignore]
fn dustybox_offset_study() {
    let cfg = config(SetupName::Dustybox, &[]);
    for k in 0..=10 {
        let mut ic = dustysph::setups::build(&cfg).unwrap();
        let shift = k as f64 / 10.0 / 24.0;
        for x in ic.dust[0].x.iter_mut() {
            x[0] += shift;
        }
        let sim = dustysph::Simulation::new(cfg.clone(), ic).unwrap();
        let (_, _, _, ad) = dustybox::exact(&cfg, 0.0);
        let p = &sim.dust[0].particles;
        let (amin, amax) =
            p.a.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), a| (lo.min(a[0]), hi.max(a[0])));
        let hmean = p.h.iter().sum::<f64>() / p.len() as f64;
        let rmean = p.rho.iter().sum::<f64>() / p.len() as f64;
        eprintln!(
            "shift {:.1}: a_d/exact in [{:.4}, {:.4}], h = {hmean:.5}, rho = {rmean:.5}",
            k as f64 / 10.0,
            amin / ad,
            amax / ad
        );
    }
}

/// The Laibe & Price (2012a) criterion: strong drag (t_s = 5.7e-4, c_s t_s << h) is flagged
/// for every gas particle, weak drag (t_s = 1.43) for none.
#[test]
fn overdamping_diagnostic() {
    let strong = simulation(&config(SetupName::Dustybox, &["dust.K=1000", "timestep.dt_fixed=1e-4"]));
    assert_eq!(strong.overdamped_fraction(), vec![1.0]);
    let weak = simulation(&config(SetupName::Dustybox, &[]));
    assert_eq!(weak.overdamped_fraction(), vec![0.0]);
    // and a fixed step above the explicit drag limit is refused
    let cfg = config(SetupName::Dustybox, &["dust.K=1000"]);
    let err = dustysph::Simulation::new(cfg.clone(), dustysph::setups::build(&cfg).unwrap()).err().unwrap();
    assert!(err.to_string().contains("timestep.dt_fixed"), "{err}");
}

/// Worst velocity errors (gas, dust; relative to dv0) over `steps` steps of dt = 1e-3 (well
/// inside the gas Courant limit) with the analytic (exponential) scheme and K set so that
/// dt / t_relax = `ratio`, t_relax = 1/λ the mixture's relaxation time.
fn analytic_errors(ratio: f64, steps: usize, sets: &[&str]) -> (f64, f64) {
    let dt = 1e-3;
    let mut all = vec!["dust.integration=analytic", "timestep.dt_fixed=1e-3"];
    all.extend_from_slice(sets);
    let mut cfg = config(SetupName::Dustybox, &all);
    let n = cfg.dust.species.len() as f64;
    let rho_s = cfg.setup.rho0 * cfg.setup.dust_to_gas / n;
    cfg.dust.K = ratio / (dt * (1.0 / rho_s + n / cfg.setup.rho0));
    let mut sim = simulation(&cfg);
    let (mut eg, mut ed) = (0.0f64, 0.0f64);
    for _ in 0..steps {
        sim.step(dt).unwrap();
        let e = dustybox::errors(&sim);
        eg = eg.max(e[0]);
        ed = ed.max(e[1]);
    }
    eprintln!("analytic dt/t_s = {ratio} {sets:?}: worst velocity errors gas {eg:.2e}, dust {ed:.2e}");
    (eg, ed)
}

/// The analytic scheme relaxes a uniform mixture exactly for any dt/t_s, up to the lattice-sum
/// error of the drag (see TOL): measured worst velocity errors 1.1e-3 (cubic), 2.2e-3 for the
/// dust at dust-to-gas 0.01, 1.2e-4 (quintic), for dt/t_s from 0.1 to 1000; with three species
/// (the coupled system's exponential, `dust.analytic_form = "auto"`) 1.7e-4, and with one species
/// in that operator form the same as the pair form.
#[test]
fn dustybox_analytic_any_step() {
    let three = "dust.species=[{grain_size=1e-14}, {grain_size=1e-13}, {grain_size=1e-12}]";
    for ratio in [0.1, 1.0, 10.0, 100.0, 1000.0] {
        for sets in [
            &[][..],
            &["setup.dust_to_gas=0.01"][..],
            &["sph.kernel=quintic"][..],
            &[three][..],
            &["dust.analytic_form=operator"][..],
        ] {
            let (eg, ed) = analytic_errors(ratio, 10, sets);
            let tol = if sets.contains(&"sph.kernel=quintic") { 5e-4 } else { 4e-3 };
            assert!(eg < tol && ed < tol, "dt/t_s = {ratio} {sets:?}: errors {eg:.2e}, {ed:.2e}");
        }
    }
}

/// Several species relaxed pair by pair (`dust.analytic_form = "pair"`): each pair relaxes as if
/// alone, so the gas overshoots when dt/t_s is not small: measured 3.3e-3 at dt/t_s = 0.1,
/// 4.9e-2 at 1, 0.25 at 10 to 1000 (the operator form: 1.7e-4 at most). Must fail the bound.
#[test]
fn analytic_pair_form_is_inexact_for_several_species() {
    let three = "dust.species=[{grain_size=1e-14}, {grain_size=1e-13}, {grain_size=1e-12}]";
    let (eg, _) = analytic_errors(10.0, 10, &[three, "dust.analytic_form=pair"]);
    assert!(eg > 0.1, "the pair form was expected to miss the coupled relaxation: {eg:.2e}");
    let (eg, _) = analytic_errors(10.0, 10, &[three]);
    assert!(eg < 1e-3, "the operator form should be exact: {eg:.2e}");
}

/// Worst velocity errors over 10 steps of the implicit scheme at dt / t_relax = `ratio`, against
/// the backward-Euler solution of the continuum box, `Δv_n = Δv0 (1 + λ dt)^-n` (PHYSICS.md
/// §8.1: the scheme is first order; its decay factor differs from e^{-λ dt} by design).
fn implicit_errors(ratio: f64, sets: &[&str]) -> (f64, f64) {
    let dt = 1e-3;
    let mut all = vec!["dust.integration=implicit", "timestep.dt_fixed=1e-3"];
    all.extend_from_slice(sets);
    let mut cfg = config(SetupName::Dustybox, &all);
    let n = cfg.dust.species.len() as f64;
    let (rho_g, rho_s) = (cfg.setup.rho0, cfg.setup.rho0 * cfg.setup.dust_to_gas / n);
    let lambda = ratio / dt;
    cfg.dust.K = lambda / (1.0 / rho_s + n / rho_g);
    let mut sim = simulation(&cfg);
    let rho = rho_g + n * rho_s;
    let v_cm = n * rho_s * cfg.setup.dv0 / rho;
    let (mut eg, mut ed) = (0.0f64, 0.0f64);
    for step in 1..=10 {
        sim.step(dt).unwrap();
        let dv = cfg.setup.dv0 * (1.0 + lambda * dt).powi(-step);
        let (vg, vd) = (v_cm - n * rho_s / rho * dv, v_cm + rho_g / rho * dv);
        for v in &sim.particles.v {
            eg = eg.max((v[0] - vg).abs() / cfg.setup.dv0);
        }
        for d in &sim.dust {
            for v in &d.particles.v {
                ed = ed.max((v[0] - vd).abs() / cfg.setup.dv0);
            }
        }
    }
    eprintln!(
        "implicit dt/t_s = {ratio} {sets:?}: worst velocity errors gas {eg:.2e}, dust {ed:.2e}, {} re-evaluations",
        sim.reevaluations
    );
    (eg, ed)
}

/// The implicit scheme is stable and matches the backward-Euler solution of the box for
/// dt/t_s = 0.1 to 1000, one species (dust-to-gas 1 and 0.01) and three species at once, up to
/// the drag's lattice-sum error (see TOL).
#[test]
fn dustybox_implicit_any_step() {
    let three = "dust.species=[{grain_size=1e-14}, {grain_size=1e-13}, {grain_size=1e-12}]";
    for ratio in [0.1, 1.0, 10.0, 100.0, 1000.0] {
        for sets in [&[][..], &["setup.dust_to_gas=0.01"][..], &[three][..], &["sph.kernel=quintic"][..]] {
            let (eg, ed) = implicit_errors(ratio, sets);
            let tol = if sets.contains(&"sph.kernel=quintic") { 5e-4 } else { 4e-3 };
            assert!(eg < tol && ed < tol, "dt/t_s = {ratio} {sets:?}: errors {eg:.2e}, {ed:.2e}");
        }
    }
}

/// Worst relative velocity errors of the non-linear (Epstein + Kwok) dustybox against the exact
/// solution `Δv(t) = 1/(√a sinh(arsinh(1/(√a Δv0)) + t/τ0))`, `a = 9π/(128 c²)` (PHYSICS.md §8.1),
/// starting at Mach 3.
fn nonlinear_errors(speed: &str, scheme: &str) -> f64 {
    let cfg = config(
        SetupName::Dustybox,
        &[
            "dust.drag=epstein",
            "dust.species=[{grain_size=1e-3, grain_density=320.0}]",
            "setup.dv0=3.0",
            &format!("dust.drag_speed={speed}"),
            &format!("dust.integration={scheme}"),
        ],
    );
    let mut sim = simulation(&cfg);
    let (rho_g, rho_d) = (1.0, 1.0);
    let rho = rho_g + rho_d;
    let tau0 = 320.0 * 1e-3 / (rho * (8.0 / std::f64::consts::PI).sqrt());
    let a = 9.0 * std::f64::consts::PI / 128.0;
    let dv0 = 3.0;
    let v_cm = rho_d * dv0 / rho;
    let mut worst = 0.0f64;
    for _ in 0..100 {
        sim.step(1e-3).unwrap();
        let dv = 1.0 / (a.sqrt() * ((1.0 / (a.sqrt() * dv0)).asinh() + sim.t / tau0).sinh());
        let (vg, vd) = (v_cm - rho_d / rho * dv, v_cm + rho_g / rho * dv);
        for v in &sim.particles.v {
            worst = worst.max((v[0] - vg).abs() / dv0);
        }
        for v in &sim.dust[0].particles.v {
            worst = worst.max((v[0] - vd).abs() / dv0);
        }
    }
    eprintln!("non-linear dustybox, {speed} speed, {scheme}: worst velocity error / dv0 = {worst:.2e} (Δv fell from 3 to {:.3})",
        sim.dust[0].particles.v[0][0] - sim.particles.v[0][0]);
    worst
}

/// With the full pair speed in the Kwok factor the non-linear box follows its exact solution
/// (measured 2.7e-4 explicit, the lattice-sum error as in TOL; 1.8e-3 implicit, first order in
/// dt); with Phantom's projected speed the drag is weaker than the continuum law and the error
/// is 60 times larger (measured 1.7e-2).
#[test]
fn dustybox_nonlinear_epstein_kwok() {
    let full = nonlinear_errors("full", "explicit");
    assert!(full < 1e-3, "full speed: {full:.2e}");
    let projected = nonlinear_errors("projected", "explicit");
    assert!(projected > 3.0 * full, "projected speed should differ from the continuum law");
    let implicit = nonlinear_errors("full", "implicit");
    assert!(implicit < 2.5e-3, "implicit, full speed: {implicit:.2e}");
}

/// Velocities after 50 implicit steps of dt = 1e-3 of a non-linear box started at Mach 3 with
/// the projected pair speed: Epstein with the Kwok factor or quadratic Stokes (Re ≈ 10⁵ here,
/// `t_s ∝ 1/w`), solved by `solver`.
fn nonlinear_implicit_state(law: &str, solver: &str) -> Vec<f64> {
    let cfg = config(
        SetupName::Dustybox,
        &[
            &format!("dust.drag={law}"),
            "dust.species=[{grain_size=1e-3, grain_density=320.0}]",
            "setup.dv0=3.0",
            "dust.drag_speed=projected",
            "dust.integration=implicit",
            &format!("dust.nonlinear_solver={solver}"),
        ],
    );
    let mut sim = simulation(&cfg);
    for _ in 0..50 {
        sim.step(1e-3).unwrap();
    }
    let mut v: Vec<f64> = sim.particles.v.iter().map(|v| v[0]).collect();
    v.extend(sim.dust[0].particles.v.iter().map(|v| v[0]));
    eprintln!("{law} {solver}: dust - gas velocity {:.6}", sim.dust[0].particles.v[0][0] - sim.particles.v[0][0]);
    v
}

/// Newton's method and Picard iteration solve the same non-linear backward-Euler system: over
/// 50 steps their velocities agree to the iterations' tolerance (1e-10 per step), for the Kwok
/// factor (weakly non-linear) and quadratic Stokes drag (`c ∝ w`, Newton coefficient 2c).
#[test]
fn dustybox_nonlinear_newton_and_picard_agree() {
    for law in ["epstein", "stokes"] {
        let (newton, picard) = (nonlinear_implicit_state(law, "newton"), nonlinear_implicit_state(law, "picard"));
        let worst = newton.iter().zip(&picard).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max) / 3.0;
        eprintln!("{law}: largest Newton - Picard velocity difference / dv0 = {worst:.2e}");
        assert!(worst < 1e-8, "{law}: Newton and Picard differ by {worst:.2e} of dv0");
        // and the drag acted: the relative velocity fell measurably (to 1.59 and 2.69)
        let dv = newton[newton.len() - 1] - newton[0];
        assert!(dv < 2.9, "{law}: relative velocity {dv}");
    }
}

/// The explicit drag limit's count (`Simulation::drag_limited_updates`, PHYSICS.md §2.6) and its
/// warning's share (`driver::report_drag_limit`): a box whose 0.9 t_s lies far below its
/// Courant step takes every update at that limit but those of the step that lands on the end
/// time, with global and with individual steps; one
/// whose t_s lies far above it takes none; the implicit drag, which has no such limit, none.
#[test]
fn drag_limited_updates_count_the_steps_the_explicit_drag_limit_sets() {
    let cases: [(&[&str], bool); 5] = [
        (&["dust.t_s=1e-4"], true),
        (&["dust.t_s=1e-4", "timestep.individual=true"], true),
        (&["dust.t_s=1e3"], false),
        (&["dust.t_s=1e3", "timestep.individual=true"], false),
        (&["dust.t_s=1e-4", "timestep.individual=true", "dust.integration=implicit"], false),
    ];
    for (sets, stiff) in cases {
        let mut all = vec!["dust.drag=constant_ts", "timestep.dt_fixed=\"none\""];
        all.extend_from_slice(sets);
        let mut sim = simulation(&config(SetupName::Dustybox, &all));
        let since = (sim.updates, sim.drag_limited_updates);
        dustysph::driver::advance_to(&mut sim, 0.005).unwrap();
        let (updates, limited) = (sim.updates - since.0, sim.drag_limited_updates - since.1);
        let share = dustysph::driver::report_drag_limit(&sim, since);
        eprintln!("{sets:?}: {limited} of {updates} updates at the drag limit, dt_drag {:.3e}", sim.dt_drag);
        assert!(updates > 0, "{sets:?}: no updates");
        assert_eq!(share, limited as f64 / updates as f64, "{sets:?}: the warning's share");
        // every step is at the limit but the last, which is cut short to land on t = 0.005
        match stiff {
            true => {
                assert!(limited <= updates && updates - limited <= sim.live_count(), "{sets:?}: {limited} of {updates}")
            }
            false => assert!(limited == 0, "{sets:?}: {limited} of {updates} at the limit"),
        }
    }
}
