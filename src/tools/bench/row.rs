//! The table's row, the timing helpers every section uses, the thread
//! pools the rows run on, and synthetic data of D4RL shape.

use crate::data::schema::DatasetRow;
use std::time::Instant;

use serde::Serialize;

use crate::data::schema::Transitions;
use crate::nn::{self, MaskRng};

/// One row of the table.
#[derive(Debug, Clone, Serialize)]
pub struct BenchRow {
    pub stage: String,
    pub value: f64,
    pub unit: String,
    /// Achieved GFLOP/s, for network paths.
    pub gflops: Option<f64>,
    /// `gflops` as a share of the same-run gemm ceiling.
    pub of_ceiling: Option<f64>,
    /// `gflops` as a share of the cores' measured FMA peak.
    pub of_peak: Option<f64>,
    pub note: String,
    /// A peer's row: every variant its script timed, in the run before ours
    /// and the run after (`{"before": {name: rate or "failed: why"}, "after": …}`);
    /// the table shows the fastest, the JSON all of them.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub variants: Option<serde_json::Value>,
}

pub(super) fn row(stage: impl Into<String>, value: f64, unit: &str) -> BenchRow {
    BenchRow {
        stage: stage.into(),
        value,
        unit: unit.into(),
        gflops: None,
        of_ceiling: None,
        of_peak: None,
        note: String::new(),
        variants: None,
    }
}

/// Synthetic transitions of the given widths.
pub fn synthetic(rows: usize, od: usize, ad: usize, seed: u64) -> Transitions {
    let mut r = MaskRng::new(seed);
    let mut t = Transitions::with_capacity(od, ad, rows);
    let mut o = vec![0f32; od];
    let mut n = vec![0f32; od];
    let mut a = vec![0f32; ad];
    for i in 0..rows {
        o.iter_mut().for_each(|v| *v = r.normal() as f32);
        n.iter_mut().for_each(|v| *v = r.normal() as f32);
        a.iter_mut().for_each(|v| *v = (r.uniform() * 2.0 - 1.0) as f32);
        t.push_dataset_row(DatasetRow {
            obs: &o,
            action: &a,
            reward: r.normal() as f32,
            next_obs: &n,
            terminal: i % 997 == 996,
            timeout: i % 1000 == 999,
            episode: (i / 1000) as u64,
            step: (i % 1000) as u32,
        });
    }
    t
}

pub(super) fn time<T>(reps: usize, f: impl FnMut() -> T) -> f64 {
    time_blocks(reps, 1, f)
}

/// Seconds per call: the best of `blocks` blocks of `per_block` calls. On
/// a shared machine the least disturbed block is the closest to what the
/// code can do; the PyTorch reference times itself the same way.
pub(super) fn time_blocks<T>(blocks: usize, per_block: usize, mut f: impl FnMut() -> T) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..blocks.max(1) {
        let t0 = Instant::now();
        for _ in 0..per_block.max(1) {
            std::hint::black_box(f());
        }
        best = best.min(t0.elapsed().as_secs_f64() / per_block.max(1) as f64);
    }
    best
}

/// How many blocks of `per_block` calls of `f` fill about `seconds`, at
/// least `min` and at most `max`, from one timed block (which is run).
/// Learner updates range from 4 to 300 a second: a fixed count of blocks
/// would time the fast ones for a fraction of a second, where one
/// disturbance on a shared machine spoils every block.
pub(super) fn blocks_for<T>(seconds: f64, (min, max): (usize, usize), per_block: usize, mut f: impl FnMut() -> T) -> usize {
    let block = time_blocks(1, per_block, &mut f) * per_block.max(1) as f64;
    ((seconds / block.max(1e-9)) as usize).clamp(min, max)
}

/// The thread pools the rows run on (each stage owns its pool in a run).
pub(super) struct Pools {
    pub cpus: usize,
    pub all: rayon::ThreadPool,
    pub one: rayon::ThreadPool,
    pub all_dfdx: rayon::ThreadPool,
    pub one_dfdx: rayon::ThreadPool,
    pub one_fast: rayon::ThreadPool,
    pub all_fast: rayon::ThreadPool,
}

impl Pools {
    pub(super) fn new() -> Pools {
        let cpus = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2);
        let all = rayon::ThreadPoolBuilder::new().num_threads(cpus).build().expect("pool");
        let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("pool");
        // The same pools on dfdx's ops: the before-the-fast-path baseline.
        let pool_on = |threads: usize, b: nn::Backend| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .start_handler(move |_| nn::set_thread_backend(Some(b)))
                .build()
                .expect("pool")
        };
        let all_dfdx = pool_on(cpus, nn::Backend::Dfdx);
        let one_dfdx = pool_on(1, nn::Backend::Dfdx);
        let one_fast = pool_on(1, nn::Backend::Fast);
        let all_fast = pool_on(cpus, nn::Backend::Fast);
        Pools { cpus, all, one, all_dfdx, one_dfdx, one_fast, all_fast }
    }
}
