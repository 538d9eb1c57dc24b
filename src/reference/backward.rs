//! The backward twin: gradients of the official per-level loss `mean((rgb − rgb_gt)²)` with
//! respect to every parameter of that level's networks, in f64, plus torch's Adam step. The
//! readable specification of the training kernels (official arithmetic, deterministic samples:
//! level-1 samples come from the detached level-0 weights, so no gradient crosses levels).
//!
//! Compositing backward (per ray, fg; bg alike with λ-scaled upstream gradient): with
//! `f_i = 1 − α_i + TINY`, `T'_i = Π_{j<i} f_j`, `w_i = α_i·T'_i`, `λ = Π_i f_i`,
//! `rgb = Σ w_i c_i + λ·B` (`B` the background sum):
//! `∂L/∂α_i = (g·c_i)·T'_i − (Σ_{k>i} (g·c_k)·w_k + (g·B)·λ) / f_i`, `∂α_i/∂σ_i = δ_i·e^{−σ_i δ_i}`.

use super::{composite, encode, sphere, to64, HUGE_NUMBER, TINY_NUMBER};
use crate::model::{Linear, MlpNet, Model, ModelConfig, NerfNet, Volume};
use crate::reference::rays::Rays;

/// Gradients of one `nn.Linear`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LinearGrad {
    pub d_weight: Vec<f64>,
    pub d_bias: Vec<f64>,
}

/// Gradients of one `MLPNet`, in the order of [`MlpNet::layers`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MlpGrad {
    pub layers: Vec<LinearGrad>,
}

impl MlpGrad {
    pub fn zeros(net: &MlpNet) -> Self {
        Self {
            layers: net
                .layers()
                .iter()
                .map(|l| LinearGrad {
                    d_weight: vec![0.0; l.weight.len()],
                    d_bias: vec![0.0; l.bias.len()],
                })
                .collect(),
        }
    }
}

/// Gradients of one level (`fg_net`, `bg_net`) and its loss.
#[derive(Clone, Debug)]
pub struct LevelGrad {
    pub loss: f64,
    pub fg: MlpGrad,
    pub bg: MlpGrad,
}

struct Cache {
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

fn forward_cached(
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

/// Accumulates `dy ⊗ x` and `dy` into `g`; returns `Wᵀ dy`.
fn dense_back(l: &Linear, g: &mut LinearGrad, x: &[f64], dy: &[f64]) -> Vec<f64> {
    let mut dx = vec![0.0; l.n_in];
    for o in 0..l.n_out {
        if dy[o] == 0.0 {
            continue;
        }
        g.d_bias[o] += dy[o];
        let row = &l.weight[o * l.n_in..(o + 1) * l.n_in];
        for i in 0..l.n_in {
            g.d_weight[o * l.n_in + i] += dy[o] * x[i];
            dx[i] += dy[o] * row[i] as f64;
        }
    }
    dx
}

fn backward(
    net: &MlpNet,
    cfg: &ModelConfig,
    volume: Volume,
    c: &Cache,
    d_rgb: [f64; 3],
    d_sigma: f64,
    g: &mut MlpGrad,
) {
    let nb = net.base.len();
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
}

/// One official training iteration's gradients (deterministic samples, official arithmetic):
/// per level, the loss and the gradients of that level's fg and bg networks.
pub fn level_grads(model: &Model, rays: &Rays, target: &[[f64; 3]]) -> Vec<LevelGrad> {
    let cfg = &model.config;
    let fwd = super::render::render(model, rays).expect("rays inside the sphere");
    let n = rays.len() as f64;
    let mut out = Vec::new();
    for (m, level) in model.levels.iter().enumerate() {
        let mut g = LevelGrad {
            loss: 0.0,
            fg: MlpGrad::zeros(&level.fg),
            bg: MlpGrad::zeros(&level.bg),
        };
        let lo = &fwd.levels[m];
        for r in 0..rays.len() {
            let (o, d) = (to64(rays.origin[r]), to64(rays.dir[r]));
            let d_norm = super::norm(d);
            let vdir = [d[0] / d_norm, d[1] / d_norm, d[2] / d_norm];
            let de = encode::embed(&vdir, cfg.max_freq_log2_viewdirs);
            let (fz, bz, far) = (&lo.fg_z_vals[r], &lo.bg_z_vals[r], lo.fg_z_max[r]);
            let fg: Vec<_> = fz
                .iter()
                .map(|&z| {
                    forward_cached(
                        &level.fg,
                        cfg,
                        &encode::embed(
                            &[o[0] + z * d[0], o[1] + z * d[1], o[2] + z * d[2]],
                            cfg.max_freq_log2,
                        ),
                        &de,
                    )
                })
                .collect();
            let bg: Vec<_> = bz
                .iter()
                .map(|&z| {
                    forward_cached(
                        &level.bg,
                        cfg,
                        &encode::embed(&sphere::depth2pts_outside(o, d, z).0, cfg.max_freq_log2),
                        &de,
                    )
                })
                .collect();
            let (fs, fc): (Vec<f64>, Vec<[f64; 3]>) = (
                fg.iter().map(|x| x.1).collect(),
                fg.iter().map(|x| x.0).collect(),
            );
            let (bs, bc): (Vec<f64>, Vec<[f64; 3]>) = (
                bg.iter().map(|x| x.1).collect(),
                bg.iter().map(|x| x.0).collect(),
            );
            let f = composite::fg(fz, far, d_norm, &fs, &fc);
            let b = composite::bg(bz, &bs, &bc);
            let rgb = [0, 1, 2].map(|c| f.rgb[c] + f.bg_lambda * b.rgb[c]);
            let gvec = [0, 1, 2].map(|c| 2.0 * (rgb[c] - target[r][c]) / (3.0 * n));
            g.loss += (0..3).map(|c| (rgb[c] - target[r][c]).powi(2)).sum::<f64>() / (3.0 * n);
            let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
            // Foreground compositing backward.
            let nf = fz.len();
            let d_lambda = dot(gvec, b.rgb);
            let mut t_excl = 1.0;
            let (mut alphas, mut texcl, mut dists) = (Vec::new(), Vec::new(), Vec::new());
            for i in 0..nf {
                let next = if i + 1 < nf { fz[i + 1] } else { far };
                let dist = d_norm * (next - fz[i]);
                let a = 1.0 - (-fs[i] * dist).exp();
                alphas.push(a);
                texcl.push(t_excl);
                dists.push(dist);
                t_excl *= 1.0 - a + TINY_NUMBER;
            }
            let lambda = t_excl;
            let mut suffix = 0.0;
            for i in (0..nf).rev() {
                let w = alphas[i] * texcl[i];
                let gc = dot(gvec, fc[i]);
                let d_alpha =
                    gc * texcl[i] - (suffix + d_lambda * lambda) / (1.0 - alphas[i] + TINY_NUMBER);
                suffix += gc * w;
                let d_sigma = d_alpha * dists[i] * (-fs[i] * dists[i]).exp();
                backward(
                    &level.fg,
                    cfg,
                    Volume::Fg,
                    &fg[i].2,
                    [0, 1, 2].map(|c| gvec[c] * w),
                    d_sigma,
                    &mut g.fg,
                );
            }
            // Background compositing backward (flipped order j = near → far).
            let gb = [0, 1, 2].map(|c| gvec[c] * lambda);
            let nbk = bz.len();
            let (mut alphas, mut texcl, mut dists) = (Vec::new(), Vec::new(), Vec::new());
            let mut t_excl = 1.0;
            for j in 0..nbk {
                let i = nbk - 1 - j;
                let dist = if j + 1 < nbk {
                    bz[i] - bz[i - 1]
                } else {
                    HUGE_NUMBER
                };
                let a = 1.0 - (-bs[i] * dist).exp();
                alphas.push(a);
                texcl.push(t_excl);
                dists.push(dist);
                t_excl *= 1.0 - a + TINY_NUMBER;
            }
            let mut suffix = 0.0;
            for j in (0..nbk).rev() {
                let i = nbk - 1 - j;
                let w = alphas[j] * texcl[j];
                let gc = dot(gb, bc[i]);
                let d_alpha = gc * texcl[j] - suffix / (1.0 - alphas[j] + TINY_NUMBER);
                suffix += gc * w;
                let d_sigma = d_alpha * dists[j] * (-bs[i] * dists[j]).exp();
                backward(
                    &level.bg,
                    cfg,
                    Volume::Bg,
                    &bg[i].2,
                    [0, 1, 2].map(|c| gb[c] * w),
                    if d_sigma.is_finite() { d_sigma } else { 0.0 },
                    &mut g.bg,
                );
            }
        }
        out.push(g);
    }
    out
}

/// torch.optim.Adam state of one tensor.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AdamState {
    pub m: Vec<f64>,
    pub v: Vec<f64>,
}

/// One torch Adam step (`step` counts from 1): `m ← β1 m + (1−β1) g`, `v ← β2 v + (1−β2) g²`,
/// `p ← p − lr/(1−β1^t) · m / (√v/√(1−β2^t) + ε)`.
pub fn adam_step(
    p: &mut [f32],
    g: &[f64],
    s: &mut AdamState,
    step: u32,
    lr: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
) {
    if s.m.len() != p.len() {
        *s = AdamState {
            m: vec![0.0; p.len()],
            v: vec![0.0; p.len()],
        };
    }
    let (bc1, bc2) = (1.0 - beta1.powi(step as i32), 1.0 - beta2.powi(step as i32));
    for i in 0..p.len() {
        s.m[i] = beta1 * s.m[i] + (1.0 - beta1) * g[i];
        s.v[i] = beta2 * s.v[i] + (1.0 - beta2) * g[i] * g[i];
        let denom = s.v[i].sqrt() / bc2.sqrt() + eps;
        p[i] = (p[i] as f64 - lr / bc1 * s.m[i] / denom) as f32;
    }
}

/// The named parameters and gradients of one level, in the model file's order.
pub fn named_level_grads<'a>(
    cfg: &ModelConfig,
    level: &'a NerfNet,
    g: &'a LevelGrad,
) -> Vec<(String, &'a [f32], &'a [f64])> {
    let mut v = Vec::new();
    for (volume, net, grads) in [
        (Volume::Fg, &level.fg, &g.fg),
        (Volume::Bg, &level.bg, &g.bg),
    ] {
        for ((stem, layer), lg) in MlpNet::layer_names(cfg.netdepth)
            .iter()
            .zip(net.layers())
            .zip(&grads.layers)
        {
            v.push((
                format!("{}.{stem}.weight", volume.net_name()),
                &layer.weight[..],
                &lg.d_weight[..],
            ));
            v.push((
                format!("{}.{stem}.bias", volume.net_name()),
                &layer.bias[..],
                &lg.d_bias[..],
            ));
        }
    }
    v
}
