//! `uada bench --soak MINUTES`: the pipeline with UADA on for a fixed time,
//! with the process's resident memory sampled every two seconds.
//!
//! The run is the quickstart pipeline on the given dataset with an augmented
//! region of `capacity` records (default: a tenth of the originals, so it
//! fills early and then turns over), learning until the time is up. Memory
//! must level off once the store is full: the soak reports RSS at the start
//! of learning, when the augmented region first fills and at the end, and the
//! growth over the second half of the run (`max RSS in the second half / RSS
//! at half time − 1`, target ≤ 5%). Samples go to `soak.json` and a plot to
//! `soak_rss.png` in the output folder.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::error::{Error, Result};
use crate::pipeline::config::PipelineConfig;
use crate::pipeline::{self, RunOptions};

/// One memory sample.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct RssSample {
    pub t_s: f64,
    pub rss_bytes: u64,
}

/// What a soak measured.
#[derive(Debug, Clone, Serialize)]
pub struct SoakReport {
    pub minutes: f64,
    pub steps: u64,
    pub augmented_total: u64,
    pub capacity: usize,
    /// Seconds from the start until the augmented region first held `capacity` records.
    pub filled_at_s: Option<f64>,
    pub rss_start: u64,
    pub rss_filled: Option<u64>,
    pub rss_end: u64,
    pub rss_half: u64,
    pub rss_max_second_half: u64,
    /// `rss_max_second_half / rss_half − 1`.
    pub second_half_growth: f64,
    pub samples: Vec<RssSample>,
    pub out: PathBuf,
}

/// The process's resident set size now (`VmRSS`), where available.
pub fn rss_bytes() -> Option<u64> {
    crate::pipeline::summary::proc_status_bytes("VmRSS")
}

/// Runs the soak for `minutes` on `dataset`, writing into `out`.
pub fn soak(minutes: f64, dataset: &Path, capacity: Option<usize>, out: &Path) -> Result<SoakReport> {
    if !(minutes > 0.0 && minutes.is_finite()) {
        return Err(Error::config(format!("--soak: minutes must be > 0, got {minutes}")));
    }
    if rss_bytes().is_none() {
        return Err(Error::Other("the soak reads /proc/self/status, which this system lacks".into()));
    }
    let originals = crate::data::io::TransitionReader::open(dataset)?.total_rows() as usize;
    let capacity = capacity.unwrap_or((originals / 10).max(1));
    let text = format!(
        "name = \"soak\"\n[dataset]\npath = \"{}\"\n[store]\naugmented_capacity = {capacity}\n[augment]\nmethod = \"uada\"\n[learner]\nsteps = 1000000000000\nlog_every = 200\n[eval]\nevery = 0\nepisodes = 10\n[output]\nwrite_augmented = false\n",
        dataset.display()
    );
    let cfg = PipelineConfig::from_toml(&text, Path::new("soak.toml"))?;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let run_dir = out.join("run");
    // a scratch run: an earlier soak's leftovers (checkpoints of a killed soak) go
    if run_dir.exists() {
        std::fs::remove_dir_all(&run_dir).map_err(|e| Error::io(&run_dir, e))?;
    }
    let stop = Arc::new(AtomicBool::new(false));
    let t0 = Instant::now();
    let sampler = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let mut samples = Vec::new();
            loop {
                if let Some(r) = rss_bytes() {
                    samples.push(RssSample { t_s: t0.elapsed().as_secs_f64(), rss_bytes: r });
                }
                // sleep in short slices so the end is prompt
                for _ in 0..20 {
                    if stop.load(Ordering::Relaxed) {
                        return samples;
                    }
                    std::thread::sleep(Duration::from_millis(100));
                }
            }
        })
    };
    let opts = RunOptions { out: Some(run_dir.clone()), progress: true, max_seconds: Some(minutes * 60.0), ..RunOptions::default() };
    let result = pipeline::run(&cfg, &opts);
    stop.store(true, Ordering::Relaxed);
    let samples = sampler.join().unwrap_or_default();
    let summary = result?;

    // When the augmented region first filled, from the train lines.
    let metrics = std::fs::read_to_string(run_dir.join("metrics.jsonl")).unwrap_or_default();
    let full = (summary.originals + capacity) as u64;
    let learn_start = t0.elapsed().as_secs_f64() - summary.wall_s;
    let filled_at_s = metrics
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .find(|v| v["kind"] == "train" && v["store_size"].as_u64().is_some_and(|s| s >= full))
        .and_then(|v| v["elapsed_s"].as_f64())
        .map(|e| e + learn_start.max(0.0));
    let at = |t: f64| samples.iter().find(|s| s.t_s >= t).or(samples.last()).map_or(0, |s| s.rss_bytes);
    let end_t = samples.last().map_or(0.0, |s| s.t_s);
    let half_t = end_t / 2.0;
    let rss_half = at(half_t);
    let rss_max_second_half = samples.iter().filter(|s| s.t_s >= half_t).map(|s| s.rss_bytes).max().unwrap_or(0);
    let report = SoakReport {
        minutes,
        steps: summary.steps,
        augmented_total: summary.augmented_total,
        capacity,
        filled_at_s,
        rss_start: samples.first().map_or(0, |s| s.rss_bytes),
        rss_filled: filled_at_s.map(at),
        rss_end: samples.last().map_or(0, |s| s.rss_bytes),
        rss_half,
        rss_max_second_half,
        second_half_growth: rss_max_second_half as f64 / rss_half.max(1) as f64 - 1.0,
        samples,
        out: out.to_path_buf(),
    };
    let json = serde_json::to_vec_pretty(&report).map_err(|e| Error::Other(e.to_string()))?;
    crate::data::io::write_atomic(out.join("soak.json"), &json)?;
    let pts: Vec<(f64, f64, f64)> = report.samples.iter().map(|s| (s.t_s, s.rss_bytes as f64 / 1048576.0, 0.0)).collect();
    crate::plot::band_chart(
        &out.join("soak_rss.png"),
        "Soak: resident memory of the UADA pipeline",
        "time since start (s)",
        "resident set size (MiB)",
        &[("RSS", pts)],
    )?;
    Ok(report)
}

/// The report as a few lines of text.
pub fn to_text(r: &SoakReport) -> String {
    let mib = |b: u64| b as f64 / 1048576.0;
    let mut s = format!(
        "soak {:.1} min: {} learner steps, {} augmented records (region of {})\n",
        r.minutes, r.steps, r.augmented_total, r.capacity
    );
    s += &format!("RSS at start      {:>8.1} MiB\n", mib(r.rss_start));
    match (r.filled_at_s, r.rss_filled) {
        (Some(t), Some(b)) => s += &format!("RSS when full     {:>8.1} MiB (at {t:.0} s)\n", mib(b)),
        _ => s += "RSS when full     the augmented region did not fill\n",
    }
    s += &format!("RSS at half time  {:>8.1} MiB\n", mib(r.rss_half));
    s += &format!("RSS at the end    {:>8.1} MiB\n", mib(r.rss_end));
    s += &format!(
        "second-half growth {:+.2}% (target ≤ 5%): {}\n",
        100.0 * r.second_half_growth,
        if r.second_half_growth <= 0.05 { "met" } else { "missed" }
    );
    s += &format!("samples and plot: {}/soak.json, soak_rss.png\n", r.out.display());
    s
}
