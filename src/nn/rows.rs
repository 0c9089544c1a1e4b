//! Row-major block helpers: joining the columns of two blocks, repeating rows.

/// Row-wise `[a | b]` of two row-major blocks of `n` rows.
pub fn concat_rows(a: &[f32], da: usize, b: &[f32], db: usize, n: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(n * (da + db));
    for i in 0..n {
        out.extend_from_slice(&a[i * da..(i + 1) * da]);
        out.extend_from_slice(&b[i * db..(i + 1) * db]);
    }
    out
}

/// Each of `n` rows of width `d` repeated `k` times in place (`row0, row0, …, row1, …`).
pub fn repeat_each(x: &[f32], d: usize, n: usize, k: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(n * k * d);
    for i in 0..n {
        for _ in 0..k {
            out.extend_from_slice(&x[i * d..(i + 1) * d]);
        }
    }
    out
}
