//! Shared helpers: small datasets and temporary folders.

use std::path::{Path, PathBuf};

use uada::data::io::{self, WriteOptions};
use uada::data::schema::{DatasetMeta, Transitions};
use uada::tools::collect::{self, Behavior};

/// A fresh empty folder under the target dir, removed and recreated per call.
pub fn temp_dir(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A small Pendulum medium dataset.
pub fn small_dataset(rows: usize) -> (Transitions, DatasetMeta) {
    collect::collect("Pendulum-v1", Behavior::Medium, rows, 7).unwrap()
}

/// Writes a small dataset to `dir/name` and returns the path.
pub fn write_small(dir: &Path, name: &str, rows: usize, row_group_rows: usize) -> PathBuf {
    let (t, m) = small_dataset(rows);
    let path = dir.join(name);
    io::write_transitions(&path, &t, &m, WriteOptions { row_group_rows, ..WriteOptions::default() }).unwrap();
    path
}

/// Files in `dir` (names), sorted; the folder's lock file (`.uada.lock`,
/// which a run takes before anything else) is not one.
pub fn files_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .map(|rd| rd.filter_map(|e| e.ok()).map(|e| e.file_name().to_string_lossy().into_owned()).collect())
        .unwrap_or_default();
    v.retain(|f| f != uada::lock::LOCK_FILE);
    v.sort();
    v
}

/// `a` and `b` are the same f64 up to JSON's parsing: serde_json (without
/// its `float_roundtrip` feature) may read the shortest decimal form of a
/// float back one ulp off, so values that crossed a JSON file are compared
/// to 1e-12 relative.
pub fn same_through_json(a: f64, b: f64) -> bool {
    a == b || (a - b).abs() <= 1e-12 * a.abs().max(b.abs())
}
