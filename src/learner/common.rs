//! The hyperparameters every learner reads from the shared `[learner]`
//! keys (discount, target rate, learning rates, widths, activation,
//! dropout and UWAC's weighting), filled once from a [`Config`] for every
//! learner's parameter struct, which holds them as its `common` field
//! beside its own.

use super::config::{Config, MC_DROPOUT};
use super::specs::dropout_critic_spec;
use super::uwac::UwacSpec;
use crate::nn::{Activation, MlpSpec};

/// The shared part of a learner's parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Common {
    /// Discount γ.
    pub gamma: f64,
    /// Polyak rate τ of the target networks.
    pub tau: f64,
    pub actor_lr: f64,
    pub critic_lr: f64,
    /// Hidden widths of the actor and critic networks.
    pub hidden: Vec<usize>,
    pub activation: Activation,
    /// The critics' dropout rate (MC dropout for UADA and UWAC).
    pub dropout: f64,
    /// Whether the critics' dropout also drops their inputs.
    pub dropout_on_input: bool,
    /// UWAC's loss weighting; `None` when `uncertainty_weighting` is off.
    pub uwac: Option<UwacSpec>,
}

impl Common {
    /// A learner's defaults: its learning rates and widths, with γ = 0.99,
    /// τ = 0.005, ReLU, critics' dropout [`MC_DROPOUT`] (not on the input)
    /// and no UWAC weighting.
    pub fn defaults(actor_lr: f64, critic_lr: f64, hidden: &[usize]) -> Common {
        Common {
            gamma: 0.99,
            tau: 0.005,
            actor_lr,
            critic_lr,
            hidden: hidden.to_vec(),
            activation: Activation::Relu,
            dropout: MC_DROPOUT,
            dropout_on_input: false,
            uwac: None,
        }
    }

    /// A critic (or value network) on `input` features: these widths and
    /// activation, one output, this dropout after each hidden layer (and on
    /// the input where set).
    pub fn critic_spec(&self, input: usize) -> MlpSpec {
        dropout_critic_spec(input, &self.hidden, self.activation, self.dropout, self.dropout_on_input)
    }

    /// The shared keys of a `[learner]` table; unset learning rates and
    /// widths fall back to the learner's defaults `d`.
    pub fn from_config(cfg: &Config, d: &Common) -> Common {
        let (actor_lr, critic_lr, hidden) = cfg.shared_or(d.actor_lr, d.critic_lr, d.hidden.clone());
        Common {
            gamma: cfg.gamma,
            tau: cfg.tau,
            actor_lr,
            critic_lr,
            hidden,
            activation: cfg.activation,
            dropout: cfg.dropout(),
            dropout_on_input: cfg.dropout_on_input,
            uwac: UwacSpec::from_config(cfg),
        }
    }
}
