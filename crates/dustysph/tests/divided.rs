//! Divided memory (`run.mpi_memory = "divided"`, issue 7 stage 2) on ranks as threads
//! (`comm::InProcess`): each rank holds its segment of the curve and a halo, and the state
//! gathered from the ranks is the single-process state bit for bit, every particle once.
mod common;
use common::*;
use dustysph::comm::InProcess;
use dustysph::config::SetupName;
use dustysph::engine::Totals;
use dustysph::{setups, Particles, Simulation};

/// Every phase's particles and the totals at `t_end`, from one process (`ranks` = None) or
/// gathered from `ranks` divided ranks; also the largest work any rank held over the mean, and
/// the most halo particles any rank held.
fn run(setup: SetupName, sets: &[&str], t_end: f64, ranks: Option<usize>) -> (Vec<Particles>, Totals, f64, usize) {
    let mut sets = sets.to_vec();
    let Some(ranks) = ranks else {
        let mut sim = simulation(&config(setup, &sets));
        run_to(&mut sim, t_end);
        let t = sim.totals();
        return (sim.phases().cloned().collect(), t, 1.0, 0);
    };
    sets.push("run.mpi_memory=\"divided\"");
    let cfg = config(setup, &sets);
    let results = InProcess::run(ranks, |team| {
        let mut sim = Simulation::new_on(cfg.clone(), setups::build(&cfg).unwrap(), team).unwrap();
        run_to(&mut sim, t_end);
        // each rank's work (its own particles' steps per block, 2^bin, as the cuts weigh it)
        // and its halo
        let (own, held): (Vec<u64>, Vec<usize>) = (0..1 + sim.dust.len())
            .map(|k| {
                let p = sim.phases().nth(k).unwrap();
                let own = sim.own_particles(k);
                let work: u64 = own.clone().map(|i| if p.fixed[i] { 1 } else { 1u64 << p.bin[i] }).sum();
                (work, p.len() - own.len())
            })
            .unzip();
        let whole = sim.with_whole(|s| s.team.is_root().then(|| (s.phases().cloned().collect::<Vec<_>>(), s.totals())));
        // the totals reduced over the ranks, as the .ev rows take them, without the gather
        let reduced = sim.totals_over_ranks();
        (whole, own.iter().sum::<u64>(), held.iter().sum::<usize>(), reduced)
    });
    let gathered = results[0].0.as_ref().expect("rank 0 gathers").1.clone();
    for (r, got) in results.iter().enumerate() {
        assert_eq!(got.3, gathered, "rank {r} of {ranks}: the reduced totals differ from the gathered state's");
    }
    let mean = results.iter().map(|r| r.1).sum::<u64>() as f64 / ranks as f64;
    let largest = results.iter().map(|r| r.1).max().unwrap() as f64 / mean;
    let halo = results.iter().map(|r| r.2).max().unwrap();
    let (phases, totals) = results.into_iter().next().unwrap().0.expect("rank 0 gathers");
    (phases, totals, largest, halo)
}

fn bits3(v: &[[f64; 3]]) -> Vec<u64> {
    v.iter().flat_map(|x| x.map(f64::to_bits)).collect()
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Fails unless `want` and `got` hold the same bits, naming how many entries differ, the first,
/// and the largest difference.
fn assert_bits(want: &[u64], got: &[u64], what: &str) {
    assert_eq!(want.len(), got.len(), "{what}: lengths");
    let differ: Vec<usize> = (0..want.len()).filter(|&i| want[i] != got[i]).collect();
    if let Some(&first) = differ.first() {
        let value = |b: u64| f64::from_bits(b);
        let largest = differ.iter().map(|&i| (value(want[i]) - value(got[i])).abs()).fold(0.0, f64::max);
        panic!(
            "{what}: {} of {} values differ, first at {first} ({:e} vs {:e}), largest difference {largest:e}",
            differ.len(),
            want.len(),
            value(want[first]),
            value(got[first])
        );
    }
}

fn assert_same(want: &[Particles], got: &[Particles], what: &str) {
    assert_eq!(want.len(), got.len());
    for (k, (a, b)) in want.iter().zip(got).enumerate() {
        assert_eq!(a.id, b.id, "{what}: phase {k}: the ids differ (a particle lost, duplicated or out of order)");
        assert_bits(&bits3(&a.x), &bits3(&b.x), &format!("{what}: phase {k}: positions"));
        assert_bits(&bits3(&a.v), &bits3(&b.v), &format!("{what}: phase {k}: velocities"));
        assert_bits(&bits3(&a.a), &bits3(&b.a), &format!("{what}: phase {k}: accelerations"));
        assert_bits(&bits(&a.u), &bits(&b.u), &format!("{what}: phase {k}: energies"));
        assert_bits(&bits(&a.h), &bits(&b.h), &format!("{what}: phase {k}: smoothing lengths"));
        assert_bits(&bits(&a.rho), &bits(&b.rho), &format!("{what}: phase {k}: densities"));
        assert_bits(&bits(&a.dt_want), &bits(&b.dt_want), &format!("{what}: phase {k}: time steps"));
    }
}

fn same_on_divided_ranks(setup: SetupName, sets: &[&str], t_end: f64) {
    let (want, totals, _, _) = run(setup, sets, t_end, None);
    for ranks in [1, 2, 3, 4] {
        let what = format!("{setup:?} on {ranks} divided ranks");
        let (got, got_totals, largest, halo) = run(setup, sets, t_end, Some(ranks));
        assert_same(&want, &got, &what);
        assert_eq!(bits3(&[totals.momentum]), bits3(&[got_totals.momentum]), "{what}: momentum");
        assert_eq!(totals.mass.to_bits(), got_totals.mass.to_bits(), "{what}: mass");
        // every rank held its share of the work (the cuts are kept while within 5% of the
        // mean; each phase is cut alone) and a halo smaller than the whole set
        assert!(largest < 1.1, "{what}: a rank held {largest}× the mean work");
        let n: usize = want.iter().map(Particles::len).sum();
        assert!(ranks == 1 || (halo > 0 && halo < n), "{what}: {halo} halo particles of {n}");
    }
}

#[test]
fn sod_on_divided_ranks_is_the_single_process_bit_for_bit() {
    same_on_divided_ranks(SetupName::Sod, &["setup.nx=32"], 0.05);
}

#[test]
fn dustybox_on_divided_ranks_is_the_single_process_bit_for_bit() {
    same_on_divided_ranks(SetupName::Dustybox, &["dust.K=10"], 0.05);
}

/// The pairwise analytic drag (Lorén-Aguilar & Bate 2014): one impulse per pair and step, at
/// the start of the step, from the halo of the last force evaluation.
#[test]
fn analytic_drag_on_divided_ranks_is_the_single_process_bit_for_bit() {
    same_on_divided_ranks(SetupName::Dustybox, &["dust.K=10", "dust.integration=\"analytic\""], 0.05);
    let adiabatic = ["dust.integration=\"analytic\"", "eos.type=\"adiabatic\""];
    same_on_divided_ranks(SetupName::Dustywave, &adiabatic, 0.05);
}

/// The analytic drag's operator form (the coupled system's exponential by Lanczos, its inner
/// products in the single process's order): three species, and one with the reconstruction.
#[test]
fn analytic_operator_drag_on_divided_ranks_is_the_single_process_bit_for_bit() {
    let three = "dust.species=[{grain_size=1e-14}, {grain_size=1e-13}, {grain_size=1e-12}]";
    let sets = ["dust.K=10", "dust.integration=\"analytic\"", "timestep.dt_fixed=1e-3", three];
    same_on_divided_ranks(SetupName::Dustybox, &sets, 0.01);
    let one = ["dust.integration=\"analytic\"", "dust.analytic_form=\"operator\"", "dust.reconstruct=true"];
    same_on_divided_ranks(SetupName::Dustywave, &one, 0.05);
}

#[test]
fn dustywave_on_divided_ranks_is_the_single_process_bit_for_bit() {
    same_on_divided_ranks(SetupName::Dustywave, &["dust.reconstruct=true", "dust.integration=\"explicit\""], 0.05);
}

/// Individual block steps: bins, the limiter's wake-ups across the cuts, step ends with a few
/// active particles, the halo exchanged again at every step end between sorts.
#[test]
fn block_steps_on_divided_ranks_are_the_single_process_bit_for_bit() {
    let sedov = ["setup.nx=12", "timestep.individual=true"];
    // the blast spreads the bins: several step ends per block, most with few particles active
    let mut sim = simulation(&config(SetupName::Sedov, &sedov));
    run_to(&mut sim, 0.3);
    let all = sim.block_substeps * sim.particles.len() as u64;
    assert!(
        sim.block_substeps >= 16 && 4 * sim.updates < 3 * all,
        "{} step ends, {} updates",
        sim.block_substeps,
        sim.updates
    );
    same_on_divided_ranks(SetupName::Sedov, &sedov, 0.3);
    same_on_divided_ranks(SetupName::Dustybox, &["dust.K=10", "timestep.individual=true"], 0.05);
}

/// Sinks replicated on every rank: their pull in the operator-split substeps (the reaction on
/// them summed in the single process's chunks across the cuts) and accretion (every particle
/// once, by one sink, in the single process's order).
#[test]
fn sinks_and_accretion_on_divided_ranks_are_the_single_process_bit_for_bit() {
    let disc = [
        "setup.n_gas=1500",
        "setup.n_dust=1500",
        "setup.relax_iterations=0",
        "gravity.self_gravity=false",
        "dust.integration=\"explicit\"",
    ];
    let t_end = 40.0 * 2.0 * std::f64::consts::PI; // 40 yr
    let mut sim = simulation(&config(SetupName::Disc, &disc));
    let n0 = sim.particles.len() + sim.dust[0].particles.len();
    run_to(&mut sim, t_end);
    assert!(!sim.accreted.is_empty() && sim.block_substeps > 4 * sim.step, "{} accreted", sim.accreted.len());
    assert_eq!(sim.particles.len() + sim.dust[0].particles.len() + sim.accreted.len(), n0);
    same_on_divided_ranks(SetupName::Disc, &disc, t_end);
}

/// The implicit drag: one conjugate-gradient solve over every rank's pairs, its inner
/// products summed in the single process's order (`Team::ordered_sum`), and with block steps
/// the pairs of inactive particles with active partners on other ranks (the halo's partner
/// queries). Global steps (stiff and with the reconstruction), block steps, and the disc's
/// default: Epstein drag by Newton's method with block steps and a sink.
#[test]
fn implicit_drag_on_divided_ranks_is_the_single_process_bit_for_bit() {
    let implicit = "dust.integration=\"implicit\"";
    same_on_divided_ranks(SetupName::Dustybox, &["dust.K=1000", implicit], 0.05);
    same_on_divided_ranks(SetupName::Dustybox, &["dust.K=1000", implicit, "timestep.individual=true"], 0.05);
    same_on_divided_ranks(SetupName::Dustywave, &[implicit, "dust.reconstruct=true", "eos.type=\"adiabatic\""], 0.05);
    let disc = ["setup.n_gas=1500", "setup.n_dust=1500", "setup.relax_iterations=0", "gravity.self_gravity=false"];
    let t_end = 20.0 * 2.0 * std::f64::consts::PI; // 20 yr
    let cfg = config(SetupName::Disc, &disc);
    assert_eq!(cfg.dust.integration, dustysph::config::DragIntegration::Implicit, "the disc's default drag");
    same_on_divided_ranks(SetupName::Disc, &disc, t_end);
}

/// Self-gravity from each rank's own trees and the others' locally essential trees: one rank
/// is the single process bit for bit; on more, the potentials are as close to direct
/// summation as the single tree's (the nodes near the cuts differ).
#[test]
fn self_gravity_on_divided_ranks_is_as_accurate_as_the_single_tree() {
    let sets = ["setup.nx=20"];
    let cfg = config(SetupName::Evrard, &sets);
    let prm = cfg.gravity_params().expect("self-gravity");
    // one step: the setup's forces are found with every rank holding every particle
    let t = 1e-4;
    let (one, ..) = run(SetupName::Evrard, &sets, t, None);
    let p = &one[0];
    let idx: Vec<usize> = (0..p.len()).collect();
    let direct: Vec<f64> =
        dustysph::gravity::direct_gravity(&idx, &p.x, &p.m, &p.h, &prm).iter().map(|g| g.phi).collect();
    // the median and 99th percentile of the potential's relative error against direct summation
    let errors = |p: &Particles| {
        let mut e: Vec<f64> = p.phi.iter().zip(&direct).map(|(a, b)| ((a - b) / b).abs()).collect();
        e.sort_by(f64::total_cmp);
        (e[e.len() / 2], e[e.len() * 99 / 100])
    };
    let single = errors(p);
    assert!(single.0 > 0.0 && single.1 < 1e-2, "single tree: {single:?}");
    let (got, ..) = run(SetupName::Evrard, &sets, t, Some(1));
    assert_same(&one, &got, "Evrard on 1 divided rank");
    for ranks in [2, 3, 4] {
        let (got, ..) = run(SetupName::Evrard, &sets, t, Some(ranks));
        assert_eq!(got[0].id, p.id, "{ranks} ranks: the ids");
        let e = errors(&got[0]);
        assert!(
            e.0 <= 2.0 * single.0 && e.1 <= 2.0 * single.1,
            "{ranks} ranks: {e:?} against the single tree's {single:?}"
        );
        // and the forces: the same to a small fraction of the tree's error
        let da: f64 = got[0].a.iter().zip(&p.a).map(|(a, b)| dustysph::vec3::norm(dustysph::vec3::sub(*a, *b))).sum();
        let scale: f64 = p.a.iter().map(|a| dustysph::vec3::norm(*a)).sum();
        assert!(da > 0.0 && da < 1e-3 * scale, "{ranks} ranks: mean force difference {:e}", da / scale);
        eprintln!(
            "{ranks} ranks: potential error {e:?} (single tree {single:?}), mean force difference {:e}",
            da / scale
        );
    }
}
