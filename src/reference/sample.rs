//! Where samples go along a ray: uniform foreground depths, uniform background inverse radii
//! (torch's float32 `linspace` table), and the official deterministic `sample_pdf`.

use super::TINY_NUMBER;

/// Foreground level-0 depths: `near + i·step`, `step = (far - near)/(n - 1)`.
pub fn fg_uniform(near: f64, far: f64, n: usize) -> Vec<f64> {
    let step = (far - near) / (n - 1) as f64;
    (0..n).map(|i| near + i as f64 * step).collect()
}

/// `torch.linspace(start, end, n)` in float32, bit for bit: the first half counts up from `start`
/// (`start + step·i`), the second half down from `end` with a fused multiply-add
/// (`fma(−step, n−1−i, end)`, one rounding; ATen's vectorised kernel). Verified against the oracle
/// tables for n = 16, 32, 64, 128. The official background depths and the deterministic `u` of
/// `sample_pdf` are these values.
pub fn torch_linspace_f32(start: f32, end: f32, n: usize) -> Vec<f32> {
    if n == 1 {
        return vec![start];
    }
    let step = (end - start) / (n - 1) as f32;
    let half = (n / 2) as i64;
    (0..n as i64)
        .map(|i| {
            if i < half {
                start + step * i as f32
            } else {
                (-step).mul_add((n as i64 - i - 1) as f32, end)
            }
        })
        .collect()
}

/// Midpoints `½(z[i] + z[i+1])`: the bins of level-1 importance sampling.
pub fn midpoints(z: &[f64]) -> Vec<f64> {
    z.windows(2).map(|w| 0.5 * (w[0] + w[1])).collect()
}

/// The official `sample_pdf(bins[M+1], weights[M], N)` for given `u` (deterministic: `u` =
/// `torch_linspace_f32(0, 1, N)`), including its quirks: `+1e-6` on every weight, the
/// `denom < 1e-6 → 1` guard, and the `+1e-6` on the bin width.
pub fn sample_pdf(bins: &[f64], weights: &[f64], u: &[f64]) -> Vec<f64> {
    let m = weights.len();
    assert_eq!(bins.len(), m + 1, "sample_pdf needs M+1 bins for M weights");
    let w: Vec<f64> = weights.iter().map(|w| w + TINY_NUMBER).collect();
    let total: f64 = w.iter().sum();
    let mut cdf = Vec::with_capacity(m + 1);
    cdf.push(0.0);
    let mut acc = 0.0;
    for wi in &w {
        acc += wi / total;
        cdf.push(acc);
    }
    u.iter()
        .map(|&u| {
            let above = cdf[..m].iter().filter(|&&c| u >= c).count();
            let below = above.saturating_sub(1);
            let mut denom = cdf[above] - cdf[below];
            if denom < TINY_NUMBER {
                denom = 1.0;
            }
            let t = (u - cdf[below]) / denom;
            bins[below] + t * (bins[above] - bins[below] + TINY_NUMBER)
        })
        .collect()
}

/// `sort(cat(a, b))` with NaN last, as `torch.sort` orders them.
pub fn sorted_union(a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut v: Vec<f64> = a.iter().chain(b).copied().collect();
    v.sort_by(|x, y| {
        x.partial_cmp(y)
            .unwrap_or_else(|| x.is_nan().cmp(&y.is_nan()))
    });
    v
}
