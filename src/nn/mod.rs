//! Networks with widths chosen at run time, their backward passes, and
//! what training them needs.
//!
//! dfdx's `nn` layers fix their widths at compile time, but datasets come in
//! many observation/action sizes, so this module builds MLPs from runtime
//! shapes (`Tensor<(usize, usize), f32, Cpu>`) and dfdx's tape. It is the only
//! module that names dfdx types: the rest of the crate sees [`Mlp`],
//! [`Adam`], [`Graph`] and plain `f32` slices.
//!
//! Weights are stored as `[out, in]`, like `torch.nn.Linear`, so checkpoints
//! load in PyTorch unchanged. Dropout (MC dropout) multiplies by a mask
//! hashed from a per-pass key and each element's position ([`mask`])
//! instead of dfdx's per-element ChaCha draw, so the AVX-512 kernel can
//! apply it as it stores each tile; a mask keeps an element with
//! probability `1 − p` and scales kept elements by `1/(1 − p)`.
//!
//! Files: [`mlp`] (the network and its fast forward and backward passes),
//! [`dfdx`] (dfdx's tensor ops and tape for the same network, the
//! reference path, and [`Graph`] losses; the only file that names dfdx),
//! [`matmul`] (the one multiply every layer calls, dispatched to
//! [`sgemm`] or the `gemm` crate), [`sgemm`] (the AVX-512 kernel, its
//! fused bias/ReLU/dropout epilogue and its start-up tuning), [`mask`]
//! (MC-dropout masks), [`rng`] (the generator of noise and mask keys), [`adam`] and [`safetensors`] (checkpoints
//! named as PyTorch names them).

pub mod adam;
pub mod dfdx;
pub mod mask;
pub mod matmul;
pub mod mlp;
pub mod rng;
pub mod safetensors;
#[cfg(target_arch = "x86_64")]
pub mod sgemm;

pub use adam::Adam;
pub use dfdx::{matmul_gflops, GradientSet, Graph};
pub use matmul::{join, serial};
pub use mlp::Mlp;
pub use rng::{split_key, MaskRng};
pub use safetensors::Checkpoint;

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

/// Which implementation the network passes use.
///
/// `Fast` (the default) runs each layer as one `gemm` call on host copies of
/// the parameters with hand-written activation, dropout and backward steps;
/// `Dfdx` runs dfdx's tensor ops and tape. Both draw the same dropout masks
/// and agree to float rounding (tested). Set `UADA_NN_BACKEND=dfdx` for a
/// whole process, or [`with_backend`] for one thread.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    Fast,
    Dfdx,
}

thread_local! {
    static THREAD_BACKEND: std::cell::Cell<Option<Backend>> = const { std::cell::Cell::new(None) };
}

fn process_backend() -> Backend {
    static B: std::sync::OnceLock<Backend> = std::sync::OnceLock::new();
    *B.get_or_init(|| match std::env::var("UADA_NN_BACKEND").as_deref() {
        Ok("dfdx") => Backend::Dfdx,
        _ => Backend::Fast,
    })
}

/// The backend in force on this thread.
pub fn backend() -> Backend {
    THREAD_BACKEND.with(|b| b.get()).unwrap_or_else(process_backend)
}

/// Sets (or with `None` clears) this thread's backend; for rayon pools'
/// start handlers, so a whole pool runs one backend.
pub fn set_thread_backend(b: Option<Backend>) {
    THREAD_BACKEND.with(|c| c.set(b));
}

/// Runs `f` with `b` as this thread's backend (work `f` sends to other
/// threads keeps the process backend).
pub fn with_backend<R>(b: Backend, f: impl FnOnce() -> R) -> R {
    let prev = THREAD_BACKEND.with(|c| c.replace(Some(b)));
    let r = f();
    THREAD_BACKEND.with(|c| c.set(prev));
    r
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

/// Row-wise `[a | b]` of two row-major blocks of `n` rows.
pub fn concat_rows(a: &[f32], da: usize, b: &[f32], db: usize, n: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(n * (da + db));
    for i in 0..n {
        out.extend_from_slice(&a[i * da..(i + 1) * da]);
        out.extend_from_slice(&b[i * db..(i + 1) * db]);
    }
    out
}
