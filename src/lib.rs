//! uada: uncertainty-aware data augmentation for offline RL.
pub mod error;
pub mod io;
pub mod pages;
pub mod nn;
#[cfg(target_arch = "x86_64")]
pub mod sgemm;
pub mod schema;

pub use error::{Error, Result};
pub mod collect;
pub mod env;
pub mod augment;
pub mod store;
pub mod learner;
pub mod eval;
pub mod config;
pub mod pipeline;
pub mod plot;
pub mod convert;
pub mod inspect;
pub mod offline;
pub mod bench;
pub mod experiment;
pub mod png;
pub mod soak;
pub mod checkpoint;
pub mod signal;
pub mod resume;
pub mod fuzzing;
