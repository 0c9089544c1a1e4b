//! `uada augment` as a whole process against the augmenter in memory.

use std::path::Path;
use std::time::Instant;

use super::row::{row, BenchRow, Pools};
use crate::augment::Augmenter;
use crate::data::io::{self, TransitionReader, WriteOptions};
use crate::data::schema::Transitions;
use crate::error::Result;

/// `uada augment` as a whole process (read, augment, write) against the
/// same augmenter on the same checkpoint with the rows already in memory.
pub(super) fn offline_rows(p: &Pools, quick: bool, scratch: &Path, dataset: &Path, rows: &mut Vec<BenchRow>) -> Result<()> {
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
