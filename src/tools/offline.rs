//! `uada augment`: offline augmentation of a whole dataset with a trained critic.
//!
//! The input streams row group by row group, `block_rows` at a time; each
//! block goes through the pipeline's [`Augmenter`] (on a rayon pool of
//! `threads`), `copies` times, and the augmented records are written with
//! their provenance (`parent` = the input row id, `critic_version` = the
//! checkpoint's learner step). The output can be handed to any library that
//! reads Parquet.
//!
//! Each record is a function of the checkpoint, the parameters, the seed,
//! its row id and its copy alone ([`Augmenter::augment_rows`]): not of the
//! thread count, the block size, or which rows were augmented with it. So
//! `--shard I/N` (a contiguous range of row groups per shard, for Slurm
//! arrays and indexed jobs), the Python package's `Augmenter` and its Ray
//! Data integration all give the records of one unsharded run.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::augment::{AugmentParams, Augmenter, CriticSnapshot, LambdaMode, Method};
use crate::data::io::{Codec, TransitionReader, TransitionWriter, WriteOptions};
use crate::data::schema::{DatasetMeta, Transitions};
use crate::error::{Error, Result};
use crate::learner::Agent;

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
    /// Only this shard's row groups (all when `None`).
    pub shard: Option<Shard>,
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
            shard: None,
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
    /// The matrix kernel the critics ran on ([`crate::nn::cpu::Kernel::name`]).
    pub kernel: &'static str,
}

/// Shard `index` of `count` (`uada augment --shard I/N`, 0-based).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// Parses `I/N` (`0 ≤ I < N`).
    pub fn parse(text: &str) -> Result<Shard> {
        let bad = || Error::config(format!("--shard {text:?}: expected I/N with 0 ≤ I < N (e.g. 0/4 … 3/4)"));
        let (i, n) = text.split_once('/').ok_or_else(bad)?;
        let (index, count): (usize, usize) = (i.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }

    /// The row groups (of `groups`) this shard takes: a contiguous range,
    /// the `index`-th of `count` near-equal ones (empty when there are
    /// fewer groups than shards).
    pub fn groups(&self, groups: usize) -> std::ops::Range<usize> {
        (self.index * groups / self.count)..((self.index + 1) * groups / self.count)
    }
}

/// A checkpoint loaded for offline augmentation: what `uada augment`, its
/// shards and the Python package's `Augmenter` run. Every record is a
/// function of the checkpoint, the parameters, the seed, the row id and the
/// copy ([`Augmenter::augment_rows`]), never of how rows are grouped.
pub struct OfflineAugmenter {
    snap: CriticSnapshot,
    augmenter: Augmenter,
    pool: rayon::ThreadPool,
    copies: usize,
    checkpoint: PathBuf,
}

impl OfflineAugmenter {
    /// Loads `checkpoint` with `opts`' parameters, seed, copies and threads.
    pub fn load(checkpoint: &Path, opts: &OfflineOptions) -> Result<Self> {
        if opts.copies == 0 {
            return Err(Error::config("--copies must be at least 1, got 0"));
        }
        let mut problems = opts.params.problems("augment");
        if opts.params.lambda_mode == LambdaMode::Relative {
            problems.push(
                "augment.lambda_mode: offline augmentation takes an absolute lambda (\"relative\" calibrates on a learner's batch)".into(),
            );
        }
        if !problems.is_empty() {
            return Err(Error::Config { problems });
        }
        let (agent, norm, ck) = Agent::load(checkpoint)?;
        if opts.params.method == Method::Uada {
            let dropout: f64 = ck.meta_parse("dropout")?;
            if dropout == 0.0 {
                return Err(Error::Checkpoint {
                    path: checkpoint.to_path_buf(),
                    message: "its critics were trained with dropout 0 (metadata `dropout`), so UADA's MC-dropout variance would be \
                              the same for every row; train the checkpoint with [learner] dropout > 0 (0.1, the default when \
                              [augment] method = \"uada\")"
                        .into(),
                });
            }
        }
        let version: u64 = ck.meta_parse("learner_steps").unwrap_or(0);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(opts.threads.max(1))
            .build()
            .map_err(|e| Error::Other(format!("thread pool: {e}")))?;
        Ok(OfflineAugmenter {
            snap: agent.snapshot(version, norm),
            augmenter: Augmenter::new(opts.params.clone(), opts.seed)?,
            pool,
            copies: opts.copies,
            checkpoint: checkpoint.to_path_buf(),
        })
    }

    /// Observation and action widths of the checkpoint.
    pub fn dims(&self) -> (usize, usize) {
        (self.snap.normalizer.mean.len(), self.snap.next_policy.act_dim())
    }

    /// The method's name as files name it (`uada`, `gaussian`, `adversarial`).
    pub fn method_name(&self) -> String {
        format!("{:?}", self.augmenter.params.method).to_lowercase()
    }

    /// Refuses data of other widths than the checkpoint's, naming `source`.
    pub fn check_dims(&self, source: &Path, od: usize, ad: usize) -> Result<()> {
        let (cod, cad) = self.dims();
        if (od != 0 && od != cod) || (ad != 0 && ad != cad) {
            return Err(Error::Dataset {
                path: source.to_path_buf(),
                message: format!("obs/act widths {od}/{ad} do not match the checkpoint {} ({cod}/{cad})", self.checkpoint.display()),
            });
        }
        Ok(())
    }

    /// Every copy of `block` (row `i` has id `ids[i]`), copy 0 first.
    pub fn augment(&self, block: &Transitions, ids: &[u64]) -> Result<Vec<Transitions>> {
        (0..self.copies as u64).map(|c| self.pool.install(|| self.augmenter.augment_rows(&self.snap, block, ids, c))).collect()
    }
}

/// Augments every row of `input` (or of `opts.shard`'s row groups) with the
/// critic of `checkpoint` into `output`. The file is read row group by row
/// group, `block_rows` at a time; a block's records are written copy by
/// copy, so the outputs of shards `0/N … N−1/N` concatenated in order are
/// the unsharded output row for row.
pub fn augment_file(checkpoint: &Path, input: &Path, output: &Path, opts: &OfflineOptions) -> Result<OfflineReport> {
    let aug = OfflineAugmenter::load(checkpoint, opts)?;
    let counts = TransitionReader::row_group_rows(input)?;
    let groups = match opts.shard {
        Some(sh) => sh.groups(counts.len()),
        None => 0..counts.len(),
    };
    let whole = TransitionReader::open_groups(input, opts.block_rows.max(1), None)?;
    aug.check_dims(input, whole.obs_dim(), whole.act_dim())?;
    if whole.total_rows() == 0 {
        return Err(Error::Dataset { path: input.to_path_buf(), message: "the dataset is empty; expected at least one transition".into() });
    }
    let total: u64 = counts[groups.clone()].iter().sum();
    let meta = DatasetMeta { dataset: format!("{}-{}", whole.meta().dataset, aug.method_name()), ..whole.meta().clone() };
    drop(whole);
    let (od, ad) = aug.dims();
    let mut writer =
        TransitionWriter::create(output, &meta, od, ad, WriteOptions { provenance: true, codec: opts.codec, ..WriteOptions::default() })?;
    let mut ticker = crate::progress::Ticker::new("augmented", total * opts.copies as u64, opts.progress);
    let t0 = Instant::now();
    let (mut rows_in, mut rows_out) = (0u64, 0u64);
    let (mut sum_var, mut sum_eps) = (0f64, 0f64);
    for g in groups {
        let mut next_id: u64 = counts[..g].iter().sum();
        for block in TransitionReader::open_groups(input, opts.block_rows.max(1), Some(&[g]))? {
            let block = block?;
            // (List-typed files show their widths only in their rows)
            aug.check_dims(input, block.obs_dim, block.act_dim)?;
            let ids: Vec<u64> = (next_id..next_id + block.len() as u64).collect();
            for out in aug.augment(&block, &ids)? {
                sum_var += out.uncertainty.iter().map(|&v| v as f64).sum::<f64>();
                sum_eps += out.epsilon.iter().map(|&v| v as f64).sum::<f64>();
                rows_out += out.len() as u64;
                writer.write(&out)?;
                ticker.add(out.len() as u64);
            }
            next_id += block.len() as u64;
            rows_in += block.len() as u64;
        }
    }
    writer.finish()?;
    ticker.finish();
    let seconds = t0.elapsed().as_secs_f64();
    Ok(OfflineReport {
        rows_in,
        rows_out,
        seconds,
        transitions_per_s: rows_out as f64 / seconds.max(1e-9),
        mean_uncertainty: sum_var / rows_out.max(1) as f64,
        mean_epsilon: sum_eps / rows_out.max(1) as f64,
        kernel: crate::nn::cpu::kernel().name(),
    })
}
