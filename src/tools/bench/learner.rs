//! Every learner's update rows, beside the references.

use super::gemm::Limits;
use super::reference::{beside_rows, Compare, Peers};
use super::row::{blocks_for, row, time_blocks, BenchRow, Pools};
use crate::learner::td3bc::{actor_spec, critic_spec};
use crate::learner::{Algo, Learner, Td3Bc, Td3BcParams};
use crate::nn::MaskRng;
use crate::replay::{Batch, Normalizer, ReplayStore};

/// HalfCheetah's widths, the shapes every learner row is timed at (the
/// bench's store holds transitions of these widths).
const OBS_DIM: usize = 17;
const ACT_DIM: usize = 6;

pub(super) fn learner_rows(
    p: &Pools,
    quick: bool,
    store: &ReplayStore,
    norm: &Normalizer,
    limits: Limits,
    mut peers: Peers<'_>,
    rows: &mut Vec<BenchRow>,
) {
    let batches: Vec<Batch> = (0..8)
        .map(|k| {
            let (s, _) = store.sample(256, &mut MaskRng::new(k), None);
            Batch::from_transitions(&s, norm)
        })
        .collect();
    // ReBRAC's batches: 1024 rows, with the dataset's next actions.
    let mut with_next = store.clone();
    with_next.track_next_actions();
    let big: Vec<Batch> = (0..4)
        .map(|k| {
            let (s, ids) = with_next.sample(1024, &mut MaskRng::new(100 + k), None);
            let mut b = Batch::from_transitions(&s, norm);
            with_next.next_actions_into(&ids, &mut b.next_action);
            b
        })
        .collect();
    td3bc_rows(p, quick, &batches, limits, &mut peers, rows);
    other_rows(p, quick, &batches, &big, limits, &mut peers, rows);
    d3rlpy_rows(p, quick, &batches, &big, &mut peers);
    beside_rows(peers.done, rows);
}

/// TD3+BC on one thread (fast path and dfdx's ops) and on all threads
/// beside PyTorch, with GFLOP/s against the same-run ceilings.
fn td3bc_rows(p: &Pools, quick: bool, batches: &[Batch], limits: Limits, peers: &mut Peers<'_>, rows: &mut Vec<BenchRow>) {
    let cpus = p.cpus;
    let (all_fast, one_fast, one_dfdx) = (&p.all_fast, &p.one_fast, &p.one_dfdx);
    let lparams = Td3BcParams::default();
    let cm = critic_spec(&lparams, OBS_DIM, ACT_DIM).macs_per_row() as f64;
    let am = actor_spec(&lparams, OBS_DIM, ACT_DIM, 1.0).macs_per_row() as f64;
    let flops = 256.0 * 2.0 * (2.0 * 3.0 * cm + 2.0 * cm + am + 0.5 * (3.0 * am + 3.0 * cm));
    let mut td3bc_rates = Vec::new();
    let all_threads_label = format!("td3bc update, {cpus} threads (batch 256, 256-256)");
    // all threads first: the 1-thread peers time the variant fastest there
    for (label, pool) in [
        (all_threads_label.as_str(), all_fast),
        ("td3bc update (batch 256, 256-256)", one_fast),
        ("td3bc update on dfdx ops (batch 256, 256-256)", one_dfdx),
    ] {
        let mut learner = Td3Bc::new(lparams.clone(), OBS_DIM, ACT_DIM, 1.0, 0);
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
        let c = Compare {
            part: "td3bc",
            key: "td3bc",
            peer: "PyTorch",
            stage: "td3bc update",
            unit: "updates/s",
            target: Some(2.0),
            jax: true,
            best_target: Some(1.5),
        };
        let t = if std::ptr::eq(pool, all_fast) {
            1.0 / peers.beside(c, || 1.0 / measure())
        } else if std::ptr::eq(pool, one_fast) {
            1.0 / peers.beside_one_thread(c, || 1.0 / measure())
        } else {
            measure()
        };
        let mut r = row(label, 1.0 / t, "updates/s");
        r.gflops = Some(flops / t / 1e9);
        let all = std::ptr::eq(pool, all_fast);
        let (c, peak) = limits.shares(flops / t / 1e9, all);
        (r.of_ceiling, r.of_peak) = (Some(c), peak);
        r.note = if all { format!("of the {cpus}-thread ceiling and peak") } else { "of the 1-thread ceiling and peak".into() };
        td3bc_rates.push(1.0 / t);
        rows.push(r);
    }
    let mut r = row("td3bc fast path / dfdx ops, 1 thread", td3bc_rates[1] / td3bc_rates[2], "ratio");
    r.note = "same run".into();
    rows.push(r);
    let mut r = row(format!("td3bc update, {cpus} threads / 1 thread"), td3bc_rates[0] / td3bc_rates[1], "ratio");
    r.note = "same run: what the second core buys".into();
    rows.push(r);
}

/// A learner built as the bench times it: its defaults (its paper's
/// sizes) and its [`crate::learner::BenchSpec::keys`].
fn bench_config(algo: Algo) -> crate::learner::Config {
    let text = format!("algo = \"{}\"\n{}", algo.name(), crate::learner::kind(algo).bench().keys);
    toml::from_str(&text).expect("a learner's bench keys parse")
}

/// Every registered learner but TD3+BC (whose rows are above) with its
/// paper's network sizes, on one thread as the pipeline runs them and on
/// all threads beside PyTorch (and JAX where jax_ref.py has it).
fn other_rows(p: &Pools, quick: bool, small: &[Batch], big: &[Batch], limits: Limits, peers: &mut Peers<'_>, rows: &mut Vec<BenchRow>) {
    let cpus = p.cpus;
    let (all_fast, one_fast) = (&p.all_fast, &p.one_fast);
    for &algo in Algo::ALL.iter().filter(|a| **a != Algo::Td3bc) {
        let kind = crate::learner::kind(algo);
        let batches = if kind.needs_next_action() { big } else { small };
        let lc = bench_config(algo);
        let (_, _, hidden) = lc.resolved_shared();
        let name = algo.name();
        let mut rates = Vec::new();
        // all threads first: the 1-thread peers time the variant fastest there
        for pool in [all_fast, one_fast] {
            let mut agent = crate::learner::Agent::new(&lc, OBS_DIM, ACT_DIM, 1.0, 0);
            pool.install(|| agent.update(&batches[0]));
            // an update's multiply-adds, counted over two (a delayed actor
            // moves every second one)
            let m0 = crate::nn::macs_done();
            pool.install(|| {
                agent.update(&batches[1]);
                agent.update(&batches[2 % batches.len()]);
            });
            let macs = (crate::nn::macs_done() - m0) as f64 / 2.0;
            let mut k = 0;
            // blocks of two updates filling about 2 s (0.3 s quick)
            let (secs, least) = if quick { (0.3, 2) } else { (2.0, 6) };
            let pairs = blocks_for(secs, (least, 400), 2, || {
                k += 1;
                pool.install(|| agent.update(&batches[k % batches.len()]))
            });
            let mut measure = || {
                time_blocks(pairs, 2, || {
                    k += 1;
                    pool.install(|| agent.update(&batches[k % batches.len()]))
                })
            };
            let all = std::ptr::eq(pool, all_fast);
            let stage = format!("{name} update");
            let c = Compare {
                part: name,
                key: name,
                peer: "PyTorch",
                stage: &stage,
                unit: "updates/s",
                target: Some(1.5),
                jax: kind.bench().jax,
                best_target: Some(1.5),
            };
            let rate = if all { peers.beside(c, || 1.0 / measure()) } else { peers.beside_one_thread(c, || 1.0 / measure()) };
            let threads = if all { format!(", {cpus} threads") } else { String::new() };
            let mut r = row(format!("{name} update{threads} (batch {}, {hidden:?})", lc.batch()), rate, "updates/s");
            let gflops = 2.0 * macs * rate / 1e9;
            r.gflops = Some(gflops);
            let (c, peak) = limits.shares(gflops, all);
            (r.of_ceiling, r.of_peak) = (Some(c), peak);
            r.note = format!("{}; {:.2} GFLOP an update (its matrix multiplies, counted)", kind.bench().note, 2.0 * macs / 1e9);
            rows.push(r);
            rates.push(rate);
        }
        let mut r = row(format!("{name} update, {cpus} threads / 1 thread"), rates[0] / rates[1], "ratio");
        r.note = "same run: what the second core buys".into();
        rows.push(r);
    }
}

/// d3rlpy, what users pick instead: its own updates beside our all-thread
/// rows (measured again, right between its two runs).
fn d3rlpy_rows(p: &Pools, quick: bool, small: &[Batch], big: &[Batch], peers: &mut Peers<'_>) {
    let all_fast = &p.all_fast;
    for &learner in Algo::ALL.iter().filter(|a| crate::learner::kind(**a).bench().d3rlpy) {
        let kind = crate::learner::kind(learner);
        let batches = if kind.needs_next_action() { big } else { small };
        // TD3+BC, the paper's learner, carries the target against d3rlpy
        let target = (learner == Algo::Td3bc).then_some(5.0);
        let algo = learner.name();
        let lc = bench_config(learner);
        let mut agent = crate::learner::Agent::new(&lc, OBS_DIM, ACT_DIM, 1.0, 0);
        all_fast.install(|| agent.update(&batches[0]));
        let mut k = 0;
        let (secs, least) = if quick { (0.3, 2) } else { (2.0, 6) };
        let pairs = blocks_for(secs, (least, 400), 2, || {
            k += 1;
            all_fast.install(|| agent.update(&batches[k % batches.len()]))
        });
        let (part, key) = (format!("d3rlpy:{algo}"), format!("d3rlpy_{algo}"));
        let stage = format!("{algo} update");
        let c = Compare { part: &part, key: &key, peer: "d3rlpy", stage: &stage, unit: "updates/s", target, jax: false, best_target: None };
        peers.beside(c, || {
            1.0 / time_blocks(pairs, 2, || {
                k += 1;
                all_fast.install(|| agent.update(&batches[k % batches.len()]))
            })
        });
    }
}
