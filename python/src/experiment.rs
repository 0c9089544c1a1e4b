//! `uada experiment`'s grid for `uada.ray.run_experiment`: the Python
//! driver asks Rust for the expanded cells, runs each on a Ray worker
//! through [`run_cell`], and has Rust write the tables from the finished
//! cells, so a grid run on a cluster leaves the folder a local run does.

use std::path::PathBuf;

use pyo3::prelude::*;

use uada::tools::experiment::{self, Experiment};

use super::{py_err, to_dict};

/// The grid of an experiment spec: `{"name", "out", "jobs",
/// "cpus_per_cell", "cells": [{"index", "id", "dir", "toml", "dataset",
/// "finished"}]}` in the order `uada experiment --list` numbers them
/// (every cell built and checked, as before a local run).
#[pyfunction]
#[pyo3(signature = (spec, out=None))]
pub fn experiment_cells<'py>(py: Python<'py>, spec: PathBuf, out: Option<PathBuf>) -> PyResult<Bound<'py, PyAny>> {
    let exp = py.detach(|| Experiment::load(&spec, out.as_deref(), None)).map_err(py_err)?;
    let cells: Vec<serde_json::Value> = exp
        .cells
        .iter()
        .enumerate()
        .map(|(i, c)| {
            serde_json::json!({
                "index": i, "id": c.id, "dir": c.dir, "toml": c.toml,
                "dataset": c.config.dataset.path, "finished": experiment::finished(c).is_some(),
            })
        })
        .collect();
    let grid = serde_json::json!({
        "name": exp.name, "out": exp.out, "jobs": exp.jobs, "cpus_per_cell": exp.cpus_per_cell,
        "deterministic": exp.deterministic, "cells": cells,
    });
    to_dict(py, &grid)
}

/// Runs one cell's pipeline (`toml`, as `experiment_cells` gives it) into
/// `out`: writes `out/cell.toml`, resumes from a checkpoint already in
/// `out`, and returns the summary. `dataset` replaces the file's dataset
/// path (a worker that holds the data elsewhere); `threads` is the cell's
/// CPUs (one learner thread, the rest for the augmenter; no pool gets more
/// than `threads`); `deterministic` runs it as `uada run --deterministic`. While it runs,
/// [`request_stop`] from another thread stops it at a checkpoint.
#[pyfunction]
#[pyo3(signature = (toml, out, dataset=None, threads=2, deterministic=false))]
pub fn run_cell<'py>(
    py: Python<'py>,
    toml: String,
    out: PathBuf,
    dataset: Option<PathBuf>,
    threads: usize,
    deterministic: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let summary = py
        .detach(|| {
            let origin = out.join("cell.toml");
            let mut cfg = uada::pipeline::config::PipelineConfig::from_toml(&toml, &origin)?;
            if let Some(d) = dataset {
                cfg.dataset.path = d;
            }
            let opts = uada::pipeline::RunOptions {
                learner_threads: 1,
                augment_threads: threads.saturating_sub(1).max(1),
                // the CPUs the cell was given: no pool past them
                cores: Some(threads.max(1)),
                progress: false,
                deterministic,
                ..Default::default()
            };
            match experiment::run_in_cell_folder(&out, &toml, &cfg, opts, false)? {
                experiment::CellRun::Ran(summary) => Ok(*summary),
                experiment::CellRun::Busy(holder) => Err(uada::error::Error::config(holder)),
            }
        })
        .map_err(py_err)?;
    to_dict(py, &summary)
}

/// Writes `results.csv`, `results.md` and the plots of an experiment from
/// its finished cells (what `uada experiment SPEC --max-cells 0` does);
/// returns the output folder.
#[pyfunction]
#[pyo3(signature = (spec, out=None))]
pub fn experiment_tables(py: Python<'_>, spec: PathBuf, out: Option<PathBuf>) -> PyResult<PathBuf> {
    py.detach(|| {
        let exp = Experiment::load(&spec, out.as_deref(), None)?;
        experiment::run_cells(&exp, Some(&[]), Some(0)).map(|r| r.out)
    })
    .map_err(py_err)
}

/// Asks every pipeline running in this process to stop at its next step,
/// writing a checkpoint (as Ctrl-C does to `uada run`).
#[pyfunction]
pub fn request_stop() {
    uada::pipeline::signal::request();
}

/// Clears a [`request_stop`], so the next pipeline runs to its end.
#[pyfunction]
pub fn clear_stop() {
    uada::pipeline::signal::clear();
}

/// Runs every unfinished cell of a grid on this machine (as `uada
/// experiment SPEC`, `jobs` cells at a time), GIL released; returns the
/// grid's folder (its `results.csv` and tables).
#[pyfunction]
#[pyo3(signature = (spec, out=None, jobs=None))]
pub fn run_experiment(py: Python<'_>, spec: PathBuf, out: Option<PathBuf>, jobs: Option<usize>) -> PyResult<PathBuf> {
    py.detach(|| {
        let exp = Experiment::load(&spec, out.as_deref(), jobs)?;
        experiment::run(&exp, None).map(|r| r.out)
    })
    .map_err(py_err)
}
