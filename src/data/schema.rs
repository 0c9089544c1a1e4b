//! The transition table: its Arrow schema, file metadata and the columnar
//! in-memory form every stage passes around.
//!
//! One row is one transition `(s, a, r, s', terminal, timeout)` with its
//! episode and step; records the pipeline writes also carry provenance
//! (`origin`, `parent`, `uncertainty`, `epsilon`, `generation`,
//! `critic_version`). In memory, [`Transitions`] keeps each column as one
//! flat `Vec` (`obs` is `rows × obs_dim` row-major), so nothing is allocated
//! per transition.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use arrow::datatypes::{DataType, Field, Schema, SchemaRef};

use crate::error::{Error, Result};

/// Version written to `uada.schema_version`; readers refuse newer files.
pub const SCHEMA_VERSION: u32 = 1;

/// Core column names, in file order.
pub const OBS: &str = "obs";
pub const ACTION: &str = "action";
pub const REWARD: &str = "reward";
pub const NEXT_OBS: &str = "next_obs";
pub const TERMINAL: &str = "terminal";
pub const TIMEOUT: &str = "timeout";
pub const EPISODE: &str = "episode";
pub const STEP: &str = "step";
/// Enrichment (provenance) column names.
pub const ORIGIN: &str = "origin";
pub const PARENT: &str = "parent";
pub const UNCERTAINTY: &str = "uncertainty";
pub const EPSILON: &str = "epsilon";
pub const GENERATION: &str = "generation";
pub const CRITIC_VERSION: &str = "critic_version";

/// Where a record came from. Stored as a dictionary-encoded string column.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Origin {
    Dataset = 0,
    Uada = 1,
    Gaussian = 2,
    Adversarial = 3,
}

impl Origin {
    /// All origins, in dictionary order.
    pub const ALL: [Origin; 4] = [Origin::Dataset, Origin::Uada, Origin::Gaussian, Origin::Adversarial];

    /// The name written to the `origin` column.
    pub fn name(self) -> &'static str {
        match self {
            Origin::Dataset => "dataset",
            Origin::Uada => "uada",
            Origin::Gaussian => "gaussian",
            Origin::Adversarial => "adversarial",
        }
    }

    /// Parses a name written by [`Origin::name`].
    pub fn from_name(name: &str) -> Option<Origin> {
        Origin::ALL.into_iter().find(|o| o.name() == name)
    }
}

/// File-level key–value metadata (`uada.*` keys).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DatasetMeta {
    pub env: String,
    pub dataset: String,
    pub behavior: String,
    pub ref_min_score: Option<f64>,
    pub ref_max_score: Option<f64>,
    /// Other `uada.*` or foreign keys, kept and written back unchanged.
    pub extra: BTreeMap<String, String>,
}

/// D4RL's reference returns `(random, expert)` of its MuJoCo locomotion
/// tasks (Fu et al. 2020), by task family.
pub const D4RL_REFERENCE_SCORES: [(&str, f64, f64); 3] =
    [("hopper", -20.272305, 3234.3), ("halfcheetah", -280.178953, 12135.0), ("walker2d", 1.629008, 4592.3)];

/// D4RL's `(ref_min, ref_max)` for an environment or dataset name of one of
/// its locomotion families (`Hopper-v5`, `hopper-medium-v2`,
/// `gymnasium:Walker2d-v5`, …), matched case-insensitively on the name's
/// first word; `None` for any other name.
pub fn d4rl_reference(name: &str) -> Option<(f64, f64)> {
    let base = name.rsplit(':').next().unwrap_or(name).to_ascii_lowercase();
    let family = base.split(['-', '_']).next().unwrap_or("");
    D4RL_REFERENCE_SCORES.iter().find(|(f, _, _)| *f == family).map(|&(_, lo, hi)| (lo, hi))
}

impl DatasetMeta {
    /// Fills missing reference scores with D4RL's when the environment or
    /// the dataset names one of its locomotion families (see
    /// [`d4rl_reference`]); scores already present are kept.
    pub fn fill_d4rl_reference(&mut self) {
        if self.ref_min_score.is_some() && self.ref_max_score.is_some() {
            return;
        }
        if let Some((lo, hi)) = d4rl_reference(&self.env).or_else(|| d4rl_reference(&self.dataset)) {
            self.ref_min_score = Some(lo);
            self.ref_max_score = Some(hi);
        }
    }

    /// Normalised score `100 · (R − min)/(max − min)` when reference scores are known.
    pub fn normalized_score(&self, ret: f64) -> Option<f64> {
        match (self.ref_min_score, self.ref_max_score) {
            (Some(lo), Some(hi)) if hi > lo => Some(100.0 * (ret - lo) / (hi - lo)),
            _ => None,
        }
    }

    /// The key–value pairs written to a file holding `obs_dim`/`act_dim` columns.
    pub fn to_key_values(&self, obs_dim: usize, act_dim: usize) -> Vec<(String, String)> {
        let mut kv = vec![
            ("uada.schema_version".to_string(), SCHEMA_VERSION.to_string()),
            ("uada.env".to_string(), self.env.clone()),
            ("uada.obs_dim".to_string(), obs_dim.to_string()),
            ("uada.act_dim".to_string(), act_dim.to_string()),
            ("uada.dataset".to_string(), self.dataset.clone()),
            ("uada.behavior".to_string(), self.behavior.clone()),
        ];
        if let Some(v) = self.ref_min_score {
            kv.push(("uada.ref_min_score".to_string(), format!("{v}")));
        }
        if let Some(v) = self.ref_max_score {
            kv.push(("uada.ref_max_score".to_string(), format!("{v}")));
        }
        for (k, v) in &self.extra {
            if !kv.iter().any(|(key, _)| key == k) {
                kv.push((k.clone(), v.clone()));
            }
        }
        kv
    }
}

/// The Arrow schema of a transition file.
pub fn transition_schema(obs_dim: usize, act_dim: usize, provenance: bool) -> Schema {
    let list = |n: usize| DataType::FixedSizeList(Arc::new(Field::new("item", DataType::Float32, false)), n as i32);
    let mut fields = vec![
        Field::new(OBS, list(obs_dim), false),
        Field::new(ACTION, list(act_dim), false),
        Field::new(REWARD, DataType::Float32, false),
        Field::new(NEXT_OBS, list(obs_dim), false),
        Field::new(TERMINAL, DataType::Boolean, false),
        Field::new(TIMEOUT, DataType::Boolean, false),
        Field::new(EPISODE, DataType::UInt64, false),
        Field::new(STEP, DataType::UInt32, false),
    ];
    if provenance {
        fields.extend([
            Field::new(ORIGIN, DataType::Dictionary(Box::new(DataType::UInt8), Box::new(DataType::Utf8)), false),
            Field::new(PARENT, DataType::UInt64, false),
            Field::new(UNCERTAINTY, DataType::Float32, false),
            Field::new(EPSILON, DataType::Float32, false),
            Field::new(GENERATION, DataType::UInt32, false),
            Field::new(CRITIC_VERSION, DataType::UInt64, false),
        ]);
    }
    Schema::new(fields)
}

/// Shared handle to a transition schema.
pub fn transition_schema_ref(obs_dim: usize, act_dim: usize, provenance: bool) -> SchemaRef {
    Arc::new(transition_schema(obs_dim, act_dim, provenance))
}

/// One dataset transition as a reader or a collector has it.
#[derive(Debug, Clone, Copy)]
pub struct DatasetRow<'a> {
    pub obs: &'a [f32],
    pub action: &'a [f32],
    pub reward: f32,
    pub next_obs: &'a [f32],
    /// The episode ended in a terminal state.
    pub terminal: bool,
    /// A time limit cut the episode.
    pub timeout: bool,
    pub episode: u64,
    /// Step within the episode.
    pub step: u32,
}

/// A block of transitions in columnar form.
///
/// Provenance columns are always present in memory; records read from a
/// dataset without them get `origin = dataset`, `parent = their row id`,
/// `generation = 0` and zero uncertainty/ε.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Transitions {
    pub obs_dim: usize,
    pub act_dim: usize,
    pub obs: Vec<f32>,
    pub action: Vec<f32>,
    pub reward: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub terminal: Vec<bool>,
    pub timeout: Vec<bool>,
    pub episode: Vec<u64>,
    pub step: Vec<u32>,
    pub origin: Vec<Origin>,
    pub parent: Vec<u64>,
    pub uncertainty: Vec<f32>,
    pub epsilon: Vec<f32>,
    pub generation: Vec<u32>,
    pub critic_version: Vec<u64>,
}

impl Transitions {
    /// An empty block for the given widths.
    pub fn new(obs_dim: usize, act_dim: usize) -> Self {
        Transitions { obs_dim, act_dim, ..Default::default() }
    }

    /// An empty block with room for `rows` transitions.
    pub fn with_capacity(obs_dim: usize, act_dim: usize, rows: usize) -> Self {
        Transitions {
            obs_dim,
            act_dim,
            obs: Vec::with_capacity(rows * obs_dim),
            action: Vec::with_capacity(rows * act_dim),
            reward: Vec::with_capacity(rows),
            next_obs: Vec::with_capacity(rows * obs_dim),
            terminal: Vec::with_capacity(rows),
            timeout: Vec::with_capacity(rows),
            episode: Vec::with_capacity(rows),
            step: Vec::with_capacity(rows),
            origin: Vec::with_capacity(rows),
            parent: Vec::with_capacity(rows),
            uncertainty: Vec::with_capacity(rows),
            epsilon: Vec::with_capacity(rows),
            generation: Vec::with_capacity(rows),
            critic_version: Vec::with_capacity(rows),
        }
    }

    /// `rows` zero rows (origin dataset), for preallocated storage.
    pub fn zeroed(obs_dim: usize, act_dim: usize, rows: usize) -> Self {
        Transitions {
            obs_dim,
            act_dim,
            obs: vec![0.0; rows * obs_dim],
            action: vec![0.0; rows * act_dim],
            reward: vec![0.0; rows],
            next_obs: vec![0.0; rows * obs_dim],
            terminal: vec![false; rows],
            timeout: vec![false; rows],
            episode: vec![0; rows],
            step: vec![0; rows],
            origin: vec![Origin::Dataset; rows],
            parent: vec![0; rows],
            uncertainty: vec![0.0; rows],
            epsilon: vec![0.0; rows],
            generation: vec![0; rows],
            critic_version: vec![0; rows],
        }
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.reward.len()
    }

    /// True when there are no rows.
    pub fn is_empty(&self) -> bool {
        self.reward.is_empty()
    }

    /// The observation of row `i`.
    pub fn obs_row(&self, i: usize) -> &[f32] {
        &self.obs[i * self.obs_dim..(i + 1) * self.obs_dim]
    }

    /// The action of row `i`.
    pub fn action_row(&self, i: usize) -> &[f32] {
        &self.action[i * self.act_dim..(i + 1) * self.act_dim]
    }

    /// The next observation of row `i`.
    pub fn next_obs_row(&self, i: usize) -> &[f32] {
        &self.next_obs[i * self.obs_dim..(i + 1) * self.obs_dim]
    }

    /// Appends row `i` of `other` (same widths).
    /// Empties every column (keeping their allocations) and sets the widths.
    pub fn clear(&mut self, obs_dim: usize, act_dim: usize) {
        self.obs_dim = obs_dim;
        self.act_dim = act_dim;
        self.obs.clear();
        self.action.clear();
        self.reward.clear();
        self.next_obs.clear();
        self.terminal.clear();
        self.timeout.clear();
        self.episode.clear();
        self.step.clear();
        self.origin.clear();
        self.parent.clear();
        self.uncertainty.clear();
        self.epsilon.clear();
        self.generation.clear();
        self.critic_version.clear();
    }

    pub fn push_from(&mut self, other: &Transitions, i: usize) {
        debug_assert_eq!(self.obs_dim, other.obs_dim);
        debug_assert_eq!(self.act_dim, other.act_dim);
        self.obs.extend_from_slice(other.obs_row(i));
        self.action.extend_from_slice(other.action_row(i));
        self.reward.push(other.reward[i]);
        self.next_obs.extend_from_slice(other.next_obs_row(i));
        self.terminal.push(other.terminal[i]);
        self.timeout.push(other.timeout[i]);
        self.episode.push(other.episode[i]);
        self.step.push(other.step[i]);
        self.origin.push(other.origin[i]);
        self.parent.push(other.parent[i]);
        self.uncertainty.push(other.uncertainty[i]);
        self.epsilon.push(other.epsilon[i]);
        self.generation.push(other.generation[i]);
        self.critic_version.push(other.critic_version[i]);
    }

    /// Appends every row of `other`.
    pub fn extend(&mut self, other: &Transitions) {
        self.obs.extend_from_slice(&other.obs);
        self.action.extend_from_slice(&other.action);
        self.reward.extend_from_slice(&other.reward);
        self.next_obs.extend_from_slice(&other.next_obs);
        self.terminal.extend_from_slice(&other.terminal);
        self.timeout.extend_from_slice(&other.timeout);
        self.episode.extend_from_slice(&other.episode);
        self.step.extend_from_slice(&other.step);
        self.origin.extend_from_slice(&other.origin);
        self.parent.extend_from_slice(&other.parent);
        self.uncertainty.extend_from_slice(&other.uncertainty);
        self.epsilon.extend_from_slice(&other.epsilon);
        self.generation.extend_from_slice(&other.generation);
        self.critic_version.extend_from_slice(&other.critic_version);
    }

    /// Appends one dataset transition (provenance: dataset, parent = `row_id`).
    pub fn push_dataset_row(&mut self, r: DatasetRow<'_>) {
        let DatasetRow { obs, action, reward, next_obs, terminal, timeout, episode, step } = r;
        let row_id = self.len() as u64;
        self.obs.extend_from_slice(obs);
        self.action.extend_from_slice(action);
        self.reward.push(reward);
        self.next_obs.extend_from_slice(next_obs);
        self.terminal.push(terminal);
        self.timeout.push(timeout);
        self.episode.push(episode);
        self.step.push(step);
        self.origin.push(Origin::Dataset);
        self.parent.push(row_id);
        self.uncertainty.push(0.0);
        self.epsilon.push(0.0);
        self.generation.push(0);
        self.critic_version.push(0);
    }
}

/// The error for the first non-finite value of a column block (`width`
/// values per row, the first row being `row0`).
pub fn check_finite(path: &Path, name: &str, values: &[f32], width: usize, row0: u64) -> Result<()> {
    // A branch-free scan per chunk (it vectorises), then the exact position.
    const CHUNK: usize = 4096;
    let bad_chunk = values.chunks(CHUNK).position(|c| c.iter().fold(false, |acc, v| acc | !v.is_finite()));
    let found = bad_chunk.and_then(|k| values[k * CHUNK..].iter().position(|v| !v.is_finite()).map(|i| k * CHUNK + i));
    if let Some(i) = found {
        let v = values[i];
        return Err(Error::Row {
            path: path.to_path_buf(),
            column: name.into(),
            row: row0 + (i / width.max(1)) as u64,
            message: if width > 1 {
                format!("element {} is {v}; expected a finite number", i % width)
            } else {
                format!("value is {v}; expected a finite number")
            },
        });
    }
    Ok(())
}
