//! `uada export`: a transition file out to the formats other offline-RL
//! tools load.
//!
//! - **minari**: a Minari 0.5 dataset folder, `OUT/data/metadata.json` and
//!   the episodes in one of Minari's storages: `hdf5` (its default;
//!   `data/main_data.hdf5`, a group `episode_{i}` per episode with
//!   `observations` of n + 1 rows, `actions`, `rewards`, `terminations`,
//!   `truncations`, attributes `id` and `total_steps`), `arrow` or
//!   `parquet` (`data/{i}/part-0.{arrow,parquet}`, every column n + 1 rows
//!   with the last row of all but `observations` padding, and
//!   `data/{i}/metadata.json`), as Minari's own storages write them. Put
//!   `OUT` under `MINARI_DATASETS_PATH` and `minari.load_dataset` finds it
//!   by its id.
//! - **d4rl**: one HDF5 file with D4RL's keys `observations`, `actions`,
//!   `rewards`, `next_observations`, `terminals`, `timeouts`.
//!
//! Choices where the formats are silent:
//! - Only the environment's transitions go out: augmented records (origin
//!   other than `dataset`, as a run's `augmented.parquet` holds) are left
//!   out and counted, since neither format has a place for provenance.
//! - Rows are taken in file order. An episode ends where `episode`
//!   changes, after a row with `terminal` or `timeout`, or where a row's
//!   `next_obs` is not the next row's `obs` or its step is not the next
//!   (Minari keeps each observation once, so a break in that chain must
//!   end an episode). Ends inside one `episode` id are counted as splits.
//! - Minari episodes are numbered 0, 1, … in that order, so a file whose
//!   episode ids run 0, 1, … with no split comes back from `uada convert`
//!   with the same transitions, episodes and steps.
//! - D4RL marks episode ends with its flags only: an episode that ends
//!   with neither (the cut last episode of a collected file) gets
//!   `timeouts` set on its last row, as D4RL does for a time limit, and is
//!   counted.
//! - Spaces: observations `Box(-inf, inf, (obs_dim,), float32)` (the
//!   values are stored as float32); actions the space a Minari import
//!   recorded, else the bounds of the environment named in the metadata
//!   when uada knows it (the MuJoCo tasks, Pendulum, MountainCar), else
//!   the data's per-dimension minimum and maximum. `env_spec` is written
//!   for those known environments (so `recover_environment` works), and
//!   the reference scores go in `ref_min_score` / `ref_max_score`.
//!
//! The output is written under a temporary name and renamed into place
//! when complete, so a failed export leaves nothing behind.

use std::path::Path;
use std::sync::Arc;

use arrow::array::{ArrayRef, BooleanArray, FixedSizeListArray, Float32Array, RecordBatch};
use arrow::datatypes::{DataType, Field, Schema};
use rust_hdf5::types::HBool;
use rust_hdf5::H5File;

use crate::data::io::TempPath;
use crate::data::schema::{DatasetMeta, Origin, Transitions};
use crate::error::{Error, Result};
use crate::progress::Ticker;

/// Output formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExportFormat {
    Minari,
    D4rl,
}

/// Minari's storages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MinariStorage {
    Hdf5,
    Arrow,
    Parquet,
}

impl MinariStorage {
    /// The `data_format` Minari writes for it.
    pub fn name(self) -> &'static str {
        match self {
            MinariStorage::Hdf5 => "hdf5",
            MinariStorage::Arrow => "arrow",
            MinariStorage::Parquet => "parquet",
        }
    }
}

/// What to write.
#[derive(Debug, Clone)]
pub struct ExportOptions {
    pub format: ExportFormat,
    pub storage: MinariStorage,
    /// Minari's `dataset_id`; by default the file's dataset name (with
    /// `-v0` added when it has no version).
    pub dataset_id: Option<String>,
    /// Show elapsed time and time left over the episodes written.
    pub progress: bool,
}

/// What was written.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportReport {
    pub episodes: u64,
    pub steps: u64,
    /// Augmented records left out.
    pub augmented_left_out: u64,
    /// Episode ends inside one `episode` id (see the module docs).
    pub splits: u64,
    /// D4RL only: episode ends given `timeouts` (see the module docs).
    pub timeouts_added: u64,
    pub dataset_id: Option<String>,
}

/// A Gymnasium environment uada knows the registration of.
struct KnownEnv {
    id: &'static str,
    entry_point: &'static str,
    max_episode_steps: u32,
    action_bound: f32,
}

const KNOWN_ENVS: [KnownEnv; 5] = [
    KnownEnv { id: "Hopper-v5", entry_point: "gymnasium.envs.mujoco.hopper_v5:HopperEnv", max_episode_steps: 1000, action_bound: 1.0 },
    KnownEnv {
        id: "HalfCheetah-v5",
        entry_point: "gymnasium.envs.mujoco.half_cheetah_v5:HalfCheetahEnv",
        max_episode_steps: 1000,
        action_bound: 1.0,
    },
    KnownEnv {
        id: "Walker2d-v5",
        entry_point: "gymnasium.envs.mujoco.walker2d_v5:Walker2dEnv",
        max_episode_steps: 1000,
        action_bound: 1.0,
    },
    KnownEnv {
        id: "Pendulum-v1",
        entry_point: "gymnasium.envs.classic_control.pendulum:PendulumEnv",
        max_episode_steps: 200,
        action_bound: 2.0,
    },
    KnownEnv {
        id: "MountainCarContinuous-v0",
        entry_point: "gymnasium.envs.classic_control.continuous_mountain_car:Continuous_MountainCarEnv",
        max_episode_steps: 999,
        action_bound: 1.0,
    },
];

fn known_env(name: &str) -> Option<&'static KnownEnv> {
    let id = name.strip_prefix("gymnasium:").unwrap_or(name);
    KNOWN_ENVS.iter().find(|k| k.id == id)
}

/// Episode row ranges of the originals (see the module docs), and how many
/// of their ends fall inside one `episode` id.
fn episodes(t: &Transitions) -> (Vec<std::ops::Range<usize>>, u64) {
    let od = t.obs_dim;
    let mut out = Vec::new();
    let mut splits = 0;
    let mut start = 0;
    for i in 1..=t.len() {
        let end = i == t.len() || {
            let p = i - 1;
            let chain = t.next_obs[p * od..(p + 1) * od] == t.obs[i * od..(i + 1) * od] && t.step[i] == t.step[p].wrapping_add(1);
            let cut = t.terminal[p] || t.timeout[p] || !chain;
            if t.episode[i] != t.episode[p] {
                true
            } else {
                splits += u64::from(cut);
                cut
            }
        };
        if end {
            out.push(start..i);
            start = i;
        }
    }
    (out, splits)
}

/// The originals of `t`, and how many augmented records were dropped.
fn originals(t: Transitions) -> (Transitions, u64) {
    let keep: Vec<usize> = (0..t.len()).filter(|&i| t.origin[i] == Origin::Dataset).collect();
    if keep.len() == t.len() {
        return (t, 0);
    }
    let dropped = (t.len() - keep.len()) as u64;
    let mut out = Transitions::with_capacity(t.obs_dim, t.act_dim, keep.len());
    for &i in &keep {
        out.push_from(&t, i);
    }
    (out, dropped)
}

/// A Box space serialised as Minari does (JSON inside a string; JSON's
/// extension `Infinity` for unbounded ends, as Python's `json` writes it).
fn box_space(low: &[f32], high: &[f32]) -> String {
    let num = |v: f32| {
        if v == f32::INFINITY {
            "Infinity".to_string()
        } else if v == f32::NEG_INFINITY {
            "-Infinity".to_string()
        } else {
            format!("{:?}", v as f64)
        }
    };
    let list = |v: &[f32]| v.iter().map(|&x| num(x)).collect::<Vec<_>>().join(", ");
    format!(
        "{{\"type\": \"Box\", \"dtype\": \"float32\", \"shape\": [{}], \"low\": [{}], \"high\": [{}]}}",
        low.len(),
        list(low),
        list(high)
    )
}

fn action_space(t: &Transitions, meta: &DatasetMeta) -> String {
    if let Some(s) = meta.extra.get("minari.action_space") {
        return s.clone();
    }
    let ad = t.act_dim;
    if let Some(k) = known_env(&meta.env) {
        return box_space(&vec![-k.action_bound; ad], &vec![k.action_bound; ad]);
    }
    let mut lo = vec![f32::INFINITY; ad];
    let mut hi = vec![f32::NEG_INFINITY; ad];
    for row in t.action.chunks_exact(ad) {
        for j in 0..ad {
            lo[j] = lo[j].min(row[j]);
            hi[j] = hi[j].max(row[j]);
        }
    }
    box_space(&lo, &hi)
}

/// Minari's `dataset_id`: `(namespace/)name-vN`.
fn dataset_id(opts: &ExportOptions, meta: &DatasetMeta, input: &Path) -> Result<String> {
    let valid = |id: &str| {
        let name = id.rsplit('/').next().unwrap_or(id);
        let ok_chars = id.chars().all(|c| c.is_ascii_alphanumeric() || "-_/.".contains(c));
        name.rsplit_once("-v").is_some_and(|(n, v)| !n.is_empty() && !v.is_empty() && v.chars().all(|c| c.is_ascii_digit())) && ok_chars
    };
    if let Some(id) = &opts.dataset_id {
        if !valid(id) {
            return Err(Error::config(format!(
                "--dataset-id: {id:?} is not a Minari id; expected (namespace/)name-vN, e.g. uada/hopper-medium-v0"
            )));
        }
        return Ok(id.clone());
    }
    let base = if meta.dataset.is_empty() {
        input.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "dataset".into())
    } else {
        meta.dataset.clone()
    };
    let base: String = base.chars().map(|c| if c.is_ascii_alphanumeric() || "-_.".contains(c) { c } else { '-' }).collect();
    Ok(if valid(&base) { base } else { format!("{base}-v0") })
}

fn metadata_json(t: &Transitions, meta: &DatasetMeta, id: &str, storage: MinariStorage, episodes: usize) -> String {
    let od = t.obs_dim;
    let mut m = serde_json::Map::new();
    m.insert("dataset_id".into(), id.into());
    m.insert("total_episodes".into(), episodes.into());
    m.insert("total_steps".into(), t.len().into());
    m.insert("data_format".into(), storage.name().into());
    m.insert("jpeg_encoding".into(), false.into());
    m.insert("observation_space".into(), box_space(&vec![f32::NEG_INFINITY; od], &vec![f32::INFINITY; od]).into());
    m.insert("action_space".into(), action_space(t, meta).into());
    if let Some(k) = known_env(&meta.env) {
        let spec = serde_json::json!({
            "id": k.id, "entry_point": k.entry_point, "reward_threshold": null, "nondeterministic": false,
            "max_episode_steps": k.max_episode_steps, "disable_env_checker": false, "kwargs": {},
            "additional_wrappers": [], "vector_entry_point": null,
        });
        m.insert("env_spec".into(), spec.to_string().into());
    }
    if let (Some(lo), Some(hi)) = (meta.ref_min_score, meta.ref_max_score) {
        m.insert("ref_min_score".into(), lo.into());
        m.insert("ref_max_score".into(), hi.into());
    }
    if !meta.behavior.is_empty() {
        m.insert("algorithm_name".into(), meta.behavior.clone().into());
    }
    m.insert("minari_version".into(), "0.5.0".into());
    m.insert("author".into(), serde_json::json!(["uada export"]));
    serde_json::Value::Object(m).to_string()
}

fn h5_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Dataset { path: path.to_path_buf(), message: format!("cannot write HDF5: {e}") }
}

/// Writes `data` as a float32 dataset of `rows` rows: `(rows, width)`, or
/// `(rows,)` for a `width` of `None` (rewards).
fn h5_floats(g: &rust_hdf5::H5Group, path: &Path, name: &str, data: &[f32], rows: usize, width: Option<usize>) -> Result<()> {
    let shape: Vec<usize> = match width {
        Some(w) => vec![rows, w],
        None => vec![rows],
    };
    let ds = g.new_dataset::<f32>().shape(&shape).create(name).map_err(|e| h5_err(path, e))?;
    ds.write_raw(data).map_err(|e| h5_err(path, e))
}

fn h5_bools(g: &rust_hdf5::H5Group, path: &Path, name: &str, data: &[bool]) -> Result<()> {
    let v: Vec<HBool> = data.iter().map(|&b| b.into()).collect();
    let ds = g.new_dataset::<HBool>().shape([v.len()]).create(name).map_err(|e| h5_err(path, e))?;
    ds.write_raw(&v).map_err(|e| h5_err(path, e))
}

/// One episode's columns: observations n + 1 rows, the rest n.
struct EpisodeCols {
    obs: Vec<f32>,
    act: Vec<f32>,
    rew: Vec<f32>,
    term: Vec<bool>,
    trunc: Vec<bool>,
}

fn episode_cols(t: &Transitions, r: &std::ops::Range<usize>) -> EpisodeCols {
    let (od, ad) = (t.obs_dim, t.act_dim);
    let mut obs = t.obs[r.start * od..r.end * od].to_vec();
    obs.extend_from_slice(&t.next_obs[(r.end - 1) * od..r.end * od]);
    EpisodeCols {
        obs,
        act: t.action[r.start * ad..r.end * ad].to_vec(),
        rew: t.reward[r.clone()].to_vec(),
        term: t.terminal[r.clone()].to_vec(),
        trunc: t.timeout[r.clone()].to_vec(),
    }
}

fn write_minari_hdf5(t: &Transitions, eps: &[std::ops::Range<usize>], path: &Path, ticker: &mut Ticker) -> Result<()> {
    let (od, ad) = (t.obs_dim, t.act_dim);
    let f = H5File::create(path).map_err(|e| h5_err(path, e))?;
    f.set_track_order(true).map_err(|e| h5_err(path, e))?;
    for (i, r) in eps.iter().enumerate() {
        let n = r.len();
        let c = episode_cols(t, r);
        let g = f.create_group(&format!("episode_{i}")).map_err(|e| h5_err(path, e))?;
        h5_floats(&g, path, "observations", &c.obs, n + 1, Some(od))?;
        h5_floats(&g, path, "actions", &c.act, n, Some(ad))?;
        h5_floats(&g, path, "rewards", &c.rew, n, None)?;
        h5_bools(&g, path, "terminations", &c.term)?;
        h5_bools(&g, path, "truncations", &c.trunc)?;
        g.set_attr_numeric("id", &(i as i64)).map_err(|e| h5_err(path, e))?;
        g.set_attr_numeric("total_steps", &(n as i64)).map_err(|e| h5_err(path, e))?;
        ticker.add(1);
    }
    f.close().map_err(|e| h5_err(path, e))
}

fn list_array(values: Vec<f32>, width: usize) -> ArrayRef {
    let field = Arc::new(Field::new("item", DataType::Float32, true));
    Arc::new(FixedSizeListArray::new(field, width as i32, Arc::new(Float32Array::from(values)), None))
}

/// One episode as Minari's Arrow storage lays it out (every column n + 1 rows).
fn episode_batch(t: &Transitions, r: &std::ops::Range<usize>) -> Result<RecordBatch> {
    let (od, ad) = (t.obs_dim, t.act_dim);
    let mut c = episode_cols(t, r);
    c.act.extend(std::iter::repeat_n(0.0, ad));
    c.rew.push(0.0);
    c.term.push(false);
    c.trunc.push(false);
    let list_type = |w: usize| DataType::FixedSizeList(Arc::new(Field::new("item", DataType::Float32, true)), w as i32);
    let schema = Arc::new(Schema::new(vec![
        Field::new("observations", list_type(od), true),
        Field::new("actions", list_type(ad), true),
        Field::new("rewards", DataType::Float32, true),
        Field::new("terminations", DataType::Boolean, true),
        Field::new("truncations", DataType::Boolean, true),
    ]));
    let cols: Vec<ArrayRef> = vec![
        list_array(c.obs, od),
        list_array(c.act, ad),
        Arc::new(Float32Array::from(c.rew)),
        Arc::new(BooleanArray::from(c.term)),
        Arc::new(BooleanArray::from(c.trunc)),
    ];
    RecordBatch::try_new(schema, cols).map_err(|e| Error::Other(format!("episode batch: {e}")))
}

fn write_minari_arrow(
    t: &Transitions,
    eps: &[std::ops::Range<usize>],
    dir: &Path,
    storage: MinariStorage,
    ticker: &mut Ticker,
) -> Result<()> {
    for (i, r) in eps.iter().enumerate() {
        let ep_dir = dir.join(i.to_string());
        std::fs::create_dir_all(&ep_dir).map_err(|e| Error::io(&ep_dir, e))?;
        let batch = episode_batch(t, r)?;
        let path = ep_dir.join(format!("part-0.{}", storage.name()));
        let file = std::fs::File::create(&path).map_err(|e| Error::io(&path, e))?;
        let bad = |e: &dyn std::fmt::Display| Error::Dataset { path: path.clone(), message: format!("cannot write: {e}") };
        if storage == MinariStorage::Arrow {
            let mut w = arrow::ipc::writer::FileWriter::try_new(file, &batch.schema()).map_err(|e| bad(&e))?;
            w.write(&batch).map_err(|e| bad(&e))?;
            w.finish().map_err(|e| bad(&e))?;
        } else {
            let mut w = parquet::arrow::ArrowWriter::try_new(file, batch.schema(), None).map_err(|e| bad(&e))?;
            w.write(&batch).map_err(|e| bad(&e))?;
            w.close().map_err(|e| bad(&e))?;
        }
        let meta = serde_json::json!({"id": i, "total_steps": r.len()}).to_string();
        let p = ep_dir.join("metadata.json");
        std::fs::write(&p, meta).map_err(|e| Error::io(&p, e))?;
        ticker.add(1);
    }
    Ok(())
}

fn write_d4rl(t: &Transitions, eps: &[std::ops::Range<usize>], path: &Path) -> Result<u64> {
    let mut timeout = t.timeout.clone();
    let mut added = 0;
    for r in eps {
        let last = r.end - 1;
        if !t.terminal[last] && !timeout[last] {
            timeout[last] = true;
            added += 1;
        }
    }
    let n = t.len();
    let f = H5File::create(path).map_err(|e| h5_err(path, e))?;
    let root = f.root_group();
    h5_floats(&root, path, "observations", &t.obs, n, Some(t.obs_dim))?;
    h5_floats(&root, path, "actions", &t.action, n, Some(t.act_dim))?;
    h5_floats(&root, path, "rewards", &t.reward, n, None)?;
    h5_floats(&root, path, "next_observations", &t.next_obs, n, Some(t.obs_dim))?;
    h5_bools(&root, path, "terminals", &t.terminal)?;
    h5_bools(&root, path, "timeouts", &timeout)?;
    f.close().map_err(|e| h5_err(path, e))?;
    Ok(added)
}

/// Exports `input` (a uada transition file) to `output` (see the module docs).
pub fn export(input: &Path, output: &Path, opts: &ExportOptions) -> Result<ExportReport> {
    let (t, meta) = crate::data::io::read_transitions(input)?;
    let (t, augmented_left_out) = originals(t);
    if t.is_empty() {
        return Err(Error::Dataset {
            path: input.to_path_buf(),
            message: "has no environment transitions (origin = dataset) to export".into(),
        });
    }
    if opts.format == ExportFormat::Minari && output.exists() {
        return Err(Error::Dataset {
            path: output.to_path_buf(),
            message: "exists; a Minari dataset is written into a new folder (remove it or pass another -o)".into(),
        });
    }
    let (eps, splits) = episodes(&t);
    let mut report =
        ExportReport { episodes: eps.len() as u64, steps: t.len() as u64, augmented_left_out, splits, timeouts_added: 0, dataset_id: None };
    let tmp = TempPath::new(output);
    match opts.format {
        ExportFormat::D4rl => report.timeouts_added = write_d4rl(&t, &eps, tmp.path())?,
        ExportFormat::Minari => {
            let id = dataset_id(opts, &meta, input)?;
            let data = tmp.path().join("data");
            std::fs::create_dir_all(&data).map_err(|e| Error::io(&data, e))?;
            let mut ticker = Ticker::new("episodes", eps.len() as u64, opts.progress);
            match opts.storage {
                MinariStorage::Hdf5 => write_minari_hdf5(&t, &eps, &data.join("main_data.hdf5"), &mut ticker)?,
                s => write_minari_arrow(&t, &eps, &data, s, &mut ticker)?,
            }
            ticker.finish();
            let m = metadata_json(&t, &meta, &id, opts.storage, eps.len());
            let p = data.join("metadata.json");
            std::fs::write(&p, m).map_err(|e| Error::io(&p, e))?;
            report.dataset_id = Some(id);
        }
    }
    tmp.commit()?;
    Ok(report)
}
