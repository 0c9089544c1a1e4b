//! TD3+BC on pendulum-medium with and without UADA, over seeds.
//!
//! `cargo bench --bench quality` runs `pipelines/quickstart.toml` (UADA) and
//! `pipelines/pendulum-td3bc-none.toml` (no augmentation) for seeds 0, 1, 2
//! and prints final and best normalised scores (mean ± std over seeds), the
//! behaviour policy's score for reference, learner updates/s with
//! augmentation on and off (and their ratio, measured in this run), the
//! learner's channel-wait share and augmented transitions/s. Learning curves
//! (mean over seeds) go to `target/bench/quality_curves.svg`, numbers to
//! `target/bench/quality.json`.
//!
//! `UADA_BENCH_SEEDS=N` changes the number of seeds; `UADA_BENCH_STEPS=S`
//! overrides the learner steps (for a quick look).

use std::path::Path;
use uada::plot::Band;

use uada::data::io;
use uada::pipeline::config::PipelineConfig;
use uada::pipeline::{self, RunOptions, RunSummary};
use uada::tools::collect;

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    let s = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt();
    (m, s)
}

fn main() {
    let seeds: u64 = std::env::var("UADA_BENCH_SEEDS").ok().and_then(|s| s.parse().ok()).unwrap_or(3);
    let steps: Option<u64> = std::env::var("UADA_BENCH_STEPS").ok().and_then(|s| s.parse().ok());
    let out_root = Path::new("target/bench");
    std::fs::create_dir_all(out_root).unwrap();
    let mut rows: Vec<(String, Vec<RunSummary>)> = Vec::new();
    for (label, file) in [("TD3+BC", "pipelines/pendulum-td3bc-none.toml"), ("TD3+BC+UADA", "pipelines/quickstart.toml")] {
        let mut cfg = PipelineConfig::load(Path::new(file)).unwrap();
        if let Some(s) = steps {
            cfg.learner.steps = s;
            cfg.eval.every = (s / 5).max(1);
        }
        let mut runs = Vec::new();
        for seed in 0..seeds {
            let opts = RunOptions {
                out: Some(out_root.join(format!("quality-{}-seed{seed}", cfg.name()))),
                seed: Some(seed),
                ..RunOptions::default()
            };
            let s = pipeline::run(&cfg, &opts).unwrap();
            eprintln!(
                "{label} seed {seed}: final {:.1} best {:.1} | {:.1} updates/s | {:.0} augmented/s | {:.0} s",
                s.final_score.unwrap_or(f64::NAN),
                s.best_score.unwrap_or(f64::NAN),
                s.updates_per_s,
                s.augmented_per_s,
                s.wall_s
            );
            runs.push(s);
        }
        rows.push((label.to_string(), runs));
    }

    let (data, meta) = io::read_transitions("data/pendulum-medium-v0.parquet").unwrap();
    let returns = collect::episode_returns(&data);
    let behaviour = meta.normalized_score(returns.iter().sum::<f64>() / returns.len() as f64).unwrap();

    println!();
    println!("pendulum-medium-v0 (behaviour policy {behaviour:.1}), {seeds} seeds, normalised score mean ± std");
    println!("{:<14} {:>14} {:>14} {:>10} {:>10} {:>12}", "learner", "final", "best", "upd/s", "wait %", "augmented/s");
    let mut json_rows = Vec::new();
    for (label, runs) in &rows {
        let finals: Vec<f64> = runs.iter().filter_map(|r| r.final_score).collect();
        let bests: Vec<f64> = runs.iter().filter_map(|r| r.best_score).collect();
        let ups: Vec<f64> = runs.iter().map(|r| r.updates_per_s).collect();
        let waits: Vec<f64> = runs.iter().map(|r| 100.0 * r.learner_wait_fraction).collect();
        let augs: Vec<f64> = runs.iter().map(|r| r.augmented_per_s).collect();
        let (f, fs) = mean_std(&finals);
        let (b, bs) = mean_std(&bests);
        let (u, _) = mean_std(&ups);
        let (w, _) = mean_std(&waits);
        let (a, _) = mean_std(&augs);
        println!("{label:<14} {:>8.1} ± {:<4.1} {:>8.1} ± {:<4.1} {u:>10.1} {w:>10.2} {a:>12.0}", f, fs, b, bs);
        json_rows.push(serde_json::json!({
            "learner": label, "final_mean": f, "final_std": fs, "best_mean": b, "best_std": bs,
            "updates_per_s": u, "wait_percent": w, "augmented_per_s": a, "finals": finals,
        }));
    }
    let ups = |i: usize| mean_std(&rows[i].1.iter().map(|r| r.updates_per_s).collect::<Vec<_>>()).0;
    println!("learner updates/s, UADA on / off: {:.3}", ups(1) / ups(0));

    let series: Vec<(String, Band)> = rows
        .iter()
        .map(|(label, runs)| {
            let n = runs[0].evals.len();
            let pts = (0..n)
                .map(|k| {
                    let scores: Vec<f64> = runs.iter().filter_map(|r| r.evals.get(k).and_then(|p| p.normalized_score)).collect();
                    let (m, s) = mean_std(&scores);
                    (runs[0].evals[k].step as f64, m, s)
                })
                .collect();
            (format!("{label} (mean ± std of {seeds} seeds)"), pts)
        })
        .collect();
    let refs: Vec<(&str, Band)> = series.iter().map(|(l, p)| (l.as_str(), p.clone())).collect();
    uada::plot::band_chart(
        &out_root.join("quality_curves.svg"),
        "pendulum-medium-v0: normalised score",
        "learner step (updates)",
        "normalised score (0 = random, 100 = expert)",
        &refs,
    )
    .unwrap();
    let json =
        serde_json::json!({ "behaviour_score": behaviour, "seeds": seeds, "rows": json_rows, "updates_ratio_on_off": ups(1) / ups(0) });
    std::fs::write(out_root.join("quality.json"), serde_json::to_string_pretty(&json).unwrap()).unwrap();
    println!("curves: target/bench/quality_curves.svg, numbers: target/bench/quality.json");
}
