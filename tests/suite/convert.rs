//! `uada convert` and `uada inspect` against fixtures written by h5py, numpy
//! and pyarrow (`data/fixtures/make_fixtures.py`), whose values follow exact
//! formulas recomputed here.

use std::path::{Path, PathBuf};

use uada::data::convert::{self, ConvertOptions, Format};
use uada::data::io;
use uada::data::schema::Transitions;

use crate::support::*;

const N: usize = 600;
const TERMINALS: [usize; 2] = [250, 520];
const TIMEOUTS: [usize; 5] = [99, 199, 350, 450, 599];

fn obs(i: usize, k: usize, shift: usize) -> f32 {
    (((7 * i + 13 * k + shift) % 97) as f64 / 4.0 - 12.0) as f32
}
fn act(i: usize, j: usize) -> f32 {
    (((3 * i + 5 * j) % 41) as f64 / 20.0 - 1.0) as f32
}
fn rew(i: usize) -> f32 {
    ((i % 17) as f64 / 2.0 - 4.0) as f32
}

fn fixture(name: &str) -> PathBuf {
    Path::new("data/fixtures").join(name)
}

fn run(input: &Path, dir: &Path, format: Option<Format>) -> (convert::ConvertReport, Transitions, uada::data::schema::DatasetMeta) {
    let out = dir.join("out.parquet");
    let opts = ConvertOptions { format, chunk_rows: 128, ..ConvertOptions::default() };
    let r = convert::convert(input, &out, &opts).unwrap();
    let (t, m) = io::read_transitions(&out).unwrap();
    (r, t, m)
}

/// Episode ids and steps implied by the fixture's flags.
fn episodes_of(rows: usize, terminals: &[usize], timeouts: &[usize]) -> Vec<(u64, u32)> {
    let mut out = Vec::new();
    let (mut ep, mut st) = (0u64, 0u32);
    for i in 0..rows {
        out.push((ep, st));
        if terminals.contains(&i) || timeouts.contains(&i) {
            ep += 1;
            st = 0;
        } else {
            st += 1;
        }
    }
    out
}

#[test]
fn d4rl_with_next_observations_equals_the_source_element_by_element() {
    let dir = temp_dir("conv_d4rl");
    let (r, t, m) = run(&fixture("d4rl-small.hdf5"), &dir, None);
    assert_eq!(r.format, Format::D4rl);
    assert_eq!((r.rows_in, r.rows_out, r.rows_dropped, r.episodes), (600, 600, 0, 7));
    assert!(!r.derived_next_obs);
    assert_eq!((t.obs_dim, t.act_dim, t.len()), (5, 2, N));
    let eps = episodes_of(N, &TERMINALS, &TIMEOUTS);
    for i in 0..N {
        for k in 0..5 {
            assert_eq!(t.obs_row(i)[k], obs(i, k, 0), "obs[{i}][{k}]");
            assert_eq!(t.next_obs_row(i)[k], obs(i, k, 5), "next_obs[{i}][{k}]");
        }
        for j in 0..2 {
            assert_eq!(t.action_row(i)[j], act(i, j));
        }
        assert_eq!(t.reward[i], rew(i));
        assert_eq!(t.terminal[i], TERMINALS.contains(&i), "terminal[{i}]");
        assert_eq!(t.timeout[i], TIMEOUTS.contains(&i), "timeout[{i}]");
        assert_eq!((t.episode[i], t.step[i]), eps[i], "episode/step of row {i}");
    }
    assert_eq!(m.extra.get("uada.source_format").map(String::as_str), Some("d4rl"));
}

fn check_derived(r: &convert::ConvertReport, t: &Transitions) {
    assert!(r.derived_next_obs);
    assert_eq!(r.rows_dropped, 5, "every timeout row (the last row is one) is dropped");
    assert_eq!(r.rows_out as usize, N - 5);
    let kept: Vec<usize> = (0..N).filter(|i| !TIMEOUTS.contains(i)).collect();
    let eps = episodes_of(N, &TERMINALS, &TIMEOUTS);
    assert_eq!(t.len(), kept.len());
    for (row, &i) in kept.iter().enumerate() {
        for k in 0..5 {
            assert_eq!(t.obs_row(row)[k], obs(i, k, 0));
            assert_eq!(t.next_obs_row(row)[k], obs(i + 1, k, 0), "s' of source row {i} is row {}", i + 1);
        }
        assert_eq!(t.reward[row], rew(i));
        assert_eq!(t.terminal[row], TERMINALS.contains(&i));
        assert!(!t.timeout[row]);
        assert_eq!((t.episode[row], t.step[row]), eps[i]);
    }
}

#[test]
fn d4rl_without_next_observations_derives_them_and_drops_timeouts() {
    let dir = temp_dir("conv_d4rl_nonext");
    let (r, t, _) = run(&fixture("d4rl-nonext-f64.hdf5"), &dir, Some(Format::D4rl));
    check_derived(&r, &t);
}

#[test]
fn npz_round_trip() {
    let dir = temp_dir("conv_npz");
    let (r, t, _) = run(&fixture("d4rl-small.npz"), &dir, None);
    assert_eq!(r.format, Format::Npz);
    check_derived(&r, &t);
}

#[test]
fn minari_folder_round_trip() {
    let dir = temp_dir("conv_minari");
    let (r, t, m) = run(&fixture("minari-small"), &dir, None);
    assert_eq!(r.format, Format::Minari);
    assert_eq!((r.rows_out, r.episodes), (125, 3));
    assert_eq!(m.env, "Pendulum-v1");
    assert_eq!(m.dataset, "pendulum/small-v0");
    assert_eq!((m.ref_min_score, m.ref_max_score), (Some(-1200.0), Some(-150.0)));
    assert!(m.extra["minari.observation_space"].contains("Box"), "spaces kept from the metadata");
    let lengths = [40usize, 25, 60];
    let mut row = 0;
    let mut base = 0;
    for (e, &n) in lengths.iter().enumerate() {
        for s in 0..n {
            let i = base + s;
            for k in 0..5 {
                assert_eq!(t.obs_row(row)[k], obs(i, k, 0));
                assert_eq!(t.next_obs_row(row)[k], obs(i + 1, k, 0));
            }
            assert_eq!(t.action_row(row)[1], act(i, 1));
            assert_eq!(t.reward[row], rew(i));
            assert_eq!((t.episode[row], t.step[row]), (e as u64, s as u32));
            let last = s + 1 == n;
            assert_eq!(t.terminal[row], last && e == 1);
            assert_eq!(t.timeout[row], last && e != 1);
            row += 1;
        }
        base += n;
    }
}

#[test]
fn csv_and_flat_parquet_round_trip() {
    for (name, format) in [("flat-small.csv", Format::Csv), ("flat-small.parquet", Format::ParquetFlat)] {
        let dir = temp_dir(&format!("conv_{name}"));
        let (r, t, _) = run(&fixture(name), &dir, None);
        assert_eq!(r.format, format);
        assert_eq!((r.rows_out, r.episodes, t.obs_dim, t.act_dim), (50, 3, 3, 1));
        for i in 0..50 {
            for k in 0..3 {
                assert_eq!(t.obs_row(i)[k], obs(i, k, 0), "{name} obs[{i}][{k}]");
                assert_eq!(t.next_obs_row(i)[k], obs(i, k, 5));
            }
            assert_eq!(t.action_row(i)[0], act(i, 0));
            assert_eq!(t.reward[i], rew(i));
            assert_eq!(t.terminal[i], i == 30);
            assert_eq!(t.timeout[i], i == 19 || i == 49);
            let (ep, st) = if i < 20 {
                (0, i)
            } else if i < 31 {
                (1, i - 20)
            } else {
                (2, i - 31)
            };
            assert_eq!((t.episode[i], t.step[i]), (ep as u64, st as u32), "{name} row {i}");
        }
    }
}

fn convert_err(input: &Path, dir: &Path, format: Option<Format>) -> String {
    let out = dir.join("out.parquet");
    let opts = ConvertOptions { format, ..ConvertOptions::default() };
    let e = convert::convert(input, &out, &opts).expect_err("conversion should fail").to_string();
    assert!(files_in(dir).is_empty(), "left behind after error: {:?}", files_in(dir));
    e
}

fn assert_mentions(msg: &str, parts: &[&str]) {
    for p in parts {
        assert!(msg.contains(p), "error {msg:?} should mention {p:?}");
    }
}

#[test]
fn bad_inputs_are_named_and_leave_no_output() {
    let cases: [(&str, &[&str]); 7] = [
        ("bad-missing-rewards.hdf5", &["bad-missing-rewards.hdf5", "key `rewards`", "missing"]),
        ("bad-length.hdf5", &["key `actions`", "597 rows", "600"]),
        ("bad-int-obs.hdf5", &["key `observations`", "expected float32 or float64"]),
        ("bad-nan.hdf5", &["`observations`", "row 123", "finite"]),
        ("bad-width.hdf5", &["key `next_observations`", "width 4", "width 5"]),
        ("bad-cell.csv", &["column `reward`", "row 7", "oops", "not a number"]),
        ("bad-missing-column.csv", &["`next_obs_1` missing"]),
    ];
    for (name, parts) in cases {
        let dir = temp_dir(&format!("conv_bad_{name}"));
        let msg = convert_err(&fixture(name), &dir, None);
        assert_mentions(&msg, parts);
    }
}

#[test]
fn truncated_and_foreign_files_are_refused() {
    let dir = temp_dir("conv_truncated");
    let bytes = std::fs::read(fixture("d4rl-small.hdf5")).unwrap();
    let cut = dir.join("cut.hdf5");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let out_dir = temp_dir("conv_truncated_out");
    let msg = convert_err(&cut, &out_dir, None);
    assert_mentions(&msg, &["cut.hdf5"]);
    let fake = dir.join("fake.hdf5");
    std::fs::write(&fake, b"definitely not hdf5").unwrap();
    assert_mentions(&convert_err(&fake, &out_dir, None), &["fake.hdf5", "not an HDF5 file"]);
    let fake_npz = dir.join("fake.npz");
    std::fs::write(&fake_npz, b"PK\x03\x04 broken zip").unwrap();
    assert_mentions(&convert_err(&fake_npz, &out_dir, None), &["fake.npz"]);
}

#[test]
fn output_reads_in_polars_with_expected_columns_and_metadata() {
    use polars::prelude::*;
    let dir = temp_dir("conv_polars");
    let out = dir.join("out.parquet");
    convert::convert(&fixture("d4rl-small.hdf5"), &out, &ConvertOptions { env: Some("Hopper-v4".into()), ..Default::default() }).unwrap();
    let mut reader = ParquetReader::new(std::fs::File::open(&out).unwrap());
    let kv: Vec<(String, String)> = reader
        .get_metadata()
        .unwrap()
        .key_value_metadata()
        .clone()
        .unwrap_or_default()
        .into_iter()
        .filter_map(|kv| kv.value.map(|v| (kv.key, v)))
        .collect();
    let df = reader.finish().unwrap();
    assert_eq!(df.height(), 600);
    let names: Vec<String> = df.get_column_names().iter().map(|s| s.to_string()).collect();
    assert_eq!(names, ["obs", "action", "reward", "next_obs", "terminal", "timeout", "episode", "step"]);
    assert_eq!(df.column("obs").unwrap().dtype(), &DataType::Array(Box::new(DataType::Float32), 5));
    assert_eq!(df.column("episode").unwrap().dtype(), &DataType::UInt64);
    let get = |k: &str| kv.iter().find(|(key, _)| key == k).map(|(_, v)| v.clone());
    assert_eq!(get("uada.env").as_deref(), Some("Hopper-v4"));
    assert_eq!(get("uada.obs_dim").as_deref(), Some("5"));
    assert_eq!(get("uada.schema_version").as_deref(), Some("1"));
}

#[test]
fn inspect_reports_counts_returns_and_per_dimension_statistics() {
    let dir = temp_dir("conv_inspect");
    let out = dir.join("d.parquet");
    convert::convert(&fixture("d4rl-small.hdf5"), &out, &ConvertOptions::default()).unwrap();
    let rep = uada::data::inspect::inspect(&out).unwrap();
    assert_eq!((rep.rows, rep.episodes, rep.obs_dim, rep.act_dim), (600, 7, 5, 2));
    assert_eq!((rep.terminals, rep.timeouts), (2, 5));
    assert!(rep.non_finite.values().all(|&v| v == 0));
    for k in 0..5 {
        let vals: Vec<f64> = (0..N).map(|i| obs(i, k, 0) as f64).collect();
        let mean = vals.iter().sum::<f64>() / N as f64;
        let std = (vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / N as f64).sqrt();
        let (min, max) = vals.iter().fold((f64::MAX, f64::MIN), |(a, b), &v| (a.min(v), b.max(v)));
        let d = &rep.obs[k];
        assert!((d.mean - mean).abs() < 1e-4 && (d.std - std).abs() < 1e-3, "dim {k}: {d:?} vs {mean} {std}");
        assert_eq!((d.min, d.max), (min, max));
    }
    let eps = episodes_of(N, &TERMINALS, &TIMEOUTS);
    let mut returns = [0f64; 7];
    for i in 0..N {
        returns[eps[i].0 as usize] += rew(i) as f64;
    }
    let mean = returns.iter().sum::<f64>() / 7.0;
    assert!((rep.episode_return.mean - mean).abs() < 1e-6);
    assert_eq!(rep.episode_return.min, returns.iter().cloned().fold(f64::MAX, f64::min));
    assert!(rep.normalized_score.is_none(), "no reference scores in a converted D4RL file");
    assert!(rep.to_text().contains("episodes 7"));

    // the shipped dataset has reference scores
    let shipped = uada::data::inspect::inspect(Path::new("data/pendulum-medium-v0.parquet")).unwrap();
    let n = shipped.normalized_score.unwrap();
    assert!(n.min < n.mean && n.mean < n.max);
    assert_eq!(shipped.rows, 100_000);
}

#[test]
fn locomotion_datasets_get_d4rls_reference_scores_and_others_none() {
    use uada::data::schema::d4rl_reference;
    assert_eq!(d4rl_reference("Hopper-v5"), Some((-20.272305, 3234.3)));
    assert_eq!(d4rl_reference("halfcheetah-medium-replay-v2"), Some((-280.178953, 12135.0)));
    assert_eq!(d4rl_reference("gymnasium:Walker2d-v5"), Some((1.629008, 4592.3)));
    assert_eq!(d4rl_reference("Pendulum-v1"), None);
    assert_eq!(d4rl_reference("hoppers-v0"), None);
    // by the environment given on the command line
    let dir = temp_dir("conv_d4rl_refs");
    let out = dir.join("out.parquet");
    let opts = ConvertOptions { format: Some(Format::D4rl), env: Some("Hopper-v5".into()), ..ConvertOptions::default() };
    convert::convert(&fixture("d4rl-small.hdf5"), &out, &opts).unwrap();
    let (_, m) = io::read_transitions(&out).unwrap();
    assert_eq!((m.ref_min_score, m.ref_max_score), (Some(-20.272305), Some(3234.3)));
    assert!((m.normalized_score(3234.3).unwrap() - 100.0).abs() < 1e-9);
    // by the file's name, D4RL style
    let named = dir.join("walker2d-medium-v2.hdf5");
    std::fs::copy(fixture("d4rl-small.hdf5"), &named).unwrap();
    let out2 = dir.join("out2.parquet");
    convert::convert(&named, &out2, &ConvertOptions { format: Some(Format::D4rl), ..ConvertOptions::default() }).unwrap();
    let (_, m) = io::read_transitions(&out2).unwrap();
    assert_eq!((m.ref_min_score, m.ref_max_score), (Some(1.629008), Some(4592.3)));
    // and none for other tasks
    let out3 = dir.join("out3.parquet");
    let opts = ConvertOptions { format: Some(Format::D4rl), env: Some("Pendulum-v1".into()), ..ConvertOptions::default() };
    convert::convert(&fixture("d4rl-small.hdf5"), &out3, &opts).unwrap();
    let (_, m) = io::read_transitions(&out3).unwrap();
    assert_eq!((m.ref_min_score, m.ref_max_score), (None, None));
}
