//! The transition table: round trips, foreign layouts and every kind of bad input.

use std::sync::Arc;

use arrow::array::{
    ArrayRef, BooleanArray, Float32Array, Float64Array, Int64Array, ListArray, RecordBatch, StringArray, UInt32Array, UInt64Array,
};
use arrow::datatypes::{DataType, Field, Float64Type, Schema};
use parquet::arrow::ArrowWriter;
use uada::data::io::{self, TransitionReader, TransitionWriter, WriteOptions};
use uada::data::schema::{self, Origin, Transitions};
use uada::Error;

use crate::support::*;

#[test]
fn round_trip_keeps_every_value_and_metadata() {
    let dir = temp_dir("data_round_trip");
    let (t, m) = small_dataset(1500);
    let path = dir.join("d.parquet");
    io::write_transitions(&path, &t, &m, WriteOptions { row_group_rows: 400, ..Default::default() }).unwrap();
    let (back, meta) = io::read_transitions(&path).unwrap();
    assert_eq!(back, t);
    assert_eq!(meta, m);
    assert_eq!(meta.env, "Pendulum-v1");
    assert!(meta.ref_min_score.unwrap() < meta.ref_max_score.unwrap());
}

#[test]
fn reader_streams_batch_by_batch() {
    let dir = temp_dir("data_stream");
    let path = write_small(&dir, "d.parquet", 1000, 300);
    let reader = TransitionReader::open_with_batch_rows(&path, 128).unwrap();
    assert_eq!(reader.total_rows(), 1000);
    let sizes: Vec<usize> = reader.map(|b| b.unwrap().len()).collect();
    assert!(sizes.len() >= 8, "expected many blocks, got {sizes:?}");
    assert!(sizes.iter().all(|&s| s <= 128));
    assert_eq!(sizes.iter().sum::<usize>(), 1000);
}

#[test]
fn parallel_row_group_reading_equals_the_sequential_reader() {
    let dir = temp_dir("data_parallel");
    let (mut t, m) = small_dataset(2300);
    let path = dir.join("d.parquet");
    io::write_transitions(&path, &t, &m, WriteOptions { row_group_rows: 300, ..Default::default() }).unwrap();
    assert_eq!(TransitionReader::row_group_rows(&path).unwrap().len(), 8);
    let (seq, _) = io::read_transitions(&path).unwrap();
    for threads in [1, 2, 3] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let mut all = Transitions::new(3, 1);
        pool.install(|| {
            io::for_each_block_parallel(&path, 128, threads, |b| {
                all.extend(&b);
                Ok(())
            })
        })
        .unwrap();
        assert_eq!(all, seq, "{threads} threads");
        assert_eq!(all.parent, (0..2300).collect::<Vec<u64>>(), "row ids are file rows");
    }
    // an error in a later row group names the absolute row
    t.obs[1742 * 3 + 1] = f32::INFINITY;
    let bad = dir.join("bad.parquet");
    io::write_transitions(&bad, &t, &m, WriteOptions { row_group_rows: 300, ..Default::default() }).unwrap();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    let mut seen = 0;
    let err = pool
        .install(|| {
            io::for_each_block_parallel(&bad, 128, 2, |b| {
                seen += b.len();
                Ok(())
            })
        })
        .unwrap_err()
        .to_string();
    assert!(err.contains("row 1742") && err.contains("`obs`"), "{err}");
    assert!(seen <= 1742, "blocks after the bad row were handed on ({seen} rows)");
}

/// Row groups decoded straight from their pages (`uada::data::pages`) equal the
/// Arrow reader's rows: the shipped datasets (written before float columns
/// went PLAIN, so their first pages are dictionary-encoded), each codec,
/// and blocks recycled from row groups of other sizes.
#[test]
fn direct_page_decoding_equals_the_arrow_reader() {
    let read_direct = |path: &std::path::Path, recycle: bool| {
        let (tx, rx) = crossbeam_channel::bounded::<Transitions>(2);
        let mut all: Option<Transitions> = None;
        io::for_each_block_recycling(
            path,
            1 << 20,
            2,
            || if recycle { rx.try_recv().ok() } else { None },
            |b| {
                match &mut all {
                    None => all = Some(b.clone()),
                    Some(a) => a.extend(&b),
                }
                let _ = tx.try_send(b);
                Ok(())
            },
        )
        .unwrap();
        all.unwrap()
    };
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data");
    for name in ["pendulum-medium-v0.parquet", "mountaincar-medium-v0.parquet"] {
        let path = root.join(name);
        let (arrow, _) = io::read_transitions(&path).unwrap();
        assert_eq!(read_direct(&path, true), arrow, "{name}");
    }
    let dir = temp_dir("data_direct_pages");
    let (t, m) = small_dataset(5000);
    for (codec, groups) in [(io::Codec::Zstd, 700), (io::Codec::Snappy, 1300), (io::Codec::None, 333)] {
        let path = dir.join(format!("{codec:?}.parquet"));
        io::write_transitions(&path, &t, &m, WriteOptions { codec, row_group_rows: groups, ..Default::default() }).unwrap();
        let (arrow, _) = io::read_transitions(&path).unwrap();
        assert_eq!(arrow, t);
        assert_eq!(read_direct(&path, false), t, "{codec:?}");
        // the last row group is shorter: recycled blocks shrink and grow
        assert_eq!(read_direct(&path, true), t, "{codec:?}, recycled blocks");
    }
}

#[test]
fn provenance_columns_round_trip() {
    let dir = temp_dir("data_provenance");
    let (mut t, m) = small_dataset(50);
    for i in 0..t.len() {
        t.origin[i] = Origin::ALL[i % 4];
        t.parent[i] = 1000 + i as u64;
        t.uncertainty[i] = i as f32 * 0.5;
        t.epsilon[i] = 1.0 / (1.0 + i as f32);
        t.generation[i] = (i % 3) as u32;
        t.critic_version[i] = 7;
    }
    let path = dir.join("p.parquet");
    io::write_transitions(&path, &t, &m, WriteOptions { provenance: true, ..Default::default() }).unwrap();
    let (back, _) = io::read_transitions(&path).unwrap();
    assert_eq!(back, t);
}

/// A file laid out as pandas/pyarrow would write it without our writer:
/// variable-length lists of f64, Int64 episode ids, no metadata.
#[test]
fn reads_list_of_float64_layout_written_by_others() {
    let dir = temp_dir("data_foreign");
    let n = 5;
    let list = |rows: Vec<Vec<f64>>| -> ArrayRef {
        Arc::new(ListArray::from_iter_primitive::<Float64Type, _, _>(
            rows.into_iter().map(|r| Some(r.into_iter().map(Some).collect::<Vec<_>>())),
        ))
    };
    let obs: Vec<Vec<f64>> = (0..n).map(|i| vec![i as f64, 0.5, -1.0]).collect();
    let next: Vec<Vec<f64>> = (0..n).map(|i| vec![i as f64 + 1.0, 0.25, 2.0]).collect();
    let act: Vec<Vec<f64>> = (0..n).map(|i| vec![0.1 * i as f64]).collect();
    let cols: Vec<(&str, ArrayRef)> = vec![
        ("obs", list(obs)),
        ("action", list(act)),
        ("reward", Arc::new(Float64Array::from(vec![1.0, 2.0, 3.0, 4.0, 5.0]))),
        ("next_obs", list(next)),
        ("terminal", Arc::new(BooleanArray::from(vec![false, false, false, false, true]))),
        ("timeout", Arc::new(BooleanArray::from(vec![false; 5]))),
        ("episode", Arc::new(Int64Array::from(vec![0i64; 5]))),
        ("step", Arc::new(Int64Array::from(vec![0i64, 1, 2, 3, 4]))),
    ];
    let batch = RecordBatch::try_from_iter(cols).unwrap();
    let path = dir.join("foreign.parquet");
    let mut w = ArrowWriter::try_new(std::fs::File::create(&path).unwrap(), batch.schema(), None).unwrap();
    w.write(&batch).unwrap();
    w.close().unwrap();
    let (t, meta) = io::read_transitions(&path).unwrap();
    assert_eq!((t.obs_dim, t.act_dim, t.len()), (3, 1, 5));
    assert_eq!(t.obs_row(2), &[2.0, 0.5, -1.0]);
    assert_eq!(t.next_obs_row(4), &[5.0, 0.25, 2.0]);
    assert_eq!(t.reward, vec![1.0, 2.0, 3.0, 4.0, 5.0]);
    assert_eq!(t.step, vec![0, 1, 2, 3, 4]);
    assert!(t.terminal[4]);
    assert_eq!(meta.env, "");
}

/// Writes `batch` with a plain ArrowWriter (bypassing our validation).
fn write_raw(path: &std::path::Path, batch: &RecordBatch) {
    let mut w = ArrowWriter::try_new(std::fs::File::create(path).unwrap(), batch.schema(), None).unwrap();
    w.write(batch).unwrap();
    w.close().unwrap();
}

/// Our own record batch for a small dataset, to be tampered with.
fn good_batch(rows: usize) -> RecordBatch {
    let (t, _) = small_dataset(rows);
    io::to_record_batch(&t, &schema::transition_schema_ref(3, 1, false), false)
}

fn replace_column(batch: &RecordBatch, name: &str, col: Option<ArrayRef>) -> RecordBatch {
    let schema = batch.schema();
    let mut fields = Vec::new();
    let mut cols = Vec::new();
    for (i, f) in schema.fields().iter().enumerate() {
        if f.name() == name {
            if let Some(c) = &col {
                fields.push(Field::new(name, c.data_type().clone(), true));
                cols.push(c.clone());
            }
        } else {
            fields.push(f.as_ref().clone());
            cols.push(batch.column(i).clone());
        }
    }
    RecordBatch::try_new(Arc::new(Schema::new(fields)), cols).unwrap()
}

fn read_err(path: &std::path::Path) -> String {
    match io::read_transitions(path) {
        Ok(_) => panic!("{} read without error", path.display()),
        Err(e) => e.to_string(),
    }
}

fn assert_mentions(msg: &str, parts: &[&str]) {
    for p in parts {
        assert!(msg.contains(p), "error {msg:?} should mention {p:?}");
    }
}

#[test]
fn missing_column_is_named() {
    let dir = temp_dir("data_missing");
    let path = dir.join("missing.parquet");
    write_raw(&path, &replace_column(&good_batch(20), "reward", None));
    assert_mentions(&read_err(&path), &["missing.parquet", "`reward`", "missing", "Float32"]);
}

#[test]
fn wrong_type_is_named() {
    let dir = temp_dir("data_wrongtype");
    let path = dir.join("wrong.parquet");
    let strings: ArrayRef = Arc::new(StringArray::from(vec!["x"; 20]));
    write_raw(&path, &replace_column(&good_batch(20), "terminal", Some(strings)));
    assert_mentions(&read_err(&path), &["wrong.parquet", "`terminal`", "expected Boolean", "Utf8"]);
    let path2 = dir.join("wrong_obs.parquet");
    let ints: ArrayRef = Arc::new(UInt32Array::from(vec![1u32; 20]));
    write_raw(&path2, &replace_column(&good_batch(20), "obs", Some(ints)));
    assert_mentions(&read_err(&path2), &["`obs`", "FixedSizeList<Float32>", "UInt32"]);
}

#[test]
fn obs_and_next_obs_widths_must_agree() {
    let dir = temp_dir("data_width");
    let path = dir.join("width.parquet");
    let (t, m) = small_dataset(10);
    let mut bad = Transitions::new(3, 1);
    bad.extend(&t);
    // next_obs with 2 columns: build through a raw batch.
    let next: Vec<Vec<f64>> = (0..10).map(|i| vec![i as f64, 1.0]).collect();
    let col: ArrayRef = Arc::new(ListArray::from_iter_primitive::<Float64Type, _, _>(
        next.into_iter().map(|r| Some(r.into_iter().map(Some).collect::<Vec<_>>())),
    ));
    let batch = io::to_record_batch(&bad, &schema::transition_schema_ref(3, 1, false), false);
    write_raw(&path, &replace_column(&batch, "next_obs", Some(col)));
    let _ = m;
    assert_mentions(&read_err(&path), &["width.parquet", "`next_obs`", "width 2", "`obs` width 3"]);
}

#[test]
fn nan_and_inf_are_reported_with_row_and_column() {
    let dir = temp_dir("data_nan");
    for (col, value, row) in
        [("reward", f32::NAN, 13usize), ("obs", f32::INFINITY, 4), ("next_obs", f32::NEG_INFINITY, 19), ("action", f32::NAN, 0)]
    {
        let (mut t, m) = small_dataset(30);
        match col {
            "reward" => t.reward[row] = value,
            "obs" => t.obs[row * 3 + 1] = value,
            "next_obs" => t.next_obs[row * 3 + 2] = value,
            _ => t.action[row] = value,
        }
        let path = dir.join(format!("{col}.parquet"));
        let batch = io::to_record_batch(&t, &schema::transition_schema_ref(3, 1, false), false);
        write_raw(&path, &batch);
        let _ = m;
        let msg = read_err(&path);
        assert_mentions(&msg, &[&format!("`{col}`"), &format!("row {row}"), "expected a finite number"]);
    }
}

#[test]
fn empty_dataset_is_an_error() {
    let dir = temp_dir("data_empty");
    let path = dir.join("empty.parquet");
    let (t, m) = small_dataset(1);
    let w = TransitionWriter::create(&path, &m, t.obs_dim, t.act_dim, WriteOptions::default()).unwrap();
    w.finish().unwrap();
    assert_mentions(&read_err(&path), &["empty.parquet", "empty", "at least one transition"]);
}

#[test]
fn truncated_and_non_parquet_files_are_errors() {
    let dir = temp_dir("data_truncated");
    let path = write_small(&dir, "full.parquet", 500, 100);
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.join("cut.parquet");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    assert_mentions(&read_err(&cut), &["cut.parquet", "not a readable Parquet file"]);
    let junk = dir.join("junk.parquet");
    std::fs::write(&junk, b"this is not parquet at all").unwrap();
    assert_mentions(&read_err(&junk), &["junk.parquet", "not a readable Parquet file"]);
    assert!(matches!(io::read_transitions(dir.join("absent.parquet")), Err(Error::Io { .. })));
}

#[test]
fn newer_schema_version_is_refused_with_both_versions() {
    let dir = temp_dir("data_version");
    let (t, mut m) = small_dataset(5);
    m.extra.insert("uada.schema_version".into(), "99".into());
    let path = dir.join("v.parquet");
    // our writer always writes the current version first; craft the metadata by hand.
    let batch = io::to_record_batch(&t, &schema::transition_schema_ref(3, 1, false), false);
    let props = parquet::file::properties::WriterProperties::builder()
        .set_key_value_metadata(Some(vec![parquet::file::metadata::KeyValue::new("uada.schema_version".into(), "99".to_string())]))
        .build();
    let mut w = ArrowWriter::try_new(std::fs::File::create(&path).unwrap(), batch.schema(), Some(props)).unwrap();
    w.write(&batch).unwrap();
    w.close().unwrap();
    assert_mentions(&read_err(&path), &["schema version 99", "version 1"]);
}

#[test]
fn unfinished_writer_leaves_no_file() {
    let dir = temp_dir("data_atomic");
    let (t, m) = small_dataset(100);
    let path = dir.join("out.parquet");
    {
        let mut w = TransitionWriter::create(&path, &m, 3, 1, WriteOptions::default()).unwrap();
        w.write(&t).unwrap();
        // dropped without finish(), as on an error
    }
    assert!(files_in(&dir).is_empty(), "left behind: {:?}", files_in(&dir));
    let w = TransitionWriter::create(&path, &m, 3, 1, WriteOptions::default()).unwrap();
    let mut w = w;
    w.write(&t).unwrap();
    w.finish().unwrap();
    assert_eq!(files_in(&dir), vec!["out.parquet".to_string()]);
}

#[test]
fn uint64_episode_and_step_columns_are_written() {
    let dir = temp_dir("data_types");
    let path = write_small(&dir, "d.parquet", 300, 1000);
    let file = std::fs::File::open(&path).unwrap();
    let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file).unwrap();
    let s = reader.schema();
    assert_eq!(s.field_with_name("episode").unwrap().data_type(), &DataType::UInt64);
    assert_eq!(s.field_with_name("step").unwrap().data_type(), &DataType::UInt32);
    assert!(matches!(s.field_with_name("obs").unwrap().data_type(), DataType::FixedSizeList(_, 3)));
    let _ = (Float32Array::from(vec![0.0f32]), UInt64Array::from(vec![0u64]));
}

/// medium-replay from a buffer too big for one file: whole episodes spread
/// evenly over it, early ones as well as late ones, and exactly the rows asked.
#[test]
fn a_replay_buffer_thins_by_whole_episodes_spread_over_it() {
    use uada::tools::collect::thin_episodes;
    // 100 episodes of 10 rows
    let episode: Vec<u64> = (0..1000).map(|i| i / 10).collect();
    let rows = thin_episodes(&episode, 250);
    assert_eq!(rows.len(), 250);
    let kept: Vec<u64> = {
        let mut e: Vec<u64> = rows.iter().map(|&i| episode[i]).collect();
        e.dedup();
        e
    };
    assert_eq!(kept.len(), 25, "whole episodes: {kept:?}");
    for w in kept.windows(2) {
        assert!((3..=5).contains(&(w[1] - w[0])), "evenly spread: {kept:?}");
    }
    assert!(kept[0] < 5 && *kept.last().unwrap() >= 95, "from the start to the end: {kept:?}");
    assert!(rows.windows(2).all(|w| w[0] < w[1]), "in buffer order");
    assert_eq!(thin_episodes(&episode, 5000), (0..1000).collect::<Vec<_>>(), "all rows when they fit");
}
