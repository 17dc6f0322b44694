//! The CLI contract: names, exit statuses, error messages and output layout.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn dustysph(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dustysph")).args(args).output().expect("binary runs")
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dustysph-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn header_time(path: &Path) -> f64 {
    let f = hdf5::File::open(path).unwrap();
    f.group("Header").unwrap().attr("Time").unwrap().read_raw::<f64>().unwrap()[0]
}

#[test]
fn run_with_overrides_writes_snapshots_at_output_times() {
    let out = scratch("run");
    let o = dustysph(&[
        "run",
        "sod",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--set",
        "setup.nx=16",
        "--set",
        "run.t_end=0.05",
        "--set",
        "run.dt_output=0.02",
        "--set",
        "run.name=\"tube\"",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let times: Vec<f64> = (0..4).map(|i| header_time(&out.join(format!("tube_{i:05}.h5")))).collect();
    assert_eq!(times[0], 0.0);
    assert!((times[1] - 0.02).abs() < 1e-12 && (times[2] - 0.04).abs() < 1e-12, "{times:?}");
    assert_eq!(times[3], 0.05);
    assert!(!out.join("tube_00004.h5").exists());
    let ev = std::fs::read_to_string(out.join("tube01.ev")).unwrap();
    assert!(ev.starts_with("# [01        time]   [02        ekin]"));
    assert!(ev.lines().count() > 3);
    // the file records the resolved config
    let f = hdf5::File::open(out.join("tube_00003.h5")).unwrap();
    let nx: hdf5::types::VarLenUnicode =
        f.group("Parameters").unwrap().attr("setup:nx").unwrap().read_scalar().unwrap();
    assert_eq!(nx.as_str(), "16");
    let n = f.group("PartType0").unwrap().dataset("Coordinates").unwrap().shape();
    assert_eq!(n[1], 3);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn unknown_key_fails_with_exit_2_naming_it_and_writes_nothing() {
    let out = scratch("unknown");
    let o = dustysph(&["run", "sod", "--out", out.to_str().unwrap(), "--set", "run.t_ned=0.2"]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(e.contains("run.t_ned") && e.contains("run.t_end"), "{e}");
    assert_eq!(e.trim().lines().count(), 1, "one error line: {e}");
    assert!(!out.exists(), "output written before the error");
}

#[test]
fn out_of_range_value_fails_with_exit_2() {
    let out = scratch("range");
    let o = dustysph(&["run", "--out", out.to_str().unwrap(), "--set", "timestep.C_cour=1.5"]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(e.contains("timestep.C_cour") && e.contains("1.5") && e.contains("(0, 1]"), "{e}");
    let o = dustysph(&["run", "--out", out.to_str().unwrap(), "--set", "sph.kernel=\"cubik\""]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("\"cubic\""));
    let o = dustysph(&["run", "--out", out.to_str().unwrap(), "--set", "run.t_end=\"3 au\""]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("length"));
    assert!(!out.exists());
}

#[test]
fn unknown_setup_and_missing_file_fail_with_exit_2() {
    let o = dustysph(&["run", "sodd"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("sodd") && stderr(&o).contains("`sod`"), "{}", stderr(&o));
    let o = dustysph(&["run", "/nonexistent/disc.toml"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("/nonexistent/disc.toml"));
    let bad = scratch("badtoml");
    std::fs::create_dir_all(&bad).unwrap();
    let f = bad.join("bad.toml");
    std::fs::write(&f, "[run\nt_end = 1").unwrap();
    let o = dustysph(&["run", f.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("bad.toml"));
    let _ = std::fs::remove_dir_all(&bad);
}

#[test]
fn params_round_trips() {
    let o = dustysph(&["params", "sedov", "--set", "eos.gamma=1.4", "--set", "timestep.dt_fixed=\"1 yr\""]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).unwrap();
    for key in [
        "name",
        "t_end",
        "dt_output",
        "nx",
        "kernel",
        "hfact",
        "alpha",
        "beta",
        "type",
        "gamma",
        "C_cour",
        "C_force",
        "dt_fixed",
        "length",
        "mass",
    ] {
        assert!(text.contains(&format!("\n{key} = ")), "key {key} missing from params");
    }
    assert!(text.contains("range: (0, 1]"));
    let dir = scratch("params");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("sedov.toml");
    std::fs::write(&file, &text).unwrap();
    let again = dustysph(&["params", file.to_str().unwrap()]);
    assert!(again.status.success(), "{}", stderr(&again));
    assert_eq!(String::from_utf8(again.stdout).unwrap(), text);
    // and the file runs
    let out = dir.join("out");
    let o = dustysph(&[
        "run",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--set",
        "setup.nx=8",
        "--set",
        "run.t_end=0.001",
        "--set",
        "timestep.dt_fixed=5e-4",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out.join("sedov_00001.h5").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn setups_lists_every_setup() {
    let o = dustysph(&["setups"]);
    let text = String::from_utf8(o.stdout).unwrap();
    for s in ["sod", "sedov", "uniform"] {
        assert!(text.lines().any(|l| l.starts_with(s)), "{s} missing");
    }
}

#[test]
fn output_is_identical_with_1_and_2_threads() {
    let run = |threads: &str| {
        let out = scratch(&format!("threads{threads}"));
        let o = dustysph(&[
            "run",
            "sedov",
            "--out",
            out.to_str().unwrap(),
            "--quiet",
            "--threads",
            threads,
            "--set",
            "setup.nx=12",
            "--set",
            "run.t_end=0.01",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let f = hdf5::File::open(out.join("sedov_00001.h5")).unwrap();
        let g = f.group("PartType0").unwrap();
        let x = g.dataset("Coordinates").unwrap().read_raw::<f64>().unwrap();
        let u = g.dataset("InternalEnergies").unwrap().read_raw::<f64>().unwrap();
        let _ = std::fs::remove_dir_all(&out);
        (x.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), u.iter().map(|v| v.to_bits()).collect::<Vec<_>>())
    };
    assert_eq!(run("1"), run("2"));
}

#[test]
fn dust_params_round_trip_and_keys() {
    let o = dustysph(&[
        "params",
        "dustybox",
        "--set",
        "dust.species=[{grain_size=\"1 mm\"}, {grain_size=\"1 cm\", grain_density=\"2.4 g/cm^3\"}]",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).unwrap();
    for key in [
        "drag",
        "integration",
        "K",
        "t_s",
        "grain_density",
        "epstein_prefactor",
        "reconstruct",
        "species",
        "dust_to_gas",
    ] {
        assert!(text.contains(&format!("\n{key} = ")) || text.contains(&format!("\n# {key} = ")), "key {key} missing");
    }
    let dir = scratch("dustparams");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("box.toml");
    std::fs::write(&file, &text).unwrap();
    let again = dustysph(&["params", file.to_str().unwrap()]);
    assert_eq!(String::from_utf8(again.stdout).unwrap(), text);
    // a bad species entry names the key
    let o = dustysph(&[
        "run",
        "dustybox",
        "--out",
        dir.join("x").to_str().unwrap(),
        "--set",
        "dust.species=[{grain_sise=1.0}]",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("dust.species") && stderr(&o).contains("grain_sise"), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sinks_gravity_and_individual_steps_through_the_cli() {
    let dir = scratch("sinks");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("disc.toml");
    std::fs::write(
        &file,
        "[setup]\nname = \"kepler\"\nn_gas = 400\n[run]\nname = \"orbit\"\nt_end = 0.5\ndt_output = 0.25\n\
         [timestep]\nindividual = true\n[gravity]\nself_gravity = true\nopening_angle = 0.7\nsoftening = \"0.05 au\"\n\
         [[sinks]]\nmass = \"1 Msun\"\nposition = [0.0, 0.0, 0.0]\nvelocity = [0.0, 0.0, 0.0]\naccretion_radius = 0.5\n\
         [[sinks]]\nmass = 1e-3\nposition = [8.0, 0.0, 0.0]\nvelocity = [0.0, 0.3536, 0.0]\naccretion_radius = 0.1\n",
    )
    .unwrap();
    let out = dir.join("out");
    let o = dustysph(&["run", file.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
    for k in 1..=2 {
        let ev = std::fs::read_to_string(out.join(format!("orbitSink{k:04}N01.ev"))).unwrap();
        assert!(ev.starts_with("# [01        time]   [02           x]"), "{ev}");
        // header, t = 0, then one row per block
        assert!(ev.lines().count() >= 3, "{ev}");
        let last: f64 = ev.lines().last().unwrap().split_whitespace().next().unwrap().parse().unwrap();
        assert_eq!(last, 0.5);
    }
    let f = hdf5::File::open(out.join("orbit_00002.h5")).unwrap();
    let sinks = f.group("PartType3").unwrap();
    assert_eq!(sinks.dataset("Masses").unwrap().shape(), vec![2]);
    let m: Vec<f64> = sinks.dataset("Masses").unwrap().read_raw().unwrap();
    assert!(m[0] >= 1.0 && m[1] >= 1e-3);
    let n: Vec<u64> = f.group("Header").unwrap().attr("NumPart_ThisFile").unwrap().read_raw().unwrap();
    assert_eq!(n[3], 2);
    assert!(f.group("PartType0").unwrap().dataset("Potentials").is_ok());
    // the resolved configuration lists the sinks, and params round-trips them
    let p = dustysph(&["params", file.to_str().unwrap()]);
    assert!(p.status.success(), "{}", stderr(&p));
    let text = String::from_utf8(p.stdout).unwrap();
    assert_eq!(text.lines().filter(|l| *l == "[[sinks]]").count(), 2, "{text}");
    let again_file = dir.join("again.toml");
    std::fs::write(&again_file, &text).unwrap();
    let again = dustysph(&["params", again_file.to_str().unwrap()]);
    assert_eq!(String::from_utf8(again.stdout).unwrap(), text);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_sinks_and_periodic_gravity_fail_with_clear_errors() {
    let dir = scratch("badsinks");
    let o = dustysph(&["run", "kepler", "--out", dir.to_str().unwrap(), "--set", "sinks=[{mas=1.0}]"]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(e.contains("sinks[0].mas") && e.contains("mass"), "{e}");
    let o = dustysph(&["run", "kepler", "--out", dir.to_str().unwrap(), "--set", "sinks=[{mass=-1.0}]"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("sinks[0].mass"), "{}", stderr(&o));
    let o = dustysph(&[
        "run",
        "kepler",
        "--out",
        dir.to_str().unwrap(),
        "--set",
        "sinks=[{mass=1.0, position=[1.0, 2.0]}]",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("array of 3"), "{}", stderr(&o));
    let o = dustysph(&["run", "uniform", "--out", dir.to_str().unwrap(), "--set", "gravity.self_gravity=true"]);
    assert_ne!(o.status.code(), Some(0));
    let e = stderr(&o);
    assert!(e.contains("gravity.self_gravity") && e.contains("periodic"), "{e}");
    let o = dustysph(&["run", "sod", "--out", dir.to_str().unwrap(), "--set", "gravity.softening=\"3 yr\""]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("gravity.softening"), "{}", stderr(&o));
    let o = dustysph(&[
        "run",
        "dustybox",
        "--out",
        dir.to_str().unwrap(),
        "--set",
        "timestep.individual=true",
        "--set",
        "dust.integration=analytic",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("dust.integration"), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(&dir);
}

/// The gas arrays of an HDF5 snapshot that a restart must reproduce to the bit.
fn gas_state(path: &Path) -> Vec<Vec<u64>> {
    let f = hdf5::File::open(path).unwrap();
    ["Coordinates", "Velocities", "InternalEnergies", "PhantomSmoothingLengths", "Accelerations"]
        .iter()
        .map(|n| {
            let v: Vec<f64> = f.dataset(&format!("PartType0/{n}")).unwrap().read_raw().unwrap();
            v.iter().map(|x| x.to_bits()).collect()
        })
        .collect()
}

const SOD_LONG: [&str; 8] =
    ["--set", "setup.nx=40", "--set", "run.t_end=0.2", "--set", "run.dt_output=0.05", "--set", "run.name=\"long\""];

fn sod_args<'a>(out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut a = vec!["run", "sod", "--out", out, "--quiet", "--threads", "1"];
    a.extend(SOD_LONG);
    a.extend(extra);
    a
}

fn wait_for(path: &Path, child: &mut std::process::Child) {
    let start = std::time::Instant::now();
    while !path.exists() {
        assert!(child.try_wait().unwrap().is_none(), "the run ended before {} appeared", path.display());
        assert!(start.elapsed().as_secs() < 120, "{} never appeared", path.display());
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

#[test]
fn sigterm_checkpoints_and_restart_continues_bit_for_bit() {
    let straight = scratch("sig-straight");
    let o = dustysph(&sod_args(straight.to_str().unwrap(), &[]));
    assert!(o.status.success(), "{}", stderr(&o));
    let want = gas_state(&straight.join("long_00004.h5"));

    let out = scratch("sig");
    let args = sod_args(out.to_str().unwrap(), &["--set", "output.checkpoint_every=\"none\""]);
    let mut child =
        Command::new(env!("CARGO_BIN_EXE_dustysph")).args(&args).stderr(std::process::Stdio::piped()).spawn().unwrap();
    wait_for(&out.join("long_00001.h5"), &mut child);
    Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(143), "SIGTERM: checkpoint, then exit 128 + 15; {}", stderr(&o));
    assert!(stderr(&o).contains("--restart"), "{}", stderr(&o));
    assert!(!out.join("long_00004.h5").exists(), "stopped before the end");
    let o = dustysph(&["run", "--restart", out.to_str().unwrap(), "--quiet", "--threads", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(gas_state(&out.join("long_00004.h5")), want, "restarted run differs from the uninterrupted one");
    assert!(out.join("long02.ev").exists());
    // a restart may extend the run, but not change its physics
    let o = dustysph(&["run", "--restart", out.to_str().unwrap(), "--set", "viscosity.alpha=0.5"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("viscosity.alpha"), "{}", stderr(&o));
    let o = dustysph(&["run", "--restart", out.to_str().unwrap(), "--quiet", "--set", "run.t_end=0.25"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!((header_time(&out.join("long_00005.h5")) - 0.25).abs() < 1e-14);
    let _ = std::fs::remove_dir_all(&straight);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn kill_9_at_any_moment_never_corrupts_a_file_and_the_run_still_ends_bit_for_bit() {
    let straight = scratch("k9-straight");
    let o = dustysph(&sod_args(straight.to_str().unwrap(), &[]));
    assert!(o.status.success(), "{}", stderr(&o));
    let want = gas_state(&straight.join("long_00004.h5"));

    let out = scratch("k9");
    let dir = out.to_str().unwrap();
    let first = sod_args(dir, &["--set", "output.checkpoint_every=\"1 steps\""]);
    let restart = ["run", "--restart", dir, "--quiet", "--threads", "1"];
    let mut kills = 0;
    for round in 0..40u64 {
        let args: Vec<&str> = if round == 0 { first.clone() } else { restart.to_vec() };
        let mut child = Command::new(env!("CARGO_BIN_EXE_dustysph")).args(&args).spawn().unwrap();
        // a different moment each round: during steps, snapshot and checkpoint writes
        std::thread::sleep(std::time::Duration::from_millis(150 + 37 * (round % 7)));
        if child.try_wait().unwrap().is_some() {
            break;
        }
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        kills += 1;
        for (_, p) in dustysph::io::checkpoint::list(&out) {
            dustysph::io::checkpoint::Checkpoint::read(&p).expect("every checkpoint reads back whole");
        }
        for e in std::fs::read_dir(&out).unwrap().flatten() {
            let p = e.path();
            let name = p.file_name().unwrap().to_str().unwrap().to_owned();
            if name.starts_with("long_") && p.extension().is_none() {
                dustysph::io::phantom::read(&p).expect("every dump reads back whole");
            }
            if name.ends_with(".h5") {
                hdf5::File::open(&p).expect("every snapshot opens");
            }
        }
    }
    assert!(kills >= 2, "the run was killed only {kills} times");
    if !out.join("long_00004.h5").exists() {
        let o = dustysph(&restart);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    assert_eq!(gas_state(&out.join("long_00004.h5")), want, "killed-and-restarted run differs");
    let _ = std::fs::remove_dir_all(&straight);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn wallclock_limit_checkpoints_and_exits_cleanly() {
    let out = scratch("wall");
    let o = dustysph(&sod_args(out.to_str().unwrap(), &["--set", "run.wallclock_limit=\"0.3 s\""]));
    assert!(o.status.success(), "a wall-clock stop is a clean exit: {}", stderr(&o));
    assert!(stderr(&o).contains("run.wallclock_limit reached"), "{}", stderr(&o));
    assert!(!out.join("long_00004.h5").exists());
    // each batch job gets the same budget: restart until the run is done
    let mut jobs = 1;
    while !out.join("long_00004.h5").exists() {
        let o = dustysph(&["run", "--restart", out.to_str().unwrap(), "--quiet"]);
        assert!(o.status.success(), "{}", stderr(&o));
        jobs += 1;
        assert!(jobs < 100);
    }
    assert!(jobs >= 3, "a 1.8 s run in 0.3 s jobs took only {jobs} jobs");
    let o = dustysph(&["run", "sod", "--set", "run.wallclock_limit=\"3 weeks\""]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("run.wallclock_limit"), "{}", stderr(&o));
    let _ = std::fs::remove_dir_all(&out);
}

/// A batch system's suspension (SIGSTOP, then SIGCONT) in the middle of a step does not make
/// `run.wallclock_limit` think steps take that long: the run, about 2 s of work, still ends
/// within its 30 s after a 15 s pause (judged by the paused step, 1.5 × 15 s would not fit).
#[test]
fn a_suspension_does_not_stop_a_wallclock_limited_run_early() {
    let out = scratch("suspend");
    let args = sod_args(out.to_str().unwrap(), &["--set", "run.wallclock_limit=\"30 s\""]);
    let mut child =
        Command::new(env!("CARGO_BIN_EXE_dustysph")).args(&args).stderr(std::process::Stdio::piped()).spawn().unwrap();
    wait_for(&out.join("long_00001.h5"), &mut child);
    let pid = child.id().to_string();
    Command::new("kill").args(["-STOP", &pid]).status().unwrap();
    std::thread::sleep(std::time::Duration::from_secs(15));
    Command::new("kill").args(["-CONT", &pid]).status().unwrap();
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!stderr(&o).contains("run.wallclock_limit reached"), "stopped early: {}", stderr(&o));
    assert!(out.join("long_00004.h5").exists(), "the run did not reach its end");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_run_starts_from_a_phantom_dump_and_bad_dumps_are_refused() {
    let first = scratch("from-a");
    let o = dustysph(&[
        "run",
        "disc",
        "--out",
        first.to_str().unwrap(),
        "--quiet",
        "--set",
        "setup.n_gas=600",
        "--set",
        "setup.n_dust=200",
        "--set",
        "run.t_end=\"2 yr\"",
        "--set",
        "run.dt_output=\"1 yr\"",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let dump = first.join("disc_00002");
    let second = scratch("from-b");
    let o = dustysph(&[
        "run",
        "disc",
        "--from",
        dump.to_str().unwrap(),
        "--out",
        second.to_str().unwrap(),
        "--quiet",
        "--set",
        "run.t_end=\"3 yr\"",
        "--set",
        "run.dt_output=\"1 yr\"",
        "--set",
        "run.name=\"cont\"",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let t_dump = header_time(&first.join("disc_00002.h5"));
    assert_eq!(header_time(&second.join("cont_00000.h5")), t_dump, "the run starts at the dump's time");
    assert!(second.join("cont_00001.h5").exists());
    let bad = second.join("truncated");
    let bytes = std::fs::read(&dump).unwrap();
    std::fs::write(&bad, &bytes[..bytes.len() / 2]).unwrap();
    for (file, want) in [(bad.clone(), "record"), (first.join("disc_00002.h5"), "record 1")] {
        let o = dustysph(&["run", "disc", "--from", file.to_str().unwrap(), "--out", second.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        let e = stderr(&o);
        assert!(e.contains(file.to_str().unwrap()) && e.contains(want), "{e}");
        assert!(!e.contains("panicked"), "{e}");
    }
    let _ = std::fs::remove_dir_all(&first);
    let _ = std::fs::remove_dir_all(&second);
}

#[test]
fn every_bench_prints_one_line_of_json_with_the_contract_keys() {
    // issue 8: `bench disc` (tested below) and `bench uniform`, `bench gravity`, `bench drag`
    let small = ["--n", "1500", "--steps", "1", "--json", "--threads", "1"];
    for target in ["uniform", "gravity", "drag"] {
        let mut args = vec!["bench", target];
        args.extend(small);
        let o = dustysph(&args);
        assert!(o.status.success(), "{target}: {}", stderr(&o));
        let out = String::from_utf8_lossy(&o.stdout);
        let line = out.lines().last().unwrap();
        assert!(line.starts_with('{') && line.ends_with('}'), "{target}: {line}");
        assert!(line.contains(&format!("\"problem\": \"{target}\"")), "{line}");
        for key in [
            "kernel",
            "threads",
            "n_particles",
            "wall_s",
            "particle_updates",
            "particle_updates_per_s",
            "peak_rss_bytes",
        ] {
            assert!(line.contains(&format!("\"{key}\": ")), "{target}: {key} missing from {line}");
        }
        assert!(line.contains("\"threads\": 1,") && line.contains("\"kernel\": \""), "{line}");
    }
}

#[test]
fn bench_decomposition_measures_halos_and_essential_trees_that_grow_with_the_pieces() {
    let o = dustysph(&[
        "bench",
        "decomposition",
        "--json",
        "--pieces",
        "2,8",
        "--set",
        "setup.n_gas=2000",
        "--set",
        "setup.n_dust=1000",
        "--set",
        "setup.relax_iterations=0",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    let line = out.lines().last().unwrap();
    assert!(line.starts_with("{\"problem\": \"decomposition\", \"kernel\": \"quintic\""), "{line}");
    assert!(line.contains("\"n_particles\": 3000,") && line.contains("\"particle_updates\": 0,"), "{line}");
    // the number after `"key": ` at each occurrence
    let values = |key: &str| -> Vec<f64> {
        line.match_indices(&format!("\"{key}\": "))
            .map(|(at, m)| {
                let rest = &line[at + m.len()..];
                rest[..rest.find([',', '}']).unwrap()].parse().unwrap()
            })
            .collect()
    };
    assert_eq!(values("pieces"), vec![2.0, 8.0], "{line}");
    assert_eq!(values("own"), vec![1500.0, 375.0], "{line}");
    let (halo, fraction) = (values("halo"), values("fraction_of_state"));
    assert!(halo.iter().all(|&h| h > 0.0) && values("essential_words").iter().all(|&w| w > 0.0), "{line}");
    // smaller pieces: more of their neighbours lie in other pieces
    assert!(fraction[1] > fraction[0] && halo[1] / 375.0 > halo[0] / 1500.0, "{line}");
    // a piece cannot import more particles than the others hold
    assert!(halo[0] <= 1500.0 && values("halo_max").iter().all(|&h| h < 3000.0), "{line}");
}

#[test]
fn bench_disc_prints_one_line_of_json_with_the_contract_keys() {
    let o = dustysph(&[
        "bench",
        "disc",
        "--json",
        "--threads",
        "1",
        "--t-end",
        "1 yr",
        "--set",
        "setup.n_gas=600",
        "--set",
        "setup.n_dust=300",
        "--set",
        "setup.relax_iterations=0",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    let line = out.lines().last().unwrap();
    assert!(line.starts_with('{') && line.ends_with('}'), "{line}");
    for key in [
        "\"problem\": \"disc\"",
        "\"kernel\": \"quintic\"",
        "\"threads\": 1",
        "\"n_particles\": 900",
        "\"wall_s\"",
        "\"particle_updates\"",
        "\"particle_updates_per_s\"",
        "\"peak_rss_bytes\"",
        "\"load_average\": [",
        "\"t_end_yr\": 1",
    ] {
        assert!(line.contains(key), "{key} missing from {line}");
    }
    let o = dustysph(&[
        "bench",
        "disc",
        "--t-end",
        "1 yr",
        "--kernel",
        "cubic",
        "--set",
        "setup.n_gas=300",
        "--set",
        "setup.n_dust=300",
        "--set",
        "setup.relax_iterations=0",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let table = String::from_utf8_lossy(&o.stdout);
    for row in ["wall time", "particle updates", "updates per second", "peak memory", "self-gravity", "drag", "I/O"] {
        assert!(table.contains(row), "{row} missing from the table:\n{table}");
    }
    assert!(table.contains("kernel cubic"), "{table}");
}

#[test]
fn bench_disc_progress_gives_a_line_per_output_time_to_a_log() {
    let args = ["bench", "disc", "--t-end", "2 yr", "--set", "setup.n_gas=300", "--set", "setup.n_dust=300"];
    let relax = ["--set", "setup.relax_iterations=0", "--set", "run.dt_output=\"1 yr\""];
    let quiet = dustysph(&[&args[..], &relax[..]].concat());
    assert!(quiet.status.success(), "{}", stderr(&quiet));
    assert!(!stderr(&quiet).contains(" of 2 yr"), "progress without --progress: {}", stderr(&quiet));
    let o = dustysph(&[&args[..], &relax[..], &["--progress"]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    let lines: Vec<String> = stderr(&o).lines().filter(|l| l.contains(" of 2 yr")).map(String::from).collect();
    assert_eq!(lines.len(), 2, "{}", stderr(&o));
    assert!(
        lines[0].trim_start().starts_with("1 of 2 yr") && lines[1].trim_start().starts_with("2 of 2 yr"),
        "{lines:?}"
    );
    assert!(lines.iter().all(|l| !l.contains('\r') && l.contains(" updates, ")), "{lines:?}");
}
