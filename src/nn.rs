//! Networks on dfdx with widths chosen at run time.
//!
//! dfdx's `nn` layers fix their widths at compile time, but datasets come in
//! many observation/action sizes, so this module builds MLPs from runtime
//! shapes (`Tensor<(usize, usize), f32, Cpu>`) and dfdx's tape. It is the only
//! module that names dfdx types: the rest of the crate sees [`Mlp`],
//! [`Adam`], [`Graph`] and plain `f32` slices.
//!
//! Weights are stored as `[out, in]`, like `torch.nn.Linear`, so checkpoints
//! load in PyTorch unchanged. Dropout (MC dropout) multiplies by a mask drawn
//! from a fast counter-free generator ([`MaskRng`]) instead of dfdx's
//! per-element ChaCha draw; a mask keeps an element with probability `1 − p`
//! and scales kept elements by `1/(1 − p)`.

use std::collections::HashMap;
use std::path::Path;

use dfdx::prelude::*;
use rand::{Rng, SeedableRng};

use crate::error::{Error, Result};

type Mat<T = NoneTape> = Tensor<(usize, usize), f32, Cpu, T>;
type Vect = Tensor<(usize,), f32, Cpu>;
type Grads = Gradients<f32, Cpu>;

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

/// Fast generator for dropout masks and noise (xoshiro256++).
///
/// dfdx's own dropout draws one ChaCha number per element, which costs about
/// as much as the matmuls it guards; this draws 4 mask elements per `u64`.
#[derive(Debug, Clone)]
pub struct MaskRng {
    s: [u64; 4],
}

impl MaskRng {
    /// Seeds the generator (SplitMix64 expansion of `seed`).
    pub fn new(seed: u64) -> Self {
        let mut z = seed;
        let mut next = || {
            z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut x = z;
            x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            x ^ (x >> 31)
        };
        MaskRng {
            s: [next(), next(), next(), next()],
        }
    }

    /// The generator's whole state (for checkpoints).
    pub fn state(&self) -> [u64; 4] {
        self.s
    }

    /// A generator continuing from a saved [`MaskRng::state`].
    pub fn from_state(s: [u64; 4]) -> Self {
        MaskRng { s }
    }

    /// Next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = (s[0].wrapping_add(s[3])).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in [0, 1).
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }

    /// Uniform integer in `0..n` (n > 0).
    #[inline]
    pub fn below(&mut self, n: u64) -> u64 {
        ((self.next_u64() as u128 * n as u128) >> 64) as u64
    }

    /// Fills `out` with a dropout mask: 0 with probability `p`, else `1/(1−p)`.
    /// Advances the generator by `draws` outputs, as if they were drawn.
    pub fn discard(&mut self, draws: u64) {
        for _ in 0..draws {
            self.next_u64();
        }
    }

    pub fn fill_mask(&mut self, out: &mut [f32], p: f32) {
        let threshold = (p as f64 * 65536.0).round() as u32;
        let keep = 1.0 / (1.0 - p);
        let mut chunks = out.chunks_exact_mut(4);
        for c in &mut chunks {
            let r = self.next_u64();
            for (k, v) in c.iter_mut().enumerate() {
                let lane = ((r >> (16 * k)) & 0xFFFF) as u32;
                *v = if lane >= threshold { keep } else { 0.0 };
            }
        }
        let rest = chunks.into_remainder();
        if !rest.is_empty() {
            let r = self.next_u64();
            for (k, v) in rest.iter_mut().enumerate() {
                let lane = ((r >> (16 * k)) & 0xFFFF) as u32;
                *v = if lane >= threshold { keep } else { 0.0 };
            }
        }
    }
}

/// Whether a forward pass samples dropout masks.
pub enum Pass<'a> {
    /// No dropout (the mean pass).
    Mean,
    /// Fresh masks from the given generator (a stochastic pass).
    Stochastic(&'a mut MaskRng),
}

/// A multi-layer perceptron with runtime widths.
#[derive(Clone, Debug)]
pub struct Mlp {
    spec: MlpSpec,
    dev: Cpu,
    /// The parameters as dfdx tensors, built from the host copies on first
    /// use after each write (the fast path never needs them, so training on
    /// it pays no copies).
    tensors: std::sync::OnceLock<(Vec<Mat>, Vec<Vect>)>,
    /// The parameters (`[out, in]` row-major): the fast path's, and the
    /// source of the dfdx tensors.
    host_w: Vec<Vec<f32>>,
    host_b: Vec<Vec<f32>>,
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

thread_local! {
    static BUFFERS: std::cell::RefCell<Vec<Vec<f32>>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// A scratch buffer of `len` elements from this thread's pool. Its contents
/// are stale: callers overwrite every element before reading any.
fn take_buf(len: usize) -> Vec<f32> {
    let reused = BUFFERS.with(|p| {
        let mut p = p.borrow_mut();
        let best = p
            .iter()
            .enumerate()
            .filter(|(_, b)| b.capacity() >= len)
            .min_by_key(|(_, b)| b.capacity())
            .map(|(i, _)| i);
        best.map(|i| p.swap_remove(i))
    });
    match reused {
        Some(mut b) => {
            if b.len() >= len {
                b.truncate(len);
            } else {
                b.resize(len, 0.0);
            }
            b
        }
        None => vec![0.0; len],
    }
}

/// Returns a buffer to this thread's pool (at most 32 are kept).
fn give_buf(b: Vec<f32>) {
    if b.capacity() == 0 {
        return;
    }
    BUFFERS.with(|p| {
        let mut p = p.borrow_mut();
        if p.len() < 32 {
            p.push(b);
        }
    });
}

/// A kept forward pass of the fast path.
#[derive(Debug, Default)]
struct KeptPass {
    /// Each layer's input after dropout.
    inputs: Vec<Vec<f32>>,
    masks: Vec<Option<Vec<f32>>>,
    /// Each layer's output after its activation.
    outputs: Vec<Vec<f32>>,
    out: Vec<f32>,
}

impl Drop for KeptPass {
    fn drop(&mut self) {
        for b in self.inputs.drain(..).chain(self.outputs.drain(..)) {
            give_buf(b);
        }
        give_buf(std::mem::take(&mut self.out));
        for m in self.masks.drain(..).flatten() {
            give_buf(m);
        }
    }
}

/// Operand layouts of [`gemm_into`] (all buffers row-major).
#[derive(Clone, Copy)]
enum Layout {
    /// `dst (m × n) = a (m × k) · bᵀ`, `b` stored `n × k`.
    XWt,
    /// `dst (m × n) = aᵀ · b`, `a` stored `k × m`, `b` stored `k × n`.
    GtX,
    /// `dst (m × n) = a (m × k) · b (k × n)`.
    GW,
}

/// `dst (+)= a·b` in one of the layouts, on the current rayon pool.
#[allow(clippy::too_many_arguments)]
fn gemm_into(dst: &mut [f32], a: &[f32], b: &[f32], m: usize, n: usize, k: usize, layout: Layout, accumulate: bool) {
    assert_eq!(dst.len(), m * n);
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            dst.iter_mut().for_each(|v| *v = 0.0);
        }
        return;
    }
    // (col stride, row stride) of the left and right operands.
    let (lhs_cs, lhs_rs, rhs_cs, rhs_rs) = match layout {
        Layout::XWt => {
            assert!(a.len() >= m * k && b.len() >= n * k);
            (1, k as isize, k as isize, 1)
        }
        Layout::GtX => {
            assert!(a.len() >= k * m && b.len() >= k * n);
            (m as isize, 1, 1, n as isize)
        }
        Layout::GW => {
            assert!(a.len() >= m * k && b.len() >= k * n);
            (1, k as isize, 1, n as isize)
        }
    };
    let threads = if SERIAL_GEMM.with(|c| c.get()) { 1 } else { rayon::current_num_threads() };
    #[cfg(target_arch = "x86_64")]
    if crate::sgemm::available() {
        use crate::sgemm::{sgemm, Operand};
        // SAFETY: AVX-512 is present; the asserts above keep every element
        // the strides describe inside the buffers, and dst is a separate
        // m × n row-major buffer.
        unsafe {
            sgemm(
                m,
                n,
                k,
                dst.as_mut_ptr(),
                n,
                accumulate,
                Operand { ptr: a.as_ptr(), cs: lhs_cs, rs: lhs_rs },
                Operand { ptr: b.as_ptr(), cs: rhs_cs, rs: rhs_rs },
                threads,
            );
        }
        return;
    }
    let par = if threads > 1 && m * n * k >= 64 * 64 * 64 {
        gemm::Parallelism::Rayon(threads)
    } else {
        gemm::Parallelism::None
    };
    // SAFETY: the asserts above keep every index gemm forms inside the
    // buffers: dst is m × n row-major (cs 1, rs n); the operands' strides
    // describe row-major buffers of the checked sizes.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.as_ptr(),
            lhs_cs,
            lhs_rs,
            b.as_ptr(),
            rhs_cs,
            rhs_rs,
            1.0,
            1.0,
            false,
            false,
            false,
            par,
        );
    }
}

/// `rayon::join` whose two halves run on this thread's backend (a stolen
/// half would otherwise run on the pool thread's own).
/// Inside, each half's matrix multiplies run on one thread: the two halves
/// already keep both cores busy, and splitting their multiplies as well
/// only adds hand-offs.
pub fn join<A: Send, B: Send>(a: impl FnOnce() -> A + Send, b: impl FnOnce() -> B + Send) -> (A, B) {
    let be = backend();
    rayon::join(|| serially(be, a), || serially(be, b))
}

thread_local! {
    static SERIAL_GEMM: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs `f` on backend `be` with this thread's multiplies kept serial.
fn serially<R>(be: Backend, f: impl FnOnce() -> R) -> R {
    let prev = SERIAL_GEMM.with(|c| c.replace(true));
    let r = with_backend(be, f);
    SERIAL_GEMM.with(|c| c.set(prev));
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

/// A differentiable input handle: values flow through networks and record
/// their backward ops on one tape.
pub struct Graph {
    t: Mat<OwnedTape<f32, Cpu>>,
}

/// Gradients from one backward pass.
pub struct GradientSet {
    grads: Grads,
}

impl Mlp {
    /// A freshly initialised network (PyTorch's `nn.Linear` default:
    /// weights and biases uniform in ±1/√fan_in).
    pub fn new(spec: MlpSpec, seed: u64) -> Self {
        let dev = Cpu::default();
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let widths = spec.widths();
        let mut host_w = Vec::new();
        let mut host_b = Vec::new();
        for w in widths.windows(2) {
            let (fan_in, fan_out) = (w[0], w[1]);
            let bound = 1.0 / (fan_in as f32).sqrt();
            let wv: Vec<f32> = (0..fan_in * fan_out)
                .map(|_| rng.gen_range(-bound..bound))
                .collect();
            let bv: Vec<f32> = (0..fan_out).map(|_| rng.gen_range(-bound..bound)).collect();
            host_w.push(wv);
            host_b.push(bv);
        }
        Mlp {
            spec,
            dev,
            tensors: std::sync::OnceLock::new(),
            host_w,
            host_b,
        }
    }

    /// The network's shape.
    pub fn spec(&self) -> &MlpSpec {
        &self.spec
    }

    /// Number of weight layers.
    pub fn num_layers(&self) -> usize {
        self.host_w.len()
    }

    fn forward_t<T: Tape<f32, Cpu> + Merge<NoneTape>>(&self, mut x: Mat<T>, mut pass: Pass<'_>) -> Mat<T> {
        let p = self.spec.dropout;
        let layers = self.host_w.len();
        let (weights, biases) = self.tensors();
        for (i, (w, b)) in weights.iter().zip(biases).enumerate() {
            let drop_here = p > 0.0 && (i > 0 || self.spec.dropout_on_input);
            if drop_here {
                if let Pass::Stochastic(rng) = &mut pass {
                    let (n, width) = *x.shape();
                    let mut m = vec![0.0f32; n * width];
                    rng.fill_mask(&mut m, p);
                    let mask = self.dev.tensor_from_vec(m, (n, width));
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

    /// Forward pass over `n` rows of `input` (row-major, `n × input` values).
    pub fn forward(&self, input: &[f32], n: usize, pass: Pass<'_>) -> Vec<f32> {
        match backend() {
            Backend::Fast => {
                assert_eq!(input.len(), n * self.spec.input, "input is not n × input");
                self.fused_forward(input, n, pass)
            }
            Backend::Dfdx => self.forward_dfdx(input, n, pass),
        }
    }

    /// [`Mlp::forward`] through dfdx's tensor ops (the reference path).
    pub fn forward_dfdx(&self, input: &[f32], n: usize, pass: Pass<'_>) -> Vec<f32> {
        debug_assert_eq!(input.len(), n * self.spec.input);
        let x = self.dev.tensor_from_vec(input.to_vec(), (n, self.spec.input));
        self.forward_t(x, pass).as_vec()
    }

    /// The fast forward pass: one gemm per layer straight into the output
    /// buffer (bias preloaded), activations in place, dropout masks drawn in
    /// the same order as the dfdx path so both give the same numbers. With
    /// `keep`, the layer inputs, masks and outputs are kept for [`Mlp::fast_backward`].
    fn fast_forward(&self, input: &[f32], n: usize, pass: Pass<'_>) -> KeptPass {
        assert_eq!(input.len(), n * self.spec.input, "input is not n × input");
        self.kept_forward(input, n, pass)
    }

    /// Forward only: after each layer's gemm one pass adds the bias, applies
    /// the activation and multiplies by the next layer's dropout mask, drawn
    /// on the fly in the same order as [`MaskRng::fill_mask`] would draw it.
    fn fused_forward(&self, input: &[f32], n: usize, mut pass: Pass<'_>) -> Vec<f32> {
        let p = self.spec.dropout;
        let layers = self.host_w.len();
        let mut x = take_buf(input.len());
        x.copy_from_slice(input);
        if p > 0.0 && self.spec.dropout_on_input {
            if let Pass::Stochastic(rng) = &mut pass {
                let mut m = take_buf(x.len());
                rng.fill_mask(&mut m, p);
                x.iter_mut().zip(&m).for_each(|(v, k)| *v *= k);
                give_buf(m);
            }
        }
        for i in 0..layers {
            let b = &self.host_b[i];
            let (out_w, in_w) = (b.len(), self.host_w[i].len() / b.len().max(1));
            let mut y = take_buf(n * out_w);
            gemm_into(&mut y, &x, &self.host_w[i], n, out_w, in_w, Layout::XWt, false);
            let last = i + 1 == layers;
            if last {
                for row in y.chunks_exact_mut(out_w) {
                    for (v, &bk) in row.iter_mut().zip(b) {
                        let z = *v + bk;
                        *v = match self.spec.tanh_output_scale {
                            Some(scale) => z.tanh() * scale,
                            None => z,
                        };
                    }
                }
            } else {
                let act = self.spec.activation;
                let f = |z: f32| match act {
                    Activation::Relu => z.max(0.0),
                    Activation::Tanh => z.tanh(),
                };
                for row in y.chunks_exact_mut(out_w) {
                    for (v, &bk) in row.iter_mut().zip(b) {
                        *v = f(*v + bk);
                    }
                }
                // The next layer's input mask: the draws of `fill_mask`
                // over the whole `n × out` buffer, as `kept_forward` makes.
                if let (Pass::Stochastic(rng), true) = (&mut pass, p > 0.0) {
                    let mut m = take_buf(y.len());
                    rng.fill_mask(&mut m, p);
                    y.iter_mut().zip(&m).for_each(|(v, k)| *v *= k);
                    give_buf(m);
                }
            }
            give_buf(std::mem::replace(&mut x, y));
        }
        // Hand out an exact-size copy so a caller never holds a big pooled buffer.
        let out = x.clone();
        give_buf(x);
        out
    }

    /// How many outputs of a [`MaskRng`] one stochastic forward pass over
    /// `n` rows draws on the fast path (one [`MaskRng::fill_mask`] per
    /// dropped layer input, four elements per output), so that passes of
    /// two networks can run at once on generators split at that point.
    pub fn mask_draws(&self, n: usize) -> u64 {
        if self.spec.dropout <= 0.0 {
            return 0;
        }
        let widths = self.spec.widths();
        let first = usize::from(!self.spec.dropout_on_input);
        widths[first..widths.len() - 1].iter().map(|&w| (n * w).div_ceil(4) as u64).sum()
    }

    /// Forward keeping every layer's input, mask and output for the backward pass.
    fn kept_forward(&self, input: &[f32], n: usize, mut pass: Pass<'_>) -> KeptPass {
        let keep = true;
        let p = self.spec.dropout;
        let layers = self.host_w.len();
        let mut trace = KeptPass::default();
        let mut x = take_buf(input.len());
        x.copy_from_slice(input);
        for i in 0..layers {
            let (out_w, in_w) = (self.host_b[i].len(), self.host_w[i].len() / self.host_b[i].len().max(1));
            let drop_here = p > 0.0 && (i > 0 || self.spec.dropout_on_input);
            let mut mask = None;
            if drop_here {
                if let Pass::Stochastic(rng) = &mut pass {
                    let mut m = take_buf(n * in_w);
                    rng.fill_mask(&mut m, p);
                    for (v, k) in x.iter_mut().zip(&m) {
                        *v *= k;
                    }
                    mask = Some(m);
                }
            }
            let mut y = take_buf(n * out_w);
            for row in y.chunks_exact_mut(out_w) {
                row.copy_from_slice(&self.host_b[i]);
            }
            // y (n × out) += x (n × in) · Wᵀ, W stored [out, in] row-major.
            gemm_into(&mut y, &x, &self.host_w[i], n, out_w, in_w, Layout::XWt, true);
            if i + 1 < layers {
                match self.spec.activation {
                    Activation::Relu => y.iter_mut().for_each(|v| *v = v.max(0.0)),
                    Activation::Tanh => y.iter_mut().for_each(|v| *v = v.tanh()),
                }
            } else if let Some(scale) = self.spec.tanh_output_scale {
                y.iter_mut().for_each(|v| *v = v.tanh() * scale);
            }
            if keep {
                trace.inputs.push(std::mem::take(&mut x));
                trace.masks.push(mask);
                let mut kept = take_buf(y.len());
                kept.copy_from_slice(&y);
                trace.outputs.push(kept);
            }
            x = y;
        }
        trace.out = x;
        trace
    }

    /// Backpropagates `dy` (`n × output`) through a kept forward pass:
    /// `(∂L/∂params, ∂L/∂input)`.
    fn fast_backward(&self, trace: &KeptPass, dy: Vec<f32>, n: usize, needs: Needs) -> (Vec<Vec<f32>>, Vec<f32>) {
        let layers = self.host_w.len();
        let mut grads = if needs == Needs::Input { Vec::new() } else { vec![Vec::new(); 2 * layers] };
        let mut g = dy;
        for i in (0..layers).rev() {
            let (out_w, in_w) = (self.host_b[i].len(), self.host_w[i].len() / self.host_b[i].len().max(1));
            let y = &trace.outputs[i];
            // ∂L/∂z from ∂L/∂y through the activation.
            if i + 1 < layers {
                match self.spec.activation {
                    // A select, not a branch, so the loop vectorises.
                    Activation::Relu => g.iter_mut().zip(y).for_each(|(d, &v)| *d = if v > 0.0 { *d } else { 0.0 }),
                    Activation::Tanh => g.iter_mut().zip(y).for_each(|(d, &v)| *d *= 1.0 - v * v),
                }
            } else if let Some(scale) = self.spec.tanh_output_scale {
                g.iter_mut().zip(y).for_each(|(d, &v)| {
                    let t = v / scale;
                    *d *= scale * (1.0 - t * t);
                });
            }
            if needs != Needs::Input {
                let x = &trace.inputs[i];
                // ∂W (out × in) = gᵀ (out × n) · x (n × in); ∂b = column sums of g.
                let mut dw = vec![0.0f32; out_w * in_w];
                gemm_into(&mut dw, &g, x, out_w, in_w, n, Layout::GtX, false);
                let mut db = vec![0.0f32; out_w];
                for row in g.chunks_exact(out_w) {
                    for (acc, v) in db.iter_mut().zip(row) {
                        *acc += v;
                    }
                }
                grads[2 * i] = dw;
                grads[2 * i + 1] = db;
            }
            if i == 0 && needs == Needs::Params {
                // Nobody asked for ∂L/∂input: skip the first layer's `g · W`.
                give_buf(std::mem::take(&mut g));
                break;
            }
            // ∂x (n × in) = g (n × out) · W (out × in), then through the mask.
            let mut dx = take_buf(n * in_w);
            gemm_into(&mut dx, &g, &self.host_w[i], n, in_w, out_w, Layout::GW, false);
            if let Some(m) = &trace.masks[i] {
                dx.iter_mut().zip(m).for_each(|(d, k)| *d *= k);
            }
            give_buf(std::mem::replace(&mut g, dx));
        }
        (grads, g)
    }

    /// Starts a differentiable computation from `n` rows of input.
    pub fn graph_input(&self, input: &[f32], n: usize, width: usize) -> Graph {
        let x = self.dev.tensor_from_vec(input.to_vec(), (n, width));
        Graph { t: x.leaky_traced() }
    }

    /// Forward pass on a graph value (records backward ops).
    pub fn forward_graph(&self, x: Graph, pass: Pass<'_>) -> Graph {
        Graph {
            t: self.forward_t(x.t, pass),
        }
    }

    /// Outputs and ∂(Σ outputs)/∂input for each of `n` rows, under the mean pass.
    ///
    /// For a single-output network the gradient of row `i` is ∂y_i/∂x_i,
    /// since rows do not interact.
    pub fn input_gradient(&self, input: &[f32], n: usize) -> (Vec<f32>, Vec<f32>) {
        if backend() == Backend::Fast {
            let v = self.vjp_for(Needs::Input, input, n, Pass::Mean, |y| vec![1.0; y.len()]);
            return (v.out, v.input_grad);
        }
        let x = self.dev.tensor_from_vec(input.to_vec(), (n, self.spec.input));
        let y = self.forward_t(x.leaky_trace(), Pass::Mean);
        let values = y.as_vec();
        let grads = y.sum::<(), _>().backward();
        (values, grads.get(&x).as_vec())
    }

    /// Forward pass plus a vector–Jacobian product in one go.
    ///
    /// Runs the forward pass over `n` rows on a tape, hands the outputs to
    /// `dy_of`, which returns `∂L/∂outputs` (same layout), and backpropagates
    /// that: the result holds the outputs, `∂L/∂parameters` (layout of
    /// [`Mlp::params`]) and `∂L/∂input`. Losses that are plain functions of a
    /// network's outputs (CQL's log-sum-exp, MMD, tanh-Gaussian log-densities)
    /// are differentiated by hand this way, and chains of networks are joined
    /// through `∂L/∂input`. A stochastic pass uses the same masks forward and
    /// backward.
    pub fn vjp(&self, input: &[f32], n: usize, pass: Pass<'_>, dy_of: impl FnOnce(&[f32]) -> Vec<f32>) -> Vjp {
        self.vjp_for(Needs::Both, input, n, pass, dy_of)
    }

    /// [`Mlp::vjp`] computing only what `needs` names: on the fast path the
    /// other gradients are skipped (and left empty in the result); the
    /// values computed are the same either way.
    pub fn vjp_for(&self, needs: Needs, input: &[f32], n: usize, pass: Pass<'_>, dy_of: impl FnOnce(&[f32]) -> Vec<f32>) -> Vjp {
        match backend() {
            Backend::Fast => {
                let trace = self.fast_forward(input, n, pass);
                let dy = dy_of(&trace.out);
                assert_eq!(dy.len(), trace.out.len(), "∂L/∂outputs must match the outputs");
                let (param_grads, pooled_grad) = self.fast_backward(&trace, dy, n, needs);
                let input_grad = pooled_grad.clone();
                give_buf(pooled_grad);
                Vjp {
                    out: trace.out.clone(),
                    param_grads,
                    input_grad,
                }
            }
            Backend::Dfdx => self.vjp_dfdx(input, n, pass, dy_of),
        }
    }

    /// [`Mlp::vjp`] on dfdx's tape (the reference path).
    pub fn vjp_dfdx(&self, input: &[f32], n: usize, pass: Pass<'_>, dy_of: impl FnOnce(&[f32]) -> Vec<f32>) -> Vjp {
        debug_assert_eq!(input.len(), n * self.spec.input);
        let x = self.dev.tensor_from_vec(input.to_vec(), (n, self.spec.input));
        let y = self.forward_t(x.leaky_trace(), pass);
        let out = y.as_vec();
        let dy = dy_of(&out);
        assert_eq!(dy.len(), out.len(), "∂L/∂outputs must match the outputs");
        let shape = *y.shape();
        let c = self.dev.tensor_from_vec(dy, shape);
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

    /// Parameters flattened per tensor: `[w0, b0, w1, b1, …]`.
    pub fn params(&self) -> Vec<Vec<f32>> {
        let mut out = Vec::with_capacity(2 * self.host_w.len());
        for (w, b) in self.host_w.iter().zip(&self.host_b) {
            out.push(w.clone());
            out.push(b.clone());
        }
        out
    }

    /// Replaces the parameters (same layout as [`Mlp::params`]).
    pub fn set_params(&mut self, params: &[Vec<f32>]) {
        self.update_params(|i, p| p.copy_from_slice(&params[i]));
    }

    /// The dfdx tensors of the current parameters.
    fn tensors(&self) -> &(Vec<Mat>, Vec<Vect>) {
        self.tensors.get_or_init(|| {
            let ws = self.host_w.iter().zip(&self.host_b).map(|(w, b)| self.dev.tensor_from_vec(w.clone(), (b.len(), w.len() / b.len().max(1)))).collect();
            let bs = self.host_b.iter().map(|b| self.dev.tensor_from_vec(b.clone(), (b.len(),))).collect();
            (ws, bs)
        })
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
    fn param(&self, i: usize) -> &[f32] {
        if i % 2 == 0 {
            &self.host_w[i / 2]
        } else {
            &self.host_b[i / 2]
        }
    }

    /// Edits every parameter in place (`f(i, values)`, layout of
    /// [`Mlp::params`]); the dfdx tensors are rebuilt when next needed.
    fn update_params(&mut self, mut f: impl FnMut(usize, &mut [f32])) {
        for (i, (w, b)) in self.host_w.iter_mut().zip(self.host_b.iter_mut()).enumerate() {
            f(2 * i, w);
            f(2 * i + 1, b);
        }
        self.tensors = std::sync::OnceLock::new();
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

    /// Named tensors for a checkpoint: `{prefix}.layers.{i}.weight` (`[out, in]`) and `.bias`.
    pub fn named_tensors(&self, prefix: &str) -> Vec<(String, Vec<usize>, Vec<f32>)> {
        let mut out = Vec::new();
        for (i, (w, b)) in self.host_w.iter().zip(&self.host_b).enumerate() {
            let (o, inp) = (b.len(), w.len() / b.len().max(1));
            out.push((format!("{prefix}.layers.{i}.weight"), vec![o, inp], w.clone()));
            out.push((format!("{prefix}.layers.{i}.bias"), vec![o], b.clone()));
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
        self.set_params(&params);
        Ok(())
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

/// Adam (Kingma & Ba) over one network's parameters, as `torch.optim.Adam`.
#[derive(Debug, Clone)]
pub struct Adam {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    t: i32,
    m: Vec<Vec<f32>>,
    v: Vec<Vec<f32>>,
}

impl Adam {
    /// Adam with PyTorch's defaults and learning rate `lr`.
    pub fn new(lr: f32) -> Self {
        Adam {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            t: 0,
            m: Vec::new(),
            v: Vec::new(),
        }
    }

    /// Steps taken so far.
    pub fn steps(&self) -> i32 {
        self.t
    }

    /// The moment estimates `(m, v)` per parameter tensor (empty before the first step).
    pub fn moments(&self) -> (&[Vec<f32>], &[Vec<f32>]) {
        (&self.m, &self.v)
    }

    /// Restores a saved state: step count and moment estimates.
    pub fn restore(&mut self, t: i32, m: Vec<Vec<f32>>, v: Vec<Vec<f32>>) {
        self.t = t;
        self.m = m;
        self.v = v;
    }

    /// One update of `net` from the gradients of its parameters in `g`.
    pub fn step(&mut self, net: &mut Mlp, g: &GradientSet) {
        let grads = net.param_grads(g);
        self.step_grads(net, &grads);
    }

    /// One update of `net` from explicit gradients (layout of [`Mlp::params`]).
    pub fn step_grads(&mut self, net: &mut Mlp, grads: &[Vec<f32>]) {
        let lens: Vec<usize> = (0..2 * net.num_layers()).map(|i| net.param(i).len()).collect();
        let k = self.begin_step(&lens);
        let (m, v) = (&mut self.m, &mut self.v);
        net.update_params(|i, p| k.apply(p, &grads[i], &mut m[i], &mut v[i]));
    }

    /// One update of free parameters (e.g. a log-temperature) from their gradients.
    pub fn step_slices(&mut self, params: &mut [Vec<f32>], grads: &[Vec<f32>]) {
        let lens: Vec<usize> = params.iter().map(Vec::len).collect();
        let k = self.begin_step(&lens);
        for (i, p) in params.iter_mut().enumerate() {
            k.apply(p, &grads[i], &mut self.m[i], &mut self.v[i]);
        }
    }

    /// Allocates the moments on the first step, advances `t` and returns
    /// the step's constants.
    fn begin_step(&mut self, lens: &[usize]) -> AdamStep {
        if self.m.is_empty() {
            self.m = lens.iter().map(|&l| vec![0.0; l]).collect();
            self.v = lens.iter().map(|&l| vec![0.0; l]).collect();
        }
        self.t += 1;
        let bc1 = 1.0 - self.beta1.powi(self.t);
        AdamStep {
            beta1: self.beta1,
            beta2: self.beta2,
            eps: self.eps,
            bc2: 1.0 - self.beta2.powi(self.t),
            step: self.lr / bc1,
        }
    }
}

/// The constants of one Adam step.
#[derive(Clone, Copy)]
struct AdamStep {
    beta1: f32,
    beta2: f32,
    eps: f32,
    bc2: f32,
    step: f32,
}

impl AdamStep {
    /// One parameter tensor (iterators, so the loop vectorises).
    fn apply(self, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
        for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
            *m = self.beta1 * *m + (1.0 - self.beta1) * g;
            *v = self.beta2 * *v + (1.0 - self.beta2) * g * g;
            let denom = (*v / self.bc2).sqrt() + self.eps;
            *p -= self.step * *m / denom;
        }
    }
}

/// A safetensors checkpoint being written or read.
#[derive(Debug, Default)]
pub struct Checkpoint {
    tensors: Vec<(String, Vec<usize>, Vec<f32>)>,
    /// String metadata (`__metadata__`).
    pub metadata: HashMap<String, String>,
    path: std::path::PathBuf,
}

impl Checkpoint {
    /// An empty checkpoint to fill.
    pub fn new() -> Self {
        Checkpoint::default()
    }

    /// Adds a tensor.
    pub fn push(&mut self, name: impl Into<String>, shape: Vec<usize>, data: Vec<f32>) {
        self.tensors.push((name.into(), shape, data));
    }

    /// Adds every tensor of `net` under `prefix`.
    pub fn push_net(&mut self, prefix: &str, net: &Mlp) {
        self.tensors.extend(net.named_tensors(prefix));
    }

    /// Writes the file atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        let bytes = self.to_bytes(path)?;
        crate::io::write_atomic(path, &bytes)
    }

    /// The safetensors bytes; `path` names the destination in errors.
    pub fn to_bytes(&self, path: &Path) -> Result<Vec<u8>> {
        let bytes_of = |v: &[f32]| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
        let raw: Vec<(String, Vec<usize>, Vec<u8>)> = self
            .tensors
            .iter()
            .map(|(n, s, d)| (n.clone(), s.clone(), bytes_of(d)))
            .collect();
        let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = raw
            .iter()
            .map(|(n, s, d)| {
                (
                    n.clone(),
                    safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), d)
                        .expect("shape matches data"),
                )
            })
            .collect();
        safetensors::serialize(views, &Some(self.metadata.clone())).map_err(|e| Error::Checkpoint {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
    }

    /// Reads a checkpoint file.
    pub fn load(path: &Path) -> Result<Checkpoint> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Self::from_bytes(&bytes, path)
    }

    /// Parses safetensors bytes; `path` names their origin in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Checkpoint> {
        let err = |m: String| Error::Checkpoint {
            path: path.to_path_buf(),
            message: m,
        };
        let st = safetensors::SafeTensors::deserialize(&bytes)
            .map_err(|e| err(format!("not a safetensors file: {e}")))?;
        let (_, header) = safetensors::SafeTensors::read_metadata(&bytes)
            .map_err(|e| err(format!("not a safetensors file: {e}")))?;
        let metadata = header.metadata().clone().unwrap_or_default();
        let mut tensors = Vec::new();
        for (name, view) in st.tensors() {
            if view.dtype() != safetensors::Dtype::F32 {
                return Err(err(format!("tensor `{name}` is {:?}; expected F32", view.dtype())));
            }
            let data: Vec<f32> = view
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            tensors.push((name, view.shape().to_vec(), data));
        }
        Ok(Checkpoint {
            tensors,
            metadata,
            path: path.to_path_buf(),
        })
    }

    /// A tensor's data, checking its shape.
    pub fn tensor(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>> {
        let (_, s, d) = self
            .tensors
            .iter()
            .find(|(n, _, _)| n == name)
            .ok_or_else(|| Error::Checkpoint {
                path: self.path.clone(),
                message: format!("tensor `{name}` missing"),
            })?;
        if s != shape {
            return Err(Error::Checkpoint {
                path: self.path.clone(),
                message: format!("tensor `{name}` has shape {s:?}; expected {shape:?}"),
            });
        }
        Ok(d.clone())
    }

    /// Names of every tensor, in file order.
    pub fn names(&self) -> Vec<&str> {
        self.tensors.iter().map(|(n, _, _)| n.as_str()).collect()
    }

    /// A tensor's data, whatever its shape.
    pub fn tensor_any(&self, name: &str) -> Result<Vec<f32>> {
        self.tensors
            .iter()
            .find(|(n, _, _)| n == name)
            .map(|(_, _, d)| d.clone())
            .ok_or_else(|| Error::Checkpoint {
                path: self.path.clone(),
                message: format!("tensor `{name}` missing"),
            })
    }

    /// A metadata value.
    pub fn meta(&self, key: &str) -> Result<&str> {
        self.metadata
            .get(key)
            .map(String::as_str)
            .ok_or_else(|| Error::Checkpoint {
                path: self.path.clone(),
                message: format!("metadata key `{key}` missing"),
            })
    }

    /// A parsed metadata value.
    pub fn meta_parse<T: std::str::FromStr>(&self, key: &str) -> Result<T> {
        let v = self.meta(key)?;
        v.parse().map_err(|_| Error::Checkpoint {
            path: self.path.clone(),
            message: format!("metadata key `{key}` = {v:?} is not valid"),
        })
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
