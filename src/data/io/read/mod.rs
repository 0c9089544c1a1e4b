//! The streaming Parquet reader of transition tables.
//!
//! The reader validates the schema once when the file is opened (every
//! missing or mistyped column is reported before any row is decoded) and then
//! decodes one record batch at a time, checking widths, nulls and NaN/Inf
//! with the absolute row number in every error. It accepts the layouts other
//! tools write for the same table: `FixedSizeList`, `List` or `LargeList` of
//! `Float32` or `Float64` for vector columns, `Float32`/`Float64` for
//! `reward`, any integer type for `episode`/`step`; values are stored as f32.
//!
//! Files: [`reader`] (the reader), [`schema_check`] (the checks on open),
//! [`columns`] (column decoding) and [`blocks`] (parallel whole-file reads).

mod blocks;
mod columns;
mod reader;
mod schema_check;

pub use blocks::{for_each_block_parallel, for_each_block_recycling, for_each_block_via_arrow};
pub use columns::decode_batch;
pub use reader::{guard_panics, read_transitions, TransitionReader, DEFAULT_BATCH_ROWS};
