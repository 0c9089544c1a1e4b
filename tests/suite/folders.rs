//! Output folders and files never lose or mix a result: a folder's lock
//! refuses a second writer (and dies with a killed one), a folder holding
//! a run is refused unless `--resume` or `--overwrite` says what to do,
//! `--resume` on a finished run changes nothing, file outputs need
//! `--force`, an experiment skips a cell another process holds and refuses
//! a changed cell, and an unwritable output fails before any work. Real
//! processes of the `uada` binary throughout.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::support::*;

fn uada(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_uada")).args(args).output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A small pipeline of `steps` learner steps on a fresh dataset.
fn pipeline(dir: &Path, steps: u64) -> PathBuf {
    let data = write_small(dir, "d.parquet", 800, 200);
    let text = crate::pipeline::tiny_toml(&data, "none")
        .replace("steps = 400", &format!("steps = {steps}"))
        .replace("every = 200", &format!("every = {}", steps.min(200)));
    let p = dir.join("p.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.strip_prefix(dir).unwrap().to_path_buf(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

/// Waits until the lock file of `dir` names a holder.
fn wait_for_holder(dir: &Path, child: &mut Child) -> String {
    let t0 = Instant::now();
    loop {
        let record = std::fs::read_to_string(dir.join(uada::lock::LOCK_FILE)).unwrap_or_default();
        if !record.trim().is_empty() {
            return record;
        }
        assert!(child.try_wait().unwrap().is_none(), "the first run ended before it took its lock");
        assert!(t0.elapsed() < Duration::from_secs(60), "no lock taken within 60 s");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_second_run_into_a_busy_folder_is_refused_and_a_killed_holder_blocks_nothing() {
    let dir = temp_dir("folders_busy");
    let p = pipeline(&dir, 200_000);
    let out = dir.join("run");
    let (ps, os) = (p.to_str().unwrap(), out.to_str().unwrap());
    let mut first = Command::new(env!("CARGO_BIN_EXE_uada"))
        .args(["run", ps, "-o", os, "-q", "--seed", "1"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let record = wait_for_holder(&out, &mut first);
    assert!(record.starts_with(&format!("{}\n", first.id())), "{record}");
    let t0 = Instant::now();
    let second = uada(&["run", ps, "-o", os, "-q", "--seed", "2"]);
    assert!(t0.elapsed() < Duration::from_secs(10), "the second run waited instead of being refused at once");
    assert!(!second.status.success());
    let e = stderr(&second);
    assert!(e.contains(os) && e.contains(&format!("process {}", first.id())) && e.contains("uada run"), "{e}");
    // the first holder is SIGKILLed: its OS lock goes with it
    first.kill().unwrap();
    first.wait().unwrap();
    let third = uada(&["run", ps, "-o", os, "-q", "--seed", "1", "--resume", "--max-seconds", "1"]);
    let e = stderr(&third);
    assert!(third.status.success(), "{e}");
    assert!(e.contains("stale lock") && e.contains(&format!("process {}", first.id())), "{e}");
    assert_eq!(std::fs::read_to_string(out.join(uada::lock::LOCK_FILE)).unwrap(), "", "a clean end empties the record");
}

#[test]
fn a_finished_run_is_kept_until_overwrite_moves_it_aside_and_resume_changes_nothing() {
    let dir = temp_dir("folders_finished");
    let p = pipeline(&dir, 200);
    let out = dir.join("run");
    let (ps, os) = (p.to_str().unwrap(), out.to_str().unwrap());
    let o = uada(&["run", ps, "-o", os, "-q", "--seed", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let before = snapshot(&out);
    assert!(before.contains_key(Path::new("summary.json")));

    let again = uada(&["run", ps, "-o", os, "-q", "--seed", "2"]);
    assert!(!again.status.success());
    let e = stderr(&again);
    assert!(e.contains(os) && e.contains("a finished run (seed 1") && e.contains("--resume") && e.contains("--overwrite"), "{e}");
    assert_eq!(snapshot(&out), before, "a refused run changes nothing");

    let resumed = uada(&["run", ps, "-o", os, "-q", "--seed", "1", "--resume"]);
    assert!(resumed.status.success(), "{}", stderr(&resumed));
    assert!(stderr(&resumed).contains("the run is finished"), "{}", stderr(&resumed));
    assert_eq!(snapshot(&out), before, "--resume on a finished run changes no byte");
    // a longer learner.steps: the finished run has no checkpoint to continue from
    let longer = dir.join("longer.toml");
    std::fs::write(&longer, std::fs::read_to_string(&p).unwrap().replace("steps = 200", "steps = 300")).unwrap();
    let o = uada(&["run", longer.to_str().unwrap(), "-o", os, "-q", "--seed", "1", "--resume"]);
    assert!(!o.status.success() && stderr(&o).contains("--overwrite") && stderr(&o).contains("300"), "{}", stderr(&o));
    assert_eq!(snapshot(&out), before);

    let replaced = uada(&["run", ps, "-o", os, "-q", "--seed", "2", "--overwrite"]);
    assert!(replaced.status.success(), "{}", stderr(&replaced));
    let aside = dir.join("run.old-1");
    assert!(stderr(&replaced).contains(aside.to_str().unwrap()), "{}", stderr(&replaced));
    let old = snapshot(&aside);
    for (name, bytes) in &before {
        if name != Path::new(uada::lock::LOCK_FILE) {
            assert_eq!(old.get(name), Some(bytes), "{} moved aside unchanged", name.display());
        }
    }
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["seed"], 2);
}

#[test]
fn an_output_file_that_exists_needs_force_and_an_unwritable_output_fails_first() {
    let dir = temp_dir("folders_force");
    let out = dir.join("flat.parquet");
    let (csv, os) = ("data/fixtures/flat-small.csv", out.to_str().unwrap());
    let o = uada(&["convert", csv, "-o", os, "-q"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let bytes = std::fs::read(&out).unwrap();
    let again = uada(&["convert", csv, "-o", os, "-q"]);
    assert!(!again.status.success());
    assert!(stderr(&again).contains(os) && stderr(&again).contains("--force"), "{}", stderr(&again));
    assert_eq!(std::fs::read(&out).unwrap(), bytes);
    let forced = uada(&["convert", csv, "--output", os, "-q", "--force"]);
    assert!(forced.status.success(), "{}", stderr(&forced));
    assert!(!dir.join(".flat.parquet.lock").exists(), "the file's lock is removed when done");

    // a run folder that is a file: refused before the dataset is read
    let p = pipeline(&dir, 200);
    let file = dir.join("a-file");
    std::fs::write(&file, b"x").unwrap();
    let o = uada(&["run", p.to_str().unwrap(), "-o", file.to_str().unwrap(), "-q"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("a-file") && stderr(&o).contains("is a file"), "{}", stderr(&o));
}

#[test]
fn an_experiment_skips_a_cell_another_process_holds_and_refuses_a_changed_cell() {
    let dir = temp_dir("folders_grid");
    let data = write_small(&dir, "d.parquet", 800, 200);
    let spec = crate::experiment::write_spec_steps(&dir, &data, r#"["td3bc"]"#, r#"["none"]"#, "[0, 1]", 100);
    let ss = spec.to_str().unwrap();
    let list = uada(&["experiment", ss, "--list"]);
    let ids: Vec<String> = String::from_utf8_lossy(&list.stdout).lines().map(|l| l.split('\t').nth(1).unwrap().to_string()).collect();
    assert_eq!(ids.len(), 2);
    let held = dir.join("out/cells").join(&ids[0]);
    let lock = uada::lock::FolderLock::acquire(&held).unwrap();
    let o = uada(&["experiment", ss, "-q"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let all = format!("{}{}", String::from_utf8_lossy(&o.stdout), stderr(&o));
    assert!(all.contains(&format!("{}: skipped", ids[0])) && all.contains(&format!("process {}", std::process::id())), "{all}");
    assert!(!held.join("summary.json").exists() && dir.join("out/cells").join(&ids[1]).join("summary.json").exists());
    drop(lock);
    let o = uada(&["experiment", ss, "-q"]);
    assert!(o.status.success() && held.join("summary.json").exists(), "{}", stderr(&o));

    // a changed spec: the finished cells hold runs of other settings
    let before = snapshot(&held);
    let text = std::fs::read_to_string(dir.join("base.toml")).unwrap().replace("steps = 100", "steps = 120");
    std::fs::write(dir.join("base.toml"), text).unwrap();
    let o = uada(&["experiment", ss, "-q"]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.contains(&ids[0]) && e.contains("other settings") && e.contains("--overwrite"), "{e}");
    assert_eq!(snapshot(&held), before);
    let o = uada(&["experiment", ss, "-q", "--overwrite"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let aside = dir.join("out/cells").join(format!("{}.old-1", ids[0]));
    assert_eq!(std::fs::read(aside.join("summary.json")).unwrap(), before[Path::new("summary.json")]);
    let summary: serde_json::Value = serde_json::from_slice(&std::fs::read(held.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["steps"], 120);
}
