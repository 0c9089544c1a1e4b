//! Replays the fuzz targets' seed inputs and every saved crash input
//! (`fuzz/regressions/<target>/`) through the code the fuzzer runs: each
//! must end in an error or a result, never a panic.

use std::path::Path;

use uada::data::convert::Format;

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

/// The error reading a saved crash input of the `transition_reader` target gives.
fn reader_error(name: &str) -> (String, String) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/regressions/transition_reader").join(name);
    let r = uada::data::io::TransitionReader::open(&path).and_then(|r| r.collect::<uada::Result<Vec<_>>>());
    let err = r.expect_err("a damaged file must be an error").to_string();
    (path.display().to_string(), err)
}

#[test]
fn a_footer_that_puts_a_column_chunk_outside_the_file_is_an_error_naming_it() {
    // Found by the transition_reader fuzz target: the parquet crate asserted
    // (panicked) on the negative chunk offset while reading.
    let (path, err) = reader_error("crash-4bbaf6aff6cc19c5711ada2c674cf2e1c4eea16b");
    assert!(err.contains(&path) && err.contains("outside the file") && err.contains("row group"), "{err}");
}

#[test]
fn a_dictionary_page_that_is_missing_is_an_error_naming_the_file() {
    // Found by the transition_reader fuzz target: the parquet crate's decoder
    // panicked ("Decoder for dict should have been set") mid-read.
    let (path, err) = reader_error("crash-14ef6b78b6f8e47c1b33bd769d76fa2527f25ce4");
    assert!(err.contains(&path) && err.contains("damaged"), "{err}");
}
