//! `uada experiment SPEC.toml`: a grid of datasets × learners × augmenters ×
//! seeds, each cell a pipeline run, summarised as the paper's table.
//!
//! A spec names a base pipeline file and the grid:
//!
//! ```toml
//! name = "pendulum-grid"
//! base = "../quickstart.toml"        # relative to the spec file
//! datasets = ["data/pendulum-medium-v0.parquet"]   # relative to the working directory
//! learners = ["td3bc", "cql"]
//! augmenters = ["none", "gaussian", "adversarial", "uada"]
//! seeds = [0, 1, 2]
//! jobs = 1                           # cells run at once (--jobs overrides)
//! [overrides.learner]                # merged into every cell's pipeline
//! steps = 10000
//! [learner_overrides.cql]            # merged into [learner] of CQL cells
//! hidden = [64, 64]
//! [augment_overrides.uada]           # merged into [augment] of UADA cells
//! lambda = 1e-4
//! [sweep]                            # every cell once per combination,
//! "augment.lambda" = [1e-4, 1e-3]    # set after the overrides
//! "augment.schedule" = ["async", "every_batch"]
//! [published]                        # scores from a paper, shown beside ours
//! source = "UADA paper, Table 2 (D4RL hopper-*-v2, 1M steps)"
//! [published.scores.hopper-medium-v0]   # a dataset of the grid (file stem)
//! "TD3+BC" = 29.0                    # a column label of the grid
//! "TD3+BC+UADA" = 32.5
//! ```
//!
//! Every cell's pipeline is built and validated, and every dataset opened,
//! before the first cell runs. Each cell runs in `OUT/cells/<id>/` and
//! keeps its resolved pipeline as `cell.toml`; a cell whose `summary.json`
//! exists and whose `cell.toml` matches is finished and is not rerun, so an
//! interrupted experiment resumes where it stopped (a changed cell is rerun).
//! A failing cell stops the experiment with its id; finished cells stay.
//!
//! A swept cell's id ends in `__<last key part>=<value>` per swept key.
//!
//! Outputs in `OUT/`: `results.csv` (one row per run, a column per swept
//! key), `results.md` (mean ± std over seeds per dataset and
//! learner+augmenter+swept values, best per dataset in bold, for the final and
//! the best score; then each UADA column against the best S4RL column and
//! the learner without augmentation, with a verdict on the seed spread,
//! and per augmenting column what the augmenter did), `curves_<dataset>.png`
//! (normalised score against step, mean and ±std band over seeds),
//! `sweep_<key>_<dataset>.png` (final score against each swept value of a
//! key swept over two or more, mean ± std over seeds, one line per setting
//! of the other axes) and, when UADA cells ran, `uada_<dataset>.png` (the
//! distributions of Var and of the step length ‖δ‖).
//!
//! `[[extra]]` adds grids to the same tables (see [`ExtraGrid`]), such as
//! a UADA sweep on one dataset beside the main grid's baselines:
//!
//! ```toml
//! [[extra]]
//! datasets = ["data/mujoco/hopper-medium-v0.parquet"]
//! augmenters = ["uada"]
//! [extra.sweep]
//! "augment.lambda" = [1e-4, 1e-3]
//! "augment.mc_samples" = [20]      # one value: set and labelled, not plotted
//! ```
//!
//! With `[published]`, `results.md` ends with a table of each published
//! score beside ours (final score, seeds and learner steps behind it) and
//! each column's difference from the column without augmentation, ours
//! and published: published scores come from other data and budgets, so
//! the differences between augmenters are what compares. A swept column
//! is compared under its base label (one row per setting) when the grid
//! has no column of that label with the base pipeline's settings.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use serde::Deserialize;

use crate::learner::Algo;
use crate::pipeline::config::PipelineConfig;
use crate::error::{Error, Result};
use crate::data::io::TransitionReader;
use crate::data::schema::Transitions;
use crate::replay::Normalizer;
use crate::pipeline::{self, RunOptions, RunSummary};

/// Augmenter names a grid accepts.
pub const AUGMENTER_NAMES: [&str; 4] = ["none", "uada", "gaussian", "adversarial"];

/// An experiment file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentSpec {
    #[serde(default)]
    pub name: Option<String>,
    /// Base pipeline file (relative to the spec file).
    pub base: PathBuf,
    pub datasets: Vec<PathBuf>,
    pub learners: Vec<String>,
    pub augmenters: Vec<String>,
    pub seeds: Vec<u64>,
    /// Output folder (default `runs/experiments/<name>`).
    #[serde(default)]
    pub out: Option<PathBuf>,
    #[serde(default = "one")]
    pub jobs: usize,
    /// Tables merged into every cell's pipeline (`[overrides.learner]`, …).
    #[serde(default)]
    pub overrides: toml::Table,
    /// Per learner: merged into `[learner]`.
    #[serde(default)]
    pub learner_overrides: BTreeMap<String, toml::Table>,
    /// Per augmenter: merged into `[augment]`.
    #[serde(default)]
    pub augment_overrides: BTreeMap<String, toml::Table>,
    /// Values to sweep, per dotted pipeline key (`"augment.lambda" = [1e-4,
    /// 1e-3]`): every cell of the grid runs once per combination, after all
    /// overrides (a swept key wins).
    #[serde(default)]
    pub sweep: BTreeMap<String, Vec<toml::Value>>,
    /// More cells in the same tables (`[[extra]]`): each a grid of its own
    /// over the main grid's base and overrides, usually with a sweep.
    #[serde(default)]
    pub extra: Vec<ExtraGrid>,
    /// Published scores to show beside ours.
    #[serde(default)]
    pub published: Option<Published>,
}

/// `[[extra]]`: a further grid in the same experiment. Lists it leaves out
/// are the main grid's; its datasets must be among the main grid's; its
/// `sweep` replaces the main one (and may be empty). Its cells share the
/// tables, the plots and the output folder with the main grid's, so a
/// swept UADA column stands beside the baselines it is compared with; a
/// cell already in the grid (the same id) is an error.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExtraGrid {
    #[serde(default)]
    pub datasets: Option<Vec<PathBuf>>,
    #[serde(default)]
    pub learners: Option<Vec<String>>,
    #[serde(default)]
    pub augmenters: Option<Vec<String>>,
    #[serde(default)]
    pub seeds: Option<Vec<u64>>,
    #[serde(default)]
    pub sweep: BTreeMap<String, Vec<toml::Value>>,
}

/// One grid's lists, the main one's or an `[[extra]]`'s with its gaps
/// filled.
struct Axes<'a> {
    datasets: &'a [PathBuf],
    learners: &'a [String],
    augmenters: &'a [String],
    seeds: &'a [u64],
    sweep: &'a BTreeMap<String, Vec<toml::Value>>,
}

/// `[published]`: scores from a paper, per dataset of the grid and column
/// label ([`column_label`]).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Published {
    /// Where the numbers come from (printed above the table).
    pub source: String,
    /// Dataset (file stem) → column label → score.
    pub scores: BTreeMap<String, BTreeMap<String, f64>>,
}

fn one() -> usize {
    1
}

/// One run of the grid.
#[derive(Debug, Clone)]
pub struct Cell {
    pub id: String,
    pub dataset: String,
    pub learner: String,
    pub augmenter: String,
    pub seed: u64,
    /// The swept keys and this cell's value of each (as written in TOML).
    pub sweep: Vec<(String, String)>,
    /// The resolved pipeline file.
    pub toml: String,
    pub config: PipelineConfig,
    pub dir: PathBuf,
}

/// A loaded, checked experiment.
#[derive(Debug, Clone)]
pub struct Experiment {
    pub name: String,
    pub out: PathBuf,
    pub jobs: usize,
    pub cells: Vec<Cell>,
    pub published: Option<Published>,
}

/// One row of `results.csv`.
#[derive(Debug, Clone)]
pub struct ResultRow {
    pub cell: Cell,
    pub summary: RunSummary,
    /// Whether this invocation ran the cell (false: finished earlier).
    pub ran_now: bool,
}

/// What [`run`] did.
#[derive(Debug, Clone)]
pub struct ExperimentReport {
    pub rows: Vec<ResultRow>,
    pub skipped: usize,
    pub ran: usize,
    pub wall_s: f64,
    pub out: PathBuf,
}

fn merge(into: &mut toml::Table, from: &toml::Table) {
    for (k, v) in from {
        match (into.get_mut(k), v) {
            (Some(toml::Value::Table(a)), toml::Value::Table(b)) => merge(a, b),
            _ => {
                into.insert(k.clone(), v.clone());
            }
        }
    }
}

fn table_mut<'a>(t: &'a mut toml::Table, key: &str) -> &'a mut toml::Table {
    let v = t
        .entry(key.to_string())
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    if !v.is_table() {
        *v = toml::Value::Table(toml::Table::new());
    }
    v.as_table_mut().expect("made a table above")
}

fn stem(p: &Path) -> String {
    p.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| p.display().to_string())
}

impl ExperimentSpec {
    /// Every problem of the spec's own values (names, lists, datasets),
    /// each naming its key; `jobs` is the value in force.
    fn problems(&self, jobs: usize) -> Vec<String> {
        let mut problems = Vec::new();
    name_problems("", &self.learners, &self.augmenters, &mut problems);
    for (key, list_len) in [
        ("datasets", self.datasets.len()),
        ("learners", self.learners.len()),
        ("augmenters", self.augmenters.len()),
        ("seeds", self.seeds.len()),
    ] {
        if list_len == 0 {
            problems.push(format!("{key}: must list at least one entry"));
        }
    }
    // Overrides of a known learner/augmenter outside the grid are kept for
    // later grids; an unknown name is a typo.
    for k in self.learner_overrides.keys() {
        if !Algo::NAMES.contains(&k.as_str()) {
            problems.push(format!(
                "learner_overrides.{k}: unknown learner `{k}`; expected one of {}",
                Algo::NAMES.join(", ")
            ));
        }
    }
    for k in self.augment_overrides.keys() {
        if !AUGMENTER_NAMES.contains(&k.as_str()) {
            problems.push(format!(
                "augment_overrides.{k}: unknown augmenter `{k}`; expected one of {}",
                AUGMENTER_NAMES.join(", ")
            ));
        }
    }
    if jobs == 0 {
        problems.push("jobs: must be at least 1, got 0".into());
    }
    sweep_problems("sweep", &self.sweep, &mut problems);
    for (i, x) in self.extra.iter().enumerate() {
        let at = format!("extra[{i}]");
        name_problems(&format!("{at}."), x.learners.as_deref().unwrap_or_default(), x.augmenters.as_deref().unwrap_or_default(), &mut problems);
        for d in x.datasets.iter().flatten() {
            if !self.datasets.contains(d) {
                problems.push(format!("{at}.datasets: {} is not among the grid's datasets", d.display()));
            }
        }
        for (key, empty) in [
            ("datasets", x.datasets.as_ref().is_some_and(Vec::is_empty)),
            ("learners", x.learners.as_ref().is_some_and(Vec::is_empty)),
            ("augmenters", x.augmenters.as_ref().is_some_and(Vec::is_empty)),
            ("seeds", x.seeds.as_ref().is_some_and(Vec::is_empty)),
        ] {
            if empty {
                problems.push(format!("{at}.{key}: must list at least one entry (or be left out)"));
            }
        }
        sweep_problems(&format!("{at}.sweep"), &x.sweep, &mut problems);
    }
    let mut stems = std::collections::HashSet::new();
    for d in &self.datasets {
        if !d.exists() {
            problems.push(format!("datasets: {} does not exist", d.display()));
        } else if let Err(e) = TransitionReader::open(d) {
            problems.push(format!("datasets: {e}"));
        }
        if !stems.insert(stem(d)) {
            problems.push(format!("datasets: two datasets are named `{}`", stem(d)));
        }
    }
    if let Some(p) = &self.published {
        let labels: Vec<String> = self
            .learners
            .iter()
            .flat_map(|l| self.augmenters.iter().map(move |a| column_label(l, a)))
            .collect();
        for (d, scores) in &p.scores {
            if !stems.contains(d) {
                let mut known: Vec<&String> = stems.iter().collect();
                known.sort();
                problems.push(format!("published.scores.{d}: not a dataset of the grid; expected one of {known:?}"));
            }
            for label in scores.keys() {
                if !labels.contains(label) {
                    problems.push(format!("published.scores.{d}.\"{label}\": not a column of the grid; expected one of {labels:?}"));
                }
            }
        }
    }
        problems
    }
}

/// Unknown learner and augmenter names, each naming `{at}learners` or
/// `{at}augmenters`.
fn name_problems(at: &str, learners: &[String], augmenters: &[String], problems: &mut Vec<String>) {
    for l in learners {
        if !Algo::NAMES.contains(&l.as_str()) {
            problems.push(format!("{at}learners: unknown learner `{l}`; expected one of {}", Algo::NAMES.join(", ")));
        }
    }
    for a in augmenters {
        if !AUGMENTER_NAMES.contains(&a.as_str()) {
            problems.push(format!("{at}augmenters: unknown augmenter `{a}`; expected one of {}", AUGMENTER_NAMES.join(", ")));
        }
    }
}

/// The problems of one `[sweep]` table, each naming `at."key"`.
fn sweep_problems(at: &str, sweep: &BTreeMap<String, Vec<toml::Value>>, problems: &mut Vec<String>) {
    for (key, values) in sweep {
        let parts: Vec<&str> = key.split('.').collect();
        if parts.len() < 2 || parts.iter().any(|p| p.is_empty()) {
            problems.push(format!("{at}.\"{key}\": expected a dotted pipeline key such as \"augment.lambda\""));
        } else if ["name", "seed", "dataset.path", "learner.algo", "augment.method"].contains(&key.as_str()) {
            problems.push(format!("{at}.\"{key}\": set by the grid itself (datasets, learners, augmenters, seeds)"));
        }
        if values.is_empty() {
            problems.push(format!("{at}.\"{key}\": must list at least one value"));
        }
        if values.iter().any(|v| v.is_table() || v.is_array()) {
            problems.push(format!("{at}.\"{key}\": values must be numbers, strings or booleans"));
        }
    }
}

impl Experiment {
    /// Reads a spec, builds every cell and checks everything a run would
    /// need; all problems are reported together.
    pub fn load(spec_path: &Path, out: Option<&Path>, jobs: Option<usize>) -> Result<Experiment> {
        let text = std::fs::read_to_string(spec_path).map_err(|e| Error::io(spec_path, e))?;
        let spec: ExperimentSpec = toml::from_str(&text)
            .map_err(|e| Error::config(format!("{}: {}", spec_path.display(), e.to_string().trim_end())))?;
        let jobs = jobs.unwrap_or(spec.jobs);
        let mut problems = spec.problems(jobs);
        let base_path = spec_path.parent().unwrap_or(Path::new(".")).join(&spec.base);
        let base_text = match std::fs::read_to_string(&base_path) {
            Ok(t) => Some(t),
            Err(e) => {
                problems.push(format!("base: {}: {e}", base_path.display()));
                None
            }
        };
        if !problems.is_empty() {
            return Err(Error::Config { problems });
        }
        let base: toml::Table = toml::from_str(base_text.as_deref().unwrap_or(""))
            .map_err(|e| Error::config(format!("{}: {}", base_path.display(), e.to_string().trim_end())))?;
        let name = spec.name.clone().unwrap_or_else(|| stem(spec_path));
        let out = out
            .map(Path::to_path_buf)
            .or(spec.out.clone())
            .unwrap_or_else(|| Path::new("runs").join("experiments").join(&name));

        let cells = build_cells(&spec, &base, &out, &mut problems)?;
        // dims and environment, once per dataset
        let mut seen = std::collections::HashSet::new();
        for c in &cells {
            if seen.insert(c.dataset.clone()) {
                if let Err(e) = pipeline::check(&c.config) {
                    problems.push(format!("cell {}: {e}", c.id));
                }
            }
        }
        if !problems.is_empty() {
            return Err(Error::Config { problems });
        }
        Ok(Experiment { name, out, jobs, cells, published: spec.published })
    }
}

/// Every cell of the grid and of each `[[extra]]`: the base pipeline with
/// the overrides, the cell's dataset, learner, augmenter and seed merged
/// in, then its swept values; a cell whose pipeline is invalid, or whose
/// id is taken, adds its problems.
fn build_cells(spec: &ExperimentSpec, base: &toml::Table, out: &Path, problems: &mut Vec<String>) -> Result<Vec<Cell>> {
    let main = Axes { datasets: &spec.datasets, learners: &spec.learners, augmenters: &spec.augmenters, seeds: &spec.seeds, sweep: &spec.sweep };
    let mut grids = vec![("grid".to_string(), main)];
    for (i, x) in spec.extra.iter().enumerate() {
        grids.push((
            format!("extra[{i}]"),
            Axes {
                datasets: x.datasets.as_deref().unwrap_or(&spec.datasets),
                learners: x.learners.as_deref().unwrap_or(&spec.learners),
                augmenters: x.augmenters.as_deref().unwrap_or(&spec.augmenters),
                seeds: x.seeds.as_deref().unwrap_or(&spec.seeds),
                sweep: &x.sweep,
            },
        ));
    }
    let mut cells: Vec<Cell> = Vec::new();
    for (at, g) in &grids {
        for d in g.datasets {
            for l in g.learners {
                for a in g.augmenters {
                    for &seed in g.seeds {
                        for combo in sweep_combinations(g.sweep) {
                            if let Some(c) = build_cell(spec, base, out, (d, l, a, seed), &combo, problems)? {
                                if cells.iter().any(|x| x.id == c.id) {
                                    problems.push(format!("{at}: cell {} is already in the grid", c.id));
                                } else {
                                    cells.push(c);
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    Ok(cells)
}

/// One cell (`None`, with its problem added, when its pipeline does not parse).
fn build_cell(
    spec: &ExperimentSpec,
    base: &toml::Table,
    out: &Path,
    (d, l, a, seed): (&PathBuf, &String, &String, u64),
    combo: &[(String, toml::Value)],
    problems: &mut Vec<String>,
) -> Result<Option<Cell>> {
    let mut id = format!("{}__{l}__{a}__s{seed}", stem(d));
    for (key, v) in combo {
        let short = key.rsplit('.').next().unwrap_or(key);
        let _ = write!(id, "__{short}={}", value_text(v).replace(['/', ' ', '"'], "_"));
    }
    let mut t = base.clone();
    merge(&mut t, &spec.overrides);
    t.insert("name".into(), toml::Value::String(id.clone()));
    t.insert("seed".into(), toml::Value::Integer(seed as i64));
    table_mut(&mut t, "dataset").insert("path".into(), toml::Value::String(d.display().to_string()));
    table_mut(&mut t, "learner").insert("algo".into(), toml::Value::String(l.clone()));
    table_mut(&mut t, "augment").insert("method".into(), toml::Value::String(a.clone()));
    if let Some(o) = spec.learner_overrides.get(l) {
        merge(table_mut(&mut t, "learner"), o);
    }
    if let Some(o) = spec.augment_overrides.get(a) {
        merge(table_mut(&mut t, "augment"), o);
    }
    for (key, v) in combo {
        let mut parts: Vec<&str> = key.split('.').collect();
        let last = parts.pop().expect("checked: dotted");
        let mut at = &mut t;
        for p in parts {
            at = table_mut(at, p);
        }
        at.insert(last.to_string(), v.clone());
    }
    let text = toml::to_string(&t).map_err(|e| Error::Other(format!("cell {id}: {e}")))?;
    match PipelineConfig::from_toml(&text, Path::new(&format!("{id}.toml"))) {
        Ok(cfg) => {
            problems.extend(cfg.problems().into_iter().map(|p| format!("cell {id}: {p}")));
            Ok(Some(Cell {
                dir: out.join("cells").join(&id),
                id,
                dataset: stem(d),
                learner: l.clone(),
                augmenter: a.clone(),
                seed,
                sweep: combo.iter().map(|(k, v)| (k.clone(), value_text(v))).collect(),
                toml: text,
                config: cfg,
            }))
        }
        Err(e) => {
            problems.push(format!("cell {id}: {e}"));
            Ok(None)
        }
    }
}

/// Every combination of the swept values, keys in order (one empty
/// combination without a sweep).
fn sweep_combinations(sweep: &BTreeMap<String, Vec<toml::Value>>) -> Vec<Vec<(String, toml::Value)>> {
    let mut combos = vec![Vec::new()];
    for (key, values) in sweep {
        combos = combos
            .into_iter()
            .flat_map(|c| {
                values.iter().map(move |v| {
                    let mut c = c.clone();
                    c.push((key.clone(), v.clone()));
                    c
                })
            })
            .collect();
    }
    combos
}

/// A swept value as a table cell shows it (strings without quotes).
fn value_text(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

impl Cell {
    /// This cell's value of a swept key, if its grid sweeps it.
    pub fn swept(&self, key: &str) -> Option<&str> {
        self.sweep.iter().find(|(k, _)| k == key).map(|(_, v)| v.as_str())
    }
}

/// Every swept key of the experiment, in order of first appearance.
fn swept_keys(exp: &Experiment) -> Vec<String> {
    let mut keys: Vec<String> = Vec::new();
    for c in &exp.cells {
        for (k, _) in &c.sweep {
            if !keys.contains(k) {
                keys.push(k.clone());
            }
        }
    }
    keys
}

/// The finished summary of a cell, if its folder holds one for the same pipeline.
pub fn finished(cell: &Cell) -> Option<RunSummary> {
    let toml = std::fs::read_to_string(cell.dir.join("cell.toml")).ok()?;
    if toml != cell.toml {
        return None;
    }
    let json = std::fs::read(cell.dir.join("summary.json")).ok()?;
    serde_json::from_slice(&json).ok()
}

/// Runs every unfinished cell (`jobs` at a time), then writes the results.
/// `max_cells` stops after that many cells have run in this invocation
/// (the rest stay for a later resume).
pub fn run(exp: &Experiment, max_cells: Option<usize>) -> Result<ExperimentReport> {
    let started = Instant::now();
    std::fs::create_dir_all(exp.out.join("cells")).map_err(|e| Error::io(&exp.out, e))?;
    let mut rows: Vec<Option<ResultRow>> = vec![None; exp.cells.len()];
    let mut todo = Vec::new();
    for (i, c) in exp.cells.iter().enumerate() {
        match finished(c) {
            Some(summary) => {
                rows[i] = Some(ResultRow {
                    cell: c.clone(),
                    summary,
                    ran_now: false,
                })
            }
            None => todo.push(i),
        }
    }
    let skipped = exp.cells.len() - todo.len();
    if skipped > 0 {
        eprintln!("{}: {skipped} of {} cells finished earlier; not rerun", exp.name, exp.cells.len());
    }
    if let Some(m) = max_cells {
        todo.truncate(m);
    }
    let total = todo.len();
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let results = Mutex::new(Vec::new());
    let error: Mutex<Option<Error>> = Mutex::new(None);
    let jobs = exp.jobs.max(1).min(total.max(1));
    // Each job gets a share of the cores for its augmenter.
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2);
    let aug_threads = (cores / jobs).saturating_sub(1).max(1);
    std::thread::scope(|s| {
        for _ in 0..jobs {
            s.spawn(|| loop {
                if failed.load(Ordering::Relaxed) {
                    return;
                }
                let k = next.fetch_add(1, Ordering::Relaxed);
                if k >= total {
                    return;
                }
                let cell = &exp.cells[todo[k]];
                let t0 = Instant::now();
                let outcome = (|| -> Result<RunSummary> {
                    std::fs::create_dir_all(&cell.dir).map_err(|e| Error::io(&cell.dir, e))?;
                    let _ = std::fs::remove_file(cell.dir.join("summary.json"));
                    crate::data::io::write_atomic(cell.dir.join("cell.toml"), cell.toml.as_bytes())?;
                    let opts = RunOptions {
                        out: Some(cell.dir.clone()),
                        augment_threads: aug_threads,
                        learner_threads: 1,
                        progress: false,
                        // a cell killed part-way continues from its last checkpoint
                        resume: true,
                        ..RunOptions::default()
                    };
                    pipeline::run(&cell.config, &opts)
                })();
                match outcome {
                    Ok(summary) => {
                        let n = done.fetch_add(1, Ordering::Relaxed) + 1;
                        eprintln!(
                            "[{n}/{total}] {}: final {}, best {} ({:.0} s, {:.0} updates/s)",
                            cell.id,
                            fmt_opt(summary.final_score),
                            fmt_opt(summary.best_score),
                            t0.elapsed().as_secs_f64(),
                            summary.updates_per_s
                        );
                        results.lock().unwrap_or_else(|p| p.into_inner()).push((todo[k], summary));
                    }
                    Err(e) => {
                        failed.store(true, Ordering::Relaxed);
                        let mut slot = error.lock().unwrap_or_else(|p| p.into_inner());
                        if slot.is_none() {
                            *slot = Some(Error::Stage {
                                stage: format!("experiment cell {}", cell.id),
                                source: Box::new(e),
                            });
                        }
                        return;
                    }
                }
            });
        }
    });
    for (i, summary) in results.into_inner().unwrap_or_else(|p| p.into_inner()) {
        rows[i] = Some(ResultRow {
            cell: exp.cells[i].clone(),
            summary,
            ran_now: true,
        });
    }
    let ran = rows.iter().flatten().filter(|r| r.ran_now).count();
    let rows: Vec<ResultRow> = rows.into_iter().flatten().collect();
    // What finished is summarised even when a cell failed.
    write_results(exp, &rows)?;
    if let Some(e) = error.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(e);
    }
    Ok(ExperimentReport {
        rows,
        skipped,
        ran,
        wall_s: started.elapsed().as_secs_f64(),
        out: exp.out.clone(),
    })
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map(|v| format!("{v:.1}")).unwrap_or_else(|| "-".into())
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    let s = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt();
    (m, s)
}

/// The column label of a learner + augmenter pair, as the paper names them.
pub fn column_label(learner: &str, augmenter: &str) -> String {
    let l = match learner {
        "td3bc" => "TD3+BC",
        "cql" => "CQL",
        "bcq" => "BCQ",
        "bear" => "BEAR",
        other => other,
    };
    match augmenter {
        "none" => l.to_string(),
        "uada" => format!("{l}+UADA"),
        "gaussian" => format!("{l}+S4RL-N"),
        "adversarial" => format!("{l}+S4RL-Adv"),
        other => format!("{l}+{other}"),
    }
}

/// What a table column or a curve stands for: learner, augmenter and the
/// swept values (seeds are averaged over).
type Variant = (String, String, Vec<(String, String)>);

fn variant(c: &Cell) -> Variant {
    (c.learner.clone(), c.augmenter.clone(), c.sweep.clone())
}

/// [`column_label`] with the swept values, by the last part of their keys.
pub fn variant_label(v: &Variant) -> String {
    let base = column_label(&v.0, &v.1);
    if v.2.is_empty() {
        return base;
    }
    let vals: Vec<String> = v.2.iter().map(|(k, x)| format!("{}={x}", k.rsplit('.').next().unwrap_or(k))).collect();
    format!("{base} ({})", vals.join(", "))
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// The variants and datasets of the cells `keep` picks, in spec order:
/// the columns and rows of every table.
fn layout(exp: &Experiment, keep: impl Fn(&Cell) -> bool) -> (Vec<Variant>, Vec<String>) {
    let mut columns: Vec<Variant> = Vec::new();
    let mut datasets: Vec<String> = Vec::new();
    for c in exp.cells.iter().filter(|c| keep(c)) {
        let key = variant(c);
        if !columns.contains(&key) {
            columns.push(key);
        }
        if !datasets.contains(&c.dataset) {
            datasets.push(c.dataset.clone());
        }
    }
    (columns, datasets)
}

/// Columns beyond which [`markdown_table`] puts the variants in rows.
const WIDE: usize = 5;

/// The markdown table of one score over the grid: rows datasets, columns
/// learner+augmenter(+swept values) in spec order, best mean per dataset in
/// bold; with more than [`WIDE`] variants (a sweep) the other way round,
/// a row per variant and a column per dataset.
pub fn markdown_table(exp: &Experiment, rows: &[ResultRow], score: impl Fn(&RunSummary) -> Option<f64>) -> String {
    let (columns, datasets) = layout(exp, |_| true);
    // text[dataset][variant]
    let mut text: Vec<Vec<String>> = Vec::new();
    for d in &datasets {
        let stats: Vec<Option<(f64, f64, usize)>> = columns
            .iter()
            .map(|col| {
                let v: Vec<f64> = rows
                    .iter()
                    .filter(|r| &r.cell.dataset == d && &variant(&r.cell) == col)
                    .filter_map(|r| score(&r.summary))
                    .collect();
                (!v.is_empty()).then(|| {
                    let (m, s) = mean_std(&v);
                    (m, s, v.len())
                })
            })
            .collect();
        let best = stats.iter().flatten().map(|s| s.0).fold(f64::MIN, f64::max);
        let text_row = columns
            .iter()
            .zip(&stats)
            .map(|(col, s)| match s {
                Some((m, sd, n)) => {
                    let cell = format!("{m:.1} ± {sd:.1}");
                    // a partly finished grid says how many seeds a mean covers
                    let all_seeds = exp
                        .cells
                        .iter()
                        .filter(|c| &c.dataset == d && &variant(c) == col)
                        .map(|c| c.seed)
                        .collect::<std::collections::BTreeSet<_>>()
                        .len();
                    let seeds = if *n < all_seeds { format!(" ({n} seed{})", if *n == 1 { "" } else { "s" }) } else { String::new() };
                    if *m == best {
                        format!("**{cell}**{seeds}")
                    } else {
                        format!("{cell}{seeds}")
                    }
                }
                None => "–".to_string(),
            })
            .collect();
        text.push(text_row);
    }
    let line = |first: &str, rest: &mut dyn Iterator<Item = String>| {
        let mut l = format!("| {first} |");
        for x in rest {
            let _ = write!(l, " {x} |");
        }
        l.push('\n');
        l
    };
    let rule = |n: usize| format!("|---|{}\n", "---|".repeat(n));
    let mut out = String::new();
    if columns.len() <= WIDE {
        out.push_str(&line("dataset", &mut columns.iter().map(variant_label)));
        out.push_str(&rule(columns.len()));
        for (d, row) in datasets.iter().zip(&text) {
            out.push_str(&line(d, &mut row.iter().cloned()));
        }
    } else {
        out.push_str(&line("column", &mut datasets.iter().cloned()));
        out.push_str(&rule(datasets.len()));
        for (j, v) in columns.iter().enumerate() {
            out.push_str(&line(&variant_label(v), &mut text.iter().map(|row| row[j].clone())));
        }
    }
    out
}

/// The `## Augmentation` section of `results.md`: per dataset and
/// augmenting column, what the augmenter did (means over seeds of each
/// run's medians, from its counts of every record): the TD target's
/// variance, ε, the step length ‖δ‖ in normalised state units, the
/// effective λ, records per learner step, and the augmented share of the
/// store at the end (the expected augmented share of a learner batch, the
/// store being sampled uniformly). A median in the lowest count (below
/// 3.2e-10) prints as 0: S4RL's records carry Var 0 and S4RL-N's ε 0.
/// Empty when no cell augmented.
pub fn augmentation_table(exp: &Experiment, rows: &[ResultRow]) -> String {
    let (columns, datasets) = layout(exp, |c| c.augmenter != "none");
    let mut out = String::from(
        "\n## Augmentation\n\nMeans over the finished seeds of each run's medians over all its augmented records (read from half-decade counts, so each within a factor of √10): Var of the TD target (return units²), ε, the step length ‖δ‖ = ‖T(s) − s‖ in normalised state units; λ_eff (the λ in force at the end); records made per learner step; the augmented share of the store at the end, which is the expected augmented share of a learner batch.\n\n| dataset | column | seeds | Var | ε | ‖δ‖ | λ_eff | records / step | augmented share |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut any = false;
    for d in &datasets {
        for v in &columns {
            let runs: Vec<&RunSummary> = rows.iter().filter(|r| &r.cell.dataset == d && &variant(&r.cell) == v).map(|r| &r.summary).collect();
            if runs.is_empty() {
                continue;
            }
            any = true;
            let avg = |f: &dyn Fn(&RunSummary) -> Option<f64>| {
                let v: Vec<f64> = runs.iter().filter_map(|s| f(s)).collect();
                (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
            };
            let floor = 10f64.powf(crate::pipeline::resume::LogHist::LOWEST + 0.5);
            let sci = |x: Option<f64>| match x {
                Some(x) if x <= floor => "0".to_string(),
                Some(x) => format!("{x:.2e}"),
                None => "–".into(),
            };
            let var = avg(&|s| s.var_hist.quantile(0.5));
            let eps = avg(&|s| s.eps_hist.quantile(0.5));
            let delta = avg(&|s| s.delta_hist.quantile(0.5));
            let lambda = avg(&|s| s.effective_lambda);
            let per_step = avg(&|s| Some(s.augmented_per_step)).unwrap_or(0.0);
            let share = avg(&|s| Some(s.augmented_held as f64 / (s.originals + s.augmented_held).max(1) as f64)).unwrap_or(0.0);
            let _ = writeln!(
                out,
                "| {d} | {} | {} | {} | {} | {} | {} | {per_step:.1} | {:.1}% |",
                variant_label(v),
                runs.len(),
                sci(var),
                sci(eps),
                sci(delta),
                sci(lambda),
                share * 100.0
            );
        }
    }
    if any {
        out
    } else {
        String::new()
    }
}

/// The final scores of the column without augmentation that `v` is
/// compared with: the same learner with the same swept values, else
/// unswept (an `[[extra]]` sweep of UADA alone).
fn baseline_finals(rows: &[ResultRow], dataset: &str, v: &Variant) -> Vec<(f64, u64)> {
    let same = finals(rows, dataset, &(v.0.clone(), "none".to_string(), v.2.clone()));
    if same.is_empty() {
        finals(rows, dataset, &(v.0.clone(), "none".to_string(), Vec::new()))
    } else {
        same
    }
}

/// How two sets of final scores compare: the difference of means and
/// whether it exceeds the seed spread (the sum of the two standard
/// deviations, i.e. the mean ± std bands do not overlap).
fn verdict(a: &[(f64, u64)], b: &[(f64, u64)]) -> (f64, &'static str) {
    let (ma, sa) = mean_std(&a.iter().map(|x| x.0).collect::<Vec<_>>());
    let (mb, sb) = mean_std(&b.iter().map(|x| x.0).collect::<Vec<_>>());
    let d = ma - mb;
    let word = if a.len() < 2 || b.len() < 2 {
        "too few seeds"
    } else if d > sa + sb {
        "better, beyond the seed spread"
    } else if d < -(sa + sb) {
        "worse, beyond the seed spread"
    } else {
        "within the seed spread"
    };
    (d, word)
}

/// The `## UADA against the baselines` section of `results.md`: per
/// dataset and UADA column, the difference from the best S4RL column of
/// the same learner (by mean final score) and from the learner without
/// augmentation, each with its verdict ([`verdict`]). Empty without UADA
/// cells.
pub fn comparison_table(exp: &Experiment, rows: &[ResultRow]) -> String {
    let (columns, datasets) = layout(exp, |_| true);
    let show = |v: &[(f64, u64)]| {
        let (m, s) = mean_std(&v.iter().map(|x| x.0).collect::<Vec<_>>());
        format!("{m:.1} ± {s:.1} ({})", v.len())
    };
    let mut out = String::from(
        "\n## UADA against the baselines\n\nFinal scores, mean ± std (seeds). Δ: UADA's mean minus the other's; beyond the seed spread when |Δ| exceeds the sum of the two standard deviations (the ± std bands do not overlap).\n\n| dataset | column | UADA | best S4RL | Δ | | no augmentation | Δ | |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut any = false;
    for d in &datasets {
        for v in columns.iter().filter(|v| v.1 == "uada") {
            let ours = finals(rows, d, v);
            if ours.is_empty() {
                continue;
            }
            any = true;
            let best = columns
                .iter()
                .filter(|c| c.0 == v.0 && (c.1 == "gaussian" || c.1 == "adversarial"))
                .map(|c| (c, finals(rows, d, c)))
                .filter(|(_, f)| !f.is_empty())
                .max_by(|a, b| mean_std(&a.1.iter().map(|x| x.0).collect::<Vec<_>>()).0.total_cmp(&mean_std(&b.1.iter().map(|x| x.0).collect::<Vec<_>>()).0));
            let (s4rl, s4rl_d, s4rl_w) = match &best {
                Some((c, f)) => {
                    let (dd, w) = verdict(&ours, f);
                    (format!("{}: {}", variant_label(c), show(f)), format!("{dd:+.1}"), w.to_string())
                }
                None => ("–".into(), "–".into(), String::new()),
            };
            let base = baseline_finals(rows, d, v);
            let (none, none_d, none_w) = if base.is_empty() {
                ("–".into(), "–".into(), String::new())
            } else {
                let (dd, w) = verdict(&ours, &base);
                (show(&base), format!("{dd:+.1}"), w.to_string())
            };
            let _ = writeln!(out, "| {d} | {} | {} | {s4rl} | {s4rl_d} | {s4rl_w} | {none} | {none_d} | {none_w} |", variant_label(v), show(&ours));
        }
    }
    if any {
        out
    } else {
        String::new()
    }
}

/// Final scores of one dataset's finished cells of one variant.
fn finals(rows: &[ResultRow], dataset: &str, v: &Variant) -> Vec<(f64, u64)> {
    rows.iter()
        .filter(|r| r.cell.dataset == dataset && &variant(&r.cell) == v)
        .filter_map(|r| r.summary.final_score.map(|f| (f, r.summary.steps)))
        .collect()
}

/// The `[published]` section of `results.md`: each published score beside
/// ours, and both as differences from their column without augmentation.
pub fn published_table(exp: &Experiment, p: &Published, rows: &[ResultRow]) -> String {
    let (columns, datasets) = layout(exp, |_| true);
    let mut out = format!(
        "\n## Beside the published scores\n\nPublished: {}. Ours: final score, mean ± std over seeds (seeds × learner steps). Δ: the column minus the same learner without augmentation (ours with the same swept values).\n\n| dataset | column | ours | published | ours Δ | published Δ |\n|---|---|---|---|---|---|\n",
        p.source
    );
    let stat = |v: &[(f64, u64)]| {
        let (m, s) = mean_std(&v.iter().map(|x| x.0).collect::<Vec<_>>());
        (m, s)
    };
    // in the grid's order
    for (d, scores) in datasets.iter().filter_map(|d| p.scores.get(d).map(|s| (d, s))) {
        for v in &columns {
            let label = column_label(&v.0, &v.1);
            let Some(&published) = scores.get(&label) else { continue };
            // swept columns only when the grid has no column of the label as the base sets it
            if !v.2.is_empty() && columns.iter().any(|c| c.0 == v.0 && c.1 == v.1 && c.2.is_empty()) {
                continue;
            }
            let ours = finals(rows, d, v);
            let base_label = column_label(&v.0, "none");
            let published_base = scores.get(&base_label).copied();
            let base = baseline_finals(rows, d, v);
            let ours_text = if ours.is_empty() {
                "–".to_string()
            } else {
                let (m, s) = stat(&ours);
                let steps: std::collections::BTreeSet<u64> = ours.iter().map(|x| x.1).collect();
                let steps: Vec<String> = steps.iter().map(|s| s.to_string()).collect();
                format!("{m:.1} ± {s:.1} ({} × {})", ours.len(), steps.join("/"))
            };
            let ours_delta = if ours.is_empty() || base.is_empty() || v.1 == "none" {
                "–".to_string()
            } else {
                format!("{:+.1}", stat(&ours).0 - stat(&base).0)
            };
            let published_delta = match published_base {
                Some(b) if v.1 != "none" => format!("{:+.1}", published - b),
                _ => "–".to_string(),
            };
            let _ = writeln!(out, "| {d} | {} | {ours_text} | {published:.1} | {ours_delta} | {published_delta} |", variant_label(v));
        }
    }
    out
}

/// `results.csv` (one row per finished cell), `results.md` (the tables)
/// and the plots.
fn write_results(exp: &Experiment, rows: &[ResultRow]) -> Result<()> {
    // results.csv
    let swept = swept_keys(exp);
    let mut csv = String::from("dataset,learner,augmenter,seed");
    for k in &swept {
        csv.push(',');
        csv.push_str(&csv_field(k));
    }
    csv.push_str(",final_score,best_score,final_return,steps,wall_s,updates_per_s,mean_epsilon,mean_uncertainty,effective_lambda,augmented_total,augmented_per_step\n");
    let o = |v: Option<f64>| v.map(|v| format!("{v}")).unwrap_or_default();
    for r in rows {
        let s = &r.summary;
        let _ = write!(csv, "{},{},{},{}", csv_field(&r.cell.dataset), r.cell.learner, r.cell.augmenter, r.cell.seed);
        for k in &swept {
            let _ = write!(csv, ",{}", r.cell.swept(k).map(csv_field).unwrap_or_default());
        }
        let _ = writeln!(
            csv,
            ",{},{},{},{},{:.3},{:.3},{},{},{},{},{:.3}",
            o(s.final_score),
            o(s.best_score),
            o(s.final_return),
            s.steps,
            s.wall_s,
            s.updates_per_s,
            o(s.mean_epsilon),
            o(s.mean_uncertainty),
            o(s.effective_lambda),
            s.augmented_total,
            s.augmented_per_step
        );
    }
    crate::data::io::write_atomic(exp.out.join("results.csv"), csv.as_bytes())?;

    // results.md
    let seeds: std::collections::BTreeSet<u64> = exp.cells.iter().map(|c| c.seed).collect();
    let wall: f64 = rows.iter().map(|r| r.summary.wall_s).sum();
    let mut md = format!(
        "# {}\n\nNormalised score (100 = expert, 0 = random), mean ± std over seeds {:?}; best per dataset in bold; a column without values in brackets has the base pipeline's settings (each cell's `cell.toml` has them all). {} of {} runs finished; their wall time adds up to {:.0} s.\n\n## Final score\n\n",
        exp.name,
        seeds,
        rows.len(),
        exp.cells.len(),
        wall
    );
    md.push_str(&markdown_table(exp, rows, |s| s.final_score));
    md.push_str("\n## Best score during training\n\n");
    md.push_str(&markdown_table(exp, rows, |s| s.best_score));
    md.push_str("\nColumns: S4RL-N is S4RL's Gaussian noise, S4RL-Adv its adversarial step (fixed ε); UADA is the uncertainty-aware step.\n");
    md.push_str(&comparison_table(exp, rows));
    md.push_str(&augmentation_table(exp, rows));
    if let Some(p) = &exp.published {
        md.push_str(&published_table(exp, p, rows));
    }
    crate::data::io::write_atomic(exp.out.join("results.md"), md.as_bytes())?;
    write_plots(exp, rows)
}

/// The learning curves per dataset (`curves_<dataset>.png`) and, for UADA
/// cells, the distributions of Var and ‖δ‖ (`uada_<dataset>.png`).
fn write_plots(exp: &Experiment, rows: &[ResultRow]) -> Result<()> {
    let mut datasets: Vec<String> = Vec::new();
    for c in &exp.cells {
        if !datasets.contains(&c.dataset) {
            datasets.push(c.dataset.clone());
        }
    }
    for d in &datasets {
        let mut series: Vec<(String, Vec<(f64, f64, f64)>)> = Vec::new();
        let mut keys: Vec<Variant> = Vec::new();
        for r in rows.iter().filter(|r| &r.cell.dataset == d) {
            let k = variant(&r.cell);
            if !keys.contains(&k) {
                keys.push(k);
            }
        }
        for key in &keys {
            let runs: Vec<&RunSummary> = rows
                .iter()
                .filter(|r| &r.cell.dataset == d && &variant(&r.cell) == key)
                .map(|r| &r.summary)
                .collect();
            let mut by_step: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
            for s in &runs {
                for p in &s.evals {
                    if let Some(v) = p.normalized_score {
                        by_step.entry(p.step).or_default().push(v);
                    }
                }
            }
            let pts = by_step
                .into_iter()
                .map(|(step, v)| {
                    let (m, sd) = mean_std(&v);
                    (step as f64, m, sd)
                })
                .collect();
            series.push((variant_label(key), pts));
        }
        if series.is_empty() {
            continue;
        }
        let refs: Vec<(&str, Vec<(f64, f64, f64)>)> = series.iter().map(|(n, p)| (n.as_str(), p.clone())).collect();
        crate::plot::band_chart(
            &exp.out.join(format!("curves_{d}.png")),
            &format!("{d}: normalised score, mean ± std over seeds"),
            "learner step (updates)",
            "normalised score (0 = random, 100 = expert)",
            &refs,
        )?;
    }

    // Score against each swept value, per dataset, one line per variant of
    // the other axes (numbers on a log axis when they span a factor of 10
    // or more, anything else by position).
    for key in &swept_keys(exp) {
        // the variant of a cell on the other axes
        let others_of = |c: &Cell| {
            let mut v = variant(c);
            v.2.retain(|(k, _)| k != key);
            v
        };
        let mut values: Vec<String> = Vec::new();
        for c in &exp.cells {
            if let Some(v) = c.swept(key) {
                if !values.iter().any(|x| x == v) {
                    values.push(v.to_string());
                }
            }
        }
        if values.len() < 2 {
            // a key set to one value (a label, such as T for a sweep) has no curve
            continue;
        }
        let nums: Option<Vec<f64>> = values.iter().map(|v| v.parse::<f64>().ok()).collect();
        let log = nums.as_ref().is_some_and(|n| {
            let (lo, hi) = n.iter().fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
            lo > 0.0 && hi / lo >= 10.0
        });
        let x_of = |v: &str| -> f64 {
            let i = values.iter().position(|x| x == v).unwrap_or(0);
            match &nums {
                Some(n) if log => n[i].log10(),
                Some(n) => n[i],
                None => i as f64,
            }
        };
        let short = key.rsplit('.').next().unwrap_or(key);
        for d in &datasets {
            let mut lines: Vec<(String, Vec<(f64, f64, f64)>)> = Vec::new();
            let mut others: Vec<Variant> = Vec::new();
            for c in exp.cells.iter().filter(|c| &c.dataset == d && c.swept(key).is_some()) {
                let v = others_of(c);
                if !others.contains(&v) {
                    others.push(v);
                }
            }
            for o in &others {
                let mut pts = Vec::new();
                for val in &values {
                    let scores: Vec<f64> = rows
                        .iter()
                        .filter(|r| &r.cell.dataset == d && r.cell.swept(key) == Some(val.as_str()))
                        .filter(|r| &others_of(&r.cell) == o)
                        .filter_map(|r| r.summary.final_score)
                        .collect();
                    if !scores.is_empty() {
                        let (m, sd) = mean_std(&scores);
                        pts.push((x_of(val), m, sd));
                    }
                }
                if !pts.is_empty() {
                    lines.push((variant_label(o), pts));
                }
            }
            if lines.is_empty() {
                continue;
            }
            let refs: Vec<(&str, Vec<(f64, f64, f64)>)> = lines.iter().map(|(n, p)| (n.as_str(), p.clone())).collect();
            let x_label = match (&nums, log) {
                (Some(_), true) => format!("log10 {key}"),
                (Some(_), false) => key.clone(),
                (None, _) => format!("{key}: {}", values.iter().enumerate().map(|(i, v)| format!("{i} = {v}")).collect::<Vec<_>>().join(", ")),
            };
            crate::plot::band_chart(
                &exp.out.join(format!("sweep_{short}_{d}.png")),
                &format!("{d}: final normalised score against {key}, mean ± std over seeds"),
                &x_label,
                "final normalised score",
                &refs,
            )?;
        }
    }

    // UADA: distributions of Var and of the step length ‖δ‖ per dataset
    for d in &datasets {
        let mut vars: Vec<(String, Vec<f64>)> = Vec::new();
        let mut steps: Vec<(String, Vec<f64>)> = Vec::new();
        let mut bounds: Option<crate::augment::AugmentParams> = None;
        // The λ in force in the first column's runs (the main grid's): its
        // own under an absolute λ, the mean final λ_eff under a relative one.
        let mut first_lambdas: Vec<f64> = Vec::new();
        // The cells of one dataset share its file: read it once.
        let mut originals: Option<(Transitions, Normalizer)> = None;
        for r in rows.iter().filter(|r| &r.cell.dataset == d && r.cell.augmenter == "uada") {
            let label = variant_label(&variant(&r.cell));
            if originals.is_none() {
                let (orig, _) = crate::data::io::read_transitions(&r.cell.config.dataset.path)?;
                let norm = Normalizer::fit(&orig);
                originals = Some((orig, norm));
            }
            let (orig, norm) = originals.as_ref().expect("read above");
            let (mut v, mut delta) = uada_samples(orig, norm, &r.cell.dir.join("augmented.parquet"), 4000)?;
            if v.is_empty() {
                // No augmented.parquet (`write_augmented = false`): the
                // run's own counts, each bin at its centre.
                v = hist_samples(&r.summary.var_hist, 4000);
                delta = hist_samples(&r.summary.delta_hist, 4000);
            }
            bounds.get_or_insert_with(|| r.cell.config.augment.params());
            if vars.first().is_none_or(|(n, _)| n == &label) {
                let p = r.cell.config.augment.params();
                match p.lambda_mode {
                    crate::augment::LambdaMode::Absolute => first_lambdas.push(p.lambda),
                    crate::augment::LambdaMode::Relative => first_lambdas.extend(r.summary.effective_lambda),
                }
            }
            for (list, new) in [(&mut vars, v), (&mut steps, delta)] {
                match list.iter_mut().find(|(n, _)| n == &label) {
                    Some((_, x)) => x.extend(new),
                    None => list.push((label.clone(), new)),
                }
            }
        }
        let Some(p) = bounds else { continue };
        let mut var_markers = vec![(format!("var_floor = {:.0e}", p.var_floor), p.var_floor)];
        if !first_lambdas.is_empty() {
            let lambda = first_lambdas.iter().sum::<f64>() / first_lambdas.len() as f64;
            let name = if vars.len() > 1 { format!(" in {}", vars[0].0) } else { String::new() };
            let t = lambda / p.epsilon_max;
            var_markers.push((format!("λ/ε_max = {t:.1e}{name} (ε = ε_max below)"), t));
        }
        let panels = [
            crate::plot::Histogram {
                title: "uncertainty Var of the TD target",
                x_label: "Var (return units², log scale)",
                series: vars.iter().map(|(n, v)| (n.as_str(), v.clone())).collect(),
                markers: var_markers,
            },
            crate::plot::Histogram {
                title: "step length ‖δ‖ = ‖T(s) − s‖",
                x_label: "‖δ‖ (normalised state units, log scale)",
                series: steps.iter().map(|(n, v)| (n.as_str(), v.clone())).collect(),
                markers: vec![(format!("ε_max = {:.0e}", p.epsilon_max), p.epsilon_max)],
            },
        ];
        crate::plot::histogram_panels(&exp.out.join(format!("uada_{d}.png")), &format!("{d}: UADA records (all seeds)"), &panels)?;
    }
    Ok(())
}

/// About `max` values distributed as a [`crate::pipeline::resume::LogHist`]
/// counts them, each at its bin's centre.
pub fn hist_samples(h: &crate::pipeline::resume::LogHist, max: usize) -> Vec<f64> {
    let total = h.total();
    if total == 0 {
        return Vec::new();
    }
    let scale = (max as f64 / total as f64).min(1.0);
    let mut out = Vec::new();
    for (i, &c) in h.counts.iter().enumerate() {
        let k = (c as f64 * scale).round() as usize;
        out.extend(std::iter::repeat_n(crate::pipeline::resume::LogHist::centre(i), k));
    }
    out
}

/// Up to `max` evenly spaced records of an augmented file: their `Var`
/// and their step length `‖δ‖` in normalised state units (states divided by
/// `norm`, the originals' std, as the augmenter sees them). A record's
/// parent is an original (id < N, a row of `orig`) or an earlier augmented
/// record (id N + q, row q of the same file, which holds every augmented
/// record in arrival order).
pub fn uada_samples(orig: &Transitions, norm: &Normalizer, augmented: &Path, max: usize) -> Result<(Vec<f64>, Vec<f64>)> {
    if !augmented.exists() {
        return Ok((Vec::new(), Vec::new()));
    }
    let (aug, _) = crate::data::io::read_transitions(augmented)?;
    let n0 = orig.len() as u64;
    let stride = aug.len().div_ceil(max.max(1)).max(1);
    let (mut vars, mut deltas) = (Vec::new(), Vec::new());
    for i in (0..aug.len()).step_by(stride) {
        let p = aug.parent[i];
        let parent = if p < n0 {
            orig.obs_row(p as usize)
        } else if ((p - n0) as usize) < aug.len() {
            aug.obs_row((p - n0) as usize)
        } else {
            continue;
        };
        vars.push(aug.uncertainty[i] as f64);
        deltas.push(norm.distance(aug.obs_row(i), parent));
    }
    Ok((vars, deltas))
}
