//! Every stage of a run built from the pipeline file and the [`Plan`]:
//! one method per stage, taking the stage's channel ends (and the shared
//! slots it uses, [`super::shared`]) and returning the stage ready to
//! spawn. [`super::run`] makes the channels and wires these, and builds no
//! stage itself.

use crossbeam_channel::{Receiver, Sender};

use super::config::PipelineConfig;
use super::messages::{AugMsg, EvalMsg, MetricEvent};
use super::plan::{Plan, RunOptions};
use super::resume::Resumed;
use super::shared::{SharedRng, SharedStore, SnapshotSlot};
use super::stages::augmenter::AugmenterEnds;
use super::stages::learner::{CheckpointCtx, LearnerEnds, LearnerRestore, LearnerSetup};
use super::stages::sampler::SamplerEnds;
use super::stages::source::SourceEnds;
use super::stages::store::{StoreEnds, StoreRestore};
use super::stages::{AugmentedSink, AugmenterStage, Evaluator, LearnerStage, MetricsSink, Sampler, Source, StoreStage};
use crate::augment::{Augmenter, Method};
use crate::error::Result;
use crate::nn::MaskRng;

impl Plan {
    /// The source stage: the dataset's record batches.
    pub fn source(&self, cfg: &PipelineConfig, ends: SourceEnds) -> Source {
        Source { path: cfg.dataset.path.clone(), batch_rows: cfg.dataset.batch_rows, ends }
    }

    /// The store stage: the replay store it fills, restored from the
    /// checkpoint when resuming.
    pub fn store(&self, cfg: &PipelineConfig, store: &SharedStore, ends: StoreEnds) -> StoreStage {
        StoreStage {
            store: store.clone(),
            path: cfg.dataset.path.clone(),
            capacity: cfg.store.augmented_capacity,
            next_actions: self.next_actions(cfg),
            run_dir: self.run_dir.clone(),
            restore: self.resumed.as_ref().map(StoreRestore::from),
            mode: self.mode,
            ends,
        }
    }

    /// The sampler stage: learner batches from the store.
    pub fn sampler(&self, cfg: &PipelineConfig, store: &SharedStore, rng: &SharedRng, ends: SamplerEnds) -> Sampler {
        Sampler {
            store: store.clone(),
            rng: rng.clone(),
            batch: cfg.learner.batch(),
            fraction: cfg.store.augmented_fraction,
            next_actions: self.next_actions(cfg),
            mode: self.mode,
            ends,
        }
    }

    /// The learner stage, with the keys the run filled from its dataset.
    pub fn learner(&self, cfg: &PipelineConfig, opts: &RunOptions, cx: CheckpointCtx, ends: LearnerEnds) -> LearnerStage {
        LearnerStage { setup: self.learner_setup(cfg, opts, cx), ends }
    }

    /// The augmenter stage, at the checkpoint's state when resuming.
    pub fn augmenter(
        &self,
        cfg: &PipelineConfig,
        store: &SharedStore,
        snapshot: &SnapshotSlot,
        ends: AugmenterEnds,
    ) -> Result<AugmenterStage> {
        let (augmenter, rng) = augmenter_for(cfg, self.seed, self.resumed.as_ref())?;
        Ok(AugmenterStage {
            augmenter,
            rng,
            store: store.clone(),
            snapshot: snapshot.clone(),
            batch: cfg.augment.batch_size,
            threads: self.threads.1,
            ends,
        })
    }

    /// Whether the learner's loss needs each row's next dataset action.
    pub fn next_actions(&self, cfg: &PipelineConfig) -> bool {
        crate::learner::kind(cfg.learner.algo).needs_next_action()
    }

    /// What the learner needs to write checkpoints into the run folder.
    pub fn checkpoint_ctx(&self, cfg: &PipelineConfig, sampler_rng: SharedRng, snapshot: SnapshotSlot) -> CheckpointCtx {
        CheckpointCtx {
            run_dir: self.run_dir.clone(),
            keep: cfg.output.checkpoint_keep.max(1),
            write_augmented: cfg.output.write_augmented,
            fingerprint: self.fingerprint.clone(),
            sampler_rng,
            snapshot,
        }
    }

    /// The learner stage's settings for this run.
    fn learner_setup(&self, cfg: &PipelineConfig, opts: &RunOptions, cx: CheckpointCtx) -> LearnerSetup {
        let mut learner = cfg.learner.clone();
        for r in &self.resolved {
            learner.own.insert(r.key.clone(), toml::Value::Float(r.value));
        }
        LearnerSetup {
            cfg: learner,
            act_dim: self.act_dim,
            max_action: self.max_action,
            seed: self.seed,
            eval_every: cfg.eval.every,
            augment_every: cfg.augment.augment_every,
            augmenting: cfg.augment.method != Method::None,
            mode: self.mode,
            threads: self.threads.0,
            max_seconds: opts.max_seconds,
            checkpoint_every: cfg.output.checkpoint_every,
            save_path: self.run_dir.join("checkpoint.safetensors"),
            save_extra: self.save_extra(),
            cx,
            restore: self.resumed.as_ref().map(LearnerRestore::from),
        }
    }

    /// The evaluator stage: `[eval]` episodes in the run's environment.
    pub fn evaluator(&self, cfg: &PipelineConfig, eval_rx: Receiver<EvalMsg>, metric_tx: Sender<MetricEvent>) -> Evaluator {
        Evaluator {
            env_name: self.env_name.clone(),
            python: cfg.eval.python.clone(),
            episodes: cfg.eval.episodes,
            seed: 1_000_000u64.wrapping_add(self.seed.wrapping_mul(1_000)),
            meta: self.meta.clone(),
            eval_rx,
            metric_tx,
        }
    }

    /// The metrics sink: `metrics.jsonl`, continuing a resumed run's lines.
    pub fn metrics_sink(&self, cfg: &PipelineConfig, metric_rx: Receiver<MetricEvent>) -> MetricsSink {
        let earlier = self.resumed.as_ref().map(|r| r.metrics.clone()).unwrap_or_default();
        let tensorboard = cfg.output.tensorboard.then(|| self.run_dir.join("tb"));
        MetricsSink { path: self.run_dir.join("metrics.jsonl"), earlier, metric_rx, tensorboard }
    }

    /// The augmented sink: `augmented.parquet`'s parts, continuing a resumed run's.
    pub fn augmented_sink(&self, cfg: &PipelineConfig, sink_rx: Receiver<AugMsg>) -> AugmentedSink {
        AugmentedSink {
            run_dir: self.run_dir.clone(),
            meta: self.augmented_meta(cfg),
            parts: self.resumed.as_ref().map(|r| r.state.parts.clone()).unwrap_or_default(),
            compact: !cfg.output.write_augmented,
            part_rows: cfg.output.part_rows,
            sink_rx,
        }
    }
}

/// The augmenter and its sampling generator, at the checkpoint's state
/// when resuming.
pub fn augmenter_for(cfg: &PipelineConfig, seed: u64, resumed: Option<&Resumed>) -> Result<(Augmenter, MaskRng)> {
    let mut augmenter = Augmenter::new(cfg.augment.params(), seed.wrapping_add(23))?;
    let mut rng = MaskRng::new(seed.wrapping_add(37));
    if let Some(r) = resumed {
        augmenter.set_batches(r.state.augmenter_batches);
        augmenter.set_scale(r.state.augmenter_scale);
        rng = MaskRng::from_state(r.state.augmenter_rng);
    }
    Ok((augmenter, rng))
}
