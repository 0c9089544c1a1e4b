//! Offline learners fed by the pipeline.

pub mod td3bc;

pub use td3bc::{Td3Bc, Td3BcParams, UpdateStats};
