//! Replays the fuzz targets' seed inputs and every saved crash input
//! (`fuzz/regressions/<target>/`) through the code the fuzzer runs: each
//! must end in an error or a result, never a panic.

use std::path::Path;

use uada::convert::Format;

fn replay(target: &str, run: impl Fn(&[u8])) -> usize {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz");
    let mut n = 0;
    for kind in ["seeds", "regressions"] {
        let dir = root.join(kind).join(target);
        let Ok(rd) = std::fs::read_dir(&dir) else { continue };
        let mut files: Vec<_> = rd.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.is_file()).collect();
        files.sort();
        for f in files {
            if f.file_name().is_some_and(|n| n.to_string_lossy().starts_with('.')) {
                continue;
            }
            let bytes = std::fs::read(&f).unwrap();
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(&bytes)));
            assert!(r.is_ok(), "{target}: {} panics", f.display());
            n += 1;
        }
    }
    n
}

#[test]
fn fuzz_seeds_and_saved_crashes_never_panic() {
    assert!(replay("transition_reader", uada::fuzzing::transition_reader) >= 1);
    assert!(replay("convert_hdf5", |d| uada::fuzzing::convert(Format::D4rl, d)) >= 1);
    assert!(replay("convert_npz", |d| uada::fuzzing::convert(Format::Npz, d)) >= 1);
    assert!(replay("convert_csv", |d| uada::fuzzing::convert(Format::Csv, d)) >= 1);
    assert!(replay("pipeline_toml", uada::fuzzing::pipeline_toml) >= 1);
}
