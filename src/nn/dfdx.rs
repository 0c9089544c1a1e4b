//! The dfdx path: the same network through dfdx's tensor ops and tape (the
//! reference the fast path is tested against, `UADA_NN_BACKEND=dfdx`), and
//! [`Graph`] values whose losses backpropagate on dfdx's tape. This is the
//! only file that names dfdx: the rest of the crate sees [`Mlp`],
//! [`Graph`], [`GradientSet`] and plain `f32` slices.

use dfdx::prelude::*;

use super::{Activation, Mlp, Pass, Vjp};

type Mat<T = NoneTape> = Tensor<(usize, usize), f32, Cpu, T>;
type Vect = Tensor<(usize,), f32, Cpu>;
type Grads = Gradients<f32, Cpu>;

/// A network's device and its parameters as dfdx tensors (built on first use).
#[derive(Clone, Debug, Default)]
pub struct DfdxParams {
    pub(super) dev: Cpu,
    pub(super) tensors: std::sync::OnceLock<(Vec<Mat>, Vec<Vect>)>,
}

impl DfdxParams {
    /// Forgets the tensors after the host parameters changed.
    pub(super) fn invalidate(&mut self) {
        self.tensors = std::sync::OnceLock::new();
    }
}

/// A differentiable input handle: values flow through networks and record
/// their backward ops on one tape.
pub struct Graph {
    pub(super) t: Mat<OwnedTape<f32, Cpu>>,
}

/// Gradients from one backward pass.
pub struct GradientSet {
    pub(super) grads: Grads,
}

impl Mlp {
    pub(super) fn forward_t<T: Tape<f32, Cpu> + Merge<NoneTape>>(&self, mut x: Mat<T>, mut pass: Pass<'_>) -> Mat<T> {
        let p = self.spec.dropout;
        let layers = self.host_w.len();
        let (weights, biases) = self.tensors();
        let masks = super::mask::PassMask::of(&mut pass, p);
        for (i, (w, b)) in weights.iter().zip(biases).enumerate() {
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
                match self.spec.activation {
                    Activation::Relu => y.relu(),
                    Activation::Tanh => y.tanh(),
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
        Graph {
            t: self.forward_t(x.t, pass),
        }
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
        let mut param_grads = Vec::with_capacity(2 * self.host_w.len());
        let (weights, biases) = self.tensors();
        for (w, b) in weights.iter().zip(biases) {
            param_grads.push(grads.get(w).as_vec());
            param_grads.push(grads.get(b).as_vec());
        }
        Vjp {
            out,
            param_grads,
            input_grad: grads.get(&x).as_vec(),
        }
    }

    /// The dfdx tensors of the current parameters.
    pub(super) fn tensors(&self) -> &(Vec<Mat>, Vec<Vect>) {
        self.dfdx.tensors.get_or_init(|| {
            let ws = self.host_w.iter().zip(&self.host_b).map(|(w, b)| self.dfdx.dev.tensor_from_vec(w.clone(), (b.len(), w.len() / b.len().max(1)))).collect();
            let bs = self.host_b.iter().map(|b| self.dfdx.dev.tensor_from_vec(b.clone(), (b.len(),))).collect();
            (ws, bs)
        })
    }

    /// Gradients of this network's parameters in `g`, same layout as [`Mlp::params`].
    pub fn param_grads(&self, g: &GradientSet) -> Vec<Vec<f32>> {
        let mut out = Vec::new();
        let (weights, biases) = self.tensors();
        for (w, b) in weights.iter().zip(biases) {
            out.push(g.grads.get(w).as_vec());
            out.push(g.grads.get(b).as_vec());
        }
        out
    }

    /// [`Mlp::input_gradient`] on dfdx's tape (the reference path).
    pub(super) fn input_gradient_dfdx(&self, input: &[f32], n: usize) -> (Vec<f32>, Vec<f32>) {
        let x = self.dfdx.dev.tensor_from_vec(input.to_vec(), (n, self.spec.input));
        let y = self.forward_t(x.leaky_trace(), Pass::Mean);
        let values = y.as_vec();
        let grads = y.sum::<(), _>().backward();
        (values, grads.get(&x).as_vec())
    }
}

impl Graph {
    /// Values currently held.
    pub fn values(&self) -> Vec<f32> {
        self.t.as_vec()
    }

    /// Rows and columns.
    pub fn shape(&self) -> (usize, usize) {
        *self.t.shape()
    }

    /// A second handle to the same value whose later ops go on a new tape;
    /// combine the two branches again with [`Graph::add`].
    pub fn branch(&self) -> Graph {
        Graph {
            t: self.t.with_empty_tape(),
        }
    }

    /// Columns `[self | other]`.
    pub fn concat(self, other: Graph) -> Graph {
        Graph {
            t: (self.t, other.t).concat_along(Axis::<1>),
        }
    }

    /// Weighted mean of squared error against constant targets:
    /// `Σ_i w_i (x_i − y_i)² / n_elements` (plain MSE when `weights` is `None`).
    /// `weights` has one entry per row.
    pub fn weighted_mse(self, target: &[f32], weights: Option<&[f32]>) -> Graph {
        let (n, m) = self.shape();
        let dev = self.t.device().clone();
        let y = dev.tensor_from_vec(target.to_vec(), (n, m));
        let sq = (self.t - y).square();
        let sq = match weights {
            Some(w) => {
                let wv: Vec<f32> = (0..n * m).map(|k| w[k / m]).collect();
                sq * dev.tensor_from_vec(wv, (n, m))
            }
            None => sq,
        };
        Graph {
            t: sq.mean::<(), _>().broadcast_like::<_, Axes2<0, 1>>(&(1usize, 1usize)),
        }
    }

    /// `Σ_i w_i x_i / n_elements` with per-row weights (plain mean when `None`).
    pub fn weighted_mean(self, weights: Option<&[f32]>) -> Graph {
        let (n, m) = self.shape();
        let dev = self.t.device().clone();
        let x = match weights {
            Some(w) => {
                let wv: Vec<f32> = (0..n * m).map(|k| w[k / m]).collect();
                self.t * dev.tensor_from_vec(wv, (n, m))
            }
            None => self.t,
        };
        Graph {
            t: x.mean::<(), _>().broadcast_like::<_, Axes2<0, 1>>(&(1usize, 1usize)),
        }
    }

    /// Multiplies by a constant.
    pub fn scale(self, k: f32) -> Graph {
        Graph { t: self.t * k }
    }

    /// Sum of two scalars (or equal-shaped values), merging their tapes.
    pub fn add(self, other: Graph) -> Graph {
        Graph { t: self.t + other.t }
    }

    /// Runs backward from a scalar graph value.
    pub fn backward(self) -> GradientSet {
        GradientSet {
            grads: self.t.sum::<(), _>().backward(),
        }
    }
}

/// Achieved GFLOP/s of an `m×k · k×n` f32 matmul through dfdx's gemm on the
/// current rayon pool: the ceiling benchmarks compare the network paths to.
pub fn matmul_gflops(m: usize, k: usize, n: usize, reps: usize) -> f64 {
    let dev = Cpu::default();
    let a: Mat = dev.tensor_from_vec(vec![0.5f32; m * k], (m, k));
    let b: Mat = dev.tensor_from_vec(vec![0.25f32; k * n], (k, n));
    let _warm = a.clone().matmul(b.clone());
    let t0 = std::time::Instant::now();
    for _ in 0..reps.max(1) {
        let c = a.clone().matmul(b.clone());
        std::hint::black_box(&c);
    }
    let secs = t0.elapsed().as_secs_f64();
    2.0 * (m * k * n) as f64 * reps.max(1) as f64 / secs / 1e9
}
