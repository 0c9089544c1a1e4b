//! uada: uncertainty-aware data augmentation for offline RL.
pub mod error;
pub mod io;
pub mod nn;
pub mod schema;

pub use error::{Error, Result};
