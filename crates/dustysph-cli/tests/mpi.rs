//! MPI runs (feature `mpi`): `mpirun -np N dustysph run ...` gives the single-process run bit
//! for bit, for every rank count, thread count and setup tried; conserves mass and momentum;
//! loses and duplicates no particle; writes one Phantom block per rank; and a restart written
//! by 4 ranks continues on 2. Each test skips (with a line on stderr) where `mpirun` is missing;
//! `.ci/run` installs Open MPI, so CI runs them all.
#![cfg(feature = "mpi")]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn mpirun_available() -> bool {
    let ok = Command::new("mpirun").arg("--version").output().is_ok_and(|o| o.status.success());
    if !ok {
        eprintln!("SKIPPED: no mpirun on this machine (install openmpi-bin)");
    }
    ok
}

/// `mpirun -np ranks dustysph args` (as root where CI runs, and above the core count), killed
/// after 10 minutes: ranks that diverged could wait on each other for ever.
fn mpirun(ranks: usize, args: &[&str]) -> Output {
    mpirun_command(ranks, args).output().expect("mpirun runs")
}

fn mpirun_command(ranks: usize, args: &[&str]) -> Command {
    let mut c = Command::new("mpirun");
    c.args(["--oversubscribe", "--timeout", "600", "-np", &ranks.to_string(), env!("CARGO_BIN_EXE_dustysph")])
        .args(args)
        .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1");
    c
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dustysph-mpi-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// Every dataset of every particle group of an HDF5 snapshot, as bit patterns, by name.
fn snapshot_bits(path: &Path) -> Vec<(String, Vec<u64>)> {
    let f = hdf5::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut all = Vec::new();
    for group in f.member_names().unwrap().into_iter().filter(|g| g.starts_with("PartType")) {
        let g = f.group(&group).unwrap();
        for name in g.member_names().unwrap() {
            let ds = g.dataset(&name).unwrap();
            let bits: Vec<u64> = match ds.read_raw::<f64>() {
                Ok(v) => v.iter().map(|x| x.to_bits()).collect(),
                Err(_) => ds.read_raw::<i64>().unwrap().iter().map(|&x| x as u64).collect(),
            };
            all.push((format!("{group}/{name}"), bits));
        }
    }
    assert!(!all.is_empty(), "{}: no particle data", path.display());
    all
}

/// The newest snapshot of run `name` in `dir` (the end of the run).
fn last_snapshot(dir: &Path, name: &str) -> PathBuf {
    let mut h5: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.extension().is_some_and(|e| e == "h5") && p.file_name().unwrap().to_string_lossy().starts_with(name)
        })
        .collect();
    h5.sort();
    h5.pop().unwrap_or_else(|| panic!("no snapshot in {}", dir.display()))
}

/// What a run leaves that must not depend on the ranks: its last snapshot's particle data and
/// its `.ev` file (totals at every step).
fn outcome(dir: &Path, name: &str) -> (Vec<(String, Vec<u64>)>, String) {
    let ev = std::fs::read_to_string(dir.join(format!("{name}01.ev"))).unwrap();
    (snapshot_bits(&last_snapshot(dir, name)), ev)
}

fn run_on(ranks: usize, threads: usize, setup: &str, sets: &[&str], tag: &str) -> PathBuf {
    let out = scratch(&format!("{tag}-{ranks}x{threads}"));
    let mut args = vec!["run", setup, "--out", out.to_str().unwrap(), "--quiet", "--threads"];
    let threads = threads.to_string();
    args.push(&threads);
    for s in sets {
        args.extend(["--set", s]);
    }
    let o = mpirun(ranks, &args);
    assert!(o.status.success(), "{setup} on {ranks} ranks: {}", text(&o));
    out
}

/// The setup on 1, 2 and 4 ranks (and 2 ranks of 2 threads) against the plain single process;
/// returns the single process's `.ev` file.
fn same_on_all_rank_counts(setup: &str, sets: &[&str]) -> String {
    // tests run at once: each case has directories of its own
    let tag = {
        use std::hash::{Hash, Hasher};
        let mut h = std::collections::hash_map::DefaultHasher::new();
        sets.hash(&mut h);
        format!("{setup}-{:016x}", h.finish())
    };
    let plain = scratch(&format!("{tag}-plain"));
    let mut args = vec!["run", setup, "--out", plain.to_str().unwrap(), "--quiet", "--threads", "1"];
    for s in sets {
        args.extend(["--set", s]);
    }
    let o = Command::new(env!("CARGO_BIN_EXE_dustysph")).args(&args).output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    let want = outcome(&plain, setup);
    for (ranks, threads) in [(1, 1), (2, 1), (4, 1), (2, 2)] {
        let dir = run_on(ranks, threads, setup, sets, &tag);
        let got = outcome(&dir, setup);
        for ((name, a), (_, b)) in want.0.iter().zip(&got.0) {
            let differ = a.iter().zip(b).filter(|(x, y)| x != y).count();
            assert!(
                a.len() == b.len() && differ == 0,
                "{setup}, {ranks} ranks x {threads} threads: {name}: {differ} values differ"
            );
        }
        assert_eq!(want.0.len(), got.0.len());
        assert!(want.1 == got.1, "{setup}, {ranks} ranks x {threads} threads: the .ev files differ");
        let _ = std::fs::remove_dir_all(dir);
    }
    let _ = std::fs::remove_dir_all(plain);
    want.1
}

/// With every rank holding every particle (`run.mpi_memory = "replicated"`, stage 1; the
/// default divides them on more than one rank, tested below with "divided").
const REPLICATED: &str = "run.mpi_memory=\"replicated\"";

#[test]
fn sod_is_bit_identical_on_1_2_and_4_ranks() {
    if mpirun_available() {
        same_on_all_rank_counts("sod", &["setup.nx=32", "run.t_end=0.05", "run.dt_output=0.025", REPLICATED]);
    }
}

#[test]
fn dustybox_is_bit_identical_on_1_2_and_4_ranks() {
    if mpirun_available() {
        same_on_all_rank_counts("dustybox", &["run.t_end=0.05", "dust.K=10", REPLICATED]);
    }
}

#[test]
fn dustywave_is_bit_identical_on_1_2_and_4_ranks() {
    if mpirun_available() {
        same_on_all_rank_counts("dustywave", &["run.t_end=0.05", "dust.reconstruct=true", REPLICATED]);
    }
}

/// The disc with everything: sink and its accretion, self-gravity, drag, individual steps and
/// their limiter (replicated memory: self-gravity from the whole tree, so bit for bit).
#[test]
fn disc_is_bit_identical_on_1_2_and_4_ranks() {
    if mpirun_available() {
        let ev = same_on_all_rank_counts(
            "disc",
            &["setup.n_gas=1500", "setup.n_dust=1500", "run.t_end=\"40 yr\"", "run.dt_output=\"20 yr\"", REPLICATED],
        );
        // the star accreted: every rank removed the same particles, once each
        let npart = ev_column(&ev, "npart");
        assert!(npart.last() < npart.first(), "nothing was accreted: {npart:?}");
    }
}

/// The implicit drag's conjugate gradients, shared out by pair count: a linear law with two
/// species, then the disc's non-linear Epstein/Stokes law (Picard iterations) with individual
/// steps; and the analytic scheme's exponential of several species.
#[test]
fn implicit_and_analytic_drag_are_bit_identical_on_1_2_and_4_ranks() {
    if mpirun_available() {
        let two = "dust.species=[{grain_size=\"1 mm\"}, {grain_size=\"1 cm\"}]";
        same_on_all_rank_counts("dustybox", &["run.t_end=0.05", "dust.integration=\"implicit\"", two]);
        same_on_all_rank_counts("dustybox", &["run.t_end=0.05", "dust.integration=\"analytic\"", two]);
        same_on_all_rank_counts(
            "disc",
            &[
                "setup.n_gas=1000",
                "setup.n_dust=1000",
                "run.t_end=\"20 yr\"",
                "run.dt_output=\"10 yr\"",
                "dust.integration=\"implicit\"",
                REPLICATED,
            ],
        );
    }
}

/// Every other setup, briefly, on 3 ranks against the single process (an uneven cut; the
/// steady shock's inflow and outflow, the collapses' global-step gravity, the Kepler test
/// particles as massless sinks): by default (divided memory) where there is no self-gravity,
/// with replicated memory where there is.
#[test]
fn every_other_setup_is_bit_identical_on_3_ranks() {
    if !mpirun_available() {
        return;
    }
    let cases: [(&str, &[&str]); 9] = [
        ("sedov", &["setup.nx=16", "run.t_end=0.005"]),
        ("uniform", &["setup.nx=12", "run.t_end=0.01"]),
        ("dustyshock", &["run.t_end=0.02"]),
        ("dustyshock_steady", &["dust.K=10", "setup.x_downstream=0.5", "setup.nx=40", "run.t_end=0.05"]),
        ("cold_collapse", &["setup.nx=12", "run.t_end=0.05", REPLICATED]),
        ("evrard", &["setup.nx=12", "run.t_end=0.05", "timestep.individual=true", REPLICATED]),
        ("kepler", &["setup.n_gas=2000", "timestep.individual=true", "run.t_end=0.5"]),
        ("plummer", &["setup.n_gas=2000", "run.t_end=0.05", REPLICATED]),
        ("dustsettle", &["run.t_end=0.5"]),
    ];
    for (setup, sets) in cases {
        let plain = scratch(&format!("{setup}-alone"));
        let mut args = vec!["run", setup, "--out", plain.to_str().unwrap(), "--quiet", "--threads", "1"];
        for s in sets {
            args.extend(["--set", s]);
        }
        let o = Command::new(env!("CARGO_BIN_EXE_dustysph")).args(&args).output().unwrap();
        assert!(o.status.success(), "{setup}: {}", text(&o));
        let three = run_on(3, 1, setup, sets, setup);
        assert!(outcome(&plain, setup) == outcome(&three, setup), "{setup}: 3 ranks differ from 1 process");
        let _ = std::fs::remove_dir_all(plain);
        let _ = std::fs::remove_dir_all(three);
    }
}

/// Column `name` of an `.ev` file, one value per row.
fn ev_column(ev: &str, name: &str) -> Vec<f64> {
    let mut lines = ev.lines();
    let header = lines.next().unwrap();
    let col = header
        .split('[')
        .skip(1)
        .position(|c| c.split(']').next().unwrap().split_whitespace().skip(1).collect::<Vec<_>>().join(" ") == name)
        .unwrap_or_else(|| panic!("no column {name} in {header}"));
    lines.map(|l| l.split_whitespace().nth(col).unwrap().parse().unwrap()).collect()
}

#[test]
fn four_ranks_conserve_mass_and_momentum_and_keep_every_particle_once() {
    if !mpirun_available() {
        return;
    }
    // a periodic box with drag: total momentum is conserved to round-off, mass exactly
    let dir = run_on(4, 1, "dustybox", &["run.t_end=0.1", "dust.K=10"], "conserve");
    let ev = std::fs::read_to_string(dir.join("dustybox01.ev")).unwrap();
    let npart = ev_column(&ev, "npart");
    assert!(npart.iter().all(|&n| n == npart[0]), "particle count changed: {npart:?}");
    let mdust = ev_column(&ev, "mdust001");
    assert!(mdust.iter().all(|&m| m == mdust[0]), "dust mass changed");
    for c in ["px", "py", "pz"] {
        let p = ev_column(&ev, c);
        let scale = ev_column(&ev, "pxdust001")[0].abs().max(1e-300);
        for v in &p {
            assert!((v - p[0]).abs() <= 1e-12 * scale, "{c} drifted from {} to {v}", p[0]);
        }
    }
    // the dust moved and was slowed: the test exercises the drag
    let pd = ev_column(&ev, "pxdust001");
    assert!(pd.last().unwrap().abs() < 0.9 * pd[0].abs(), "dust momentum {pd:?}");
    // every id once, none lost
    let f = hdf5::File::open(last_snapshot(&dir, "dustybox")).unwrap();
    let mut ids: Vec<i64> = Vec::new();
    for g in f.member_names().unwrap().into_iter().filter(|g| g.starts_with("PartType")) {
        ids.extend(f.group(&g).unwrap().dataset("ParticleIDs").unwrap().read_raw::<i64>().unwrap());
    }
    ids.sort_unstable();
    let n = ids.len() as i64;
    assert_eq!(ids, (1..=n).collect::<Vec<_>>(), "ids are not 1..{n} once each");
    assert_eq!(n as f64, npart[0]);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn phantom_dumps_have_one_block_per_rank_and_the_same_particles() {
    if !mpirun_available() {
        return;
    }
    let sets = ["setup.nx=16", "run.t_end=0.02", "output.formats=[\"phantom\"]"];
    let one = run_on(1, 1, "sod", &sets, "dump");
    let four = run_on(4, 1, "sod", &sets, "dump");
    let a = dustysph::io::phantom::read(&one.join("sod_00001")).unwrap();
    let b = dustysph::io::phantom::read(&four.join("sod_00001")).unwrap();
    assert_eq!(a.header.int("nblocks"), Some(1));
    assert_eq!(b.header.int("nblocks"), Some(4));
    assert_eq!(a.n_particles, b.n_particles);
    for tag in ["x", "y", "z", "vx", "h", "u", "iorig"] {
        let (va, vb) = (a.particle_array(tag), b.particle_array(tag));
        assert!(va.is_some() && va.map(|v| v.to_f64()) == vb.map(|v| v.to_f64()), "{tag} differs");
    }
    let _ = std::fs::remove_dir_all(one);
    let _ = std::fs::remove_dir_all(four);
}

/// A SIGTERM to `mpirun` (as a batch system sends before its time limit) reaches every rank;
/// they stop at the same step, rank 0 writes one checkpoint, and the run continues from it on
/// another number of ranks as if never stopped.
#[test]
fn sigterm_to_mpirun_stops_every_rank_at_one_step_and_the_run_continues() {
    if !mpirun_available() {
        return;
    }
    let sets = ["setup.nx=64", "run.t_end=0.6", "run.dt_output=0.05", "run.name=\"long\""];
    let straight = run_on(1, 1, "sod", &sets, "sig-straight");
    let want = outcome(&straight, "long").0;
    let dir = scratch("sig");
    let mut args = vec!["run", "sod", "--out", dir.to_str().unwrap(), "--quiet", "--threads", "1"];
    for s in sets.iter().chain(&["output.checkpoint_every=\"none\""]) {
        args.extend(["--set", s]);
    }
    let mut child = mpirun_command(2, &args).stderr(std::process::Stdio::piped()).spawn().unwrap();
    let first = dir.join("long_00001.h5");
    let start = std::time::Instant::now();
    while !first.exists() {
        assert!(child.try_wait().unwrap().is_none(), "the run ended before its first snapshot");
        assert!(start.elapsed().as_secs() < 300, "no first snapshot");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(!o.status.success(), "a signalled run exits non-zero: {err}");
    assert_eq!(err.matches("terminated (SIGTERM)").count(), 1, "one report, from rank 0: {err}");
    let checkpoints = std::fs::read_dir(&dir)
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "checkpoint"))
        .count();
    assert_eq!(checkpoints, 1, "one checkpoint, at the stop");
    let o = mpirun(4, &["run", "--restart", dir.to_str().unwrap(), "--quiet", "--threads", "1"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(want == snapshot_bits(&last_snapshot(&dir, "long")), "the continued run differs from the straight one");
    let _ = std::fs::remove_dir_all(straight);
    let _ = std::fs::remove_dir_all(dir);
}

/// Sod (32 cells, to t = 0.08) straight on one process, and again stopped after 12 steps on
/// `first.0` ranks (1: a plain process) with the extra settings `first.1`, then continued from
/// its checkpoint on `then.0` ranks with `then.1`. Asserts that the continued run ends on the
/// straight run's snapshot bit for bit; returns its directory and the restart's output.
fn stopped_and_continued(tag: &str, first: (usize, &[&str]), then: (usize, &[&str])) -> (PathBuf, Output) {
    let sets = ["setup.nx=32", "run.t_end=0.08", "run.dt_output=0.02", "run.name=\"long\""];
    let straight = run_on(1, 1, "sod", &sets, &format!("{tag}-straight"));
    let want = outcome(&straight, "long").0;
    let dir = scratch(&format!("{tag}-restart"));
    let mut args = vec!["run", "sod", "--out", dir.to_str().unwrap(), "--quiet", "--threads", "1"];
    for s in sets.iter().chain(first.1).chain(&["run.max_steps=12"]) {
        args.extend(["--set", s]);
    }
    let o = match first.0 {
        1 => Command::new(env!("CARGO_BIN_EXE_dustysph")).args(&args).output().unwrap(),
        ranks => mpirun(ranks, &args),
    };
    assert!(o.status.success() && text(&o).contains("run.max_steps reached"), "{}", text(&o));
    let mut args =
        vec!["run", "--restart", dir.to_str().unwrap(), "--quiet", "--threads", "1", "--set", "run.max_steps=0"];
    for s in then.1 {
        args.extend(["--set", s]);
    }
    let o = mpirun(then.0, &args);
    assert!(o.status.success(), "{}", text(&o));
    assert!(want == snapshot_bits(&last_snapshot(&dir, "long")), "the continued run differs from the straight one");
    let _ = std::fs::remove_dir_all(straight);
    (dir, o)
}

#[test]
fn a_restart_written_by_4_ranks_continues_on_2_bit_for_bit() {
    if !mpirun_available() {
        return;
    }
    let (dir, _) = stopped_and_continued("replicated", (4, &[REPLICATED]), (2, &[]));
    assert!(dir.join("long02.ev").exists(), "the restart starts long02.ev");
    let _ = std::fs::remove_dir_all(dir);
}

/// Divided memory (`run.mpi_memory = "divided"`, stage 2): each rank holds its segment of the
/// curve and a halo; the snapshots and `.ev` files are the single process's bit for bit.
#[test]
fn divided_memory_gives_the_single_process_bits_on_1_2_and_4_ranks() {
    if !mpirun_available() {
        return;
    }
    let divided = "run.mpi_memory=\"divided\"";
    same_on_all_rank_counts("sod", &["setup.nx=32", "run.t_end=0.05", "run.dt_output=0.025", divided]);
    same_on_all_rank_counts("dustybox", &["run.t_end=0.05", "dust.K=10", divided]);
    same_on_all_rank_counts("dustybox", &["run.t_end=0.05", "dust.K=10", "dust.integration=\"analytic\"", divided]);
    let explicit = "dust.integration=\"explicit\"";
    same_on_all_rank_counts("dustywave", &["run.t_end=0.05", "dust.reconstruct=true", explicit, divided]);
    // the implicit drag (one CG solve across the ranks) and the analytic operator form
    let implicit = "dust.integration=\"implicit\"";
    same_on_all_rank_counts(
        "dustybox",
        &["run.t_end=0.05", "dust.K=1000", implicit, "timestep.individual=true", divided],
    );
    let operator = ["dust.integration=\"analytic\"", "dust.analytic_form=\"operator\""];
    same_on_all_rank_counts(
        "dustywave",
        &["run.t_end=0.05", "dust.reconstruct=true", operator[0], operator[1], divided],
    );
}

/// The disc with divided memory: without self-gravity (sink, accretion, explicit and implicit
/// drag, block steps and their limiter) bit for bit; with it, each rank's own trees and the others' locally
/// essential trees give forces to the tree's accuracy, so after 40 yr the particles sit within
/// 1e-6 of their single-process places (measured: 1e-7 at most on 2 ranks) and the totals agree
/// to 1e-6.
#[test]
fn the_disc_with_divided_memory_matches_the_single_process() {
    if !mpirun_available() {
        return;
    }
    let base = ["setup.n_gas=1500", "setup.n_dust=1500", "run.t_end=\"40 yr\"", "run.dt_output=\"20 yr\""];
    let (explicit, divided) = ("dust.integration=\"explicit\"", "run.mpi_memory=\"divided\"");
    let mut no_gravity = base.to_vec();
    no_gravity.extend(["gravity.self_gravity=false", explicit, divided]);
    let ev = same_on_all_rank_counts("disc", &no_gravity);
    let npart = ev_column(&ev, "npart");
    assert!(npart.last() < npart.first(), "nothing was accreted: {npart:?}");
    // the disc's default drag: implicit Epstein by Newton's method, pairs across the cuts
    let mut implicit = base.to_vec();
    implicit.extend(["gravity.self_gravity=false", divided]);
    same_on_all_rank_counts("disc", &implicit);

    let mut gravity = base.to_vec();
    gravity.push(explicit);
    let plain = run_on(1, 1, "disc", &gravity, "divided-gravity");
    let want = snapshot_bits(&last_snapshot(&plain, "disc"));
    let want_ev = std::fs::read_to_string(plain.join("disc01.ev")).unwrap();
    gravity.push(divided);
    for ranks in [2, 4] {
        let dir = run_on(ranks, 1, "disc", &gravity, "divided-gravity");
        let got = snapshot_bits(&last_snapshot(&dir, "disc"));
        let of = |all: &[(String, Vec<u64>)], name: &str| -> Vec<f64> {
            all.iter().find(|(n, _)| n == name).map(|(_, b)| b.iter().map(|&x| f64::from_bits(x)).collect()).unwrap()
        };
        for group in ["PartType0", "PartType2"] {
            let (ids_a, ids_b) =
                (of(&want, &format!("{group}/ParticleIDs")), of(&got, &format!("{group}/ParticleIDs")));
            assert_eq!(ids_a.len(), ids_b.len(), "{ranks} ranks: {group}: the particle counts differ");
            let (xa, xb) = (of(&want, &format!("{group}/Coordinates")), of(&got, &format!("{group}/Coordinates")));
            let r = |x: &[f64]| (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt();
            let worst = xa
                .chunks(3)
                .zip(xb.chunks(3))
                .map(|(a, b)| r(&[a[0] - b[0], a[1] - b[1], a[2] - b[2]]) / r(a))
                .fold(0.0, f64::max);
            assert!(worst > 0.0 && worst < 1e-6, "{ranks} ranks: {group}: a particle moved {worst:e} of its radius");
        }
        let ev = std::fs::read_to_string(dir.join("disc01.ev")).unwrap();
        let (ea, eb) = (ev_column(&want_ev, "etot"), ev_column(&ev, "etot"));
        let (last_a, last_b) = (ea.last().unwrap(), eb.last().unwrap());
        assert!(((last_a - last_b) / last_a).abs() < 1e-6, "{ranks} ranks: total energy {last_b} against {last_a}");
        let _ = std::fs::remove_dir_all(dir);
    }
    let _ = std::fs::remove_dir_all(plain);
}

/// A checkpoint written by 4 ranks of divided memory (gathered on rank 0) continues on 2 as if
/// never stopped.
#[test]
fn a_divided_restart_written_by_4_ranks_continues_on_2_bit_for_bit() {
    if !mpirun_available() {
        return;
    }
    let (dir, _) = stopped_and_continued("divided", (4, &["run.mpi_memory=\"divided\""]), (2, &[]));
    let _ = std::fs::remove_dir_all(dir);
}

/// A checkpoint of one process continues on 2 ranks of divided memory (`--set` on the restart)
/// as if never stopped.
#[test]
fn a_restart_may_switch_to_divided_memory_bit_for_bit() {
    if !mpirun_available() {
        return;
    }
    let (dir, o) = stopped_and_continued("switch", (1, &[]), (2, &["run.mpi_memory=\"divided\""]));
    assert!(text(&o).contains("2 ranks (divided memory)"), "{}", text(&o));
    // and it did run divided: the snapshot's parameters say so
    let f = hdf5::File::open(last_snapshot(&dir, "long")).unwrap();
    let memory: hdf5::types::VarLenUnicode =
        f.group("Parameters").unwrap().attr("run:mpi_memory").unwrap().read_scalar().unwrap();
    assert_eq!(memory.as_str(), "\"divided\"");
    let _ = std::fs::remove_dir_all(dir);
}

/// The number after `"key": ` in a line of JSON.
fn json_number(line: &str, key: &str) -> f64 {
    let at = line.find(&format!("\"{key}\": ")).unwrap_or_else(|| panic!("{key} missing from {line}")) + key.len() + 4;
    let end = line[at..].find([',', '}']).map_or(line.len(), |e| at + e);
    line[at..end].trim().parse().unwrap_or_else(|e| panic!("{key} in {line}: {e}"))
}

#[test]
fn gravity_with_divided_sources_matches_one_process_to_the_trees_accuracy() {
    // issue 7, stage 2: each rank keeps only its Morton segment and receives the others'
    // locally essential trees
    if !mpirun_available() {
        return;
    }
    for ranks in [2, 4] {
        // fixed kernel softening, as the disc's (adaptive softening at the Plummer sphere's
        // large outer h opens most of the core for the outer groups, on one rank as on many)
        let o = mpirun(
            ranks,
            &[
                "bench",
                "gravity",
                "--n",
                "20000",
                "--steps",
                "1",
                "--json",
                "--threads",
                "1",
                "--set",
                "gravity.softening=\"fixed\"",
                "--set",
                "gravity.softening_length=0.02",
            ],
        );
        assert!(o.status.success(), "{}", text(&o));
        let out = String::from_utf8_lossy(&o.stdout);
        let line = out.lines().last().unwrap();
        assert_eq!(json_number(line, "ranks"), ranks as f64, "{line}");
        let (median, p99) = (json_number(line, "median_error"), json_number(line, "p99_error"));
        let (median_1, p99_1) = (json_number(line, "single_median_error"), json_number(line, "single_p99_error"));
        // each rank's tree is built over its own particles, so the errors are not the single
        // tree's, but of its size; a missing or doubled remote piece would add errors of the
        // order of its mass fraction (a tenth or more)
        assert!(p99_1 < 1e-2, "the single tree's own accuracy: {line}");
        assert!(median < 2.0 * median_1 && p99 < 2.0 * p99_1, "{ranks} ranks: {line}");
        assert!(json_number(line, "max_difference_from_single") < 2e-2, "{ranks} ranks: {line}");
        // an essential tree is a part of the others' particles, not all of them (at 20,000
        // particles, 46% on 2 ranks and 38% on 4; the part falls as N grows, 32% at 10⁵)
        let part = json_number(line, "imported_particle_fraction");
        assert!(part > 0.0 && part < 0.7, "{ranks} ranks: {line}");
        assert!(json_number(line, "words_received") > 0.0, "{line}");
    }
}

#[test]
fn densities_with_divided_memory_are_the_single_process_densities_bit_for_bit() {
    // issue 7, stage 2, end to end over MPI: the disc's gas dealt out round robin, cut along
    // the curve and migrated (`partition`), each rank's halo imported (`halo`), and the density
    // loop over own + halo particles
    if !mpirun_available() {
        return;
    }
    for ranks in [2, 3] {
        let sets = ["setup.n_gas=4000", "setup.n_dust=1000", "setup.relax_iterations=0"];
        let mut args = vec!["bench", "decomposition", "--json", "--threads", "1"];
        for s in &sets {
            args.extend(["--set", s]);
        }
        let o = mpirun(ranks, &args);
        assert!(o.status.success(), "{}", text(&o));
        let out = String::from_utf8_lossy(&o.stdout);
        let line = out.lines().last().unwrap();
        assert_eq!(json_number(line, "ranks"), ranks as f64, "{line}");
        assert_eq!(json_number(line, "densities_differing"), 0.0, "{ranks} ranks: {line}");
        assert_eq!(json_number(line, "particles_not_once"), 0.0, "{ranks} ranks: {line}");
        // equal weights: the cut gives every rank its share, to one particle
        let list = |key: &str| -> Vec<f64> {
            let at = line.find(&format!("\"{key}\": [")).unwrap() + key.len() + 5;
            line[at..at + line[at..].find(']').unwrap()].split(", ").map(|v| v.parse().unwrap()).collect()
        };
        let own = list("own");
        assert_eq!(own.iter().sum::<f64>(), 4000.0, "{line}");
        assert!(own.iter().all(|&k| (k - 4000.0 / ranks as f64).abs() <= 1.0), "{line}");
        assert!(list("halo").iter().all(|&k| k > 0.0 && k < 4000.0), "{line}");
    }
}

/// Bad input fails alike on every rank, and the error is printed once, by rank 0, naming the
/// key and its valid range.
#[test]
fn bad_input_under_mpirun_is_reported_once() {
    if !mpirun_available() {
        return;
    }
    let out = scratch("bad-input");
    let o = mpirun(3, &["run", "sod", "--out", out.to_str().unwrap(), "--quiet", "--set", "sph.hfact=-1"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    let said = text(&o);
    assert_eq!(said.matches("error:").count(), 1, "{said}");
    assert!(said.contains("sph.hfact"), "{said}");
    let _ = std::fs::remove_dir_all(out);
}
