//! Where a column chunk is, for the errors that name it.

use std::path::Path;

use crate::error::Error;

/// Where a column chunk is, for errors.
pub(super) struct Where<'a> {
    pub path: &'a Path,
    pub column: &'a str,
    pub group: usize,
    /// The row group's first row in the file.
    pub row0: u64,
}

impl Where<'_> {
    pub(super) fn err(&self, message: impl std::fmt::Display) -> Error {
        Error::Parquet { path: self.path.to_path_buf(), message: format!("column `{}`, row group {}: {message}", self.column, self.group) }
    }
}

pub(super) fn parquet_err(path: &Path, e: parquet::errors::ParquetError) -> Error {
    Error::Parquet { path: path.to_path_buf(), message: e.to_string() }
}
