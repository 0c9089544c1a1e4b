//! The transition table: its schema, the streaming reader and crash-safe
//! writer, direct page decoding, conversion from other formats, and the
//! dataset report.
pub mod convert;
pub mod export;
pub mod export_safe;
pub mod inspect;
pub mod io;
pub mod pages;
pub mod schema;
