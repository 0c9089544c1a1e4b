//! The reader itself: opening a file (schema, metadata and footer checks)
//! and decoding it one record batch at a time.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};

use arrow::array::RecordBatch;
use arrow::datatypes::SchemaRef;
use parquet::arrow::arrow_reader::{ParquetRecordBatchReader, ParquetRecordBatchReaderBuilder};
use parquet::file::metadata::KeyValue;

use super::columns::decode_batch;
use super::schema_check::{check_schema, parse_meta};
use crate::data::schema::{DatasetMeta, Transitions};
use crate::error::{Error, Result};

/// Rows per record batch when reading.
pub const DEFAULT_BATCH_ROWS: usize = 65_536;

/// Streaming reader over a transition file, one [`Transitions`] block per record batch.
pub struct TransitionReader {
    pub(super) path: PathBuf,
    pub(super) reader: ParquetRecordBatchReader,
    pub(super) meta: DatasetMeta,
    pub(super) obs_dim: usize,
    pub(super) act_dim: usize,
    pub(super) total_rows: u64,
    pub(super) rows_read: u64,
    pub(super) finished: bool,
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
        let builder = ParquetRecordBatchReaderBuilder::try_new(file)
            .map_err(|e| Error::Parquet { path: path.to_path_buf(), message: e.to_string() })?;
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
        let builder =
            ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| Error::Parquet { path: path.clone(), message: e.to_string() })?;
        check_chunks(&path, builder.metadata(), len)?;
        let schema = builder.schema().clone();
        let total_rows = builder.metadata().file_metadata().num_rows().max(0) as u64;

        // Metadata: Parquet key-values first, then Arrow schema metadata.
        let mut kv: BTreeMap<String, String> = schema.metadata().iter().map(|(k, v)| (k.clone(), v.clone())).collect();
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
                    return Err(Error::Parquet { path, message: format!("row group {bad} requested; the file has {}", counts.len()) });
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
            .map_err(|e| Error::Parquet { path: path.clone(), message: e.to_string() })?;
        Ok(TransitionReader { path, reader, meta, obs_dim, act_dim, total_rows, rows_read, finished: false })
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
            reader.collect::<std::result::Result<Vec<_>, _>>().map_err(|e| Error::Parquet { path: path.clone(), message: e.to_string() })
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
                Some(Err(Error::Parquet { path: self.path.clone(), message: format!("after row {}: {e}", self.rows_read) }))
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
            Err(Error::Dataset { path: path.to_path_buf(), message: format!("the file is damaged: its decoder failed with \"{msg}\"") })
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

pub(super) fn open_serialized(path: &Path) -> Result<parquet::file::reader::SerializedFileReader<File>> {
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    parquet::file::reader::SerializedFileReader::new(file).map_err(|e| Error::Parquet { path: path.to_path_buf(), message: e.to_string() })
}
