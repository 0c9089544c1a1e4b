//! LayerNorm over each row of a hidden layer's activations, forward and
//! backward, for the fast path ([`super::Mlp`] with `layer_norm`).
//!
//! `out = (x − mean) / √(var + ε) · gain + bias` per row, with the biased
//! (population) variance, as `torch.nn.LayerNorm` and flax's `LayerNorm`
//! compute it. ε is flax's default, 1e-6, which ReBRAC's reference code
//! uses. Mean and variance are summed in f32 in two passes, as dfdx's
//! `normalize` (the reference path) does, so the two paths agree to float
//! rounding; each sum (and the backward pass's two row means) runs in
//! eight interleaved partial sums ([`lane_sum`]) rather than one running
//! total. One total is a chain of 256 dependent adds per row that no
//! compiler may reorder, and with it LayerNorm takes a large share of
//! ReBRAC's update (batch 1024, 3 × 256 LayerNorm critics) in a profile.

/// ε under the square root.
pub const LN_EPS: f32 = 1e-6;

/// `Σ_k f([rows[0][k], …])` over equally long rows, in eight partial sums
/// (lane `l` adds the elements `l, l + 8, …`) added pairwise, then the
/// elements past the last multiple of eight in order: independent chains
/// the compiler turns into vector adds.
#[inline]
// `c` and `k` index every row at once (`chunks[j][c]`, `rows[j][k]`), which
// no single iterator gives.
#[allow(clippy::needless_range_loop)]
fn lane_sum<const K: usize>(rows: [&[f32]; K], f: impl Fn([f32; K]) -> f32) -> f32 {
    let n = rows[0].len();
    let full = n - n % 8;
    let chunks: [&[[f32; 8]]; K] = rows.map(|r| r[..full].as_chunks::<8>().0);
    let mut acc = [0.0f32; 8];
    for c in 0..full / 8 {
        let blocks: [&[f32; 8]; K] = std::array::from_fn(|j| &chunks[j][c]);
        for (l, a) in acc.iter_mut().enumerate() {
            *a += f(std::array::from_fn(|j| blocks[j][l]));
        }
    }
    let mut s = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for k in full..n {
        s += f(std::array::from_fn(|j| rows[j][k]));
    }
    s
}

/// Mean and `1/√(var + ε)` of one row.
fn moments(row: &[f32]) -> (f32, f32) {
    let w = row.len() as f32;
    let mean = lane_sum([row], |[v]| v) / w;
    let var = lane_sum([row], |[v]| (v - mean) * (v - mean)) / w;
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
        let mean_g = lane_sum([row, gain], |[v, g]| v * g) / w;
        let mean_gx = lane_sum([row, gain, xh], |[v, g, x]| v * g * x) / w;
        for k in 0..width {
            row[k] = inv * (row[k] * gain[k] - mean_g - xh[k] * mean_gx);
        }
    }
    sums
}
