//! The multi-layer perceptron: parameters as plain row-major buffers, and
//! the fast forward and backward passes (one multiply per layer through
//! [`super::matmul`], hand-written activation, dropout and backward steps,
//! masks drawn in the same order as the dfdx path so both agree to float
//! rounding).

use rand::{Rng, SeedableRng};

use super::backend::{backend, Backend};
use super::dfdx::tensors::DfdxParams;
use super::mask::PassMask;
use super::matmul::{gemm_into, gemm_then, Epilogue, Layout};
use super::norm;
use super::spec::{Activation, MlpSpec, Needs, Pass, Vjp};

/// How a stacked input repeats its distinct rows ([`Mlp::forward_repeated`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Repeat {
    /// Row `k·n + i` is row `i`: the whole matrix `t` times.
    Blocks,
    /// Row `i·t + k` is row `i`: each row `t` times in a row.
    Each,
}

/// A multi-layer perceptron with runtime widths.
#[derive(Clone, Debug)]
pub struct Mlp {
    pub(super) spec: MlpSpec,
    /// The parameters as dfdx tensors, built from the host copies on first
    /// use after each write (the fast path never needs them, so training on
    /// it pays no copies).
    pub(super) dfdx: DfdxParams,
    /// The parameters (`[out, in]` row-major): the fast path's, and the
    /// source of the dfdx tensors.
    pub(super) host_w: Vec<Vec<f32>>,
    pub(super) host_b: Vec<Vec<f32>>,
    /// LayerNorm gains and biases of the hidden layers, `[g₀, β₀, g₁, …]`
    /// (empty without `layer_norm`).
    pub(super) host_norm: Vec<Vec<f32>>,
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
            // Not one far longer: cut down to this length, it would be
            // grown back by zeroing when a long one is asked for next.
            .filter(|(_, b)| b.capacity() >= len && b.capacity() <= 2 * len + 1024)
            // Prefer one already that long: growing a truncated buffer
            // zeroes the new part (memset shows in a BEAR update's profile).
            .min_by_key(|(_, b)| (b.len() < len, b.capacity()))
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

/// Returns a buffer to this thread's pool. At most 32 are kept: a full
/// pool gives up its smallest for a larger one (small buffers from outside
/// the pool, ∂L/∂outputs for one, come in every step and would otherwise
/// crowd out the layers' buffers, which would then be allocated anew or
/// grown back by zeroing; the TD3+BC profile in results/bench/README.md
/// shows that cost).
fn give_buf(b: Vec<f32>) {
    if b.capacity() == 0 {
        return;
    }
    BUFFERS.with(|p| {
        let mut p = p.borrow_mut();
        if p.len() < 32 {
            p.push(b);
        } else if let Some((i, _)) = p.iter().enumerate().min_by_key(|(_, s)| s.capacity()).filter(|(_, s)| s.capacity() < b.capacity()) {
            p[i] = b;
        }
    });
}

/// A kept forward pass of the fast path.
#[derive(Debug, Default)]
struct KeptPass {
    /// Each layer's input after dropout.
    inputs: Vec<Vec<f32>>,
    masks: Vec<Option<Vec<f32>>>,
    /// Each layer's output after its activation (before LayerNorm), where
    /// a copy is needed: `None` where nothing changes it afterwards, so it
    /// is the next layer's input (or, for the last layer, `out`) as kept.
    outputs: Vec<Option<Vec<f32>>>,
    /// Each hidden layer's LayerNorm `x̂` and `1/√(var + ε)` (`layer_norm`).
    norms: Vec<(Vec<f32>, Vec<f32>)>,
    out: Vec<f32>,
}

impl Drop for KeptPass {
    fn drop(&mut self) {
        for b in self.inputs.drain(..).chain(self.outputs.drain(..).flatten()) {
            give_buf(b);
        }
        give_buf(std::mem::take(&mut self.out));
        for m in self.masks.drain(..).flatten() {
            give_buf(m);
        }
    }
}

impl KeptPass {
    /// Layer `i`'s output after its activation.
    fn output(&self, i: usize) -> &[f32] {
        match &self.outputs[i] {
            Some(y) => y,
            None => self.inputs.get(i + 1).unwrap_or(&self.out),
        }
    }
}

impl Mlp {
    /// A freshly initialised network (PyTorch's `nn.Linear` default:
    /// weights and biases uniform in ±1/√fan_in; LayerNorm gains 1 and
    /// biases 0, drawing nothing).
    pub fn new(spec: MlpSpec, seed: u64) -> Self {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let widths = spec.widths();
        let mut host_w = Vec::new();
        let mut host_b = Vec::new();
        for w in widths.windows(2) {
            let (fan_in, fan_out) = (w[0], w[1]);
            let bound = 1.0 / (fan_in as f32).sqrt();
            let wv: Vec<f32> = (0..fan_in * fan_out).map(|_| rng.gen_range(-bound..bound)).collect();
            let bv: Vec<f32> = (0..fan_out).map(|_| rng.gen_range(-bound..bound)).collect();
            host_w.push(wv);
            host_b.push(bv);
        }
        let host_norm = if spec.layer_norm { spec.hidden.iter().flat_map(|&h| [vec![1.0; h], vec![0.0; h]]).collect() } else { Vec::new() };
        Mlp { spec, dfdx: DfdxParams::default(), host_w, host_b, host_norm }
    }

    /// The network's shape.
    pub fn spec(&self) -> &MlpSpec {
        &self.spec
    }

    /// Number of weight layers.
    pub fn num_layers(&self) -> usize {
        self.host_w.len()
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

    /// The fast forward pass: one gemm per layer straight into the output
    /// buffer (bias and ReLU applied as each tile is stored, as in
    /// [`Mlp::fused_forward`]), dropout masks drawn in the same order as the
    /// dfdx path so both give the same numbers. The layer inputs, masks and
    /// outputs are kept for [`Mlp::fast_backward`]; an output is copied only
    /// where LayerNorm or the next layer's mask changes it afterwards, which
    /// is faster than copying every output for TD3+BC, IQL and ReBRAC
    /// (measured in results/bench/README.md).
    fn fast_forward(&self, input: &[f32], n: usize, pass: Pass<'_>) -> KeptPass {
        assert_eq!(input.len(), n * self.spec.input, "input is not n × input");
        self.kept_forward(input, n, pass)
    }

    /// Forward only: each layer's multiply adds the bias, applies ReLU and
    /// multiplies by the next layer's dropout mask as it stores each tile
    /// ([`super::matmul::Epilogue`]); a tanh network takes one more pass.
    fn fused_forward(&self, input: &[f32], n: usize, mut pass: Pass<'_>) -> Vec<f32> {
        let masks = PassMask::of(&mut pass, self.spec.dropout);
        let mut x = take_buf(input.len());
        x.copy_from_slice(input);
        if let (Some(pm), true) = (&masks, self.spec.dropout_on_input) {
            pm.apply(0, self.spec.input, &mut x);
        }
        self.fused_layers(x, n, 0, masks.as_ref())
    }

    /// Layers `first..` of [`Mlp::fused_forward`] on `x` (`n` rows, the
    /// input of layer `first` with its mask applied).
    fn fused_layers(&self, mut x: Vec<f32>, n: usize, first: usize, masks: Option<&PassMask>) -> Vec<f32> {
        let layers = self.host_w.len();
        for i in first..layers {
            let b = &self.host_b[i];
            let (out_w, in_w) = (b.len(), self.host_w[i].len() / b.len().max(1));
            let mut y = take_buf(n * out_w);
            let last = i + 1 == layers;
            let relu = !last && self.spec.activation == Activation::Relu;
            // LayerNorm sits between the activation and the next mask, so
            // the mask is fused only without it.
            let fused_mask = relu && !self.spec.layer_norm;
            let epilogue = Epilogue { bias: b, relu, mask: if fused_mask { masks.map(|pm| (pm, i + 1)) } else { None } };
            gemm_then(&mut y, &x, &self.host_w[i], (n, out_w, in_w), Layout::XWt, false, Some(epilogue));
            if last {
                if let Some(scale) = self.spec.tanh_output_scale {
                    y.iter_mut().for_each(|v| *v = v.tanh() * scale);
                }
            } else if !fused_mask {
                if !relu {
                    y.iter_mut().for_each(|v| *v = v.tanh());
                }
                if self.spec.layer_norm {
                    let (g, nb) = self.norm(i);
                    norm::forward(&mut y, out_w, g, nb);
                }
                if let Some(pm) = masks {
                    pm.apply(i + 1, out_w, &mut y);
                }
            }
            give_buf(std::mem::replace(&mut x, y));
        }
        // Hand out an exact-size copy so a caller never holds a big pooled buffer.
        let out = x.clone();
        give_buf(x);
        out
    }

    /// [`Mlp::forward`] of the `n·t` rows that repeat `input`'s `n` rows as
    /// `how` says (the `T` stochastic passes of MC dropout stacked into one
    /// matrix), with the same bits, but the first layer computed once per
    /// distinct row: no dropout precedes it, so its output differs between
    /// passes only by the mask on the next layer's input, which is applied
    /// to each stacked row from the masks of its own position. (Where the
    /// input itself has dropout, the network is tanh, it has one layer or
    /// the dfdx backend runs, the stacked matrix goes through
    /// [`Mlp::forward`].)
    pub fn forward_repeated(&self, input: &[f32], n: usize, t: usize, how: Repeat, mut pass: Pass<'_>) -> Vec<f32> {
        let width = self.spec.input;
        assert_eq!(input.len(), n * width, "input is not n × input");
        let plain = backend() != Backend::Fast
            || self.host_w.len() < 2
            || self.spec.activation != Activation::Relu
            || self.spec.dropout_on_input
            || self.spec.dropout <= 0.0
            || matches!(pass, Pass::Mean);
        if plain {
            let stacked = match how {
                Repeat::Blocks => (0..t).flat_map(|_| input.iter().copied()).collect(),
                Repeat::Each => super::rows::repeat_each(input, width, n, t),
            };
            return self.forward(&stacked, n * t, pass);
        }
        // not plain: a stochastic pass of a network with dropout
        let pm = PassMask::of(&mut pass, self.spec.dropout).expect("a stochastic pass with dropout has masks");
        let b0 = &self.host_b[0];
        let w0 = b0.len();
        let mut h = take_buf(n * w0);
        gemm_then(&mut h, input, &self.host_w[0], (n, w0, width), Layout::XWt, false, Some(Epilogue { bias: b0, relu: true, mask: None }));
        if self.spec.layer_norm {
            let (g, nb) = self.norm(0);
            norm::forward(&mut h, w0, g, nb);
        }
        let mut x = take_buf(n * t * w0);
        // mask · ReLU(first layer) (normalised with `layer_norm`), as the
        // fused forward pass stores it (kept: the value times 1/(1 − p);
        // dropped: 0), made in one pass over each stacked row.
        if n * w0 > 0 {
            match how {
                Repeat::Blocks => {
                    for (b, block) in x.chunks_exact_mut(n * w0).enumerate() {
                        pm.fill_times(1, w0, b * n, &h, block);
                    }
                }
                Repeat::Each => {
                    for (r, row) in x.chunks_exact_mut(w0).enumerate() {
                        pm.fill_times(1, w0, r, &h[(r / t) * w0..(r / t + 1) * w0], row);
                    }
                }
            }
        }
        give_buf(h);
        self.fused_layers(x, n * t, 1, Some(&pm))
    }
    /// How many outputs of a [`MaskRng`] one stochastic forward pass draws:
    /// one key when the network has dropout ([`super::mask`]), so that
    /// passes of two networks can run at once on generators split there.
    pub fn mask_draws(&self) -> u64 {
        u64::from(self.spec.dropout > 0.0)
    }

    /// Forward keeping every layer's input, mask and output for the backward pass.
    fn kept_forward(&self, input: &[f32], n: usize, mut pass: Pass<'_>) -> KeptPass {
        let p = self.spec.dropout;
        let layers = self.host_w.len();
        let mut trace = KeptPass::default();
        let masks = PassMask::of(&mut pass, p);
        let mut x = take_buf(input.len());
        x.copy_from_slice(input);
        for i in 0..layers {
            let (out_w, in_w) = (self.host_b[i].len(), self.host_w[i].len() / self.host_b[i].len().max(1));
            let drop_here = p > 0.0 && (i > 0 || self.spec.dropout_on_input);
            let mut mask = None;
            if drop_here {
                if let Some(pm) = &masks {
                    let mut m = take_buf(n * in_w);
                    pm.fill(i, in_w, 0, &mut m);
                    for (v, k) in x.iter_mut().zip(&m) {
                        *v *= k;
                    }
                    mask = Some(m);
                }
            }
            let mut y = take_buf(n * out_w);
            let last = i + 1 == layers;
            let relu = !last && self.spec.activation == Activation::Relu;
            // y (n × out) = x (n × in) · Wᵀ (W stored [out, in] row-major),
            // the bias and ReLU applied as each tile is stored.
            let epilogue = Epilogue { bias: &self.host_b[i], relu, mask: None };
            gemm_then(&mut y, &x, &self.host_w[i], (n, out_w, in_w), Layout::XWt, false, Some(epilogue));
            if !last && !relu {
                y.iter_mut().for_each(|v| *v = v.tanh());
            } else if last {
                if let Some(scale) = self.spec.tanh_output_scale {
                    y.iter_mut().for_each(|v| *v = v.tanh() * scale);
                }
            }
            trace.inputs.push(std::mem::take(&mut x));
            trace.masks.push(mask);
            // LayerNorm and the next layer's mask change y in place: then
            // the backward pass needs its own copy.
            let changed = !last && (self.spec.layer_norm || (p > 0.0 && masks.is_some()));
            trace.outputs.push(changed.then(|| {
                let mut kept = take_buf(y.len());
                kept.copy_from_slice(&y);
                kept
            }));
            if self.spec.layer_norm && i + 1 < layers {
                let (g, nb) = self.norm(i);
                trace.norms.push(norm::forward_kept(&mut y, out_w, g, nb));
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
        let mut grads = if needs == Needs::Input { Vec::new() } else { vec![Vec::new(); self.num_params()] };
        let mut g = dy;
        for i in (0..layers).rev() {
            let (out_w, in_w) = (self.host_b[i].len(), self.host_w[i].len() / self.host_b[i].len().max(1));
            let y = trace.output(i);
            if self.spec.layer_norm && i + 1 < layers {
                // ∂L/∂(activation) from ∂L/∂(normalised output).
                let (xhat, inv) = &trace.norms[i];
                if let Some((dg, db)) = norm::backward(&mut g, xhat, inv, self.norm(i).0, needs != Needs::Input) {
                    grads[2 * layers + 2 * i] = dg;
                    grads[2 * layers + 2 * i + 1] = db;
                }
            }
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
                gemm_into(&mut dw, &g, x, (out_w, in_w, n), Layout::GtX, false);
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
            gemm_into(&mut dx, &g, &self.host_w[i], (n, in_w, out_w), Layout::GW, false);
            if let Some(m) = &trace.masks[i] {
                dx.iter_mut().zip(m).for_each(|(d, k)| *d *= k);
            }
            give_buf(std::mem::replace(&mut g, dx));
        }
        (grads, g)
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
        self.input_gradient_dfdx(input, n)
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
                Vjp { out: trace.out.clone(), param_grads, input_grad }
            }
            Backend::Dfdx => self.vjp_dfdx(input, n, pass, dy_of),
        }
    }
}
