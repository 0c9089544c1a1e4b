//! Offline learners fed by the pipeline: TD3+BC, CQL, BCQ and BEAR (UWAC
//! when `uncertainty_weighting` is on), each usable with every augmenter.
//!
//! [`Agent`] is what the pipeline's learner stage holds: it builds the
//! learner named in the pipeline file, runs updates, publishes critic
//! snapshots for the augmenter, hands out the acting [`Policy`] for
//! evaluation and saves/loads safetensors checkpoints.

pub mod bcq;
pub mod bear;
pub mod common;
pub mod config;
pub mod cql;
pub mod snapshot;
pub mod td3bc;

use std::path::Path;

pub use bcq::{Bcq, BcqParams};
pub use bear::{Bear, BearParams};
pub use common::{uwac_weight, Kernel, Policy};
pub use config::{Algo, Config};
pub use cql::{Cql, CqlParams};
pub use snapshot::{CriticSnapshot, McSpec, UncertaintyOf};
pub use td3bc::{Td3Bc, Td3BcParams};

use crate::error::{Error, Result};
use crate::nn::{Adam, Checkpoint, MaskRng, Mlp};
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

/// One of the learners.
#[derive(Debug, Clone)]
pub enum Agent {
    Td3Bc(Td3Bc),
    Cql(Cql),
    Bcq(Bcq),
    Bear(Bear),
}

impl Agent {
    /// A fresh learner as the `[learner]` table describes it.
    pub fn new(cfg: &Config, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Agent {
        match cfg.algo {
            Algo::Td3bc => Agent::Td3Bc(Td3Bc::new(cfg.td3bc_params(), obs_dim, act_dim, max_action, seed)),
            Algo::Cql => Agent::Cql(Cql::new(cfg.cql_params(), obs_dim, act_dim, max_action, seed)),
            Algo::Bcq => Agent::Bcq(Bcq::new(cfg.bcq_params(), obs_dim, act_dim, max_action, seed)),
            Algo::Bear => Agent::Bear(Bear::new(cfg.bear_params(), obs_dim, act_dim, max_action, seed)),
        }
    }

    /// The learner's name as pipeline files spell it.
    pub fn name(&self) -> &'static str {
        match self {
            Agent::Td3Bc(_) => "td3bc",
            Agent::Cql(_) => "cql",
            Agent::Bcq(_) => "bcq",
            Agent::Bear(_) => "bear",
        }
    }

    /// One update on a normalised batch.
    pub fn update(&mut self, b: &Batch) -> UpdateStats {
        match self {
            Agent::Td3Bc(a) => a.update(b),
            Agent::Cql(a) => a.update(b),
            Agent::Bcq(a) => a.update(b),
            Agent::Bear(a) => a.update(b),
        }
    }

    /// Updates done so far.
    pub fn steps(&self) -> u64 {
        match self {
            Agent::Td3Bc(a) => a.steps(),
            Agent::Cql(a) => a.steps(),
            Agent::Bcq(a) => a.steps(),
            Agent::Bear(a) => a.steps(),
        }
    }

    fn set_steps(&mut self, steps: u64) {
        match self {
            Agent::Td3Bc(a) => a.set_steps(steps),
            Agent::Cql(a) => a.set_steps(steps),
            Agent::Bcq(a) => a.set_steps(steps),
            Agent::Bear(a) => a.set_steps(steps),
        }
    }

    /// The networks the augmenter needs, stamped with `version`.
    pub fn snapshot(&self, version: u64, normalizer: Normalizer) -> CriticSnapshot {
        match self {
            Agent::Td3Bc(a) => a.snapshot(version, normalizer),
            Agent::Cql(a) => a.snapshot(version, normalizer),
            Agent::Bcq(a) => a.snapshot(version, normalizer),
            Agent::Bear(a) => a.snapshot(version, normalizer),
        }
    }

    /// The policy evaluation runs.
    pub fn policy(&self) -> Policy {
        match self {
            Agent::Td3Bc(a) => a.policy(),
            Agent::Cql(a) => a.policy(),
            Agent::Bcq(a) => a.policy(),
            Agent::Bear(a) => a.policy(),
        }
    }

    fn dims(&self) -> (usize, usize, f32) {
        match self {
            Agent::Td3Bc(a) => (a.obs_dim, a.act_dim, a.max_action),
            Agent::Cql(a) => (a.obs_dim, a.act_dim, a.max_action),
            Agent::Bcq(a) => (a.obs_dim, a.act_dim, a.max_action),
            Agent::Bear(a) => (a.obs_dim, a.act_dim, a.max_action),
        }
    }

    /// Every network with its checkpoint name.
    fn nets_mut(&mut self) -> Vec<(&'static str, &mut Mlp)> {
        match self {
            Agent::Td3Bc(a) => vec![
                ("actor", &mut a.actor),
                ("target_actor", &mut a.actor_target),
                ("critic1", &mut a.critic1),
                ("critic2", &mut a.critic2),
                ("target_critic1", &mut a.critic1_target),
                ("target_critic2", &mut a.critic2_target),
            ],
            Agent::Cql(a) => vec![
                ("actor", &mut a.actor),
                ("critic1", &mut a.critic1),
                ("critic2", &mut a.critic2),
                ("target_critic1", &mut a.critic1_target),
                ("target_critic2", &mut a.critic2_target),
            ],
            Agent::Bcq(a) => vec![
                ("actor", &mut a.actor),
                ("target_actor", &mut a.actor_target),
                ("critic1", &mut a.critic1),
                ("critic2", &mut a.critic2),
                ("target_critic1", &mut a.critic1_target),
                ("target_critic2", &mut a.critic2_target),
                ("vae.encoder", &mut a.vae.encoder),
                ("vae.decoder", &mut a.vae.decoder),
            ],
            Agent::Bear(a) => vec![
                ("actor", &mut a.actor),
                ("target_actor", &mut a.actor_target),
                ("critic1", &mut a.critic1),
                ("critic2", &mut a.critic2),
                ("target_critic1", &mut a.critic1_target),
                ("target_critic2", &mut a.critic2_target),
                ("vae.encoder", &mut a.vae.encoder),
                ("vae.decoder", &mut a.vae.decoder),
            ],
        }
    }

    fn scalars_mut(&mut self) -> Vec<(&'static str, &mut f32)> {
        match self {
            Agent::Cql(a) => vec![("log_alpha", &mut a.log_alpha), ("log_alpha_prime", &mut a.log_alpha_prime)],
            Agent::Bear(a) => vec![("log_lagrange", &mut a.log_lagrange)],
            _ => Vec::new(),
        }
    }

    fn optimizers_mut(&mut self) -> Vec<(&'static str, &mut Adam)> {
        match self {
            Agent::Td3Bc(a) => a.optimizers_mut(),
            Agent::Cql(a) => a.optimizers_mut(),
            Agent::Bcq(a) => a.optimizers_mut(),
            Agent::Bear(a) => a.optimizers_mut(),
        }
    }

    fn rng_mut(&mut self) -> &mut MaskRng {
        match self {
            Agent::Td3Bc(a) => a.rng_mut(),
            Agent::Cql(a) => a.rng_mut(),
            Agent::Bcq(a) => a.rng_mut(),
            Agent::Bear(a) => a.rng_mut(),
        }
    }

    /// The agent's whole training state as safetensors bytes: every network
    /// (online and target), every optimiser's step count and moments
    /// (`opt.<name>.m.<k>`, `opt.<name>.v.<k>`), the learned scalars, the
    /// generator state and the learner step. [`Agent::restore_state`] on an
    /// agent built from the same `[learner]` table continues bit for bit.
    pub fn state_bytes(&self) -> Result<Vec<u8>> {
        let mut me = self.clone();
        let mut ck = Checkpoint::new();
        for (name, net) in me.nets_mut() {
            ck.push_net(name, net);
        }
        for (name, v) in me.scalars_mut() {
            ck.push(name, vec![1], vec![*v]);
        }
        let mut opt_meta = Vec::new();
        for (name, opt) in me.optimizers_mut() {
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
        let rng = me.rng_mut().state();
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
        for (name, net) in self.nets_mut() {
            net.load_named(name, &ck)?;
        }
        for (name, v) in self.scalars_mut() {
            *v = ck.tensor(name, &[1])?[0];
        }
        for (name, opt) in self.optimizers_mut() {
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
            .map_err(|_| Error::Checkpoint {
                path: origin.to_path_buf(),
                message: "metadata `rng` is not four integers".into(),
            })?;
        let state: [u64; 4] = words.try_into().map_err(|_| Error::Checkpoint {
            path: origin.to_path_buf(),
            message: "metadata `rng` is not four integers".into(),
        })?;
        *self.rng_mut() = MaskRng::from_state(state);
        self.set_steps(ck.meta_parse("learner_steps")?);
        Ok(())
    }

    /// Saves every network, the normalisation and the metadata needed to
    /// rebuild the agent (DESIGN §5 names; the full `[learner]` table as
    /// JSON under `learner_config`).
    pub fn save(&self, path: &Path, cfg: &Config, normalizer: &Normalizer, extra: &[(&str, String)]) -> Result<()> {
        let mut me = self.clone();
        let (od, ad, max_action) = me.dims();
        let mut ck = Checkpoint::new();
        let mut hidden = String::new();
        for (name, net) in me.nets_mut() {
            if name == "critic1" {
                hidden = net.spec().hidden.iter().map(|h| h.to_string()).collect::<Vec<_>>().join(",");
            }
            ck.push_net(name, net);
        }
        for (name, v) in me.scalars_mut() {
            ck.push(name, vec![1], vec![*v]);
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
        md.insert(
            "learner_config".into(),
            serde_json::to_string(cfg).map_err(|e| Error::Other(format!("learner config: {e}")))?,
        );
        for (k, v) in extra {
            md.insert((*k).to_string(), v.clone());
        }
        ck.save(path)
    }

    /// Loads an agent saved by [`Agent::save`] or [`Td3Bc::save`]
    /// (optimiser state starts fresh).
    pub fn load(path: &Path) -> Result<(Agent, Normalizer, Checkpoint)> {
        let ck = Checkpoint::load(path)?;
        let Some(json) = ck.metadata.get("learner_config") else {
            let (a, norm, ck) = Td3Bc::load(path)?;
            return Ok((Agent::Td3Bc(a), norm, ck));
        };
        let cfg: Config = serde_json::from_str(json).map_err(|e| Error::Checkpoint {
            path: path.to_path_buf(),
            message: format!("metadata `learner_config` is not a learner table: {e}"),
        })?;
        let obs_dim: usize = ck.meta_parse("obs_dim")?;
        let act_dim: usize = ck.meta_parse("act_dim")?;
        let max_action: f32 = ck.meta_parse("max_action")?;
        let mut agent = Agent::new(&cfg, obs_dim, act_dim, max_action, 0);
        for (name, net) in agent.nets_mut() {
            net.load_named(name, &ck)?;
        }
        for (name, v) in agent.scalars_mut() {
            *v = ck.tensor(name, &[1])?[0];
        }
        agent.set_steps(ck.meta_parse("learner_steps").unwrap_or(0));
        let normalizer = Normalizer {
            mean: ck.tensor("obs_mean", &[obs_dim])?,
            std: ck.tensor("obs_std", &[obs_dim])?,
        };
        Ok((agent, normalizer, ck))
    }
}
