//! A pipeline run started from Python on a thread of its own, so that the
//! Python side can draw progress, catch Ctrl-C (then ask the run to stop
//! at a checkpoint) and collect the summary (`uada.run` wraps it).

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use pyo3::prelude::*;

use uada::pipeline::config::PipelineConfig;
use uada::pipeline::{RunOptions, RunSummary};

use crate::{py_err, to_dict, UadaError};

/// A running pipeline: its step counter, its total and its thread.
#[pyclass(module = "uada._uada")]
pub struct RunHandle {
    steps: Arc<AtomicU64>,
    total: u64,
    run_dir: PathBuf,
    thread: Mutex<Option<JoinHandle<uada::error::Result<RunSummary>>>>,
}

/// Parses `text` (a pipeline file's TOML; `origin` names it in errors) and
/// starts the run; every value is checked before the thread starts, so a
/// bad file raises here with every problem.
#[pyfunction]
#[pyo3(signature = (text, origin, out=None, seed=None, resume=false, overwrite=false, deterministic=false))]
pub fn start_run(
    text: &str,
    origin: PathBuf,
    out: Option<PathBuf>,
    seed: Option<u64>,
    resume: bool,
    overwrite: bool,
    deterministic: bool,
) -> PyResult<RunHandle> {
    let cfg = PipelineConfig::from_toml(text, &origin).map_err(py_err)?;
    cfg.validate().map_err(py_err)?;
    let steps = Arc::new(AtomicU64::new(0));
    let opts =
        RunOptions { out, seed, progress: false, resume, overwrite, deterministic, steps: Some(steps.clone()), ..RunOptions::default() };
    let run_dir = uada::pipeline::plan::run_dir(&cfg, &opts);
    uada::pipeline::signal::clear();
    let total = cfg.learner.steps;
    let thread = std::thread::Builder::new()
        .name("uada-python-run".into())
        .spawn(move || uada::pipeline::run(&cfg, &opts))
        .map_err(|e| UadaError::new_err(format!("starting the run: {e}")))?;
    Ok(RunHandle { steps, total, run_dir, thread: Mutex::new(Some(thread)) })
}

#[pymethods]
impl RunHandle {
    /// Learner steps done so far.
    fn steps(&self) -> u64 {
        self.steps.load(Ordering::Relaxed)
    }

    /// `learner.steps` of the run.
    #[getter]
    fn total(&self) -> u64 {
        self.total
    }

    /// The run folder.
    #[getter]
    fn run_dir(&self) -> PathBuf {
        self.run_dir.clone()
    }

    /// Whether the run's thread has ended.
    fn done(&self) -> bool {
        self.thread.lock().unwrap_or_else(|p| p.into_inner()).as_ref().is_none_or(|t| t.is_finished())
    }

    /// Asks the run to stop: it writes a checkpoint and ends (its summary's
    /// `interrupted_at` says at which step).
    fn stop(&self) {
        uada::pipeline::signal::request();
    }

    /// Waits for the run (GIL released) and returns its summary as a dict.
    fn join<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let Some(thread) = self.thread.lock().unwrap_or_else(|p| p.into_inner()).take() else {
            return Err(UadaError::new_err("the run was joined already"));
        };
        let result = py.detach(|| thread.join());
        match result {
            Ok(Ok(summary)) => to_dict(py, &summary),
            Ok(Err(e)) => Err(py_err(e)),
            Err(_) => Err(UadaError::new_err("the run's thread panicked")),
        }
    }
}
