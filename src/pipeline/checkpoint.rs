//! Crash-safe checkpoint folders (the storage layer of checkpoint/resume).
//!
//! A checkpoint is a folder `RUN/checkpoints/step-<12-digit step>/`. Every
//! file in it is written to a temporary name, synced and renamed; then
//! `manifest.json` — each file's name, size and CRC-32, the learner step, the
//! schema version and free-form metadata — is written the same way, last, and
//! the folder is synced. A folder without a manifest, or whose files do not
//! match it, is not a checkpoint: a process killed at any moment leaves the
//! previous complete checkpoint or the new one, never a mix that passes.
//!
//! [`latest`] returns the newest complete checkpoint and says which newer
//! folders it passed over and why (naming the file and what differed). A
//! manifest from a newer schema version is refused with both versions named.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::data::schema::SCHEMA_VERSION;
use crate::error::{Error, Result};

/// The manifest's file name.
pub const MANIFEST: &str = "manifest.json";

/// One file of a checkpoint.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ManifestEntry {
    pub name: String,
    pub bytes: u64,
    pub crc32: u32,
}

/// What `manifest.json` holds.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Manifest {
    pub schema_version: u32,
    pub step: u64,
    pub files: Vec<ManifestEntry>,
    #[serde(default)]
    pub meta: BTreeMap<String, String>,
}

/// A complete checkpoint found by [`latest`].
#[derive(Debug, Clone)]
pub struct Found {
    pub dir: PathBuf,
    pub manifest: Manifest,
    /// Newer folders passed over, each with the reason.
    pub skipped: Vec<String>,
}

/// The folder of the checkpoint at `step`.
pub fn step_dir(run_dir: &Path, step: u64) -> PathBuf {
    run_dir.join("checkpoints").join(format!("step-{step:012}"))
}

fn sync_dir(dir: &Path) -> Result<()> {
    // Makes the renames inside `dir` durable (a no-op where directories cannot be opened).
    if let Ok(f) = std::fs::File::open(dir) {
        f.sync_all().map_err(|e| Error::io(dir, e))?;
    }
    Ok(())
}

/// Writes a checkpoint of `files` for `step` and then its manifest; keeps
/// the newest `keep` complete checkpoints (at least 1) and removes older ones.
pub fn write(run_dir: &Path, step: u64, files: &[(&str, &[u8])], meta: BTreeMap<String, String>, keep: usize) -> Result<PathBuf> {
    let dir = step_dir(run_dir, step);
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    // A manifest left from an earlier attempt at this step goes first, so the
    // folder is incomplete until the new one is in place.
    let manifest_path = dir.join(MANIFEST);
    if manifest_path.exists() {
        std::fs::remove_file(&manifest_path).map_err(|e| Error::io(&manifest_path, e))?;
    }
    let mut entries = Vec::with_capacity(files.len());
    for (name, bytes) in files {
        if name.contains('/') || name.contains('\\') || *name == MANIFEST || name.starts_with('.') {
            return Err(Error::Checkpoint {
                path: dir.join(name),
                message: "a checkpoint file name must be a plain name other than the manifest".into(),
            });
        }
        crate::data::io::write_atomic(dir.join(name), bytes)?;
        entries.push(ManifestEntry { name: name.to_string(), bytes: bytes.len() as u64, crc32: crate::data::io::crc32(bytes) });
    }
    sync_dir(&dir)?;
    let manifest = Manifest { schema_version: SCHEMA_VERSION, step, files: entries, meta };
    let json = serde_json::to_vec_pretty(&manifest).map_err(|e| Error::Other(e.to_string()))?;
    crate::data::io::write_atomic(&manifest_path, &json)?;
    sync_dir(&dir)?;
    prune(run_dir, keep.max(1))?;
    Ok(dir)
}

/// Checks a checkpoint folder against its manifest.
pub fn verify(dir: &Path) -> Result<Manifest> {
    let bad = |path: PathBuf, message: String| Error::Checkpoint { path, message };
    let manifest_path = dir.join(MANIFEST);
    let text = std::fs::read(&manifest_path).map_err(|_| bad(manifest_path.clone(), "no manifest: the checkpoint is incomplete".into()))?;
    let manifest: Manifest =
        serde_json::from_slice(&text).map_err(|e| bad(manifest_path.clone(), format!("the manifest is not valid: {e}")))?;
    if manifest.schema_version > SCHEMA_VERSION {
        return Err(bad(
            manifest_path,
            format!("written by schema version {}; this build reads up to version {SCHEMA_VERSION}", manifest.schema_version),
        ));
    }
    for e in &manifest.files {
        let path = dir.join(&e.name);
        let bytes = std::fs::read(&path).map_err(|err| bad(path.clone(), format!("listed in the manifest but unreadable: {err}")))?;
        if bytes.len() as u64 != e.bytes {
            return Err(bad(path, format!("{} bytes; the manifest says {}", bytes.len(), e.bytes)));
        }
        let crc = crate::data::io::crc32(&bytes);
        if crc != e.crc32 {
            return Err(bad(path, format!("checksum {crc:08x} does not match the manifest's {:08x}", e.crc32)));
        }
    }
    Ok(manifest)
}

/// Checkpoint folders of a run, newest first, as `(step, dir)`.
pub fn folders(run_dir: &Path) -> Result<Vec<(u64, PathBuf)>> {
    let root = run_dir.join("checkpoints");
    let rd = match std::fs::read_dir(&root) {
        Ok(rd) => rd,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(Error::io(&root, e)),
    };
    let mut out = Vec::new();
    for entry in rd {
        let entry = entry.map_err(|e| Error::io(&root, e))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if let Some(step) = name.strip_prefix("step-").and_then(|s| s.parse::<u64>().ok()) {
            out.push((step, entry.path()));
        }
    }
    out.sort_by_key(|e| std::cmp::Reverse(e.0));
    Ok(out)
}

/// The newest complete checkpoint of a run, if any. A manifest from a newer
/// schema version is an error (not skipped): resuming would misread it.
pub fn latest(run_dir: &Path) -> Result<Option<Found>> {
    latest_where(run_dir, |_, _| Ok(()))
}

/// Like [`latest`], with `extra` checks on each candidate (files the
/// checkpoint refers to outside its folder); a candidate failing them is
/// skipped with the reason, like one failing its manifest.
pub fn latest_where(run_dir: &Path, extra: impl Fn(&Path, &Manifest) -> Result<()>) -> Result<Option<Found>> {
    let mut skipped = Vec::new();
    for (_, dir) in folders(run_dir)? {
        match verify(&dir).and_then(|m| extra(&dir, &m).map(|()| m)) {
            Ok(manifest) => return Ok(Some(Found { dir, manifest, skipped })),
            Err(e) => {
                if let Error::Checkpoint { message, .. } = &e {
                    if message.contains("schema version") {
                        return Err(e);
                    }
                }
                skipped.push(e.to_string());
            }
        }
    }
    Ok(None)
}

/// Whether the run folder has any checkpoint folder, complete or not.
pub fn any(run_dir: &Path) -> Result<bool> {
    Ok(!folders(run_dir)?.is_empty())
}

/// Removes all but the newest `keep` complete checkpoints, and incomplete
/// folders older than the newest complete one.
fn prune(run_dir: &Path, keep: usize) -> Result<()> {
    let mut complete = 0;
    for (_, dir) in folders(run_dir)? {
        let ok = verify(&dir).is_ok();
        if ok {
            complete += 1;
        }
        if (ok && complete > keep) || (!ok && complete > 0) {
            std::fs::remove_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
        }
    }
    Ok(())
}
