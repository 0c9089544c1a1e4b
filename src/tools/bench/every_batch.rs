//! The every-batch UADA step, the grids' cost: at Hopper's and
//! HalfCheetah's widths, each learner step draws a 256-row batch from a
//! store whose augmented region is as large as its originals, runs one
//! TD3+BC update (256-256 networks, critics with dropout 0.1), publishes a
//! snapshot and augments the batch's rows through it (T = 20 passes of the
//! two target critics over the TD target, relative λ = 1e-2), then inserts
//! the new records — the pipeline's every-batch schedule with its stages
//! called in turn on one thread pool, so what is left over is the work
//! itself, not channel hand-offs (the pipeline rows measure those).
//!
//! The rows give learner steps/s, the GFLOP/s of the matrix multiplies the
//! step counted ([`crate::nn::macs_done`]) and their share of the FMA peak,
//! on 1 thread and on all, and where the time goes: sampling, the update,
//! the snapshot, the T passes with their masks and the variance, the step
//! (gradient and ε) and the insert. A JAX peer of the same fused step
//! (`jax_ref.py every_batch:ENV`) runs before and after the all-thread row.

use std::time::Instant;

use super::gemm::Limits;
use super::reference::{Compare, Peers};
use super::row::{row, synthetic, BenchRow, Pools};
use crate::augment::uncertainty::{uncertainty, TdRows};
use crate::augment::{state_gradient, AugmentParams, Augmenter, LambdaMode, Method, UncertaintyOf};
use crate::error::Result;
use crate::learner::{Learner, Td3Bc, Td3BcParams};
use crate::nn::MaskRng;
use crate::replay::{Batch, Normalizer, ReplayStore};

/// Seconds spent in each part of the step, summed over the timed steps.
#[derive(Default)]
struct Parts {
    sample: f64,
    update: f64,
    snapshot: f64,
    augment: f64,
    insert: f64,
}

/// The every-batch rows at both shapes.
pub(super) fn every_batch_rows(p: &Pools, quick: bool, limits: Limits, peers: &mut Peers<'_>, rows: &mut Vec<BenchRow>) -> Result<()> {
    for (env, od, ad) in [("hopper", 11, 3), ("halfcheetah", 17, 6)] {
        let mut rates = Vec::new();
        for pool in [&p.one_fast, &p.all_fast] {
            let all = std::ptr::eq(pool, &p.all_fast);
            // blocks of `steps` steps; the figures are the fastest block's
            let (blocks, steps) = if quick { (2, 3) } else { (8, 10) };
            let measure = || pool.install(|| timed_steps(od, ad, blocks, steps));
            let (rate, gflop, parts, (passes, gradient)) = if all {
                let stage = format!("every-batch uada step, {env}");
                let part = format!("every_batch:{env}");
                let c = Compare {
                    part: &part,
                    key: &format!("every_batch_{env}"),
                    peer: "PyTorch",
                    stage: &stage,
                    unit: "steps/s",
                    target: None,
                    jax: true,
                    best_target: None,
                };
                let mut out = None;
                peers.beside_jax_only(c, || {
                    let r = measure();
                    let rate = r.as_ref().map_or(0.0, |x| x.0);
                    out = Some(r);
                    rate
                });
                out.expect("measured")?
            } else {
                measure()?
            };
            let threads = if all { format!(", {} threads", p.cpus) } else { String::new() };
            let mut r = row(format!("every-batch uada step{threads} ({env} {od}+{ad}, T=20, batch 256, 256-256)"), rate, "steps/s");
            let gflops = gflop * rate;
            r.gflops = Some(gflops);
            let (c, peak) = limits.shares(gflops, all);
            (r.of_ceiling, r.of_peak) = (Some(c), peak);
            let total = parts.sample + parts.update + parts.snapshot + parts.augment + parts.insert;
            let share = |x: f64| 100.0 * x / total;
            let ms = |x: f64| 1e3 * x / steps as f64;
            r.note = format!(
                "{gflop:.2} GFLOP a step (counted); time: update {:.0}%, augment {:.0}%, snapshot {:.0}%, sample {:.0}%, \
                 insert {:.0}%; timed apart, a step's T passes with masks and variance take {:.2} ms, the gradient {:.2} ms, \
                 of its augment's {:.2} ms",
                share(parts.update),
                share(parts.augment),
                share(parts.snapshot),
                share(parts.sample),
                share(parts.insert),
                ms(passes),
                ms(gradient),
                ms(parts.augment),
            );
            rows.push(r);
            rates.push(rate);
        }
        let mut r = row(format!("every-batch uada step ({env}), {} threads / 1 thread", p.cpus), rates[1] / rates[0], "ratio");
        r.note = "same run: what the second core buys".into();
        rows.push(r);
    }
    Ok(())
}

/// `blocks` blocks of `steps` every-batch steps after a warm-up, and of
/// the fastest block (the statistic of every row: on a shared machine the
/// least disturbed block is the closest to what the code can do): steps/s,
/// GFLOP a step, the parts' seconds, and the seconds the T passes with the
/// variance, and the input gradient, take on the same batches, timed apart.
fn timed_steps(od: usize, ad: usize, blocks: usize, steps: usize) -> Result<(f64, f64, Parts, (f64, f64))> {
    let originals = synthetic(100_000, od, ad, 7);
    let norm = Normalizer::fit(&originals);
    let mut store = ReplayStore::new(originals.clone(), originals.len());
    let mut learner = Td3Bc::new(Td3BcParams::default(), od, ad, 1.0, 0);
    let params = AugmentParams {
        method: Method::Uada,
        mc_samples: 20,
        lambda: 1e-2,
        lambda_mode: LambdaMode::Relative,
        epsilon_max: 1e-2,
        var_floor: 1e-2,
        uncertainty_of: UncertaintyOf::Target,
        ..AugmentParams::default()
    };
    let spec = params.mc_spec();
    let mut augmenter = Augmenter::new(params, 3)?;
    let mut rng = MaskRng::new(11);
    // fill the augmented region, as a grid's store is after its first
    // steps, so the draws cover both regions
    let fill = synthetic(originals.len(), od, ad, 8);
    store.insert_augmented(&fill);
    let mut best: Option<(f64, u64, Parts, (f64, f64))> = None;
    let mut parts = Parts::default();
    let (mut passes, mut gradient) = (0.0, 0.0);
    let (mut macs, mut wall) = (0u64, 0.0);
    for step in 0..blocks * steps + 2 {
        let timed = step >= 2;
        let m0 = crate::nn::macs_done();
        let t0 = Instant::now();
        let (src, ids) = store.sample(256, &mut rng, None);
        let batch = Batch::from_transitions(&src, &norm);
        let t1 = Instant::now();
        learner.update(&batch);
        let t2 = Instant::now();
        let snap = learner.snapshot(step as u64 + 1, norm.clone());
        let t3 = Instant::now();
        let made = augmenter.augment(&snap, &src, &ids);
        let t4 = Instant::now();
        store.insert_augmented(&made);
        let t5 = Instant::now();
        if timed {
            macs += crate::nn::macs_done() - m0;
            wall += (t5 - t0).as_secs_f64();
            parts.sample += (t1 - t0).as_secs_f64();
            parts.update += (t2 - t1).as_secs_f64();
            parts.snapshot += (t3 - t2).as_secs_f64();
            parts.augment += (t4 - t3).as_secs_f64();
            parts.insert += (t5 - t4).as_secs_f64();
            // the T passes and the variance alone, on the same rows
            let t6 = Instant::now();
            std::hint::black_box(uncertainty(&snap, &spec, TdRows::of(&batch), &mut MaskRng::new(step as u64)));
            passes += t6.elapsed().as_secs_f64();
            let t7 = Instant::now();
            std::hint::black_box(state_gradient(&snap.critic1, &batch.obs, &batch.action, batch.n));
            gradient += t7.elapsed().as_secs_f64();
            if (step - 1) % steps == 0 {
                // a block ends: keep it if it is the fastest so far
                if best.as_ref().is_none_or(|b| wall < b.0) {
                    best = Some((wall, macs, std::mem::take(&mut parts), (passes, gradient)));
                }
                (parts, passes, gradient, macs, wall) = (Parts::default(), 0.0, 0.0, 0, 0.0);
            }
        }
    }
    let (wall, macs, parts, apart) = best.expect("at least one block");
    Ok((steps as f64 / wall, 2.0 * macs as f64 / steps as f64 / 1e9, parts, apart))
}
