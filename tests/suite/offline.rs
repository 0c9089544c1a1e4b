//! `uada augment`: offline augmentation equals the pipeline's augmenter.

use std::path::Path;

use uada::augment::{AugmentParams, Augmenter, Method};
use uada::data::io::{self, TransitionReader};
use uada::data::schema::Origin;
use uada::pipeline::config::PipelineConfig;
use uada::pipeline::{self, RunOptions};
use uada::tools::offline::{self, OfflineOptions};

use crate::support::*;

/// A tiny TD3+BC checkpoint trained on `data` with UADA (so its critics
/// have MC dropout).
fn checkpoint(dir: &Path, data: &Path) -> std::path::PathBuf {
    let cfg = PipelineConfig::from_toml(&crate::pipeline::tiny_toml(data, "uada"), Path::new("t.toml")).unwrap();
    assert_eq!(cfg.learner.dropout(), 0.1);
    let run = dir.join("run");
    pipeline::run(&cfg, &RunOptions { out: Some(run.clone()), ..RunOptions::default() }).unwrap();
    run.join("checkpoint.safetensors")
}

#[test]
fn offline_records_depend_on_the_row_id_alone_and_keep_provenance() {
    let dir = temp_dir("offline");
    let data = write_small(&dir, "d.parquet", 1500, 500);
    let ckpt = checkpoint(&dir, &data);
    let params = AugmentParams { method: Method::Uada, mc_samples: 12, ..AugmentParams::default() };
    let opts = OfflineOptions { params: params.clone(), copies: 2, threads: 2, seed: 5, block_rows: 400, ..OfflineOptions::default() };
    let out = dir.join("aug.parquet");
    let rep = offline::augment_file(&ckpt, &data, &out, &opts).unwrap();
    assert_eq!((rep.rows_in, rep.rows_out), (1500, 3000));
    let (got, meta) = io::read_transitions(&out).unwrap();
    assert_eq!(meta.env, "Pendulum-v1");

    // The same records from the stage's Augmenter on one thread, rows taken
    // 7 at a time (other blocks, other chunks, other threads).
    let (agent, norm, ck) = uada::learner::Agent::load(&ckpt).unwrap();
    let version: u64 = ck.meta_parse("learner_steps").unwrap();
    let snap = agent.snapshot(version, norm);
    let aug = Augmenter::new(params.clone(), 5).unwrap();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let (src, _) = io::read_transitions(&data).unwrap();
    let mut by_copy = vec![uada::data::schema::Transitions::new(3, 1); 2];
    for start in (0..src.len()).step_by(7) {
        let mut piece = uada::data::schema::Transitions::new(3, 1);
        for i in start..(start + 7).min(src.len()) {
            piece.push_from(&src, i);
        }
        let ids: Vec<u64> = (start as u64..(start + piece.len()) as u64).collect();
        for (c, all) in by_copy.iter_mut().enumerate() {
            all.extend(&pool.install(|| aug.augment_rows(&snap, &piece, &ids, c as u64)).unwrap());
        }
    }
    // augment_file's order: row group by row group (500), block by block
    // (400 + 100), copy by copy
    let mut expected = uada::data::schema::Transitions::new(3, 1);
    for g in 0..3 {
        for (a, b) in [(0, 400), (400, 500)] {
            for all in &by_copy {
                for i in g * 500 + a..g * 500 + b {
                    expected.push_from(all, i);
                }
            }
        }
    }
    assert_eq!(got, expected);
    assert!(got.origin.iter().all(|&o| o == Origin::Uada));
    assert!(got.critic_version.iter().all(|&v| v == 400));
    assert!(got.uncertainty.iter().all(|&v| v > 0.0), "UADA records carry their Var");
    for i in 0..got.len() {
        let p = got.parent[i] as usize;
        assert_eq!(got.action_row(i), src.action_row(p));
        assert_eq!(got.next_obs_row(i), src.next_obs_row(p));
        assert_eq!(got.generation[i], 1);
    }
    // the two copies of a row differ (their own masks), the seed matters
    assert_ne!(by_copy[0].obs, by_copy[1].obs);
    let other_seed = offline::augment_file(&ckpt, &data, &dir.join("s6.parquet"), &OfflineOptions { seed: 6, ..opts.clone() }).unwrap();
    assert_eq!(other_seed.rows_out, 3000);
    assert_ne!(io::read_transitions(dir.join("s6.parquet")).unwrap().0.obs, got.obs);

    // a checkpoint of other widths is refused, naming both
    let other = dir.join("other.parquet");
    let (mut t, m) = small_dataset(10);
    t.obs_dim = 1;
    t.obs = t.obs.iter().step_by(3).copied().collect();
    t.next_obs = t.next_obs.iter().step_by(3).copied().collect();
    io::write_transitions(&other, &t, &m, io::WriteOptions::default()).unwrap();
    let err = offline::augment_file(&ckpt, &other, &dir.join("x.parquet"), &opts).unwrap_err().to_string();
    assert!(err.contains("other.parquet") && err.contains("checkpoint"), "{err}");
    assert!(!dir.join("x.parquet").exists());
}

#[test]
fn shards_concatenated_in_order_are_the_unsharded_output() {
    let dir = temp_dir("offline_shards");
    let data = write_small(&dir, "d.parquet", 1500, 200); // 8 row groups
    let ckpt = checkpoint(&dir, &data);
    for method in [Method::Uada, Method::Gaussian, Method::Adversarial] {
        let params = AugmentParams { method, mc_samples: 10, ..AugmentParams::default() };
        let opts = OfflineOptions { params, copies: 2, threads: 2, seed: 3, block_rows: 150, ..OfflineOptions::default() };
        let whole = dir.join("whole.parquet");
        offline::augment_file(&ckpt, &data, &whole, &opts).unwrap();
        let (want, _) = io::read_transitions(&whole).unwrap();
        let mut union = uada::data::schema::Transitions::new(3, 1);
        let mut rows = Vec::new();
        for i in 0..4 {
            let shard = dir.join(format!("shard{i}.parquet"));
            let sh = offline::Shard::parse(&format!("{i}/4")).unwrap();
            let rep = offline::augment_file(&ckpt, &data, &shard, &OfflineOptions { shard: Some(sh), ..opts.clone() }).unwrap();
            rows.push(rep.rows_in);
            union.extend(&io::read_transitions(&shard).unwrap().0);
        }
        assert_eq!(rows, vec![400, 400, 400, 300], "{method:?}: two row groups a shard");
        assert_eq!(union, want, "{method:?}: the union of 4 shards differs from the unsharded output");
    }
    // more shards than row groups: the extra shards write empty files
    let params = AugmentParams { method: Method::Adversarial, ..AugmentParams::default() };
    let opts = OfflineOptions { params, shard: Some(offline::Shard::parse("0/10").unwrap()), ..OfflineOptions::default() };
    let empty = dir.join("empty.parquet");
    assert_eq!(offline::augment_file(&ckpt, &data, &empty, &opts).unwrap().rows_out, 0);
    assert_eq!(TransitionReader::open(&empty).unwrap().total_rows(), 0);
    for bad in ["4/4", "1", "a/2", "0/0", "-1/3"] {
        let e = offline::Shard::parse(bad).unwrap_err().to_string();
        assert!(e.contains("--shard") && e.contains("I/N"), "{bad}: {e}");
    }
}

#[test]
fn bench_quick_reports_every_stage() {
    let dir = temp_dir("bench_quick");
    let rows = uada::tools::bench::run_all((true, false, None), &dir, Path::new("data/pendulum-medium-v0.parquet"), None, None, None, None)
        .unwrap();
    for stage in [
        "gemm crate 1024³",
        "gemm ceiling",
        "parquet write Zstd",
        "parquet read Zstd",
        "parquet read None",
        "parquet read Zstd into the store",
        "parquet read Zstd into the store via Arrow",
        "store insert",
        "store sample",
        "augment uada T=10 ",
        "augment uada T=100",
        "augment gaussian",
        "augment adversarial",
        "td3bc update",
        "pipeline learner, augmentation none",
        "pipeline learner, augmentation uada",
        "pipeline learner rate, uada async / off",
        "pipeline learner, augmentation uada, schedule every_batch",
        "pipeline learner rate, uada every_batch / off",
        "uada augment (whole process",
    ] {
        let r = rows.iter().find(|r| r.stage.starts_with(stage)).unwrap_or_else(|| panic!("no row for {stage}"));
        assert!(r.value.is_finite() && r.value > 0.0, "{stage}: {}", r.value);
    }
    let uada100 = rows.iter().find(|r| r.stage.starts_with("augment uada T=100")).unwrap();
    assert!(uada100.gflops.unwrap() > 0.0 && uada100.of_ceiling.unwrap() > 0.0);
    // On x86-64 the test expects AVX2 + FMA at least, so the peak is measured
    // and every network row is given as a share of it (the shares are
    // timings, so only their presence is asserted).
    #[cfg(target_arch = "x86_64")]
    {
        for threads in ["FMA peak (1 thread)", "FMA peak ("] {
            let peak = rows.iter().find(|r| r.stage.starts_with(threads)).expect("a peak row");
            assert!(peak.value > 0.0, "{}: {}", peak.stage, peak.value);
        }
        assert!(uada100.of_peak.is_some_and(|s| s > 0.0), "T = 100 share of the peak {:?}", uada100.of_peak);
        let crate1 = rows.iter().find(|r| r.stage == "gemm crate 1024³ f32 (1 thread)").unwrap();
        assert!(crate1.of_peak.is_some_and(|s| s > 0.0));
        // One row per pass of a learner's layer, each a share of the peak.
        if uada::nn::sgemm::available() {
            for pass in ["X·Wᵀ 256", "X·Wᵀ first layer", "G·W 256", "Gᵀ·X 256", "Gᵀ·X first layer"] {
                let r = rows.iter().find(|r| r.stage.contains(pass)).unwrap_or_else(|| panic!("no row for {pass}"));
                assert!(r.of_peak.is_some_and(|s| s > 0.0) && r.stage.ends_with("(1 thread)"), "{}: {:?}", r.stage, r.of_peak);
            }
        }
    }
    assert!(uada::tools::bench::to_text(&rows).contains("transitions/s"));
}

/// UADA on a checkpoint whose critics trained without dropout (a baseline
/// run's) is refused by name, before any record is written; a pipeline
/// asking UADA or UWAC of dropout-0 critics is refused by its key.
#[test]
fn uada_refuses_critics_trained_without_dropout() {
    let dir = temp_dir("offline-no-dropout");
    let data = write_small(&dir, "d.parquet", 600, 200);
    let cfg = PipelineConfig::from_toml(&crate::pipeline::tiny_toml(&data, "none"), Path::new("t.toml")).unwrap();
    assert_eq!(cfg.learner.dropout(), 0.0);
    let run = dir.join("run");
    pipeline::run(&cfg, &RunOptions { out: Some(run.clone()), ..RunOptions::default() }).unwrap();
    let ckpt = run.join("checkpoint.safetensors");
    let opts = OfflineOptions { params: AugmentParams { method: Method::Uada, ..AugmentParams::default() }, ..OfflineOptions::default() };
    let out = dir.join("aug.parquet");
    let err = offline::augment_file(&ckpt, &data, &out, &opts).unwrap_err().to_string();
    assert!(err.contains("checkpoint.safetensors") && err.contains("dropout 0") && err.contains("[learner] dropout"), "{err}");
    assert!(!out.exists(), "no output file is left");
    // The S4RL augmenters need no dropout and still run on it.
    let opts =
        OfflineOptions { params: AugmentParams { method: Method::Gaussian, ..AugmentParams::default() }, ..OfflineOptions::default() };
    offline::augment_file(&ckpt, &data, &out, &opts).unwrap();

    let text = crate::pipeline::tiny_toml(&data, "uada").replace("[learner]\n", "[learner]\ndropout = 0.0\n");
    let err = PipelineConfig::from_toml(&text, Path::new("t.toml")).unwrap().validate().unwrap_err().to_string();
    assert!(err.contains("learner.dropout: is 0"), "{err}");
    let text = crate::pipeline::tiny_toml(&data, "none").replace("[learner]\n", "[learner]\ndropout = 0.0\nuncertainty_weighting = true\n");
    let err = PipelineConfig::from_toml(&text, Path::new("t.toml")).unwrap().validate().unwrap_err().to_string();
    assert!(err.contains("learner.uncertainty_weighting"), "{err}");
}
