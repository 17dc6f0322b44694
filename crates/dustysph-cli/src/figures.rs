//! `dustysph plot`: the figures, drawn by `python/dustysph/plot.py` on the package's readers and
//! analysis (numpy, pandas, h5py, matplotlib). The package's pure-Python modules are compiled
//! into the binary, unpacked into a private directory and run with the first Python that has
//! those packages: `$DUSTYSPH_PYTHON`, the repository's `.venv` (next to the binary's `target/`
//! or in the working directory), then `python3`. The binary thus always draws with the code it
//! was built with, whether or not the Python package is installed.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The package's pure-Python modules the figures use.
const MODULES: [(&str, &str); 6] = [
    ("__init__.py", "\"\"\"dustysph's pure-Python modules, unpacked by `dustysph plot`.\"\"\"\n"),
    ("io.py", include_str!("../../../python/dustysph/io.py")),
    ("snapshot.py", include_str!("../../../python/dustysph/snapshot.py")),
    ("disc.py", include_str!("../../../python/dustysph/disc.py")),
    ("maps.py", include_str!("../../../python/dustysph/maps.py")),
    ("plot.py", include_str!("../../../python/dustysph/plot.py")),
];
/// What the figures import.
const NEEDS: &str = "import numpy, pandas, h5py, matplotlib";

/// Unpack the modules into a directory of this binary's own (one per version and process).
fn unpack() -> Result<PathBuf, String> {
    let root = std::env::temp_dir().join(format!("dustysph-py-{}-{}", env!("CARGO_PKG_VERSION"), std::process::id()));
    let pkg = root.join("dustysph");
    std::fs::create_dir_all(&pkg).map_err(|e| format!("{}: {e}", pkg.display()))?;
    for (name, text) in MODULES {
        std::fs::write(pkg.join(name), text).map_err(|e| format!("{}: {e}", pkg.join(name).display()))?;
    }
    Ok(root)
}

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
    let root = unpack()?;
    let status = Command::new(&py)
        .arg("-c")
        .arg("import sys; sys.path.insert(0, sys.argv.pop(1)); from dustysph.plot import main; main()")
        .arg(&root)
        .args(args)
        .status()
        .map_err(|e| format!("cannot run {}: {e}", py.display()));
    let _ = std::fs::remove_dir_all(&root);
    let status = status?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("the figure was not written ({} {} exited with {status})", py.display(), args.join(" ")))
    }
}
