//! A trained run's policy and critics for Python: `uada.Policy` and
//! `uada.Critic` wrap these. Rows cross the boundary as flat Arrow
//! `float32` arrays (a NumPy array's buffer, wrapped by pyarrow without a
//! copy); outputs go back as Arrow arrays over our buffers, which NumPy
//! views without a copy. Every call releases the GIL.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use arrow::array::{Array, ArrayData, Float32Array, Float64Array};
use arrow_pyarrow::{FromPyArrow, ToPyArrow};
use pyo3::prelude::*;

use uada::augment::uncertainty::{uncertainty, McSpec, TdRows};
use uada::augment::UncertaintyOf;
use uada::learner::{Agent, CriticSnapshot, Policy};
use uada::nn::{concat_rows, Checkpoint, MaskRng, Pass};
use uada::replay::Normalizer;

use crate::{py_err, UadaError};

/// The checkpoint of a run folder (its `checkpoint.safetensors`) or the
/// checkpoint file itself.
fn checkpoint_path(path: &Path) -> PathBuf {
    if path.is_dir() {
        path.join("checkpoint.safetensors")
    } else {
        path.to_path_buf()
    }
}

/// A trained agent as loaded from a checkpoint, with its normaliser and
/// metadata, and the pool its passes run on.
struct Loaded {
    agent: Agent,
    norm: Normalizer,
    meta: BTreeMap<String, String>,
    pool: rayon::ThreadPool,
}

fn load(path: &Path, threads: usize) -> PyResult<Loaded> {
    let file = checkpoint_path(path);
    let (agent, norm, ck): (Agent, Normalizer, Checkpoint) = Agent::load(&file).map_err(py_err)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()
        .map_err(|e| UadaError::new_err(format!("a pool of {threads} threads: {e}")))?;
    Ok(Loaded { agent, norm, meta: ck.metadata.into_iter().collect(), pool })
}

/// The `f32` values of a flat Arrow array of `rows × width` values, naming
/// `what` when the length is wrong.
fn rows_of(array: &Bound<'_, PyAny>, rows: usize, width: usize, what: &str) -> PyResult<Vec<f32>> {
    let data = ArrayData::from_pyarrow_bound(array)?;
    let values = Float32Array::from(data);
    if values.null_count() > 0 {
        return Err(UadaError::new_err(format!("{what}: has missing values")));
    }
    if values.len() != rows * width {
        return Err(UadaError::new_err(format!("{what}: {} values, expected {rows} rows × {width}", values.len())));
    }
    Ok(values.values().to_vec())
}

fn f32_out<'py>(py: Python<'py>, v: Vec<f32>) -> PyResult<Bound<'py, PyAny>> {
    Float32Array::from(v).into_data().to_pyarrow(py)
}

fn f64_out<'py>(py: Python<'py>, v: Vec<f64>) -> PyResult<Bound<'py, PyAny>> {
    Float64Array::from(v).into_data().to_pyarrow(py)
}

/// The acting policy of a checkpoint (`uada.Policy` wraps it).
#[pyclass(module = "uada._uada", frozen)]
pub struct PolicyCore {
    policy: Policy,
    inner: Loaded,
    /// The generator BCQ's candidate actions are drawn from; it goes on
    /// from call to call, as it does across an evaluation's steps.
    rng: std::sync::Mutex<MaskRng>,
}

/// The generator an evaluation with `seed` starts from (as `uada eval`).
fn eval_rng(seed: u64) -> MaskRng {
    MaskRng::new(seed ^ 0xE7A1)
}

#[pymethods]
impl PolicyCore {
    #[new]
    #[pyo3(signature = (path, threads=1))]
    fn new(py: Python<'_>, path: PathBuf, threads: usize) -> PyResult<Self> {
        let inner = py.detach(|| load(&path, threads))?;
        Ok(PolicyCore { policy: inner.agent.policy(), inner, rng: std::sync::Mutex::new(eval_rng(0)) })
    }

    /// Actions in the environment's units for `rows` raw observations
    /// (normalised as the checkpoint's learner saw them), as `uada eval`
    /// computes them: one batch through the policy; the policies that
    /// draw (BCQ) take the next values of the core's generator.
    fn predict<'py>(&self, py: Python<'py>, obs: &Bound<'py, PyAny>, rows: usize) -> PyResult<Bound<'py, PyAny>> {
        let od = self.inner.norm.mean.len();
        let mut x = rows_of(obs, rows, od, "obs")?;
        let acts = py.detach(|| {
            self.inner.norm.normalize(&mut x);
            let mut guard = self.rng.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            let rng: &mut MaskRng = &mut guard;
            self.inner.pool.install(|| self.policy.act(&x, rows, rng))
        });
        f32_out(py, acts)
    }

    /// Restarts the generator as an evaluation with `seed` starts it.
    fn reseed(&self, seed: u64) {
        *self.rng.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = eval_rng(seed);
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.inner.norm.mean.len()
    }

    #[getter]
    fn act_dim(&self) -> usize {
        self.policy.act_dim()
    }

    #[getter]
    fn metadata(&self) -> BTreeMap<String, String> {
        self.inner.meta.clone()
    }

    /// The normalised score of a mean return, as `uada eval` computes it:
    /// the checkpoint's reference scores, else D4RL's for its environment;
    /// `None` when neither is known.
    fn normalized_score(&self, mean_return: f64) -> Option<f64> {
        let get = |k: &str| self.inner.meta.get(k).and_then(|v| v.parse::<f64>().ok());
        let mut m = uada::data::schema::DatasetMeta {
            env: self.inner.meta.get("env").cloned().unwrap_or_default(),
            ref_min_score: get("ref_min_score"),
            ref_max_score: get("ref_max_score"),
            ..Default::default()
        };
        m.fill_d4rl_reference();
        m.normalized_score(mean_return)
    }
}

/// The critics of a checkpoint as its learner publishes them to the
/// augmenter (`uada.Critic` wraps it).
#[pyclass(module = "uada._uada", frozen)]
pub struct CriticCore {
    snap: CriticSnapshot,
    inner: Loaded,
}

#[pymethods]
impl CriticCore {
    #[new]
    #[pyo3(signature = (path, threads=1))]
    fn new(py: Python<'_>, path: PathBuf, threads: usize) -> PyResult<Self> {
        let inner = py.detach(|| load(&path, threads))?;
        let snap = inner.agent.snapshot(inner.agent.steps(), inner.norm.clone());
        Ok(CriticCore { snap, inner })
    }

    /// `(Q_1, Q_2)` of the online critics (mean pass) at `rows` raw
    /// `(obs, act)` pairs.
    fn q<'py>(
        &self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        act: &Bound<'py, PyAny>,
        rows: usize,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let (od, ad) = (self.inner.norm.mean.len(), self.snap.next_policy.act_dim());
        let mut x = rows_of(obs, rows, od, "obs")?;
        let a = rows_of(act, rows, ad, "act")?;
        let (q1, q2) = py.detach(|| {
            self.inner.norm.normalize(&mut x);
            let xa = concat_rows(&x, od, &a, ad, rows);
            self.inner.pool.install(|| (self.snap.critic1.forward(&xa, rows, Pass::Mean), self.snap.critic2.forward(&xa, rows, Pass::Mean)))
        });
        Ok((f32_out(py, q1)?, f32_out(py, q2)?))
    }

    /// Eq. 3's MC-dropout variance at `rows` transitions, over `mc_samples`
    /// stochastic passes: of the TD target (`of = "target"`, which reads
    /// `reward`, `next_obs` and `terminal`) or of `min(Q_1, Q_2)(s, a)`
    /// (`"q"`), plus `sigma2`.
    #[pyo3(signature = (obs, act, rows, mc_samples, of, sigma2, seed, reward=None, next_obs=None, terminal=None))]
    #[allow(clippy::too_many_arguments)]
    fn variance<'py>(
        &self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
        act: &Bound<'py, PyAny>,
        rows: usize,
        mc_samples: usize,
        of: &str,
        sigma2: f64,
        seed: u64,
        reward: Option<&Bound<'py, PyAny>>,
        next_obs: Option<&Bound<'py, PyAny>>,
        terminal: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (od, ad) = (self.inner.norm.mean.len(), self.snap.next_policy.act_dim());
        let of = match of {
            "target" => UncertaintyOf::Target,
            "q" => UncertaintyOf::Q,
            other => return Err(UadaError::new_err(format!("of: {other:?}; expected \"target\" or \"q\""))),
        };
        if mc_samples < 2 {
            return Err(UadaError::new_err(format!("mc_samples: must be at least 2, got {mc_samples}")));
        }
        let mut x = rows_of(obs, rows, od, "obs")?;
        let a = rows_of(act, rows, ad, "act")?;
        let need = |v: Option<&Bound<'py, PyAny>>, width: usize, what: &str| -> PyResult<Vec<f32>> {
            match (v, of) {
                (Some(v), _) => rows_of(v, rows, width, what),
                (None, UncertaintyOf::Target) => Err(UadaError::new_err(format!("{what}: required with of=\"target\""))),
                (None, UncertaintyOf::Q) => Ok(vec![0.0; rows * width]),
            }
        };
        let r = need(reward, 1, "reward")?;
        let mut next = need(next_obs, od, "next_obs")?;
        let not_done: Vec<f32> = need(terminal, 1, "terminal")?.iter().map(|&d| if d != 0.0 { 0.0 } else { 1.0 }).collect();
        let vars = py.detach(|| {
            self.inner.norm.normalize(&mut x);
            self.inner.norm.normalize(&mut next);
            let td = TdRows { obs: &x, action: &a, reward: &r, next_obs: &next, not_done: &not_done, n: rows };
            let spec = McSpec { mc_samples, sigma2, of };
            let mut rng = MaskRng::new(seed);
            self.inner.pool.install(|| uncertainty(&self.snap, &spec, td, &mut rng))
        });
        f64_out(py, vars)
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.inner.norm.mean.len()
    }

    #[getter]
    fn act_dim(&self) -> usize {
        self.snap.next_policy.act_dim()
    }

    #[getter]
    fn metadata(&self) -> BTreeMap<String, String> {
        self.inner.meta.clone()
    }
}

/// ε of Eq. 4 for each variance, as the augmenter with `augment` (an
/// `[augment]` table as a TOML string) would use: `clamp(λ / max(Var,
/// var_floor), 0, ε_max)`, with `λ` calibrated on these variances in the
/// relative mode.
#[pyfunction]
pub fn step_sizes<'py>(py: Python<'py>, vars: &Bound<'py, PyAny>, augment: &str) -> PyResult<Bound<'py, PyAny>> {
    let cfg: uada::augment::Config =
        toml::from_str(augment).map_err(|e| UadaError::new_err(format!("augment: {}", e.to_string().trim_end())))?;
    let problems = cfg.problems();
    if !problems.is_empty() {
        return Err(UadaError::new_err(problems.join("\n")));
    }
    let p = cfg.params();
    let data = ArrayData::from_pyarrow_bound(vars)?;
    let v = Float64Array::from(data);
    let vars: Vec<f64> = v.values().to_vec();
    let lambda = match p.lambda_mode {
        uada::augment::LambdaMode::Absolute => p.lambda,
        uada::augment::LambdaMode::Relative => p.relative_lambda(p.lambda, &vars),
    };
    f64_out(py, vars.iter().map(|&x| p.epsilon_with(lambda, x)).collect())
}
