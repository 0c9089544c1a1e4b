//! `uada augment`: offline augmentation of a whole dataset with a trained critic.
//!
//! The input streams record batch by record batch; each block goes through
//! the same [`Augmenter`] the pipeline's augment stage uses (on a rayon pool
//! of `threads`), `copies` times, and the augmented records are written with
//! their provenance (`parent` = the input row id, `critic_version` = the
//! checkpoint's learner step). The output can be handed to any library that
//! reads Parquet. For a given checkpoint, input, seed and block size the
//! output is deterministic, whatever the thread count.

use std::path::Path;
use std::time::Instant;

use crate::augment::{AugmentParams, Augmenter};
use crate::error::{Error, Result};
use crate::data::io::{Codec, TransitionReader, TransitionWriter, WriteOptions};
use crate::learner::Agent;
use crate::data::schema::DatasetMeta;

/// Options of an offline augmentation.
#[derive(Debug, Clone)]
pub struct OfflineOptions {
    pub params: AugmentParams,
    /// Augmented copies of every input row.
    pub copies: usize,
    pub threads: usize,
    pub seed: u64,
    /// Rows per block read from the input.
    pub block_rows: usize,
    pub codec: Codec,
    pub progress: bool,
}

impl Default for OfflineOptions {
    fn default() -> Self {
        OfflineOptions {
            params: AugmentParams::default(),
            copies: 1,
            threads: std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2),
            seed: 0,
            block_rows: 16_384,
            codec: Codec::Zstd,
            progress: false,
        }
    }
}

/// What an offline augmentation did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct OfflineReport {
    pub rows_in: u64,
    pub rows_out: u64,
    pub seconds: f64,
    pub transitions_per_s: f64,
    pub mean_uncertainty: f64,
    pub mean_epsilon: f64,
}

/// Augments every row of `input` with the critic of `checkpoint` into `output`.
pub fn augment_file(checkpoint: &Path, input: &Path, output: &Path, opts: &OfflineOptions) -> Result<OfflineReport> {
    if opts.copies == 0 {
        return Err(Error::config("--copies must be at least 1, got 0"));
    }
    let problems = opts.params.problems("augment");
    if !problems.is_empty() {
        return Err(Error::Config { problems });
    }
    let (agent, norm, ck) = Agent::load(checkpoint)?;
    let (agent_od, agent_ad) = (norm.mean.len(), ck.meta_parse::<usize>("act_dim")?);
    let reader = TransitionReader::open_with_batch_rows(input, opts.block_rows.max(1))?;
    let (od, ad) = (reader.obs_dim(), reader.act_dim());
    if (od != 0 && od != agent_od) || (ad != 0 && ad != agent_ad) {
        return Err(Error::Dataset {
            path: input.to_path_buf(),
            message: format!(
                "obs/act widths {od}/{ad} do not match the checkpoint {} ({}/{})",
                checkpoint.display(),
                agent_od,
                agent_ad
            ),
        });
    }
    let version: u64 = ck.meta_parse("learner_steps").unwrap_or(0);
    let snap = agent.snapshot(version, norm);
    let total = reader.total_rows();
    let meta = DatasetMeta {
        dataset: format!("{}-{}", reader.meta().dataset, format!("{:?}", opts.params.method).to_lowercase()),
        ..reader.meta().clone()
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.threads.max(1))
        .build()
        .map_err(|e| Error::Other(format!("thread pool: {e}")))?;
    let mut augmenter = Augmenter::new(opts.params.clone(), opts.seed)?;
    let mut writer = TransitionWriter::create(
        output,
        &meta,
        agent_od,
        agent_ad,
        WriteOptions {
            provenance: true,
            codec: opts.codec,
            ..WriteOptions::default()
        },
    )?;
    let bar = opts.progress.then(|| {
        let b = indicatif::ProgressBar::new(total * opts.copies as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} augmented  {per_sec}  eta {eta}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        b
    });
    let t0 = Instant::now();
    let (mut rows_in, mut rows_out) = (0u64, 0u64);
    let (mut sum_var, mut sum_eps) = (0f64, 0f64);
    for block in reader {
        let block = block?;
        let ids: Vec<u64> = (rows_in..rows_in + block.len() as u64).collect();
        for _ in 0..opts.copies {
            let out = pool.install(|| augmenter.augment(&snap, &block, &ids));
            sum_var += out.uncertainty.iter().map(|&v| v as f64).sum::<f64>();
            sum_eps += out.epsilon.iter().map(|&v| v as f64).sum::<f64>();
            rows_out += out.len() as u64;
            writer.write(&out)?;
            if let Some(b) = &bar {
                b.inc(out.len() as u64);
            }
        }
        rows_in += block.len() as u64;
    }
    if rows_in == 0 {
        return Err(Error::Dataset {
            path: input.to_path_buf(),
            message: "the dataset is empty; expected at least one transition".into(),
        });
    }
    writer.finish()?;
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let seconds = t0.elapsed().as_secs_f64();
    Ok(OfflineReport {
        rows_in,
        rows_out,
        seconds,
        transitions_per_s: rows_out as f64 / seconds.max(1e-9),
        mean_uncertainty: sum_var / rows_out.max(1) as f64,
        mean_epsilon: sum_eps / rows_out.max(1) as f64,
    })
}
