//! Offline learners fed by the pipeline: TD3+BC, CQL, BCQ, BEAR, IQL and
//! ReBRAC (UWAC when `uncertainty_weighting` is on), each usable with every
//! augmenter.
//!
//! Every learner is a type implementing [`Learner`]; [`Agent`] is what the
//! pipeline's learner stage holds: the learner named in the pipeline file
//! behind that trait, with the safetensors checkpoints (whole training
//! state for resume, networks and normaliser for evaluation) written once
//! here for all of them. [`build`] is the one place that maps a `[learner]`
//! table's `algo` to a type: adding a learner is one file plus one arm there
//! (and its `Algo` variant in [`config`]).
//!
//! Files: [`twin`] (the twin critics all six train), [`snapshot`] (the
//! critic snapshot, Eq. 3's MC-dropout variance, UWAC weights), [`policy`]
//! (acting policies), [`tanh_gaussian`] (CQL's and BEAR's policy head),
//! [`vae`] (BCQ's and BEAR's behaviour model), [`mmd`] (BEAR's MMD), one
//! file per learner, and [`config`] (the `[learner]` table).

pub mod algo;
pub mod bcq;
pub mod bear;
pub mod config;
pub mod core;
pub mod cql;
pub mod iql;
pub mod mmd;
pub mod parts;
pub mod policy;
pub mod rebrac;
pub mod snapshot;
pub mod specs;
pub mod tanh_gaussian;
pub mod td3bc;
pub mod twin;
pub mod vae;

use std::path::Path;

pub use self::core::{CloneLearner, Core, Kind, Learner, Parts, UpdateStats};
pub use bcq::{Bcq, BcqParams};
pub use bear::{Bear, BearParams};
pub use config::{Algo, Config};
pub use cql::{Cql, CqlParams};
pub use iql::{Iql, IqlParams};
pub use mmd::Kernel;
pub use policy::Policy;
pub use rebrac::{Rebrac, RebracParams};
pub use snapshot::{uwac_weight, CriticSnapshot, McSpec, UncertaintyOf};
pub use td3bc::{Td3Bc, Td3BcParams};
pub use twin::TwinCritic;

use crate::error::{Error, Result};
use crate::nn::Activation;
use crate::nn::{Checkpoint, MaskRng};
use crate::replay::{Batch, Normalizer};

/// The learners by [`Algo`]: the one place that maps a `[learner]` table's
/// `algo` to a learner's [`Kind`] (its type, parameters, checks, defaults).
pub fn kind(algo: Algo) -> &'static dyn Kind {
    match algo {
        Algo::Td3bc => &td3bc::Td3BcKind,
        Algo::Cql => &cql::CqlKind,
        Algo::Bcq => &bcq::BcqKind,
        Algo::Bear => &bear::BearKind,
        Algo::Iql => &iql::IqlKind,
        Algo::Rebrac => &rebrac::RebracKind,
    }
}

/// A fresh learner as the `[learner]` table describes it.
pub fn build(cfg: &Config, obs_dim: usize, act_dim: usize, max_action: f32, seed: u64) -> Box<dyn Learner> {
    kind(cfg.algo).build(cfg, obs_dim, act_dim, max_action, seed)
}

/// Every key's default: the learners' own (CORL's settings for TD3+BC and
/// CQL, the reference code's for BCQ and BEAR); `actor_lr`, `critic_lr`,
/// `hidden` and `dropout` are left unset, to be filled per learner.
impl Default for Config {
    fn default() -> Self {
        Config {
            algo: Algo::Td3bc,
            steps: 100_000,
            batch_size: None,
            snapshot_every: 100,
            log_every: 100,
            alpha: Td3BcParams::default().alpha,
            behavior_cloning: true,
            gamma: Td3BcParams::default().gamma,
            tau: Td3BcParams::default().tau,
            policy_noise: Td3BcParams::default().policy_noise,
            noise_clip: Td3BcParams::default().noise_clip,
            policy_delay: Td3BcParams::default().policy_delay,
            actor_lr: Default::default(),
            critic_lr: Default::default(),
            hidden: Default::default(),
            activation: Activation::Relu,
            dropout: Default::default(),
            dropout_on_input: Default::default(),
            uncertainty_weighting: Default::default(),
            uwac_beta: Td3BcParams::default().uwac_beta,
            uwac_w_max: Td3BcParams::default().uwac_w_max,
            uwac_mc_samples: Td3BcParams::default().uwac_mc_samples,
            cql_alpha: CqlParams::default().cql_alpha,
            cql_n_actions: 10,
            cql_temperature: 1.0,
            cql_lagrange: Default::default(),
            cql_target_action_gap: CqlParams::default().target_action_gap,
            auto_entropy: true,
            sac_alpha: Default::default(),
            vae_hidden: BcqParams::default().vae_hidden,
            vae_lr: BcqParams::default().vae_lr,
            latent_dim: Default::default(),
            target_lambda: BcqParams::default().lmbda,
            n_samples: 10,
            bcq_phi: BcqParams::default().phi,
            eval_candidates: 10,
            mmd_kernel: BearParams::default().kernel,
            mmd_sigma: BearParams::default().kernel_sigma,
            mmd_threshold: BearParams::default().mmd_threshold,
            lagrange_lr: BearParams::default().lagrange_lr,
            warmup_steps: BearParams::default().warmup_steps,
            iql_expectile: IqlParams::default().expectile,
            iql_temperature: IqlParams::default().temperature,
            iql_exp_adv_max: IqlParams::default().exp_adv_max,
            iql_deterministic: false,
            value_lr: IqlParams::default().value_lr,
            reward_scale: None,
            actor_beta: None,
            critic_beta: None,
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
        let (a, c, h) = kind(self.algo).defaults();
        self.shared_or(a, c, h)
    }

    /// Every out-of-range learner value, each naming its `learner.` key.
    pub fn problems(&self) -> Vec<String> {
        // The shared keys are checked through TD3+BC's rules whatever the algo.
        let mut p = self.td3bc_params().problems("learner");
        kind(self.algo).problems(self, &mut p);
        let positive: [(&str, u64); 4] = [
            ("steps", self.steps),
            ("batch_size", self.batch() as u64),
            ("snapshot_every", self.snapshot_every),
            ("log_every", self.log_every),
        ];
        for (key, v) in positive {
            if v == 0 {
                p.push(format!("learner.{key}: must be at least 1, got 0"));
            }
        }
        p
    }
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
        let hidden = self.0.critics().hidden().iter().map(|h| h.to_string()).collect::<Vec<_>>().join(",");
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

    /// Loads an agent saved by [`Agent::save`] or [`Td3Bc::save`]
    /// (optimiser state starts fresh).
    pub fn load(path: &Path) -> Result<(Agent, Normalizer, Checkpoint)> {
        let ck = Checkpoint::load(path)?;
        let Some(json) = ck.metadata.get("learner_config") else {
            let (a, norm, ck) = Td3Bc::load(path)?;
            return Ok((Agent(Box::new(a)), norm, ck));
        };
        let cfg: Config = serde_json::from_str(json).map_err(|e| Error::Checkpoint {
            path: path.to_path_buf(),
            message: format!("metadata `learner_config` is not a learner table: {e}"),
        })?;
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
