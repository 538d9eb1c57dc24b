//! The twin of `mlp_fwd_*` (glsl/mlp/mlp_fwd.comp): the positional encoding γ^L (the official
//! `Embedder`: `[x, sin(2⁰x), cos(2⁰x), …, sin(2^{L-1}x), cos(2^{L-1}x)]`, each block as wide
//! as `x`) and the official `MLPNet.forward` for one sample: ReLU base layers with the encoded
//! position concatenated in front before the layer after each skip, `σ = |sigma_layer(h)|`,
//! `r = remap(h)` (256 wide, no activation), `rgb = sigmoid(rgb2(ReLU(rgb0([r, dir_embed]))))`.

use crate::model::{Linear, MlpNet, ModelConfig};

/// Storage precision of the MLP's inputs, weights and hidden activations; accumulation is
/// always wide. `F64` is the readable spec; `F16` is the twin of the cooperative-matrix path
/// (glsl/mlp/mlp_fwd_coopmat.comp): fp16 weights and encodings, each hidden layer's output
/// clamped to ±65504 and stored as fp16, biases and the σ/rgb heads in full precision.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Storage {
    #[default]
    F64,
    F16,
}

impl Storage {
    /// A value as this storage holds it.
    pub fn store(self, x: f64) -> f64 {
        match self {
            Storage::F64 => x,
            Storage::F16 => half::f16::from_f64(x.clamp(-65504.0, 65504.0)).to_f64(),
        }
    }
}

/// One layer; with `store_out`, the output is rounded to the storage (a hidden activation).
fn dense_s(layer: &Linear, x: &[f64], relu: bool, st: Storage, store_out: bool) -> Vec<f64> {
    assert_eq!(x.len(), layer.n_in, "layer input width");
    (0..layer.n_out)
        .map(|o| {
            let row = &layer.weight[o * layer.n_in..(o + 1) * layer.n_in];
            let y = layer.bias[o] as f64
                + row
                    .iter()
                    .zip(x)
                    .map(|(w, v)| st.store(*w as f64) * v)
                    .sum::<f64>();
            let y = if relu { y.max(0.0) } else { y };
            if store_out {
                st.store(y)
            } else {
                y
            }
        })
        .collect()
}

/// Raw network outputs of one sample: `(rgb, sigma)`.
pub fn forward(
    net: &MlpNet,
    cfg: &ModelConfig,
    pos_embed: &[f64],
    dir_embed: &[f64],
) -> ([f64; 3], f64) {
    forward_storage(net, cfg, pos_embed, dir_embed, Storage::F64)
}

/// [`forward`] with inputs, weights and hidden activations held in `st`.
pub fn forward_storage(
    net: &MlpNet,
    cfg: &ModelConfig,
    pos_embed: &[f64],
    dir_embed: &[f64],
    st: Storage,
) -> ([f64; 3], f64) {
    let pos_embed: Vec<f64> = pos_embed.iter().map(|x| st.store(*x)).collect();
    let dir_embed: Vec<f64> = dir_embed.iter().map(|x| st.store(*x)).collect();
    let mut h = dense_s(&net.base[0], &pos_embed, true, st, true);
    for l in 1..net.base.len() {
        if cfg.skip_before(l) {
            let mut cat = pos_embed.clone();
            cat.extend_from_slice(&h);
            h = cat;
        }
        h = dense_s(&net.base[l], &h, true, st, true);
    }
    let sigma = dense_s(&net.sigma, &h, false, st, false)[0].abs();
    let mut r = dense_s(&net.remap, &h, false, st, true);
    r.extend_from_slice(&dir_embed);
    let hidden = dense_s(&net.rgb0, &r, true, st, true);
    let logits = dense_s(&net.rgb2, &hidden, false, st, false);
    let sig = |x: f64| 1.0 / (1.0 + (-x).exp());
    ([sig(logits[0]), sig(logits[1]), sig(logits[2])], sigma)
}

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
