//! The messages that flow between stages.
//!
//! Each channel carries work and, interleaved with it, checkpoint barriers
//! ([`Barrier`]): a barrier travels behind every message sent before it, so
//! each stage that passes it on records its state after all earlier work.

use crossbeam_channel::Sender;
use serde::{Deserialize, Serialize};

use crate::data::schema::Transitions;
use crate::learner::Policy;
use crate::pipeline::resume::{AugSums, PartInfo};
use crate::replay::Normalizer;

/// What a checkpoint barrier collects as it passes augmenter → store → sink.
#[derive(Default)]
pub struct Cut {
    /// The augmenter's sampling generator.
    pub aug_rng: [u64; 4],
    /// Batches the augmenter has made (its per-batch seeds derive from it).
    pub aug_batches: u64,
    /// The relative step size's calibration `(snapshot version, λ_eff)`.
    pub aug_scale: Option<(u64, f64)>,
    /// The store's counters.
    pub inserted: u64,
    pub evicted: u64,
    pub held: u64,
    /// Augmented records inserted so far.
    pub augmented: u64,
    pub sums: AugSums,
    /// Every closed replay part.
    pub parts: Vec<PartInfo>,
}

/// A checkpoint barrier on its way to the augmented sink, which replies
/// with the completed [`Cut`].
pub struct Barrier {
    pub cut: Cut,
    pub reply: Sender<Cut>,
}

/// Learner → augmenter.
pub enum Tick {
    /// Sample a batch from the store and augment it.
    Augment,
    /// Augment these rows (raw units) with these store ids: a learner
    /// minibatch under the every-batch schedule.
    AugmentRows(Box<(Transitions, Vec<u64>)>),
    Barrier(Box<Barrier>),
}

/// Augmenter → store → augmented sink.
// A message is moved through a bounded channel a few times a second; its
// size does not matter, and boxing the block would add an allocation each.
#[allow(clippy::large_enum_variant)]
pub enum AugMsg {
    Block(Transitions),
    /// A tick that found no snapshot (acknowledged in deterministic mode).
    Skipped,
    Barrier(Box<Barrier>),
}

/// Learner → evaluator.
// As for `AugMsg`: one message per evaluation.
#[allow(clippy::large_enum_variant)]
pub enum EvalMsg {
    Eval(EvalRequest),
    /// Passed on to the metrics sink, which replies with its text so far.
    Barrier(Sender<String>),
}

/// Score this actor (from this step) in the environment.
pub struct EvalRequest {
    pub step: u64,
    pub policy: Policy,
    pub normalizer: Normalizer,
}

/// Learner and evaluator → metrics sink.
pub enum MetricEvent {
    /// A `kind = "train"` line.
    Train(serde_json::Value),
    Eval(EvalPoint),
    /// Reply with every line written so far.
    Barrier(Sender<String>),
}

/// One evaluation point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EvalPoint {
    pub step: u64,
    pub mean_return: f64,
    pub std_return: f64,
    pub normalized_score: Option<f64>,
}
