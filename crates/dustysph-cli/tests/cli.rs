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
