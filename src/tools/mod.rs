//! What is built on top of pipeline runs: experiment grids, benchmarks, the
//! memory soak, offline augmentation of whole files, online TD3 and
//! behaviour-data collection.
pub mod bench;
pub mod collect;
pub mod experiment;
pub mod labels;
pub mod offline;
pub mod online;
pub mod report;
pub mod soak;
