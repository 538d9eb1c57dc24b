//! The compositing backward twin (`composite_bwd.comp`): per volume and ray, the gradients of
//! the loss with respect to each sample's σ and the colour weights, official arithmetic and
//! robust (see [`crate::reference::backward`]'s module doc for the rule).

use super::{composite_fwd, HUGE_NUMBER, TINY_NUMBER};

/// Per-sample upstream gradients of one volume's compositing: `(w_i, ∂L/∂σ_i)`, so that the
/// colour head receives `g·w_i` and the density head `∂L/∂σ_i`. `g` is the (λ-scaled for bg)
/// gradient of the loss with respect to the composited colour; `b` (fg only) is the
/// background sum that λ multiplies.
pub struct CompositeGrad {
    pub w: Vec<f64>,
    pub d_sigma: Vec<f64>,
}

fn dot3(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Foreground compositing backward, official arithmetic (see the module docs).
pub fn fg_backward_official(
    z: &[f64],
    far: f64,
    d_norm: f64,
    sigma: &[f64],
    rgb: &[[f64; 3]],
    g: [f64; 3],
    b: [f64; 3],
) -> CompositeGrad {
    let n = z.len();
    let d_lambda = dot3(g, b);
    let mut t_excl = 1.0;
    let (mut alphas, mut texcl, mut dists) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..n {
        let next = if i + 1 < n { z[i + 1] } else { far };
        let dist = d_norm * (next - z[i]);
        let e = (-sigma[i] * dist).exp();
        let a = 1.0 - e;
        alphas.push(a);
        texcl.push(t_excl);
        dists.push(dist);
        t_excl *= e + TINY_NUMBER; // OFFICIAL_FACTOR, glsl/lib/sphere.glsl
    }
    let lambda = t_excl;
    let mut out = CompositeGrad {
        w: vec![0.0; n],
        d_sigma: vec![0.0; n],
    };
    let mut suffix = 0.0;
    for i in (0..n).rev() {
        let w = alphas[i] * texcl[i];
        let gc = dot3(g, rgb[i]);
        let d_alpha =
            gc * texcl[i] - (suffix + d_lambda * lambda) / ((1.0 + TINY_NUMBER) - alphas[i]);
        suffix += gc * w;
        out.w[i] = w;
        out.d_sigma[i] = d_alpha * dists[i] * (-sigma[i] * dists[i]).exp();
    }
    out
}

/// Background compositing backward, official arithmetic (flipped order, HUGE_NUMBER last
/// interval; its `1e10·0` gradient is taken as 0). Indexed like `z` (ascending 1/r).
pub fn bg_backward_official(
    z: &[f64],
    sigma: &[f64],
    rgb: &[[f64; 3]],
    gb: [f64; 3],
) -> CompositeGrad {
    let n = z.len();
    let (mut alphas, mut texcl, mut dists) = (Vec::new(), Vec::new(), Vec::new());
    let mut t_excl = 1.0;
    for j in 0..n {
        let i = n - 1 - j;
        let dist = if j + 1 < n {
            z[i] - z[i - 1]
        } else {
            HUGE_NUMBER
        };
        let e = (-sigma[i] * dist).exp();
        let a = 1.0 - e;
        alphas.push(a);
        texcl.push(t_excl);
        dists.push(dist);
        t_excl *= e + TINY_NUMBER; // OFFICIAL_FACTOR, glsl/lib/sphere.glsl
    }
    let mut out = CompositeGrad {
        w: vec![0.0; n],
        d_sigma: vec![0.0; n],
    };
    let mut suffix = 0.0;
    for j in (0..n).rev() {
        let i = n - 1 - j;
        let w = alphas[j] * texcl[j];
        let gc = dot3(gb, rgb[i]);
        let d_alpha = gc * texcl[j] - suffix / ((1.0 + TINY_NUMBER) - alphas[j]);
        suffix += gc * w;
        let d_sigma = d_alpha * dists[j] * (-sigma[i] * dists[j]).exp();
        out.w[i] = w;
        out.d_sigma[i] = if d_sigma.is_finite() { d_sigma } else { 0.0 };
    }
    out
}

/// Foreground compositing backward, robust arithmetic. With optical depths `τ_i`,
/// `T_i = exp(−Σ_{j<i} τ_j)`, `w_i = T_i − T_{i+1}`, `λ = T_N`:
/// `∂L/∂τ_i = (g·c_i)·T_{i+1} − Σ_{k>i} (g·c_k)·w_k − (g·B)·λ` — no division, finite for
/// every τ ∈ [0, ∞] — and `∂τ_i/∂σ_i = δ_i` where the interval is non-empty (0 elsewhere).
pub fn fg_backward_robust(
    z: &[f64],
    far: f64,
    d_norm: f64,
    sigma: &[f64],
    rgb: &[[f64; 3]],
    g: [f64; 3],
    b: [f64; 3],
) -> CompositeGrad {
    let n = z.len();
    let dist: Vec<f64> = (0..n)
        .map(|i| d_norm * (if i + 1 < n { z[i + 1] } else { far } - z[i]))
        .collect();
    let tau: Vec<f64> = (0..n)
        .map(|i| composite_fwd::optical_depth(sigma[i], dist[i]))
        .collect();
    robust_backward(&tau, &dist, None, rgb, g, dot3(g, b))
}

/// Background compositing backward, robust arithmetic, near → far; the last (infinite)
/// interval's α is a step in σ, so it passes no density gradient. Indexed like `z`.
pub fn bg_backward_robust(
    z: &[f64],
    sigma: &[f64],
    rgb: &[[f64; 3]],
    gb: [f64; 3],
) -> CompositeGrad {
    let n = z.len();
    // Near → far order j (i = n − 1 − j), as the forward pass composites.
    let dist: Vec<f64> = (0..n)
        .map(|j| {
            let i = n - 1 - j;
            if j + 1 < n {
                z[i] - z[i - 1]
            } else {
                0.0
            }
        })
        .collect();
    let tau: Vec<f64> = (0..n)
        .map(|j| composite_fwd::optical_depth(sigma[n - 1 - j], dist[j]))
        .collect();
    let last_alpha = if sigma[0] > 0.0 { 1.0 } else { 0.0 };
    let c: Vec<[f64; 3]> = (0..n).map(|j| rgb[n - 1 - j]).collect();
    let r = robust_backward(&tau, &dist, Some(last_alpha), &c, gb, 0.0);
    CompositeGrad {
        w: r.w.into_iter().rev().collect(),
        d_sigma: r.d_sigma.into_iter().rev().collect(),
    }
}

/// The shared robust rule over intervals in compositing order; `last_alpha` replaces the
/// last interval's α (bg), `d_lambda` is `g·B` (fg).
fn robust_backward(
    tau: &[f64],
    dist: &[f64],
    last_alpha: Option<f64>,
    c: &[[f64; 3]],
    g: [f64; 3],
    d_lambda: f64,
) -> CompositeGrad {
    let n = tau.len();
    let mut t = vec![1.0f64; n + 1];
    let mut s = 0.0f64;
    for i in 0..n {
        t[i] = (-s).exp();
        s += tau[i];
    }
    t[n] = (-s).exp();
    let mut out = CompositeGrad {
        w: vec![0.0; n],
        d_sigma: vec![0.0; n],
    };
    let mut suffix = d_lambda * t[n];
    for i in (0..n).rev() {
        let is_last = i + 1 == n;
        let alpha = match last_alpha {
            Some(a) if is_last => a,
            _ => -(-tau[i]).exp_m1(),
        };
        let w = alpha * t[i];
        let gc = dot3(g, c[i]);
        let d_tau = gc * t[i + 1] - suffix;
        suffix += gc * w;
        out.w[i] = w;
        let differentiable = !(last_alpha.is_some() && is_last) && dist[i] > 0.0;
        out.d_sigma[i] = if differentiable && tau[i].is_finite() {
            d_tau * dist[i]
        } else {
            0.0
        };
    }
    out
}
