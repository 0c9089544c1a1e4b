//! Every augmenter's rows, beside the references.

use super::gemm::Limits;
use super::reference::{Compare, Peers};
use super::row::{row, time, BenchRow, Pools};
use crate::augment::{AugmentParams, Augmenter, Method};
use crate::data::schema::Transitions;
use crate::error::Result;
use crate::learner::td3bc::{actor_spec, critic_spec};
use crate::learner::{Learner, Td3Bc, Td3BcParams};
use crate::replay::Normalizer;

/// Every augmenter on a 256-row batch, 3×256 critics on Hopper-sized rows (17 + 6).
pub(super) fn augmenter_rows(
    p: &Pools,
    quick: bool,
    data: &Transitions,
    limits: Limits,
    peers: &mut Peers<'_>,
    rows: &mut Vec<BenchRow>,
) -> Result<Normalizer> {
    let (all_fast, all_dfdx) = (&p.all_fast, &p.all_dfdx);
    let norm = Normalizer::fit(data);
    let mut params = Td3BcParams::default();
    params.common.hidden = vec![256, 256, 256];
    let agent = Td3Bc::new(params.clone(), 17, 6, 1.0, 0);
    let snap = agent.snapshot(1, norm.clone());
    let batch = {
        let mut b = Transitions::new(17, 6);
        for i in 0..256 {
            b.push_from(data, i);
        }
        b
    };
    let bids: Vec<u64> = (0..256).collect();
    let macs = critic_spec(&params, 17, 6).macs_per_row() as f64;
    let actor_macs = actor_spec(&params, 17, 6, 1.0).macs_per_row() as f64;
    for (label, method, t_passes, pool) in [
        ("augment uada T=10", Method::Uada, 10usize, &all_fast),
        ("augment uada T=100", Method::Uada, 100, &all_fast),
        ("augment uada T=100 on dfdx ops", Method::Uada, 100, &all_dfdx),
        ("augment gaussian", Method::Gaussian, 1, &all_fast),
        ("augment adversarial", Method::Adversarial, 1, &all_fast),
    ] {
        let mut a = Augmenter::new(AugmentParams { method, mc_samples: t_passes, ..AugmentParams::default() }, 4)?;
        pool.install(|| a.augment(&snap, &batch, &bids));
        let reps = if quick {
            3
        } else if t_passes == 100 {
            8
        } else {
            30
        };
        let mut measure = || time(reps, || pool.install(|| a.augment(&snap, &batch, &bids)));
        let rate = match label {
            "augment uada T=100" => {
                let c = Compare {
                    part: "uada:100",
                    key: "uada_t100",
                    peer: "PyTorch",
                    stage: label,
                    unit: "transitions/s",
                    target: Some(5.0),
                    jax: true,
                    best_target: Some(1.5),
                };
                peers.beside(c, || 256.0 / measure())
            }
            "augment uada T=10" => {
                let c = Compare {
                    part: "uada:10",
                    key: "uada_t10",
                    peer: "PyTorch",
                    stage: label,
                    unit: "transitions/s",
                    target: None,
                    jax: true,
                    best_target: Some(1.5),
                };
                peers.beside(c, || 256.0 / measure())
            }
            _ => 256.0 / measure(),
        };
        let t = 256.0 / rate;
        let mut r = row(format!("{label} (batch 256, 3×256)"), 256.0 / t, "transitions/s");
        if method == Method::Uada {
            // The T passes of both critics, and the gradient step: critic 1
            // forward and back to its input, and the policy's next actions.
            // (Nominal work: the fast path computes each critic's first layer
            // once for all T passes, so its GFLOP/s counts 23 × 256 multiply-
            // adds per pass that it does not do, about 4% of the T passes'.)
            let work = 2.0 * t_passes as f64 * macs + 2.0 * macs + actor_macs;
            let gf = 2.0 * 256.0 * work / t / 1e9;
            r.gflops = Some(gf);
            (r.of_ceiling, r.of_peak) = {
                let (c, p) = limits.shares(gf, true);
                (Some(c), p)
            };
        }
        rows.push(r);
    }

    Ok(norm)
}
