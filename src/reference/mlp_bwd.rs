//! The twin of `mlp_bwd` (glsl/mlp/mlp_bwd.comp): one sample's backward through the official
//! `MLPNet` — sigmoid, the rgb head, the view branch, remap, |σ| and the ReLU base layers with
//! their skip — giving the gradient of every layer's pre-activation (the gradient record that
//! the weight-gradient stage, [`super::wgrad`], sums over samples).

use super::wgrad::{self, LinearGrad, MlpGrad};
use crate::model::{Linear, MlpNet, ModelConfig, Volume};

/// What the backward reads of one sample's forward (the activation record's contents).
pub(super) struct Cache {
    /// Input and pre-activation of every base layer.
    base: Vec<(Vec<f64>, Vec<f64>)>,
    h: Vec<f64>,
    sigma_pre: f64,
    rgb0_in: Vec<f64>,
    rgb0_pre: Vec<f64>,
    rgb2_in: Vec<f64>,
    rgb: [f64; 3],
}

fn dense(l: &Linear, x: &[f64]) -> Vec<f64> {
    (0..l.n_out)
        .map(|o| {
            l.bias[o] as f64
                + l.weight[o * l.n_in..(o + 1) * l.n_in]
                    .iter()
                    .zip(x)
                    .map(|(w, v)| *w as f64 * v)
                    .sum::<f64>()
        })
        .collect()
}

fn relu(v: &[f64]) -> Vec<f64> {
    v.iter().map(|x| x.max(0.0)).collect()
}

/// One sample's forward, keeping what the backward reads.
pub(super) fn forward_cached(
    net: &MlpNet,
    cfg: &ModelConfig,
    pe: &[f64],
    de: &[f64],
) -> ([f64; 3], f64, Cache) {
    let mut base = Vec::new();
    let mut h: Vec<f64> = Vec::new();
    for l in 0..net.base.len() {
        let x = if l == 0 {
            pe.to_vec()
        } else if cfg.skip_before(l) {
            let mut c = pe.to_vec();
            c.extend_from_slice(&h);
            c
        } else {
            h.clone()
        };
        let z = dense(&net.base[l], &x);
        h = relu(&z);
        base.push((x, z));
    }
    let sigma_pre = dense(&net.sigma, &h)[0];
    let mut rgb0_in = dense(&net.remap, &h);
    rgb0_in.extend_from_slice(de);
    let rgb0_pre = dense(&net.rgb0, &rgb0_in);
    let rgb2_in = relu(&rgb0_pre);
    let logits = dense(&net.rgb2, &rgb2_in);
    let rgb = [0, 1, 2].map(|c| 1.0 / (1.0 + (-logits[c]).exp()));
    (
        rgb,
        sigma_pre.abs(),
        Cache {
            base,
            h,
            sigma_pre,
            rgb0_in,
            rgb0_pre,
            rgb2_in,
            rgb,
        },
    )
}

/// One layer's backward: adds the sample's weight gradients to `g` ([`wgrad::accumulate`])
/// and returns the gradient of its input, `Wᵀ dy`.
fn dense_back(l: &Linear, g: &mut LinearGrad, x: &[f64], dy: &[f64]) -> Vec<f64> {
    wgrad::accumulate(g, x, dy);
    let mut dx = vec![0.0; l.n_in];
    for o in 0..l.n_out {
        if dy[o] == 0.0 {
            continue;
        }
        let row = &l.weight[o * l.n_in..(o + 1) * l.n_in];
        for i in 0..l.n_in {
            dx[i] += dy[o] * row[i] as f64;
        }
    }
    dx
}

/// The backward of one sample through `net` from the upstream `(∂rgb, ∂σ)`: adds its weight
/// gradients to `g` and returns the gradient of every layer's pre-activation (in the order
/// of [`MlpNet::layers`]).
pub(super) fn backward(
    net: &MlpNet,
    cfg: &ModelConfig,
    volume: Volume,
    c: &Cache,
    d_rgb: [f64; 3],
    d_sigma: f64,
    g: &mut MlpGrad,
) -> Vec<Vec<f64>> {
    let nb = net.base.len();
    let mut dys = vec![Vec::new(); nb + 4];
    let (gi_sigma, gi_remap, gi_rgb0, gi_rgb2) = (nb, nb + 1, nb + 2, nb + 3);
    let d_logits: Vec<f64> = (0..3)
        .map(|k| d_rgb[k] * c.rgb[k] * (1.0 - c.rgb[k]))
        .collect();
    let d_h2 = dense_back(&net.rgb2, &mut g.layers[gi_rgb2], &c.rgb2_in, &d_logits);
    let d_z0: Vec<f64> = d_h2
        .iter()
        .zip(&c.rgb0_pre)
        .map(|(d, z)| if *z > 0.0 { *d } else { 0.0 })
        .collect();
    let d_in = dense_back(&net.rgb0, &mut g.layers[gi_rgb0], &c.rgb0_in, &d_z0);
    dys[gi_rgb2] = d_logits;
    dys[gi_rgb0] = d_z0;
    dys[gi_remap] = d_in[..net.remap.n_out].to_vec();
    let mut d_h = dense_back(
        &net.remap,
        &mut g.layers[gi_remap],
        &c.h,
        &d_in[..net.remap.n_out],
    );
    // torch: d|s|/ds = sign(s), 0 at 0.
    let d_s = d_sigma
        * if c.sigma_pre > 0.0 {
            1.0
        } else if c.sigma_pre < 0.0 {
            -1.0
        } else {
            0.0
        };
    let d_h_sigma = dense_back(&net.sigma, &mut g.layers[gi_sigma], &c.h, &[d_s]);
    dys[gi_sigma] = vec![d_s];
    for (a, b) in d_h.iter_mut().zip(d_h_sigma) {
        *a += b;
    }
    for l in (0..nb).rev() {
        let (x, z) = &c.base[l];
        let d_z: Vec<f64> = d_h
            .iter()
            .zip(z)
            .map(|(d, z)| if *z > 0.0 { *d } else { 0.0 })
            .collect();
        let d_x = dense_back(&net.base[l], &mut g.layers[l], x, &d_z);
        dys[l] = d_z;
        if l == 0 {
            break;
        }
        // The skip input is [pos, h]: the encoded position needs no gradient.
        d_h = if cfg.skip_before(l) {
            d_x[cfg.pos_embed_dim(volume)..].to_vec()
        } else {
            d_x
        };
    }
    dys
}

/// One sample through one net: what the gradient pass reads of its forward
/// ([`super::mlp_bwd_coopmat::SampleActs`]) and the gradient with respect to every layer's
/// pre-activation (in the order of [`MlpNet::layers`]) from the upstream `(∂rgb, ∂σ)`.
pub fn sample_grads(
    net: &MlpNet,
    cfg: &ModelConfig,
    volume: Volume,
    pe: &[f64],
    de: &[f64],
    d_rgb: [f64; 3],
    d_sigma: f64,
) -> (super::mlp_bwd_coopmat::SampleActs, Vec<Vec<f64>>) {
    let (_, _, c) = forward_cached(net, cfg, pe, de);
    let mut g = MlpGrad::zeros(net);
    let dys = backward(net, cfg, volume, &c, d_rgb, d_sigma, &mut g);
    let acts = super::mlp_bwd_coopmat::SampleActs {
        base_h: c.base.iter().map(|(_, z)| relu(z)).collect(),
        sigma_pre: c.sigma_pre,
        z0: c.rgb2_in.clone(),
        rgb: c.rgb,
    };
    (acts, dys)
}
