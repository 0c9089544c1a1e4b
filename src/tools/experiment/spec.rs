//! The experiment file: its keys ([`ExperimentSpec`], [`ExtraGrid`],
//! [`Published`]) and the checks of every value before any cell is built.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::data::io::TransitionReader;
use crate::learner::Algo;
use crate::tools::labels::column_label;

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
    /// CPUs a cell asks a Ray cluster for (`uada experiment --ray`; default
    /// 2, `--cpus-per-cell` overrides): the learner's thread and the rest
    /// for the augmenter.
    #[serde(default)]
    pub cpus_per_cell: Option<usize>,
    /// Run every cell as `uada run --deterministic` does (single-threaded,
    /// synchronous stages: a cell gives the same bits wherever it runs).
    #[serde(default)]
    pub deterministic: bool,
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
    /// Other grids' results whose matching columns `results.md` tables
    /// beside this grid's (`[[beside]]`).
    #[serde(default)]
    pub beside: Vec<Beside>,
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

/// `[[beside]]`: the same columns in other grids' results, such as the
/// grids this one reruns at another training length. A column matches
/// when its dataset, learner, augmenter and swept values (compared as
/// numbers where both are numbers) are the same; the rest of a cell's
/// settings comes from each grid's own base pipeline.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Beside {
    /// The heading of their column (`"50k steps"`).
    pub label: String,
    /// Experiment output folders, each with the `results.csv` that
    /// `uada experiment` wrote, relative to the working directory.
    pub results: Vec<PathBuf>,
}

fn one() -> usize {
    1
}

impl ExperimentSpec {
    /// Every problem of the spec's own values (names, lists, datasets),
    /// each naming its key; `jobs` is the value in force.
    pub(super) fn problems(&self, jobs: usize) -> Vec<String> {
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
            if Algo::from_name(k).is_none() {
                problems.push(format!("learner_overrides.{k}: unknown learner `{k}`; expected one of {}", Algo::names().join(", ")));
            }
        }
        for k in self.augment_overrides.keys() {
            if !AUGMENTER_NAMES.contains(&k.as_str()) {
                problems.push(format!("augment_overrides.{k}: unknown augmenter `{k}`; expected one of {}", AUGMENTER_NAMES.join(", ")));
            }
        }
        if self.cpus_per_cell == Some(0) {
            problems.push("cpus_per_cell: must be at least 1, got 0".into());
        }
        if jobs == 0 {
            problems.push("jobs: must be at least 1, got 0".into());
        }
        sweep_problems("sweep", &self.sweep, &mut problems);
        for (i, x) in self.extra.iter().enumerate() {
            let at = format!("extra[{i}]");
            name_problems(
                &format!("{at}."),
                x.learners.as_deref().unwrap_or_default(),
                x.augmenters.as_deref().unwrap_or_default(),
                &mut problems,
            );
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
        for (i, b) in self.beside.iter().enumerate() {
            if b.label.trim().is_empty() {
                problems.push(format!("beside[{i}].label: must not be empty"));
            }
            if b.results.is_empty() {
                problems.push(format!("beside[{i}].results: must list at least one experiment folder"));
            }
            for (j, f) in b.results.iter().enumerate() {
                let csv = f.join("results.csv");
                if !csv.is_file() {
                    problems.push(format!(
                        "beside[{i}].results[{j}]: {} not found; expected an output folder of `uada experiment`",
                        csv.display()
                    ));
                }
            }
        }
        if let Some(p) = &self.published {
            // the main grid's columns and every extra grid's (an extra leaves
            // out what it takes from the main grid)
            let mut labels: Vec<String> = Vec::new();
            let grids = std::iter::once((&self.learners, &self.augmenters)).chain(
                self.extra
                    .iter()
                    .map(|x| (x.learners.as_ref().unwrap_or(&self.learners), x.augmenters.as_ref().unwrap_or(&self.augmenters))),
            );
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
        if Algo::from_name(l).is_none() {
            problems.push(format!("{at}learners: unknown learner `{l}`; expected one of {}", Algo::names().join(", ")));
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

/// A dataset's name in the tables: its file stem.
pub(super) fn stem(p: &Path) -> String {
    p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| p.display().to_string())
}
