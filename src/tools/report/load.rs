//! Reading experiment folders: the runs of `results.csv`, each with its
//! cell's evaluations from `cells/<id>/summary.json`.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// A learner with an augmenter and its swept settings: a column of results.md.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct Method {
    pub learner: String,
    pub augmenter: String,
    /// Swept `section.key = value` pairs with a value, as results.csv has them.
    pub settings: Vec<(String, String)>,
}

impl Method {
    /// The learner without augmentation and without swept settings.
    pub fn is_alone(&self) -> bool {
        self.augmenter == "none" && self.settings.is_empty()
    }

    /// Whether this is the column of `learner` and `augmenter` with the
    /// swept `settings` (dotted keys as results.csv names them; values
    /// compared as numbers where both are numbers), in any order.
    pub fn is_column(&self, learner: &str, augmenter: &str, settings: &[(String, String)]) -> bool {
        self.learner == learner
            && self.augmenter == augmenter
            && self.settings.len() == settings.len()
            && settings.iter().all(|(k, v)| self.settings.iter().any(|(mk, mv)| mk == k && same_value(mv, v)))
    }

    /// The column label results.md gives it.
    pub fn label(&self) -> String {
        let base = crate::tools::labels::column_label(&self.learner, &self.augmenter);
        if self.settings.is_empty() {
            return base;
        }
        let short: Vec<String> = self.settings.iter().map(|(k, v)| format!("{}={v}", k.rsplit('.').next().unwrap_or(k))).collect();
        format!("{base} ({})", short.join(", "))
    }
}

/// One finished run (a cell) of an experiment.
#[derive(Debug, Clone)]
pub struct Run {
    pub folder: PathBuf,
    pub dataset: String,
    pub method: Method,
    pub seed: u64,
    pub final_score: f64,
    pub best_score: f64,
    /// The normalised score of each evaluation, in step order (empty where
    /// the cell's summary.json is not there).
    pub evals: Vec<f64>,
}

impl Run {
    /// The standard deviation of the last five evaluations (fewer where
    /// the run has fewer).
    pub fn last_five_std(&self) -> Option<f64> {
        let v = &self.evals[self.evals.len().saturating_sub(5)..];
        if v.is_empty() {
            return None;
        }
        let m = v.iter().sum::<f64>() / v.len() as f64;
        Some((v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt())
    }

    /// The best evaluation minus the final one.
    pub fn drop(&self) -> Option<f64> {
        (self.best_score.is_finite() && self.final_score.is_finite()).then_some(self.best_score - self.final_score)
    }
}

/// Two setting values are the same number, or the same text.
fn same_value(a: &str, b: &str) -> bool {
    match (a.parse::<f64>(), b.parse::<f64>()) {
        (Ok(x), Ok(y)) => x == y,
        _ => a == b,
    }
}

/// The cell folder of a run: `cells/<dataset>__<learner>__<augmenter>__s<seed>[__key=value…]`
/// with its settings, matched by key and value.
fn cell_dir(folder: &Path, r: &Run) -> Option<PathBuf> {
    let prefix = format!("{}__{}__{}__s{}", r.dataset, r.method.learner, r.method.augmenter, r.seed);
    let rd = std::fs::read_dir(folder.join("cells")).ok()?;
    rd.filter_map(|e| e.ok()).map(|e| e.path()).find(|p| {
        let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let Some(rest) = name.strip_prefix(&prefix) else { return false };
        let pairs: Vec<(&str, &str)> = rest.split("__").filter(|s| !s.is_empty()).filter_map(|kv| kv.split_once('=')).collect();
        pairs.len() == r.method.settings.len()
            && r.method.settings.iter().all(|(k, v)| {
                let short = k.rsplit('.').next().unwrap_or(k);
                pairs.iter().any(|(pk, pv)| *pk == short && same_value(pv, v))
            })
            && (rest.is_empty() || rest.starts_with("__"))
    })
}

fn evals_of(dir: &Path) -> Vec<f64> {
    let Ok(bytes) = std::fs::read(dir.join("summary.json")) else { return Vec::new() };
    let Ok(v) = serde_json::from_slice::<serde_json::Value>(&bytes) else { return Vec::new() };
    v["evals"].as_array().map(|a| a.iter().filter_map(|e| e["normalized_score"].as_f64()).collect()).unwrap_or_default()
}

/// The runs of one folder's results.csv, with each cell's evaluations
/// where `evals` is set (their `evals` left empty otherwise).
fn folder_runs(folder: &Path, evals: bool) -> Result<Vec<Run>> {
    let path = folder.join("results.csv");
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| {
        header.iter().position(|h| *h == name).ok_or_else(|| {
            Error::config(format!("{}: no `{name}` column; expected a results.csv that `uada experiment` wrote", path.display()))
        })
    };
    let (d, l, a, s, f, b) = (col("dataset")?, col("learner")?, col("augmenter")?, col("seed")?, col("final_score")?, col("best_score")?);
    let settings: Vec<usize> = (0..header.len()).filter(|&i| header[i].contains('.')).collect();
    let mut runs = Vec::new();
    for (n, line) in lines.enumerate() {
        let v: Vec<&str> = line.split(',').collect();
        let bad = |what: &str| Error::config(format!("{}: row {}: {what}", path.display(), n + 2));
        if v.len() != header.len() {
            return Err(bad(&format!("{} fields; the header has {}", v.len(), header.len())));
        }
        let num = |i: usize| v[i].parse::<f64>().map_err(|_| bad(&format!("column `{}`: `{}` is not a number", header[i], v[i])));
        let method = Method {
            learner: v[l].to_string(),
            augmenter: v[a].to_string(),
            settings: settings.iter().filter(|&&i| !v[i].is_empty()).map(|&i| (header[i].to_string(), v[i].to_string())).collect(),
        };
        let seed = v[s].parse::<u64>().map_err(|_| bad(&format!("column `seed`: `{}` is not a seed", v[s])))?;
        let mut run = Run {
            folder: folder.to_path_buf(),
            dataset: v[d].to_string(),
            method,
            seed,
            final_score: num(f)?,
            best_score: num(b)?,
            evals: Vec::new(),
        };
        if let Some(dir) = evals.then(|| cell_dir(folder, &run)).flatten() {
            run.evals = evals_of(&dir);
        }
        runs.push(run);
    }
    Ok(runs)
}

/// The runs of every folder, each with its cell's evaluations.
pub fn load_runs(folders: &[PathBuf]) -> Result<Vec<Run>> {
    load(folders, true)
}

/// The runs of every folder as results.csv has them, without reading the
/// cells' summaries (`evals` empty): the final and best scores only.
pub fn load_scores(folders: &[PathBuf]) -> Result<Vec<Run>> {
    load(folders, false)
}

fn load(folders: &[PathBuf], evals: bool) -> Result<Vec<Run>> {
    let mut all = Vec::new();
    for f in folders {
        all.extend(folder_runs(f, evals)?);
    }
    Ok(all)
}
