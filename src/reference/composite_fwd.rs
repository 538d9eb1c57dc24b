//! Volume compositing of the two volumes (official `NerfNet.forward`), joined by Eq. 4:
//! `rgb = fg_rgb + bg_lambda · bg_rgb`, with `bg_lambda` the foreground transmittance.

use super::{HUGE_NUMBER, TINY_NUMBER};

/// Foreground compositing result.
#[derive(Clone, Debug)]
pub struct FgComposite {
    pub weights: Vec<f64>,
    pub rgb: [f64; 3],
    pub depth: f64,
    /// Transmittance after the last sample: `T[N-1]` of the inclusive cumprod.
    pub bg_lambda: f64,
}

/// `dists = |d|·[z₁-z₀, …, far - z_{N-1}]`, `alpha = 1 - exp(-σ·dist)`,
/// `T = cumprod(1 - alpha + TINY)`, `w = alpha·[1, T₀ … T_{N-2}]`.
pub fn fg(z: &[f64], far: f64, d_norm: f64, sigma: &[f64], rgb: &[[f64; 3]]) -> FgComposite {
    let n = z.len();
    let mut weights = Vec::with_capacity(n);
    let mut t_excl = 1.0;
    let mut out_rgb = [0.0; 3];
    let mut depth = 0.0;
    for i in 0..n {
        let next = if i + 1 < n { z[i + 1] } else { far };
        let dist = d_norm * (next - z[i]);
        let e = (-sigma[i] * dist).exp();
        let alpha = 1.0 - e;
        let w = alpha * t_excl;
        weights.push(w);
        for c in 0..3 {
            out_rgb[c] += w * rgb[i][c];
        }
        depth += w * z[i];
        t_excl *= e + TINY_NUMBER; // 1 − α + TINY as the kernel writes it (OFFICIAL_FACTOR)
    }
    FgComposite {
        weights,
        rgb: out_rgb,
        depth,
        bg_lambda: t_excl,
    }
}

/// Background compositing result, before the multiplication by `bg_lambda`.
#[derive(Clone, Debug)]
pub struct BgComposite {
    /// Weights in the official FLIPPED order: index 0 is 1/r = 1 (the sphere), the last 1/r = 0.
    pub weights_flipped: Vec<f64>,
    pub rgb: [f64; 3],
    pub depth: f64,
}

/// `z` ascending in 1/r (as sampled), `sigma`/`rgb` in the same order. The official code flips
/// everything to near→far, uses `dists` in 1/r units (not times |d|) with a last interval of
/// `HUGE_NUMBER`, and the exclusive `T = [1, cumprod(1 - alpha + TINY)[:N-1]]`.
pub fn bg(z: &[f64], sigma: &[f64], rgb: &[[f64; 3]]) -> BgComposite {
    let n = z.len();
    let mut weights_flipped = Vec::with_capacity(n);
    let mut t_excl = 1.0;
    let mut out_rgb = [0.0; 3];
    let mut depth = 0.0;
    for j in 0..n {
        let i = n - 1 - j; // flipped index
        let dist = if j + 1 < n {
            z[i] - z[i - 1]
        } else {
            HUGE_NUMBER
        };
        let e = (-sigma[i] * dist).exp();
        let alpha = 1.0 - e;
        let w = alpha * t_excl;
        weights_flipped.push(w);
        for c in 0..3 {
            out_rgb[c] += w * rgb[i][c];
        }
        depth += w * z[i];
        t_excl *= e + TINY_NUMBER; // 1 − α + TINY as the kernel writes it (OFFICIAL_FACTOR)
    }
    BgComposite {
        weights_flipped,
        rgb: out_rgb,
        depth,
    }
}

/// Optical depth `σ·δ` that is never NaN: 0 for empty or negative intervals (σ = ∞ included).
pub fn optical_depth(sigma: f64, dist: f64) -> f64 {
    if dist > 0.0 && sigma > 0.0 {
        sigma * dist
    } else {
        0.0
    }
}

/// Robust foreground compositing: `τ_i = σ_i·|d|·max(δz_i, 0)`, `α_i = 1 − exp(−τ_i)`,
/// `T_i = exp(−Σ_{j<i} τ_j)`, `w_i = α_i·T_i`, `bg_lambda = exp(−Σ τ)`: weights in [0, 1],
/// `Σ w + bg_lambda = 1`.
pub fn fg_robust(z: &[f64], far: f64, d_norm: f64, sigma: &[f64], rgb: &[[f64; 3]]) -> FgComposite {
    let n = z.len();
    let (mut weights, mut tau_sum, mut out_rgb, mut depth) =
        (Vec::with_capacity(n), 0.0f64, [0.0; 3], 0.0);
    for i in 0..n {
        let next = if i + 1 < n { z[i + 1] } else { far };
        let tau = optical_depth(sigma[i], d_norm * (next - z[i]));
        let w = -(-tau).exp_m1() * (-tau_sum).exp();
        weights.push(w);
        for c in 0..3 {
            out_rgb[c] += w * rgb[i][c];
        }
        depth += w * z[i];
        tau_sum += tau;
    }
    FgComposite {
        weights,
        rgb: out_rgb,
        depth,
        bg_lambda: (-tau_sum).exp(),
    }
}

/// Robust background compositing: as [`bg`] near → far in 1/r units, with exact exclusive
/// transmittance and the last (infinite) interval as its limit: α = 1 where σ > 0.
pub fn bg_robust(z: &[f64], sigma: &[f64], rgb: &[[f64; 3]]) -> BgComposite {
    let n = z.len();
    let (mut weights_flipped, mut tau_sum, mut out_rgb, mut depth) =
        (Vec::with_capacity(n), 0.0f64, [0.0; 3], 0.0);
    for j in 0..n {
        let i = n - 1 - j;
        let last = j + 1 == n;
        let tau = if last {
            0.0
        } else {
            optical_depth(sigma[i], z[i] - z[i - 1])
        };
        let alpha = if last {
            if sigma[i] > 0.0 {
                1.0
            } else {
                0.0
            }
        } else {
            -(-tau).exp_m1()
        };
        let w = alpha * (-tau_sum).exp();
        weights_flipped.push(w);
        for c in 0..3 {
            out_rgb[c] += w * rgb[i][c];
        }
        depth += w * z[i];
        tau_sum += tau;
    }
    BgComposite {
        weights_flipped,
        rgb: out_rgb,
        depth,
    }
}
