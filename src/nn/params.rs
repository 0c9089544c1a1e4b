//! A network's parameters as one list of tensors: reading and writing them
//! (Adam, Polyak averaging, the dfdx copies) and their checkpoint names.
//!
//! The list is `[W₀, b₀, W₁, b₁, …, W_L, b_L]`, then, for a network with
//! `layer_norm`, each hidden layer's LayerNorm gain and bias `[g₀, β₀, g₁,
//! β₁, …]`, so a network without LayerNorm has exactly the layout it always
//! had.

use crate::error::Result;

use super::mlp::Mlp;
use super::safetensors::Checkpoint;

impl Mlp {
    /// Number of parameter tensors (the layout of [`Mlp::params`]).
    pub fn num_params(&self) -> usize {
        2 * self.host_w.len() + self.host_norm.len()
    }

    /// Parameters flattened per tensor: `[w0, b0, w1, b1, …]`, then the
    /// LayerNorm gains and biases.
    pub fn params(&self) -> Vec<Vec<f32>> {
        (0..self.num_params()).map(|i| self.param(i).to_vec()).collect()
    }

    /// Replaces the parameters (same layout as [`Mlp::params`]).
    pub fn set_params(&mut self, params: &[Vec<f32>]) {
        self.update_params(|i, p| p.copy_from_slice(&params[i]));
    }

    /// `self ← τ·source + (1 − τ)·self` (polyak averaging of a target copy).
    pub fn polyak_from(&mut self, source: &Mlp, tau: f32) {
        self.update_params(|i, mine| {
            let src = source.param(i);
            for (a, &b) in mine.iter_mut().zip(src) {
                *a = tau * b + (1.0 - tau) * *a;
            }
        });
    }

    /// Parameter `i` in the layout of [`Mlp::params`] (`W₀, b₀, W₁, …`).
    pub(super) fn param(&self, i: usize) -> &[f32] {
        let linear = 2 * self.host_w.len();
        if i >= linear {
            &self.host_norm[i - linear]
        } else if i.is_multiple_of(2) {
            &self.host_w[i / 2]
        } else {
            &self.host_b[i / 2]
        }
    }

    /// LayerNorm gain and bias of hidden layer `layer` (a `layer_norm` network).
    pub(super) fn norm(&self, layer: usize) -> (&[f32], &[f32]) {
        (&self.host_norm[2 * layer], &self.host_norm[2 * layer + 1])
    }

    /// Edits every parameter in place (`f(i, values)`, layout of
    /// [`Mlp::params`]); the dfdx tensors are rebuilt when next needed.
    pub(super) fn update_params(&mut self, mut f: impl FnMut(usize, &mut [f32])) {
        for (i, (w, b)) in self.host_w.iter_mut().zip(self.host_b.iter_mut()).enumerate() {
            f(2 * i, w);
            f(2 * i + 1, b);
        }
        let linear = 2 * self.host_w.len();
        for (k, p) in self.host_norm.iter_mut().enumerate() {
            f(linear + k, p);
        }
        self.dfdx.invalidate();
    }

    /// Named tensors for a checkpoint: `{prefix}.layers.{i}.weight`
    /// (`[out, in]`) and `.bias`, and with LayerNorm
    /// `{prefix}.norms.{i}.weight` (the gain) and `.bias`, as PyTorch names
    /// `nn.Linear` and `nn.LayerNorm` parameters.
    pub fn named_tensors(&self, prefix: &str) -> Vec<(String, Vec<usize>, Vec<f32>)> {
        let mut out = Vec::new();
        for (i, (w, b)) in self.host_w.iter().zip(&self.host_b).enumerate() {
            let (o, inp) = (b.len(), w.len() / b.len().max(1));
            out.push((format!("{prefix}.layers.{i}.weight"), vec![o, inp], w.clone()));
            out.push((format!("{prefix}.layers.{i}.bias"), vec![o], b.clone()));
        }
        for (k, p) in self.host_norm.iter().enumerate() {
            let what = if k.is_multiple_of(2) { "weight" } else { "bias" };
            out.push((format!("{prefix}.norms.{}.{what}", k / 2), vec![p.len()], p.clone()));
        }
        out
    }

    /// Loads parameters named as by [`Mlp::named_tensors`] from a checkpoint.
    pub fn load_named(&mut self, prefix: &str, ckpt: &Checkpoint) -> Result<()> {
        let mut params = Vec::new();
        let widths = self.spec.widths();
        for i in 0..self.host_w.len() {
            let (o, inp) = (widths[i + 1], widths[i]);
            params.push(ckpt.tensor(&format!("{prefix}.layers.{i}.weight"), &[o, inp])?);
            params.push(ckpt.tensor(&format!("{prefix}.layers.{i}.bias"), &[o])?);
        }
        for k in 0..self.host_norm.len() {
            let what = if k.is_multiple_of(2) { "weight" } else { "bias" };
            params.push(ckpt.tensor(&format!("{prefix}.norms.{}.{what}", k / 2), &[widths[k / 2 + 1]])?);
        }
        self.set_params(&params);
        Ok(())
    }
}

impl Checkpoint {
    /// Adds every tensor of `net` under `prefix` (`prefix.layers.0.weight`, …).
    pub fn push_net(&mut self, prefix: &str, net: &Mlp) {
        self.extend(net.named_tensors(prefix));
    }
}
