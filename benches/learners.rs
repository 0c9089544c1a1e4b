//! Every registered learner on pendulum-medium (TD3+BC, CQL, BCQ, BEAR,
//! IQL, ReBRAC, AWAC).
//!
//! `cargo bench --bench learners` runs each learner's shipped pipeline,
//! `pipelines/pendulum-NAME.toml` (TD3+BC's is `pendulum-td3bc-none.toml`), for
//! seeds 0..N (`UADA_BENCH_SEEDS`, default 1) and prints final and best
//! normalised scores (mean ± std over seeds) against the target of 60, with
//! updates/s and wall time. Curves (mean and ±std band over seeds) go to
//! `target/bench/learners_curves.png`, numbers to `target/bench/learners.json`.
//!
//! `UADA_BENCH_STEPS=S` overrides the learner steps; `UADA_BENCH_LEARNERS=cql,bear`
//! picks learners.
//!
//! With `UADA_REFERENCE_PYTHON=PY` (an interpreter with d3rlpy, pyarrow and
//! gymnasium), the learners d3rlpy has (TD3+BC, CQL, IQL, ReBRAC, AWAC) are also trained by d3rlpy on the same file
//! with the same steps, network widths, seeds and evaluation episodes
//! (`benches/reference/d3rlpy_quality.py`, one torch thread as our learner
//! has one: on a few shared cores, torch's default of a thread per core
//! slows d3rlpy's updates sharply), and each row says
//! whether ours is within the seed spread of d3rlpy's or better.

use std::collections::BTreeMap;
use std::path::Path;
use uada::plot::Band;

use uada::pipeline::config::PipelineConfig;
use uada::pipeline::{self, RunOptions, RunSummary};

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    let s = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt();
    (m, s)
}

fn main() {
    let seeds: u64 = std::env::var("UADA_BENCH_SEEDS").ok().and_then(|s| s.parse().ok()).unwrap_or(1);
    let steps: Option<u64> = std::env::var("UADA_BENCH_STEPS").ok().and_then(|s| s.parse().ok());
    let pick: Option<Vec<String>> = std::env::var("UADA_BENCH_LEARNERS").ok().map(|s| s.split(',').map(|x| x.trim().to_string()).collect());
    let out_root = Path::new("target/bench");
    std::fs::create_dir_all(out_root).unwrap();
    let all: Vec<(&str, &str, String)> = uada::learner::Algo::ALL
        .iter()
        .map(|&a| {
            let (key, label) = (a.name(), uada::learner::kind(a).label());
            let own = format!("pipelines/pendulum-{key}.toml");
            let file = if Path::new(&own).exists() { own } else { format!("pipelines/pendulum-{key}-none.toml") };
            (key, label, file)
        })
        .collect();
    let mut rows: Vec<(String, Vec<RunSummary>)> = Vec::new();
    // (learner, library, final scores per seed) of the d3rlpy reference
    let mut references: Vec<(String, String, Vec<f64>)> = Vec::new();
    for (key, label, file) in all {
        if pick.as_ref().is_some_and(|p| !p.iter().any(|k| k == key)) {
            continue;
        }
        let mut cfg = PipelineConfig::load(Path::new(&file)).unwrap();
        if let Some(s) = steps {
            cfg.learner.steps = s;
            cfg.eval.every = (s / 5).max(1);
        }
        let mut runs = Vec::new();
        for seed in 0..seeds {
            let opts =
                RunOptions { out: Some(out_root.join(format!("learners-{key}-seed{seed}"))), seed: Some(seed), ..RunOptions::default() };
            let s = pipeline::run(&cfg, &opts).unwrap();
            eprintln!(
                "{label} seed {seed}: final {:.1} best {:.1} | {:.1} updates/s | {:.0} s",
                s.final_score.unwrap_or(f64::NAN),
                s.best_score.unwrap_or(f64::NAN),
                s.updates_per_s,
                s.wall_s
            );
            runs.push(s);
        }
        let resolved = runs.first().map(|r| r.learner_resolved.clone()).unwrap_or_default();
        rows.push((label.to_string(), runs));
        if let (Some(py), true) = (
            std::env::var_os("UADA_REFERENCE_PYTHON"),
            uada::learner::Algo::from_name(key).is_some_and(|a| uada::learner::kind(a).bench().d3rlpy),
        ) {
            let hidden = cfg.learner.resolved_shared().2;
            // ReBRAC's βs as the run resolved them (the file's, else by dataset name)
            let beta = |k: &str| {
                resolved.iter().find(|r| r.key == k).map(|r| r.value).unwrap_or_else(|| {
                    let keys: uada::learner::rebrac::RebracKeys = cfg.learner.own.clone().try_into().expect("ReBRAC's keys");
                    let p = uada::learner::RebracParams::from_config(&cfg.learner, &keys);
                    if k == "actor_beta" {
                        p.actor_beta
                    } else {
                        p.critic_beta
                    }
                })
            };
            let betas = if key == "rebrac" {
                vec!["--actor-beta".to_string(), beta("actor_beta").to_string(), "--critic-beta".into(), beta("critic_beta").to_string()]
            } else {
                Vec::new()
            };
            let out = std::process::Command::new(py)
                .arg("benches/reference/d3rlpy_quality.py")
                .arg(&cfg.dataset.path)
                .args(["--algo", key, "--steps", &cfg.learner.steps.to_string(), "--episodes", &cfg.eval.episodes.to_string()])
                .args(["--seeds", &(0..seeds).map(|s| s.to_string()).collect::<Vec<_>>().join(",")])
                .args(["--hidden", &hidden.iter().map(|h| h.to_string()).collect::<Vec<_>>().join(",")])
                .args(&betas)
                .output()
                .unwrap();
            let text = String::from_utf8_lossy(&out.stdout);
            match text.lines().last().and_then(|l| serde_json::from_str::<serde_json::Value>(l).ok()) {
                Some(v) if v.get("final_scores").is_some() => {
                    let finals: Vec<f64> = v["final_scores"].as_array().unwrap().iter().filter_map(|x| x.as_f64()).collect();
                    eprintln!("{} {label}: finals {finals:?}", v["library"].as_str().unwrap_or("d3rlpy"));
                    references.push((label.to_string(), v["library"].as_str().unwrap_or("d3rlpy").to_string(), finals));
                }
                _ => eprintln!(
                    "d3rlpy reference for {label} failed: {}{}",
                    text.trim(),
                    String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or("")
                ),
            }
        }
    }

    println!();
    println!("pendulum-medium-v0, {seeds} seed(s), normalised score mean ± std (target ≥ 60)");
    println!("{:<8} {:>14} {:>14} {:>10} {:>10} {:>8}", "learner", "final", "best", "upd/s", "wall s", "≥ 60");
    let mut json_rows = Vec::new();
    let mut series = Vec::new();
    for (label, runs) in &rows {
        let finals: Vec<f64> = runs.iter().filter_map(|r| r.final_score).collect();
        let bests: Vec<f64> = runs.iter().filter_map(|r| r.best_score).collect();
        let (f, fs) = mean_std(&finals);
        let (b, bs) = mean_std(&bests);
        let (u, _) = mean_std(&runs.iter().map(|r| r.updates_per_s).collect::<Vec<_>>());
        let wall: f64 = runs.iter().map(|r| r.wall_s).sum();
        println!(
            "{label:<8} {:>14} {:>14} {u:>10.1} {wall:>10.0} {:>8}",
            format!("{f:.1} ± {fs:.1}"),
            format!("{b:.1} ± {bs:.1}"),
            if f >= 60.0 { "yes" } else { "no" }
        );
        json_rows.push(serde_json::json!({
            "learner": label, "final_mean": f, "final_std": fs, "best_mean": b, "best_std": bs,
            "finals": finals, "updates_per_s": u, "wall_s": wall,
        }));
        let mut by_step: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
        for r in runs {
            for p in &r.evals {
                if let Some(v) = p.normalized_score {
                    by_step.entry(p.step).or_default().push(v);
                }
            }
        }
        let pts: Vec<(f64, f64, f64)> = by_step
            .into_iter()
            .map(|(s, v)| {
                let (m, sd) = mean_std(&v);
                (s as f64, m, sd)
            })
            .collect();
        series.push((label.clone(), pts));
    }
    for (label, library, finals) in &references {
        let (m, sd) = mean_std(finals);
        let ours: Vec<f64> =
            rows.iter().find(|(l, _)| l == label).map(|(_, r)| r.iter().filter_map(|s| s.final_score).collect()).unwrap_or_default();
        let (om, osd) = mean_std(&ours);
        let verdict = if om >= m - sd.max(osd) {
            "ours within the seed spread of theirs or better"
        } else {
            "ours below theirs beyond the seed spread"
        };
        println!("{library} {label:<8} {:>14}   uada {:.1} ± {:.1}: {verdict}", format!("{m:.1} ± {sd:.1}"), om, osd);
        json_rows.push(serde_json::json!({ "learner": label, "library": library, "final_mean": m, "final_std": sd, "finals": finals }));
    }
    let refs: Vec<(&str, Band)> = series.iter().map(|(n, p)| (n.as_str(), p.clone())).collect();
    uada::plot::band_chart(
        &out_root.join("learners_curves.png"),
        "pendulum-medium-v0: learners, mean ± std over seeds",
        "learner step (updates)",
        "normalised score (0 = random, 100 = expert)",
        &refs,
    )
    .unwrap();
    std::fs::write(
        out_root.join("learners.json"),
        serde_json::to_vec_pretty(&serde_json::json!({ "seeds": seeds, "rows": json_rows })).unwrap(),
    )
    .unwrap();
    println!("curves: target/bench/learners_curves.png");
}
