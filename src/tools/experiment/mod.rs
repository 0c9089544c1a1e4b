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
//! A signal (the CLI installs [`crate::pipeline::signal`]'s handler) stops
//! the running cells at a checkpoint and starts no more; an interrupted
//! cell is not finished and resumes from that checkpoint.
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
//! key that takes two or more values on that dataset, mean ± std over
//! seeds, one line per setting of the other axes; a dataset that runs one
//! value, such as a best setting carried over from another dataset's
//! sweep, has none), `steps_<dataset>.png` (each augmenting column's
//! final score against its median step length ‖δ‖, S4RL and UADA side by
//! side, beside the learners without augmentation) and, when UADA cells ran, `uada_<dataset>.png` (the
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

mod plots;
mod tables;

pub use plots::{hist_samples, uada_samples};
pub use tables::{augmentation_table, column_label, comparison_table, markdown_table, published_table, variant_label};
use plots::write_plots;
use tables::{fmt_opt, write_results};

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
        // the main grid's columns and every extra grid's (an extra leaves
        // out what it takes from the main grid)
        let mut labels: Vec<String> = Vec::new();
        let grids = std::iter::once((&self.learners, &self.augmenters))
            .chain(self.extra.iter().map(|x| (x.learners.as_ref().unwrap_or(&self.learners), x.augmenters.as_ref().unwrap_or(&self.augmenters))));
        for (learners, augmenters) in grids {
            for l in learners {
                for a in augmenters {
                    let label = column_label(l, a);
                    if !labels.contains(&label) {
                        labels.push(label);
                    }
                }
            }
        }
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
    let summary: RunSummary = serde_json::from_slice(&json).ok()?;
    // a run stopped by a signal wrote its summary but has steps left
    summary.interrupted_at.is_none().then_some(summary)
}

/// Runs every unfinished cell (`jobs` at a time), then writes the results.
/// The tables and plots are also rewritten from the cells finished so far
/// each time a cell finishes, so a grid that runs for hours can be read
/// while it runs. `max_cells` stops after that many cells have run in this
/// invocation (the rest stay for a later resume).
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
    // finished rows (earlier ones and this invocation's), behind one lock
    // that also serialises the rewrites of the tables and plots
    let rows = Mutex::new(rows);
    let error: Mutex<Option<Error>> = Mutex::new(None);
    let jobs = exp.jobs.max(1).min(total.max(1));
    // Each job gets a share of the cores for its augmenter.
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2);
    let aug_threads = (cores / jobs).saturating_sub(1).max(1);
    std::thread::scope(|s| {
        for _ in 0..jobs {
            s.spawn(|| loop {
                // a signal (SIGINT, SIGTERM) stops the running cells at a
                // checkpoint and starts no more
                if failed.load(Ordering::Relaxed) || pipeline::signal::interrupted() {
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
                    Ok(summary) if summary.interrupted_at.is_some() => {
                        eprintln!("{}: stopped by a signal; it continues from its checkpoint next time", cell.id);
                    }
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
                        let mut rows = rows.lock().unwrap_or_else(|p| p.into_inner());
                        rows[todo[k]] = Some(ResultRow {
                            cell: cell.clone(),
                            summary,
                            ran_now: true,
                        });
                        let so_far: Vec<ResultRow> = rows.iter().flatten().cloned().collect();
                        if let Err(e) = write_results(exp, &so_far).and_then(|()| write_plots(exp, &so_far)) {
                            failed.store(true, Ordering::Relaxed);
                            error.lock().unwrap_or_else(|p| p.into_inner()).get_or_insert(e);
                            return;
                        }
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
    let rows = rows.into_inner().unwrap_or_else(|p| p.into_inner());
    let ran = rows.iter().flatten().filter(|r| r.ran_now).count();
    let rows: Vec<ResultRow> = rows.into_iter().flatten().collect();
    // What finished is summarised even when a cell failed.
    write_results(exp, &rows)?;
    write_plots(exp, &rows)?;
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
