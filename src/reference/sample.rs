//! The twin of `sample_fg` / `sample_bg` (glsl/sample/sample.comp): where samples go along a
//! ray — uniform foreground depths, uniform background inverse radii (torch's float32
//! `linspace` table), the official deterministic `sample_pdf`, a level's resampling from the
//! previous level's weights and its per-ray importance counts.

use super::TINY_NUMBER;
use crate::output::LevelOutput;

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

/// Per-ray importance counts: of a level's `n` importance samples (u = linspace(0, 1, n)[i]),
/// a volume whose share of the ray's colour is `c` draws `(count, stride, offset)`: the
/// samples i = offset + j·stride, j < count. With w = ⌈adaptive·c⌉: all of them where w ≥ n
/// (or NaN), none where w = 0, else s the largest power of two with w·s ≤ n, offset (s − 1)/2
/// and every s-th from there (count between w and 2w). A subset of the exact render's
/// samples, not new ones: a volume whose w exceeds n/2 keeps them all (its render is the
/// exact one), and the others keep evenly spaced quantiles of the same pdf. (Drawing
/// linspace(0, 1, w) instead moves every sample of an opaque surface a little, and its colour
/// with them: on the official-trained built-in-scene model that put 93 % of a view's squared
/// error in 1 % of its pixels, the rays whose coarse opacity was 0.92–0.96.)
pub fn adaptive_draws(adaptive: f64, c: f64, n: usize) -> (usize, usize, usize) {
    let want = if c < 0.0 { 0.0 } else { (adaptive * c).ceil() };
    if !(want < n as f64) {
        return (n, 1, 0);
    }
    let w = want as usize;
    if w == 0 {
        return (0, 1, 0);
    }
    let mut stride = 1;
    while w * stride * 2 <= n {
        stride *= 2;
    }
    let offset = (stride - 1) / 2;
    (n.saturating_sub(offset).div_ceil(stride), stride, offset)
}

/// A level's depths after the previous level's: its importance samples drawn from `prev`'s
/// weights of ray `r` (fg and bg), merged with the previous depths. `draws`: per-ray importance
/// counts at this K (a subset of the exact render's u, the other slots repeating the first
/// previous depth); None: all `n_new` of them.
pub fn resample(
    prev: &LevelOutput,
    r: usize,
    fg_z: &[f64],
    bg_z: &[f64],
    n_new: usize,
    draws: Option<f64>,
    robust: bool,
) -> (Vec<f64>, Vec<f64>) {
    // The u of the drawn samples: every stride-th of the exact render's.
    let u = |c: f64| -> Vec<f64> {
        let (count, stride, offset) = match draws {
            Some(k) => adaptive_draws(k, c, n_new),
            None => (n_new, 1, 0),
        };
        torch_linspace_f32(0.0, 1.0, n_new)
            .into_iter()
            .skip(offset)
            .step_by(stride)
            .take(count)
            .map(f64::from)
            .collect()
    };
    let fw = &prev.fg_weights[r];
    let fg_share: f64 = fw.iter().sum();
    let uf = u(fg_share);
    let mut fs = sample_pdf(&midpoints(fg_z), &fw[1..fw.len() - 1], &uf);
    fs.resize(n_new, fg_z[0]);
    // Official quirk: the flipped bg weights are paired with ascending bins; robust mode
    // un-flips them first.
    let mut bw = prev.bg_weights[r].clone();
    let bg_share = prev.bg_lambda[r] * bw.iter().sum::<f64>();
    let ub = u(bg_share);
    if robust {
        bw.reverse();
    }
    let mut bs = sample_pdf(&midpoints(bg_z), &bw[1..bw.len() - 1], &ub);
    bs.resize(n_new, bg_z[0]);
    (sorted_union(fg_z, &fs), sorted_union(bg_z, &bs))
}

#[cfg(test)]
mod tests {
    use super::adaptive_draws;

    /// The drawn samples are a subset of the exact render's, between w and 2w of them, all of
    /// them where 2w > n, none where c = 0, spread over the whole of u.
    #[test]
    fn adaptive_draws_are_a_subset_of_w_to_2w_exact_samples() {
        for n in [1usize, 2, 5, 16, 32, 48, 128] {
            for k in [1.0, 8.0, 16.0, 32.0, 64.0] {
                for step in 0..=100 {
                    let c = step as f64 / 100.0;
                    let (count, stride, offset) = adaptive_draws(k, c, n);
                    let w = (k * c).ceil() as usize;
                    let last = offset + count.saturating_sub(1) * stride;
                    assert!(count == 0 || last < n, "n {n} K {k} c {c}: index {last}");
                    if w == 0 {
                        assert_eq!(count, 0, "n {n} K {k} c {c}");
                    } else if 2 * w > n {
                        assert_eq!((count, stride, offset), (n, 1, 0), "n {n} K {k} c {c}");
                    } else {
                        assert!(stride.is_power_of_two() && w * stride <= n && 2 * w * stride > n);
                        assert!((w..=2 * w).contains(&count), "n {n} K {k} c {c}: {count}");
                        // Evenly spread: the first and the last gap to the ends under a stride.
                        assert!(
                            offset < stride && n - 1 - last < stride,
                            "n {n} K {k} c {c}"
                        );
                    }
                }
            }
        }
        assert_eq!(adaptive_draws(32.0, f64::NAN, 32), (32, 1, 0));
        assert_eq!(adaptive_draws(32.0, 0.25, 32), (8, 4, 1)); // u index 1, 5, …, 29
    }
}
