//! The transition table: its schema, the streaming reader and crash-safe
//! writer, direct page decoding, conversion from other formats, and the
//! dataset report.
pub mod schema;
pub mod io;
pub mod pages;
pub mod convert;
pub mod inspect;
