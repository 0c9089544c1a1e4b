//! The pipeline's stages, one file each. Every stage is a struct holding
//! its settings and its channel ends (a `…Ends` struct where it has more
//! than two); [`super::build`] builds each one from the pipeline file and
//! the plan, and [`Stage::run`](super::control::Stage) consumes it on its
//! own thread.
//!
//! Besides channels they share the store, the snapshot slot and the
//! sampler's generator ([`super::shared`]).

pub mod augmented_sink;
pub mod augmenter;
pub mod evaluator;
pub mod learner;
pub mod metrics;
pub mod sampler;
pub mod source;
pub mod store;

pub use augmented_sink::AugmentedSink;
pub use augmenter::AugmenterStage;
pub use evaluator::Evaluator;
pub use learner::{CheckpointCtx, LearnerReport, LearnerStage};
pub use metrics::MetricsSink;
pub use sampler::Sampler;
pub use source::Source;
pub use store::StoreStage;
