//! Entry points of the fuzz targets in `fuzz/` (cargo-fuzz), kept in the
//! library so the regression test replays every saved crash input through
//! exactly the code the fuzzer ran.
//!
//! Each function takes arbitrary bytes, writes them where the reader expects
//! a file, and runs the reader to the end. Errors are the expected outcome
//! for most inputs; a panic, hang or abort is a bug.

use std::path::PathBuf;

use crate::data::convert::{ConvertOptions, Format};
use crate::data::io::{Codec, TransitionReader};
use crate::pipeline::config::PipelineConfig;

/// libfuzzer-sys installs a panic hook that aborts at once, even for a
/// panic the code under test catches and reports as an error (as
/// [`crate::data::io::guard_panics`] does). Restoring the default hook keeps those
/// recoverable; a panic that escapes still reaches libfuzzer-sys's own
/// `catch_unwind`, which aborts and records the crash.
fn init() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = std::panic::take_hook();
    });
}

fn scratch(name: &str) -> PathBuf {
    init();
    let dir = std::env::temp_dir().join(format!("uada-fuzz-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&dir);
    dir.join(name)
}

/// The Parquet transition reader: open, then decode every block.
pub fn transition_reader(data: &[u8]) {
    let path = scratch("input.parquet");
    if std::fs::write(&path, data).is_err() {
        return;
    }
    if let Ok(reader) = TransitionReader::open_with_batch_rows(&path, 64) {
        for block in reader {
            if block.is_err() {
                break;
            }
        }
    }
    // The source stage's reader, whose row groups in the writer's layout
    // decode straight from their pages.
    let _ = crate::data::io::for_each_block_parallel(&path, 64, 1, |_| Ok(()));
}

/// A converter on a file of the given format, output to a scratch Parquet file.
pub fn convert(format: Format, data: &[u8]) {
    let ext = match format {
        Format::D4rl => "hdf5",
        Format::Npz => "npz",
        Format::Csv => "csv",
        Format::ParquetFlat => "parquet",
        Format::Minari => "hdf5",
    };
    let input = scratch(&format!("input.{ext}"));
    let output = scratch("output.parquet");
    if std::fs::write(&input, data).is_err() {
        return;
    }
    let opts = ConvertOptions {
        format: Some(format),
        env: Some("Pendulum-v1".into()),
        row_group_rows: 256,
        codec: Codec::Snappy,
        chunk_rows: 64,
        progress: false,
    };
    let _ = crate::data::convert::convert(&input, &output, &opts);
}

/// The pipeline-file parser and validator.
pub fn pipeline_toml(data: &[u8]) {
    init();
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(cfg) = PipelineConfig::from_toml(text, std::path::Path::new("fuzz.toml")) {
        let _ = cfg.validate();
        let _ = crate::pipeline::resume::fingerprint(&cfg, cfg.seed, 3, 1, 10);
    }
}
