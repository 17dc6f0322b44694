//! `dustysph plot`: the figures, drawn by `python/dustysph/plot.py` (numpy, h5py, matplotlib),
//! which is compiled into the binary and run with the first Python that has those packages:
//! `$DUSTYSPH_PYTHON`, the repository's `.venv` (next to the binary's `target/` or in the
//! working directory), then `python3`.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The plotting script.
const PLOT_PY: &str = include_str!("../../../python/dustysph/plot.py");
/// What the script imports.
const NEEDS: &str = "import numpy, h5py, matplotlib";

/// Candidate interpreters, in order of preference.
fn candidates() -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Some(p) = std::env::var_os("DUSTYSPH_PYTHON") {
        out.push(PathBuf::from(p));
    }
    if let Ok(exe) = std::env::current_exe() {
        // target/{release,debug}/dustysph -> the repository root
        if let Some(root) = exe.parent().and_then(Path::parent).and_then(Path::parent) {
            out.push(root.join(".venv/bin/python"));
        }
    }
    out.push(PathBuf::from(".venv/bin/python"));
    out.push(PathBuf::from("python3"));
    out
}

/// The first interpreter that imports numpy, h5py and matplotlib.
fn python() -> Result<PathBuf, String> {
    for p in candidates() {
        let ok = Command::new(&p).args(["-c", NEEDS]).output().map(|o| o.status.success()).unwrap_or(false);
        if ok {
            return Ok(p);
        }
    }
    Err("dustysph plot needs Python 3 with numpy, h5py and matplotlib: `scripts/setup-python.sh` installs them \
         into .venv, or set DUSTYSPH_PYTHON to an interpreter that has them"
        .into())
}

/// Run the plotting script with `args` (`KIND PATH [options]`).
pub fn plot(args: &[String]) -> Result<(), String> {
    let py = python()?;
    let status = Command::new(&py)
        .arg("-c")
        .arg(PLOT_PY)
        .args(args)
        .status()
        .map_err(|e| format!("cannot run {}: {e}", py.display()))?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("the figure was not written ({} {} exited with {status})", py.display(), args.join(" ")))
    }
}
