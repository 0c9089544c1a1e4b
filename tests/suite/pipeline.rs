//! The whole pipeline on small data: outputs, invariants, failure and validation.

use std::path::Path;
use std::time::Instant;

use uada::data::io;
use uada::data::schema::Origin;
use uada::learner::Learner;
use uada::pipeline::config::PipelineConfig;
use uada::pipeline::{self, RunOptions};

use crate::support::*;

pub fn tiny_toml(dataset: &Path, method: &str) -> String {
    format!(
        r#"
name = "tiny"
seed = 3
[dataset]
path = "{}"
batch_rows = 1000
[store]
augmented_capacity = 600
[augment]
method = "{method}"
mc_samples = 10
lambda = 1e-3
epsilon_max = 5e-2
var_floor = 1e-4
batch_size = 64
[learner]
steps = 400
batch_size = 64
hidden = [32, 32]
snapshot_every = 20
log_every = 50
[eval]
every = 200
episodes = 3
"#,
        dataset.display()
    )
}

fn opts(out: &Path) -> RunOptions {
    RunOptions { out: Some(out.to_path_buf()), ..RunOptions::default() }
}

#[test]
fn small_run_writes_every_output_with_the_promised_invariants() {
    let dir = temp_dir("pipe_small");
    let data = write_small(&dir, "d.parquet", 2000, 500);
    let cfg = PipelineConfig::from_toml(&tiny_toml(&data, "uada"), Path::new("tiny.toml")).unwrap();
    let out = dir.join("run");
    // Lock step: the async augmenter answers every tick, so the record count
    // (and the eviction asserted below) does not depend on the machine's load.
    let s = pipeline::run(&cfg, &RunOptions { deterministic: true, ..opts(&out) }).unwrap();
    assert_eq!(
        files_in(&out),
        ["augmented.parquet", "checkpoint.safetensors", "learning_curve.png", "learning_curve.svg", "metrics.jsonl", "summary.json", "tb"]
    );
    assert_eq!(s.steps, 400);
    assert!(s.augmented_held <= 600, "store held {} > capacity 600", s.augmented_held);
    assert!(s.augmented_total > 600, "expected eviction to happen; only {} augmented", s.augmented_total);
    assert_eq!(s.augmented_evicted, s.augmented_total - s.augmented_held as u64);

    // augmented.parquet: every augmented record with provenance.
    let (aug, meta) = io::read_transitions(out.join("augmented.parquet")).unwrap();
    assert_eq!(aug.len() as u64, s.augmented_total);
    assert_eq!(meta.env, "Pendulum-v1");
    assert!(aug.origin.iter().all(|&o| o == Origin::Uada));
    let p = cfg.augment.params();
    for i in 0..aug.len() {
        let var = aug.uncertainty[i] as f64;
        let expected = (p.lambda / var.max(p.var_floor)).clamp(0.0, p.epsilon_max);
        assert!((aug.epsilon[i] as f64 - expected).abs() <= 1e-6 * expected + 1e-12, "row {i}");
        assert!(aug.critic_version[i] >= 1);
        assert!(aug.generation[i] >= 1);
    }
    assert!(aug.generation.iter().any(|&g| g >= 2), "re-augmented records (generation 2) expected");
    // a generation-2 record's parent is an augmented row id (≥ number of originals)
    let i2 = aug.generation.iter().position(|&g| g == 2).unwrap();
    assert!(aug.parent[i2] >= 2000);

    // metrics.jsonl: train lines with losses and augmentation stats, evals with scores.
    let text = std::fs::read_to_string(out.join("metrics.jsonl")).unwrap();
    let lines: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let evals: Vec<&serde_json::Value> = lines.iter().filter(|l| l["kind"] == "eval").collect();
    assert_eq!(evals.iter().map(|e| e["step"].as_u64().unwrap()).collect::<Vec<_>>(), vec![200, 400]);
    assert!(evals.iter().all(|e| e["normalized_score"].is_f64()));
    let train: Vec<&serde_json::Value> = lines.iter().filter(|l| l["kind"] == "train").collect();
    assert_eq!(train.len(), 8);
    assert!(train.iter().all(|l| l["critic_loss"].is_f64()));
    assert!(train.iter().any(|l| l["mean_epsilon"].is_f64() && l["mean_uncertainty"].is_f64()));
    let (fin, last) = (s.final_score.unwrap(), evals[1]["normalized_score"].as_f64().unwrap());
    assert!(crate::support::same_through_json(fin, last), "{fin} vs {last}");
}

/// A pool's size where it takes `other`'s threads too: both counts, but no
/// more than the CPUs this process may use unless its own count is more.
fn taken(own: usize, other: usize) -> usize {
    let cpus = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    (own + other).min(cpus.max(own))
}

#[test]
fn without_augmentation_nothing_is_augmented() {
    let dir = temp_dir("pipe_none");
    let data = write_small(&dir, "d.parquet", 1000, 500);
    let cfg = PipelineConfig::from_toml(&tiny_toml(&data, "none"), Path::new("none.toml")).unwrap();
    let s = pipeline::run(&cfg, &RunOptions { learner_threads: 1, augment_threads: 2, ..opts(&dir.join("run")) }).unwrap();
    assert_eq!(s.augmented_total, 0);
    assert_eq!(s.snapshots, 0);
    assert!(s.final_score.is_some());
    // nothing to augment: the learner takes the augmenter's idle threads too,
    // as far as the machine has cores for them
    assert_eq!((s.learner_threads, s.augment_threads), (Some(taken(1, 2)), Some(2)));
    // but never past a grid cell's share of the cores
    let capped = RunOptions { learner_threads: 1, augment_threads: 2, cores: Some(2), ..opts(&dir.join("run-capped")) };
    let c = pipeline::run(&cfg, &capped).unwrap();
    assert_eq!((c.learner_threads, c.augment_threads), (Some(2), Some(2)));
    // and its numbers do not depend on them (lock step has one thread each)
    let one = dir.join("run-deterministic");
    let d = pipeline::run(&cfg, &RunOptions { deterministic: true, ..opts(&one) }).unwrap();
    assert_eq!((d.learner_threads, d.augment_threads), (Some(1), Some(1)));
    let (a, b) =
        (std::fs::read(dir.join("run/checkpoint.safetensors")).unwrap(), std::fs::read(one.join("checkpoint.safetensors")).unwrap());
    assert!(a == b, "a baseline's weights changed with its thread count");
}

#[test]
fn a_failing_source_stops_the_pipeline_promptly_and_leaves_no_outputs() {
    let dir = temp_dir("pipe_fail");
    let (mut t, m) = small_dataset(3000);
    t.reward[2500] = f32::NAN;
    let data = dir.join("bad.parquet");
    io::write_transitions(&data, &t, &m, io::WriteOptions { row_group_rows: 1000, ..Default::default() }).unwrap();
    let cfg = PipelineConfig::from_toml(&tiny_toml(&data, "uada"), Path::new("bad.toml")).unwrap();
    let out = dir.join("run");
    let t0 = Instant::now();
    let err = pipeline::run(&cfg, &opts(&out)).unwrap_err();
    let elapsed = t0.elapsed();
    let msg = format!("{err}: {}", std::error::Error::source(&err).map(|s| s.to_string()).unwrap_or_default());
    for part in ["source", "bad.parquet", "`reward`", "row 2500", "finite"] {
        assert!(msg.contains(part), "{msg:?} should mention {part:?}");
    }
    assert!(elapsed.as_secs_f64() < 1.0, "pipeline took {elapsed:?} to stop");
    assert!(files_in(&out).is_empty(), "left behind: {:?}", files_in(&out));
}

#[test]
fn every_shipped_pipeline_validates() {
    let mut n = 0;
    for entry in std::fs::read_dir("pipelines").unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let cfg = PipelineConfig::load(&path).unwrap();
            pipeline::check(&cfg).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            n += 1;
        }
    }
    assert!(n >= 2);
}

#[test]
fn bad_pipeline_values_are_all_reported_with_their_keys() {
    let base = tiny_toml(Path::new("data/pendulum-medium-v0.parquet"), "uada");
    let unknown = base.replace("lambda = 1e-3", "lamda = 1e-3");
    let err = PipelineConfig::from_toml(&unknown, Path::new("u.toml")).unwrap_err().to_string();
    assert!(err.contains("lamda") && err.contains("u.toml"), "{err}");

    let bad = base
        .replace("mc_samples = 10", "mc_samples = 0")
        .replace("lambda = 1e-3", "lambda = -0.5")
        .replace("hidden = [32, 32]", "hidden = [32, 32]\ndropout = 1.0");
    let cfg = PipelineConfig::from_toml(&bad, Path::new("b.toml")).unwrap();
    let err = cfg.validate().unwrap_err().to_string();
    for part in ["augment.mc_samples", "augment.lambda", "got -0.5", "learner.dropout", "[0, 1)"] {
        assert!(err.contains(part), "{err:?} should mention {part:?}");
    }
    let neg = base.replace("hidden = [32, 32]", "hidden = [32, 32]\ndropout = -0.1");
    let err = PipelineConfig::from_toml(&neg, Path::new("n.toml")).unwrap().validate().unwrap_err().to_string();
    assert!(err.contains("learner.dropout") && err.contains("-0.1"), "{err}");
    // validation happens before any thread starts or any output is made
    let dir = temp_dir("pipe_invalid");
    let cfg = PipelineConfig::from_toml(&bad, Path::new("b.toml")).unwrap();
    assert!(pipeline::run(&cfg, &opts(&dir.join("run"))).is_err());
    assert!(!dir.join("run").exists());
}

#[test]
fn max_seconds_ends_a_run_early_with_every_output() {
    let dir = temp_dir("pipe_max_seconds");
    let data = write_small(&dir, "d.parquet", 2000, 500);
    let toml = tiny_toml(&data, "uada").replace("steps = 400", "steps = 100000000");
    let cfg = PipelineConfig::from_toml(&toml, Path::new("long.toml")).unwrap();
    let out = dir.join("run");
    let t0 = Instant::now();
    let s = pipeline::run(&cfg, &RunOptions { max_seconds: Some(1.0), ..opts(&out) }).unwrap();
    assert!(t0.elapsed().as_secs_f64() < 20.0);
    assert!(s.steps > 0 && s.steps < 100_000_000, "{} steps", s.steps);
    assert!(s.final_score.is_some(), "evaluated at the stop");
    assert_eq!(s.evals.last().unwrap().step, s.steps);
    assert!(out.join("checkpoint.safetensors").exists() && out.join("summary.json").exists());
    assert!(s.peak_rss_bytes.unwrap() > 0 && s.store_column_bytes.unwrap() > 0);
}

/// A stage runs on its own, wired to channels by hand: the metrics sink
/// writes lines in arrival order under a temporary name, answers a
/// checkpoint barrier with exactly the lines sent before it, and hands back
/// the file (uncommitted) and the evaluation points when its inputs end.
#[test]
fn the_metrics_sink_alone_answers_a_barrier_with_the_lines_before_it() {
    use std::sync::Arc;
    use uada::pipeline::control::{spawn, Control};
    use uada::pipeline::messages::MetricEvent;
    use uada::pipeline::stages::MetricsSink;
    use uada::pipeline::EvalPoint;

    let dir = temp_dir("metrics-sink-alone");
    let path = dir.join("metrics.jsonl");
    let earlier = "{\"kind\":\"train\",\"step\":0}\n".to_string();
    let (tx, rx) = crossbeam_channel::bounded(8);
    let ctl = Arc::new(Control::default());
    let sink = spawn(&ctl, MetricsSink { path: path.clone(), earlier: earlier.clone(), metric_rx: rx, tensorboard: None }).unwrap();
    tx.send(MetricEvent::Train(serde_json::json!({"kind": "train", "step": 1}))).unwrap();
    let point = EvalPoint { step: 1, mean_return: -500.0, std_return: 20.0, normalized_score: Some(61.5) };
    tx.send(MetricEvent::Eval(point)).unwrap();
    let (reply_tx, reply_rx) = crossbeam_channel::bounded(1);
    tx.send(MetricEvent::Barrier(reply_tx)).unwrap();
    let at_barrier = reply_rx.recv_timeout(std::time::Duration::from_secs(5)).expect("the barrier is answered");
    tx.send(MetricEvent::Train(serde_json::json!({"kind": "train", "step": 2}))).unwrap();
    drop(tx);
    let (tmp, evals, _) = sink.join().unwrap().expect("the sink finishes when its senders are gone");
    let lines: Vec<&str> = at_barrier.lines().collect();
    assert_eq!(lines.len(), 3, "earlier line, train and eval before the barrier: {at_barrier}");
    assert!(at_barrier.starts_with(&earlier), "{at_barrier}");
    assert!(lines[2].contains("\"kind\":\"eval\"") && lines[2].contains("61.5"), "{}", lines[2]);
    assert!(!path.exists(), "metrics.jsonl is committed only when the run succeeds");
    tmp.commit().unwrap();
    let written = std::fs::read_to_string(&path).unwrap();
    assert_eq!(written.lines().count(), 4, "{written}");
    assert!(written.starts_with(&at_barrier));
    assert_eq!(evals, vec![point]);
    assert!(ctl.take_error().is_none());
}

/// The every-batch schedule (Algorithm 1): each learner minibatch is
/// augmented exactly once, with the critics of its own update, before the
/// next update; nothing is dropped and no separate batches are sampled.
#[test]
fn every_batch_augments_each_learner_minibatch_exactly_once() {
    let dir = temp_dir("pipe_every_batch");
    let data = write_small(&dir, "d.parquet", 2000, 500);
    let text = tiny_toml(&data, "uada")
        .replace("steps = 400", "steps = 60")
        .replace("every = 200", "every = 0")
        .replace("augmented_capacity = 600", "augmented_capacity = 100000")
        .replace("batch_size = 64\n[learner]", "batch_size = 7\nschedule = \"every_batch\"\n[learner]");
    let cfg = PipelineConfig::from_toml(&text, Path::new("eb.toml")).unwrap();
    for deterministic in [false, true] {
        let out = dir.join(format!("run-{deterministic}"));
        let s = pipeline::run(&cfg, &RunOptions { deterministic, ..opts(&out) }).unwrap();
        assert_eq!(s.steps, 60);
        // the two take turns, so each pool has both counts (one each when deterministic)
        let both = opts(&out).learner_threads + opts(&out).augment_threads;
        let want = if deterministic { 1 } else { both };
        assert_eq!((s.learner_threads, s.augment_threads), (Some(want), Some(want)), "deterministic {deterministic}");
        // 64 rows per learner batch (not the augmenter's own batch_size of 7), every step.
        assert_eq!(s.augmented_total, 60 * 64, "deterministic {deterministic}");
        assert_eq!(s.augmented_per_step, 64.0);
        assert_eq!(s.ticks_dropped, 0);
        assert_eq!(s.snapshots, 60, "a snapshot per step");
        let (aug, _) = io::read_transitions(out.join("augmented.parquet")).unwrap();
        assert_eq!(aug.len(), 60 * 64);
        // block k was made with the critics of update k + 1
        for k in 0..60 {
            assert!(aug.critic_version[k * 64..(k + 1) * 64].iter().all(|&v| v == k as u64 + 1), "block {k}");
        }
        assert!(s.augment_wait_fraction > 0.0 && s.augment_wait_fraction < 1.0);
        // every record is in the run's distributions of Var, ε and ‖δ‖
        for (what, h) in [("var", &s.var_hist), ("eps", &s.eps_hist), ("delta", &s.delta_hist)] {
            assert_eq!(h.total(), s.augmented_total, "{what}");
        }
        // ‖δ‖ = ε·‖∇‖ > 0: not everything in the lowest bin
        assert!(s.delta_hist.counts[0] < s.augmented_total);
    }
    // Free-running (threads as the CLI sets them), the schedule still
    // repeats bit for bit: each batch is drawn after the one before it is
    // augmented and stored, never prefetched ahead of it; and with other
    // thread counts (an update does not depend on its threads).
    let again = dir.join("run-false-again");
    let s = pipeline::run(&cfg, &RunOptions { learner_threads: 2, augment_threads: 1, ..opts(&again) }).unwrap();
    assert_eq!((s.learner_threads, s.augment_threads), (Some(taken(2, 1)), Some(taken(1, 2))));
    for file in ["augmented.parquet", "checkpoint.safetensors"] {
        let (a, b) = (std::fs::read(dir.join("run-false").join(file)).unwrap(), std::fs::read(again.join(file)).unwrap());
        assert!(a == b, "{file} differs between two runs of the same pipeline and seed");
    }
}

/// Relative λ: on the first batch of a snapshot the median ε is the
/// requested value and ε·max(Var, floor) is one constant (λ_eff) over the
/// batch; later batches of the same snapshot keep λ_eff, a new snapshot
/// sets it again; absolute mode uses λ itself.
#[test]
fn relative_lambda_gives_the_requested_median_epsilon() {
    use uada::augment::{AugmentParams, Augmenter, LambdaMode, Method};
    use uada::learner::{Common, Td3Bc, Td3BcParams};
    use uada::replay::Normalizer;
    let (data, _) = small_dataset(600);
    let norm = Normalizer::fit(&data);
    let agent = Td3Bc::new(
        Td3BcParams { common: Common { hidden: vec![32, 32], ..Td3BcParams::default().common }, ..Td3BcParams::default() },
        data.obs_dim,
        data.act_dim,
        2.0,
        1,
    );
    let params = AugmentParams {
        method: Method::Uada,
        mc_samples: 20,
        lambda: 3e-3,
        lambda_mode: LambdaMode::Relative,
        epsilon_max: 10.0,
        var_floor: 1e-8,
        ..AugmentParams::default()
    };
    let mut a = Augmenter::new(params.clone(), 5).unwrap();
    let batch = |from: usize, n: usize| {
        let mut b = uada::data::schema::Transitions::new(data.obs_dim, data.act_dim);
        for i in from..from + n {
            b.push_from(&data, i);
        }
        (b, (from as u64..(from + n) as u64).collect::<Vec<_>>())
    };
    let snap1 = agent.snapshot(1, norm.clone());
    for n in [101, 100] {
        let mut a = Augmenter::new(params.clone(), 5).unwrap();
        let (b, ids) = batch(0, n);
        let out = a.augment(&snap1, &b, &ids);
        let mut eps: Vec<f64> = out.epsilon.iter().map(|&e| e as f64).collect();
        eps.sort_by(|x, y| x.total_cmp(y));
        let median = eps[(n - 1) / 2];
        assert!((median - 3e-3).abs() <= 1e-6 * 3e-3, "n = {n}: median ε {median}");
        let l = a.effective_lambda().unwrap();
        for i in 0..n {
            let prod = out.epsilon[i] as f64 * (out.uncertainty[i] as f64).max(1e-8);
            assert!((prod - l).abs() <= 1e-5 * l, "row {i}: ε·Var {prod} vs λ_eff {l}");
        }
    }
    let (b1, ids1) = batch(0, 101);
    a.augment(&snap1, &b1, &ids1);
    let l1 = a.effective_lambda().unwrap();
    let (b2, ids2) = batch(200, 101);
    a.augment(&snap1, &b2, &ids2);
    assert_eq!(a.effective_lambda(), Some(l1), "same snapshot: λ_eff kept");
    a.augment(&agent.snapshot(2, norm.clone()), &b2, &ids2);
    assert_ne!(a.effective_lambda(), Some(l1), "new snapshot: λ_eff set on its first batch");
    let abs = Augmenter::new(AugmentParams { lambda_mode: LambdaMode::Absolute, ..params }, 5).unwrap();
    assert_eq!(abs.effective_lambda(), Some(3e-3));
}
