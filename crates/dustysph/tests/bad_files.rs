//! Damaged and foreign files are refused with an error naming the file and what was expected,
//! never a panic and never a partial read: the regression corpus in tests/data/bad (made by
//! scripts/make-bad-files.py), and random damage to good files (property tests).
use dustysph::config::Config;
use dustysph::io::checkpoint::Checkpoint;
use dustysph::io::phantom;
use proptest::prelude::*;
use std::path::{Path, PathBuf};

fn data(dir: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data").join(dir)
}

fn good_dump() -> Vec<u8> {
    std::fs::read(data("good").join("dustybox_00001")).unwrap()
}

fn good_checkpoint() -> Vec<u8> {
    std::fs::read(data("good").join("dustybox_00001.checkpoint")).unwrap()
}

#[test]
fn the_good_files_read() {
    let d = phantom::read(&data("good").join("dustybox_00001")).unwrap();
    assert!(d.n_particles > 0 && d.particle_array("x").is_some());
    let c = Checkpoint::read(&data("good").join("dustybox_00001.checkpoint")).unwrap();
    dustysph::Simulation::from_checkpoint(&c).unwrap();
}

#[test]
fn every_bad_file_of_the_corpus_is_refused_by_name() {
    let mut seen = 0;
    for e in std::fs::read_dir(data("bad")).unwrap().flatten() {
        let p = e.path();
        let name = p.file_name().unwrap().to_str().unwrap().to_owned();
        let message = if name.starts_with("dump_") {
            phantom::read(&p).map(|_| ()).unwrap_err().to_string()
        } else if name.starts_with("checkpoint_") {
            Checkpoint::read(&p).map(|_| ()).unwrap_err().to_string()
        } else {
            continue;
        };
        assert!(message.contains(&name), "{name}: the error must name the file: {message}");
        seen += 1;
    }
    assert!(seen >= 14, "only {seen} bad files found");
}

#[test]
fn errors_name_the_record_and_what_was_expected() {
    let e = phantom::read(&data("bad").join("dump_truncated_in_arrays")).unwrap_err();
    assert!(e.record > 20 && e.message.contains("array `") && e.message.contains("truncated"), "{e}");
    let e = phantom::read(&data("bad").join("dump_big_endian")).unwrap_err();
    assert!(e.record == 1 && e.message.contains("big-endian"), "{e}");
    let e = phantom::read(&data("bad").join("dump_small_dump")).unwrap_err();
    assert!(e.record == 2 && e.message.contains("small dump"), "{e}");
    let e = Checkpoint::read(&data("bad").join("checkpoint_one_bit_flipped")).unwrap_err();
    assert!(e.message.contains("checksum"), "{e}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn a_damaged_dump_never_panics(edits in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
                                   cut in any::<prop::sample::Index>()) {
        let mut b = good_dump();
        for (i, v) in &edits {
            let k = i.index(b.len());
            b[k] = *v;
        }
        let n = b.len();
        let truncated = &b[..cut.index(n + 1).max(n / 2)];
        // either a clean read of a file that is still a valid dump, or an error naming it
        for bytes in [&b[..], truncated] {
            match phantom::parse(Path::new("fuzzed"), bytes) {
                Ok(d) => {
                    prop_assert!(d.particles.iter().all(|a| a.values.len() == d.n_particles));
                    // and the mapping onto a simulation's initial conditions refuses or accepts it cleanly
                    let mut cfg = dustysph::setups::default_config(dustysph::config::SetupName::Dustybox);
                    if let Err(e) = dustysph::io::phantom_sim::initial_conditions(&d, &mut cfg, "fuzzed") {
                        prop_assert!(e.starts_with("fuzzed"), "{}", e);
                    }
                }
                Err(e) => prop_assert!(e.to_string().starts_with("fuzzed")),
            }
        }
    }

    #[test]
    fn a_damaged_checkpoint_is_always_refused(i in any::<prop::sample::Index>(), bit in 0u8..8) {
        let mut b = good_checkpoint();
        let k = i.index(b.len());
        b[k] ^= 1 << bit;
        prop_assert!(Checkpoint::from_bytes(Path::new("fuzzed"), &b).is_err());
    }

    #[test]
    fn any_toml_table_gives_a_config_or_an_error_naming_a_key(
        section in prop::sample::select(vec!["run", "sph", "eos", "dust", "gravity", "output", "timestep", "setup", "units", "nonsense"]),
        key in "[a-z_A-Z]{1,14}",
        value in prop_oneof![
            any::<f64>().prop_map(toml::Value::Float),
            any::<i64>().prop_map(toml::Value::Integer),
            "[ -~]{0,20}".prop_map(toml::Value::String),
            any::<bool>().prop_map(toml::Value::Boolean),
            Just(toml::Value::Array(vec![toml::Value::String("hdf5".into()), toml::Value::Integer(3)])),
        ]) {
        let mut inner = toml::Table::new();
        inner.insert(key.clone(), value);
        let mut t = toml::Table::new();
        t.insert(section.to_string(), toml::Value::Table(inner));
        let mut cfg = Config::default();
        if let Err(e) = cfg.apply_table(&t) {
            prop_assert!(!e.key.is_empty() && !e.message.is_empty());
        }
    }

    #[test]
    fn every_real_key_rejects_nonsense_values_by_name(idx in any::<prop::sample::Index>(), text in "[ -~]{0,12}") {
        let keys = Config::all_keys();
        let key = &keys[idx.index(keys.len())];
        let (sec, name) = key.split_once('.').unwrap();
        let name = if name == "r#type" { "type" } else { name };
        let mut inner = toml::Table::new();
        inner.insert(name.to_string(), toml::Value::String(text));
        let mut t = toml::Table::new();
        t.insert(sec.to_string(), toml::Value::Table(inner));
        let mut cfg = Config::default();
        if let Err(e) = cfg.apply_table(&t) {
            prop_assert!(e.key.contains(name) || e.key.contains(sec), "{e}");
        }
    }
}
