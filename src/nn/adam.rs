//! Adam (Kingma & Ba), as `torch.optim.Adam`, updating parameters in place.

use super::dfdx::tensors::GradientSet;
use super::mlp::Mlp;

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
        Adam { lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, t: 0, m: Vec::new(), v: Vec::new() }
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
        let lens: Vec<usize> = (0..net.num_params()).map(|i| net.param(i).len()).collect();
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
        AdamStep { beta1: self.beta1, beta2: self.beta2, eps: self.eps, bc2: 1.0 - self.beta2.powi(self.t), step: self.lr / bc1 }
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
