//! `uada convert`: datasets in the field's formats → uada transition Parquet.
//!
//! Formats:
//! - **d4rl** (HDF5): `observations, actions, rewards, terminals, timeouts`,
//!   optional `next_observations`; `infos/*` and other keys are ignored.
//!   Read in row chunks (hyperslabs), so memory stays bounded by the chunk
//!   size whatever the file size; gzip/shuffle-filtered chunked datasets as
//!   h5py writes them are decoded by the pure-Rust `hdf5-reader`.
//! - **minari**: a Minari 0.5 dataset folder (`data/metadata.json` and the
//!   episodes in its HDF5, Arrow or Parquet storage; see [`minari`]), each
//!   episode `observations` of n + 1 rows, `actions`, `rewards`,
//!   `terminations`, `truncations`, with Box spaces only.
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

use crate::data::schema::DatasetRow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use crate::data::io::{Codec, TransitionWriter, WriteOptions};
use crate::data::schema::{DatasetMeta, Transitions};
use crate::error::{Error, Result};

/// Input formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Format {
    D4rl,
    Minari,
    Npz,
    Csv,
    ParquetFlat,
}

impl Format {
    /// Every format, in the order `--help` lists them.
    pub const ALL: [Format; 5] = [Format::D4rl, Format::Minari, Format::Npz, Format::Csv, Format::ParquetFlat];

    /// The name the CLI and the Python package spell it with.
    pub fn name(self) -> &'static str {
        match self {
            Format::D4rl => "d4rl",
            Format::Minari => "minari",
            Format::Npz => "npz",
            Format::Csv => "csv",
            Format::ParquetFlat => "parquet-flat",
        }
    }

    /// The format named `name` (case-insensitive).
    pub fn from_name(name: &str) -> Option<Format> {
        Format::ALL.into_iter().find(|f| f.name().eq_ignore_ascii_case(name))
    }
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
    /// Show elapsed time and time left ([`crate::progress::Ticker`]).
    pub progress: bool,
}

impl Default for ConvertOptions {
    fn default() -> Self {
        ConvertOptions { format: None, env: None, row_group_rows: 128 * 1024, codec: Codec::Zstd, chunk_rows: 64 * 1024, progress: false }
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
    Error::Key { path: path.to_path_buf(), key: key.to_string(), message: message.into() }
}

fn col_err(path: &Path, column: &str, message: impl Into<String>) -> Error {
    Error::Column { path: path.to_path_buf(), column: column.to_string(), message: message.into() }
}

/// Detects the format of `input` from its layout, magic bytes and extension.
pub fn detect_format(input: &Path) -> Result<Format> {
    if input.is_dir() {
        if minari::is_minari(input) {
            return Ok(Format::Minari);
        }
        return Err(Error::Dataset {
            path: input.to_path_buf(),
            message: "a folder, but not a Minari dataset (no data/metadata.json or data/main_data.hdf5)".into(),
        });
    }
    let mut magic = [0u8; 8];
    let n = File::open(input).and_then(|mut f| f.read(&mut magic)).map_err(|e| Error::io(input, e))?;
    let magic = &magic[..n];
    let ext = input.extension().map(|e| e.to_string_lossy().to_lowercase()).unwrap_or_default();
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
        "npz" => Err(Error::Dataset { path: input.to_path_buf(), message: "not a NumPy .npz archive (bad signature)".into() }),
        "parquet" => Err(Error::Dataset { path: input.to_path_buf(), message: "not a Parquet file (bad signature)".into() }),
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

/// [`schema::check_finite`] with a `usize` first row.
fn check_finite(path: &Path, key: &str, values: &[f32], width: usize, row0: usize) -> Result<()> {
    crate::data::schema::check_finite(path, key, values, width, row0 as u64)
}

/// Streams `src` into `w`, deriving `s'` and splitting episodes.
fn assemble(path: &Path, src: &mut dyn RowSource, w: &mut TransitionWriter, chunk_rows: usize, progress: bool) -> Result<(u64, u64, u64)> {
    let n = src.rows();
    let mut ticker = crate::progress::Ticker::new("rows", n as u64, progress);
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
                out.push_dataset_row(DatasetRow {
                    obs: &c.obs[j * od..(j + 1) * od],
                    action: &c.action[j * ad..(j + 1) * ad],
                    reward: c.reward[j],
                    next_obs: &next[j * od..(j + 1) * od],
                    terminal: c.terminal[j],
                    timeout: c.timeout[j],
                    episode: ep,
                    step: st,
                });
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
        ticker.set(end as u64);
    }
    ticker.finish();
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
    (chunk_rows, progress): (usize, bool),
) -> Result<(usize, usize, usize, bool, (u64, u64, u64))> {
    let (od, ad, n, derived) = (src.obs_dim(), src.act_dim(), src.rows(), !src.has_next_obs());
    let mut w = TransitionWriter::create(output, meta, od, ad, opts)?;
    let r = assemble(input, src, &mut w, chunk_rows, progress)?;
    w.finish()?;
    Ok((n, od, ad, derived, r))
}

/// Converts `input` into a uada transition file at `output`.
pub fn convert(input: &Path, output: &Path, opts: &ConvertOptions) -> Result<ConvertReport> {
    // A reader library's assertion on damaged input becomes an error naming
    // the input (the output's temporary file is removed as the stack unwinds).
    crate::data::io::guard_panics(input, || convert_inner(input, output, opts))
}

fn convert_inner(input: &Path, output: &Path, opts: &ConvertOptions) -> Result<ConvertReport> {
    let format = match opts.format {
        Some(f) => f,
        None => detect_format(input)?,
    };
    let mut meta = DatasetMeta {
        env: opts.env.clone().unwrap_or_default(),
        dataset: input.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
        behavior: String::new(),
        ..Default::default()
    };
    meta.extra.insert("uada.source_format".into(), format!("{format:?}").to_lowercase());
    let write_opts = WriteOptions { provenance: false, codec: opts.codec, row_group_rows: opts.row_group_rows };
    if format != Format::Minari {
        meta.fill_d4rl_reference();
    }
    let (rows_in, od, ad, derived, (rows_out, dropped, episodes)) = match format {
        Format::D4rl => {
            write_rows(&mut hdf5::D4rlSource::open(input)?, input, output, &meta, write_opts, (opts.chunk_rows, opts.progress))?
        }
        Format::Npz => write_rows(&mut npz::NpzSource::open(input)?, input, output, &meta, write_opts, (opts.chunk_rows, opts.progress))?,
        Format::Csv | Format::ParquetFlat => {
            write_rows(&mut flat::FlatSource::open(input, format)?, input, output, &meta, write_opts, (opts.chunk_rows, opts.progress))?
        }
        Format::Minari => {
            let m = minari::minari_meta(input)?;
            if meta.env.is_empty() {
                meta.env = m.env.clone().unwrap_or_default();
            }
            if let Some(id) = m.dataset_id.clone() {
                meta.dataset = id;
            }
            for (k, v) in [("minari.observation_space", &m.observation_space), ("minari.action_space", &m.action_space)] {
                if let Some(v) = v {
                    meta.extra.insert(k.to_string(), v.clone());
                }
            }
            meta.extra.insert("minari.data_format".into(), m.data_format.clone());
            meta.ref_min_score = m.ref_min_score;
            meta.ref_max_score = m.ref_max_score;
            meta.fill_d4rl_reference();
            let r = minari::convert_minari(input, &m, output, &meta, write_opts)?;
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

mod hdf5;

mod minari;

mod episodes;

mod npz;

mod flat;
