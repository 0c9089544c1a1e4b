//! `uada bench`: throughput of every stage, each beside a same-run baseline.
//!
//! Every figure is measured in this process, in this run: the network paths
//! are reported as achieved GFLOP/s next to a large-gemm ceiling measured
//! first, and the pipeline's learner rate with augmentation on is reported as
//! a ratio to the rate with it off. Data is synthetic of D4RL shape
//! (obs 17, act 6) unless a row says otherwise; `--quick` shrinks every size.

use std::path::Path;
use std::time::Instant;

use serde::Serialize;

use crate::augment::{AugmentParams, Augmenter, Method};
use crate::pipeline::config::PipelineConfig;
use crate::error::Result;
use crate::data::io::{self, TransitionReader, WriteOptions};
use crate::learner::td3bc::{actor_spec, critic_spec};
use crate::learner::{Td3Bc, Td3BcParams};
use crate::nn::{self, MaskRng};
use crate::pipeline::{self, RunOptions};
use crate::data::schema::{DatasetMeta, Transitions};
use crate::replay::{Batch, Normalizer, ReplayStore};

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
    pub note: String,
}

fn row(stage: impl Into<String>, value: f64, unit: &str) -> BenchRow {
    BenchRow { stage: stage.into(), value, unit: unit.into(), gflops: None, of_ceiling: None, note: String::new() }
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
        t.push_dataset_row(&o, &a, r.normal() as f32, &n, i % 997 == 996, i % 1000 == 999, (i / 1000) as u64, (i % 1000) as u32);
    }
    t
}

fn time<T>(reps: usize, f: impl FnMut() -> T) -> f64 {
    time_blocks(reps, 1, f)
}

/// Seconds per call: the best of `blocks` blocks of `per_block` calls. On
/// a shared machine the least disturbed block is the closest to what the
/// code can do; the PyTorch reference times itself the same way.
fn time_blocks<T>(blocks: usize, per_block: usize, mut f: impl FnMut() -> T) -> f64 {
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

/// The JSON of `benches/reference/torch_ref.py PART` under `py` (`None`
/// when the script fails or torch is missing).
fn reference_part(py: &Path, part: &str) -> Option<serde_json::Value> {
    let out = std::process::Command::new(py).arg("benches/reference/torch_ref.py").arg(part).output().ok()?;
    serde_json::from_slice(&out.stdout).ok()
}

/// A reference figure: the rate of its fastest variant, and that variant.
#[derive(Debug, Clone)]
struct RefFigure {
    rate: f64,
    variant: String,
}

fn ref_figure(v: &serde_json::Value, key: &str) -> Option<RefFigure> {
    Some(RefFigure { rate: v.get(key)?.get("best")?.as_f64()?, variant: v[key]["variant"].as_str().unwrap_or("").to_string() })
}

/// Our figure with the reference's run just before and just after it.
struct Beside {
    stage: String,
    ours: f64,
    unit: &'static str,
    /// Who the reference is ("PyTorch", "d3rlpy").
    peer: &'static str,
    before: RefFigure,
    after: RefFigure,
    /// The ratio the throughput issue asks for, if it names one.
    target: Option<f64>,
}

/// Runs reference `part` (key `key` of its JSON), then `ours`, then the
/// reference again; records the comparison when both runs gave a figure.
fn beside_reference(reference: Option<&Path>, part: &str, key: &str, peer: &'static str, stage: &str, unit: &'static str, target: Option<f64>, out: &mut Vec<Beside>, ours: impl FnOnce() -> f64) -> f64 {
    let before = reference.and_then(|py| reference_part(py, part)).and_then(|v| ref_figure(&v, key));
    let value = ours();
    if let Some(before) = before {
        if let Some(after) = reference.and_then(|py| reference_part(py, part)).and_then(|v| ref_figure(&v, key)) {
            out.push(Beside { stage: stage.to_string(), ours: value, unit, peer, before, after, target });
        }
    }
    value
}

/// The reference rows and the ratio rows of every comparison. The ratio
/// is against the better of the reference's two runs, so a slow spell on a
/// shared machine can only count against us.
fn beside_rows(cpus: usize, beside: Vec<Beside>, rows: &mut Vec<BenchRow>) {
    for b in beside {
        let better = if b.after.rate > b.before.rate { &b.after } else { &b.before };
        let mut r = row(format!("{} {}, {cpus} threads, beside ours", b.peer, b.stage), better.rate, b.unit);
        r.note = format!("fastest way: {}; better of {:.1} just before and {:.1} just after ours", better.variant, b.before.rate, b.after.rate);
        rows.push(r);
        let mut r = row(format!("{} ({cpus} threads) / {}", b.stage, b.peer), b.ours / better.rate, "ratio");
        r.note = match b.target {
            Some(t) => format!("same run; target ≥ {t}"),
            None => "same run".into(),
        };
        rows.push(r);
    }
}

/// The thread pools the rows run on (each stage owns its pool in a run).
struct Pools {
    cpus: usize,
    all: rayon::ThreadPool,
    one: rayon::ThreadPool,
    all_dfdx: rayon::ThreadPool,
    one_dfdx: rayon::ThreadPool,
    one_fast: rayon::ThreadPool,
    all_fast: rayon::ThreadPool,
}

impl Pools {
    fn new() -> Pools {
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


/// The gemm rows and the ceilings (all threads, one thread) they set.
fn gemm_rows(p: &Pools, quick: bool, rows: &mut Vec<BenchRow>) -> (f64, f64) {
    let cpus = p.cpus;
    let (all, one) = (&p.all, &p.one);
    // The ceiling is the faster of the `gemm` crate (dfdx's, AVX2 on
    // stable Rust) and our AVX-512 kernel, on a large multiply.
    let crate_all = all.install(|| nn::matmul_gflops(1024, 1024, 1024, if quick { 3 } else { 10 }));
    let crate_one = one.install(|| nn::matmul_gflops(1024, 1024, 1024, if quick { 2 } else { 5 }));
    rows.push(row(format!("gemm crate 1024³ f32 ({cpus} threads)"), crate_all, "GFLOP/s"));
    rows.push(row("gemm crate 1024³ f32 (1 thread)", crate_one, "GFLOP/s"));
    #[cfg(target_arch = "x86_64")]
    let (ours_all, ours_one) = (
        all.install(|| crate::nn::sgemm::gflops(1024, 1024, 1024, if quick { 3 } else { 10 })),
        one.install(|| crate::nn::sgemm::gflops(1024, 1024, 1024, if quick { 2 } else { 5 })),
    );
    #[cfg(not(target_arch = "x86_64"))]
    let (ours_all, ours_one): (Option<f64>, Option<f64>) = (None, None);
    if let (Some(a), Some(o)) = (ours_all, ours_one) {
        rows.push(row(format!("uada AVX-512 sgemm 1024³ f32 ({cpus} threads)"), a, "GFLOP/s"));
        rows.push(row("uada AVX-512 sgemm 1024³ f32 (1 thread)", o, "GFLOP/s"));
    }
    let ceiling = crate_all.max(ours_all.unwrap_or(0.0));
    let ceiling1 = crate_one.max(ours_one.unwrap_or(0.0));
    let mut r = row(format!("gemm ceiling ({cpus} threads)"), ceiling, "GFLOP/s");
    r.note = "the faster of the two above: the network rows' ceiling".into();
    rows.push(r);
    rows.push(row("gemm ceiling (1 thread)", ceiling1, "GFLOP/s"));

    (ceiling, ceiling1)
}

/// Parquet write and read per codec, D4RL shape; returns the data written.
fn parquet_rows(p: &Pools, quick: bool, scratch: &Path, reference: Option<&Path>, rows: &mut Vec<BenchRow>) -> Transitions {
    let cpus = p.cpus;
    let all_fast = &p.all_fast;
    let n = if quick { 100_000 } else { 1_000_000 };
    let data = synthetic(n, 17, 6, 1);
    let file = scratch.join("bench-d4rl.parquet");
    for codec in [io::Codec::Zstd, io::Codec::Snappy, io::Codec::None] {
        let t = time(1, || io::write_transitions(&file, &data, &DatasetMeta::default(), WriteOptions { codec, ..WriteOptions::default() }));
        let bytes = std::fs::metadata(&file).map(|m| m.len()).unwrap_or(0) as f64;
        let mut w = row(format!("parquet write {codec:?} ({n} rows)"), n as f64 / t, "rows/s");
        w.note = format!("{:.0} MB/s of file", bytes / t / 1e6);
        rows.push(w);
        let t = time(1, || {
            let mut total = 0;
            for b in TransitionReader::open(&file).expect("written above") {
                total += b.expect("valid").len();
            }
            total
        });
        let mut rd = row(format!("parquet read {codec:?} ({n} rows)"), n as f64 / t, "rows/s");
        rd.note = format!("{:.0} MB/s of file", bytes / t / 1e6);
        rows.push(rd);
        // What the source and store stages do: row groups decoded on all
        // cores, appended to originals preallocated from the footer.
        let t = time(1, || {
            let mut all = Transitions::with_capacity(17, 6, n);
            let (spare_tx, spare_rx) = crossbeam_channel::bounded(cpus);
            all_fast.install(|| {
                io::for_each_block_recycling(&file, io::DEFAULT_BATCH_ROWS, cpus, || spare_rx.try_recv().ok(), |b| {
                    all.extend(&b);
                    let _ = spare_tx.try_send(b);
                    Ok(())
                })
            })
            .expect("written above");
            all.len()
        });
        let mut rd = row(format!("parquet read {codec:?} into the store ({cpus} threads)"), n as f64 / t, "rows/s");
        let direct_rate = n as f64 / t;
        rd.note = format!("{:.0} MB/s of file; row groups in parallel, decoded from their pages", bytes / t / 1e6);
        rows.push(rd);
        // The same through the Arrow reader (the path before page decoding).
        let t = time(1, || {
            let mut all = Transitions::with_capacity(17, 6, n);
            all_fast.install(|| {
                io::for_each_block_via_arrow(&file, io::DEFAULT_BATCH_ROWS, cpus, |b| {
                    all.extend(&b);
                    Ok(())
                })
            })
            .expect("written above");
            all.len()
        });
        let mut rd = row(format!("parquet read {codec:?} into the store via Arrow ({cpus} threads)"), n as f64 / t, "rows/s");
        rd.note = format!("page decoding / this: {:.2}", direct_rate / (n as f64 / t));
        rows.push(rd);
        // pyarrow on the same file, into contiguous numpy arrays.
        if let Some(rate) = reference.and_then(|py| {
            let out = std::process::Command::new(py).arg("benches/reference/arrow_read.py").arg(&file).output().ok()?;
            serde_json::from_slice::<serde_json::Value>(&out.stdout).ok()?.get("rows_per_s")?.as_f64()
        }) {
            let mut rd = row(format!("pyarrow read {codec:?} into numpy ({cpus} threads)"), rate, "rows/s");
            rd.note = format!("same file, best of 3; ours (page decoding) / this: {:.2}", direct_rate / rate);
            rows.push(rd);
        }
    }

    data
}

/// Store insert and sample; returns the store for the learner rows.
fn store_rows(quick: bool, data: &Transitions, rows: &mut Vec<BenchRow>) -> ReplayStore {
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

/// Every augmenter on a 256-row batch, 3×256 critics (DESIGN §6 shape).
fn augmenter_rows(p: &Pools, quick: bool, data: &Transitions, ceiling: f64, reference: Option<&Path>, beside: &mut Vec<Beside>, rows: &mut Vec<BenchRow>) -> Result<Normalizer> {
    let (all_fast, all_dfdx) = (&p.all_fast, &p.all_dfdx);
    let adjacent_rows = beside;
    let norm = Normalizer::fit(data);
    let params = Td3BcParams { hidden: vec![256, 256, 256], ..Td3BcParams::default() };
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
        let reps = if quick { 3 } else if t_passes == 100 { 8 } else { 30 };
        let mut measure = || time(reps, || pool.install(|| a.augment(&snap, &batch, &bids)));
        let rate = match label {
            "augment uada T=100" => beside_reference(reference, "uada:100", "uada_t100", "PyTorch", label, "transitions/s", Some(5.0), adjacent_rows, || 256.0 / measure()),
            "augment uada T=10" => beside_reference(reference, "uada:10", "uada_t10", "PyTorch", label, "transitions/s", None, adjacent_rows, || 256.0 / measure()),
            _ => 256.0 / measure(),
        };
        let t = 256.0 / rate;
        let mut r = row(format!("{label} (batch 256, 3×256)"), 256.0 / t, "transitions/s");
        if method == Method::Uada {
            // The T passes of both critics, and the gradient step: critic 1
            // forward and back to its input, and the policy's next actions.
            let work = 2.0 * t_passes as f64 * macs + 2.0 * macs + actor_macs;
            let gf = 2.0 * 256.0 * work / t / 1e9;
            r.gflops = Some(gf);
            r.of_ceiling = Some(gf / ceiling);
        }
        rows.push(r);
    }

    Ok(norm)
}

/// Every learner's updates, one thread as the pipeline runs them (TD3+BC
/// also on dfdx's ops and on all threads), and the PyTorch rows beside ours.
#[allow(clippy::too_many_arguments)]
fn learner_rows(p: &Pools, quick: bool, store: &ReplayStore, norm: &Normalizer, ceilings: (f64, f64), reference: Option<&Path>, beside: Vec<Beside>, rows: &mut Vec<BenchRow>) {
    let cpus = p.cpus;
    let (all_fast, one_fast, one_dfdx) = (&p.all_fast, &p.one_fast, &p.one_dfdx);
    let (ceiling, ceiling1) = ceilings;
    let mut adjacent_rows = beside;
    let batches: Vec<Batch> = (0..8)
        .map(|k| {
            let (s, _) = store.sample(256, &mut MaskRng::new(k), None);
            Batch::from_transitions(&s, norm)
        })
        .collect();
    let lparams = Td3BcParams::default();
    let cm = critic_spec(&lparams, 17, 6).macs_per_row() as f64;
    let am = actor_spec(&lparams, 17, 6, 1.0).macs_per_row() as f64;
    let flops = 256.0 * 2.0 * (2.0 * 3.0 * cm + 2.0 * cm + am + 0.5 * (3.0 * am + 3.0 * cm));
    let mut td3bc_rates = Vec::new();
    let all_threads_label = format!("td3bc update, {cpus} threads (batch 256, 256-256)");
    for (label, pool) in [
        ("td3bc update (batch 256, 256-256)", &one_fast),
        ("td3bc update on dfdx ops (batch 256, 256-256)", &one_dfdx),
        (all_threads_label.as_str(), &all_fast),
    ] {
        let mut learner = Td3Bc::new(lparams.clone(), 17, 6, 1.0, 0);
        pool.install(|| learner.update(&batches[0]));
        let pairs = if quick { 10 } else { 100 };
        let mut k = 0;
        let mut measure = || {
            // Blocks of two updates: the policy and targets move every second one.
            time_blocks(pairs, 2, || {
                k += 1;
                pool.install(|| learner.update(&batches[k % batches.len()]))
            })
        };
        let t = if std::ptr::eq(pool, &all_fast) {
            1.0 / beside_reference(reference, "td3bc", "td3bc", "PyTorch", "td3bc update", "updates/s", Some(2.0), &mut adjacent_rows, || 1.0 / measure())
        } else {
            measure()
        };
        let mut r = row(label, 1.0 / t, "updates/s");
        r.gflops = Some(flops / t / 1e9);
        if std::ptr::eq(pool, &all_fast) {
            r.of_ceiling = Some(flops / t / 1e9 / ceiling);
            r.note = format!("of the {cpus}-thread ceiling");
        } else {
            r.of_ceiling = Some(flops / t / 1e9 / ceiling1);
            r.note = "of the 1-thread ceiling".into();
        }
        td3bc_rates.push(1.0 / t);
        rows.push(r);
    }
    let mut r = row("td3bc fast path / dfdx ops, 1 thread", td3bc_rates[0] / td3bc_rates[1], "ratio");
    r.note = "same run".into();
    rows.push(r);
    // The other learners with their papers' network sizes, on one thread
    // as the pipeline runs them and on all threads beside PyTorch. BEAR is
    // timed past its warm-up (its actor loss then includes Q), as the
    // reference is.
    for algo in ["cql", "bcq", "bear"] {
        let text = if algo == "bear" { format!("algo = \"{algo}\"\nwarmup_steps = 0") } else { format!("algo = \"{algo}\"") };
        let lc: crate::learner::Config = toml::from_str(&text).expect("defaults");
        let (_, _, hidden) = lc.resolved_shared();
        let what = match algo {
            "cql" => "critics see 31 rows per transition (10 random, 10 π(s), 10 π(s') actions)".to_string(),
            _ => format!("VAE {:?}, 10 sampled actions per state", lc.vae_hidden),
        };
        for pool in [&one_fast, &all_fast] {
            let mut agent = crate::learner::Agent::new(&lc, 17, 6, 1.0, 0);
            pool.install(|| agent.update(&batches[0]));
            let pairs = if quick { 2 } else if algo == "cql" { 6 } else { 10 };
            let mut k = 0;
            let mut measure = || {
                time_blocks(pairs, 2, || {
                    k += 1;
                    pool.install(|| agent.update(&batches[k % batches.len()]))
                })
            };
            let all = std::ptr::eq(pool, &all_fast);
            let rate = if all {
                beside_reference(reference, algo, algo, "PyTorch", &format!("{algo} update"), "updates/s", Some(1.5), &mut adjacent_rows, || 1.0 / measure())
            } else {
                1.0 / measure()
            };
            let threads = if all { format!(", {cpus} threads") } else { String::new() };
            let mut r = row(format!("{algo} update{threads} (batch 256, {hidden:?})"), rate, "updates/s");
            r.note = what.clone();
            rows.push(r);
        }
    }
    // d3rlpy, what users pick instead: its own updates beside our
    // all-thread rows (measured again, right between its two runs).
    for (algo, target) in [("td3bc", Some(5.0)), ("cql", None)] {
        let lc: crate::learner::Config = toml::from_str(&format!("algo = \"{algo}\"")).expect("defaults");
        let mut agent = crate::learner::Agent::new(&lc, 17, 6, 1.0, 0);
        all_fast.install(|| agent.update(&batches[0]));
        let pairs = if quick { 2 } else if algo == "cql" { 6 } else { 100 };
        let mut k = 0;
        let key = format!("d3rlpy_{algo}");
        beside_reference(reference, "d3rlpy", &key, "d3rlpy", &format!("{algo} update"), "updates/s", target, &mut adjacent_rows, || {
            1.0 / time_blocks(pairs, 2, || {
                k += 1;
                all_fast.install(|| agent.update(&batches[k % batches.len()]))
            })
        });
    }
    beside_rows(cpus, adjacent_rows, rows);
}

/// The whole pipeline on the shipped dataset, augmentation off then on.
fn pipeline_rows(quick: bool, scratch: &Path, dataset: &Path, rows: &mut Vec<BenchRow>) -> Result<()> {
    let mut rates = Vec::new();
    // The every-batch schedule waits for T = 100 passes over every learner
    // batch, so it runs fewer steps.
    for (method, schedule, steps) in [("none", "async", if quick { 300 } else { 2000 }), ("uada", "async", if quick { 300 } else { 2000 }), ("uada", "every_batch", if quick { 20 } else { 100 })] {
        let text = format!(
            "name = \"bench-{method}-{schedule}\"\n[dataset]\npath = \"{}\"\n[augment]\nmethod = \"{method}\"\nschedule = \"{schedule}\"\n[learner]\nsteps = {steps}\n[eval]\nevery = 0\nepisodes = 5\n",
            dataset.display(),
        );
        let cfg = PipelineConfig::from_toml(&text, Path::new("bench.toml"))?;
        // the `uada augment` rows read the async run's checkpoint from `pipeline-uada`
        let dir = if schedule == "async" { format!("pipeline-{method}") } else { format!("pipeline-{method}-{schedule}") };
        let s = pipeline::run(&cfg, &RunOptions { out: Some(scratch.join(dir)), ..RunOptions::default() })?;
        let label = if method == "none" { "pipeline learner, augmentation none".to_string() } else { format!("pipeline learner, augmentation uada, schedule {schedule}") };
        let mut r = row(label, s.updates_per_s, "steps/s");
        r.note = format!(
            "{:.1} augmented records per learner step ({:.0}/s); learner waited {:.2}% on its batches, {:.1}% on augmentation",
            s.augmented_per_step,
            s.augmented_per_s,
            100.0 * s.learner_wait_fraction,
            100.0 * s.augment_wait_fraction
        );
        rates.push(s.updates_per_s);
        rows.push(r);
    }
    let mut r = row("pipeline learner rate, uada async / off", rates[1] / rates[0], "ratio");
    r.note = "same run".into();
    rows.push(r);
    let mut r = row("pipeline learner rate, uada every_batch / off", rates[2] / rates[0], "ratio");
    r.note = "same run; every-batch T = 100 costs two target critics' passes over 25,600 rows per step".into();
    rows.push(r);

    Ok(())
}

/// `uada augment` as a whole process (read, augment, write) against the
/// same augmenter on the same checkpoint with the rows already in memory.
fn offline_rows(p: &Pools, quick: bool, scratch: &Path, dataset: &Path, rows: &mut Vec<BenchRow>) -> Result<()> {
    let all_fast = &p.all_fast;
    // `uada augment` whole process (read, augment, write) against the same
    // augmenter on the same checkpoint with the rows already in memory.
    let ckpt = scratch.join("pipeline-uada").join("checkpoint.safetensors");
    let rows_file = if quick { 2_000 } else { 1_000_000 };
    let input = scratch.join(format!("augment-input-{rows_file}.parquet"));
    {
        // The dataset's first rows; a million rows are collected afresh only
        // for Pendulum (fast to simulate here). Another task's file (the
        // checkpoint has its dimensions) is taken whole if it is smaller.
        let (full, meta) = io::read_transitions(dataset)?;
        let (t, meta) = if rows_file <= full.len() || meta.env != "Pendulum-v1" {
            let take = rows_file.min(full.len());
            let mut part = Transitions::with_capacity(full.obs_dim, full.act_dim, take);
            for i in 0..take {
                part.push_from(&full, i);
            }
            (part, meta)
        } else {
            crate::tools::collect::collect("Pendulum-v1", crate::tools::collect::Behavior::Medium, rows_file, 6)?
        };
        io::write_transitions(&input, &t, &meta, WriteOptions::default())?;
    }
    let opts = crate::tools::offline::OfflineOptions::default();
    // The in-memory rate is measured before and after the whole-process
    // run and averaged: over a run of minutes the machine's speed drifts.
    let in_memory_rate = |limit: usize| -> Result<(usize, f64)> {
        let (agent, norm, ck) = crate::learner::Agent::load(&ckpt)?;
        let snap = agent.snapshot(ck.meta_parse("learner_steps").unwrap_or(0), norm);
        let mut a = Augmenter::new(opts.params.clone(), opts.seed)?;
        let reader = TransitionReader::open_with_batch_rows(&input, opts.block_rows)?;
        let mut blocks = Vec::new();
        let mut have = 0usize;
        for b in reader {
            let b = b?;
            have += b.len();
            blocks.push(b);
            if have >= limit {
                break;
            }
        }
        let t0 = Instant::now();
        let mut done = 0usize;
        for b in &blocks {
            let ids: Vec<u64> = (done as u64..(done + b.len()) as u64).collect();
            std::hint::black_box(all_fast.install(|| a.augment(&snap, b, &ids)));
            done += b.len();
        }
        Ok((done, done as f64 / t0.elapsed().as_secs_f64()))
    };
    let limit = if quick { 2_000 } else { 60_000 };
    let (_, before) = in_memory_rate(limit)?;
    let rep = crate::tools::offline::augment_file(&ckpt, &input, &scratch.join("augment-output.parquet"), &opts)?;
    let mut r = row(format!("uada augment (whole process, {} rows, T=100)", rep.rows_in), rep.transitions_per_s, "transitions/s");
    r.note = format!("{} critics as trained by the pipeline row", dataset.display());
    rows.push(r);
    {
        let (done, after) = in_memory_rate(limit)?;
        let in_memory = 0.5 * (before + after);
        let mut r = row(format!("augmenter in memory, same checkpoint ({done} rows, T=100)"), in_memory, "transitions/s");
        r.note = format!("no reading or writing; mean of {before:.0} before and {after:.0} after the whole-process run");
        rows.push(r);
        let mut r = row("uada augment whole process / augmenter in memory", rep.transitions_per_s / in_memory, "ratio");
        r.note = "same run; target ≥ 0.9".into();
        rows.push(r);
    }

    Ok(())
}

/// Runs the whole table. `scratch` holds temporary files. With `uada_exe`
/// (the `uada` binary), the peak-memory row runs a pipeline in a child
/// process, so its peak RSS is the run's alone.
///
/// The Gymnasium bridge rows run when `gym` names a Python with
/// `gymnasium[mujoco]` and an environment id (Hopper-v5 by default).
pub fn run_all(quick: bool, scratch: &Path, dataset: &Path, uada_exe: Option<&Path>, reference: Option<&Path>, gym: Option<(&str, &str)>) -> Result<Vec<BenchRow>> {
    std::fs::create_dir_all(scratch).map_err(|e| crate::Error::io(scratch, e))?;
    let pools = Pools::new();
    let mut rows = Vec::new();
    let ceilings = gemm_rows(&pools, quick, &mut rows);
    let data = parquet_rows(&pools, quick, scratch, reference, &mut rows);
    let store = store_rows(quick, &data, &mut rows);
    let mut beside = Vec::new();
    let norm = augmenter_rows(&pools, quick, &data, ceilings.0, reference, &mut beside, &mut rows)?;
    learner_rows(&pools, quick, &store, &norm, ceilings, reference, beside, &mut rows);
    pipeline_rows(quick, scratch, dataset, &mut rows)?;
    offline_rows(&pools, quick, scratch, dataset, &mut rows)?;
    if let Some(exe) = uada_exe {
        rows.push(peak_memory_row(exe, scratch, if quick { 50_000 } else { 1_000_000 })?);
    }
    if let Some((python, id)) = gym {
        crate::tools::bridge_bench::bridge_rows(quick, python, id, &mut rows)?;
    }
    Ok(rows)
}

/// Peak RSS of a whole `uada run` over an `n`-row Pendulum dataset with
/// `augmented_capacity = n`, against the bytes of the stored columns. The
/// run uses the Gaussian augmenter with large batches so the augmented region
/// fills (and turns over) within a short run; memory depends on the region's
/// size, not on the method.
fn peak_memory_row(exe: &Path, scratch: &Path, n: usize) -> Result<BenchRow> {
    let data = scratch.join(format!("memory-{n}.parquet"));
    if !data.exists() {
        let (t, meta) = crate::tools::collect::collect("Pendulum-v1", crate::tools::collect::Behavior::Medium, n, 5)?;
        io::write_transitions(&data, &t, &meta, WriteOptions::default())?;
    }
    let steps = (3 * n).div_ceil(8192).max(10);
    let cfg = format!(
        "name = \"bench-memory\"\n[dataset]\npath = \"{}\"\n[store]\naugmented_capacity = {n}\n[augment]\nmethod = \"gaussian\"\nbatch_size = 8192\n[learner]\nsteps = {steps}\nhidden = [64, 64]\nsnapshot_every = 1\n[eval]\nevery = 0\nepisodes = 2\n[output]\nwrite_augmented = false\n",
        data.display()
    );
    let cfg_path = scratch.join("memory.toml");
    std::fs::write(&cfg_path, cfg).map_err(|e| crate::Error::io(&cfg_path, e))?;
    let out = scratch.join("memory-run");
    let status = std::process::Command::new(exe)
        .args(["run", &cfg_path.display().to_string(), "--out", &out.display().to_string(), "--quiet"])
        .stdout(std::process::Stdio::null())
        .status()
        .map_err(|e| crate::Error::io(exe, e))?;
    if !status.success() {
        return Err(crate::Error::Other(format!("the memory run failed ({status})")));
    }
    let summary_path = out.join("summary.json");
    let text = std::fs::read(&summary_path).map_err(|e| crate::Error::io(&summary_path, e))?;
    let s: crate::pipeline::RunSummary = serde_json::from_slice(&text).map_err(|e| crate::Error::Other(e.to_string()))?;
    let (peak, cols) = (s.peak_rss_bytes.unwrap_or(0) as f64, s.store_column_bytes.unwrap_or(1) as f64);
    let mut r = row(format!("peak RSS / stored column bytes ({n} rows, capacity {n})"), peak / cols, "ratio");
    r.note = format!(
        "peak {:.0} MiB, columns {:.0} MiB, {} augmented held of {} made",
        peak / 1048576.0,
        cols / 1048576.0,
        s.augmented_held,
        s.augmented_total
    );
    Ok(r)
}

/// The CPU model (`/proc/cpuinfo`'s `model name`) and the matrix kernel
/// this process runs, printed at the top of the table: the figures depend
/// on both, and the machines here change CPU vendor from day to day.
pub fn machine() -> (String, String) {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string());
    #[cfg(target_arch = "x86_64")]
    let kernel = if nn::sgemm::available() {
        let t = nn::sgemm::tuning();
        let measured: Vec<String> = nn::sgemm::MR_CANDIDATES
            .iter()
            .zip(t.measured)
            .filter(|(_, g)| *g > 0.0)
            .map(|(mr, g)| format!("{mr}: {g:.0}"))
            .collect();
        let how = if measured.is_empty() {
            "set by UADA_SGEMM_MR".to_string()
        } else {
            format!("fastest at start-up, 1-thread GFLOP/s by height {}", measured.join(", "))
        };
        format!("AVX-512 sgemm (ours), {}×{} tiles ({how})", t.mr, nn::sgemm::NR)
    } else {
        "gemm crate (no AVX-512)".to_string()
    };
    #[cfg(not(target_arch = "x86_64"))]
    let kernel = "gemm crate".to_string();
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    (format!("{cpu} ({cores} cores)"), kernel)
}

/// The table as text.
pub fn to_text(rows: &[BenchRow]) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let (cpu, kernel) = machine();
    let _ = writeln!(s, "CPU: {cpu}; matrix kernel: {kernel}");
    let _ = writeln!(s, "{:<52} {:>14} {:<14} {:>9} {:>8}  note", "stage", "value", "unit", "GFLOP/s", "ceiling");
    for r in rows {
        let g = r.gflops.map(|g| format!("{g:.1}")).unwrap_or_default();
        let c = r.of_ceiling.map(|c| format!("{:.0}%", 100.0 * c)).unwrap_or_default();
        let v = if r.value >= 100.0 { format!("{:.0}", r.value) } else { format!("{:.3}", r.value) };
        let _ = writeln!(s, "{:<52} {:>14} {:<14} {:>9} {:>8}  {}", r.stage, v, r.unit, g, c, r.note);
    }
    s
}
