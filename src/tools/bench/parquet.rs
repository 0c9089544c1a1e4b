//! Parquet write and read rows, per codec.

use std::path::Path;

use super::reference;
use super::row::{row, synthetic, time, BenchRow, Pools};
use crate::data::io::{self, TransitionReader, WriteOptions};
use crate::data::schema::{DatasetMeta, Transitions};

/// The synthetic D4RL-shaped transitions (obs 17, act 6) the Parquet,
/// store, augmenter and learner rows run on.
pub(super) fn bench_data(quick: bool) -> Transitions {
    synthetic(if quick { 100_000 } else { 1_000_000 }, 17, 6, 1)
}

/// Parquet write and read per codec, D4RL shape; returns the data written.
pub(super) fn parquet_rows(p: &Pools, quick: bool, scratch: &Path, reference: Option<&Path>, rows: &mut Vec<BenchRow>) -> Transitions {
    let cpus = p.cpus;
    let all_fast = &p.all_fast;
    let data = bench_data(quick);
    let n = data.len();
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
            all_fast
                .install(|| {
                    io::for_each_block_recycling(
                        &file,
                        io::DEFAULT_BATCH_ROWS,
                        cpus,
                        || spare_rx.try_recv().ok(),
                        |b| {
                            all.extend(&b);
                            let _ = spare_tx.try_send(b);
                            Ok(())
                        },
                    )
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
            all_fast
                .install(|| {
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
        if let Some(rate) = reference.and_then(|py| reference::pyarrow_read_rate(py, &file)) {
            let mut rd = row(format!("pyarrow read {codec:?} into numpy ({cpus} threads)"), rate, "rows/s");
            rd.note = format!("same file, best of 3; ours (page decoding) / this: {:.2}", direct_rate / rate);
            rows.push(rd);
        }
    }

    data
}
