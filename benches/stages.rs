//! Criterion benches of each stage, `Throughput::Elements` = rows or
//! transitions (updates for the learner). `cargo bench --bench stages`.
//!
//! Synthetic D4RL-shaped data (obs 17, act 6); setup happens outside the
//! timed closures. The network benches run on the global rayon pool.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use uada::augment::{AugmentParams, Augmenter, Method};
use uada::data::io::{self, TransitionReader, WriteOptions};
use uada::data::schema::{DatasetMeta, Transitions};
use uada::learner::Learner;
use uada::learner::{Td3Bc, Td3BcParams};
use uada::nn::MaskRng;
use uada::replay::{Batch, Normalizer, ReplayStore};
use uada::tools::bench::synthetic;

const ROWS: usize = 200_000;

fn parquet(c: &mut Criterion) {
    let data = synthetic(ROWS, 17, 6, 1);
    let dir = std::env::temp_dir().join(format!("uada-criterion-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("d.parquet");
    let mut g = c.benchmark_group("parquet");
    g.sample_size(10);
    g.throughput(Throughput::Elements(ROWS as u64));
    g.bench_function("write_zstd", |b| {
        b.iter(|| io::write_transitions(&file, &data, &DatasetMeta::default(), WriteOptions::default()).unwrap())
    });
    io::write_transitions(&file, &data, &DatasetMeta::default(), WriteOptions::default()).unwrap();
    g.bench_function("read_zstd", |b| {
        b.iter(|| {
            let mut n = 0;
            for block in TransitionReader::open(&file).unwrap() {
                n += block.unwrap().len();
            }
            black_box(n)
        })
    });
    g.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

fn store(c: &mut Criterion) {
    let data = synthetic(ROWS, 17, 6, 2);
    let aug = synthetic(4096, 17, 6, 3);
    let mut g = c.benchmark_group("store");
    g.throughput(Throughput::Elements(aug.len() as u64));
    g.bench_function("insert_augmented", |b| {
        b.iter_batched(|| ReplayStore::new(data.clone(), 8192), |mut s| black_box(s.insert_augmented(&aug).len()), BatchSize::LargeInput)
    });
    let mut s = ReplayStore::new(data.clone(), ROWS);
    s.insert_augmented(&aug);
    let mut rng = MaskRng::new(4);
    let mut buf = Transitions::default();
    let mut ids = Vec::new();
    g.throughput(Throughput::Elements(256));
    g.bench_function("sample_256", |b| b.iter(|| s.sample_into(256, &mut rng, None, &mut buf, &mut ids)));
    g.finish();
}

fn augment(c: &mut Criterion) {
    let data = synthetic(4096, 17, 6, 5);
    let norm = Normalizer::fit(&data);
    let agent = Td3Bc::new(
        Td3BcParams {
            common: uada::learner::Common { hidden: vec![256, 256, 256], ..Td3BcParams::default().common },
            ..Td3BcParams::default()
        },
        17,
        6,
        1.0,
        0,
    );
    let snap = agent.snapshot(1, norm);
    let mut batch = Transitions::new(17, 6);
    for i in 0..256 {
        batch.push_from(&data, i);
    }
    let ids: Vec<u64> = (0..256).collect();
    let mut g = c.benchmark_group("augment");
    g.sample_size(10);
    g.throughput(Throughput::Elements(256));
    for (name, method, t) in [
        ("uada_t10", Method::Uada, 10),
        ("uada_t100", Method::Uada, 100),
        ("gaussian", Method::Gaussian, 1),
        ("adversarial", Method::Adversarial, 1),
    ] {
        let mut a = Augmenter::new(AugmentParams { method, mc_samples: t, ..AugmentParams::default() }, 6).unwrap();
        g.bench_function(name, |b| b.iter(|| black_box(a.augment(&snap, &batch, &ids))));
    }
    g.finish();
}

fn learner(c: &mut Criterion) {
    let data = synthetic(4096, 17, 6, 7);
    let norm = Normalizer::fit(&data);
    let store = ReplayStore::new(data, 0);
    let batches: Vec<Batch> = (0..8).map(|k| Batch::from_transitions(&store.sample(256, &mut MaskRng::new(k), None).0, &norm)).collect();
    let mut agent = Td3Bc::new(Td3BcParams::default(), 17, 6, 1.0, 0);
    let mut k = 0;
    let mut g = c.benchmark_group("learner");
    g.sample_size(20);
    g.throughput(Throughput::Elements(1));
    g.bench_function("td3bc_update_256", |b| {
        b.iter(|| {
            k += 1;
            black_box(agent.update(&batches[k % batches.len()]))
        })
    });
    // The other learners at their papers' network sizes (few samples: each
    // update is tens to hundreds of milliseconds).
    g.sample_size(10);
    for algo in ["cql", "bcq", "bear"] {
        let lc: uada::learner::Config = toml::from_str(&format!("algo = \"{algo}\"")).unwrap();
        let mut agent = uada::learner::Agent::new(&lc, 17, 6, 1.0, 0);
        g.bench_function(format!("{algo}_update_256"), |b| {
            b.iter(|| {
                k += 1;
                black_box(agent.update(&batches[k % batches.len()]))
            })
        });
    }
    g.finish();
}

/// The generator's normals: our Box–Muller over `rand_xoshiro`'s
/// xoshiro256++ against `rand_distr`'s ziggurat `StandardNormal` over the
/// same generator (the choice `src/nn/rng.rs` documents).
fn rng(c: &mut Criterion) {
    use rand_distr::Distribution;
    use rand_xoshiro::rand_core::SeedableRng;
    let n = 1 << 16;
    let mut g = c.benchmark_group("rng");
    g.throughput(Throughput::Elements(n as u64));
    g.bench_function("normal/box_muller (ours)", |b| {
        let mut r = uada::nn::MaskRng::new(1);
        b.iter(|| (0..n).map(|_| r.normal()).sum::<f64>())
    });
    g.bench_function("normal/rand_distr ziggurat", |b| {
        let mut r = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(1);
        b.iter(|| (0..n).map(|_| -> f64 { rand_distr::StandardNormal.sample(&mut r) }).sum::<f64>())
    });
    g.finish();
}

criterion_group!(benches, parquet, store, augment, learner, rng);
criterion_main!(benches);
