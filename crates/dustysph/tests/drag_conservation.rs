//! Drag conserves linear and angular momentum to round-off and kinetic + thermal energy, for
//! every drag law, on random gas and dust clouds (PHYSICS.md §2.4; Phantom `test_drag`).
mod common;
use common::*;
use dustysph::config::SetupName;
use dustysph::domain::Domain;
use dustysph::particles::{NewParticle, Particles};
use dustysph::setups::uniform::SplitMix;
use dustysph::setups::InitialConditions;
use dustysph::vec3::norm;
use dustysph::Simulation;

fn cloud(n: usize, rng: &mut SplitMix, u: f64) -> Particles {
    let mut p = Particles::default();
    while p.len() < n {
        let x = [2.0 * rng.uniform() - 1.0, 2.0 * rng.uniform() - 1.0, 2.0 * rng.uniform() - 1.0];
        if norm(x) < 1.0 {
            let v = [rng.normal(), rng.normal(), rng.normal()];
            p.push(NewParticle {
                x,
                v,
                m: (0.5 + rng.uniform()) / n as f64,
                h: 0.15,
                u: u * (1.0 + rng.uniform()),
                fixed: false,
            });
        }
    }
    p
}

/// Gas plus two dust species, all random, non-periodic.
fn clouds() -> InitialConditions {
    let mut rng = SplitMix::new(11);
    let gas = cloud(2000, &mut rng, 1.0);
    let dust = vec![cloud(300, &mut rng, 0.0), cloud(500, &mut rng, 0.0)];
    InitialConditions::new(gas, dust, Domain::open([-1.0; 3], [1.0; 3]))
}

fn check(law: &str) {
    // grain sizes either side of s = 9λ/4 (λ = s_eff/ρ_g ~ 6e-17 au here), with material
    // densities chosen so that t_s ~ 1e-4 to 1e-1 in every regime (explicit drag stays stable)
    let cfg = config(
        SetupName::Uniform,
        &[
            "eos.type=adiabatic",
            &format!("dust.drag={law}"),
            "dust.K=3.0",
            "dust.t_s=0.05",
            "dust.species=[{grain_size=1e-17, grain_density=1e16}, {grain_size=1e-15, grain_density=1e13}]",
            "timestep.dt_fixed=2e-5",
        ],
    );
    let mut sim = Simulation::new(cfg, clouds()).unwrap();
    let Balance {
        force: f,
        force_scale: f_scale,
        torque: tq,
        torque_scale: t_scale,
        energy_rate: de,
        energy_scale: e_scale,
    } = balance(&sim);
    eprintln!(
        "{law}: |sum F|/sum|F| = {:.2e}, torque {:.2e}, dE/dt {:.2e}, min t_s = {:.2e}",
        norm(f) / f_scale,
        norm(tq) / t_scale,
        de.abs() / e_scale,
        sim.dust.iter().flat_map(|d| d.t_s.iter()).cloned().fold(f64::INFINITY, f64::min)
    );
    assert!(norm(f) < 1e-12 * f_scale, "{law}: net force");
    assert!(norm(tq) < 1e-12 * t_scale, "{law}: net torque");
    assert!(de.abs() < 1e-12 * e_scale, "{law}: energy rate");
    // one step: kinetic + thermal energy to 1e-6
    let e0 = energy(&sim);
    let p0 = sim.totals().momentum;
    sim.step(2e-5).unwrap();
    let e1 = energy(&sim);
    let p1 = sim.totals().momentum;
    assert!(((e1 - e0) / e0).abs() < 1e-6, "{law}: energy changed by {:.2e}", (e1 - e0) / e0);
    let dp = norm([p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]]);
    assert!(dp < 1e-12 * f_scale * 2e-5 + 1e-15, "{law}: momentum changed by {dp:.2e}");
}

#[test]
fn drag_conserves_for_every_law() {
    for law in ["constant_k", "constant_ts", "epstein", "stokes", "epstein_stokes"] {
        check(law);
    }
}

/// The analytic scheme's kick is pairwise too, in both forms (pair by pair, and the coupled
/// system's exponential, the default with these two species): momentum and angular momentum to
/// round-off over a step, and energy (the heating is each pair's share of the kinetic energy the
/// kick removed).
#[test]
fn analytic_drag_conserves_momentum() {
    for form in ["pair", "operator"] {
        let form = format!("dust.analytic_form={form}");
        step_conservation(
            "analytic",
            &[&form],
            &["constant_k", "constant_ts", "epstein", "stokes", "epstein_stokes"],
            1e-12,
        );
    }
}

/// The converged backward-Euler step conserves momentum and angular momentum to round-off and
/// kinetic + thermal energy to the solver tolerance (heating = each pair's exact share of the
/// kinetic energy lost), for every law, at dt up to 10 t_s,min.
#[test]
fn implicit_drag_conserves_momentum_and_energy() {
    step_conservation("implicit", &[], &["constant_k", "constant_ts", "epstein", "stokes", "epstein_stokes"], 1e-12);
}

fn step_conservation(scheme: &str, extra: &[&str], laws: &[&str], energy_tol: f64) {
    for &law in laws {
        let (drag, integration) = (format!("dust.drag={law}"), format!("dust.integration={scheme}"));
        let mut sets = vec![
            "eos.type=adiabatic",
            &drag,
            "dust.K=3.0",
            &integration,
            "dust.species=[{grain_size=1e-17, grain_density=1e16}, {grain_size=1e-15, grain_density=1e13}]",
        ];
        sets.extend_from_slice(extra);
        let cfg = config(SetupName::Uniform, &sets);
        let mut sim = Simulation::new(cfg, clouds()).unwrap();
        let t_s_min = sim.dust.iter().flat_map(|d| d.t_s.iter()).cloned().fold(f64::INFINITY, f64::min);
        // ten stopping times, or half the hydro step if that is shorter
        let dt = (10.0 * t_s_min).min(0.5 * sim.dt_next);
        let scale: f64 = std::iter::once(&sim.particles)
            .chain(sim.dust.iter().map(|d| &d.particles))
            .map(|p| (0..p.len()).map(|i| p.m[i] * norm(p.v[i])).sum::<f64>())
            .sum();
        let (p0, l0, e0) = (sim.totals().momentum, sim.totals().angular_momentum, energy(&sim));
        // the drag part of a step alone (the hydro leapfrog has its own O(dt²) energy error)
        sim.split_drag_step(dt).unwrap();
        let (p1, l1, e1) = (sim.totals().momentum, sim.totals().angular_momentum, energy(&sim));
        let dp = norm([p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]]);
        let dl = norm([l1[0] - l0[0], l1[1] - l0[1], l1[2] - l0[2]]);
        eprintln!(
            "{scheme} {law}: dt = {dt:.2e} ({:.1} t_s,min), |dP|/sum m|v| = {:.2e}, |dL| = {dl:.2e}, dE/E = {:.2e}",
            dt / t_s_min,
            dp / scale,
            (e1 - e0) / e0
        );
        assert!(dp < 1e-12 * scale, "{law}: momentum changed by {dp:.2e}");
        assert!(dl < 1e-12 * scale, "{law}: angular momentum changed by {dl:.2e}");
        assert!(((e1 - e0) / e0).abs() < energy_tol, "{scheme} {law}: energy changed by {:.2e}", (e1 - e0) / e0);
    }
}

/// The reconstructed pair force is still equal, opposite and central: momentum and angular
/// momentum stay at round-off (the heating uses the raw relative velocity, so energy is only
/// approximately conserved, as in Phantom).
#[test]
fn reconstructed_drag_conserves_momentum() {
    let cfg = config(
        SetupName::Uniform,
        &[
            "eos.type=adiabatic",
            "dust.drag=epstein_stokes",
            "dust.reconstruct=true",
            "dust.species=[{grain_size=1e-17, grain_density=1e16}, {grain_size=1e-15, grain_density=1e13}]",
        ],
    );
    let sim = Simulation::new(cfg, clouds()).unwrap();
    for p in std::iter::once(&sim.particles).chain(sim.dust.iter().map(|d| &d.particles)) {
        assert!(p.grad_v.len() == p.len() && p.grad_v.iter().any(|g| g[0][0] != 0.0), "velocity gradients computed");
    }
    let Balance { force: f, force_scale: scale, torque: tq, .. } = balance(&sim);
    assert!(norm(f) < 1e-12 * scale && norm(tq) < 1e-12 * scale, "{f:?} {tq:?}");
    // and the implicit step with reconstruction: the constant part c S r̂ is antisymmetric too
    let cfg = config(
        SetupName::Uniform,
        &[
            "eos.type=adiabatic",
            "dust.drag=epstein_stokes",
            "dust.reconstruct=true",
            "dust.integration=implicit",
            "dust.species=[{grain_size=1e-17, grain_density=1e16}, {grain_size=1e-15, grain_density=1e13}]",
        ],
    );
    let mut sim = Simulation::new(cfg, clouds()).unwrap();
    let (p0, l0) = (sim.totals().momentum, sim.totals().angular_momentum);
    sim.split_drag_step(1e-3).unwrap();
    let (p1, l1) = (sim.totals().momentum, sim.totals().angular_momentum);
    let dp = norm([p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]]);
    let dl = norm([l1[0] - l0[0], l1[1] - l0[1], l1[2] - l0[2]]);
    assert!(dp < 1e-13 && dl < 1e-13, "implicit + reconstruction: dP = {dp:.2e}, dL = {dl:.2e}");
}
