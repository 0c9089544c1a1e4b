//! `uada experiment`: the grid, resuming after an interruption, the result
//! files and bad specs.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use uada::tools::experiment::{self, Experiment};

use crate::support::*;

/// A spec over `learners × augmenters` on one small dataset, `steps`-step runs.
pub fn write_spec_steps(dir: &Path, data: &Path, learners: &str, augmenters: &str, seeds: &str, steps: u64) -> PathBuf {
    let base = crate::pipeline::tiny_toml(data, "none")
        .replace("steps = 400", &format!("steps = {steps}"))
        .replace("every = 200", &format!("every = {}", steps / 2));
    std::fs::write(dir.join("base.toml"), base).unwrap();
    let spec = format!(
        r#"
name = "grid"
base = "base.toml"
datasets = ["{}"]
learners = {learners}
augmenters = {augmenters}
seeds = {seeds}
out = "{}"
[learner_overrides.cql]
cql_n_actions = 4
"#,
        data.display(),
        dir.join("out").display()
    );
    let path = dir.join("spec.toml");
    std::fs::write(&path, spec).unwrap();
    path
}

/// `uada experiment SPEC` as a child process, its output to `stdio()`.
fn spawn_experiment(spec: &Path, stdio: fn() -> std::process::Stdio) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_uada")).args(["experiment", spec.to_str().unwrap()]).stdout(stdio()).stderr(stdio()).spawn().unwrap()
}

fn write_spec(dir: &Path, data: &Path, learners: &str, augmenters: &str, seeds: &str) -> PathBuf {
    write_spec_steps(dir, data, learners, augmenters, seeds, 80)
}

#[test]
fn a_grid_writes_results_csv_markdown_and_png_plots() {
    let dir = temp_dir("exp_grid");
    let data = write_small(&dir, "small.parquet", 1500, 500);
    // long enough that every UADA cell augments after its first snapshot (step 20)
    let spec = write_spec_steps(&dir, &data, r#"["td3bc", "cql"]"#, r#"["none", "uada"]"#, "[0, 1]", 240);
    let exp = Experiment::load(&spec, None, None).unwrap();
    assert_eq!(exp.cells.len(), 8);
    let r = experiment::run(&exp, None).unwrap();
    assert_eq!((r.ran, r.skipped), (8, 0));
    let out = dir.join("out");
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 9, "header + one row per run:\n{csv}");
    assert!(lines[0].starts_with("dataset,learner,augmenter,seed,final_score,best_score"));
    assert!(lines[0].contains("wall_s") && lines[0].contains("mean_epsilon") && lines[0].contains("mean_uncertainty"));
    let uada_rows: Vec<&&str> = lines.iter().filter(|l| l.contains(",uada,")).collect();
    assert_eq!(uada_rows.len(), 4);
    for row in &uada_rows {
        let f: Vec<&str> = row.split(',').collect();
        assert!(f[10].parse::<f64>().unwrap() > 0.0, "mean ε recorded: {row}");
        assert!(f[11].parse::<f64>().unwrap() > 0.0, "mean uncertainty recorded: {row}");
    }
    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    for col in ["TD3+BC", "TD3+BC+UADA", "CQL", "CQL+UADA", "| small |", "**", " ± "] {
        assert!(md.contains(col), "results.md lacks {col:?}:\n{md}");
    }
    // exactly one bold cell per row of each score table
    let scores = md.split_once("## UADA against the baselines").unwrap_or_else(|| panic!("no comparison section:\n{md}")).0;
    let augmentation = md.split_once("## Augmentation").unwrap_or_else(|| panic!("no augmentation section:\n{md}")).1;
    for line in scores.lines().filter(|l| l.starts_with("| small |")) {
        assert_eq!(line.matches("**").count(), 2, "{line}");
    }
    // the augmentation table: one row per augmenting column, its medians
    // positive, and the store's augmented share as the summaries say
    for (label, learner) in [("TD3+BC+UADA", "td3bc"), ("CQL+UADA", "cql")] {
        let row = augmentation.lines().find(|l| l.starts_with(&format!("| small | {label} |"))).unwrap_or_else(|| panic!("{augmentation}"));
        let cols: Vec<&str> = row.split('|').map(str::trim).collect();
        assert_eq!(cols[3], "2", "{row}");
        for (what, c) in [("Var", cols[4]), ("ε", cols[5]), ("‖δ‖", cols[6]), ("λ_eff", cols[7])] {
            assert!(c.parse::<f64>().is_ok_and(|v| v > 0.0), "{what} in {row}");
        }
        let mut share = 0.0;
        for seed in 0..2 {
            let text = std::fs::read_to_string(out.join(format!("cells/small__{learner}__uada__s{seed}/summary.json"))).unwrap();
            let s: serde_json::Value = serde_json::from_str(&text).unwrap();
            let (held, originals) = (s["augmented_held"].as_f64().unwrap(), s["originals"].as_f64().unwrap());
            share += 100.0 * held / (held + originals) / 2.0;
        }
        assert!(share > 0.0);
        assert_eq!(cols[9], format!("{share:.1}%"), "{row}");
    }
    assert!(!augmentation.contains("| small | TD3+BC |"), "no row for a column without augmentation");
    for png in ["curves_small.png", "uada_small.png"] {
        let bytes = std::fs::read(out.join(png)).unwrap();
        // 900 px wide; as tall as its panels and legend need
        let (w, h) = uada::plot::png_size(&bytes).unwrap();
        assert!(w == 900 && (400..2400).contains(&h), "{png}: {w}×{h}");
    }
}

#[test]
fn an_interrupted_experiment_resumes_without_redoing_finished_cells() {
    let dir = temp_dir("exp_resume");
    let data = write_small(&dir, "small.parquet", 1500, 500);
    let spec = write_spec(&dir, &data, r#"["td3bc"]"#, r#"["none", "gaussian", "uada"]"#, "[0]");
    let out = dir.join("out");
    let cells = out.join("cells");
    let first = cells.join("small__td3bc__none__s0").join("summary.json");

    // Kill the process once the first cell has finished.
    let mut child = spawn_experiment(&spec, std::process::Stdio::null);
    let t0 = Instant::now();
    while !first.exists() {
        assert!(t0.elapsed() < Duration::from_secs(120), "first cell never finished");
        if let Some(status) = child.try_wait().unwrap() {
            panic!("experiment exited early with {status}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let before = std::fs::read(&first).unwrap();
    let finished_before =
        ["none", "gaussian", "uada"].iter().filter(|a| cells.join(format!("small__td3bc__{a}__s0/summary.json")).exists()).count();
    assert!(finished_before < 3, "the kill should land before the grid finished");

    let exp = Experiment::load(&spec, None, None).unwrap();
    let r = experiment::run(&exp, None).unwrap();
    assert_eq!(r.skipped, finished_before, "finished cells are not rerun");
    assert_eq!(r.ran, 3 - finished_before);
    assert_eq!(std::fs::read(&first).unwrap(), before, "the first cell's summary is untouched");
    assert_eq!(std::fs::read_to_string(out.join("results.csv")).unwrap().lines().count(), 4);

    // A third invocation has nothing left to do.
    let r = experiment::run(&exp, None).unwrap();
    assert_eq!((r.ran, r.skipped), (0, 3));

    // Changing a cell's pipeline makes it unfinished again.
    let changed = std::fs::read_to_string(&spec)
        .unwrap()
        .replace("[learner_overrides.cql]", "[augment_overrides.uada]\nmc_samples = 5\n[learner_overrides.cql]");
    std::fs::write(&spec, changed).unwrap();
    let exp = Experiment::load(&spec, None, None).unwrap();
    let r = experiment::run(&exp, Some(0)).unwrap();
    assert_eq!((r.ran, r.skipped), (0, 2), "only the UADA cell changed");
}

#[test]
fn ctrl_c_checkpoints_the_running_cell_and_starts_no_other() {
    let dir = temp_dir("exp_sigint");
    let data = write_small(&dir, "small.parquet", 1500, 500);
    // long enough that the signal lands inside the first cell
    let spec = write_spec_steps(&dir, &data, r#"["td3bc"]"#, r#"["none", "gaussian"]"#, "[0]", 2_000_000);
    let cells = dir.join("out").join("cells");
    let first = cells.join("small__td3bc__none__s0");
    let child = spawn_experiment(&spec, std::process::Stdio::piped);
    let t0 = Instant::now();
    while !first.join("cell.toml").exists() {
        assert!(t0.elapsed() < Duration::from_secs(60), "the first cell never started");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(1500));
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGINT);
    }
    let t1 = Instant::now();
    let o = child.wait_with_output().unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "Ctrl-C must exit 0: {text}");
    assert!(t1.elapsed() < Duration::from_secs(30), "took {:?} to stop", t1.elapsed());
    assert!(text.contains("small__td3bc__none__s0: stopped by a signal; it continues from its checkpoint"), "{text}");
    assert!(!first.join("summary.json").exists(), "an interrupted cell is not finished");
    assert!(std::fs::read_dir(first.join("checkpoints")).unwrap().count() >= 1, "a checkpoint at the stop");
    assert!(!cells.join("small__td3bc__gaussian__s0").exists(), "no cell starts after the signal");
    let exp = Experiment::load(&spec, None, None).unwrap();
    assert!(exp.cells.iter().all(|c| experiment::finished(c).is_none()));

    // `--carry` names what carries the stopped cell elsewhere: its newest
    // checkpoint folder (this cell augments nothing, so no replay parts).
    let o = Command::new(env!("CARGO_BIN_EXE_uada")).arg("experiment").arg(&spec).arg("--carry").output().unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "{stdout}{stderr}");
    let paths: Vec<&str> = stdout.lines().collect();
    assert_eq!(paths.len(), 1, "{stdout}");
    let newest = std::fs::read_dir(first.join("checkpoints")).unwrap().filter_map(|e| Some(e.ok()?.path())).max().unwrap();
    assert_eq!(Path::new(paths[0]), newest);
    assert!(newest.join("manifest.json").exists());
    assert!(stderr.contains("small__td3bc__none__s0: step "), "{stderr}");
}

/// A grid that runs for hours can be read while it runs: each finished
/// cell rewrites the tables and plots before the next cell starts.
#[test]
fn the_tables_are_rewritten_as_each_cell_finishes() {
    let dir = temp_dir("exp_progress");
    let data = write_small(&dir, "small.parquet", 1500, 500);
    let spec = write_spec_steps(&dir, &data, r#"["td3bc"]"#, r#"["none"]"#, "[0]", 2_000_000);
    let text = std::fs::read_to_string(&spec).unwrap() + "[sweep]\n\"learner.steps\" = [60, 2000000]\n";
    std::fs::write(&spec, text).unwrap();
    let out = dir.join("out");
    let long = out.join("cells").join("small__td3bc__none__s0__steps=2000000");
    let mut child = spawn_experiment(&spec, std::process::Stdio::null);
    let t0 = Instant::now();
    while !long.join("cell.toml").exists() {
        assert!(t0.elapsed() < Duration::from_secs(120), "the second cell never started");
        std::thread::sleep(Duration::from_millis(20));
    }
    // read while the long cell runs
    let md = std::fs::read_to_string(out.join("results.md"));
    let csv = std::fs::read_to_string(out.join("results.csv"));
    let curves = out.join("curves_small.png").exists();
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGINT);
    }
    assert!(child.wait().unwrap().success());
    let md = md.expect("results.md is written when the first cell finishes");
    assert!(md.contains("1 of 2 runs finished"), "{md}");
    let csv = csv.expect("results.csv too");
    assert_eq!(csv.lines().count(), 2, "a header and the finished cell: {csv}");
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let row: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
    let steps = header.iter().position(|h| *h == "steps").unwrap();
    assert_eq!(row[steps], "60", "the finished cell is the short one: {csv}");
    assert!(curves, "and the plots");
}

/// Where stderr is not a terminal, a line every `--progress-every` names
/// the cells done, the elapsed time, the time left from the steps done so
/// far, and each running cell's step.
#[test]
fn progress_lines_name_the_running_cells_steps_and_the_time_left() {
    let dir = temp_dir("exp_lines");
    let data = write_small(&dir, "small.parquet", 1500, 500);
    let spec = write_spec_steps(&dir, &data, r#"["td3bc"]"#, r#"["none"]"#, "[0]", 2_000_000);
    let text = std::fs::read_to_string(&spec).unwrap() + "[sweep]\n\"learner.steps\" = [60, 2000000]\n";
    std::fs::write(&spec, text).unwrap();
    let long = dir.join("out").join("cells").join("small__td3bc__none__s0__steps=2000000");
    let child = Command::new(env!("CARGO_BIN_EXE_uada"))
        .args(["experiment", spec.to_str().unwrap(), "--progress-every", "0.4"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while !long.join("cell.toml").exists() {
        assert!(t0.elapsed() < Duration::from_secs(120), "the second cell never started");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(2500));
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGINT);
    }
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let finished = err.lines().find(|l| l.starts_with("[1/2] small__td3bc__none__s0__steps=60: final ")).unwrap_or_else(|| panic!("{err}"));
    assert!(finished.contains("; ETA "), "{finished}");
    // periodic lines while the long cell runs, its step climbing
    let steps: Vec<u64> = err
        .lines()
        .filter_map(|l| l.strip_prefix("cells 1/2 | elapsed "))
        .filter_map(|l| l.split_once("; running: small__td3bc__none__s0__steps=2000000 ("))
        .filter_map(|(head, tail)| {
            let eta = head.split_once(" | ETA ")?.1;
            assert!(eta.split(':').count() == 3, "ETA as h:mm:ss: {head}");
            tail.strip_suffix("/2000000)")?.parse().ok()
        })
        .collect();
    assert!(steps.len() >= 2, "a line every 0.4 s with the running cell's step:\n{err}");
    assert!(steps.windows(2).all(|w| w[0] <= w[1]) && steps.last() > steps.first(), "{steps:?}");
    assert!(err.contains("small__td3bc__none__s0__steps=2000000: stopped by a signal"), "{err}");
    // a zero interval is refused by name
    let o =
        Command::new(env!("CARGO_BIN_EXE_uada")).args(["experiment", spec.to_str().unwrap(), "--progress-every", "0"]).output().unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("expected a positive number of seconds, got `0`"));
}

#[test]
fn bad_specs_are_refused_before_anything_runs() {
    let dir = temp_dir("exp_bad");
    let data = write_small(&dir, "small.parquet", 300, 300);
    let spec = write_spec(&dir, &data, r#"["td3bc", "sac"]"#, r#"["uada", "mixup"]"#, "[0]");
    let err = Experiment::load(&spec, None, None).unwrap_err().to_string();
    for part in ["unknown learner `sac`", "td3bc, cql, bcq, bear", "unknown augmenter `mixup`", "gaussian"] {
        assert!(err.contains(part), "{err:?} should mention {part:?}");
    }
    let text = std::fs::read_to_string(&spec)
        .unwrap()
        .replace("\"sac\"", "\"cql\"")
        .replace(", \"mixup\"", "")
        .replace(&data.display().to_string(), &dir.join("missing.parquet").display().to_string());
    std::fs::write(&spec, text).unwrap();
    let err = Experiment::load(&spec, None, None).unwrap_err().to_string();
    assert!(err.contains("missing.parquet") && err.contains("does not exist"), "{err}");

    let text = std::fs::read_to_string(&spec)
        .unwrap()
        .replace(&dir.join("missing.parquet").display().to_string(), &data.display().to_string())
        .replace("cql_n_actions = 4", "cql_alpha = -2.0");
    std::fs::write(&spec, text).unwrap();
    let err = Experiment::load(&spec, None, None).unwrap_err().to_string();
    assert!(err.contains("small__cql__uada__s0") && err.contains("learner.cql_alpha") && err.contains("-2"), "{err}");
    assert!(!dir.join("out").exists(), "nothing ran, nothing was written");

    // through the CLI: non-zero exit and the message
    let o = Command::new(env!("CARGO_BIN_EXE_uada")).args(["experiment", spec.to_str().unwrap()]).output().unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("learner.cql_alpha"));
}

/// `[sweep]`: every cell once per combination of the swept values, a
/// results.csv column per swept key, the values in the table's columns and
/// a plot of score against each swept value.
#[test]
fn a_sweep_runs_each_combination_with_a_column_per_key() {
    let dir = temp_dir("exp_sweep");
    let data = write_small(&dir, "small.parquet", 1500, 500);
    let spec = write_spec_steps(&dir, &data, r#"["td3bc"]"#, r#"["uada"]"#, "[0, 1]", 60);
    let text = std::fs::read_to_string(&spec).unwrap()
        + "[sweep]\n\"augment.lambda\" = [1e-4, 1e-2]\n\"augment.schedule\" = [\"async\", \"every_batch\"]\n";
    std::fs::write(&spec, text).unwrap();
    let exp = Experiment::load(&spec, None, None).unwrap();
    assert_eq!(exp.cells.len(), 8, "2 λ × 2 schedules × 2 seeds");
    assert!(
        exp.cells.iter().any(|c| c.id.ends_with("__lambda=0.01__schedule=every_batch")),
        "{:?}",
        exp.cells.iter().map(|c| &c.id).collect::<Vec<_>>()
    );
    for c in &exp.cells {
        let (lambda, schedule) = (&c.sweep[0].1, &c.sweep[1].1);
        assert_eq!(c.config.augment.lambda, lambda.parse::<f64>().unwrap());
        assert_eq!(format!("{:?}", c.config.augment.schedule).to_lowercase().replace("everybatch", "every_batch"), *schedule);
    }
    experiment::run(&exp, None).unwrap();
    let out = dir.join("out");
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert!(lines[0].starts_with("dataset,learner,augmenter,seed,augment.lambda,augment.schedule,final_score"), "{}", lines[0]);
    assert_eq!(lines.len(), 9);
    for schedule in ["async", "every_batch"] {
        assert_eq!(lines.iter().filter(|l| l.contains(&format!(",0.01,{schedule},"))).count(), 2, "{csv}");
    }
    // every-batch cells augment 64 rows per step
    let eb: Vec<&&str> = lines.iter().filter(|l| l.contains(",every_batch,")).collect();
    assert!(eb.iter().all(|l| l.ends_with(",64.000")), "{eb:?}");
    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(md.contains("TD3+BC+UADA (lambda=0.01, schedule=every_batch)"), "{md}");
    for f in ["sweep_lambda_small.png", "sweep_schedule_small.png", "steps_small.png"] {
        assert!(std::fs::read(out.join(f)).unwrap().starts_with(b"\x89PNG"), "{f}");
    }
    // a key the grid sets itself, or a malformed one, is refused by name
    let bad = std::fs::read_to_string(&spec).unwrap().replace("\"augment.lambda\"", "\"augment.method\"");
    std::fs::write(&spec, bad).unwrap();
    let e = Experiment::load(&spec, None, None).unwrap_err().to_string();
    assert!(e.contains("sweep.\"augment.method\""), "{e}");
}

/// `[published]`: each published score beside ours, with the seeds and
/// steps behind ours and both differences from the column without
/// augmentation; a dataset or column the grid lacks is refused by name.
#[test]
fn published_scores_are_tabled_beside_ours() {
    let dir = temp_dir("exp_published");
    let data = write_small(&dir, "small.parquet", 1500, 500);
    let spec = write_spec_steps(&dir, &data, r#"["td3bc"]"#, r#"["none", "gaussian"]"#, "[0, 1]", 40);
    let plain = std::fs::read_to_string(&spec).unwrap();
    let published = "[published]\nsource = \"a paper, Table 2\"\n[published.scores.small]\n\"TD3+BC\" = 29.0\n\"TD3+BC+S4RL-N\" = 32.5\n";
    std::fs::write(&spec, format!("{plain}{published}")).unwrap();
    let exp = Experiment::load(&spec, None, None).unwrap();
    experiment::run(&exp, None).unwrap();
    let out = dir.join("out");
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let mean = |aug: &str| {
        let v: Vec<f64> = csv
            .lines()
            .filter(|l| l.split(',').nth(2) == Some(aug))
            .map(|l| l.split(',').nth(4).unwrap().parse::<f64>().unwrap())
            .collect();
        assert_eq!(v.len(), 2, "{csv}");
        v.iter().sum::<f64>() / 2.0
    };
    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(md.contains("## Beside the published scores") && md.contains("Published: a paper, Table 2."), "{md}");
    let section = md.split_once("## Beside the published scores").unwrap().1;
    let row = section.lines().find(|l| l.starts_with("| small | TD3+BC+S4RL-N |")).unwrap_or_else(|| panic!("{md}"));
    let cols: Vec<&str> = row.split('|').map(str::trim).collect();
    assert!(cols[3].starts_with(&format!("{:.1} ± ", mean("gaussian"))) && cols[3].ends_with("(2 × 40)"), "{row}");
    assert_eq!(cols[4], "32.5", "{row}");
    assert_eq!(cols[5], format!("{:+.1}", mean("gaussian") - mean("none")), "{row}");
    assert_eq!(cols[6], "+3.5", "{row}");
    let base = section.lines().find(|l| l.starts_with("| small | TD3+BC |")).unwrap_or_else(|| panic!("{md}"));
    assert!(base.ends_with("| 29.0 | – | – |"), "{base}");
    // unknown dataset and a column the grid does not run
    let bad = published.replace("scores.small", "scores.nope").replace("\"TD3+BC+S4RL-N\"", "\"TD3+BC+UADA\"");
    std::fs::write(&spec, format!("{plain}{bad}")).unwrap();
    let e = Experiment::load(&spec, None, None).unwrap_err().to_string();
    assert!(e.contains("published.scores.nope: not a dataset of the grid") && e.contains("[\"small\"]"), "{e}");
    assert!(e.contains("published.scores.nope.\"TD3+BC+UADA\": not a column of the grid"), "{e}");
    // a column that only an [[extra]] grid runs is one of the grid's
    let uada = published.replace("\"TD3+BC+S4RL-N\"", "\"TD3+BC+UADA\"");
    std::fs::write(&spec, format!("{plain}[[extra]]\naugmenters = [\"uada\"]\n{uada}")).unwrap();
    Experiment::load(&spec, None, None).unwrap();
}

/// `[[beside]]`: each column beside the same column of another grid's
/// results.csv, matched on dataset, learner, augmenter and swept values
/// (numbers as numbers, a different value not matching); a folder without
/// results.csv is refused by its key.
#[test]
fn other_grids_columns_are_tabled_beside_ours() {
    let dir = temp_dir("exp_beside");
    let data = write_small(&dir, "small.parquet", 1500, 500);
    let spec = write_spec_steps(&dir, &data, r#"["td3bc"]"#, r#"["none"]"#, "[0]", 40);
    let theirs = dir.join("theirs");
    std::fs::create_dir_all(&theirs).unwrap();
    std::fs::write(
        theirs.join("results.csv"),
        "dataset,learner,augmenter,seed,augment.gaussian_std,final_score,best_score\n\
         small,td3bc,none,0,,5.0,6.0\n\
         small,td3bc,none,1,,7.0,7.0\n\
         small,td3bc,gaussian,0,0.03,10.0,11.0\n\
         small,td3bc,gaussian,1,3e-2,20.0,20.0\n\
         small,td3bc,gaussian,2,0.3,99.0,99.0\n\
         other,td3bc,none,0,,77.0,77.0\n",
    )
    .unwrap();
    let plain = std::fs::read_to_string(&spec).unwrap();
    let extra = "[[extra]]\naugmenters = [\"gaussian\"]\n[extra.sweep]\n\"augment.gaussian_std\" = [0.03]\n";
    let beside = |folders: &str| format!("[[beside]]\nlabel = \"their length\"\nresults = {folders}\n");
    std::fs::write(&spec, format!("{plain}{}{extra}", beside(&format!("[\"{}\"]", theirs.display())))).unwrap();
    let exp = Experiment::load(&spec, None, None).unwrap();
    experiment::run(&exp, None).unwrap();
    let out = dir.join("out");
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let ours = |aug: &str| -> f64 {
        let row = csv.lines().find(|l| l.split(',').nth(2) == Some(aug)).unwrap_or_else(|| panic!("{csv}"));
        let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
        let i = header.iter().position(|h| *h == "final_score").unwrap();
        row.split(',').nth(i).unwrap().parse().unwrap()
    };
    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    let section = md.split_once("## Beside their length").unwrap_or_else(|| panic!("{md}")).1;
    let row = |label: &str| -> Vec<String> {
        let l = section.lines().find(|l| l.starts_with(&format!("| small | {label} |"))).unwrap_or_else(|| panic!("{md}"));
        l.split('|').map(|c| c.trim().to_string()).collect()
    };
    let alone = row("TD3+BC");
    assert_eq!(alone[3], format!("{:.1} ± 0.0 (1)", ours("none")), "{alone:?}");
    assert_eq!(alone[4], "6.0 ± 1.0 (2)", "{alone:?}");
    assert_eq!(alone[5], format!("{:+.1}", ours("none") - 6.0), "{alone:?}");
    // 0.03 and 3e-2 are one value; 0.3 is another column
    let noise = row("TD3+BC+S4RL-N (gaussian_std=0.03)");
    assert_eq!(noise[4], "15.0 ± 5.0 (2)", "{noise:?}");
    assert_eq!(noise[5], format!("{:+.1}", ours("gaussian") - 15.0), "{noise:?}");
    assert!(!section.contains("| other |") && !section.contains("99.0"), "{section}");
    // a folder that holds no results.csv
    let missing = dir.join("nowhere");
    std::fs::write(&spec, format!("{plain}{}{extra}", beside(&format!("[\"{}\", \"{}\"]", theirs.display(), missing.display())))).unwrap();
    let e = Experiment::load(&spec, None, None).unwrap_err().to_string();
    assert!(e.contains("beside[0].results[1]: ") && e.contains("nowhere/results.csv not found"), "{e}");
}

/// The medians of the augmentation table come from `LogHist::quantile`:
/// exact up to interpolation inside a half-decade count.
#[test]
fn log_hist_quantiles_interpolate_inside_their_count() {
    use uada::pipeline::resume::LogHist;
    assert_eq!(LogHist::default().quantile(0.5), None);
    let mut h = LogHist::default();
    // log-uniform over 1e-3 … 1e3
    for i in 0..6000 {
        h.add(10f64.powf(-3.0 + 6.0 * (i as f64 + 0.5) / 6000.0));
    }
    for (q, want) in [(0.5, 1.0), (0.25, 10f64.powf(-1.5)), (0.9, 10f64.powf(2.4))] {
        let got = h.quantile(q).unwrap();
        assert!((got.log10() - want.log10()).abs() < 0.01, "q {q}: {got} vs {want}");
    }
    let mut zeros = LogHist::default();
    zeros.add(0.0);
    assert!(zeros.quantile(0.5).unwrap() <= 10f64.powf(LogHist::LOWEST + 0.5));
}

/// `[[extra]]`: a UADA sweep in the same tables as the baselines of the
/// main grid; results.csv leaves the swept column empty for the main
/// grid's rows, and the comparison section sets each UADA column against
/// the best S4RL column, the learner without augmentation and the
/// dropout-matched control (no augmentation, UADA's dropout 0.1; the
/// control at dropout 0.2 is not matched).
#[test]
fn extra_grids_share_the_tables_and_the_comparison() {
    let dir = temp_dir("exp_extra");
    let data = write_small(&dir, "small.parquet", 1500, 500);
    let spec = write_spec_steps(&dir, &data, r#"["td3bc"]"#, r#"["none", "gaussian", "adversarial"]"#, "[0, 1]", 60);
    let plain = std::fs::read_to_string(&spec).unwrap();
    let extra = "[[extra]]\naugmenters = [\"uada\"]\n[extra.sweep]\n\"augment.lambda\" = [1e-4, 1e-3, 1e-2]\n\n[[extra]]\naugmenters = [\"none\"]\n[extra.sweep]\n\"learner.dropout\" = [0.2, 0.1]\n";
    std::fs::write(&spec, format!("{plain}{extra}")).unwrap();
    let exp = Experiment::load(&spec, None, None).unwrap();
    assert_eq!(exp.cells.len(), 6 + 6 + 4, "3 baselines × 2 seeds, then 3 λ × 2 seeds, then 2 dropouts × 2 seeds");
    experiment::run(&exp, None).unwrap();
    let out = dir.join("out");
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert!(lines[0].starts_with("dataset,learner,augmenter,seed,augment.lambda,learner.dropout,final_score"), "{}", lines[0]);
    assert!(lines.iter().filter(|l| l.contains(",none,") || l.contains(",gaussian,")).all(|l| l.split(',').nth(4) == Some("")), "{csv}");
    assert_eq!(lines.iter().filter(|l| l.contains(",uada,") && l.split(',').nth(4) == Some("0.01")).count(), 2, "{csv}");
    // final scores of one augmenter at one λ (empty: unswept), dropout unswept
    let finals = |aug: &str, lambda: &str| -> Vec<f64> {
        lines[1..]
            .iter()
            .filter(|l| l.split(',').nth(2) == Some(aug) && l.split(',').nth(4) == Some(lambda) && l.split(',').nth(5) == Some(""))
            .map(|l| l.split(',').nth(6).unwrap().parse().unwrap())
            .collect()
    };
    let ms = |v: &[f64]| {
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (m, (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt())
    };
    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    // eight columns: a row per column, a column per dataset, the best in bold
    let finals_table = md.split_once("## Final score").unwrap().1.split_once("## Best").unwrap().0;
    assert!(finals_table.contains("| column | small |\n|---|---|\n| TD3+BC | "), "{md}");
    for label in [
        "TD3+BC+S4RL-Adv",
        "TD3+BC+UADA (lambda=0.0001)",
        "TD3+BC+UADA (lambda=0.001)",
        "TD3+BC+UADA (lambda=0.01)",
        "TD3+BC (dropout=0.1)",
    ] {
        assert!(finals_table.contains(&format!("\n| {label} | ")), "{label}: {md}");
    }
    assert_eq!(finals_table.matches("**").count(), 2, "one best: {finals_table}");
    let section = md.split_once("## UADA against the baselines").unwrap_or_else(|| panic!("{md}")).1;
    let (n, a) = (ms(&finals("gaussian", "")), ms(&finals("adversarial", "")));
    let (best_label, best) = if a.0 > n.0 { ("TD3+BC+S4RL-Adv", a) } else { ("TD3+BC+S4RL-N", n) };
    let none = ms(&finals("none", ""));
    // the dropout sweep's column of results.csv (after augment.lambda)
    let control: Vec<f64> = lines[1..]
        .iter()
        .filter(|l| l.split(',').nth(2) == Some("none") && l.split(',').nth(5) == Some("0.1"))
        .map(|l| l.split(',').nth(6).unwrap().parse().unwrap())
        .collect();
    assert_eq!(control.len(), 2, "{csv}");
    let control = ms(&control);
    for lambda in ["0.0001", "0.01"] {
        let row = section
            .lines()
            .find(|l| l.starts_with(&format!("| small | TD3+BC+UADA (lambda={lambda}) |")))
            .unwrap_or_else(|| panic!("{section}"));
        let cols: Vec<&str> = row.split('|').map(str::trim).collect();
        let u = ms(&finals("uada", lambda));
        assert!(cols[4].starts_with(&format!("{best_label}: ")), "{row}");
        assert!(cols[10].starts_with("TD3+BC (dropout=0.1): "), "{row}");
        for (col, other, word_col) in [(5, best, 6), (8, none, 9), (11, control, 12)] {
            let d = u.0 - other.0;
            assert_eq!(cols[col], format!("{d:+.1}"), "{row}");
            let word = if d > u.1 + other.1 {
                "better, beyond the seed spread"
            } else if d < -(u.1 + other.1) {
                "worse, beyond the seed spread"
            } else {
                "within the seed spread"
            };
            assert_eq!(cols[word_col], word, "{row}");
        }
    }
    // the augmentation table: S4RL computes no Var (a dash), UADA does
    let augmentation = md.split_once("## Augmentation").unwrap_or_else(|| panic!("{md}")).1;
    for (label, has_var) in [("TD3+BC+S4RL-N", false), ("TD3+BC+S4RL-Adv", false), ("TD3+BC+UADA (lambda=0.001)", true)] {
        let row = augmentation.lines().find(|l| l.starts_with(&format!("| small | {label} |"))).unwrap_or_else(|| panic!("{augmentation}"));
        let var = row.split('|').map(str::trim).nth(4).unwrap();
        assert_eq!(var.parse::<f64>().is_ok_and(|v| v > 0.0), has_var, "Var in {row}");
        assert!(has_var || var == "–", "{row}");
    }
    assert!(std::fs::read(out.join("sweep_lambda_small.png")).unwrap().starts_with(b"\x89PNG"));
    // a dataset outside the grid, a cell the grid has, a key the grid sets
    for (bad, want) in [
        ("[[extra]]\ndatasets = [\"elsewhere.parquet\"]\n", "extra[0].datasets: elsewhere.parquet is not among the grid's datasets"),
        ("[[extra]]\naugmenters = [\"none\"]\n", "extra[0]: cell small__td3bc__none__s0 is already in the grid"),
        ("[[extra]]\n[extra.sweep]\n\"augment.method\" = [\"uada\"]\n", "extra[0].sweep.\"augment.method\": set by the grid itself"),
    ] {
        std::fs::write(&spec, format!("{plain}{bad}")).unwrap();
        let e = Experiment::load(&spec, None, None).unwrap_err().to_string();
        assert!(e.contains(want), "{e}");
    }
}

/// The columns of results.csv that do not depend on timing, row by row.
fn scores(out: &Path) -> Vec<String> {
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let keep: Vec<usize> = header.iter().enumerate().filter(|(_, h)| !matches!(**h, "wall_s" | "updates_per_s")).map(|(i, _)| i).collect();
    lines.map(|l| keep.iter().map(|&i| l.split(',').nth(i).unwrap_or("")).collect::<Vec<_>>().join(",")).collect()
}

/// A Slurm array's way: `--list` numbers the cells, `--cell I` runs one
/// (a finished cell is left alone), `--max-cells 0` writes the tables; the
/// folder then holds what a local run of the whole grid writes.
#[test]
fn cells_run_one_by_one_equal_the_local_grid() {
    let dir = temp_dir("exp_cells");
    let data = write_small(&dir, "small.parquet", 1500, 500);
    let spec = write_spec(&dir, &data, r#"["td3bc"]"#, r#"["none"]"#, "[0, 1, 2]");
    let local = dir.join("local");
    let exp = Experiment::load(&spec, Some(&local), None).unwrap();
    experiment::run(&exp, None).unwrap();
    let uada = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_uada")).arg("experiment").arg(&spec).args(args).output().unwrap();
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8(out.stdout).unwrap()
    };
    let sliced = dir.join("sliced");
    let s = sliced.to_str().unwrap();
    let list = uada(&["--out", s, "--list"]);
    let rows: Vec<Vec<&str>> = list.lines().map(|l| l.split('\t').collect()).collect();
    assert_eq!(rows.len(), 3, "{list}");
    for (i, r) in rows.iter().enumerate() {
        assert_eq!((r[0], r[2]), (i.to_string().as_str(), "to run"), "{list}");
        assert_eq!(r[1], exp.cells[i].id);
    }
    // Before any cell has run, `--max-cells 0` writes empty tables.
    uada(&["--out", s, "--max-cells", "0"]);
    let md = std::fs::read_to_string(sliced.join("results.md")).unwrap();
    assert!(md.contains("0 of 3 runs finished; their learners ran 0 s in all (every resumed part counted)."), "{md}");
    // in an order a scheduler might pick, one twice
    for i in ["2", "0", "2", "1"] {
        uada(&["--out", s, "--cell", i]);
    }
    let summary = std::fs::metadata(sliced.join("cells").join(&exp.cells[2].id).join("summary.json")).unwrap().modified().unwrap();
    uada(&["--out", s, "--cell", "2"]);
    let again = std::fs::metadata(sliced.join("cells").join(&exp.cells[2].id).join("summary.json")).unwrap().modified().unwrap();
    assert_eq!(summary, again, "a finished cell is not rerun");
    assert!(uada(&["--out", s, "--list"]).lines().all(|l| l.ends_with("\tfinished")));
    std::fs::remove_file(sliced.join("results.csv")).unwrap();
    uada(&["--out", s, "--max-cells", "0"]);
    assert_eq!(scores(&sliced), scores(&local));
    let out = Command::new(env!("CARGO_BIN_EXE_uada")).arg("experiment").arg(&spec).args(["--out", s, "--cell", "3"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("--cell 3") && err.contains("0 to 2"), "{err}");
}
