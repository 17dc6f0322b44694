//! A NaN in the particle data stops the run with an error naming the particle, the quantity and
//! the step, after a final snapshot.
mod common;
use common::*;
use dustysph::config::SetupName;
use dustysph::driver::{self, RunError};
use dustysph::engine::EngineError;

#[test]
fn nan_stops_the_run_after_a_final_snapshot() {
    let cfg = config(SetupName::Uniform, &["setup.nx=8", "run.name=\"nan\""]);
    let mut sim = simulation(&cfg);
    let i = sim.particles.id.iter().position(|&id| id == 17).unwrap();
    sim.particles.v[i][1] = f64::NAN;
    let dir = std::env::temp_dir().join(format!("dustysph-nan-{}", std::process::id()));
    let err = driver::run(&mut sim, &dir, |_| {}).unwrap_err();
    match &err {
        RunError::Engine { error: EngineError::NonFinite { id, phase, quantity, step }, snapshot: Some(s) } => {
            assert_eq!(phase, "gas");
            assert_eq!(*id, 17);
            assert_eq!(*quantity, "velocity");
            assert_eq!(*step, 0);
            assert!(s.exists(), "final snapshot missing");
        }
        other => panic!("unexpected {other:?}"),
    }
    assert!(err.to_string().contains("particle 17"));
    let _ = std::fs::remove_dir_all(&dir);
}
