//! `uada convert`: datasets in the field's formats → uada transition Parquet.
//!
//! Formats:
//! - **d4rl** (HDF5): `observations, actions, rewards, terminals, timeouts`,
//!   optional `next_observations`; `infos/*` and other keys are ignored.
//!   Read in row chunks (hyperslabs), so memory stays bounded by the chunk
//!   size whatever the file size; gzip/shuffle-filtered chunked datasets as
//!   h5py writes them are decoded by the pure-Rust `hdf5-reader`.
//! - **minari**: a dataset folder with `data/main_data.hdf5` (groups
//!   `episode_{id}` holding `observations` of n + 1 rows, `actions`,
//!   `rewards`, `terminations`, `truncations`) and `data/metadata.json`.
//! - **npz**: NumPy `.npz` (plain or compressed) with the D4RL keys.
//! - **csv** / **parquet-flat**: flattened columns `obs_0..obs_k,
//!   action_0..action_m, reward, next_obs_0..next_obs_k, terminal, timeout
//!   [, episode, step]`, read with polars.
//!
//! Without `next_observations` (D4RL, npz), `s'` is the next row and rows that
//! have none are dropped, as D4RL's `qlearning_dataset` does: every row whose
//! `timeout` is set (its next row starts another episode) and the file's last
//! row. Flags of kept rows are the source's. Episodes are split after a row
//! with `terminal` or `timeout`; `step` counts rows within an episode.
//!
//! Every error names the file and the key, column or row. The output is
//! written under a temporary name and renamed only when complete.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::io::{Codec, TransitionWriter, WriteOptions};
use crate::schema::{DatasetMeta, Transitions};

/// Input formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Format {
    D4rl,
    Minari,
    Npz,
    Csv,
    ParquetFlat,
}

/// Options of a conversion.
#[derive(Debug, Clone)]
pub struct ConvertOptions {
    /// Input format (detected when `None`).
    pub format: Option<Format>,
    /// Environment name stored in the output's metadata.
    pub env: Option<String>,
    pub row_group_rows: usize,
    pub codec: Codec,
    /// Rows decoded per step of the streaming readers.
    pub chunk_rows: usize,
}

impl Default for ConvertOptions {
    fn default() -> Self {
        ConvertOptions {
            format: None,
            env: None,
            row_group_rows: 128 * 1024,
            codec: Codec::Zstd,
            chunk_rows: 64 * 1024,
        }
    }
}

/// What a conversion did.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ConvertReport {
    pub format: Format,
    pub rows_in: u64,
    pub rows_out: u64,
    /// Rows without a next observation, dropped (D4RL `qlearning_dataset` rule).
    pub rows_dropped: u64,
    pub episodes: u64,
    pub obs_dim: usize,
    pub act_dim: usize,
    /// `s'` was derived from the next row.
    pub derived_next_obs: bool,
}

fn key_err(path: &Path, key: &str, message: impl Into<String>) -> Error {
    Error::Key {
        path: path.to_path_buf(),
        key: key.to_string(),
        message: message.into(),
    }
}

fn col_err(path: &Path, column: &str, message: impl Into<String>) -> Error {
    Error::Column {
        path: path.to_path_buf(),
        column: column.to_string(),
        message: message.into(),
    }
}

/// Detects the format of `input` from its layout, magic bytes and extension.
pub fn detect_format(input: &Path) -> Result<Format> {
    if input.is_dir() {
        if input.join("data").join("main_data.hdf5").is_file() || input.join("main_data.hdf5").is_file() {
            return Ok(Format::Minari);
        }
        return Err(Error::Dataset {
            path: input.to_path_buf(),
            message: "a folder, but not a Minari dataset (no data/main_data.hdf5)".into(),
        });
    }
    let mut magic = [0u8; 8];
    let n = File::open(input)
        .and_then(|mut f| f.read(&mut magic))
        .map_err(|e| Error::io(input, e))?;
    let magic = &magic[..n];
    let ext = input
        .extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    if magic.starts_with(b"\x89HDF\r\n\x1a\n") {
        return Ok(Format::D4rl);
    }
    if magic.starts_with(b"PK") {
        return Ok(Format::Npz);
    }
    if magic.starts_with(b"PAR1") {
        return Ok(Format::ParquetFlat);
    }
    match ext.as_str() {
        "csv" => Ok(Format::Csv),
        "hdf5" | "h5" => Err(Error::Dataset {
            path: input.to_path_buf(),
            message: "not an HDF5 file (bad signature); expected an HDF5 file written by h5py".into(),
        }),
        "npz" => Err(Error::Dataset {
            path: input.to_path_buf(),
            message: "not a NumPy .npz archive (bad signature)".into(),
        }),
        "parquet" => Err(Error::Dataset {
            path: input.to_path_buf(),
            message: "not a Parquet file (bad signature)".into(),
        }),
        _ => Err(Error::Dataset {
            path: input.to_path_buf(),
            message: "cannot tell the format; pass --format d4rl|minari|npz|csv|parquet-flat".into(),
        }),
    }
}

/// A chunk of source rows (flat, row-major).
#[derive(Debug, Default)]
struct Chunk {
    obs: Vec<f32>,
    next_obs: Option<Vec<f32>>,
    action: Vec<f32>,
    reward: Vec<f32>,
    terminal: Vec<bool>,
    timeout: Vec<bool>,
    episode: Option<Vec<u64>>,
    step: Option<Vec<u32>>,
}

/// A table of transitions readable by row ranges.
trait RowSource {
    fn rows(&self) -> usize;
    fn obs_dim(&self) -> usize;
    fn act_dim(&self) -> usize;
    fn has_next_obs(&self) -> bool;
    /// Rows `start..end` of every column.
    fn read(&mut self, start: usize, end: usize) -> Result<Chunk>;
    /// Observation rows `start..end` only.
    fn read_obs(&mut self, start: usize, end: usize) -> Result<Vec<f32>>;
}

fn check_finite(path: &Path, key: &str, values: &[f32], width: usize, row0: usize) -> Result<()> {
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(Error::Row {
            path: path.to_path_buf(),
            column: key.to_string(),
            row: (row0 + i / width.max(1)) as u64,
            message: format!("value is {}; expected a finite number", values[i]),
        });
    }
    Ok(())
}

/// Streams `src` into `w`, deriving `s'` and splitting episodes.
fn assemble(
    path: &Path,
    src: &mut dyn RowSource,
    w: &mut TransitionWriter,
    chunk_rows: usize,
) -> Result<(u64, u64, u64)> {
    let n = src.rows();
    let (od, ad) = (src.obs_dim(), src.act_dim());
    let derive = !src.has_next_obs();
    let mut episode = 0u64;
    let mut step = 0u32;
    let mut episodes = 0u64;
    let mut last_episode: Option<u64> = None;
    let mut dropped = 0u64;
    let mut written = 0u64;
    let mut start = 0;
    while start < n {
        let end = (start + chunk_rows.max(1)).min(n);
        let c = src.read(start, end)?;
        let next: Vec<f32> = match &c.next_obs {
            Some(v) => v.clone(),
            None => {
                let mut v = c.obs[od..].to_vec();
                if end < n {
                    v.extend(src.read_obs(end, end + 1)?);
                }
                v
            }
        };
        let mut out = Transitions::with_capacity(od, ad, end - start);
        for j in 0..end - start {
            let i = start + j;
            let ep = c.episode.as_ref().map_or(episode, |e| e[j]);
            if last_episode != Some(ep) {
                episodes += 1;
                if last_episode.is_some() {
                    step = 0;
                }
                last_episode = Some(ep);
            }
            let st = c.step.as_ref().map_or(step, |s| s[j]);
            let boundary = c.terminal[j] || c.timeout[j];
            let no_next = derive && (c.timeout[j] || i + 1 == n);
            if no_next {
                dropped += 1;
            } else {
                out.push_dataset_row(
                    &c.obs[j * od..(j + 1) * od],
                    &c.action[j * ad..(j + 1) * ad],
                    c.reward[j],
                    &next[j * od..(j + 1) * od],
                    c.terminal[j],
                    c.timeout[j],
                    ep,
                    st,
                );
            }
            if boundary {
                episode += 1;
                step = 0;
            } else {
                step += 1;
            }
        }
        // parents are the output row ids
        let base = written;
        for (k, p) in out.parent.iter_mut().enumerate() {
            *p = base + k as u64;
        }
        written += out.len() as u64;
        w.write(&out)?;
        start = end;
    }
    if written == 0 {
        return Err(Error::Dataset {
            path: path.to_path_buf(),
            message: "no transitions left after conversion; expected at least one".into(),
        });
    }
    Ok((written, dropped, episodes))
}

/// Streams a row source into a new file: `(rows in, obs, act, derived s', (out, dropped, episodes))`.
#[allow(clippy::type_complexity)]
fn write_rows(
    src: &mut dyn RowSource,
    input: &Path,
    output: &Path,
    meta: &DatasetMeta,
    opts: WriteOptions,
    chunk_rows: usize,
) -> Result<(usize, usize, usize, bool, (u64, u64, u64))> {
    let (od, ad, n, derived) = (src.obs_dim(), src.act_dim(), src.rows(), !src.has_next_obs());
    let mut w = TransitionWriter::create(output, meta, od, ad, opts)?;
    let r = assemble(input, src, &mut w, chunk_rows)?;
    w.finish()?;
    Ok((n, od, ad, derived, r))
}

/// Converts `input` into a uada transition file at `output`.
pub fn convert(input: &Path, output: &Path, opts: &ConvertOptions) -> Result<ConvertReport> {
    // A reader library's assertion on damaged input becomes an error naming
    // the input (the output's temporary file is removed as the stack unwinds).
    crate::io::guard_panics(input, || convert_inner(input, output, opts))
}

fn convert_inner(input: &Path, output: &Path, opts: &ConvertOptions) -> Result<ConvertReport> {
    let format = match opts.format {
        Some(f) => f,
        None => detect_format(input)?,
    };
    let mut meta = DatasetMeta {
        env: opts.env.clone().unwrap_or_default(),
        dataset: input
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
        behavior: String::new(),
        ..Default::default()
    };
    meta.extra.insert("uada.source_format".into(), format!("{format:?}").to_lowercase());
    let write_opts = WriteOptions {
        provenance: false,
        codec: opts.codec,
        row_group_rows: opts.row_group_rows,
    };
    let (rows_in, od, ad, derived, (rows_out, dropped, episodes)) = match format {
        Format::D4rl => write_rows(&mut hdf5::D4rlSource::open(input)?, input, output, &meta, write_opts, opts.chunk_rows)?,
        Format::Npz => write_rows(&mut npz::NpzSource::open(input)?, input, output, &meta, write_opts, opts.chunk_rows)?,
        Format::Csv | Format::ParquetFlat => {
            write_rows(&mut flat::FlatSource::open(input, format)?, input, output, &meta, write_opts, opts.chunk_rows)?
        }
        Format::Minari => {
            let m = hdf5::minari_meta(input)?;
            if meta.env.is_empty() {
                meta.env = m.env.unwrap_or_default();
            }
            if let Some(id) = m.dataset_id {
                meta.dataset = id;
            }
            for (k, v) in [("minari.observation_space", m.observation_space), ("minari.action_space", m.action_space)] {
                if let Some(v) = v {
                    meta.extra.insert(k.to_string(), v);
                }
            }
            meta.ref_min_score = m.ref_min_score;
            meta.ref_max_score = m.ref_max_score;
            let r = hdf5::convert_minari(input, output, &meta, write_opts)?;
            (r.0 as usize, r.3, r.4, false, (r.0, 0, r.2))
        }
    };
    Ok(ConvertReport {
        format,
        rows_in: rows_in as u64,
        rows_out,
        rows_dropped: dropped,
        episodes,
        obs_dim: od,
        act_dim: ad,
        derived_next_obs: derived,
    })
}

mod hdf5 {
    //! HDF5 readers (D4RL layout and Minari folders) on `hdf5-reader`.

    use super::*;
    use hdf5_reader::{Datatype, Hdf5File, SliceInfo, SliceInfoElem};

    fn h5_err(path: &Path, e: impl std::fmt::Display) -> Error {
        Error::Dataset {
            path: path.to_path_buf(),
            message: format!("not a readable HDF5 file: {e}"),
        }
    }

    /// Element kind of a dataset.
    #[derive(Debug, Clone, Copy, PartialEq)]
    enum Kind {
        F32,
        F64,
        /// 1-byte integers or an enum over them (h5py's numpy bool).
        Byte,
        Int,
        Other,
    }

    fn kind(dt: &Datatype) -> Kind {
        match dt {
            Datatype::FloatingPoint { size: 4, .. } => Kind::F32,
            Datatype::FloatingPoint { size: 8, .. } => Kind::F64,
            Datatype::FixedPoint { size: 1, .. } => Kind::Byte,
            Datatype::Enum { base, .. } if matches!(**base, Datatype::FixedPoint { size: 1, .. }) => Kind::Byte,
            Datatype::FixedPoint { .. } => Kind::Int,
            Datatype::Bitfield { size: 1, .. } => Kind::Byte,
            _ => Kind::Other,
        }
    }

    fn read_err(path: &Path, key: &str, what: &str, e: impl std::fmt::Display) -> Error {
        key_err(path, key, format!("cannot read {what}: {e}"))
    }

    fn rows_slice(ndim: usize, start: usize, end: usize) -> SliceInfo {
        let mut s = SliceInfo::all(ndim);
        s.selections[0] = SliceInfoElem::Slice {
            start: start as u64,
            end: end as u64,
            step: 1,
        };
        s
    }

    /// One numeric dataset read by row ranges.
    pub(super) struct Column {
        ds: hdf5_reader::Dataset,
        key: String,
        kind: Kind,
        rows: usize,
        width: usize,
    }

    impl Column {
        pub(super) fn open(file: &Hdf5File, path: &Path, key: &str, float: bool) -> Result<Column> {
            let ds = file
                .dataset(key)
                .map_err(|_| key_err(path, key, "missing; expected a dataset with this key"))?;
            let shape: Vec<usize> = ds.shape().iter().map(|&d| d as usize).collect();
            let k = kind(ds.dtype());
            if float && !matches!(k, Kind::F32 | Kind::F64) {
                return Err(key_err(path, key, format!("expected float32 or float64 values, found {:?}", ds.dtype())));
            }
            if !float && k == Kind::Other {
                return Err(key_err(path, key, format!("expected booleans (or 0/1 integers), found {:?}", ds.dtype())));
            }
            let (rows, width) = match shape.as_slice() {
                [n] => (*n, 1),
                [n, w] => (*n, *w),
                other => return Err(key_err(path, key, format!("has shape {other:?}; expected (rows,) or (rows, width)"))),
            };
            Ok(Column {
                ds,
                key: key.to_string(),
                kind: k,
                rows,
                width,
            })
        }

        pub(super) fn floats(&self, path: &Path, start: usize, end: usize) -> Result<Vec<f32>> {
            let sel = rows_slice(self.ds.ndim(), start, end);
            let err = |e| read_err(path, &self.key, &format!("rows {start}..{end}"), e);
            let v: Vec<f32> = match self.kind {
                Kind::F32 => {
                    let a = self.ds.read_slice::<f32>(&sel).map_err(err)?;
                    a.iter().copied().collect()
                }
                _ => {
                    let a = self.ds.read_slice::<f64>(&sel).map_err(err)?;
                    a.iter().map(|&x| x as f32).collect()
                }
            };
            check_finite(path, &self.key, &v, self.width, start)?;
            Ok(v)
        }

        pub(super) fn bools(&self, path: &Path) -> Result<Vec<bool>> {
            let err = |e| read_err(path, &self.key, "all rows", e);
            Ok(match self.kind {
                Kind::Byte => self.ds.read_raw_bytes().map_err(err)?.into_iter().map(|b| b != 0).collect(),
                Kind::Int => self.ds.read_array::<i64>().map_err(err)?.iter().map(|&b| b != 0).collect(),
                Kind::F32 | Kind::F64 => self.ds.read_array::<f64>().map_err(err)?.iter().map(|&b| b != 0.0).collect(),
                Kind::Other => unreachable!("checked at open"),
            })
        }
    }

    /// The D4RL layout.
    pub(super) struct D4rlSource {
        path: PathBuf,
        obs: Column,
        next_obs: Option<Column>,
        action: Column,
        reward: Column,
        terminal: Vec<bool>,
        timeout: Vec<bool>,
    }

    impl D4rlSource {
        pub(super) fn open(path: &Path) -> Result<Self> {
            let file = Hdf5File::open(path).map_err(|e| h5_err(path, e))?;
            let obs = Column::open(&file, path, "observations", true)?;
            let action = Column::open(&file, path, "actions", true)?;
            let reward = Column::open(&file, path, "rewards", true)?;
            let next_obs = match file.dataset("next_observations") {
                Ok(_) => Some(Column::open(&file, path, "next_observations", true)?),
                Err(_) => None,
            };
            let terminals = Column::open(&file, path, "terminals", false)?;
            let timeouts = Column::open(&file, path, "timeouts", false)?;
            let n = obs.rows;
            for c in [Some(&action), Some(&reward), next_obs.as_ref(), Some(&terminals), Some(&timeouts)]
                .into_iter()
                .flatten()
            {
                if c.rows != n {
                    return Err(key_err(path, &c.key, format!("has {} rows; expected {n} like `observations`", c.rows)));
                }
            }
            if reward.width != 1 {
                return Err(key_err(path, "rewards", format!("has width {}; expected one value per row", reward.width)));
            }
            if let Some(no) = &next_obs {
                if no.width != obs.width {
                    return Err(key_err(path, "next_observations", format!("width {} differs from `observations` width {}; expected equal widths", no.width, obs.width)));
                }
            }
            if n == 0 {
                return Err(Error::Dataset { path: path.to_path_buf(), message: "the dataset is empty; expected at least one transition".into() });
            }
            let terminal = terminals.bools(path)?;
            let timeout = timeouts.bools(path)?;
            Ok(D4rlSource { path: path.to_path_buf(), obs, next_obs, action, reward, terminal, timeout })
        }
    }

    impl RowSource for D4rlSource {
        fn rows(&self) -> usize {
            self.obs.rows
        }
        fn obs_dim(&self) -> usize {
            self.obs.width
        }
        fn act_dim(&self) -> usize {
            self.action.width
        }
        fn has_next_obs(&self) -> bool {
            self.next_obs.is_some()
        }
        fn read(&mut self, start: usize, end: usize) -> Result<Chunk> {
            let p = &self.path;
            Ok(Chunk {
                obs: self.obs.floats(p, start, end)?,
                next_obs: match &self.next_obs {
                    Some(c) => Some(c.floats(p, start, end)?),
                    None => None,
                },
                action: self.action.floats(p, start, end)?,
                reward: self.reward.floats(p, start, end)?,
                terminal: self.terminal[start..end].to_vec(),
                timeout: self.timeout[start..end].to_vec(),
                episode: None,
                step: None,
            })
        }
        fn read_obs(&mut self, start: usize, end: usize) -> Result<Vec<f32>> {
            self.obs.floats(&self.path, start, end)
        }
    }

    /// What `data/metadata.json` of a Minari dataset tells.
    pub(super) struct MinariMeta {
        pub env: Option<String>,
        pub observation_space: Option<String>,
        pub action_space: Option<String>,
        pub dataset_id: Option<String>,
        pub ref_min_score: Option<f64>,
        pub ref_max_score: Option<f64>,
    }

    fn data_dir(root: &Path) -> PathBuf {
        if root.join("data").is_dir() {
            root.join("data")
        } else {
            root.to_path_buf()
        }
    }

    pub(super) fn minari_meta(root: &Path) -> Result<MinariMeta> {
        let path = data_dir(root).join("metadata.json");
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| Error::Dataset {
            path: path.clone(),
            message: format!("not valid JSON: {e}"),
        })?;
        // env_spec is itself a JSON document (a string) in Minari's metadata
        let env = match &v["env_spec"] {
            serde_json::Value::String(s) => serde_json::from_str::<serde_json::Value>(s)
                .ok()
                .and_then(|spec| spec["id"].as_str().map(str::to_string)),
            serde_json::Value::Object(o) => o.get("id").and_then(|x| x.as_str()).map(str::to_string),
            _ => None,
        };
        let space = |k: &str| match &v[k] {
            serde_json::Value::Null => None,
            serde_json::Value::String(s) => Some(s.clone()),
            other => Some(other.to_string()),
        };
        Ok(MinariMeta {
            observation_space: space("observation_space"),
            action_space: space("action_space"),
            env,
            dataset_id: v["dataset_id"].as_str().map(str::to_string),
            ref_min_score: v["ref_min_score"].as_f64(),
            ref_max_score: v["ref_max_score"].as_f64(),
        })
    }

    /// Converts a Minari folder; returns (rows, 0, episodes, obs_dim, act_dim).
    pub(super) fn convert_minari(
        root: &Path,
        output: &Path,
        meta: &DatasetMeta,
        opts: WriteOptions,
    ) -> Result<(u64, u64, u64, usize, usize)> {
        let path = data_dir(root).join("main_data.hdf5");
        let file = Hdf5File::open(&path).map_err(|e| h5_err(&path, e))?;
        let root_group = file.root_group().map_err(|e| h5_err(&path, e))?;
        let (groups, _) = root_group.member_names().map_err(|e| h5_err(&path, e))?;
        let mut ids: Vec<(u64, String)> = groups
            .iter()
            .filter_map(|g| g.strip_prefix("episode_").and_then(|i| i.parse().ok()).map(|i| (i, g.clone())))
            .collect();
        ids.sort();
        if ids.is_empty() {
            return Err(Error::Dataset {
                path,
                message: "no `episode_{id}` groups; expected a Minari main_data.hdf5".into(),
            });
        }
        let mut writer: Option<TransitionWriter> = None;
        let mut rows = 0u64;
        let mut dims = (0, 0);
        for (id, g) in &ids {
            let key = |k: &str| format!("{g}/{k}");
            let obs = Column::open(&file, &path, &key("observations"), true)
                .map_err(|e| match file.group(&key("observations")) {
                    Ok(_) => key_err(&path, &key("observations"), "is a group (a dict observation space); expected one array"),
                    Err(_) => e,
                })?;
            let act = Column::open(&file, &path, &key("actions"), true)?;
            let rew = Column::open(&file, &path, &key("rewards"), true)?;
            let term = Column::open(&file, &path, &key("terminations"), false)?;
            let trunc = Column::open(&file, &path, &key("truncations"), false)?;
            let n = act.rows;
            if obs.rows != n + 1 {
                return Err(key_err(&path, &obs.key, format!("has {} rows; expected {} (one more than `actions`)", obs.rows, n + 1)));
            }
            for c in [&rew, &term, &trunc] {
                if c.rows != n {
                    return Err(key_err(&path, &c.key, format!("has {} rows; expected {n} like `actions`", c.rows)));
                }
            }
            if writer.is_none() {
                dims = (obs.width, act.width);
                writer = Some(TransitionWriter::create(output, meta, obs.width, act.width, opts)?);
            } else if (obs.width, act.width) != dims {
                return Err(key_err(&path, &obs.key, format!("widths obs {} / act {} differ from the first episode's {} / {}", obs.width, act.width, dims.0, dims.1)));
            }
            let o = obs.floats(&path, 0, n + 1)?;
            let a = act.floats(&path, 0, n)?;
            let r = rew.floats(&path, 0, n)?;
            let te = term.bools(&path)?;
            let tr = trunc.bools(&path)?;
            let od = obs.width;
            let mut t = Transitions::with_capacity(od, act.width, n);
            for i in 0..n {
                t.push_dataset_row(&o[i * od..(i + 1) * od], &a[i * act.width..(i + 1) * act.width], r[i], &o[(i + 1) * od..(i + 2) * od], te[i], tr[i], *id, i as u32);
            }
            for (k, p) in t.parent.iter_mut().enumerate() {
                *p = rows + k as u64;
            }
            rows += n as u64;
            writer.as_mut().expect("created above").write(&t)?;
        }
        writer.expect("at least one episode").finish()?;
        Ok((rows, 0, ids.len() as u64, dims.0, dims.1))
    }
}

mod npz {
    //! NumPy `.npz` archives with the D4RL keys.

    use super::*;

    /// One `.npy` array, decoded.
    pub(super) struct Npy {
        pub shape: Vec<usize>,
        pub descr: String,
        pub data: Vec<u8>,
    }

    fn parse_npy(path: &Path, key: &str, bytes: Vec<u8>) -> Result<Npy> {
        let bad = |m: &str| key_err(path, key, format!("not a valid .npy array: {m}"));
        if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
            return Err(bad("bad magic"));
        }
        let major = bytes[6];
        let (hlen, hstart) = if major == 1 {
            (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10)
        } else {
            if bytes.len() < 12 {
                return Err(bad("short header"));
            }
            (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12)
        };
        let header = std::str::from_utf8(bytes.get(hstart..hstart + hlen).ok_or_else(|| bad("short header"))?)
            .map_err(|_| bad("header is not text"))?;
        let field = |name: &str| -> Option<&str> {
            let i = header.find(&format!("'{name}'"))?;
            Some(header[i + name.len() + 2..].trim_start().trim_start_matches(':').trim_start())
        };
        let descr = field("descr")
            .and_then(|s| s.strip_prefix('\''))
            .and_then(|s| s.split('\'').next())
            .ok_or_else(|| bad("no descr"))?
            .to_string();
        if field("fortran_order").is_some_and(|s| s.starts_with("True")) {
            return Err(bad("Fortran-ordered arrays are not supported; save with C order"));
        }
        let shape_txt = field("shape")
            .and_then(|s| s.strip_prefix('('))
            .and_then(|s| s.split(')').next())
            .ok_or_else(|| bad("no shape"))?;
        let shape: Vec<usize> = shape_txt
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(|s| s.parse().map_err(|_| bad("bad shape")))
            .collect::<Result<_>>()?;
        let data = bytes[hstart + hlen..].to_vec();
        let elem = descr_size(&descr).ok_or_else(|| key_err(path, key, format!("dtype {descr:?} is not supported")))?;
        let expected = shape.iter().product::<usize>() * elem;
        if data.len() < expected {
            return Err(bad(&format!("{} data bytes, expected {expected}", data.len())));
        }
        Ok(Npy { shape, descr, data })
    }

    fn descr_size(d: &str) -> Option<usize> {
        let t = d.trim_start_matches(['<', '>', '|', '=']);
        let n: usize = t.get(1..)?.parse().ok()?;
        matches!(t.as_bytes().first(), Some(b'f' | b'i' | b'u' | b'b')).then_some(n)
    }

    impl Npy {
        fn rows(&self) -> usize {
            self.shape.first().copied().unwrap_or(0)
        }
        fn width(&self) -> usize {
            self.shape.get(1).copied().unwrap_or(1)
        }
        fn floats(&self, path: &Path, key: &str, start: usize, end: usize) -> Result<Vec<f32>> {
            let w = self.width();
            let (a, b) = (start * w, end * w);
            let v: Vec<f32> = match self.descr.as_str() {
                "<f4" | "=f4" => self.data[a * 4..b * 4].chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect(),
                "<f8" | "=f8" => self.data[a * 8..b * 8]
                    .chunks_exact(8)
                    .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")) as f32)
                    .collect(),
                other => return Err(key_err(path, key, format!("dtype {other:?}; expected float32 or float64 (little-endian)"))),
            };
            check_finite(path, key, &v, w, start)?;
            Ok(v)
        }
        fn bools(&self, path: &Path, key: &str) -> Result<Vec<bool>> {
            let size = descr_size(&self.descr).unwrap_or(1);
            let n = self.shape.iter().product::<usize>();
            match self.descr.trim_start_matches(['<', '|', '=']).as_bytes().first() {
                Some(b'b' | b'i' | b'u') => Ok((0..n).map(|i| self.data[i * size..(i + 1) * size].iter().any(|&x| x != 0)).collect()),
                Some(b'f') => Ok((0..n)
                    .map(|i| self.data[i * size..(i + 1) * size].iter().any(|&x| x != 0 && x != 0x80))
                    .collect()),
                _ => Err(key_err(path, key, format!("dtype {:?}; expected booleans", self.descr))),
            }
        }
    }

    pub(super) struct NpzSource {
        path: PathBuf,
        obs: Npy,
        next_obs: Option<Npy>,
        action: Npy,
        reward: Npy,
        terminal: Vec<bool>,
        timeout: Vec<bool>,
    }

    impl NpzSource {
        pub(super) fn open(path: &Path) -> Result<Self> {
            let file = File::open(path).map_err(|e| Error::io(path, e))?;
            let mut zip = zip::ZipArchive::new(file).map_err(|e| Error::Dataset {
                path: path.to_path_buf(),
                message: format!("not a readable .npz archive: {e}"),
            })?;
            let mut arrays: BTreeMap<String, Npy> = BTreeMap::new();
            for i in 0..zip.len() {
                let mut entry = zip.by_index(i).map_err(|e| Error::Dataset {
                    path: path.to_path_buf(),
                    message: format!("corrupt .npz archive: {e}"),
                })?;
                let name = entry.name().trim_end_matches(".npy").to_string();
                if !["observations", "next_observations", "actions", "rewards", "terminals", "timeouts"].contains(&name.as_str()) {
                    continue;
                }
                let mut bytes = Vec::new();
                entry.read_to_end(&mut bytes).map_err(|e| key_err(path, &name, format!("cannot decompress: {e}")))?;
                arrays.insert(name.clone(), parse_npy(path, &name, bytes)?);
            }
            let mut take = |k: &str| arrays.remove(k).ok_or_else(|| key_err(path, k, "missing; expected an array with this key"));
            let obs = take("observations")?;
            let action = take("actions")?;
            let reward = take("rewards")?;
            let terminals = take("terminals")?;
            let timeouts = take("timeouts")?;
            let next_obs = arrays.remove("next_observations");
            let n = obs.rows();
            for (k, a) in [("actions", Some(&action)), ("rewards", Some(&reward)), ("terminals", Some(&terminals)), ("timeouts", Some(&timeouts)), ("next_observations", next_obs.as_ref())] {
                if let Some(a) = a {
                    if a.rows() != n {
                        return Err(key_err(path, k, format!("has {} rows; expected {n} like `observations`", a.rows())));
                    }
                }
            }
            for (k, a) in [("observations", &obs), ("actions", &action), ("rewards", &reward)] {
                if !a.descr.contains('f') {
                    return Err(key_err(path, k, format!("dtype {:?}; expected float32 or float64", a.descr)));
                }
            }
            if let Some(no) = &next_obs {
                if no.width() != obs.width() {
                    return Err(key_err(path, "next_observations", format!("width {} differs from `observations` width {}; expected equal widths", no.width(), obs.width())));
                }
            }
            if n == 0 {
                return Err(Error::Dataset { path: path.to_path_buf(), message: "the dataset is empty; expected at least one transition".into() });
            }
            let terminal = terminals.bools(path, "terminals")?;
            let timeout = timeouts.bools(path, "timeouts")?;
            Ok(NpzSource { path: path.to_path_buf(), obs, next_obs, action, reward, terminal, timeout })
        }
    }

    impl RowSource for NpzSource {
        fn rows(&self) -> usize {
            self.obs.rows()
        }
        fn obs_dim(&self) -> usize {
            self.obs.width()
        }
        fn act_dim(&self) -> usize {
            self.action.width()
        }
        fn has_next_obs(&self) -> bool {
            self.next_obs.is_some()
        }
        fn read(&mut self, start: usize, end: usize) -> Result<Chunk> {
            let p = &self.path;
            Ok(Chunk {
                obs: self.obs.floats(p, "observations", start, end)?,
                next_obs: match &self.next_obs {
                    Some(a) => Some(a.floats(p, "next_observations", start, end)?),
                    None => None,
                },
                action: self.action.floats(p, "actions", start, end)?,
                reward: self.reward.floats(p, "rewards", start, end)?,
                terminal: self.terminal[start..end].to_vec(),
                timeout: self.timeout[start..end].to_vec(),
                episode: None,
                step: None,
            })
        }
        fn read_obs(&mut self, start: usize, end: usize) -> Result<Vec<f32>> {
            self.obs.floats(&self.path, "observations", start, end)
        }
    }
}

mod flat {
    //! CSV and flat Parquet tables, read with polars.

    use super::*;
    use polars::prelude::*;

    /// The whole table, decoded once (polars reads CSV/Parquet whole).
    pub(super) struct FlatSource {
        all: Chunk,
        od: usize,
        ad: usize,
        rows: usize,
    }

    fn pl_err(path: &Path, e: PolarsError) -> Error {
        Error::Dataset {
            path: path.to_path_buf(),
            message: format!("cannot read the table: {e}"),
        }
    }

    fn numbered(names: &[String], prefix: &str) -> Vec<String> {
        let mut found: Vec<(usize, String)> = names
            .iter()
            .filter_map(|n| n.strip_prefix(prefix).and_then(|k| k.parse::<usize>().ok()).map(|k| (k, n.clone())))
            .collect();
        found.sort();
        found.into_iter().map(|(_, n)| n).collect()
    }

    fn float_column(path: &Path, df: &DataFrame, name: &str) -> Result<Vec<f64>> {
        let col = df.column(name).map_err(|_| col_err(path, name, "missing; expected a numeric column"))?;
        let s = col.as_materialized_series();
        let cast = s.cast(&DataType::Float64).map_err(|e| col_err(path, name, format!("expected numbers: {e}")))?;
        let ca = cast.f64().map_err(|e| pl_err(path, e))?;
        let mut out = Vec::with_capacity(ca.len());
        for (i, v) in ca.iter().enumerate() {
            match v {
                Some(x) if x.is_finite() => out.push(x),
                Some(x) => {
                    return Err(Error::Row { path: path.to_path_buf(), column: name.into(), row: i as u64, message: format!("value is {x}; expected a finite number") })
                }
                None => {
                    let orig = s.get(i).map(|a| a.to_string()).unwrap_or_else(|_| "?".into());
                    return Err(Error::Row {
                        path: path.to_path_buf(),
                        column: name.into(),
                        row: i as u64,
                        message: format!("{orig} is not a number; expected a finite number"),
                    });
                }
            }
        }
        Ok(out)
    }

    fn interleave(path: &Path, df: &DataFrame, names: &[String], rows: usize) -> Result<Vec<f32>> {
        let w = names.len();
        let mut out = vec![0f32; rows * w];
        for (k, n) in names.iter().enumerate() {
            for (i, v) in float_column(path, df, n)?.into_iter().enumerate() {
                out[i * w + k] = v as f32;
            }
        }
        Ok(out)
    }

    fn bool_column(path: &Path, df: &DataFrame, name: &str) -> Result<Vec<bool>> {
        Ok(float_column(path, df, name)?.into_iter().map(|v| v != 0.0).collect())
    }

    impl FlatSource {
        pub(super) fn open(path: &Path, format: Format) -> Result<Self> {
            let df = match format {
                Format::Csv => CsvReadOptions::default()
                    .with_has_header(true)
                    .try_into_reader_with_file_path(Some(path.to_path_buf()))
                    .and_then(|r| r.finish())
                    .map_err(|e| pl_err(path, e))?,
                _ => {
                    let f = File::open(path).map_err(|e| Error::io(path, e))?;
                    ParquetReader::new(f).finish().map_err(|e| pl_err(path, e))?
                }
            };
            let names: Vec<String> = df.get_column_names().iter().map(|s| s.to_string()).collect();
            let obs_names = numbered(&names, "obs_");
            let next_names = numbered(&names, "next_obs_");
            let act_names = numbered(&names, "action_");
            let mut problems = Vec::new();
            if obs_names.is_empty() {
                let hint = if names.iter().any(|n| n == "obs") {
                    " (this looks like a uada transition table already: it has an `obs` column)"
                } else {
                    ""
                };
                problems.push(format!("columns `obs_0..obs_k` missing; expected at least `obs_0`{hint}"));
            }
            if act_names.is_empty() {
                problems.push("columns `action_0..action_m` missing; expected at least `action_0`".to_string());
            }
            if next_names.len() != obs_names.len() {
                problems.push(format!(
                    "{} `next_obs_*` columns but {} `obs_*` columns; expected the same number",
                    next_names.len(),
                    obs_names.len()
                ));
            }
            for (prefix, list) in [("obs_", &obs_names), ("next_obs_", &next_names), ("action_", &act_names)] {
                for (k, n) in list.iter().enumerate() {
                    if *n != format!("{prefix}{k}") {
                        problems.push(format!("column `{prefix}{k}` missing (found `{n}` instead)"));
                        break;
                    }
                }
            }
            for req in ["reward", "terminal", "timeout"] {
                if !names.iter().any(|n| n == req) {
                    problems.push(format!("column `{req}` missing"));
                }
            }
            if !problems.is_empty() {
                return Err(Error::Dataset { path: path.to_path_buf(), message: problems.join("; ") });
            }
            let rows = df.height();
            if rows == 0 {
                return Err(Error::Dataset { path: path.to_path_buf(), message: "the dataset is empty; expected at least one transition".into() });
            }
            let obs = interleave(path, &df, &obs_names, rows)?;
            let next_obs = interleave(path, &df, &next_names, rows)?;
            let action = interleave(path, &df, &act_names, rows)?;
            let reward = float_column(path, &df, "reward")?.into_iter().map(|v| v as f32).collect();
            let terminal = bool_column(path, &df, "terminal")?;
            let timeout = bool_column(path, &df, "timeout")?;
            let ints = |name: &str| -> Result<Option<Vec<u64>>> {
                if !names.iter().any(|n| n == name) {
                    return Ok(None);
                }
                float_column(path, &df, name)?
                    .into_iter()
                    .enumerate()
                    .map(|(i, v)| {
                        if v >= 0.0 && v.fract() == 0.0 {
                            Ok(v as u64)
                        } else {
                            Err(Error::Row { path: path.to_path_buf(), column: name.into(), row: i as u64, message: format!("value {v}; expected a non-negative integer") })
                        }
                    })
                    .collect::<Result<Vec<u64>>>()
                    .map(Some)
            };
            let episode = ints("episode")?;
            let step = ints("step")?.map(|v| v.into_iter().map(|x| x as u32).collect());
            Ok(FlatSource {
                od: obs_names.len(),
                ad: act_names.len(),
                rows,
                all: Chunk {
                    obs,
                    next_obs: Some(next_obs),
                    action,
                    reward,
                    terminal,
                    timeout,
                    episode,
                    step,
                },
            })
        }
    }

    impl RowSource for FlatSource {
        fn rows(&self) -> usize {
            self.rows
        }
        fn obs_dim(&self) -> usize {
            self.od
        }
        fn act_dim(&self) -> usize {
            self.ad
        }
        fn has_next_obs(&self) -> bool {
            true
        }
        fn read(&mut self, start: usize, end: usize) -> Result<Chunk> {
            let (c, od, ad) = (&self.all, self.od, self.ad);
            Ok(Chunk {
                obs: c.obs[start * od..end * od].to_vec(),
                next_obs: c.next_obs.as_ref().map(|n| n[start * od..end * od].to_vec()),
                action: c.action[start * ad..end * ad].to_vec(),
                reward: c.reward[start..end].to_vec(),
                terminal: c.terminal[start..end].to_vec(),
                timeout: c.timeout[start..end].to_vec(),
                episode: c.episode.as_ref().map(|e| e[start..end].to_vec()),
                step: c.step.as_ref().map(|s| s[start..end].to_vec()),
            })
        }
        fn read_obs(&mut self, start: usize, end: usize) -> Result<Vec<f32>> {
            Ok(self.all.obs[start * self.od..end * self.od].to_vec())
        }
    }
}
