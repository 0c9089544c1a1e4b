//! `uada export` on files built here: what goes out (originals only, episodes
//! split where their chain breaks, D4RL's added timeouts), that each storage
//! converts back to the same transitions, and its refusals. The real
//! consumers (minari, h5py) read these outputs in python/tests/test_minari.py.

use std::path::{Path, PathBuf};

use uada::data::convert::{self, ConvertOptions};
use uada::data::export::{self, ExportFormat, ExportOptions, MinariStorage};
use uada::data::io::{self, WriteOptions};
use uada::data::schema::{DatasetMeta, DatasetRow, Origin, Transitions};

use crate::support::*;

/// Ten rows: episode 0 (rows 0–3, ending in a terminal), episode 1 (rows
/// 4–9, its chain broken after row 6 and never flagged at its end), then
/// three augmented copies of rows 1–3.
fn file(dir: &Path) -> PathBuf {
    let mut t = Transitions::new(2, 1);
    let o = |i: usize| [i as f32, -(i as f32) / 2.0];
    for i in 0..10usize {
        let (episode, step) = if i < 4 { (0, i as u32) } else { (1, (i - 4) as u32) };
        let next = if i == 6 { [99.0, 99.0] } else { o(i + 1) };
        t.push_dataset_row(DatasetRow {
            obs: &o(i),
            action: &[i as f32 / 10.0],
            reward: i as f32,
            next_obs: &next,
            terminal: i == 3,
            timeout: false,
            episode,
            step,
        });
    }
    for i in 1..4 {
        t.push_from(&t.clone(), i);
        *t.origin.last_mut().unwrap() = Origin::Uada;
    }
    let meta = DatasetMeta { env: "Pendulum-v1".into(), dataset: "toy-v3".into(), ..Default::default() };
    let path = dir.join("toy.parquet");
    io::write_transitions(&path, &t, &meta, WriteOptions { provenance: true, ..WriteOptions::default() }).unwrap();
    path
}

/// Converts `out` back with `uada convert`; returns it and the source's first ten rows' columns.
fn back(dir: &Path, out: &Path, input: &Path, name: &str) -> (Transitions, Transitions) {
    let back = dir.join(name);
    convert::convert(out, &back, &ConvertOptions::default()).unwrap();
    let (t, _) = io::read_transitions(&back).unwrap();
    let (src, _) = io::read_transitions(input).unwrap();
    assert_eq!(t.len(), 10);
    assert_eq!(t.obs, src.obs[..20].to_vec());
    assert_eq!(t.next_obs, src.next_obs[..20].to_vec());
    assert_eq!(t.action, src.action[..10].to_vec());
    assert_eq!(t.reward, src.reward[..10].to_vec());
    assert_eq!(t.episode, vec![0, 0, 0, 0, 1, 1, 1, 2, 2, 2], "the broken chain starts episode 2");
    (t, src)
}

fn opts(format: ExportFormat, storage: MinariStorage) -> ExportOptions {
    ExportOptions { format, storage, dataset_id: None, progress: false }
}

#[test]
fn only_the_environments_transitions_go_out_split_where_their_chain_breaks() {
    let dir = temp_dir("export_split");
    let input = file(&dir);
    for storage in [MinariStorage::Hdf5, MinariStorage::Arrow, MinariStorage::Parquet] {
        let out = dir.join(format!("m-{}", storage.name()));
        let r = export::export(&input, &out, &opts(ExportFormat::Minari, storage)).unwrap();
        assert_eq!((r.episodes, r.steps, r.augmented_left_out, r.splits), (3, 10, 3, 1), "{storage:?}");
        assert_eq!(r.dataset_id.as_deref(), Some("toy-v3"));
        let meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("data/metadata.json")).unwrap()).unwrap();
        assert_eq!(meta["data_format"], storage.name());
        assert_eq!((meta["total_episodes"].as_u64(), meta["total_steps"].as_u64()), (Some(3), Some(10)));
        assert!(meta["action_space"].as_str().unwrap().contains("\"low\": [-2.0]"), "Pendulum's bounds: {meta}");
        let (t, src) = back(&dir, &out, &input, &format!("back-{}.parquet", storage.name()));
        assert_eq!(t.terminal, src.terminal[..10].to_vec());
        assert_eq!(t.timeout, src.timeout[..10].to_vec(), "Minari keeps unflagged ends unflagged");
        assert_eq!(t.step, vec![0, 1, 2, 3, 0, 1, 2, 0, 1, 2]);
    }
}

#[test]
fn d4rl_marks_an_unflagged_episode_end_as_a_timeout() {
    let dir = temp_dir("export_d4rl");
    let input = file(&dir);
    let out = dir.join("toy.hdf5");
    let r = export::export(&input, &out, &opts(ExportFormat::D4rl, MinariStorage::Hdf5)).unwrap();
    // episode 1 ends in a break (row 6) and the file ends (row 9), both unflagged
    assert_eq!(r.timeouts_added, 2);
    let (t, _) = back(&dir, &out, &input, "back.parquet");
    let flagged: Vec<usize> = (0..10).filter(|&i| t.timeout[i]).collect();
    assert_eq!(flagged, vec![6, 9]);
}

#[test]
fn refusals_name_the_problem_and_leave_nothing() {
    let dir = temp_dir("export_bad");
    let input = file(&dir);
    let out = dir.join("m");
    let bad_id = ExportOptions { dataset_id: Some("no version".into()), ..opts(ExportFormat::Minari, MinariStorage::Arrow) };
    let e = export::export(&input, &out, &bad_id).unwrap_err().to_string();
    assert!(e.contains("--dataset-id") && e.contains("name-vN"), "{e}");
    assert!(!out.exists());
    let leftovers: Vec<_> =
        std::fs::read_dir(&dir).unwrap().filter_map(|e| e.ok()).filter(|e| e.file_name().to_string_lossy().starts_with('.')).collect();
    assert!(leftovers.is_empty(), "temporary output left: {leftovers:?}");
    std::fs::create_dir(&out).unwrap();
    let e = export::export(&input, &out, &opts(ExportFormat::Minari, MinariStorage::Hdf5)).unwrap_err().to_string();
    assert!(e.contains(&out.display().to_string()) && e.contains("exists"), "{e}");
    // a file of augmented records only has nothing to export
    let (mut t, meta) = io::read_transitions(&input).unwrap();
    t.origin.iter_mut().for_each(|o| *o = Origin::Gaussian);
    let only_aug = dir.join("aug.parquet");
    io::write_transitions(&only_aug, &t, &meta, WriteOptions { provenance: true, ..WriteOptions::default() }).unwrap();
    let e = export::export(&only_aug, &dir.join("x.hdf5"), &opts(ExportFormat::D4rl, MinariStorage::Hdf5)).unwrap_err().to_string();
    assert!(e.contains("aug.parquet") && e.contains("no environment transitions"), "{e}");
    assert!(!dir.join("x.hdf5").exists());
}
