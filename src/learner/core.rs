//! What every learner is to the rest of the crate: the [`Learner`] trait,
//! the state every learner holds besides its networks ([`Core`]), its
//! checkpointed parts by name ([`Parts`]) and what an update reports
//! ([`UpdateStats`]).

use std::path::Path;

use super::common::Common;
use super::config::Config;
use super::keys::{key_names, OwnKeys};
pub use super::parts::Parts;
use super::policy::Policy;
use super::snapshot::CriticSnapshot;
use crate::error::Result;
use crate::nn::MaskRng;
use crate::replay::{Batch, Normalizer};

/// Losses and statistics of one update.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct UpdateStats {
    pub critic_loss: f64,
    /// Set on updates that also trained the actor.
    pub actor_loss: Option<f64>,
    pub q_mean: f64,
    /// Mean UWAC weight (1 when weighting is off).
    pub mean_weight: f64,
    /// Learner-specific values (temperature, CQL gap, MMD, VAE loss, …).
    pub extra: Vec<(&'static str, f64)>,
}

/// What every learner holds besides its networks: the shapes it acts on,
/// its generator (dropout masks, policy noise, sampled actions) and its
/// update count.
#[derive(Debug, Clone)]
pub struct Core {
    pub obs_dim: usize,
    pub act_dim: usize,
    pub max_action: f32,
    pub rng: MaskRng,
    pub steps: u64,
}

impl Core {
    /// A learner at step 0 whose generator starts from `seed`.
    pub fn new(obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Self {
        Core { obs_dim, act_dim, max_action, rng: MaskRng::new(seed), steps: 0 }
    }
}

/// An offline learner: updates on normalised batches, publishes its critics
/// for the augmenter, acts, and exposes its state for checkpoints.
pub trait Learner: std::fmt::Debug + Send + Sync + CloneLearner {
    /// The learner's name as pipeline files spell it (`algo = "…"`).
    fn name(&self) -> &'static str;
    fn core(&self) -> &Core;
    fn core_mut(&mut self) -> &mut Core;
    /// One update on a normalised batch.
    fn update(&mut self, b: &Batch) -> UpdateStats;
    /// The networks the augmenter needs, stamped with `version`.
    fn snapshot(&self, version: u64, normalizer: Normalizer) -> CriticSnapshot;
    /// The policy evaluation runs.
    fn policy(&self) -> Policy;
    /// Every network, learned scalar and optimiser by checkpoint name.
    fn parts_mut(&mut self) -> Parts<'_>;
    /// The critics' hidden widths (checkpoint metadata `hidden`).
    fn critic_hidden(&self) -> Vec<usize>;

    /// Updates done so far.
    fn steps(&self) -> u64 {
        self.core().steps
    }
}

/// The three [`Learner`] methods every learner writes the same way: its
/// name (its registry name) and its `core` field.
macro_rules! core_accessors {
    ($name:literal) => {
        fn name(&self) -> &'static str {
            $name
        }

        fn core(&self) -> &Core {
            &self.core
        }

        fn core_mut(&mut self) -> &mut Core {
            &mut self.core
        }
    };
}
pub(crate) use core_accessors;

/// A boxed copy of a learner (an `Agent` is cloned to write its
/// checkpoint); every `Clone` learner has it.
pub trait CloneLearner {
    fn clone_box(&self) -> Box<dyn Learner>;
}

impl<T: Learner + Clone + 'static> CloneLearner for T {
    fn clone_box(&self) -> Box<dyn Learner> {
        Box::new(self.clone())
    }
}

/// A `[learner]` key a run filled in itself from its dataset, with its
/// value and why (in the log and in `summary.json`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ResolvedKey {
    pub key: String,
    pub value: f64,
    pub why: String,
}

/// The dataset a run trains on, as a learner sees it when it fills keys
/// the table leaves unset ([`Define::resolve`]).
#[derive(Debug, Clone, Copy)]
pub struct DatasetRef<'a> {
    /// The transition file.
    pub path: &'a Path,
    /// Its dataset name (`uada.dataset` metadata, else the file's stem).
    pub name: &'a str,
}

/// How `uada bench` times a learner's update at its paper's sizes.
#[derive(Debug, Clone, Copy)]
pub struct BenchSpec {
    /// What the update does, for the bench table's note.
    pub note: &'static str,
    /// `[learner]` lines the bench sets beyond the defaults (BEAR: past its
    /// warm-up, where the actor loss includes Q, as the reference is timed).
    pub keys: &'static str,
    /// `benches/reference/jax_ref.py` has this learner (torch_ref.py has
    /// every learner; the bench compares with PyTorch always).
    pub jax: bool,
    /// d3rlpy has this learner and the bench runs it beside ours.
    pub d3rlpy: bool,
}

/// What a learner file defines to be a learner: its own keys' type, its
/// label and defaults, and how it is built. Every `Define` is a [`Kind`],
/// which is what the rest of the crate uses; the registration line in
/// [`super`] names the file and its `KIND` value.
pub trait Define: Sync + 'static {
    /// The keys this learner alone reads.
    type Keys: OwnKeys;
    /// The name papers and the results tables use (`TD3+BC`).
    const LABEL: &'static str;
    /// The shared keys of [`Config`] that only some learners read
    /// ([`super::config::RESTRICTED_KEYS`]) and that this one reads.
    const READS: &'static [&'static str] = &[];
    /// The shared keys' values where the table leaves them unset (its
    /// learning rates and widths are the learner's own).
    fn defaults(&self) -> Common;
    /// Rows per batch where `[learner] batch_size` is unset.
    fn batch_size(&self) -> usize {
        256
    }
    /// Whether the loss needs each row's next dataset action `a'`
    /// ([`crate::replay::Batch::next_action`]).
    fn needs_next_action(&self) -> bool {
        false
    }
    /// `[learner]` lines that make a small, fast instance of this learner
    /// beyond narrow `hidden` widths (few sampled actions, a narrow VAE):
    /// the test suite runs every registered learner with them.
    const SMALL: &'static str = "";
    /// How `uada bench` times this learner's update.
    const BENCH: BenchSpec = BenchSpec { note: "", keys: "", jax: false, d3rlpy: false };
    /// Out-of-range values of the shared keys this learner reads in its
    /// own way (beyond [`Config::shared_problems`]).
    fn shared_problems(&self, _cfg: &Config, _p: &mut Vec<String>) {}
    /// Own keys this run fills from its dataset where the table leaves them unset.
    fn resolve(&self, _keys: &Self::Keys, _data: DatasetRef<'_>) -> Result<Vec<ResolvedKey>> {
        Ok(Vec::new())
    }
    /// A fresh learner; every random draw derives from `seed`.
    fn build(&self, cfg: &Config, keys: Self::Keys, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Box<dyn Learner>;
}

/// A learner as the `[learner]` table names it: how it is built from the
/// table, its keys and their checks, its defaults and its name in tables.
/// [`super::kind`] maps each [`super::Algo`] to its learner's.
pub trait Kind: Sync {
    /// The name papers and the results tables use (`TD3+BC`).
    fn label(&self) -> &'static str;
    /// The shared keys' values where the table leaves them unset (its
    /// learning rates and widths are the learner's own).
    fn defaults(&self) -> Common;
    /// Rows per batch where `[learner] batch_size` is unset.
    fn batch_size(&self) -> usize;
    /// Whether the loss needs each row's next dataset action.
    fn needs_next_action(&self) -> bool;
    /// The restricted shared keys it reads.
    fn reads(&self) -> &'static [&'static str];
    /// Its own keys' names.
    fn own_keys(&self) -> &'static [&'static str];
    /// `[learner]` lines of a small instance ([`Define::SMALL`]).
    fn small(&self) -> &'static str;
    /// How the bench times it ([`Define::BENCH`]).
    fn bench(&self) -> BenchSpec;
    /// Every out-of-range value of its own keys (and of the shared keys it
    /// checks itself), each naming its key.
    fn problems(&self, cfg: &Config, p: &mut Vec<String>);
    /// Whether its own keys parse (each value of its key's type), naming
    /// the key when one does not.
    fn parse_own(&self, cfg: &Config) -> std::result::Result<(), String>;
    /// Its own keys with every default filled in, as JSON (for the resume check).
    fn own_resolved(&self, cfg: &Config) -> serde_json::Value;
    /// Own keys a run fills from its dataset.
    fn resolve(&self, cfg: &Config, data: DatasetRef<'_>) -> Result<Vec<ResolvedKey>>;
    /// A fresh learner (the table's keys checked first: it panics naming
    /// the key on a value [`Kind::problems`] refuses to parse).
    fn build(&self, cfg: &Config, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Box<dyn Learner>;
}

fn own<D: Define>(cfg: &Config) -> std::result::Result<D::Keys, String> {
    super::keys::parse::<D::Keys>(&cfg.own)
}

impl<D: Define> Kind for D {
    fn label(&self) -> &'static str {
        D::LABEL
    }
    fn defaults(&self) -> Common {
        Define::defaults(self)
    }
    fn batch_size(&self) -> usize {
        Define::batch_size(self)
    }
    fn needs_next_action(&self) -> bool {
        Define::needs_next_action(self)
    }
    fn reads(&self) -> &'static [&'static str] {
        D::READS
    }
    fn own_keys(&self) -> &'static [&'static str] {
        key_names::<D::Keys>()
    }
    fn small(&self) -> &'static str {
        D::SMALL
    }
    fn bench(&self) -> BenchSpec {
        D::BENCH
    }
    fn problems(&self, cfg: &Config, p: &mut Vec<String>) {
        self.shared_problems(cfg, p);
        match own::<D>(cfg) {
            Ok(keys) => keys.problems(p),
            Err(e) => p.push(format!("learner: {e}")),
        }
    }
    fn parse_own(&self, cfg: &Config) -> std::result::Result<(), String> {
        own::<D>(cfg).map(|_| ()).map_err(|e| format!("learner: {e}"))
    }
    fn own_resolved(&self, cfg: &Config) -> serde_json::Value {
        own::<D>(cfg).ok().and_then(|k| serde_json::to_value(k).ok()).unwrap_or(serde_json::Value::Null)
    }
    fn resolve(&self, cfg: &Config, data: DatasetRef<'_>) -> Result<Vec<ResolvedKey>> {
        let keys = own::<D>(cfg).map_err(|e| crate::error::Error::config(format!("learner: {e}")))?;
        Define::resolve(self, &keys, data)
    }
    fn build(&self, cfg: &Config, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Box<dyn Learner> {
        let keys = own::<D>(cfg).unwrap_or_else(|e| panic!("learner: {e} (check the table with Config::problems first)"));
        Define::build(self, cfg, keys, obs_dim, act_dim, max_action, seed)
    }
}
