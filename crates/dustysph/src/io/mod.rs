//! Output: SWIFT-flavoured HDF5 snapshots, Phantom native dumps, Phantom-format `.ev`
//! diagnostics, checkpoints, atomic writes.
//!
//! Every file that replaces an earlier one is written to a temporary file in the same directory
//! and renamed into place, so an interrupted run never leaves a truncated snapshot and never
//! damages an earlier one.

pub mod checkpoint;
pub mod ev;
pub mod phantom;
pub mod phantom_sim;
#[cfg(feature = "hdf5")]
pub mod snapshot;

use std::io;
use std::path::{Path, PathBuf};

/// Write a file atomically: `write` fills a temporary path next to `path`, which is then renamed.
pub fn write_atomically<E: From<io::Error>>(path: &Path, write: impl FnOnce(&Path) -> Result<(), E>) -> Result<(), E> {
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp: PathBuf = dir.join(format!(".{name}.tmp{}", std::process::id()));
    match write(&tmp) {
        Ok(()) => {
            std::fs::rename(&tmp, path)?;
            Ok(())
        }
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

/// The name of the temporary file that [`write_atomically`] fills for `name`: `.<name>.tmp<pid>`.
fn is_temporary(name: &str) -> bool {
    name.starts_with('.')
        && name.rsplit_once(".tmp").is_some_and(|(_, pid)| !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()))
}

/// Delete the temporary files that a killed process left in `dir` (never a finished file).
pub fn remove_stale_temporaries(dir: &Path) {
    for name in file_names(dir).iter().filter(|n| is_temporary(n)) {
        let _ = std::fs::remove_file(dir.join(name));
    }
}

/// The names of the files in `dir` (none if it cannot be read).
pub fn file_names(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| e.file_name().to_str().map(str::to_owned))
        .collect()
}

/// One more than the highest snapshot index of run `name` in `dir` (HDF5 or Phantom dump);
/// None if there is none.
pub fn next_snapshot_index(dir: &Path, name: &str) -> Option<usize> {
    let index = |f: &str| -> Option<usize> {
        let num = f.strip_prefix(name)?.strip_prefix('_')?;
        let num = num.strip_suffix(".h5").unwrap_or(num);
        (num.len() == 5).then(|| num.parse().ok()).flatten()
    };
    file_names(dir).iter().filter_map(|f| index(f)).max().map(|k| k + 1)
}

/// `DIR/<name>_NNNNN.h5`.
pub fn snapshot_path(dir: &Path, name: &str, index: usize) -> PathBuf {
    dir.join(format!("{name}_{index:05}.h5"))
}

/// `DIR/<name>_NNNNN`: the Phantom full dump next to the HDF5 snapshot.
pub fn dump_path(dir: &Path, name: &str, index: usize) -> PathBuf {
    dir.join(format!("{name}_{index:05}"))
}

/// `DIR/<name>NN.ev` (NN = 01 for a fresh run, +1 per restart).
pub fn ev_path(dir: &Path, name: &str, number: usize) -> PathBuf {
    dir.join(format!("{name}{number:02}.ev"))
}

/// The `.ev` file of sink `k` (1-based) of run `name` in its `number`-th part (01 for a fresh
/// run, +1 per restart): `DIR/<name>Sink<kkkk>N<nn>.ev`, Phantom's name.
pub fn sink_ev_path(dir: &Path, name: &str, k: usize, number: usize) -> PathBuf {
    dir.join(format!("{name}Sink{k:04}N{number:02}.ev"))
}

/// The number of the next `.ev` file of run `name` in `dir`: one more than the highest there.
pub fn next_ev_number(dir: &Path, name: &str) -> usize {
    let number = |f: &str| -> Option<usize> {
        let num = f.strip_prefix(name)?.strip_suffix(".ev")?;
        (num.len() == 2).then(|| num.parse().ok()).flatten()
    };
    file_names(dir).iter().filter_map(|f| number(f)).max().unwrap_or(0) + 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failed_write_leaves_the_old_file() {
        let dir = std::env::temp_dir().join(format!("dustysph-atomic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.txt");
        std::fs::write(&path, "old").unwrap();
        let r: Result<(), io::Error> = write_atomically(&path, |tmp| {
            std::fs::write(tmp, "partial")?;
            Err(io::Error::other("interrupted"))
        });
        assert!(r.is_err());
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "old");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1, "temporary file left behind");
        write_atomically::<io::Error>(&path, |tmp| std::fs::write(tmp, "new")).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "new");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
