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
    let (all_fast, all_dfdx, one_fast) = (&p.all_fast, &p.all_dfdx, &p.one_fast);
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
    // (T, on one thread, transitions/s) of the fast-path UADA rows
    let mut uada_rates: Vec<(usize, bool, f64)> = Vec::new();
    let macs = critic_spec(&params, 17, 6).macs_per_row() as f64;
    let actor_macs = actor_spec(&params, 17, 6, 1.0).macs_per_row() as f64;
    for (label, method, t_passes, pool) in [
        ("augment uada T=10", Method::Uada, 10usize, &all_fast),
        ("augment uada T=100", Method::Uada, 100, &all_fast),
        ("augment uada T=10, 1 thread", Method::Uada, 10, &one_fast),
        ("augment uada T=100, 1 thread", Method::Uada, 100, &one_fast),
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
        let one = std::ptr::eq(*pool, one_fast);
        let (part, key, stage, target) = if t_passes == 100 {
            ("uada:100", "uada_t100", "augment uada T=100", Some(5.0))
        } else {
            ("uada:10", "uada_t10", "augment uada T=10", None)
        };
        let c = Compare { part, key, peer: "PyTorch", stage, unit: "transitions/s", target, jax: true, best_target: Some(1.5) };
        let rate = if method != Method::Uada || std::ptr::eq(*pool, all_dfdx) {
            256.0 / measure()
        } else if one {
            peers.beside_one_thread(c, || 256.0 / measure())
        } else {
            peers.beside(c, || 256.0 / measure())
        };
        if method == Method::Uada && !std::ptr::eq(*pool, all_dfdx) {
            uada_rates.push((t_passes, one, rate));
        }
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
                let (c, p) = limits.shares(gf, !one);
                (Some(c), p)
            };
        }
        rows.push(r);
    }
    for t in [10, 100] {
        let rate = |on_one: bool| uada_rates.iter().find(|&&(tp, o, _)| tp == t && o == on_one).map(|&(_, _, r)| r);
        if let (Some(all), Some(one)) = (rate(false), rate(true)) {
            let mut r = row(format!("augment uada T={t}, {} threads / 1 thread", p.cpus), all / one, "ratio");
            r.note = "same run: what the second core buys".into();
            rows.push(r);
        }
    }

    Ok(norm)
}
