//! What a run does with its folder when something is there already.
//!
//! A run folder is new, continued on request (`--resume`) or replaced on
//! request (`--overwrite`); it is never replaced silently:
//!
//! - a folder holding a finished or unfinished run, without either flag,
//!   is refused, naming both;
//! - `--overwrite` moves the earlier run's files into the sibling folder
//!   `X.old-N` (the first free N) before the new run starts, so nothing is
//!   deleted;
//! - `--resume` on a finished run reports it and returns its summary
//!   without writing a byte.
//!
//! The checks run under the folder's lock ([`crate::lock::FolderLock`]),
//! taken by [`super::plan::Plan::new`] before the dataset is read.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::lock::LOCK_FILE;

/// Files and folders a run writes; any of them makes a folder a run's.
/// (A TensorBoard folder alone is not: it holds no result.)
const RUN_FILES: [&str; 6] = ["summary.json", "metrics.jsonl", "checkpoint.safetensors", "checkpoints", "augmented.parquet", "replay"];

/// The summary.json of the finished run in `dir`, if it holds one: a
/// summary without `interrupted_at` and no checkpoints left.
pub fn finished_run(dir: &Path) -> Option<serde_json::Value> {
    let json = std::fs::read(dir.join("summary.json")).ok()?;
    let summary: serde_json::Value = serde_json::from_slice(&json).ok()?;
    let done = summary.get("interrupted_at").is_none_or(serde_json::Value::is_null) && summary.get("steps").is_some();
    (done && !dir.join("checkpoints").exists()).then_some(summary)
}

/// What `dir` holds, in words, when it holds a run's files.
pub fn held_run(dir: &Path) -> Option<String> {
    if let Some(s) = finished_run(dir) {
        return Some(format!("a finished run (seed {}, {} steps)", s["seed"], s["steps"]));
    }
    if dir.join("checkpoints").is_dir() {
        return Some("an unfinished run (its checkpoints)".into());
    }
    let found: Vec<&str> = RUN_FILES.iter().copied().filter(|f| dir.join(f).exists()).collect();
    (!found.is_empty()).then(|| format!("the files of a run ({})", found.join(", ")))
}

/// The first `X.old-N` beside `dir` that does not exist.
fn aside_path(dir: &Path) -> PathBuf {
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "run".into());
    (1..).map(|n| dir.with_file_name(format!("{name}.old-{n}"))).find(|p| !p.exists()).expect("some N is free")
}

/// Moves everything in `dir` but its lock file into a new `X.old-N`;
/// returns that folder.
pub fn move_aside(dir: &Path) -> Result<PathBuf> {
    let aside = aside_path(dir);
    std::fs::create_dir(&aside).map_err(|e| Error::io(&aside, e))?;
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    for entry in entries {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        if entry.file_name() == LOCK_FILE {
            continue;
        }
        let to = aside.join(entry.file_name());
        std::fs::rename(entry.path(), &to).map_err(|e| Error::io(entry.path(), e))?;
    }
    Ok(aside)
}

/// Refuses a folder holding a run unless `resume` or `overwrite` says what
/// to do with it; with `overwrite`, moves the run aside first.
pub fn claim(dir: &Path, resume: bool, overwrite: bool) -> Result<()> {
    if resume {
        return Ok(());
    }
    let Some(what) = held_run(dir) else { return Ok(()) };
    if overwrite {
        let aside = move_aside(dir)?;
        eprintln!("{}: held {what}; moved it to {} (--overwrite)", dir.display(), aside.display());
        return Ok(());
    }
    Err(Error::config(format!(
        "{}: holds {what}; pass --resume to continue it, or --overwrite to replace it (its files are moved to {} first)",
        dir.display(),
        aside_path(dir).display()
    )))
}
