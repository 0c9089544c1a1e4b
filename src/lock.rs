//! Exclusive locks on output folders and files, so two processes never
//! write one result.
//!
//! A [`FolderLock`] is an OS advisory lock (`flock(2)`, exclusive, never
//! waited for) on the file `.uada.lock` inside the folder, held for the
//! holder's whole life. The file also records the holder's pid and command
//! line, so a refused process names them. The OS drops the lock when its
//! process ends, however it ends (a SIGKILL included), so a lock never
//! outlives its holder; a holder that ends cleanly empties the file, and a
//! non-empty file found by a process that did get the lock was left by one
//! that did not end cleanly (that is said, and the lock taken).
//!
//! A [`FileLock`] does the same for an output file, on the sibling
//! `.<name>.lock`, removed when the holder is done.

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The lock file's name inside a locked folder.
pub const LOCK_FILE: &str = ".uada.lock";

/// The words of a busy lock's message, before the holder.
const HELD: &str = "in use by";

/// An exclusive lock on an output folder, released on drop.
#[derive(Debug)]
pub struct FolderLock {
    file: File,
    path: PathBuf,
    remove_on_drop: bool,
}

/// This process's command line, as the lock file records it.
fn command_line() -> String {
    std::env::args().collect::<Vec<_>>().join(" ")
}

/// `flock(LOCK_EX | LOCK_NB)`: `Ok(false)` when another open file holds it.
fn try_flock(file: &File) -> std::io::Result<bool> {
    // SAFETY: flock on a valid descriptor owned by `file`.
    let r = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    if r == 0 {
        return Ok(true);
    }
    let e = std::io::Error::last_os_error();
    if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
        Ok(false)
    } else {
        Err(e)
    }
}

/// `what` is held: names the holder from the lock file's record.
fn held_error(what: &Path, record: &str) -> Error {
    let (pid, cmd) = record.split_once('\n').unwrap_or((record, ""));
    let holder = match (pid.trim(), cmd.trim()) {
        ("", _) => "another process".to_string(),
        (pid, "") => format!("process {pid}"),
        (pid, cmd) => format!("process {pid} (`{cmd}`)"),
    };
    Error::config(format!("{}: {HELD} {holder}; wait for it to finish or stop it (a second writer would mix two results)", what.display()))
}

impl FolderLock {
    /// Takes the lock of `dir` (made if missing), or fails at once naming
    /// the holder. A record left by a holder that did not end cleanly is
    /// reported on stderr and replaced.
    /// The folder is checked writable first ([`check_writable_folder`]).
    pub fn acquire(dir: &Path) -> Result<FolderLock> {
        check_writable_folder(dir)?;
        Self::on_file(dir.join(LOCK_FILE), dir, false)
    }

    /// [`acquire`](Self::acquire), with a busy folder as `Ok(Err(message))`
    /// (the message names the holder) rather than an error.
    pub fn try_acquire(dir: &Path) -> Result<std::result::Result<FolderLock, String>> {
        match Self::acquire(dir) {
            Ok(l) => Ok(Ok(l)),
            Err(Error::Config { problems }) if problems.len() == 1 && problems[0].contains(HELD) => Ok(Err(problems[0].clone())),
            Err(e) => Err(e),
        }
    }

    fn on_file(path: PathBuf, what: &Path, remove_on_drop: bool) -> Result<FolderLock> {
        let mut file =
            OpenOptions::new().read(true).write(true).create(true).truncate(false).open(&path).map_err(|e| Error::io(&path, e))?;
        let mut record = String::new();
        if !try_flock(&file).map_err(|e| Error::io(&path, e))? {
            let _ = file.read_to_string(&mut record);
            return Err(held_error(what, &record));
        }
        let _ = file.read_to_string(&mut record);
        if let Some((pid, cmd)) = record.split_once('\n').filter(|(pid, _)| !pid.trim().is_empty()) {
            eprintln!(
                "{}: a stale lock of process {} (`{}`) was found: it ended without releasing it (killed, or the machine stopped); \
                 the OS lock died with it, so this process takes it",
                what.display(),
                pid.trim(),
                cmd.trim()
            );
        }
        let mut lock = FolderLock { file, path, remove_on_drop };
        lock.write_record(&format!("{}\n{}\n", std::process::id(), command_line())).map_err(|e| Error::io(&lock.path, e))?;
        Ok(lock)
    }

    fn write_record(&mut self, text: &str) -> std::io::Result<()> {
        self.file.set_len(0)?;
        self.file.seek(SeekFrom::Start(0))?;
        self.file.write_all(text.as_bytes())?;
        self.file.sync_data()
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for FolderLock {
    fn drop(&mut self) {
        // a clean end leaves an empty record (or no file), so the next holder
        // knows this one did not die holding it; the OS lock goes with the file
        if self.remove_on_drop {
            let _ = std::fs::remove_file(&self.path);
        } else {
            let _ = self.write_record("");
        }
    }
}

/// An exclusive lock on an output file, on its sibling `.<name>.lock`
/// (removed when done).
#[derive(Debug)]
pub struct FileLock(#[allow(dead_code)] FolderLock);

impl FileLock {
    /// Takes the lock of `file`'s path, or fails at once naming the holder.
    pub fn acquire(file: &Path) -> Result<FileLock> {
        let name = file.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let parent = match file.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        check_writable_folder(&parent)?;
        let lock = FolderLock::on_file(parent.join(format!(".{name}.lock")), file, true)?;
        Ok(FileLock(lock))
    }
}

/// Refuses to write `path` when something is there already and `force` is
/// off, naming `--force`; checks the parent folder is there and writable
/// (a missing parent is made), before any work starts.
pub fn check_output_file(path: &Path, force: bool) -> Result<()> {
    if path.is_dir() {
        return Err(Error::config(format!("{}: is a folder; expected the path of a file to write", path.display())));
    }
    if path.exists() && !force {
        return Err(Error::config(format!(
            "{}: exists; pass --force to replace it (it is replaced only once the new file is complete)",
            path.display()
        )));
    }
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    check_writable_folder(&parent)
}

/// Makes `dir` if missing and checks a file can be created in it, so an
/// unwritable output fails before the dataset is read or a thread starts.
pub fn check_writable_folder(dir: &Path) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(Error::config(format!("{}: is a file; expected a folder to write into", dir.display())));
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let probe = dir.join(format!(".uada-write-probe-{}", std::process::id()));
    match File::create(&probe) {
        Ok(_) => {
            let _ = std::fs::remove_file(&probe);
            Ok(())
        }
        Err(e) => Err(Error::io(dir, e)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("uada-lock-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_second_lock_on_a_folder_is_refused_until_the_first_is_dropped() {
        let d = temp("second");
        let a = FolderLock::acquire(&d).expect("first lock");
        let e = FolderLock::acquire(&d).expect_err("second lock").to_string();
        assert!(e.contains(&d.display().to_string()) && e.contains(&format!("process {}", std::process::id())), "{e}");
        drop(a);
        let _b = FolderLock::acquire(&d).expect("lock after release");
        assert_eq!(std::fs::read_to_string(d.join(LOCK_FILE)).unwrap().lines().next(), Some(std::process::id().to_string().as_str()));
    }

    #[test]
    fn a_released_lock_leaves_an_empty_record_and_a_file_lock_no_file() {
        let d = temp("release");
        drop(FolderLock::acquire(&d).unwrap());
        assert_eq!(std::fs::read_to_string(d.join(LOCK_FILE)).unwrap(), "");
        let f = d.join("out.parquet");
        let l = FileLock::acquire(&f).unwrap();
        assert!(FileLock::acquire(&f).is_err());
        drop(l);
        assert!(!d.join(".out.parquet.lock").exists());
    }

    #[test]
    fn an_existing_output_needs_force_and_a_folder_is_not_a_file() {
        let d = temp("force");
        std::fs::create_dir_all(&d).unwrap();
        let f = d.join("x.parquet");
        check_output_file(&f, false).unwrap();
        std::fs::write(&f, b"x").unwrap();
        assert!(check_output_file(&f, false).unwrap_err().to_string().contains("--force"));
        check_output_file(&f, true).unwrap();
        assert!(check_output_file(&d, true).unwrap_err().to_string().contains("is a folder"));
        assert!(check_writable_folder(&f).unwrap_err().to_string().contains("is a file"));
    }
}
