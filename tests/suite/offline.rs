//! `uada augment`: offline augmentation equals the pipeline's augmenter.

use std::path::Path;

use uada::augment::{AugmentParams, Augmenter, Method};
use uada::pipeline::config::PipelineConfig;
use uada::data::io::{self, TransitionReader};
use uada::learner::Td3Bc;
use uada::tools::offline::{self, OfflineOptions};
use uada::pipeline::{self, RunOptions};
use uada::data::schema::Origin;

use crate::support::*;

#[test]
fn offline_augmentation_matches_the_augment_stage_and_keeps_provenance() {
    let dir = temp_dir("offline");
    let data = write_small(&dir, "d.parquet", 1500, 500);
    let cfg = PipelineConfig::from_toml(&crate::pipeline::tiny_toml(&data, "none"), Path::new("t.toml")).unwrap();
    let run = dir.join("run");
    pipeline::run(&cfg, &RunOptions { out: Some(run.clone()), ..RunOptions::default() }).unwrap();
    let ckpt = run.join("checkpoint.safetensors");

    let params = AugmentParams { method: Method::Uada, mc_samples: 12, ..AugmentParams::default() };
    let opts = OfflineOptions { params: params.clone(), copies: 2, threads: 2, seed: 5, block_rows: 400, ..OfflineOptions::default() };
    let out = dir.join("aug.parquet");
    let rep = offline::augment_file(&ckpt, &data, &out, &opts).unwrap();
    assert_eq!((rep.rows_in, rep.rows_out), (1500, 3000));
    let (got, meta) = io::read_transitions(&out).unwrap();
    assert_eq!(meta.env, "Pendulum-v1");

    // the same computation through the stage's Augmenter, one thread
    let (agent, norm, ck) = Td3Bc::load(&ckpt).unwrap();
    let version: u64 = ck.meta_parse("learner_steps").unwrap();
    let snap = agent.snapshot(version, norm);
    let mut aug = Augmenter::new(params, 5).unwrap();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let mut expected = uada::data::schema::Transitions::new(3, 1);
    let mut row0 = 0u64;
    for block in TransitionReader::open_with_batch_rows(&data, 400).unwrap() {
        let block = block.unwrap();
        let ids: Vec<u64> = (row0..row0 + block.len() as u64).collect();
        for _ in 0..2 {
            expected.extend(&pool.install(|| aug.augment(&snap, &block, &ids)));
        }
        row0 += block.len() as u64;
    }
    assert_eq!(got, expected);
    assert!(got.origin.iter().all(|&o| o == Origin::Uada));
    assert!(got.critic_version.iter().all(|&v| v == 400));
    let (src, _) = io::read_transitions(&data).unwrap();
    for i in 0..got.len() {
        let p = got.parent[i] as usize;
        assert_eq!(got.action_row(i), src.action_row(p));
        assert_eq!(got.next_obs_row(i), src.next_obs_row(p));
        assert_eq!(got.generation[i], 1);
    }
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
fn bench_quick_reports_every_stage() {
    let dir = temp_dir("bench_quick");
    let rows = uada::tools::bench::run_all(true, &dir, Path::new("data/pendulum-medium-v0.parquet"), None, None, None).unwrap();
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
    assert!(uada::tools::bench::to_text(&rows).contains("transitions/s"));
}
