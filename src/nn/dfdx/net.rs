//! The network's passes on dfdx's tensor ops and tape: the reference the
//! fast path is tested against (`UADA_NN_BACKEND=dfdx`).

use dfdx::prelude::*;

use super::tensors::{GradientSet, Graph, Mat, NetTensors};
use crate::nn::mlp::Mlp;
use crate::nn::norm::LN_EPS;
use crate::nn::spec::{Activation, Pass, Vjp};

impl Mlp {
    pub(crate) fn forward_t<T: Tape<f32, Cpu> + Merge<NoneTape>>(&self, mut x: Mat<T>, mut pass: Pass<'_>) -> Mat<T> {
        let p = self.spec.dropout;
        let layers = self.host_w.len();
        let t = self.tensors();
        let masks = crate::nn::mask::PassMask::of(&mut pass, p);
        for (i, (w, b)) in t.weights.iter().zip(&t.biases).enumerate() {
            let drop_here = p > 0.0 && (i > 0 || self.spec.dropout_on_input);
            if drop_here {
                if let Some(pm) = &masks {
                    let (n, width) = *x.shape();
                    let mut m = vec![0.0f32; n * width];
                    pm.fill(i, width, 0, &mut m);
                    let mask = self.dfdx.dev.tensor_from_vec(m, (n, width));
                    x = x * mask;
                }
            }
            let n = x.shape().0;
            let out = w.shape().0;
            let y = x.matmul(w.retaped::<T>().permute::<(usize, usize), Axes2<1, 0>>());
            let y = y + b.retaped::<T>().broadcast_like::<_, Axis<0>>(&(n, out));
            x = if i + 1 < layers {
                let h = match self.spec.activation {
                    Activation::Relu => y.relu(),
                    Activation::Tanh => y.tanh(),
                };
                if self.spec.layer_norm {
                    let (g, nb) = (&t.norms[2 * i], &t.norms[2 * i + 1]);
                    h.normalize::<Axis<1>>(LN_EPS) * g.retaped::<T>().broadcast_like::<_, Axis<0>>(&(n, out))
                        + nb.retaped::<T>().broadcast_like::<_, Axis<0>>(&(n, out))
                } else {
                    h
                }
            } else if let Some(scale) = self.spec.tanh_output_scale {
                y.tanh() * scale
            } else {
                y
            };
        }
        x
    }

    /// [`Mlp::forward`] through dfdx's tensor ops (the reference path).
    pub fn forward_dfdx(&self, input: &[f32], n: usize, pass: Pass<'_>) -> Vec<f32> {
        debug_assert_eq!(input.len(), n * self.spec.input);
        let x = self.dfdx.dev.tensor_from_vec(input.to_vec(), (n, self.spec.input));
        self.forward_t(x, pass).as_vec()
    }

    /// Starts a differentiable computation from `n` rows of input.
    pub fn graph_input(&self, input: &[f32], n: usize, width: usize) -> Graph {
        let x = self.dfdx.dev.tensor_from_vec(input.to_vec(), (n, width));
        Graph { t: x.leaky_traced() }
    }

    /// Forward pass on a graph value (records backward ops).
    pub fn forward_graph(&self, x: Graph, pass: Pass<'_>) -> Graph {
        Graph { t: self.forward_t(x.t, pass) }
    }

    /// [`Mlp::vjp`] on dfdx's tape (the reference path).
    pub fn vjp_dfdx(&self, input: &[f32], n: usize, pass: Pass<'_>, dy_of: impl FnOnce(&[f32]) -> Vec<f32>) -> Vjp {
        debug_assert_eq!(input.len(), n * self.spec.input);
        let x = self.dfdx.dev.tensor_from_vec(input.to_vec(), (n, self.spec.input));
        let y = self.forward_t(x.leaky_trace(), pass);
        let out = y.as_vec();
        let dy = dy_of(&out);
        assert_eq!(dy.len(), out.len(), "∂L/∂outputs must match the outputs");
        let shape = *y.shape();
        let c = self.dfdx.dev.tensor_from_vec(dy, shape);
        let grads = (y * c).sum::<(), _>().backward();
        let param_grads = self.tensors().grads_of(&grads);
        Vjp { out, param_grads, input_grad: grads.get(&x).as_vec() }
    }

    /// The dfdx tensors of the current parameters.
    pub(crate) fn tensors(&self) -> &NetTensors {
        self.dfdx.tensors.get_or_init(|| {
            let dev = &self.dfdx.dev;
            let vect = |v: &Vec<f32>| dev.tensor_from_vec(v.clone(), (v.len(),));
            NetTensors {
                weights: self
                    .host_w
                    .iter()
                    .zip(&self.host_b)
                    .map(|(w, b)| dev.tensor_from_vec(w.clone(), (b.len(), w.len() / b.len().max(1))))
                    .collect(),
                biases: self.host_b.iter().map(vect).collect(),
                norms: self.host_norm.iter().map(vect).collect(),
            }
        })
    }

    /// Gradients of this network's parameters in `g`, same layout as [`Mlp::params`].
    pub fn param_grads(&self, g: &GradientSet) -> Vec<Vec<f32>> {
        self.tensors().grads_of(&g.grads)
    }

    /// [`Mlp::input_gradient`] on dfdx's tape (the reference path).
    pub(crate) fn input_gradient_dfdx(&self, input: &[f32], n: usize) -> (Vec<f32>, Vec<f32>) {
        let x = self.dfdx.dev.tensor_from_vec(input.to_vec(), (n, self.spec.input));
        let y = self.forward_t(x.leaky_trace(), Pass::Mean);
        let values = y.as_vec();
        let grads = y.sum::<(), _>().backward();
        (values, grads.get(&x).as_vec())
    }
}

impl NetTensors {
    /// The gradients of these tensors in `grads`, layout of [`Mlp::params`].
    fn grads_of(&self, grads: &super::tensors::Grads) -> Vec<Vec<f32>> {
        let mut out = Vec::with_capacity(2 * self.weights.len() + self.norms.len());
        for (w, b) in self.weights.iter().zip(&self.biases) {
            out.push(grads.get(w).as_vec());
            out.push(grads.get(b).as_vec());
        }
        out.extend(self.norms.iter().map(|t| grads.get(t).as_vec()));
        out
    }
}
