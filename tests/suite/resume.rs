//! Checkpoint and resume of `uada run`: SIGKILL at random points, damaged
//! checkpoints, Ctrl-C, a different pipeline, a newer schema, an unwritable
//! checkpoint folder, a compacted checkpoint carried to another folder, a
//! full disk (a small tmpfs, or a per-file size limit where mounting is
//! not allowed).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use uada::data::io::TransitionReader;
use uada::data::schema::Transitions;

use crate::support::*;

const STEPS: u64 = 3000;
const EVERY: u64 = 300;

fn toml(dataset: &Path, mc_samples: usize) -> String {
    format!(
        r#"
name = "resume"
seed = 5
[dataset]
path = "{}"
[store]
augmented_capacity = 700
[augment]
method = "uada"
mc_samples = {mc_samples}
lambda = 1e-3
epsilon_max = 5e-2
var_floor = 1e-4
batch_size = 48
augment_every = 2
[learner]
steps = {STEPS}
batch_size = 64
hidden = [32, 32]
snapshot_every = 20
log_every = 100
[eval]
every = 1500
episodes = 2
[output]
checkpoint_every = {EVERY}
checkpoint_keep = 2
"#,
        dataset.display()
    )
}

/// A folder with the dataset and the pipeline file (`p.toml`).
fn setup(name: &str) -> (PathBuf, PathBuf) {
    let dir = temp_dir(name);
    let data = write_small(&dir, "d.parquet", 3000, 1000);
    let pipeline = dir.join("p.toml");
    std::fs::write(&pipeline, toml(&data, 8)).unwrap();
    (dir, pipeline)
}

fn run_cmd(pipeline: &Path, out: &Path, resume: bool) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_uada"));
    c.arg("run").arg(pipeline).arg("--out").arg(out).args(["--deterministic", "--quiet"]);
    if resume {
        c.arg("--resume");
    }
    c
}

fn finish(pipeline: &Path, out: &Path, resume: bool) -> Output {
    run_cmd(pipeline, out, resume).output().unwrap()
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// The newest checkpoint step with a manifest, if any.
fn newest_complete(out: &Path) -> Option<u64> {
    let rd = std::fs::read_dir(out.join("checkpoints")).ok()?;
    rd.filter_map(|e| e.ok())
        .filter(|e| e.path().join("manifest.json").exists())
        .filter_map(|e| e.file_name().to_string_lossy().strip_prefix("step-")?.parse().ok())
        .max()
}

/// Waits until the run has a complete checkpoint newer than `after` (or ends).
fn wait_for_checkpoint(child: &mut Child, out: &Path, after: Option<u64>) -> Option<u64> {
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(120) {
        if let Some(s) = newest_complete(out) {
            if after.is_none_or(|a| s > a) {
                return Some(s);
            }
        }
        if child.try_wait().unwrap().is_some() {
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!("no new checkpoint in {} after 120 s", out.display());
}

/// Tensors of a safetensors file by name (raw little-endian bytes).
fn tensors(path: &Path) -> BTreeMap<String, Vec<u8>> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    st.tensors().into_iter().map(|(n, v)| (n, v.data().to_vec())).collect()
}

fn augmented(out: &Path) -> Transitions {
    let mut all = Transitions::default();
    for b in TransitionReader::open(out.join("augmented.parquet")).unwrap() {
        let b = b.unwrap();
        if all.is_empty() {
            all = Transitions::with_capacity(b.obs_dim, b.act_dim, 0);
        }
        all.extend(&b);
    }
    all
}

fn eval_lines(out: &Path) -> Vec<String> {
    std::fs::read_to_string(out.join("metrics.jsonl")).unwrap().lines().filter(|l| l.contains("\"eval\"")).map(String::from).collect()
}

/// The uninterrupted deterministic run every test compares against.
fn reference() -> &'static PathBuf {
    static REF: OnceLock<PathBuf> = OnceLock::new();
    REF.get_or_init(|| {
        let (dir, pipeline) = setup("resume_reference");
        let out = dir.join("run");
        let o = finish(&pipeline, &out, false);
        assert!(o.status.success(), "{}", text(&o));
        assert!(!out.join("checkpoints").exists(), "a finished run keeps no checkpoints");
        assert!(!out.join("replay").exists(), "a finished run keeps no replay parts");
        out
    })
}

/// Asserts that `out` ended exactly as the reference run did.
fn assert_same_as_reference(out: &Path) {
    let want = reference();
    let (a, b) = (tensors(&want.join("checkpoint.safetensors")), tensors(&out.join("checkpoint.safetensors")));
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (name, bytes) in &a {
        assert!(b[name] == *bytes, "tensor {name} differs from the uninterrupted run");
    }
    let (x, y) = (augmented(want), augmented(out));
    assert_eq!(x.len(), y.len(), "augmented.parquet row counts differ");
    assert!(x.obs == y.obs && x.action == y.action && x.parent == y.parent && x.epsilon == y.epsilon);
    assert_eq!(eval_lines(want), eval_lines(out));
}

#[test]
fn sigkill_at_random_points_then_resume_ends_bit_for_bit_as_the_uninterrupted_run() {
    let _ = reference();
    let (dir, pipeline) = setup("resume_sigkill");
    let out = dir.join("run");
    let seed = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos() as u64;
    let mut rng = uada::nn::MaskRng::new(seed);
    eprintln!("kill delays drawn with seed {seed}");
    let mut resumed_from = Vec::new();
    let mut last = None;
    // The output of the attempt that ran to the end: a resumed attempt can
    // finish on its own before its kill lands (the run is short), and a
    // further `--resume` would then start a finished folder afresh.
    let mut finished = None;
    for round in 0..4 {
        let mut child = run_cmd(&pipeline, &out, round > 0).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
        // Past a new checkpoint, then a random moment: mid-step, mid-write of
        // a checkpoint or replay part, or mid-manifest.
        let step = wait_for_checkpoint(&mut child, &out, last);
        if step.is_some() {
            std::thread::sleep(Duration::from_micros(rng.below(150_000)));
            let _ = child.kill(); // SIGKILL
        }
        let o = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        if let Some(l) = err.lines().find(|l| l.starts_with("resuming from")) {
            resumed_from.push(l.to_string());
        }
        if o.status.success() {
            finished = Some(o);
            break;
        }
        assert!(step.is_some(), "attempt {round} failed before its kill: {}", text(&o));
        last = newest_complete(&out).or(step);
    }
    let o = finished.unwrap_or_else(|| finish(&pipeline, &out, true));
    assert!(o.status.success(), "{}", text(&o));
    let t = text(&o);
    assert!(t.contains("resuming from") && t.contains("resumed from the checkpoint at step"), "{t}");
    assert!(resumed_from.len() >= 2, "expected several resumed attempts, got {resumed_from:?}");
    assert_same_as_reference(&out);
}

/// Starts a run and stops it with SIGINT once it has `checkpoints` complete
/// checkpoints; returns the newest checkpoint step and the run's output.
fn interrupted_run(pipeline: &Path, out: &Path, checkpoints: usize) -> (u64, String) {
    let mut child = run_cmd(pipeline, out, false).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap();
    let mut last = None;
    for _ in 0..checkpoints {
        last = wait_for_checkpoint(&mut child, out, last);
        assert!(last.is_some(), "the run ended before writing {checkpoints} checkpoints");
    }
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGINT);
    }
    let o = child.wait_with_output().unwrap();
    let t = text(&o);
    assert!(o.status.success(), "Ctrl-C must exit 0: {t}");
    (newest_complete(out).unwrap(), t)
}

#[test]
fn ctrl_c_checkpoints_and_says_how_to_resume_and_a_damaged_newest_checkpoint_falls_back() {
    let _ = reference();
    let (dir, pipeline) = setup("resume_sigint");
    let out = dir.join("run");
    let (newest, t) = interrupted_run(&pipeline, &out, 2);
    assert!(t.contains("stopped by a signal after step"), "{t}");
    assert!(t.contains("--resume"), "the message says how to resume: {t}");
    assert!(!out.join("summary.json").exists() && !out.join("augmented.parquet").exists(), "no outputs yet");
    let steps = std::fs::read_dir(out.join("checkpoints")).unwrap().count();
    assert_eq!(steps, 2, "checkpoint_keep = 2");

    // Flip one byte of the newest checkpoint's agent state (same size).
    let newest_dir = out.join("checkpoints").join(format!("step-{newest:012}"));
    let victim = newest_dir.join("agent.safetensors");
    let mut bytes = std::fs::read(&victim).unwrap();
    let k = bytes.len() - 5;
    bytes[k] ^= 0x5a;
    std::fs::write(&victim, &bytes).unwrap();

    let o = finish(&pipeline, &out, true);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(
        t.contains("passed over checkpoint") && t.contains(&victim.display().to_string()) && t.contains("checksum"),
        "the refusal names the file and the checksum: {t}"
    );
    let previous = t.lines().find_map(|l| l.strip_prefix("resuming from ")).unwrap_or_else(|| panic!("no resume line: {t}"));
    assert!(!previous.contains(&format!("step-{newest:012}")), "the damaged checkpoint was used: {t}");
    assert_same_as_reference(&out);
}

#[test]
fn resume_refuses_a_different_pipeline_naming_the_first_difference() {
    let (dir, pipeline) = setup("resume_mismatch");
    let out = dir.join("run");
    let _ = interrupted_run(&pipeline, &out, 1);
    let data = dir.join("d.parquet");
    let other = dir.join("other.toml");
    std::fs::write(&other, toml(&data, 9)).unwrap();
    let o = finish(&other, &out, true);
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(t.contains("`augment.mc_samples` was 8 there and is 9 now"), "{t}");
    // A different learner is named too.
    std::fs::write(&other, toml(&data, 8).replace("[learner]\n", "[learner]\nalgo = \"cql\"\n")).unwrap();
    let t = text(&finish(&other, &out, true));
    assert!(t.contains("`learner.algo` was \"td3bc\" there and is \"cql\" now"), "{t}");
    // A fresh run into the folder is refused rather than discarding the checkpoints.
    let o = finish(&pipeline, &out, false);
    let t = text(&o);
    assert!(!o.status.success() && t.contains("pass --resume"), "{t}");
    // The checkpoint is still usable with the right file, and with one that
    // differs only in whether TensorBoard files are written (a checkpoint
    // from before `output.tensorboard` existed reads as absent there).
    std::fs::write(&other, toml(&data, 8).replace("[output]\n", "[output]\ntensorboard = false\n")).unwrap();
    let o = finish(&other, &out, true);
    assert!(o.status.success(), "{}", text(&o));
    assert!(!out.join("tb").exists(), "tensorboard = false still wrote tb/");
}

#[test]
fn resume_refuses_a_checkpoint_of_a_newer_schema_naming_both_versions() {
    let (dir, pipeline) = setup("resume_schema");
    let out = dir.join("run");
    let (newest, _) = interrupted_run(&pipeline, &out, 1);
    // Every checkpoint claims a future schema.
    for e in std::fs::read_dir(out.join("checkpoints")).unwrap() {
        let m = e.unwrap().path().join("manifest.json");
        if let Ok(s) = std::fs::read_to_string(&m) {
            let v: serde_json::Value = serde_json::from_str(&s).unwrap();
            let mut v = v;
            v["schema_version"] = serde_json::json!(99);
            std::fs::write(&m, serde_json::to_string(&v).unwrap()).unwrap();
        }
    }
    let o = finish(&pipeline, &out, true);
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(t.contains("schema version 99") && t.contains(&format!("up to version {}", uada::data::schema::SCHEMA_VERSION)), "{t}");
    assert!(newest > 0);
}

#[test]
fn an_unwritable_checkpoint_location_is_a_clear_error_and_the_previous_checkpoint_stays_usable() {
    let _ = reference();
    let (dir, pipeline) = setup("resume_unwritable");
    let out = dir.join("run");
    let (newest, _) = interrupted_run(&pipeline, &out, 1);
    // The next checkpoint's folder cannot be created (a file holds its name).
    let next = (newest / EVERY + 1) * EVERY;
    let blocker = out.join("checkpoints").join(format!("step-{next:012}"));
    std::fs::write(&blocker, b"not a folder").unwrap();
    let o = finish(&pipeline, &out, true);
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(t.contains(&blocker.display().to_string()), "the error names the path: {t}");
    assert!(!out.join("summary.json").exists());
    std::fs::remove_file(&blocker).unwrap();
    let o = finish(&pipeline, &out, true);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains(&format!("step-{newest:012}")), "resumed from the checkpoint before the failure: {t}");
    assert_same_as_reference(&out);
}

#[test]
fn without_augmented_parquet_a_checkpoint_carries_only_the_region_and_resumes_bit_for_bit_elsewhere() {
    let want = reference();
    let (dir, _) = setup("resume_compact");
    let pipeline = dir.join("compact.toml");
    // Parts of at most 200 records: the region is carried in several, and
    // the sink rolls over to a new part between checkpoints.
    let body = toml(&dir.join("d.parquet"), 8).replace("[output]\n", "[output]\nwrite_augmented = false\npart_rows = 200\n");
    std::fs::write(&pipeline, body).unwrap();
    let out = dir.join("run");
    let (newest, _) = interrupted_run(&pipeline, &out, 2);

    // The newest checkpoint lists parts holding exactly the store's region
    // (700 records; 24 are made a step, 7,200 between checkpoints), and the
    // folder holds nothing the kept checkpoints do not list.
    let ckpt = out.join("checkpoints").join(format!("step-{newest:012}"));
    let state: serde_json::Value = serde_json::from_slice(&std::fs::read(ckpt.join("state.json")).unwrap()).unwrap();
    let parts = state["parts"].as_array().unwrap();
    let rows: u64 = parts.iter().map(|p| p["rows"].as_u64().unwrap()).sum();
    assert_eq!(rows, 700, "{parts:?}");
    assert!(parts.len() >= 4 && parts.iter().all(|p| p["rows"].as_u64().unwrap() <= 200), "parts of at most 200 records: {parts:?}");
    for w in parts.windows(2) {
        let end = w[0]["first"].as_u64().unwrap() + w[0]["rows"].as_u64().unwrap();
        assert_eq!(end, w[1]["first"].as_u64().unwrap(), "parts are contiguous: {parts:?}");
    }
    assert_eq!(state["store_held"].as_u64(), Some(700));
    assert!(state["store_inserted"].as_u64().unwrap() > 7000);
    let last = parts.last().unwrap();
    assert_eq!(last["first"].as_u64().unwrap() + last["rows"].as_u64().unwrap(), state["store_inserted"].as_u64().unwrap());
    let mut listed = std::collections::BTreeSet::new();
    for e in std::fs::read_dir(out.join("checkpoints")).unwrap() {
        let s: serde_json::Value = serde_json::from_slice(&std::fs::read(e.unwrap().path().join("state.json")).unwrap()).unwrap();
        listed.extend(s["parts"].as_array().unwrap().iter().map(|p| p["name"].as_str().unwrap().to_string()));
    }
    let on_disk: std::collections::BTreeSet<String> =
        std::fs::read_dir(out.join("replay")).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(on_disk, listed, "replay/ holds parts no checkpoint lists");

    // Carried elsewhere as a commit would carry it (the newest checkpoint
    // and the parts it lists, nothing else), the run ends as the
    // uninterrupted one did.
    let moved = dir.join("elsewhere");
    let to_ckpt = moved.join("checkpoints").join(ckpt.file_name().unwrap());
    std::fs::create_dir_all(&to_ckpt).unwrap();
    std::fs::create_dir_all(moved.join("replay")).unwrap();
    for e in std::fs::read_dir(&ckpt).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), to_ckpt.join(e.file_name())).unwrap();
    }
    for p in parts {
        let name = p["name"].as_str().unwrap();
        std::fs::copy(out.join("replay").join(name), moved.join("replay").join(name)).unwrap();
    }
    let o = finish(&pipeline, &moved, true);
    let t = text(&o);
    assert!(o.status.success() && t.contains("resuming from"), "{t}");
    let (a, b) = (tensors(&want.join("checkpoint.safetensors")), tensors(&moved.join("checkpoint.safetensors")));
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (name, bytes) in &a {
        assert!(b[name] == *bytes, "tensor {name} differs from the uninterrupted run");
    }
    assert_eq!(eval_lines(want), eval_lines(&moved));
    assert!(!moved.join("augmented.parquet").exists() && !moved.join("replay").exists());
}

/// Mounts a tmpfs of `size` at `at` (`false` where this process may not mount).
fn mount_tmpfs(at: &Path, size: &str) -> bool {
    Command::new("mount").args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"]).arg(at).output().is_ok_and(|o| o.status.success())
}

/// Every file of `dir` under its final name (not a hidden temporary one)
/// reads back whole: Parquet row by row, JSON, JSON lines, safetensors.
fn assert_no_truncated_file(dir: &Path) {
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let (p, name) = (e.path(), e.file_name().to_string_lossy().into_owned());
            if p.is_dir() {
                stack.push(p);
                continue;
            }
            if name.starts_with('.') {
                continue;
            }
            let bytes = std::fs::read(&p).unwrap();
            let whole = match p.extension().and_then(|x| x.to_str()) {
                Some("parquet") => TransitionReader::open(&p).is_ok_and(|r| r.into_iter().all(|b| b.is_ok())),
                Some("json") => serde_json::from_slice::<serde_json::Value>(&bytes).is_ok(),
                Some("jsonl") => String::from_utf8_lossy(&bytes).lines().all(|l| serde_json::from_str::<serde_json::Value>(l).is_ok()),
                Some("safetensors") => safetensors::SafeTensors::deserialize(&bytes).is_ok(),
                _ => true,
            };
            assert!(whole, "{} is truncated or damaged under its final name", p.display());
        }
    }
}

#[test]
fn a_full_disk_stops_the_run_naming_the_bytes_and_resume_ends_as_the_uninterrupted_run() {
    let (dir, pipeline) = setup("resume_full_disk");
    let small = dir.join("small");
    std::fs::create_dir_all(&small).unwrap();
    let out = small.join("run");
    // a 1 MiB filesystem; where mounting is not allowed, a 256 KiB limit on
    // every file this process writes (RLIMIT_FSIZE, its SIGXFSZ ignored)
    let mounted = mount_tmpfs(&small, "1m");
    let mut cmd = run_cmd(&pipeline, &out, false);
    if !mounted {
        use std::os::unix::process::CommandExt;
        // SAFETY: only async-signal-safe calls between fork and exec
        unsafe {
            cmd.pre_exec(|| {
                libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
                let lim = libc::rlimit { rlim_cur: 256 << 10, rlim_max: 256 << 10 };
                if libc::setrlimit(libc::RLIMIT_FSIZE, &lim) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
    }
    let o = cmd.output().unwrap();
    let t = text(&o);
    let cleanup = |mounted: bool| {
        if mounted {
            let _ = Command::new("umount").arg(&small).status();
        }
    };
    assert!(!o.status.success(), "the run fit: {t}");
    let full = t.contains("No space left on device") || t.contains("File too large");
    if !(full && t.contains(small.to_str().unwrap()) && t.contains("bytes")) {
        cleanup(mounted);
        panic!("the error names the path, the cause and the bytes: {t}");
    }
    assert_no_truncated_file(&out);
    let step = newest_complete(&out).expect("a complete checkpoint before the disk filled");
    let found = uada::pipeline::checkpoint::latest(&out).unwrap().expect("the last complete checkpoint loads");
    assert_eq!(found.manifest.step, step);
    // the space returns: the same command with --resume ends as the uninterrupted run
    if mounted {
        let grown = Command::new("mount").args(["-o", "remount,size=256m"]).arg(&small).status().unwrap();
        assert!(grown.success());
    }
    let o = finish(&pipeline, &out, true);
    let t = text(&o);
    let ok = o.status.success();
    if ok {
        assert_same_as_reference(&out);
    }
    cleanup(mounted);
    assert!(ok && t.contains(&format!("step {step}")), "{t}");
}
