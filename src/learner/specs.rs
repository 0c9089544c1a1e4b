//! The network shapes the learners build: plain MLPs (actors, policy
//! heads, the VAE) and MC-dropout critics.

use crate::nn::{Activation, MlpSpec};

/// A plain MLP spec (no dropout).
pub fn plain_spec(input: usize, hidden: &[usize], output: usize, activation: Activation, tanh: Option<f32>) -> MlpSpec {
    MlpSpec {
        input,
        hidden: hidden.to_vec(),
        output,
        activation,
        tanh_output_scale: tanh,
        dropout: 0.0,
        dropout_on_input: false,
        layer_norm: false,
    }
}

/// An MC-dropout critic on `[s, a]` with one output (every learner's critics).
pub fn dropout_critic_spec(input: usize, hidden: &[usize], activation: Activation, dropout: f64, on_input: bool) -> MlpSpec {
    MlpSpec {
        input,
        hidden: hidden.to_vec(),
        output: 1,
        activation,
        tanh_output_scale: None,
        dropout: dropout as f32,
        dropout_on_input: on_input,
        layer_norm: false,
    }
}
