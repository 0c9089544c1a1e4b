//! Replay store insert and sample rows.

use super::row::{row, synthetic, time, BenchRow};
use crate::data::schema::Transitions;
use crate::nn::MaskRng;
use crate::replay::ReplayStore;

/// Store insert and sample; returns the store for the learner rows.
pub(super) fn store_rows(quick: bool, data: &Transitions, rows: &mut Vec<BenchRow>) -> ReplayStore {
    let n = data.len();
    let mut store = ReplayStore::new(data.clone(), n);
    let aug = synthetic(n / 2, 17, 6, 2);
    let t = time(1, || store.insert_augmented(&aug).len());
    rows.push(row("store insert (augmented region)", aug.len() as f64 / t, "rows/s"));
    let mut rng = MaskRng::new(3);
    let mut buf = Transitions::default();
    let mut ids = Vec::new();
    let reps = if quick { 50 } else { 400 };
    let t = time(reps, || store.sample_into(256, &mut rng, None, &mut buf, &mut ids));
    rows.push(row("store sample (batch 256)", 256.0 / t, "rows/s"));

    store
}
