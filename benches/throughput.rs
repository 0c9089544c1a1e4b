//! Throughput of the hot paths, each against a same-run baseline.
//!
//! `cargo bench --bench throughput` prints, on synthetic batches:
//! - UADA augmentation of a 256-row batch at T = 10 and T = 100, for the
//!   Pendulum shape (obs 3, act 1, 256-256 critics) and a D4RL shape
//!   (obs 17, act 6, 3×256 critics, as Walker2d and HalfCheetah): transitions/s
//!   and achieved GFLOP/s as a share of a large gemm measured in the same run;
//! - TD3+BC updates/s (batch 256) for the same shapes, with achieved GFLOP/s.
//!
//! Thread pools: augmentation and the gemm ceiling on all cores; the learner
//! on one (as the pipeline runs it). Set `UADA_BENCH_QUICK=1` for a short run.

use std::time::Instant;

use uada::augment::{AugmentParams, Augmenter, Method};
use uada::data::schema::Transitions;
use uada::learner::Learner;
use uada::learner::{Td3Bc, Td3BcParams};
use uada::nn::{self, MaskRng};
use uada::replay::{Batch, Normalizer};

fn main() {
    let quick = std::env::var("UADA_BENCH_QUICK").is_ok();
    let cpus = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2);
    let all = rayon::ThreadPoolBuilder::new().num_threads(cpus).build().unwrap();
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let ceiling = all.install(|| nn::matmul_gflops(1024, 1024, 1024, if quick { 3 } else { 10 }));
    let ceiling1 = one.install(|| nn::matmul_gflops(1024, 1024, 1024, if quick { 2 } else { 5 }));
    println!("gemm ceiling (1024³ f32, dfdx/gemm): {ceiling:.1} GFLOP/s on {cpus} threads, {ceiling1:.1} on 1");
    println!();
    println!("{:<34} {:>14} {:>10} {:>12}", "stage", "throughput", "GFLOP/s", "of ceiling");

    let shapes = [("pendulum obs3/act1 256x2", 3usize, 1usize, vec![256usize, 256]), ("d4rl obs17/act6 256x3", 17, 6, vec![256, 256, 256])];
    for (label, od, ad, hidden) in &shapes {
        let data = uada::tools::bench::synthetic(4096, *od, *ad, 1);
        let norm = Normalizer::fit(&data);
        let params = Td3BcParams {
            common: uada::learner::Common { hidden: hidden.clone(), ..Td3BcParams::default().common },
            ..Td3BcParams::default()
        };
        let mut agent = Td3Bc::new(params.clone(), *od, *ad, 1.0, 0);
        let snap = agent.snapshot(1, norm.clone());
        let mut batch = Transitions::new(*od, *ad);
        for i in 0..256 {
            batch.push_from(&data, i);
        }
        let ids: Vec<u64> = (0..256).collect();
        let macs = uada::learner::td3bc::critic_spec(&params, *od, *ad).macs_per_row() as f64;
        for t in [10usize, 100] {
            let mut aug = Augmenter::new(AugmentParams { method: Method::Uada, mc_samples: t, ..AugmentParams::default() }, 3).unwrap();
            all.install(|| aug.augment(&snap, &batch, &ids));
            let reps = if quick {
                2
            } else if t == 100 {
                8
            } else {
                30
            };
            let t0 = Instant::now();
            for _ in 0..reps {
                std::hint::black_box(all.install(|| aug.augment(&snap, &batch, &ids)));
            }
            let secs = t0.elapsed().as_secs_f64() / reps as f64;
            // 2 target critics × T passes × 256 rows, 2 FLOP per MAC (the gradient pass adds ~1/T·3 more)
            let flops = 2.0 * t as f64 * 256.0 * 2.0 * macs;
            let gf = flops / secs / 1e9;
            println!("{:<34} {:>10.0} tr/s {:>10.1} {:>11.1}%", format!("uada T={t} [{label}]"), 256.0 / secs, gf, 100.0 * gf / ceiling);
        }
        // learner
        let mut rng = MaskRng::new(5);
        let batches: Vec<Batch> = (0..16)
            .map(|_| {
                let mut b = Transitions::new(*od, *ad);
                for _ in 0..256 {
                    b.push_from(&data, rng.below(4096) as usize);
                }
                Batch::from_transitions(&b, &norm)
            })
            .collect();
        one.install(|| {
            for b in batches.iter().take(4) {
                agent.update(b);
            }
        });
        let steps = if quick { 40 } else { 300 };
        let t0 = Instant::now();
        one.install(|| {
            for k in 0..steps {
                agent.update(&batches[k % batches.len()]);
            }
        });
        let secs = t0.elapsed().as_secs_f64() / steps as f64;
        let a_macs = uada::learner::td3bc::actor_spec(&params, *od, *ad, 1.0).macs_per_row() as f64;
        // per update: critics fwd+bwd (3×) ×2, 3 target forwards, actor step every 2nd update (actor 3× + critic 3×)
        let flops_per_update = 256.0 * 2.0 * (2.0 * 3.0 * macs + 2.0 * macs + a_macs + 0.5 * (3.0 * a_macs + 3.0 * macs));
        let gf = flops_per_update / secs / 1e9;
        println!("{:<34} {:>8.1} upd/s {:>10.1} {:>11.1}%", format!("td3bc update [{label}]"), 1.0 / secs, gf, 100.0 * gf / ceiling1);
    }
    println!();
    println!("(learner share is of the 1-thread ceiling; augmenter share of the {cpus}-thread ceiling)");
}
