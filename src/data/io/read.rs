//! The streaming Parquet reader of transition tables.
//!
//! The reader validates the schema once when the file is opened (every
//! missing or mistyped column is reported before any row is decoded) and then
//! decodes one record batch at a time, checking widths, nulls and NaN/Inf
//! with the absolute row number in every error. It accepts the layouts other
//! tools write for the same table: `FixedSizeList`, `List` or `LargeList` of
//! `Float32` or `Float64` for vector columns, `Float32`/`Float64` for
//! `reward`, any integer type for `episode`/`step`; values are stored as f32.


use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};

use arrow::array::{Array, ArrayRef, AsArray, RecordBatch};
use arrow::datatypes::{
    DataType, Float32Type, Float64Type, Int16Type, Int32Type, Int64Type, Int8Type,
    SchemaRef, UInt16Type, UInt32Type, UInt64Type, UInt8Type,
};
use parquet::arrow::arrow_reader::{ParquetRecordBatchReader, ParquetRecordBatchReaderBuilder};
use parquet::file::metadata::KeyValue;

use crate::error::{Error, Result};
use crate::data::schema::{self, DatasetMeta, Origin, Transitions, SCHEMA_VERSION};

/// Rows per record batch when reading.
pub const DEFAULT_BATCH_ROWS: usize = 65_536;

/// Streaming reader over a transition file, one [`Transitions`] block per record batch.
pub struct TransitionReader {
    path: PathBuf,
    reader: ParquetRecordBatchReader,
    meta: DatasetMeta,
    obs_dim: usize,
    act_dim: usize,
    total_rows: u64,
    rows_read: u64,
    finished: bool,
}

/// Which element type a float column holds.
#[derive(Clone, Copy)]
enum FloatKind {
    F32,
    F64,
}

fn float_kind(dt: &DataType) -> Option<FloatKind> {
    match dt {
        DataType::Float32 => Some(FloatKind::F32),
        DataType::Float64 => Some(FloatKind::F64),
        _ => None,
    }
}

/// Checks a vector column's type; returns its fixed width when the type fixes it.
fn check_vector_type(path: &Path, name: &str, dt: &DataType) -> Result<Option<usize>> {
    let bad = || Error::Column {
        path: path.to_path_buf(),
        column: name.to_string(),
        message: format!(
            "expected FixedSizeList<Float32> (or a List of Float32/Float64), found {dt}"
        ),
    };
    match dt {
        DataType::FixedSizeList(f, n) if float_kind(f.data_type()).is_some() => {
            Ok(Some(*n as usize))
        }
        DataType::List(f) | DataType::LargeList(f) if float_kind(f.data_type()).is_some() => {
            Ok(None)
        }
        _ => Err(bad()),
    }
}

impl TransitionReader {
    /// Opens `path` with the default batch size.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        Self::open_with_batch_rows(path, DEFAULT_BATCH_ROWS)
    }

    /// Opens `path`, decoding `batch_rows` rows per block.
    pub fn open_with_batch_rows(path: impl AsRef<Path>, batch_rows: usize) -> Result<Self> {
        Self::open_groups(path, batch_rows, None)
    }

    /// Rows of each row group of a file, in order.
    pub fn row_group_rows(path: impl AsRef<Path>) -> Result<Vec<u64>> {
        let path = path.as_ref();
        guard_panics(path, || Self::row_group_rows_inner(path))
    }

    fn row_group_rows_inner(path: &Path) -> Result<Vec<u64>> {
        let file = File::open(path).map_err(|e| Error::io(path, e))?;
        let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
        let builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| Error::Parquet {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        check_chunks(path, builder.metadata(), len)?;
        Ok(builder.metadata().row_groups().iter().map(|g| g.num_rows().max(0) as u64).collect())
    }

    /// Opens `path` restricted to the given row groups (all when `None`);
    /// row numbers in errors and provenance stay those of the whole file.
    pub fn open_groups(path: impl AsRef<Path>, batch_rows: usize, groups: Option<&[usize]>) -> Result<Self> {
        let p = path.as_ref();
        guard_panics(p, || Self::open_groups_inner(p, batch_rows, groups))
    }

    fn open_groups_inner(path: &Path, batch_rows: usize, groups: Option<&[usize]>) -> Result<Self> {
        let path = path.to_path_buf();
        let file = File::open(&path).map_err(|e| Error::io(&path, e))?;
        let len = file.metadata().map_err(|e| Error::io(&path, e))?.len();
        let builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| {
            Error::Parquet {
                path: path.clone(),
                message: e.to_string(),
            }
        })?;
        check_chunks(&path, builder.metadata(), len)?;
        let schema = builder.schema().clone();
        let total_rows = builder.metadata().file_metadata().num_rows().max(0) as u64;

        // Metadata: Parquet key-values first, then Arrow schema metadata.
        let mut kv: BTreeMap<String, String> = schema
            .metadata()
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        if let Some(list) = builder.metadata().file_metadata().key_value_metadata() {
            for KeyValue { key, value } in list {
                if let Some(v) = value {
                    kv.insert(key.clone(), v.clone());
                }
            }
        }
        kv.remove("ARROW:schema");
        let (meta, meta_dims) = parse_meta(&path, kv)?;

        let (obs_dim, act_dim) = check_schema(&path, &schema, meta_dims)?;
        let mut rows_read = 0u64;
        let builder = match groups {
            None => builder,
            Some(g) => {
                let counts: Vec<u64> = builder.metadata().row_groups().iter().map(|r| r.num_rows().max(0) as u64).collect();
                if let Some(&bad) = g.iter().find(|&&i| i >= counts.len()) {
                    return Err(Error::Parquet {
                        path,
                        message: format!("row group {bad} requested; the file has {}", counts.len()),
                    });
                }
                if g.windows(2).any(|w| w[1] != w[0] + 1) {
                    return Err(Error::Other("row groups must be consecutive".into()));
                }
                rows_read = g.first().map(|&f| counts[..f].iter().sum()).unwrap_or(0);
                builder.with_row_groups(g.to_vec())
            }
        };
        let reader = builder
            .with_batch_size(batch_rows.max(1))
            .build()
            .map_err(|e| Error::Parquet {
                path: path.clone(),
                message: e.to_string(),
            })?;
        Ok(TransitionReader {
            path,
            reader,
            meta,
            obs_dim,
            act_dim,
            total_rows,
            rows_read,
            finished: false,
        })
    }

    /// The file's `uada.*` metadata.
    pub fn meta(&self) -> &DatasetMeta {
        &self.meta
    }
    /// Observation width (0 until known for List-typed files with no metadata).
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    /// Action width (0 until known for List-typed files with no metadata).
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }
    /// Rows the file footer declares.
    pub fn total_rows(&self) -> u64 {
        self.total_rows
    }
    /// The path being read.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The rest of the file as Arrow record batches in the file's own
    /// columns and types (no conversion to [`Transitions`]), after the
    /// schema and metadata checks of [`TransitionReader::open`]; what the
    /// Python package's `uada.read` hands to pyarrow.
    pub fn into_arrow(self) -> Result<(SchemaRef, Vec<RecordBatch>)> {
        use arrow::array::RecordBatchReader as _;
        let TransitionReader { path, reader, .. } = self;
        let schema = reader.schema();
        let batches = guard_panics(&path, || {
            reader.collect::<std::result::Result<Vec<_>, _>>().map_err(|e| Error::Parquet {
                path: path.clone(),
                message: e.to_string(),
            })
        })?;
        Ok((schema, batches))
    }

    fn decode(&mut self, batch: &RecordBatch) -> Result<Transitions> {
        let t = decode_batch(&self.path, batch, self.rows_read, self.obs_dim, self.act_dim)?;
        self.obs_dim = t.obs_dim;
        self.act_dim = t.act_dim;
        self.rows_read += t.len() as u64;
        Ok(t)
    }
}

/// The transitions of one Arrow record batch in the transition schema
/// (with the provenance columns when it has an `origin` column); `source`
/// names the data in errors and `row0` is its first row's number. Widths of
/// 0 are found from the batch. Used by the Parquet reader and by the Python
/// package for batches that come from pyarrow.
pub fn decode_batch(source: &Path, batch: &RecordBatch, row0: u64, obs_dim: usize, act_dim: usize) -> Result<Transitions> {
    let n = batch.num_rows();
    let path = source.to_path_buf();
    let has_provenance = batch.schema().field_with_name(schema::ORIGIN).is_ok();
        let col = |name: &str| -> Result<&ArrayRef> {
            batch.column_by_name(name).ok_or_else(|| Error::Column {
                path: path.clone(),
                column: name.to_string(),
                message: "missing".into(),
            })
        };
        let (obs, od) = vector_column(&path, schema::OBS, col(schema::OBS)?, row0, obs_dim)?;
        // next_obs finds its own width, so a mismatch is reported as one.
        let (next_obs, nd) =
            vector_column(&path, schema::NEXT_OBS, col(schema::NEXT_OBS)?, row0, 0)?;
        if od != nd {
            return Err(Error::Column {
                path,
                column: schema::NEXT_OBS.into(),
                message: format!("width {nd} differs from `obs` width {od}; expected equal widths"),
            });
        }
        let (action, ad) =
            vector_column(&path, schema::ACTION, col(schema::ACTION)?, row0, act_dim)?;
        if od == 0 || ad == 0 {
            return Err(Error::Column {
                path,
                column: if od == 0 { schema::OBS } else { schema::ACTION }.into(),
                message: "width 0; expected at least one element per row".into(),
            });
        }
        let reward = scalar_float(&path, schema::REWARD, col(schema::REWARD)?, row0)?;
        let terminal = bool_column(&path, schema::TERMINAL, col(schema::TERMINAL)?, row0)?;
        let timeout = bool_column(&path, schema::TIMEOUT, col(schema::TIMEOUT)?, row0)?;
        let episode = int_column(&path, schema::EPISODE, col(schema::EPISODE)?, row0)?;
        let step: Vec<u32> = int_column(&path, schema::STEP, col(schema::STEP)?, row0)?
            .into_iter()
            .enumerate()
            .map(|(i, v)| {
                u32::try_from(v).map_err(|_| Error::Row {
                    path: path.clone(),
                    column: schema::STEP.into(),
                    row: row0 + i as u64,
                    message: format!("value {v} does not fit in UInt32"),
                })
            })
            .collect::<Result<_>>()?;

        let mut t = Transitions {
            obs_dim: od,
            act_dim: ad,
            obs,
            action,
            reward,
            next_obs,
            terminal,
            timeout,
            episode,
            step,
            ..Default::default()
        };
        if has_provenance {
            t.origin = origin_column(&path, col(schema::ORIGIN)?, row0)?;
            t.parent = int_column(&path, schema::PARENT, col(schema::PARENT)?, row0)?;
            t.uncertainty =
                scalar_float(&path, schema::UNCERTAINTY, col(schema::UNCERTAINTY)?, row0)?;
            t.epsilon = scalar_float(&path, schema::EPSILON, col(schema::EPSILON)?, row0)?;
            t.generation = int_column(&path, schema::GENERATION, col(schema::GENERATION)?, row0)?
                .into_iter()
                .map(|v| v as u32)
                .collect();
            t.critic_version =
                int_column(&path, schema::CRITIC_VERSION, col(schema::CRITIC_VERSION)?, row0)?;
        } else {
            t.origin = vec![Origin::Dataset; n];
            t.parent = (row0..row0 + n as u64).collect();
            t.uncertainty = vec![0.0; n];
            t.epsilon = vec![0.0; n];
            t.generation = vec![0; n];
            t.critic_version = vec![0; n];
        }
    Ok(t)
}

impl Iterator for TransitionReader {
    type Item = Result<Transitions>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.finished {
            return None;
        }
        let path = self.path.clone();
        let reader = &mut self.reader;
        let next = match guard_panics(&path, || Ok(reader.next())) {
            Ok(n) => n,
            Err(e) => {
                self.finished = true;
                return Some(Err(e));
            }
        };
        match next {
            None => {
                self.finished = true;
                None
            }
            Some(Err(e)) => {
                self.finished = true;
                Some(Err(Error::Parquet {
                    path: self.path.clone(),
                    message: format!("after row {}: {e}", self.rows_read),
                }))
            }
            Some(Ok(batch)) => {
                let r = self.decode(&batch);
                if r.is_err() {
                    self.finished = true;
                }
                Some(r)
            }
        }
    }
}

/// Runs `f`, turning a panic inside a dependency's decoder (an assertion
/// on damaged input) into an error naming `path`. Found by fuzzing: the
/// parquet crate panics on, for example, a dictionary-encoded page without
/// a dictionary.
pub fn guard_panics<T>(path: &Path, f: impl FnOnce() -> Result<T>) -> Result<T> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(panic) => {
            let msg = crate::error::panic_message(panic.as_ref());
            Err(Error::Dataset {
                path: path.to_path_buf(),
                message: format!("the file is damaged: its decoder failed with \"{msg}\""),
            })
        }
    }
}

/// Checks that every column chunk the footer lists lies inside the file.
/// (The parquet crate asserts this while reading and would panic on a
/// damaged footer; found by the `transition_reader` fuzz target.)
fn check_chunks(path: &Path, md: &parquet::file::metadata::ParquetMetaData, file_len: u64) -> Result<()> {
    for (g, rg) in md.row_groups().iter().enumerate() {
        for cc in rg.columns() {
            let start = cc.dictionary_page_offset().unwrap_or_else(|| cc.data_page_offset());
            let len = cc.compressed_size();
            let inside = start >= 0 && len >= 0 && (start as u64).checked_add(len as u64).is_some_and(|end| end <= file_len);
            if !inside {
                return Err(Error::Parquet {
                    path: path.to_path_buf(),
                    message: format!(
                        "row group {g}, column `{}`: the footer puts its data at byte {start}, length {len}, \
                         outside the file's {file_len} bytes; the file is damaged",
                        cc.column_path()
                    ),
                });
            }
        }
    }
    Ok(())
}

/// Reads a whole transition file; an empty dataset is an error.
pub fn read_transitions(path: impl AsRef<Path>) -> Result<(Transitions, DatasetMeta)> {
    let mut reader = TransitionReader::open(path.as_ref())?;
    let mut all: Option<Transitions> = None;
    for block in reader.by_ref() {
        let block = block?;
        match &mut all {
            None => all = Some(block),
            Some(a) => a.extend(&block),
        }
    }
    let all = match all {
        Some(a) if !a.is_empty() => a,
        _ => {
            return Err(Error::Dataset {
                path: path.as_ref().to_path_buf(),
                message: "the dataset is empty; expected at least one transition".into(),
            })
        }
    };
    Ok((all, reader.meta().clone()))
}

/// Decodes a file's row groups `threads` at a time on the current rayon
/// pool and hands the blocks to `each` in file order. Memory in flight is
/// bounded by `threads` row groups; results and errors are those of the
/// sequential reader (row numbers included).
pub fn for_each_block_parallel(
    path: &Path,
    batch_rows: usize,
    threads: usize,
    each: impl FnMut(Transitions) -> Result<()>,
) -> Result<()> {
    for_each_block_recycling(path, batch_rows, threads, || None, each)
}

/// [`for_each_block_parallel`] that decodes into blocks `spare` hands back
/// (ones `each` is done with), so a long read stops allocating (and
/// faulting in) fresh memory for every row group.
///
/// Row groups in the writer's own layout are decoded straight from their
/// pages ([`crate::data::pages`]) and come as one block each; others go through
/// the Arrow reader in blocks of `batch_rows`.
pub fn for_each_block_recycling(
    path: &Path,
    batch_rows: usize,
    threads: usize,
    spare: impl Fn() -> Option<Transitions> + Sync,
    each: impl FnMut(Transitions) -> Result<()>,
) -> Result<()> {
    let direct = direct_reader(path)?;
    blocks_in_parallel(path, batch_rows, threads, direct, spare, each)
}

/// [`for_each_block_parallel`] with every row group through the Arrow
/// reader: the baseline the benchmarks compare page decoding with.
pub fn for_each_block_via_arrow(path: &Path, batch_rows: usize, threads: usize, each: impl FnMut(Transitions) -> Result<()>) -> Result<()> {
    blocks_in_parallel(path, batch_rows, threads, None, || None, each)
}

fn blocks_in_parallel(
    path: &Path,
    batch_rows: usize,
    threads: usize,
    direct: Option<(usize, usize, usize)>,
    spare: impl Fn() -> Option<Transitions> + Sync,
    mut each: impl FnMut(Transitions) -> Result<()>,
) -> Result<()> {
    use rayon::prelude::*;
    let counts = TransitionReader::row_group_rows(path)?;
    let starts: Vec<u64> = counts
        .iter()
        .scan(0u64, |acc, &c| {
            let s = *acc;
            *acc += c;
            Some(s)
        })
        .collect();
    let arrow = |g: usize| TransitionReader::open_groups(path, batch_rows, Some(&[g]))?.collect::<Result<Vec<_>>>();
    let decode = |g: usize| -> Result<Vec<Transitions>> {
        if let Some((od, ad, file_len)) = direct {
            // A reader of its own per task: readers over one `File` share
            // its seek position.
            let block = guard_panics(path, || crate::data::pages::decode_row_group(path, &open_serialized(path)?, g, starts[g], od, ad, file_len, spare()))?;
            if let Some(t) = block {
                return Ok(vec![t]);
            }
        }
        arrow(g)
    };
    let window = threads.max(1);
    let mut start = 0usize;
    while start < counts.len() {
        let end = (start + window).min(counts.len());
        let decoded: Vec<Result<Vec<Transitions>>> = (start..end).into_par_iter().map(decode).collect();
        for blocks in decoded {
            for b in blocks? {
                each(b)?;
            }
        }
        start = end;
    }
    Ok(())
}

/// A reader for [`crate::data::pages`] and the file's widths, when the file is
/// in the writer's own layout (dataset columns only, exactly our Arrow
/// types), with the file's length; `None` sends every row group through
/// the Arrow reader.
fn direct_reader(path: &Path) -> Result<Option<(usize, usize, usize)>> {
    let probe = TransitionReader::open(path)?;
    let (od, ad) = (probe.obs_dim, probe.act_dim);
    if od == 0 || ad == 0 {
        return Ok(None);
    }
    // Exactly the dataset columns (no provenance) with our types.
    let want = schema::transition_schema(od, ad, false);
    let got = arrow::record_batch::RecordBatchReader::schema(&probe.reader);
    let same = got.fields().len() == want.fields().len()
        && got.fields().iter().zip(want.fields()).all(|(a, b)| a.name() == b.name() && a.data_type() == b.data_type() && !a.is_nullable());
    if !same {
        return Ok(None);
    }
    let reader = guard_panics(path, || open_serialized(path))?;
    let file_len = std::fs::metadata(path).map_err(|e| Error::io(path, e))?.len() as usize;
    Ok(crate::data::pages::layout_matches(&reader).then_some((od, ad, file_len)))
}

fn open_serialized(path: &Path) -> Result<parquet::file::reader::SerializedFileReader<File>> {
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    parquet::file::reader::SerializedFileReader::new(file).map_err(|e| Error::Parquet {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

fn parse_meta(path: &Path, mut kv: BTreeMap<String, String>) -> Result<(DatasetMeta, (Option<usize>, Option<usize>))> {
    let bad = |key: &str, v: &str, expected: &str| Error::Dataset {
        path: path.to_path_buf(),
        message: format!("metadata key `{key}` = {v:?}: expected {expected}"),
    };
    if let Some(v) = kv.remove("uada.schema_version") {
        let ver: u32 = v.parse().map_err(|_| bad("uada.schema_version", &v, "an integer"))?;
        if ver > SCHEMA_VERSION {
            return Err(Error::Dataset {
                path: path.to_path_buf(),
                message: format!(
                    "schema version {ver} is newer than this build supports (version {SCHEMA_VERSION})"
                ),
            });
        }
    }
    let mut dim = |key: &str| -> Result<Option<usize>> {
        match kv.remove(key) {
            None => Ok(None),
            Some(v) => v
                .parse::<usize>()
                .map(Some)
                .map_err(|_| bad(key, &v, "a non-negative integer")),
        }
    };
    let obs_dim = dim("uada.obs_dim")?;
    let act_dim = dim("uada.act_dim")?;
    let mut score = |key: &str| -> Result<Option<f64>> {
        match kv.remove(key) {
            None => Ok(None),
            Some(v) => match v.parse::<f64>() {
                Ok(x) if x.is_finite() => Ok(Some(x)),
                _ => Err(bad(key, &v, "a finite number")),
            },
        }
    };
    let ref_min_score = score("uada.ref_min_score")?;
    let ref_max_score = score("uada.ref_max_score")?;
    let meta = DatasetMeta {
        env: kv.remove("uada.env").unwrap_or_default(),
        dataset: kv.remove("uada.dataset").unwrap_or_default(),
        behavior: kv.remove("uada.behavior").unwrap_or_default(),
        ref_min_score,
        ref_max_score,
        extra: kv,
    };
    Ok((meta, (obs_dim, act_dim)))
}

/// Checks that every core column exists with an accepted type; returns the widths known so far.
fn check_schema(
    path: &Path,
    schema: &SchemaRef,
    meta_dims: (Option<usize>, Option<usize>),
) -> Result<(usize, usize)> {
    let mut problems = Vec::new();
    let field = |name: &str| schema.field_with_name(name).ok();
    let mut widths = [None, None, None];
    for (i, name) in [schema::OBS, schema::NEXT_OBS, schema::ACTION].iter().enumerate() {
        match field(name) {
            None => problems.push(format!(
                "column `{name}`: missing; expected FixedSizeList<Float32>"
            )),
            Some(f) => match check_vector_type(path, name, f.data_type()) {
                Ok(w) => widths[i] = w,
                Err(e) => problems.push(strip_path(path, e)),
            },
        }
    }
    for name in [schema::REWARD] {
        match field(name) {
            None => problems.push(format!("column `{name}`: missing; expected Float32")),
            Some(f) if float_kind(f.data_type()).is_none() => problems.push(format!(
                "column `{name}`: expected Float32, found {}",
                f.data_type()
            )),
            _ => {}
        }
    }
    for name in [schema::TERMINAL, schema::TIMEOUT] {
        match field(name) {
            None => problems.push(format!("column `{name}`: missing; expected Boolean")),
            Some(f) if f.data_type() != &DataType::Boolean => problems.push(format!(
                "column `{name}`: expected Boolean, found {}",
                f.data_type()
            )),
            _ => {}
        }
    }
    for name in [schema::EPISODE, schema::STEP] {
        match field(name) {
            None => problems.push(format!("column `{name}`: missing; expected an unsigned integer")),
            Some(f) if !f.data_type().is_integer() => problems.push(format!(
                "column `{name}`: expected an unsigned integer (UInt64/UInt32), found {}",
                f.data_type()
            )),
            _ => {}
        }
    }
    if let (Some(o), Some(n)) = (widths[0], widths[1]) {
        if o != n {
            problems.push(format!(
                "column `next_obs`: width {n} differs from `obs` width {o}; expected equal widths"
            ));
        }
    }
    let obs_dim = widths[0].or(meta_dims.0).unwrap_or(0);
    let act_dim = widths[2].or(meta_dims.1).unwrap_or(0);
    if let (Some(m), Some(w)) = (meta_dims.0, widths[0]) {
        if m != w {
            problems.push(format!("metadata `uada.obs_dim` = {m} but column `obs` has width {w}"));
        }
    }
    if let (Some(m), Some(w)) = (meta_dims.1, widths[2]) {
        if m != w {
            problems.push(format!("metadata `uada.act_dim` = {m} but column `action` has width {w}"));
        }
    }
    if problems.is_empty() {
        Ok((obs_dim, act_dim))
    } else {
        Err(Error::Dataset {
            path: path.to_path_buf(),
            message: problems.join("; "),
        })
    }
}

fn strip_path(path: &Path, e: Error) -> String {
    let s = e.to_string();
    let prefix = format!("{}: ", path.display());
    s.strip_prefix(&prefix).map(str::to_string).unwrap_or(s)
}

fn push_floats(
    path: &Path,
    name: &str,
    values: &dyn Array,
    width: usize,
    row0: u64,
    out: &mut Vec<f32>,
) -> Result<()> {
    let start = out.len();
    if values.null_count() > 0 {
        let i = (0..values.len()).find(|&i| values.is_null(i)).unwrap_or(0);
        return Err(Error::Row {
            path: path.to_path_buf(),
            column: name.into(),
            row: row0 + (i / width.max(1)) as u64,
            message: "null value; expected a finite number".into(),
        });
    }
    match values.data_type() {
        DataType::Float32 => out.extend_from_slice(values.as_primitive::<Float32Type>().values()),
        DataType::Float64 => out.extend(
            values
                .as_primitive::<Float64Type>()
                .values()
                .iter()
                .map(|&v| v as f32),
        ),
        other => {
            return Err(Error::Column {
                path: path.to_path_buf(),
                column: name.into(),
                message: format!("expected Float32 values, found {other}"),
            })
        }
    }
    schema::check_finite(path, name, &out[start..], width, row0)
}

/// Decodes a vector column into a flat row-major buffer and its width.
fn vector_column(
    path: &Path,
    name: &str,
    array: &ArrayRef,
    row0: u64,
    known_width: usize,
) -> Result<(Vec<f32>, usize)> {
    let n = array.len();
    if array.null_count() > 0 {
        let i = (0..n).find(|&i| array.is_null(i)).unwrap_or(0);
        return Err(Error::Row {
            path: path.to_path_buf(),
            column: name.into(),
            row: row0 + i as u64,
            message: "null value; expected a list of numbers".into(),
        });
    }
    let mut out = Vec::new();
    match array.data_type() {
        DataType::FixedSizeList(_, w) => {
            let w = *w as usize;
            let list = array.as_fixed_size_list();
            let values = list.values().slice(list.offset() * w, n * w);
            out.reserve(n * w);
            push_floats(path, name, values.as_ref(), w, row0, &mut out)?;
            Ok((out, w))
        }
        DataType::List(_) | DataType::LargeList(_) => {
            let (offsets, values): (Vec<usize>, ArrayRef) = match array.data_type() {
                DataType::List(_) => {
                    let l = array.as_list::<i32>();
                    (l.value_offsets().iter().map(|&o| o as usize).collect(), l.values().clone())
                }
                _ => {
                    let l = array.as_list::<i64>();
                    (l.value_offsets().iter().map(|&o| o as usize).collect(), l.values().clone())
                }
            };
            let mut width = known_width;
            for i in 0..n {
                let len = offsets[i + 1] - offsets[i];
                if width == 0 {
                    width = len;
                }
                if len != width {
                    return Err(Error::Row {
                        path: path.to_path_buf(),
                        column: name.into(),
                        row: row0 + i as u64,
                        message: format!("has {len} elements; expected {width} like the other rows"),
                    });
                }
            }
            let values = values.slice(offsets[0], offsets[n] - offsets[0]);
            push_floats(path, name, values.as_ref(), width, row0, &mut out)?;
            Ok((out, width))
        }
        other => Err(Error::Column {
            path: path.to_path_buf(),
            column: name.into(),
            message: format!("expected FixedSizeList<Float32>, found {other}"),
        }),
    }
}

fn scalar_float(path: &Path, name: &str, array: &ArrayRef, row0: u64) -> Result<Vec<f32>> {
    let mut out = Vec::with_capacity(array.len());
    push_floats(path, name, array.as_ref(), 1, row0, &mut out)?;
    Ok(out)
}

fn bool_column(path: &Path, name: &str, array: &ArrayRef, row0: u64) -> Result<Vec<bool>> {
    let b = array.as_boolean_opt().ok_or_else(|| Error::Column {
        path: path.to_path_buf(),
        column: name.into(),
        message: format!("expected Boolean, found {}", array.data_type()),
    })?;
    if b.null_count() > 0 {
        let i = (0..b.len()).find(|&i| b.is_null(i)).unwrap_or(0);
        return Err(Error::Row {
            path: path.to_path_buf(),
            column: name.into(),
            row: row0 + i as u64,
            message: "null value; expected true or false".into(),
        });
    }
    Ok(b.iter().map(|v| v.unwrap_or(false)).collect())
}

fn int_column(path: &Path, name: &str, array: &ArrayRef, row0: u64) -> Result<Vec<u64>> {
    if array.null_count() > 0 {
        let i = (0..array.len()).find(|&i| array.is_null(i)).unwrap_or(0);
        return Err(Error::Row {
            path: path.to_path_buf(),
            column: name.into(),
            row: row0 + i as u64,
            message: "null value; expected a non-negative integer".into(),
        });
    }
    macro_rules! unsigned {
        ($t:ty) => {
            array.as_primitive::<$t>().values().iter().map(|&v| v as u64).collect()
        };
    }
    macro_rules! signed {
        ($t:ty) => {{
            let vals = array.as_primitive::<$t>().values();
            if let Some(i) = vals.iter().position(|&v| v < 0) {
                return Err(Error::Row {
                    path: path.to_path_buf(),
                    column: name.into(),
                    row: row0 + i as u64,
                    message: format!("value {} is negative; expected a non-negative integer", vals[i]),
                });
            }
            vals.iter().map(|&v| v as u64).collect()
        }};
    }
    Ok(match array.data_type() {
        DataType::UInt8 => unsigned!(UInt8Type),
        DataType::UInt16 => unsigned!(UInt16Type),
        DataType::UInt32 => unsigned!(UInt32Type),
        DataType::UInt64 => unsigned!(UInt64Type),
        DataType::Int8 => signed!(Int8Type),
        DataType::Int16 => signed!(Int16Type),
        DataType::Int32 => signed!(Int32Type),
        DataType::Int64 => signed!(Int64Type),
        other => {
            return Err(Error::Column {
                path: path.to_path_buf(),
                column: name.into(),
                message: format!("expected an unsigned integer, found {other}"),
            })
        }
    })
}

fn origin_column(path: &Path, array: &ArrayRef, row0: u64) -> Result<Vec<Origin>> {
    let bad_type = || Error::Column {
        path: path.to_path_buf(),
        column: schema::ORIGIN.into(),
        message: format!(
            "expected Dictionary<UInt8, Utf8> of dataset/uada/gaussian/adversarial, found {}",
            array.data_type()
        ),
    };
    let names: Vec<Option<String>> = match array.data_type() {
        DataType::Dictionary(_, _) => {
            let dict = array.as_any_dictionary_opt().ok_or_else(bad_type)?;
            let values = dict.values().as_string_opt::<i32>().ok_or_else(bad_type)?;
            let keys = dict.normalized_keys();
            (0..array.len())
                .map(|i| (!array.is_null(i)).then(|| values.value(keys[i]).to_string()))
                .collect()
        }
        DataType::Utf8 => array
            .as_string::<i32>()
            .iter()
            .map(|v| v.map(str::to_string))
            .collect(),
        DataType::UInt8 => {
            let a = array.as_primitive::<UInt8Type>();
            (0..a.len())
                .map(|i| {
                    (!a.is_null(i)).then(|| {
                        Origin::ALL
                            .get(a.value(i) as usize)
                            .map(|o| o.name().to_string())
                            .unwrap_or_else(|| format!("code {}", a.value(i)))
                    })
                })
                .collect()
        }
        _ => return Err(bad_type()),
    };
    names
        .into_iter()
        .enumerate()
        .map(|(i, name)| {
            name.as_deref().and_then(Origin::from_name).ok_or_else(|| Error::Row {
                path: path.to_path_buf(),
                column: schema::ORIGIN.into(),
                row: row0 + i as u64,
                message: format!(
                    "value {:?}; expected one of dataset, uada, gaussian, adversarial",
                    name.unwrap_or_else(|| "null".into())
                ),
            })
        })
        .collect()
}
