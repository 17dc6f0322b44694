//! Restarts lose nothing: a run stopped (by `run.max_steps`, as a signal or the wall-clock
//! limit would stop it) and continued from its checkpoint ends bit for bit where the
//! uninterrupted run ends, on the code paths that carry state from step to step (individual
//! block steps with implicit drag, self-gravity and an accreting sink; the global step with
//! adiabatic gas; the analytic drag). Phantom dumps read back into the same particles.
mod common;
use common::*;
use dustysph::config::{Config, SetupName};
use dustysph::driver::{self, Stop};
use dustysph::io::checkpoint::{Checkpoint, Entry};
use std::path::{Path, PathBuf};

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dustysph-restart-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The final checkpoint of the run in `dir`.
fn last_checkpoint(dir: &Path) -> Checkpoint {
    let all = dustysph::io::checkpoint::list(dir);
    Checkpoint::read(&all.last().expect("a checkpoint").1).unwrap()
}

/// Every entry of two checkpoints equal to the bit (NaN-safe), naming the first that differs.
fn assert_same_state(a: &Checkpoint, b: &Checkpoint) {
    assert_eq!(a.entries.keys().collect::<Vec<_>>(), b.entries.keys().collect::<Vec<_>>());
    for (k, x) in &a.entries {
        let y = &b.entries[k];
        if k == "config" {
            // the interrupted run was told to stop every few steps: nothing else may differ
            let strip = |e: &Entry| match e {
                Entry::Text(t) => t.lines().filter(|l| !l.starts_with("max_steps")).collect::<Vec<_>>().join("\n"),
                _ => String::new(),
            };
            assert_eq!(strip(x), strip(y), "configurations differ");
            continue;
        }
        let same = match (x, y) {
            (Entry::F64(x), Entry::F64(y)) => {
                x.len() == y.len() && x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits())
            }
            _ => x == y,
        };
        assert!(same, "entry `{k}` differs between the uninterrupted and the restarted run");
    }
}

/// Run `cfg` uninterrupted, then stopped every `stop_every` steps and restarted until the end;
/// the two final states must agree to the bit. Returns the number of restarts and of accreted
/// particles.
fn restarted_matches_uninterrupted(cfg: &Config, name: &str, stop_every: usize) -> (usize, usize) {
    let straight = scratch(&format!("{name}-straight"));
    let mut sim = simulation(cfg);
    let s = driver::run(&mut sim, &straight, |_| {}).unwrap();
    assert_eq!(s.stopped, None);
    assert!(s.steps > 2 * stop_every as u64, "too few steps ({}) to test a restart", s.steps);

    let broken = scratch(&format!("{name}-broken"));
    let mut stopped_cfg = cfg.clone();
    stopped_cfg.run.max_steps = stop_every;
    let mut sim = simulation(&stopped_cfg);
    let s = driver::run(&mut sim, &broken, |_| {}).unwrap();
    assert_eq!(s.stopped, Some(Stop::MaxSteps));
    drop(sim);
    let mut restarts = 0;
    loop {
        let (mut sim, resume) = driver::resume(&broken).unwrap();
        restarts += 1;
        let s = driver::run_with(&mut sim, &broken, &Default::default(), Some(&resume), |_| {}).unwrap();
        if s.stopped.is_none() {
            break;
        }
        assert!(restarts < 1000);
    }
    let end = last_checkpoint(&straight);
    assert_same_state(&end, &last_checkpoint(&broken));
    let accreted = end.u64s("accreted.id").unwrap().len();
    // the snapshots of both runs are the same files, bar the dump's time stamp
    let snaps = |d: &Path| {
        let mut v: Vec<PathBuf> = std::fs::read_dir(d)
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_none() && p.file_name().unwrap().to_str().unwrap().contains('_'))
            .collect();
        v.sort();
        v
    };
    let (a, b) = (snaps(&straight), snaps(&broken));
    assert_eq!(a.len(), b.len(), "same number of Phantom dumps");
    for (x, y) in a.iter().zip(&b) {
        let (x, y) = (dustysph::io::phantom::read(x).unwrap(), dustysph::io::phantom::read(y).unwrap());
        assert_eq!(x.particles, y.particles, "dump arrays differ");
        assert_eq!(x.sinks, y.sinks);
    }
    assert!(broken.join(format!("{}02.ev", cfg.run.name)).exists(), "each restart starts the next .ev file");
    let _ = std::fs::remove_dir_all(&straight);
    let _ = std::fs::remove_dir_all(&broken);
    (restarts, accreted)
}

#[test]
fn a_disc_with_block_steps_implicit_drag_self_gravity_and_a_sink_restarts_bit_for_bit() {
    let cfg = config(
        SetupName::Disc,
        &[
            "setup.n_gas=1200",
            "setup.n_dust=400",
            "setup.R_in=\"5 au\"",
            "gravity.self_gravity=true",
            "dust.integration=\"implicit\"",
            "run.t_end=\"8 yr\"",
            "run.dt_output=\"1 yr\"",
            "run.name=\"rdisc\"",
        ],
    );
    assert!(cfg.timestep.individual);
    let (restarts, accreted) = restarted_matches_uninterrupted(&cfg, "disc", 2);
    assert!(restarts >= 2);
    assert!(accreted > 0, "the sink accreted nothing: the test would not cover accretion");
}

#[test]
fn adiabatic_sod_with_the_global_step_restarts_bit_for_bit() {
    let cfg = config(SetupName::Sod, &["setup.nx=24", "run.t_end=0.05", "run.dt_output=0.02", "run.name=\"rsod\""]);
    restarted_matches_uninterrupted(&cfg, "sod", 5);
}

#[test]
fn analytic_drag_restarts_bit_for_bit() {
    let cfg = config(
        SetupName::Dustywave,
        &["dust.K=100", "dust.integration=\"analytic\"", "run.t_end=0.1", "run.dt_output=0.04", "run.name=\"rwave\""],
    );
    restarted_matches_uninterrupted(&cfg, "wave", 4);
}

#[test]
fn a_phantom_dump_reads_back_into_the_same_particles() {
    let cfg = config(
        SetupName::Disc,
        &["setup.n_gas=800", "setup.n_dust=300", "run.t_end=\"2 yr\"", "run.dt_output=\"1 yr\"", "run.name=\"pd\""],
    );
    let dir = scratch("dump");
    let mut sim = simulation(&cfg);
    driver::run(&mut sim, &dir, |_| {}).unwrap();
    let d = dustysph::io::phantom::read(&dir.join("pd_00002")).unwrap();
    let mut cfg2 = dustysph::setups::default_config(SetupName::Disc);
    let from = dustysph::io::phantom_sim::initial_conditions(&d, &mut cfg2, "pd_00002").unwrap();
    assert_eq!(from.time.to_bits(), sim.t.to_bits());
    assert_eq!(cfg2.eos, sim.cfg.eos, "the EOS travels with the dump");
    assert_eq!(cfg2.grains(), sim.cfg.grains(), "grain sizes and densities in code units");
    assert_eq!(cfg2.sinks.len(), 1);
    assert_eq!(cfg2.sinks[0].mass.to_bits(), sim.sinks.m[0].to_bits());
    let order = sim.particles.order_by_id();
    let g = &from.ic.particles;
    assert_eq!(g.len(), sim.particles.len());
    for (j, &i) in order.iter().enumerate() {
        assert_eq!(g.id[j], sim.particles.id[i]);
        assert_eq!(g.x[j], sim.particles.x[i]);
        assert_eq!(g.v[j], sim.particles.v[i]);
        assert_eq!(g.m[j], sim.particles.m[i]);
        assert_eq!(g.h[j], sim.particles.h[i] as f32 as f64, "h travels as real*4");
    }
    let dust = &from.ic.dust[0];
    assert_eq!(dust.len(), sim.dust[0].particles.len());
    assert!(dust.id.iter().all(|id| *id as usize > g.len()), "dust ids continue after the gas");
    // and the engine keeps those ids
    let sim2 = dustysph::Simulation::new(cfg2, from.ic).unwrap();
    let mut ids: Vec<u64> = sim2.dust[0].particles.id.clone();
    ids.sort();
    let mut want: Vec<u64> = sim.dust[0].particles.id.clone();
    want.sort();
    assert_eq!(ids, want);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_run_keeps_its_own_checkpoints_and_leaves_another_runs_alone() {
    let dir = scratch("two-runs");
    for name in ["first", "second"] {
        let cfg = config(
            SetupName::Sod,
            &[
                "setup.nx=16",
                "run.t_end=0.02",
                "run.dt_output=0.01",
                &format!("run.name=\"{name}\""),
                "output.checkpoint_every=\"1 steps\"",
            ],
        );
        let mut sim = simulation(&cfg);
        driver::run(&mut sim, &dir, |_| {}).unwrap();
    }
    let kept = sim_checkpoints(&dir);
    assert_eq!(kept.iter().filter(|n| n.starts_with("first_")).count(), 2, "{kept:?}");
    assert_eq!(kept.iter().filter(|n| n.starts_with("second_")).count(), 2, "{kept:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

fn sim_checkpoints(dir: &Path) -> Vec<String> {
    dustysph::io::checkpoint::list(dir)
        .iter()
        .map(|(_, p)| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect()
}
