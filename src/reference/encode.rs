//! Positional encoding γ^L, the official `Embedder`: `[x, sin(2⁰x), cos(2⁰x), …,
//! sin(2^{L-1}x), cos(2^{L-1}x)]`, each block as wide as `x`.

/// Encodes `x` with `n_freqs` octaves; output width `x.len()·(1 + 2·n_freqs)`.
pub fn embed(x: &[f64], n_freqs: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(x.len() * (1 + 2 * n_freqs));
    out.extend_from_slice(x);
    for k in 0..n_freqs {
        let f = (1u64 << k) as f64;
        out.extend(x.iter().map(|v| (v * f).sin()));
        out.extend(x.iter().map(|v| (v * f).cos()));
    }
    out
}
