//! Direct page decoding of transition files in uada's own layout.
//!
//! The Arrow reader turns each `FixedSizeList<Float32>` column into
//! repetition/definition levels, offsets and a values buffer, then checks
//! and copies them into list arrays, and we copy again into
//! [`Transitions`]; for a D4RL-shaped file that is most of the read time.
//! For row groups whose columns are laid out the way [`crate::data::io`]'s
//! writer lays them out (the eight dataset columns, required, data pages
//! v1, values PLAIN or dictionary-encoded, levels RLE), this module reads
//! the decompressed pages itself and writes the values straight into a
//! block's columns, checking as it goes every level against the fixed list
//! width, so a file the Arrow path would reject is rejected here too.
//!
//! Anything else (other encodings, data pages v2, optional columns, the
//! provenance columns) makes [`decode_row_group`] return `Ok(None)` and
//! the caller decodes that row group through the Arrow reader instead.
//! Errors name the file, column, row group and, for values, the row.
//!
//! Files: [`group`] (a row group column by column), [`levels`] (the page
//! encodings) and [`location`] (what errors name).

mod group;
mod levels;
mod location;

pub use group::{decode_row_group, layout_matches, Direct};
