//! BEAR's maximum mean discrepancy between the policy's and the behaviour
//! model's action samples, with its gradient.

/// MMD kernel of BEAR.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Kernel {
    /// `exp(−‖x − y‖₁ / (2σ))`
    Laplacian,
    /// `exp(−‖x − y‖₂² / (2σ))`
    Gaussian,
}

fn kernel_and_grad(x: &[f32], y: &[f32], kernel: Kernel, sigma: f64, grad: Option<&mut [f64]>) -> f64 {
    let dist: f64 = match kernel {
        Kernel::Laplacian => x.iter().zip(y).map(|(a, b)| (a - b).abs() as f64).sum(),
        Kernel::Gaussian => x.iter().zip(y).map(|(a, b)| ((a - b) as f64).powi(2)).sum(),
    };
    let k = (-dist / (2.0 * sigma)).exp();
    if let Some(g) = grad {
        for d in 0..x.len() {
            let diff = (x[d] - y[d]) as f64;
            let ddist = match kernel {
                Kernel::Laplacian => diff.signum() * (diff != 0.0) as i32 as f64,
                Kernel::Gaussian => 2.0 * diff,
            };
            g[d] += -k * ddist / (2.0 * sigma);
        }
    }
    k
}

/// BEAR's MMD between `x` (`kx × d`, the policy's samples) and `y`
/// (`ky × d`, the behaviour model's), `sqrt(K_xx + K_yy − 2K_xy + 1e-6)`
/// with means over all pairs; also returns `∂MMD/∂x`.
pub fn mmd(x: &[f32], y: &[f32], kx: usize, ky: usize, d: usize, kernel: Kernel, sigma: f64) -> (f64, Vec<f32>) {
    let mut gxx = vec![0f64; kx * d];
    let mut gxy = vec![0f64; kx * d];
    let mut kxx = 0.0;
    for j in 0..kx {
        for l in 0..kx {
            let (xj, xl) = (&x[j * d..(j + 1) * d], &x[l * d..(l + 1) * d]);
            // ∂k(x_j, x_l)/∂x_j; the pair (l, j) contributes the same again.
            kxx += kernel_and_grad(xj, xl, kernel, sigma, Some(&mut gxx[j * d..(j + 1) * d]));
        }
    }
    let mut kyy = 0.0;
    for j in 0..ky {
        for l in 0..ky {
            kyy += kernel_and_grad(&y[j * d..(j + 1) * d], &y[l * d..(l + 1) * d], kernel, sigma, None);
        }
    }
    let mut kxy = 0.0;
    for j in 0..kx {
        for l in 0..ky {
            kxy += kernel_and_grad(&x[j * d..(j + 1) * d], &y[l * d..(l + 1) * d], kernel, sigma, Some(&mut gxy[j * d..(j + 1) * d]));
        }
    }
    let (nxx, nyy, nxy) = ((kx * kx) as f64, (ky * ky) as f64, (kx * ky) as f64);
    let sq = kxx / nxx + kyy / nyy - 2.0 * kxy / nxy;
    let value = (sq + 1e-6).max(1e-12).sqrt();
    let grad = (0..kx * d).map(|e| ((2.0 * gxx[e] / nxx - 2.0 * gxy[e] / nxy) / (2.0 * value)) as f32).collect();
    (value, grad)
}
