//! uada: uncertainty-aware data augmentation for offline RL.
//!
//! The modules are layered; each imports only the ones above it in this list:
//!
//! - [`error`]: the crate's error type;
//! - [`progress`]: elapsed time and time left on long commands;
//! - [`lock`]: exclusive locks on output folders and files, and the checks
//!   that an output can be written before any work starts;
//! - [`data`]: the transition table (schema, streaming reader and writer,
//!   page decoding, format conversion, dataset report);
//! - [`nn`]: networks with runtime widths, their backward passes, the
//!   AVX-512 and AVX2 multiply, Adam, MC-dropout masks, safetensors
//!   checkpoints;
//! - [`env`]: the built-in environments and the Gymnasium bridge;
//! - [`replay`]: the replay store, the state normaliser, learner batches;
//! - [`learner`]: the learners (TD3+BC, CQL, BCQ, BEAR, IQL, ReBRAC, AWAC;
//!   UWAC weighting on any), their configs, policies and the critic
//!   snapshots they publish;
//! - [`augment`]: UADA and the S4RL baselines;
//! - [`eval`]: scoring a policy in an environment;
//! - [`plot`]: charts (plotters);
//! - [`pipeline`]: the dataflow run: stages, channels, checkpoints, resume;
//! - [`tools`]: what is built on runs (experiments, benchmarks, soak,
//!   offline augmentation, data collection);
//! - [`fuzzing`]: entry points of the fuzz targets.
pub mod augment;
pub mod data;
pub mod env;
pub mod error;
pub mod eval;
pub mod fuzzing;
pub mod learner;
pub mod lock;
pub mod nn;
pub mod pipeline;
pub mod plot;
pub mod progress;
pub mod replay;
pub mod tools;

pub use error::{Error, Result};
