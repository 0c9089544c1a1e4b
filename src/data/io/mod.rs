//! Reading and writing transition tables: the streaming reader
//! ([`read`]) and the crash-safe writer with atomic file writes ([`write`]).

pub mod read;
pub mod write;

pub use read::*;
pub use write::*;
