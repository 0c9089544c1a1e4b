//! What a network is and what a pass over it asks for: the activation and
//! the layer shape ([`MlpSpec`]), whether a forward pass samples dropout
//! masks ([`Pass`]), which gradients a backward pass makes ([`Needs`]) and
//! what it returns ([`Vjp`]).

use super::rng::MaskRng;

/// Hidden-layer activation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    Relu,
    Tanh,
}

impl Activation {
    /// The name stored in checkpoints.
    pub fn name(self) -> &'static str {
        match self {
            Activation::Relu => "relu",
            Activation::Tanh => "tanh",
        }
    }
}

/// Shape and behaviour of an MLP.
#[derive(Debug, Clone, PartialEq)]
pub struct MlpSpec {
    pub input: usize,
    pub hidden: Vec<usize>,
    pub output: usize,
    pub activation: Activation,
    /// When set, the output is `scale · tanh(·)` (a bounded actor).
    pub tanh_output_scale: Option<f32>,
    /// MC-dropout rate applied to the input of every hidden-to-hidden and
    /// hidden-to-output layer.
    pub dropout: f32,
    /// Also drop the network's input features.
    pub dropout_on_input: bool,
    /// LayerNorm after every hidden layer's activation (`Dense → activation
    /// → LayerNorm`, as ReBRAC's critics), with a learned gain and bias per
    /// hidden layer ([`super::norm`]); a hidden layer's dropout mask then
    /// applies to the normalised values.
    pub layer_norm: bool,
}

impl MlpSpec {
    /// Widths of every layer boundary, input first.
    pub fn widths(&self) -> Vec<usize> {
        let mut w = vec![self.input];
        w.extend(&self.hidden);
        w.push(self.output);
        w
    }

    /// Multiply-adds of one row's forward pass.
    pub fn macs_per_row(&self) -> usize {
        self.widths().windows(2).map(|w| w[0] * w[1]).sum()
    }
}

/// Whether a forward pass samples dropout masks.
pub enum Pass<'a> {
    /// No dropout (the mean pass).
    Mean,
    /// Fresh masks from the given generator (a stochastic pass).
    Stochastic(&'a mut MaskRng),
    /// The masks of `key` with rows counted from `row0` (a stochastic pass
    /// over rows `row0..` of a larger matrix makes that matrix's masks
    /// there, so a row's masks do not depend on the rows passed with it).
    Keyed { key: u64, row0: usize },
}

/// Which gradients a backward pass must produce ([`Mlp::vjp_for`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Needs {
    /// `∂L/∂parameters` only (a network being trained on fixed inputs).
    Params,
    /// `∂L/∂input` only (a network the gradient passes through).
    Input,
    Both,
}

/// Result of [`Mlp::vjp`].
#[derive(Debug, Clone)]
pub struct Vjp {
    /// The forward pass's outputs, `n × output`.
    pub out: Vec<f32>,
    /// `∂L/∂parameters`, layout of [`Mlp::params`].
    pub param_grads: Vec<Vec<f32>>,
    /// `∂L/∂input`, `n × input`.
    pub input_grad: Vec<f32>,
}

/// Adds `b` into `a` element by element (gradients of two losses).
pub fn add_grads(a: &mut [Vec<f32>], b: &[Vec<f32>]) {
    for (x, y) in a.iter_mut().zip(b) {
        for (u, v) in x.iter_mut().zip(y) {
            *u += v;
        }
    }
}
