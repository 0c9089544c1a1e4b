//! Augmenters: UADA (uncertainty-aware gradient steps) and the S4RL
//! baselines (Gaussian noise, fixed-ε adversarial steps).
//!
//! UADA, per transition `(s, a, r, s', terminal)`, in the normalised state
//! space:
//! 1. `Var = σ² + (1/T)Σ y_t² − ((1/T)Σ y_t)²` ([`uncertainty`], Eq. 3) over `T` stochastic (MC
//!    dropout) passes, where `y_t = r + γ(1 − terminal)·min_j Q'_j,t(s', π'(s'))`
//!    (`uncertainty_of = "target"`) or `y_t = min_j Q_j,t(s, a)` (`"q"`).
//!    It is computed in f64 as the mean squared deviation, which equals the
//!    formula exactly and is exactly `σ²` when all passes agree.
//! 2. `ε = clamp(λ / max(Var, var_floor), 0, ε_max)`.
//! 3. `g = ∇_s(−Q_1(s, a))` under the mean pass; the step direction is `g`,
//!    `g/‖g‖₂` or `sign(g)`.
//! 4. `T(s) = s + ε·dir`, mapped back to raw units; `a, r, s'` and the flags
//!    are kept and provenance is filled.
//!
//! A batch is split into row chunks that run in parallel on the caller's
//! rayon pool; each chunk stacks its `T` passes into one matrix so a pass
//! costs one matmul per layer. Chunk generators are seeded from
//! `(seed, chunk index)`, so results do not depend on thread scheduling.
//!
//! The offline path ([`Augmenter::augment_rows`]: `uada augment`, its
//! shards, the Python package and Ray) goes further: every draw is a
//! function of `(seed, copy, row id)`, so a record does not depend on which
//! rows were augmented with it either.

pub mod config;
pub mod params;
pub mod uncertainty;

pub use config::Config;
pub use params::{AugmentParams, Direction, LambdaMode, Method};

use rayon::prelude::*;

use crate::data::schema::Transitions;
use crate::error::{Error, Result};
pub use crate::learner::snapshot::CriticSnapshot;
use crate::nn::{concat_rows, MaskRng, Mlp};
use uncertainty::TdRows;
pub use uncertainty::{mc_variance, McSpec, UncertaintyOf};

/// `g = ∇_s(−Q_1(s, a))` in normalised units, `n × obs_dim`.
pub fn state_gradient(critic1: &Mlp, obs_n: &[f32], action: &[f32], n: usize) -> Vec<f32> {
    let od = obs_n.len() / n.max(1);
    let ad = action.len() / n.max(1);
    let x = concat_rows(obs_n, od, action, ad, n);
    let (_, grad) = critic1.input_gradient(&x, n);
    let w = od + ad;
    let mut g = Vec::with_capacity(n * od);
    for i in 0..n {
        g.extend(grad[i * w..i * w + od].iter().map(|v| -v));
    }
    g
}

fn direction(g: &[f32], mode: Direction) -> Vec<f32> {
    match mode {
        Direction::Gradient => g.to_vec(),
        Direction::Sign => g
            .iter()
            .map(|&v| {
                if v > 0.0 {
                    1.0
                } else if v < 0.0 {
                    -1.0
                } else {
                    0.0
                }
            })
            .collect(),
        Direction::L2 => {
            let norm = g.iter().map(|v| (*v as f64).powi(2)).sum::<f64>().sqrt();
            if norm > 0.0 {
                g.iter().map(|&v| (v as f64 / norm) as f32).collect()
            } else {
                vec![0.0; g.len()]
            }
        }
    }
}

/// Runs one chunk's work: with serial multiplies when the chunks alone keep
/// every core busy (`coarse`), else with multiplies split over the pool.
fn in_chunks<R>(coarse: bool, f: impl FnOnce() -> R) -> R {
    if coarse {
        crate::nn::serial(f)
    } else {
        f()
    }
}

/// One chunk of a batch between the two phases of [`Augmenter::augment`]:
/// its states (normalised, then augmented and raw), variances, steps and
/// generator.
struct ChunkWork {
    start: usize,
    obs: Vec<f32>,
    vars: Vec<f64>,
    eps: Vec<f64>,
    rng: MaskRng,
}

/// An augmenter stage's computation, independent of threads and channels.
#[derive(Debug, Clone)]
pub struct Augmenter {
    pub params: AugmentParams,
    seed: u64,
    batches: u64,
    /// Relative mode: the snapshot version `λ_eff` was set on, and `λ_eff`.
    scale: Option<(u64, f64)>,
}

impl Augmenter {
    /// An augmenter whose random draws derive from `seed`.
    pub fn new(params: AugmentParams, seed: u64) -> Result<Self> {
        let problems = params.problems("augment");
        if !problems.is_empty() {
            return Err(Error::Config { problems });
        }
        Ok(Augmenter { params, seed, batches: 0, scale: None })
    }

    /// The `λ` Eq. 4 uses now: `lambda` in absolute mode, the last
    /// calibrated `λ_eff` in relative mode (`None` before the first UADA batch).
    pub fn effective_lambda(&self) -> Option<f64> {
        match self.params.lambda_mode {
            LambdaMode::Absolute => Some(self.params.lambda),
            LambdaMode::Relative => self.scale.map(|(_, l)| l),
        }
    }

    /// The relative mode's calibration `(snapshot version, λ_eff)` (for checkpoints).
    pub fn scale(&self) -> Option<(u64, f64)> {
        self.scale
    }

    /// Restores a calibration saved by [`Augmenter::scale`].
    pub fn set_scale(&mut self, scale: Option<(u64, f64)>) {
        self.scale = scale;
    }

    /// Batches augmented so far (each batch's random draws derive from it).
    pub fn batches(&self) -> u64 {
        self.batches
    }

    /// Sets the batch counter (resuming from a checkpoint).
    pub fn set_batches(&mut self, n: u64) {
        self.batches = n;
    }

    /// Augments every row of `src` (raw units; `ids` are their row ids).
    ///
    /// Runs on the current rayon pool. Returns the new records with
    /// provenance; `method = none` returns an empty block.
    pub fn augment(&mut self, snap: &CriticSnapshot, src: &Transitions, ids: &[u64]) -> Transitions {
        let (od, ad) = (src.obs_dim, src.act_dim);
        if self.params.method == Method::None || src.is_empty() {
            return Transitions::new(od, ad);
        }
        let batch_seed = self.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(self.batches);
        self.batches += 1;
        let rows = src.len();
        let chunk = self.params.chunk_rows;
        let starts: Vec<usize> = (0..rows).step_by(chunk).collect();
        let p = &self.params;
        // With at least two chunks per thread the chunks alone keep every
        // core busy, and their multiplies run serially (splitting them too
        // only adds hand-offs, which measure slower at T = 100); fewer
        // chunks split their multiplies over the pool instead.
        let coarse = starts.len() >= 2 * rayon::current_num_threads();
        // Phase 1, per chunk: normalised states and (UADA) the variances.
        let mut chunks: Vec<ChunkWork> = starts
            .par_iter()
            .map(|&start| {
                in_chunks(coarse, || {
                    let end = (start + chunk).min(rows);
                    let n = end - start;
                    let mut rng = MaskRng::new(batch_seed ^ (start as u64).wrapping_mul(0xD6E8_FEB8_6659_FD93));
                    let rows = NormalisedRows::of(snap, src, start, end, p.method == Method::Uada);
                    let vars = match p.method {
                        Method::Uada => uncertainty::uncertainty(snap, &p.mc_spec(), rows.td(src, start), &mut rng),
                        _ => vec![0.0; n],
                    };
                    ChunkWork { start, obs: rows.obs, vars, eps: Vec::new(), rng }
                })
            })
            .collect();
        // The step size: Eq. 4's λ, or (relative mode) λ_eff set on the
        // first batch of each snapshot.
        let lambda = match p.lambda_mode {
            LambdaMode::Absolute => p.lambda,
            LambdaMode::Relative => match self.scale {
                Some((version, l)) if version == snap.version => l,
                _ => {
                    let all: Vec<f64> = chunks.iter().flat_map(|c| c.vars.iter().copied()).collect();
                    let l = p.relative_lambda(p.lambda, &all);
                    self.scale = Some((snap.version, l));
                    l
                }
            },
        };
        // Phase 2, per chunk: ε and the step.
        chunks.par_iter_mut().for_each(|c| {
            let work = |c: &mut ChunkWork| {
                let n = c.vars.len();
                let start = c.start;
                let action = &src.action[start * ad..(start + n) * ad];
                c.eps = step_sizes(p, &c.vars, |v| p.epsilon_with(lambda, v));
                let rng = &mut c.rng;
                c.obs = stepped(p, snap, &c.obs, action, &c.eps, n, |_| rng.normal());
            };
            in_chunks(coarse, || work(c))
        });
        let parts: Vec<(Vec<f32>, Vec<f64>, Vec<f64>)> = chunks.into_iter().map(|c| (c.obs, c.vars, c.eps)).collect();
        records(p.method, snap, src, ids, parts)
    }

    /// Augments `src` as copy `copy` with every draw a function of
    /// `(seed, copy, row id)` alone: row `i`'s record is the same whichever
    /// rows are augmented with it, in whatever batches, shards or processes.
    /// This is the offline path (`uada augment`, `--shard`, Python, Ray).
    ///
    /// Row id `r` is row `r mod KEY_BLOCK_ROWS` of key block
    /// `r / KEY_BLOCK_ROWS`; a block's MC-dropout masks are those of one
    /// stacked `T`-pass matrix over the whole block
    /// ([`uncertainty::uncertainty_keyed`]), and Gaussian noise
    /// is drawn per row. Runs of consecutive ids within a block are split
    /// into chunks that run in parallel on the caller's rayon pool. `λ` is
    /// Eq. 4's as given (the relative mode calibrates on a batch, so it is
    /// refused here). Leaves the batch counter as it is.
    pub fn augment_rows(&self, snap: &CriticSnapshot, src: &Transitions, ids: &[u64], copy: u64) -> Result<Transitions> {
        let p = &self.params;
        let (od, ad) = (src.obs_dim, src.act_dim);
        if ids.len() != src.len() {
            return Err(Error::Other(format!("{} row ids for {} rows", ids.len(), src.len())));
        }
        if p.lambda_mode == LambdaMode::Relative && p.method == Method::Uada {
            return Err(Error::config(
                "lambda_mode = \"relative\" calibrates λ on a batch, so each row would depend on its batch; offline augmentation takes an absolute lambda",
            ));
        }
        if p.method == Method::None || src.is_empty() {
            return Ok(Transitions::new(od, ad));
        }
        let copy_key = crate::nn::split_key(self.seed, copy);
        // (start, rows, block key, row within the block)
        let mut units: Vec<(usize, usize, u64, usize)> = Vec::new();
        let mut i = 0;
        while i < ids.len() {
            let (block, off) = (ids[i] / KEY_BLOCK_ROWS, (ids[i] % KEY_BLOCK_ROWS) as usize);
            let mut n = 1;
            while i + n < ids.len() && n < p.chunk_rows && ids[i + n] == ids[i] + n as u64 && (off + n) < KEY_BLOCK_ROWS as usize {
                n += 1;
            }
            units.push((i, n, crate::nn::split_key(copy_key, block), off));
            i += n;
        }
        let coarse = units.len() >= 2 * rayon::current_num_threads();
        let parts: Vec<(Vec<f32>, Vec<f64>, Vec<f64>)> = units
            .par_iter()
            .map(|&(start, n, key, off)| {
                in_chunks(coarse, || {
                    let end = start + n;
                    let rows = NormalisedRows::of(snap, src, start, end, p.method == Method::Uada);
                    let action = &src.action[start * ad..end * ad];
                    let vars = match p.method {
                        Method::Uada => uncertainty::uncertainty_keyed(snap, &p.mc_spec(), rows.td(src, start), key, off),
                        _ => vec![0.0; n],
                    };
                    let eps = step_sizes(p, &vars, |v| p.epsilon_for(v));
                    let obs_n = rows.obs;
                    // Gaussian noise: a generator per row, keyed by its place in the block
                    let mut row_rng: Option<(usize, MaskRng)> = None;
                    let obs = stepped(p, snap, &obs_n, action, &eps, n, |row| {
                        if row_rng.as_ref().is_none_or(|(r, _)| *r != row) {
                            row_rng = Some((row, MaskRng::new(crate::nn::split_key(key, 1 + (off + row) as u64))));
                        }
                        row_rng.as_mut().map_or(0.0, |(_, g)| g.normal())
                    });
                    (obs, vars, eps)
                })
            })
            .collect();
        Ok(records(p.method, snap, src, ids, parts))
    }
}

/// Rows `start..end` of a block with their states normalised by the
/// snapshot's normaliser, and (for Eq. 3) their next states and
/// `not_done` flags.
struct NormalisedRows {
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    not_done: Vec<f32>,
    n: usize,
}

impl NormalisedRows {
    fn of(snap: &CriticSnapshot, src: &Transitions, start: usize, end: usize, with_next: bool) -> NormalisedRows {
        let od = src.obs_dim;
        let mut obs = src.obs[start * od..end * od].to_vec();
        snap.normalizer.normalize(&mut obs);
        let (mut next_obs, mut not_done) = (Vec::new(), Vec::new());
        if with_next {
            next_obs = src.next_obs[start * od..end * od].to_vec();
            snap.normalizer.normalize(&mut next_obs);
            not_done = src.terminal[start..end].iter().map(|&d| if d { 0.0 } else { 1.0 }).collect();
        }
        NormalisedRows { obs, next_obs, not_done, n: end - start }
    }

    /// The rows as Eq. 3 reads them (`start` places them in `src`).
    fn td<'a>(&'a self, src: &'a Transitions, start: usize) -> TdRows<'a> {
        let (ad, end) = (src.act_dim, start + self.n);
        TdRows {
            obs: &self.obs,
            action: &src.action[start * ad..end * ad],
            reward: &src.reward[start..end],
            next_obs: &self.next_obs,
            not_done: &self.not_done,
            n: self.n,
        }
    }
}

/// Each row's step size: UADA's `ε(Var)` from `uada_eps`, S4RL-Adv's fixed
/// ε, or S4RL-N's σ.
fn step_sizes(p: &AugmentParams, vars: &[f64], uada_eps: impl Fn(f64) -> f64) -> Vec<f64> {
    let n = vars.len();
    match p.method {
        Method::Uada => vars.iter().map(|&v| uada_eps(v)).collect(),
        Method::Adversarial => vec![p.adversarial_epsilon; n],
        Method::Gaussian | Method::None => vec![p.gaussian_std; n],
    }
}

/// Rows per key block of [`Augmenter::augment_rows`] (row ids `b·16384 ..`
/// share block `b`'s key).
pub const KEY_BLOCK_ROWS: u64 = 16_384;

/// The augmented (raw) states of `n` normalised rows `obs_n` with step sizes
/// `eps`: Gaussian noise of std `gaussian_std` (`normal(row)` draws one
/// value for row `row`, element by element in order), or a step of `eps`
/// along the direction of critic 1's state gradient.
fn stepped(
    p: &AugmentParams,
    snap: &CriticSnapshot,
    obs_n: &[f32],
    action: &[f32],
    eps: &[f64],
    n: usize,
    mut normal: impl FnMut(usize) -> f64,
) -> Vec<f32> {
    let od = obs_n.len() / n.max(1);
    let mut new_obs = obs_n.to_vec();
    match p.method {
        Method::Gaussian => {
            for (k, v) in new_obs.iter_mut().enumerate() {
                *v += (p.gaussian_std * normal(k / od.max(1))) as f32;
            }
        }
        _ => {
            let g = state_gradient(&snap.critic1, obs_n, action, n);
            for i in 0..n {
                let d = direction(&g[i * od..(i + 1) * od], p.direction);
                for k in 0..od {
                    new_obs[i * od + k] += (eps[i] * d[k] as f64) as f32;
                }
            }
        }
    }
    snap.normalizer.denormalize(&mut new_obs);
    new_obs
}

/// The records of augmented rows: the source's columns with the new states
/// `(states, Var, ε)` of each part (in order) and the provenance filled.
fn records(
    method: Method,
    snap: &CriticSnapshot,
    src: &Transitions,
    ids: &[u64],
    parts: Vec<(Vec<f32>, Vec<f64>, Vec<f64>)>,
) -> Transitions {
    let rows = src.len();
    // Everything but the state and the provenance is the source's.
    let mut out = src.clone();
    out.obs.clear();
    out.uncertainty.clear();
    out.epsilon.clear();
    for (new_obs, vars, eps) in parts {
        out.obs.extend_from_slice(&new_obs);
        out.uncertainty.extend(vars.iter().map(|&v| v as f32));
        out.epsilon.extend(eps.iter().map(|&e| e as f32));
    }
    out.origin = vec![method.origin(); rows];
    out.parent = ids.to_vec();
    out.generation = src.generation.iter().map(|g| g + 1).collect();
    out.critic_version = vec![snap.version; rows];
    out
}
