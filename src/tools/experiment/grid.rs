//! The grid: every cell an experiment file expands to (its resolved
//! pipeline, folder and labels), and the rows its results table is made of.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::spec::{stem, Beside, ExperimentSpec, Published};
use crate::error::{Error, Result};
use crate::pipeline::config::PipelineConfig;
use crate::pipeline::{self, RunSummary};

/// One grid's lists, the main one's or an `[[extra]]`'s with its gaps
/// filled.
struct Axes<'a> {
    datasets: &'a [PathBuf],
    learners: &'a [String],
    augmenters: &'a [String],
    seeds: &'a [u64],
    sweep: &'a BTreeMap<String, Vec<toml::Value>>,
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
    /// CPUs each cell asks a Ray cluster for (the spec's `cpus_per_cell`, default 2).
    pub cpus_per_cell: usize,
    /// Cells run deterministically (the spec's `deterministic`).
    pub deterministic: bool,
    /// No progress lines on stderr (`uada experiment --quiet`).
    pub quiet: bool,
    /// Replace a cell whose folder holds a run of other settings (its
    /// files moved to `<cell>.old-N`); without it such a grid is refused.
    pub overwrite: bool,
    /// How often a non-terminal gets a progress line (`--progress-every`, 10 s).
    pub progress_every: std::time::Duration,
    pub cells: Vec<Cell>,
    /// Other grids' results tabled beside this one's (`[[beside]]`).
    pub beside: Vec<Beside>,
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
    let v = t.entry(key.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
    if !v.is_table() {
        *v = toml::Value::Table(toml::Table::new());
    }
    v.as_table_mut().expect("made a table above")
}

impl Experiment {
    /// Reads a spec, builds every cell and checks everything a run would
    /// need; all problems are reported together.
    pub fn load(spec_path: &Path, out: Option<&Path>, jobs: Option<usize>) -> Result<Experiment> {
        let text = std::fs::read_to_string(spec_path).map_err(|e| Error::io(spec_path, e))?;
        let spec: ExperimentSpec =
            toml::from_str(&text).map_err(|e| Error::config(format!("{}: {}", spec_path.display(), e.to_string().trim_end())))?;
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
        let out = out.map(Path::to_path_buf).or(spec.out.clone()).unwrap_or_else(|| Path::new("runs").join("experiments").join(&name));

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
        Ok(Experiment {
            name,
            out,
            jobs,
            cpus_per_cell: spec.cpus_per_cell.unwrap_or(2),
            deterministic: spec.deterministic,
            quiet: false,
            overwrite: false,
            progress_every: std::time::Duration::from_secs(10),
            cells,
            beside: spec.beside,
            published: spec.published,
        })
    }
}

/// Every cell of the grid and of each `[[extra]]`: the base pipeline with
/// the overrides, the cell's dataset, learner, augmenter and seed merged
/// in, then its swept values; a cell whose pipeline is invalid, or whose
/// id is taken, adds its problems.
fn build_cells(spec: &ExperimentSpec, base: &toml::Table, out: &Path, problems: &mut Vec<String>) -> Result<Vec<Cell>> {
    let main =
        Axes { datasets: &spec.datasets, learners: &spec.learners, augmenters: &spec.augmenters, seeds: &spec.seeds, sweep: &spec.sweep };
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
pub(super) fn swept_keys(exp: &Experiment) -> Vec<String> {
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
