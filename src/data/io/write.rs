//! The crash-safe Parquet writer of transition tables, and atomic writes.
//!
//! The writer writes to a hidden temporary name beside the target and renames
//! it only in [`TransitionWriter::finish`]; dropping an unfinished writer
//! (an error, a panic) removes the temporary file, so a failed run never
//! leaves a half-written dataset.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow::array::{
    Array, ArrayRef, BooleanArray, DictionaryArray, FixedSizeListArray, Float32Array, RecordBatch, StringArray, UInt32Array, UInt64Array,
    UInt8Array,
};
use arrow::datatypes::{DataType, Field, SchemaRef, UInt8Type};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;

use crate::data::schema::{self, DatasetMeta, Origin, Transitions};
use crate::error::{Error, Result};

/// Parquet compression codec for written files.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Codec {
    #[default]
    Zstd,
    Snappy,
    None,
}

/// Options for [`TransitionWriter`].
#[derive(Debug, Clone, Copy)]
pub struct WriteOptions {
    /// Write the provenance columns.
    pub provenance: bool,
    pub codec: Codec,
    /// Rows per row group.
    pub row_group_rows: usize,
}

impl Default for WriteOptions {
    fn default() -> Self {
        WriteOptions { provenance: false, codec: Codec::Zstd, row_group_rows: 128 * 1024 }
    }
}

/// A path (a file or a folder) that becomes visible only when
/// [`TempPath::commit`] renames it into place.
#[derive(Debug)]
pub struct TempPath {
    tmp: PathBuf,
    target: PathBuf,
    committed: bool,
}

impl TempPath {
    /// Reserves a hidden temporary name beside `target`.
    pub fn new(target: impl AsRef<Path>) -> Self {
        let target = target.as_ref().to_path_buf();
        let name = target.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "out".into());
        let tmp = target.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
        TempPath { tmp, target, committed: false }
    }
    /// The temporary path to write to.
    pub fn path(&self) -> &Path {
        &self.tmp
    }
    /// The final path.
    pub fn target(&self) -> &Path {
        &self.target
    }
    /// Syncs and renames the temporary file onto the target.
    pub fn commit(mut self) -> Result<()> {
        if let Ok(f) = File::open(&self.tmp) {
            f.sync_all().map_err(|e| Error::io(&self.tmp, e))?;
        }
        std::fs::rename(&self.tmp, &self.target).map_err(|e| Error::io(&self.target, e))?;
        self.committed = true;
        Ok(())
    }
}

impl Drop for TempPath {
    fn drop(&mut self) {
        if !self.committed {
            // A folder (a Minari export) goes with everything in it.
            let _ = if self.tmp.is_dir() { std::fs::remove_dir_all(&self.tmp) } else { std::fs::remove_file(&self.tmp) };
        }
    }
}

/// Writes `bytes` to `path` atomically (temporary name, sync, rename).
pub fn write_atomic(path: impl AsRef<Path>, bytes: &[u8]) -> Result<()> {
    let tmp = TempPath::new(path);
    std::fs::write(tmp.path(), bytes).map_err(|e| write_error(tmp.target(), &e.to_string(), bytes.len() as u64, 0))?;
    tmp.commit()
}

/// A failed write of `needed` bytes to `path` (with `before` bytes written
/// to the file earlier): names the path, the cause and the bytes, so a full
/// disk says how much room the write wanted.
pub fn write_error(path: &Path, cause: &str, needed: u64, before: u64) -> Error {
    let earlier = if before > 0 { format!(", after {before} bytes written to it") } else { String::new() };
    Error::Write { path: path.to_path_buf(), message: format!("{cause}; the write needed {needed} bytes{earlier}") }
}

/// CRC-32 (ISO-HDLC, as PNG and zip use): checksums of written files.
pub fn crc32(data: &[u8]) -> u32 {
    crc32fast::hash(data)
}

/// Size and CRC-32 of a whole file.
pub fn file_crc32(path: &Path) -> Result<(u64, u32)> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    Ok((bytes.len() as u64, crc32(&bytes)))
}

/// Crash-safe Parquet writer for transition tables.
pub struct TransitionWriter {
    tmp: TempPath,
    writer: Option<ArrowWriter<File>>,
    schema: SchemaRef,
    opts: WriteOptions,
    obs_dim: usize,
    act_dim: usize,
    rows: u64,
}

impl TransitionWriter {
    /// Starts writing a table of the given widths to (a temporary name beside) `path`.
    pub fn create(path: impl AsRef<Path>, meta: &DatasetMeta, obs_dim: usize, act_dim: usize, opts: WriteOptions) -> Result<Self> {
        let tmp = TempPath::new(path.as_ref());
        let kv = meta.to_key_values(obs_dim, act_dim);
        let schema = Arc::new(
            schema::transition_schema(obs_dim, act_dim, opts.provenance)
                .with_metadata(kv.iter().cloned().collect::<std::collections::HashMap<String, String>>()),
        );
        let compression = match opts.codec {
            Codec::Zstd => Compression::ZSTD(ZstdLevel::try_new(3).expect("valid zstd level")),
            Codec::Snappy => Compression::SNAPPY,
            Codec::None => Compression::UNCOMPRESSED,
        };
        // Float columns are written PLAIN: measured values almost never
        // repeat, so a dictionary only adds a page that falls back after
        // the first megabyte and costs a gather on every read.
        let mut props = WriterProperties::builder();
        for name in [schema::OBS, schema::ACTION, schema::NEXT_OBS] {
            props = props.set_column_dictionary_enabled(
                parquet::schema::types::ColumnPath::from(vec![name.to_string(), "list".into(), "item".into()]),
                false,
            );
        }
        for name in [schema::REWARD, schema::UNCERTAINTY, schema::EPSILON] {
            props = props.set_column_dictionary_enabled(parquet::schema::types::ColumnPath::from(name), false);
        }
        let props = props
            .set_compression(compression)
            .set_max_row_group_row_count(Some(opts.row_group_rows.max(1)))
            .set_key_value_metadata(Some(kv.into_iter().map(|(k, v)| KeyValue::new(k, v)).collect()))
            .build();
        let file = File::create(tmp.path()).map_err(|e| Error::io(tmp.target(), e))?;
        let writer = ArrowWriter::try_new(file, schema.clone(), Some(props))
            .map_err(|e| Error::Parquet { path: tmp.target().to_path_buf(), message: e.to_string() })?;
        Ok(TransitionWriter { tmp, writer: Some(writer), schema, opts, obs_dim, act_dim, rows: 0 })
    }

    /// Rows written so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Appends a block of transitions.
    pub fn write(&mut self, t: &Transitions) -> Result<()> {
        if t.is_empty() {
            return Ok(());
        }
        if t.obs_dim != self.obs_dim || t.act_dim != self.act_dim {
            return Err(Error::Other(format!(
                "{}: block of widths obs {} / act {} does not match the file's obs {} / act {}",
                self.tmp.target().display(),
                t.obs_dim,
                t.act_dim,
                self.obs_dim,
                self.act_dim
            )));
        }
        let batch = to_record_batch(t, &self.schema, self.opts.provenance);
        let writer = self.writer.as_mut().expect("writer open until finish");
        let before = writer.bytes_written() as u64;
        writer.write(&batch).map_err(|e| write_error(self.tmp.target(), &e.to_string(), batch.get_array_memory_size() as u64, before))?;
        self.rows += t.len() as u64;
        Ok(())
    }

    /// Closes the file, syncs it and renames it into place.
    pub fn finish(mut self) -> Result<u64> {
        let writer = self.writer.take().expect("writer open until finish");
        let (before, pending) = (writer.bytes_written() as u64, writer.in_progress_size() as u64);
        writer.close().map_err(|e| write_error(self.tmp.target(), &e.to_string(), pending, before))?;
        let rows = self.rows;
        let TransitionWriter { tmp, .. } = self;
        tmp.commit()?;
        Ok(rows)
    }
}

/// Builds an Arrow record batch for `t` under `schema`.
pub fn to_record_batch(t: &Transitions, schema: &SchemaRef, provenance: bool) -> RecordBatch {
    to_record_batch_reusing(t, schema, provenance, &|_| None)
}

/// [`to_record_batch`], taking a column from `reuse` (by name) instead of
/// building it when `reuse` offers an array of the schema's type and `t`'s
/// length: the Python package hands an input's unchanged columns (action,
/// reward, `s'`, flags) back to pyarrow this way, without copying them.
pub fn to_record_batch_reusing(
    t: &Transitions,
    schema: &SchemaRef,
    provenance: bool,
    reuse: &dyn Fn(&str) -> Option<ArrayRef>,
) -> RecordBatch {
    let list = |values: &[f32], w: usize| -> ArrayRef {
        Arc::new(FixedSizeListArray::new(
            Arc::new(Field::new("item", DataType::Float32, false)),
            w as i32,
            Arc::new(Float32Array::from(values.to_vec())),
            None,
        ))
    };
    let build = |name: &str| -> ArrayRef {
        match name {
            schema::OBS => list(&t.obs, t.obs_dim),
            schema::ACTION => list(&t.action, t.act_dim),
            schema::REWARD => Arc::new(Float32Array::from(t.reward.clone())),
            schema::NEXT_OBS => list(&t.next_obs, t.obs_dim),
            schema::TERMINAL => Arc::new(BooleanArray::from(t.terminal.clone())),
            schema::TIMEOUT => Arc::new(BooleanArray::from(t.timeout.clone())),
            schema::EPISODE => Arc::new(UInt64Array::from(t.episode.clone())),
            schema::STEP => Arc::new(UInt32Array::from(t.step.clone())),
            schema::ORIGIN => {
                let keys = UInt8Array::from(t.origin.iter().map(|&o| o as u8).collect::<Vec<_>>());
                let values = StringArray::from(Origin::ALL.iter().map(|o| o.name()).collect::<Vec<_>>());
                Arc::new(DictionaryArray::<UInt8Type>::try_new(keys, Arc::new(values)).expect("origin codes index the fixed dictionary"))
            }
            schema::PARENT => Arc::new(UInt64Array::from(t.parent.clone())),
            schema::UNCERTAINTY => Arc::new(Float32Array::from(t.uncertainty.clone())),
            schema::EPSILON => Arc::new(Float32Array::from(t.epsilon.clone())),
            schema::GENERATION => Arc::new(UInt32Array::from(t.generation.clone())),
            schema::CRITIC_VERSION => Arc::new(UInt64Array::from(t.critic_version.clone())),
            other => unreachable!("{other} is not a transition column"),
        }
    };
    let cols: Vec<ArrayRef> = schema
        .fields()
        .iter()
        .map(|f| {
            reuse(f.name())
                .filter(|a| a.len() == t.len() && a.null_count() == 0)
                .and_then(|a| as_type(a, f.data_type()))
                .unwrap_or_else(|| build(f.name()))
        })
        .collect();
    debug_assert_eq!(cols.len(), if provenance { 14 } else { 8 });
    RecordBatch::try_new(schema.clone(), cols).expect("columns match the transition schema")
}

/// `a` as an array of type `want` without copying it: itself, or a
/// fixed-size list of the same width and element type whose child field is
/// named differently (pyarrow names it `element` after a Parquet round
/// trip, we `item`), re-wrapped around the same child array.
fn as_type(a: ArrayRef, want: &DataType) -> Option<ArrayRef> {
    if a.data_type() == want {
        return Some(a);
    }
    match (a.data_type(), want) {
        (DataType::FixedSizeList(have, n), DataType::FixedSizeList(field, m)) if n == m && have.data_type() == field.data_type() => {
            let list = a.as_any().downcast_ref::<FixedSizeListArray>()?;
            if list.values().null_count() > 0 && !field.is_nullable() {
                return None;
            }
            Some(Arc::new(FixedSizeListArray::new(field.clone(), *m, list.values().clone(), None)))
        }
        _ => None,
    }
}

/// Writes a whole table in one call.
pub fn write_transitions(path: impl AsRef<Path>, t: &Transitions, meta: &DatasetMeta, opts: WriteOptions) -> Result<u64> {
    let mut w = TransitionWriter::create(path, meta, t.obs_dim, t.act_dim, opts)?;
    let chunk = opts.row_group_rows.max(1);
    let mut start = 0;
    while start < t.len() {
        let end = (start + chunk).min(t.len());
        let mut block = Transitions::with_capacity(t.obs_dim, t.act_dim, end - start);
        for i in start..end {
            block.push_from(t, i);
        }
        w.write(&block)?;
        start = end;
    }
    w.finish()
}
