//! The replay store and what the learner draws from it: the store (the
//! originals plus a bounded region of augmented records), the state
//! normaliser, learner batches, and the `[store]` table of a pipeline file.

mod batch;
mod normalizer;
mod store;

pub use batch::Batch;
pub use normalizer::{Normalizer, STD_FLOOR};
pub use store::ReplayStore;

/// `[store]`: the replay store.
#[derive(Debug, Clone, serde::Deserialize, Default, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Augmented records kept (default: the number of originals).
    #[serde(default)]
    pub augmented_capacity: Option<usize>,
    /// Fixed share of augmented rows in each learner batch (default: uniform over the store).
    #[serde(default)]
    pub augmented_fraction: Option<f64>,
}

impl Config {
    /// Every out-of-range value, each naming its `store.` key.
    pub fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        if let Some(f) = self.augmented_fraction {
            if !(0.0..=1.0).contains(&f) {
                p.push(format!("store.augmented_fraction: must be in [0, 1], got {f}"));
            }
        }
        p
    }
}
