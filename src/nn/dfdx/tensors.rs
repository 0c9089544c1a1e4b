//! dfdx's tensors as the network path uses them: a network's parameters on
//! dfdx's device, [`Graph`] values whose losses backpropagate on dfdx's
//! tape, their gradients, and dfdx's matmul rate (the benchmarks' ceiling).

use dfdx::prelude::*;

pub(crate) type Mat<T = NoneTape> = Tensor<(usize, usize), f32, Cpu, T>;
pub(crate) type Vect = Tensor<(usize,), f32, Cpu>;
pub(crate) type Grads = Gradients<f32, Cpu>;

/// A network's parameters as dfdx tensors: weights, biases and the
/// LayerNorm gains and biases (`[g₀, β₀, g₁, …]`, empty without LayerNorm).
#[derive(Clone, Debug)]
pub(crate) struct NetTensors {
    pub(crate) weights: Vec<Mat>,
    pub(crate) biases: Vec<Vect>,
    pub(crate) norms: Vec<Vect>,
}

/// A network's device and its parameters as dfdx tensors (built on first use).
#[derive(Clone, Debug, Default)]
pub struct DfdxParams {
    pub(crate) dev: Cpu,
    pub(crate) tensors: std::sync::OnceLock<NetTensors>,
}

impl DfdxParams {
    /// Forgets the tensors after the host parameters changed.
    pub(crate) fn invalidate(&mut self) {
        self.tensors = std::sync::OnceLock::new();
    }
}

/// A differentiable input handle: values flow through networks and record
/// their backward ops on one tape.
pub struct Graph {
    pub(crate) t: Mat<OwnedTape<f32, Cpu>>,
}

/// Gradients from one backward pass.
pub struct GradientSet {
    pub(crate) grads: Grads,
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
        Graph { t: self.t.with_empty_tape() }
    }

    /// Columns `[self | other]`.
    pub fn concat(self, other: Graph) -> Graph {
        Graph { t: (self.t, other.t).concat_along(Axis::<1>) }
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
        Graph { t: sq.mean::<(), _>().broadcast_like::<_, Axes2<0, 1>>(&(1usize, 1usize)) }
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
        Graph { t: x.mean::<(), _>().broadcast_like::<_, Axes2<0, 1>>(&(1usize, 1usize)) }
    }

    /// Multiplies by a constant.
    pub fn scale(self, k: f32) -> Graph {
        Graph { t: self.t * k }
    }

    /// Runs backward from a scalar graph value.
    pub fn backward(self) -> GradientSet {
        GradientSet { grads: self.t.sum::<(), _>().backward() }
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

/// Sum of two scalars (or equal-shaped values), merging their tapes.
impl std::ops::Add for Graph {
    type Output = Graph;

    fn add(self, other: Graph) -> Graph {
        Graph { t: self.t + other.t }
    }
}
