//! Offline learners fed by the pipeline: TD3+BC, CQL, BCQ, BEAR, IQL,
//! ReBRAC and AWAC (UWAC when `uncertainty_weighting` is on), each usable
//! with every augmenter.
//!
//! A learner is its file and one line in the registry ([`algo`]): the file
//! defines its type ([`Learner`]), its own keys ([`keys::OwnKeys`]) and its
//! `KIND` ([`Define`]); the registry line declares the module and its
//! [`Algo`] variant, and [`kind`] maps each variant to its `KIND`. [`Agent`]
//! is what the pipeline's learner stage holds: the learner named in the
//! pipeline file behind the trait, with the safetensors checkpoints (whole
//! training state for resume, networks and normaliser for evaluation)
//! written once here for all of them.
//!
//! Shared parts: [`twin`] (the twin critics every learner trains),
//! [`delayed`] (TD3's delayed, smoothed actor step: TD3+BC, ReBRAC),
//! [`gaussian`] (IQL's and AWAC's Gaussian head), [`snapshot`] (the critic
//! snapshot the augmenter reads), [`uwac`] (UWAC's weights), [`policy`] (acting
//! policies), [`tanh_gaussian`] (CQL's and BEAR's policy head), [`vae`]
//! (BCQ's and BEAR's behaviour model), [`mmd`] (BEAR's MMD), [`config`]
//! (the shared `[learner]` keys).

pub mod algo;
pub mod common;
pub mod config;
pub mod core;
pub mod delayed;
pub mod gaussian;
pub mod keys;
pub mod mmd;
pub mod parts;
pub mod policy;
pub mod snapshot;
pub mod specs;
pub mod tanh_gaussian;
pub mod twin;
pub mod uwac;
pub mod vae;

macro_rules! learner_modules {
    ($($module:ident => $variant:ident),+ $(,)?) => {
        $(pub mod $module;)+

        /// The learners by [`Algo`]: each learner file's `KIND`.
        pub fn kind(algo: Algo) -> &'static dyn Kind {
            match algo {
                $(Algo::$variant => &$module::KIND,)+
            }
        }
    };
}
algo::with_learners!(learner_modules);

use std::path::Path;

pub use self::core::{BenchSpec, CloneLearner, Core, DatasetRef, Define, Kind, Learner, Parts, ResolvedKey, UpdateStats};
pub use algo::Algo;
pub use bcq::{Bcq, BcqParams};
pub use bear::{Bear, BearParams};
pub use common::Common;
pub use config::Config;
pub use cql::{Cql, CqlParams};
pub use iql::{Iql, IqlParams};
pub use mmd::Kernel;
pub use policy::Policy;
pub use rebrac::{Rebrac, RebracParams};
pub use snapshot::CriticSnapshot;
pub use td3bc::{Td3Bc, Td3BcParams};
pub use twin::TwinCritic;
pub use uwac::uwac_weight;

use crate::error::{Error, Result};
use crate::nn::Activation;
use crate::nn::{Checkpoint, MaskRng};
use crate::replay::{Batch, Normalizer};

/// A fresh learner as the `[learner]` table describes it.
pub fn build(cfg: &Config, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Box<dyn Learner> {
    kind(cfg.algo).build(cfg, obs_dim, act_dim, max_action, seed)
}

/// Every shared key's default ([`Common::defaults`]' discount, target rate
/// and activation, TD3's delayed actor step, UWAC's weighting, the
/// reference code's behaviour VAE); `actor_lr`, `critic_lr`,
/// `hidden` and `dropout` are left unset, to be filled per learner, and no
/// own key is set (each learner's own defaults apply).
impl Default for Config {
    fn default() -> Self {
        let common = Common::defaults(0.0, 0.0, &[]);
        let (delayed, uwac) = (delayed::DelayedActor::default(), uwac::UwacSpec::default());
        let vae = vae::BehaviourVae::default();
        Config {
            algo: Algo::Td3bc,
            steps: 100_000,
            batch_size: None,
            snapshot_every: 100,
            log_every: 100,
            gamma: common.gamma,
            tau: common.tau,
            policy_noise: delayed.policy_noise,
            noise_clip: delayed.noise_clip,
            policy_delay: delayed.policy_delay,
            actor_lr: None,
            critic_lr: None,
            hidden: None,
            activation: common.activation,
            dropout: None,
            dropout_on_input: common.dropout_on_input,
            uncertainty_weighting: false,
            uwac_beta: uwac.beta,
            uwac_w_max: uwac.w_max,
            uwac_mc_samples: uwac.mc_samples,
            vae_hidden: vae.hidden,
            vae_lr: vae.lr,
            latent_dim: vae.latent_dim,
            target_lambda: vae.target_lambda,
            n_samples: vae.n_samples,
            own: toml::Table::new(),
        }
    }
}

/// The `[learner]` table's checks and defaults that depend on the learner.
impl Config {
    /// Rows per learner batch: as set, or the learner's default.
    pub fn batch(&self) -> usize {
        self.batch_size.unwrap_or_else(|| kind(self.algo).batch_size())
    }

    /// `(actor_lr, critic_lr, hidden)` with the learner's defaults filled in.
    pub fn resolved_shared(&self) -> (f64, f64, Vec<usize>) {
        let d = kind(self.algo).defaults();
        self.shared_or(d.actor_lr, d.critic_lr, d.hidden)
    }

    /// Every out-of-range learner value and every key the learner does
    /// not read, each naming its `learner.` key.
    pub fn problems(&self) -> Vec<String> {
        let mut p = key_problems(self.algo, self.own.keys().map(String::as_str));
        let keys_ok = p.is_empty();
        self.shared_problems(&mut p);
        if keys_ok {
            // the own keys parse only when none is foreign or unknown
            kind(self.algo).problems(self, &mut p);
        }
        p
    }

    /// Out-of-range values of the keys every learner reads.
    pub fn shared_problems(&self, p: &mut Vec<String>) {
        use config::check_value;
        let (actor_lr, critic_lr, hidden) = self.resolved_shared();
        let dropout = self.dropout();
        check_value(p, "gamma", self.gamma, (0.0..=1.0).contains(&self.gamma), "must be in [0, 1]");
        check_value(p, "tau", self.tau, self.tau > 0.0 && self.tau <= 1.0, "must be in (0, 1]");
        check_value(p, "actor_lr", actor_lr, actor_lr > 0.0, "must be > 0");
        check_value(p, "critic_lr", critic_lr, critic_lr > 0.0, "must be > 0");
        check_value(p, "dropout", dropout, (0.0..1.0).contains(&dropout), "must be in [0, 1)");
        check_value(p, "uwac_beta", self.uwac_beta, self.uwac_beta > 0.0, "must be > 0");
        check_value(p, "uwac_w_max", self.uwac_w_max, self.uwac_w_max > 0.0, "must be > 0");
        if hidden.is_empty() || hidden.contains(&0) {
            p.push(format!("learner.hidden: must list at least one positive width, got {hidden:?}"));
        }
        let counts: [(&str, u64); 5] = [
            ("steps", self.steps),
            ("batch_size", self.batch() as u64),
            ("snapshot_every", self.snapshot_every),
            ("log_every", self.log_every),
            ("uwac_mc_samples", self.uwac_mc_samples as u64),
        ];
        for (key, v) in counts {
            if v == 0 {
                p.push(format!("learner.{key}: must be at least 1, got 0"));
            }
        }
    }

    /// Checks of TD3's delayed actor step (`policy_noise`, `noise_clip`,
    /// `policy_delay`), for the learners that read them.
    pub fn delayed_actor_problems(&self, p: &mut Vec<String>) {
        use config::check_value;
        check_value(p, "policy_noise", self.policy_noise, self.policy_noise >= 0.0, "must be ≥ 0");
        check_value(p, "noise_clip", self.noise_clip, self.noise_clip >= 0.0, "must be ≥ 0");
        if self.policy_delay == 0 {
            p.push("learner.policy_delay: must be at least 1, got 0".into());
        }
    }

    /// Checks of the behaviour VAE's keys, for the learners that train one.
    pub fn vae_problems(&self, p: &mut Vec<String>) {
        use config::{check_count, check_value};
        check_value(p, "vae_lr", self.vae_lr, self.vae_lr > 0.0, "must be > 0");
        check_value(p, "target_lambda", self.target_lambda, (0.0..=1.0).contains(&self.target_lambda), "must be in [0, 1]");
        check_count(p, "n_samples", self.n_samples);
        check_count(p, "latent_dim", self.latent_dim.unwrap_or(1));
        check_count(p, "vae_hidden", self.vae_hidden.iter().copied().min().unwrap_or(0));
    }

    /// The learner's own keys with every default filled in, beside the
    /// shared keys, as JSON (what the resume check compares).
    pub fn resolved_json(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(self).unwrap_or(serde_json::Value::Null);
        if let (serde_json::Value::Object(m), serde_json::Value::Object(own)) = (&mut v, kind(self.algo).own_resolved(self)) {
            m.extend(own);
        }
        v
    }
}

/// One problem per key in `keys` (keys a `[learner]` table sets) that
/// `algo` does not read: a restricted shared key or another learner's own
/// key (naming the learners that read it), or a key no learner reads.
pub fn key_problems<'a>(algo: Algo, keys: impl IntoIterator<Item = &'a str>) -> Vec<String> {
    let mine = kind(algo);
    let mut p = Vec::new();
    for key in keys {
        let restricted = config::RESTRICTED_KEYS.contains(&key);
        if (config::SHARED_KEYS.contains(&key) && !restricted) || mine.own_keys().contains(&key) || mine.reads().contains(&key) {
            continue;
        }
        let owners: Vec<&str> = Algo::ALL
            .iter()
            .filter(|a| {
                let k = kind(**a);
                k.own_keys().contains(&key) || k.reads().contains(&key)
            })
            .map(|a| a.name())
            .collect();
        if owners.is_empty() {
            let mut known: Vec<&str> = config::SHARED_KEYS.iter().copied().filter(|k| !config::RESTRICTED_KEYS.contains(k)).collect();
            known.extend(mine.reads());
            known.extend(mine.own_keys());
            p.push(format!("learner.{key}: unknown key; learner.algo \"{}\" reads {}", algo.name(), known.join(", ")));
        } else {
            p.push(format!(
                "learner.{key}: a key of {}, and learner.algo is \"{}\", which does not read it; remove it or set algo to {}",
                owners.join(" / "),
                algo.name(),
                owners.iter().map(|n| format!("\"{n}\"")).collect::<Vec<_>>().join(" or ")
            ));
        }
    }
    p
}

/// The learner a pipeline runs, behind [`Learner`].
#[derive(Debug)]
pub struct Agent(Box<dyn Learner>);

impl Clone for Agent {
    fn clone(&self) -> Self {
        Agent(self.0.clone_box())
    }
}

impl From<Box<dyn Learner>> for Agent {
    fn from(l: Box<dyn Learner>) -> Self {
        Agent(l)
    }
}

impl Agent {
    /// A fresh learner as the `[learner]` table describes it.
    pub fn new(cfg: &Config, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Agent {
        Agent(build(cfg, obs_dim, act_dim, max_action, seed))
    }

    /// The learner behind the agent.
    pub fn learner(&self) -> &dyn Learner {
        &*self.0
    }

    /// The learner's name as pipeline files spell it.
    pub fn name(&self) -> &'static str {
        self.0.name()
    }

    /// One update on a normalised batch.
    pub fn update(&mut self, b: &Batch) -> UpdateStats {
        self.0.update(b)
    }

    /// Updates done so far.
    pub fn steps(&self) -> u64 {
        self.0.steps()
    }

    /// The networks the augmenter needs, stamped with `version`.
    pub fn snapshot(&self, version: u64, normalizer: Normalizer) -> CriticSnapshot {
        self.0.snapshot(version, normalizer)
    }

    /// The policy evaluation runs.
    pub fn policy(&self) -> Policy {
        self.0.policy()
    }

    /// The agent's whole training state as safetensors bytes: every network
    /// (online and target), every optimiser's step count and moments
    /// (`opt.<name>.m.<k>`, `opt.<name>.v.<k>`), the learned scalars, the
    /// generator state and the learner step. [`Agent::restore_state`] on an
    /// agent built from the same `[learner]` table continues bit for bit.
    pub fn state_bytes(&self) -> Result<Vec<u8>> {
        let mut me = self.clone();
        let mut ck = Checkpoint::new();
        let parts = me.0.parts_mut();
        for (name, net) in &parts.nets {
            ck.push_net(name, net);
        }
        for (name, v) in &parts.scalars {
            ck.push(*name, vec![1], vec![**v]);
        }
        let mut opt_meta = Vec::new();
        for (name, opt) in parts.optimizers {
            let (m, v) = opt.moments();
            for (k, (mk, vk)) in m.iter().zip(v).enumerate() {
                ck.push(format!("opt.{name}.m.{k}"), vec![mk.len()], mk.clone());
                ck.push(format!("opt.{name}.v.{k}"), vec![vk.len()], vk.clone());
            }
            opt_meta.push((name, opt.steps(), m.len()));
        }
        for (name, t, tensors) in opt_meta {
            ck.metadata.insert(format!("opt.{name}.t"), t.to_string());
            ck.metadata.insert(format!("opt.{name}.tensors"), tensors.to_string());
        }
        let rng = me.0.core().rng.state();
        ck.metadata.insert("rng".into(), rng.iter().map(|w| w.to_string()).collect::<Vec<_>>().join(","));
        ck.metadata.insert("learner".into(), self.name().into());
        ck.metadata.insert("learner_steps".into(), self.steps().to_string());
        ck.to_bytes(Path::new("agent-state"))
    }

    /// Restores what [`Agent::state_bytes`] saved; `origin` names the file in errors.
    pub fn restore_state(&mut self, bytes: &[u8], origin: &Path) -> Result<()> {
        let ck = Checkpoint::from_bytes(bytes, origin)?;
        let learner = ck.meta("learner")?;
        if learner != self.name() {
            return Err(Error::Checkpoint {
                path: origin.to_path_buf(),
                message: format!("the state is of learner `{learner}`; this run's learner is `{}`", self.name()),
            });
        }
        let parts = self.0.parts_mut();
        for (name, net) in parts.nets {
            net.load_named(name, &ck)?;
        }
        for (name, v) in parts.scalars {
            *v = ck.tensor(name, &[1])?[0];
        }
        for (name, opt) in parts.optimizers {
            let t: i32 = ck.meta_parse(&format!("opt.{name}.t"))?;
            let tensors: usize = ck.meta_parse(&format!("opt.{name}.tensors"))?;
            let mut m = Vec::with_capacity(tensors);
            let mut v = Vec::with_capacity(tensors);
            for k in 0..tensors {
                m.push(ck.tensor_any(&format!("opt.{name}.m.{k}"))?);
                v.push(ck.tensor_any(&format!("opt.{name}.v.{k}"))?);
            }
            opt.restore(t, m, v);
        }
        let words: Vec<u64> = ck
            .meta("rng")?
            .split(',')
            .map(|w| w.parse::<u64>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| Error::Checkpoint { path: origin.to_path_buf(), message: "metadata `rng` is not four integers".into() })?;
        let state: [u64; 4] = words
            .try_into()
            .map_err(|_| Error::Checkpoint { path: origin.to_path_buf(), message: "metadata `rng` is not four integers".into() })?;
        let core = self.0.core_mut();
        core.rng = MaskRng::from_state(state);
        core.steps = ck.meta_parse("learner_steps")?;
        Ok(())
    }

    /// Saves every network, the normalisation and the metadata needed to
    /// rebuild the agent (tensors named as PyTorch names them: `actor`,
    /// `critic1`, `target_critic1`, …; the full `[learner]` table as JSON
    /// under `learner_config`).
    pub fn save(&self, path: &Path, cfg: &Config, normalizer: &Normalizer, extra: &[(&str, String)]) -> Result<()> {
        let mut me = self.clone();
        let core = self.0.core();
        let (od, ad, max_action) = (core.obs_dim, core.act_dim, core.max_action);
        let mut ck = Checkpoint::new();
        let hidden = self.0.critic_hidden().iter().map(|h| h.to_string()).collect::<Vec<_>>().join(",");
        let parts = me.0.parts_mut();
        for (name, net) in &parts.nets {
            ck.push_net(name, net);
        }
        for (name, v) in &parts.scalars {
            ck.push(*name, vec![1], vec![**v]);
        }
        ck.push("obs_mean", vec![od], normalizer.mean.clone());
        ck.push("obs_std", vec![od], normalizer.std.clone());
        let md = &mut ck.metadata;
        md.insert("learner".into(), self.name().into());
        md.insert("activation".into(), cfg.activation.name().into());
        md.insert("dropout".into(), cfg.dropout().to_string());
        md.insert("dropout_on_input".into(), cfg.dropout_on_input.to_string());
        md.insert("obs_dim".into(), od.to_string());
        md.insert("act_dim".into(), ad.to_string());
        md.insert("hidden".into(), hidden);
        md.insert("max_action".into(), max_action.to_string());
        md.insert("gamma".into(), cfg.gamma.to_string());
        md.insert("learner_steps".into(), self.steps().to_string());
        md.insert("uada.schema_version".into(), crate::data::schema::SCHEMA_VERSION.to_string());
        md.insert("learner_config".into(), serde_json::to_string(cfg).map_err(|e| Error::Other(format!("learner config: {e}")))?);
        for (k, v) in extra {
            md.insert((*k).to_string(), v.clone());
        }
        ck.save(path)
    }

    /// Loads an agent saved by [`Agent::save`] (optimiser state starts
    /// fresh). Two older layouts are migrated: a checkpoint whose
    /// `learner_config` lists every learner's keys (only the saved
    /// learner's own keys are kept), and the first layout, TD3+BC only,
    /// with no `learner_config` ([`legacy_td3bc_config`]).
    pub fn load(path: &Path) -> Result<(Agent, Normalizer, Checkpoint)> {
        let ck = Checkpoint::load(path)?;
        let mut cfg: Config = match ck.metadata.get("learner_config") {
            Some(json) => serde_json::from_str(json).map_err(|e| Error::Checkpoint {
                path: path.to_path_buf(),
                message: format!("metadata `learner_config` is not a learner table: {e}"),
            })?,
            None => legacy_td3bc_config(&ck, path)?,
        };
        let own = kind(cfg.algo).own_keys();
        cfg.own.retain(|k, _| own.contains(&k));
        let obs_dim: usize = ck.meta_parse("obs_dim")?;
        let act_dim: usize = ck.meta_parse("act_dim")?;
        let max_action: f32 = ck.meta_parse("max_action")?;
        let mut agent = Agent::new(&cfg, obs_dim, act_dim, max_action, 0);
        let parts = agent.0.parts_mut();
        for (name, net) in parts.nets {
            net.load_named(name, &ck)?;
        }
        for (name, v) in parts.scalars {
            *v = ck.tensor(name, &[1])?[0];
        }
        agent.0.core_mut().steps = ck.meta_parse("learner_steps").unwrap_or(0);
        let normalizer = Normalizer { mean: ck.tensor("obs_mean", &[obs_dim])?, std: ck.tensor("obs_std", &[obs_dim])? };
        Ok((agent, normalizer, ck))
    }
}

/// The `[learner]` table of a checkpoint in the first layout, which only
/// TD3+BC wrote: no `learner_config`, the networks' shape in `hidden`,
/// `activation`, `dropout`, `dropout_on_input` and `gamma` metadata. Any
/// other learner without `learner_config` is refused, naming it.
pub fn legacy_td3bc_config(ck: &Checkpoint, path: &Path) -> Result<Config> {
    let bad = |message: String| Error::Checkpoint { path: path.to_path_buf(), message };
    let learner = ck.meta("learner")?;
    if learner != "td3bc" {
        return Err(bad(format!(
            "has no `learner_config` metadata, which every checkpoint of learner `{learner}` carries; \
             only TD3+BC checkpoints of the first layout lack it"
        )));
    }
    let hidden: Vec<usize> = ck
        .meta("hidden")?
        .split(',')
        .map(|h| h.trim().parse::<usize>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| bad("metadata `hidden` is not a list of widths".into()))?;
    let activation = match ck.meta("activation")? {
        "relu" => Activation::Relu,
        "tanh" => Activation::Tanh,
        other => return Err(bad(format!("activation `{other}`; expected relu or tanh"))),
    };
    Ok(Config {
        algo: Algo::Td3bc,
        hidden: Some(hidden),
        activation,
        dropout: Some(ck.meta_parse("dropout")?),
        dropout_on_input: ck.meta_parse("dropout_on_input")?,
        gamma: ck.meta_parse("gamma")?,
        ..Config::default()
    })
}
