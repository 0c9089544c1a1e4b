//! LayerNorm over each row of a hidden layer's activations, forward and
//! backward, for the fast path ([`super::Mlp`] with `layer_norm`).
//!
//! `out = (x − mean) / √(var + ε) · gain + bias` per row, with the biased
//! (population) variance, as `torch.nn.LayerNorm` and flax's `LayerNorm`
//! compute it. ε is flax's default, 1e-6, which ReBRAC's reference code
//! uses. Mean and variance are summed in f32 in two passes, as dfdx's
//! `normalize` (the reference path) sums them, so the two paths agree to
//! float rounding.

/// ε under the square root.
pub const LN_EPS: f32 = 1e-6;

/// Mean and `1/√(var + ε)` of one row.
fn moments(row: &[f32]) -> (f32, f32) {
    let w = row.len() as f32;
    let mean = row.iter().sum::<f32>() / w;
    let var = row.iter().map(|&v| (v - mean) * (v - mean)).sum::<f32>() / w;
    (mean, 1.0 / (var + LN_EPS).sqrt())
}

/// Normalises every `width`-wide row of `y` in place.
pub fn forward(y: &mut [f32], width: usize, gain: &[f32], bias: &[f32]) {
    for row in y.chunks_exact_mut(width) {
        let (mean, inv) = moments(row);
        for ((v, &g), &b) in row.iter_mut().zip(gain).zip(bias) {
            *v = (*v - mean) * inv * g + b;
        }
    }
}

/// [`forward`] keeping what the backward pass needs: the normalised values
/// `x̂` (`rows × width`) and each row's `1/√(var + ε)`.
pub fn forward_kept(y: &mut [f32], width: usize, gain: &[f32], bias: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let rows = y.len() / width.max(1);
    let mut xhat = vec![0.0f32; y.len()];
    let mut inv_std = Vec::with_capacity(rows);
    for (row, xh) in y.chunks_exact_mut(width).zip(xhat.chunks_exact_mut(width)) {
        let (mean, inv) = moments(row);
        inv_std.push(inv);
        for (((v, x), &g), &b) in row.iter_mut().zip(xh.iter_mut()).zip(gain).zip(bias) {
            *x = (*v - mean) * inv;
            *v = *x * g + b;
        }
    }
    (xhat, inv_std)
}

/// Turns `g = ∂L/∂out` into `∂L/∂x` in place and returns `(∂L/∂gain,
/// ∂L/∂bias)` (both `None` when `params` is false):
/// `∂L/∂x = inv · (ĝ − mean ĝ − x̂ · mean(ĝ x̂))` with `ĝ = g · gain`.
pub fn backward(g: &mut [f32], xhat: &[f32], inv_std: &[f32], gain: &[f32], params: bool) -> Option<(Vec<f32>, Vec<f32>)> {
    let width = gain.len();
    let mut sums = params.then(|| (vec![0.0f32; width], vec![0.0f32; width]));
    let w = width as f32;
    for ((row, xh), &inv) in g.chunks_exact_mut(width).zip(xhat.chunks_exact(width)).zip(inv_std) {
        if let Some((dg, db)) = &mut sums {
            for k in 0..width {
                dg[k] += row[k] * xh[k];
                db[k] += row[k];
            }
        }
        let mut mean_g = 0.0f32;
        let mut mean_gx = 0.0f32;
        for k in 0..width {
            let gh = row[k] * gain[k];
            mean_g += gh;
            mean_gx += gh * xh[k];
        }
        mean_g /= w;
        mean_gx /= w;
        for k in 0..width {
            row[k] = inv * (row[k] * gain[k] - mean_g - xh[k] * mean_gx);
        }
    }
    sums
}
