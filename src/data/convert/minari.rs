//! Minari dataset folders, in each storage Minari 0.5 writes.
//!
//! A folder (or its `data/` subfolder) holds `metadata.json` (the dataset's
//! id, `data_format`, `total_episodes`, the observation and action spaces
//! as serialised JSON, optionally `env_spec` and reference scores) and the
//! episodes in one of three storages:
//!
//! - `hdf5`: `main_data.hdf5`, one group `episode_{id}` per episode
//!   (read in [`super::hdf5`]);
//! - `arrow` / `parquet`: one folder `{id}/` per episode holding Arrow IPC
//!   or Parquet files (every file whose name does not start with `_` or `.`
//!   and is not `metadata.json`) with columns `observations`, `actions`,
//!   `rewards`, `terminations`, `truncations`, all n + 1 rows long: the
//!   last row of everything but `observations` is padding, as Minari's
//!   `ArrowStorage` writes it. The episode's own `metadata.json`, when
//!   present, must say `total_steps` = n.
//!
//! In every storage an episode of n steps has n + 1 observations, and both
//! spaces must be `Box` (uada's transitions are vectors): a `Dict`,
//! `Tuple`, `Discrete` or other space is refused by name, before anything
//! is written.

use super::episodes::EpisodeSink;
use super::*;
use arrow::array::{Array, ArrayRef, BooleanArray, FixedSizeListArray, Float32Array, Float64Array, RecordBatch};

/// What `metadata.json` of a Minari dataset tells.
pub(super) struct MinariMeta {
    pub env: Option<String>,
    pub observation_space: Option<String>,
    pub action_space: Option<String>,
    pub dataset_id: Option<String>,
    pub ref_min_score: Option<f64>,
    pub ref_max_score: Option<f64>,
    /// `hdf5`, `arrow` or `parquet`.
    pub data_format: String,
    pub total_episodes: Option<u64>,
}

/// The folder holding `metadata.json` and the episodes: `root/data` when
/// there is one (a Minari dataset folder), else `root` itself.
pub(super) fn data_dir(root: &Path) -> PathBuf {
    if root.join("data").is_dir() {
        root.join("data")
    } else {
        root.to_path_buf()
    }
}

/// Whether `root` looks like a Minari dataset (a `metadata.json` or a
/// `main_data.hdf5` in its data folder).
pub(super) fn is_minari(root: &Path) -> bool {
    let d = data_dir(root);
    d.join("metadata.json").is_file() || d.join("main_data.hdf5").is_file()
}

/// Refuses a serialised space that is not a `Box`.
fn check_box(path: &Path, key: &str, space: &str) -> Result<()> {
    // Python's json writes unbounded ends as `-Infinity` / `Infinity`,
    // which strict JSON lacks; only `type` is read here.
    let strict = space.replace("-Infinity", "null").replace("Infinity", "null").replace("NaN", "null");
    let v: serde_json::Value =
        serde_json::from_str(&strict).map_err(|e| key_err(path, key, format!("not a serialised Minari space (JSON): {e}")))?;
    match v["type"].as_str() {
        Some("Box") => Ok(()),
        Some(other) => Err(key_err(
            path,
            key,
            format!("is a {other} space; uada reads Box spaces only (flat continuous vectors of observations and actions)"),
        )),
        None => Err(key_err(path, key, "has no `type`; expected a serialised Minari space such as {\"type\": \"Box\", ...}")),
    }
}

pub(super) fn minari_meta(root: &Path) -> Result<MinariMeta> {
    let path = data_dir(root).join("metadata.json");
    let text = std::fs::read_to_string(&path).map_err(|e| Error::Dataset {
        path: path.clone(),
        message: format!("cannot read Minari's metadata.json ({e}); expected it beside the episodes"),
    })?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| Error::Dataset { path: path.clone(), message: format!("not valid JSON: {e}") })?;
    if !v.is_object() {
        return Err(Error::Dataset { path, message: "expected a JSON object (Minari's dataset metadata)".into() });
    }
    // env_spec is itself a JSON document (a string) in Minari's metadata
    let env = match &v["env_spec"] {
        serde_json::Value::String(s) => {
            serde_json::from_str::<serde_json::Value>(s).ok().and_then(|spec| spec["id"].as_str().map(str::to_string))
        }
        serde_json::Value::Object(o) => o.get("id").and_then(|x| x.as_str()).map(str::to_string),
        _ => None,
    };
    let space = |k: &str| -> Result<Option<String>> {
        let s = match &v[k] {
            serde_json::Value::Null => return Ok(None),
            serde_json::Value::String(s) => s.clone(),
            other => other.to_string(),
        };
        check_box(&path, k, &s)?;
        Ok(Some(s))
    };
    let data_format = match &v["data_format"] {
        serde_json::Value::Null => "hdf5".to_string(),
        serde_json::Value::String(s) if ["hdf5", "arrow", "parquet"].contains(&s.as_str()) => s.clone(),
        other => {
            return Err(key_err(&path, "data_format", format!("is {other}; expected \"hdf5\", \"arrow\" or \"parquet\"")));
        }
    };
    Ok(MinariMeta {
        observation_space: space("observation_space")?,
        action_space: space("action_space")?,
        env,
        dataset_id: v["dataset_id"].as_str().map(str::to_string),
        ref_min_score: v["ref_min_score"].as_f64(),
        ref_max_score: v["ref_max_score"].as_f64(),
        data_format,
        total_episodes: v["total_episodes"].as_u64(),
    })
}

/// Converts a Minari folder; returns (rows, 0, episodes, obs_dim, act_dim).
pub(super) fn convert_minari(
    root: &Path,
    m: &MinariMeta,
    output: &Path,
    meta: &DatasetMeta,
    opts: WriteOptions,
) -> Result<(u64, u64, u64, usize, usize)> {
    let dir = data_dir(root);
    let mut sink = EpisodeSink::new(output, meta, opts);
    match m.data_format.as_str() {
        "hdf5" => super::hdf5::minari_episodes(&dir.join("main_data.hdf5"), &mut sink)?,
        format => arrow_episodes(&dir, format, m.total_episodes, &mut sink)?,
    }
    let (rows, episodes, od, ad) = sink.finish(&dir)?;
    Ok((rows, 0, episodes, od, ad))
}

/// The episode ids of an Arrow or Parquet storage: `0..total_episodes`, or
/// the numeric folder names when the metadata does not say.
fn episode_ids(dir: &Path, total: Option<u64>) -> Result<Vec<u64>> {
    if let Some(n) = total {
        return Ok((0..n).collect());
    }
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut ids: Vec<u64> = rd.filter_map(|e| e.ok()).filter_map(|e| e.file_name().to_str()?.parse().ok()).collect();
    ids.sort_unstable();
    Ok(ids)
}

fn arrow_episodes(dir: &Path, format: &str, total: Option<u64>, sink: &mut EpisodeSink) -> Result<()> {
    for id in episode_ids(dir, total)? {
        let ep_dir = dir.join(id.to_string());
        let rd = std::fs::read_dir(&ep_dir).map_err(|e| Error::Dataset {
            path: ep_dir.clone(),
            message: format!("episode {id}'s folder cannot be read ({e}); metadata.json lists {} episodes", total.unwrap_or(0)),
        })?;
        let mut files: Vec<PathBuf> = rd
            .filter_map(|e| e.ok())
            .filter(|e| {
                let name = e.file_name().to_string_lossy().into_owned();
                !(name.starts_with('_') || name.starts_with('.') || name == "metadata.json")
            })
            .map(|e| e.path())
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(Error::Dataset { path: ep_dir, message: format!("no {format} files; expected episode {id}'s data") });
        }
        let mut batches = Vec::new();
        for f in &files {
            batches.extend(read_batches(f, format)?);
        }
        let shown = files[0].clone();
        let mut e = episode_from_batches(&shown, id, &batches)?;
        let steps = e.rew.len();
        if let Ok(text) = std::fs::read_to_string(ep_dir.join("metadata.json")) {
            let p = ep_dir.join("metadata.json");
            let v: serde_json::Value =
                serde_json::from_str(&text).map_err(|err| Error::Dataset { path: p.clone(), message: format!("not valid JSON: {err}") })?;
            if let Some(n) = v["total_steps"].as_u64() {
                if n as usize != steps {
                    return Err(key_err(
                        &p,
                        "total_steps",
                        format!("is {n}, but the episode has {} observations; expected {n} + 1", steps + 1),
                    ));
                }
            }
        }
        e.id = id;
        sink.push(&shown, "", e)?;
    }
    Ok(())
}

fn read_batches(path: &Path, format: &str) -> Result<Vec<RecordBatch>> {
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    let bad =
        |e: &dyn std::fmt::Display| Error::Dataset { path: path.to_path_buf(), message: format!("not a readable {format} file: {e}") };
    if format == "arrow" {
        let r = arrow::ipc::reader::FileReader::try_new(file, None).map_err(|e| bad(&e))?;
        r.collect::<std::result::Result<Vec<_>, _>>().map_err(|e| bad(&e))
    } else {
        let r =
            parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file).and_then(|b| b.build()).map_err(|e| bad(&e))?;
        r.collect::<std::result::Result<Vec<_>, _>>().map_err(|e| bad(&e))
    }
}

/// One column of every batch, concatenated.
fn column<'b>(path: &Path, batches: &'b [RecordBatch], name: &str) -> Result<Vec<&'b ArrayRef>> {
    batches.iter().map(|b| b.column_by_name(name).ok_or_else(|| col_err(path, name, "missing; expected a column with this name"))).collect()
}

/// Floats of a column of numbers or fixed-size lists of numbers, with the width.
fn floats(path: &Path, name: &str, parts: &[&ArrayRef]) -> Result<(Vec<f32>, usize)> {
    let mut out = Vec::new();
    let mut width = 1;
    for a in parts {
        let values: &dyn Array = match a.as_any().downcast_ref::<FixedSizeListArray>() {
            Some(l) => {
                width = l.value_length() as usize;
                l.values().as_ref()
            }
            None => a.as_ref(),
        };
        if let Some(v) = values.as_any().downcast_ref::<Float32Array>() {
            out.extend_from_slice(v.values());
        } else if let Some(v) = values.as_any().downcast_ref::<Float64Array>() {
            out.extend(v.values().iter().map(|&x| x as f32));
        } else {
            return Err(col_err(
                path,
                name,
                format!("has type {}; expected float32 or float64 values (or fixed-size lists of them)", a.data_type()),
            ));
        }
    }
    Ok((out, width))
}

fn bools(path: &Path, name: &str, parts: &[&ArrayRef]) -> Result<Vec<bool>> {
    let mut out = Vec::new();
    for a in parts {
        let b = a
            .as_any()
            .downcast_ref::<BooleanArray>()
            .ok_or_else(|| col_err(path, name, format!("has type {}; expected booleans", a.data_type())))?;
        out.extend((0..b.len()).map(|i| b.is_valid(i) && b.value(i)));
    }
    Ok(out)
}

/// An episode from its n + 1 rows, the last of which pads all but `observations`.
fn episode_from_batches(path: &Path, id: u64, batches: &[RecordBatch]) -> Result<super::episodes::Episode> {
    let (obs, obs_dim) = floats(path, "observations", &column(path, batches, "observations")?)?;
    let (mut act, act_dim) = floats(path, "actions", &column(path, batches, "actions")?)?;
    let (mut rew, rew_w) = floats(path, "rewards", &column(path, batches, "rewards")?)?;
    if rew_w != 1 {
        return Err(col_err(path, "rewards", format!("has width {rew_w}; expected one value per row")));
    }
    let mut term = bools(path, "terminations", &column(path, batches, "terminations")?)?;
    let mut trunc = bools(path, "truncations", &column(path, batches, "truncations")?)?;
    if rew.is_empty() {
        return Err(Error::Dataset { path: path.to_path_buf(), message: format!("episode {id} has no rows; expected n + 1") });
    }
    // Drop the padding row.
    act.truncate(act.len().saturating_sub(act_dim));
    rew.pop();
    term.pop();
    trunc.pop();
    Ok(super::episodes::Episode { id, obs, obs_dim, act, act_dim, rew, term, trunc })
}
