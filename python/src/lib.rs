//! `uada._uada`: the extension module of the `uada` Python package.
//!
//! Arrow data crosses the boundary through the Arrow C Data Interface
//! (arrow-rs's `arrow-pyarrow`): a `pyarrow.Table` or `RecordBatch` comes in
//! as Arrow arrays over pyarrow's buffers, and tables go out over ours, so
//! no column is copied on the way. Inside, everything is the `uada` crate:
//! the same reader, converter, inspector, offline augmenter and pipeline as
//! the CLI, so the same input gives the same records and the same errors
//! (raised as `uada.UadaError` with the CLI's message). Long calls release
//! the GIL.

use std::path::{Path, PathBuf};

use arrow::array::{ArrayRef, RecordBatch};
use arrow_pyarrow::{FromPyArrow, IntoPyArrow, Table};
use pyo3::exceptions::PyException;
use pyo3::prelude::*;

use uada::augment::{AugmentParams, Direction, Method};
use uada::data::io::{decode_batch, to_record_batch_reusing, TransitionReader};
use uada::data::schema::{self, transition_schema};
use uada::tools::offline::{OfflineAugmenter, OfflineOptions};

mod experiment;
mod policy;
mod running;

pyo3::create_exception!(
    uada,
    UadaError,
    PyException,
    "An error of uada's: bad data, a bad pipeline file or a failed run. The message is the CLI's and names the file, column, row or key."
);

/// The CLI's message for an error (its cause chain included).
pub(crate) fn py_err(e: uada::error::Error) -> PyErr {
    UadaError::new_err(format!("{:#}", anyhow::Error::from(e)))
}

/// A serialisable report as a Python `dict` (through `json`).
pub(crate) fn to_dict<'py>(py: Python<'py>, value: &impl serde::Serialize) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value).map_err(|e| UadaError::new_err(e.to_string()))?;
    py.import("json")?.call_method1("loads", (text,))
}

/// Reads a uada transition file into a `pyarrow.Table` (its own columns and
/// types, after the schema and metadata checks of `uada inspect`).
#[pyfunction]
fn read<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyAny>> {
    let (schema, batches) = py.detach(|| TransitionReader::open(&path).and_then(TransitionReader::into_arrow)).map_err(py_err)?;
    Table::try_new(batches, schema).map_err(|e| UadaError::new_err(e.to_string()))?.into_pyarrow(py)
}

/// Converts a D4RL/Minari HDF5, NumPy `.npz`, CSV or flat Parquet dataset
/// into a uada transition file (as `uada convert`); returns the report.
#[pyfunction]
#[pyo3(signature = (src, dst, format=None, env=None))]
fn convert<'py>(py: Python<'py>, src: PathBuf, dst: PathBuf, format: Option<String>, env: Option<String>) -> PyResult<Bound<'py, PyAny>> {
    use uada::data::convert::Format;
    let format = match format {
        None => None,
        Some(f) => Some(Format::from_name(&f).ok_or_else(|| {
            let names: Vec<&str> = Format::ALL.iter().map(|f| f.name()).collect();
            UadaError::new_err(format!("format {f:?}: expected one of {}", names.join(", ")))
        })?),
    };
    let opts = uada::data::convert::ConvertOptions { format, env, ..Default::default() };
    let report = py.detach(|| uada::data::convert::convert(&src, &dst, &opts)).map_err(py_err)?;
    to_dict(py, &report)
}

/// What `uada inspect` reports about a transition file, as a `dict`.
#[pyfunction]
fn inspect<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyAny>> {
    let report = py.detach(|| uada::data::inspect::inspect(&path)).map_err(py_err)?;
    to_dict(py, &report)
}

/// Exports a transition file as a D4RL HDF5 file (`format = "d4rl"`) or a
/// Minari dataset folder (`"minari"`, `storage` hdf5, arrow or parquet), as
/// `uada export`; an existing output is replaced only with `force`.
#[pyfunction]
#[pyo3(signature = (input, output, format="minari", storage="hdf5", dataset_id=None, force=false))]
fn export<'py>(
    py: Python<'py>,
    input: PathBuf,
    output: PathBuf,
    format: &str,
    storage: &str,
    dataset_id: Option<String>,
    force: bool,
) -> PyResult<Bound<'py, PyAny>> {
    use uada::data::export::{ExportFormat, ExportOptions, MinariStorage};
    let format = match format {
        "minari" => ExportFormat::Minari,
        "d4rl" => ExportFormat::D4rl,
        other => return Err(UadaError::new_err(format!("format: {other:?}; expected \"minari\" or \"d4rl\""))),
    };
    let storage = match storage {
        "hdf5" => MinariStorage::Hdf5,
        "arrow" => MinariStorage::Arrow,
        "parquet" => MinariStorage::Parquet,
        other => return Err(UadaError::new_err(format!("storage: {other:?}; expected \"hdf5\", \"arrow\" or \"parquet\""))),
    };
    let opts = ExportOptions { format, storage, dataset_id, progress: false };
    let r = py.detach(|| uada::data::export_safe::export_to(&input, &output, &opts, force)).map_err(py_err)?;
    to_dict(
        py,
        &serde_json::json!({
            "episodes": r.episodes, "steps": r.steps, "dataset_id": r.dataset_id,
            "augmented_left_out": r.augmented_left_out, "output": output,
        }),
    )
}

/// `uada report`: aggregate statistics over experiment folders, written to
/// `out` (report.md, report.json, charts); returns the report as a dict.
#[pyfunction]
#[pyo3(signature = (folders, out, reps=50_000, seed=0))]
fn report<'py>(py: Python<'py>, folders: Vec<PathBuf>, out: PathBuf, reps: usize, seed: u64) -> PyResult<Bound<'py, PyAny>> {
    let r = py
        .detach(|| {
            let opts = uada::tools::report::ReportOptions { reps: reps.max(1), seed, out };
            uada::tools::report::write_report(&folders, &opts)
        })
        .map_err(py_err)?;
    to_dict(py, &r)
}

/// A trained checkpoint's augmenter for Arrow batches in the transition
/// schema (`uada augment` from Python).
///
/// Every record depends only on the checkpoint, the parameters, the seed,
/// its row id and its copy, so any split of a dataset into batches (Ray
/// blocks included) gives the records `uada augment` writes for the whole
/// file. Row ids are the input's `row_id` column when it has one, else
/// `first_row, first_row + 1, …` in order.
#[pyclass(module = "uada._uada", frozen)]
struct Augmenter {
    inner: OfflineAugmenter,
}

#[pymethods]
impl Augmenter {
    #[new]
    #[pyo3(signature = (checkpoint, method="uada", mc_samples=100, lam=1e-4, epsilon_max=1e-3, var_floor=1e-2, direction="gradient", seed=0, threads=None, copies=1))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        checkpoint: PathBuf,
        method: &str,
        mc_samples: usize,
        lam: f64,
        epsilon_max: f64,
        var_floor: f64,
        direction: &str,
        seed: u64,
        threads: Option<usize>,
        copies: usize,
    ) -> PyResult<Self> {
        let method = match method {
            "uada" => Method::Uada,
            "gaussian" => Method::Gaussian,
            "adversarial" => Method::Adversarial,
            other => return Err(UadaError::new_err(format!("method {other:?}: expected \"uada\", \"gaussian\" or \"adversarial\""))),
        };
        let direction = match direction {
            "gradient" => Direction::Gradient,
            "l2" => Direction::L2,
            "sign" => Direction::Sign,
            other => return Err(UadaError::new_err(format!("direction {other:?}: expected \"gradient\", \"l2\" or \"sign\""))),
        };
        let defaults = OfflineOptions::default();
        let opts = OfflineOptions {
            params: AugmentParams { method, mc_samples, lambda: lam, epsilon_max, var_floor, direction, ..AugmentParams::default() },
            copies,
            threads: threads.unwrap_or(defaults.threads),
            seed,
            ..defaults
        };
        let inner = py.detach(|| OfflineAugmenter::load(&checkpoint, &opts)).map_err(py_err)?;
        Ok(Augmenter { inner })
    }

    /// `(obs_dim, act_dim)` of the checkpoint.
    #[getter]
    fn dims(&self) -> (usize, usize) {
        self.inner.dims()
    }

    /// Augments a `pyarrow.Table` or `RecordBatch` in the transition schema;
    /// returns a `pyarrow.Table` of the augmented records with provenance
    /// (copy 0 of every input batch, then copy 1, …). Columns the records
    /// share with their source (action, reward, `s'`, flags) are the input's
    /// own Arrow arrays when their types are the schema's: not copied.
    #[pyo3(signature = (batch, first_row=0))]
    fn __call__<'py>(&self, py: Python<'py>, batch: &Bound<'py, PyAny>, first_row: u64) -> PyResult<Bound<'py, PyAny>> {
        let is_table = batch.hasattr("to_batches")?;
        let batches: Vec<RecordBatch> =
            if is_table { Table::from_pyarrow_bound(batch)?.into_inner().0 } else { vec![RecordBatch::from_pyarrow_bound(batch)?] };
        let (od, ad) = self.inner.dims();
        // the input's metadata (env, reference scores) travels with the
        // records, so a file written from them (Ray's write_parquet) is a
        // complete uada dataset; the name is the CLI's `<dataset>-<method>`
        let mut meta = batches.first().map(|b| b.schema().metadata().clone()).unwrap_or_default();
        meta.remove("ARROW:schema");
        if let Some(name) = meta.get("uada.dataset").cloned() {
            meta.insert("uada.dataset", format!("{name}-{}", self.inner.method_name()));
        }
        let out_schema = std::sync::Arc::new(transition_schema(od, ad, true).with_metadata(meta));
        let source = Path::new(if is_table { "<pyarrow.Table>" } else { "<pyarrow.RecordBatch>" });
        let out = py
            .detach(|| -> uada::error::Result<Vec<RecordBatch>> {
                let mut row0 = first_row;
                let mut decoded = Vec::with_capacity(batches.len());
                for b in &batches {
                    let t = decode_batch(source, b, row0, 0, 0)?;
                    self.inner.check_dims(source, t.obs_dim, t.act_dim)?;
                    let ids = row_ids(source, b, row0)?;
                    row0 += t.len() as u64;
                    decoded.push((t, ids));
                }
                let mut out = Vec::new();
                for (b, (t, ids)) in batches.iter().zip(&decoded) {
                    for copy in self.inner.augment(t, ids)? {
                        let reuse =
                            |name: &str| -> Option<ArrayRef> { passthrough(name).then(|| b.column_by_name(name).cloned()).flatten() };
                        out.push(to_record_batch_reusing(&copy, &out_schema, true, &reuse));
                    }
                }
                Ok(out)
            })
            .map_err(py_err)?;
        Table::try_new(out, out_schema).map_err(|e| UadaError::new_err(e.to_string()))?.into_pyarrow(py)
    }
}

/// The columns an augmented record takes unchanged from its source.
fn passthrough(name: &str) -> bool {
    [schema::ACTION, schema::REWARD, schema::NEXT_OBS, schema::TERMINAL, schema::TIMEOUT, schema::EPISODE, schema::STEP].contains(&name)
}

/// Name of the optional column that gives each input row its id.
const ROW_ID: &str = "row_id";

/// Row ids of a batch: its `row_id` column (unsigned or non-negative
/// integers, no nulls), else `row0, row0 + 1, …`.
fn row_ids(source: &Path, b: &RecordBatch, row0: u64) -> uada::error::Result<Vec<u64>> {
    use arrow::array::{Array, AsArray};
    use arrow::datatypes::{DataType, Int64Type, UInt64Type};
    let Some(col) = b.column_by_name(ROW_ID) else {
        return Ok((row0..row0 + b.num_rows() as u64).collect());
    };
    let bad = |message: String| uada::error::Error::Column { path: source.to_path_buf(), column: ROW_ID.into(), message };
    if col.null_count() > 0 {
        return Err(bad("has nulls; expected a row id on every row".into()));
    }
    match col.data_type() {
        DataType::UInt64 => Ok(col.as_primitive::<UInt64Type>().values().to_vec()),
        DataType::Int64 => col
            .as_primitive::<Int64Type>()
            .values()
            .iter()
            .enumerate()
            .map(|(i, &v)| u64::try_from(v).map_err(|_| bad(format!("row {}: {v} is negative; expected a row id ≥ 0", row0 + i as u64))))
            .collect(),
        other => Err(bad(format!("type {other}; expected uint64 or int64 row ids"))),
    }
}

/// The matrix kernel this process's networks run on: `"avx512"`, `"avx2"`
/// or `"gemm-crate"` (AVX-512 where the CPU has it, else AVX2 + FMA, else
/// the `gemm` crate; `UADA_NO_AVX512` / `UADA_NO_AVX2` in the environment
/// before the first call rule a kernel out).
#[pyfunction]
fn kernel() -> &'static str {
    uada::nn::cpu::in_force()
}

#[pymodule]
fn _uada(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("UadaError", m.py().get_type::<UadaError>())?;
    m.add_function(wrap_pyfunction!(read, m)?)?;
    m.add_function(wrap_pyfunction!(convert, m)?)?;
    m.add_function(wrap_pyfunction!(inspect, m)?)?;
    m.add_function(wrap_pyfunction!(kernel, m)?)?;
    m.add_function(wrap_pyfunction!(report, m)?)?;
    m.add_function(wrap_pyfunction!(experiment::experiment_cells, m)?)?;
    m.add_function(wrap_pyfunction!(experiment::run_cell, m)?)?;
    m.add_function(wrap_pyfunction!(experiment::experiment_tables, m)?)?;
    m.add_function(wrap_pyfunction!(experiment::run_experiment, m)?)?;
    m.add_function(wrap_pyfunction!(export, m)?)?;
    m.add_function(wrap_pyfunction!(experiment::request_stop, m)?)?;
    m.add_function(wrap_pyfunction!(experiment::clear_stop, m)?)?;
    m.add_class::<Augmenter>()?;
    m.add_class::<policy::PolicyCore>()?;
    m.add_class::<policy::CriticCore>()?;
    m.add_function(wrap_pyfunction!(policy::step_sizes, m)?)?;
    m.add_class::<running::RunHandle>()?;
    m.add_function(wrap_pyfunction!(running::start_run, m)?)?;
    m.add("KEY_BLOCK_ROWS", uada::augment::KEY_BLOCK_ROWS)?;
    Ok(())
}
