//! The library's error type.
//!
//! Every variant carries enough context (file, column, row, key) that the
//! message alone tells a user what to fix. `main` prints the chain and exits
//! non-zero; the library never panics on bad input.

use std::path::PathBuf;

/// Errors raised by the uada library.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An I/O failure on a named file.
    #[error("{path}: {error}")]
    Io {
        path: PathBuf,
        // in the message, and so not also a `source()`: a printed chain
        // (`{:#}`) would repeat it
        error: std::io::Error,
    },
    /// A file that could not be written (a full disk, a size limit): what
    /// failed and how many bytes the write needed.
    #[error("{path}: could not be written: {message}")]
    Write { path: PathBuf, message: String },
    /// A Parquet file that cannot be decoded (truncated, corrupt, not Parquet).
    #[error("{path}: not a readable Parquet file: {message}")]
    Parquet { path: PathBuf, message: String },
    /// A column is absent, mistyped or holds values outside the schema.
    #[error("{path}: column `{column}`: {message}")]
    Column { path: PathBuf, column: String, message: String },
    /// A key (HDF5 dataset, .npz array) is absent or holds the wrong thing.
    #[error("{path}: key `{key}`: {message}")]
    Key { path: PathBuf, key: String, message: String },
    /// A bad value at a specific row.
    #[error("{path}: column `{column}`, row {row}: {message}")]
    Row { path: PathBuf, column: String, row: u64, message: String },
    /// A dataset with no usable rows or inconsistent metadata.
    #[error("{path}: {message}")]
    Dataset { path: PathBuf, message: String },
    /// A pipeline or command configuration problem; one line per problem.
    #[error("{}", .problems.join("\n"))]
    Config { problems: Vec<String> },
    /// An environment that cannot be made or stepped (the Gymnasium bridge).
    #[error("environment `{env}`: {message}")]
    Env { env: String, message: String },
    /// A checkpoint that cannot be read or does not match.
    #[error("{path}: checkpoint: {message}")]
    Checkpoint { path: PathBuf, message: String },
    /// A pipeline stage failed; the stage name is kept for the report.
    #[error("stage `{stage}` failed: {cause}")]
    Stage {
        stage: String,
        // in the message, not also a `source()` (see `Io`)
        cause: Box<Error>,
    },
    /// Anything else, with a message.
    #[error("{0}")]
    Other(String),
}

/// Result alias used across the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// Wraps an `std::io::Error` with the path it concerns.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io { path: path.into(), error: source }
    }

    /// A single configuration problem.
    pub fn config(problem: impl Into<String>) -> Self {
        Error::Config { problems: vec![problem.into()] }
    }
}

/// The message a panic carried (`panic!` with a string or a format), for
/// reporting a caught panic as an error.
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<String>()
        .cloned()
        .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "unknown panic".into())
}
