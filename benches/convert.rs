//! D4RL conversion: throughput and peak memory against a plain HDF5 → Arrow read.
//!
//! `cargo bench --bench convert` makes (once) a 2-million-row D4RL-shaped
//! HDF5 file (obs 17, act 6, h5py defaults: gzip-compressed chunks; needs
//! python3 with h5py and numpy) under `target/bench/`, then runs, each in a
//! child process so its peak RSS is its own:
//! - `uada convert` on it (streaming, validating, writing zstd Parquet);
//! - the baseline: the same datasets read whole with `hdf5-reader` into
//!   Arrow arrays, no validation, nothing written.
//!
//! It prints rows/s and peak RSS of both, their ratio, and peak RSS as a
//! multiple of the output's in-memory size (rows × (2·obs + act + 1) × 4
//! bytes + flags and ids). `UADA_BENCH_ROWS` changes the row count.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

fn peak_rss_kib(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| l.split_whitespace().nth(1)).and_then(|v| v.parse().ok())
}

/// Runs a command, returning (seconds, peak RSS in KiB).
fn measure(mut cmd: Command) -> (f64, u64) {
    let t0 = Instant::now();
    let mut child = cmd.spawn().expect("start child");
    let pid = child.id();
    let mut peak = 0;
    loop {
        if let Some(k) = peak_rss_kib(pid) {
            peak = peak.max(k);
        }
        match child.try_wait().expect("wait") {
            Some(status) => {
                assert!(status.success(), "{cmd:?} failed");
                break;
            }
            None => std::thread::sleep(Duration::from_millis(5)),
        }
    }
    (t0.elapsed().as_secs_f64(), peak)
}

/// The baseline: read every dataset whole into Arrow arrays.
fn baseline(path: &Path) {
    use arrow::array::{BooleanArray, FixedSizeListArray, Float32Array};
    use arrow::datatypes::{DataType, Field};
    use std::sync::Arc;
    let f = hdf5_reader::Hdf5File::open(path).unwrap();
    let read = |k: &str| -> Vec<f32> { f.dataset(k).unwrap().read_array::<f32>().unwrap().iter().copied().collect() };
    let list = |v: Vec<f32>, w: i32| {
        FixedSizeListArray::new(Arc::new(Field::new("item", DataType::Float32, false)), w, Arc::new(Float32Array::from(v)), None)
    };
    let obs = list(read("observations"), 17);
    let act = list(read("actions"), 6);
    let rew = Float32Array::from(read("rewards"));
    let flags = |k: &str| BooleanArray::from(f.dataset(k).unwrap().read_raw_bytes().unwrap().iter().map(|&b| b != 0).collect::<Vec<_>>());
    let (t, o) = (flags("terminals"), flags("timeouts"));
    std::hint::black_box((obs, act, rew, t, o));
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() == 3 && args[1] == "--baseline" {
        baseline(Path::new(&args[2]));
        return;
    }
    let rows: usize = std::env::var("UADA_BENCH_ROWS").ok().and_then(|s| s.parse().ok()).unwrap_or(2_000_000);
    let dir = PathBuf::from("target/bench");
    std::fs::create_dir_all(&dir).unwrap();
    let input = dir.join(format!("d4rl-{rows}.hdf5"));
    if !input.exists() {
        eprintln!("writing {} with h5py …", input.display());
        let st = Command::new("python3")
            .args(["data/fixtures/make_fixtures.py", "--large", input.to_str().unwrap(), &rows.to_string()])
            .status()
            .expect("python3 with h5py and numpy is needed to make the benchmark file");
        assert!(st.success(), "making the benchmark file failed");
    }
    let output = dir.join(format!("d4rl-{rows}.parquet"));
    let uada = PathBuf::from(env!("CARGO_BIN_EXE_uada"));
    let mut conv = Command::new(&uada);
    conv.args(["convert", input.to_str().unwrap(), "-o", output.to_str().unwrap()]).stdout(std::process::Stdio::null());
    let (conv_s, conv_kib) = measure(conv);
    let mut base = Command::new(std::env::current_exe().unwrap());
    base.args(["--baseline", input.to_str().unwrap()]);
    let (base_s, base_kib) = measure(base);
    let out_bytes = rows as f64 * ((2 * 17 + 6 + 1) as f64 * 4.0 + 2.0 + 12.0);
    println!(
        "D4RL-shaped HDF5, {rows} rows (obs 17, act 6), gzip chunks; input {:.0} MiB",
        std::fs::metadata(&input).unwrap().len() as f64 / 1048576.0
    );
    println!("{:<40} {:>12} {:>14} {:>16}", "", "rows/s", "peak RSS MiB", "× output in-mem");
    for (label, s, kib) in
        [("uada convert (stream, validate, write)", conv_s, conv_kib), ("baseline hdf5 → arrow (read only)", base_s, base_kib)]
    {
        println!("{label:<40} {:>12.0} {:>14.1} {:>16.2}", rows as f64 / s, kib as f64 / 1024.0, kib as f64 * 1024.0 / out_bytes);
    }
    println!("throughput ratio convert / baseline: {:.2}", base_s / conv_s);
    println!("output in-memory size: {:.0} MiB", out_bytes / 1048576.0);
}
