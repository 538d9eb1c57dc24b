//! The backward twin: gradients of the official per-level loss `mean((rgb − rgb_gt)²)` with
//! respect to every parameter of that level's networks, in f64, plus torch's Adam step. The
//! readable specification of the training kernels (official arithmetic, deterministic samples:
//! level-1 samples come from the detached level-0 weights, so no gradient crosses levels).
//!
//! Compositing backward (per ray, fg; bg alike with λ-scaled upstream gradient): with
//! `f_i = 1 − α_i + TINY`, `T'_i = Π_{j<i} f_j`, `w_i = α_i·T'_i`, `λ = Π_i f_i`,
//! `rgb = Σ w_i c_i + λ·B` (`B` the background sum):
//! `∂L/∂α_i = (g·c_i)·T'_i − (Σ_{k>i} (g·c_k)·w_k + (g·B)·λ) / f_i`, `∂α_i/∂σ_i = δ_i·e^{−σ_i δ_i}`.

use super::composite_bwd::{
    bg_backward_official, bg_backward_robust, fg_backward_official, fg_backward_robust,
};
use super::{composite, encode, sphere, to64};
use crate::model::{Linear, MlpNet, Model, ModelConfig, NerfNet, NumericMode, Volume};
use crate::rays::Rays;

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

/// One official training iteration's gradients (deterministic samples, official arithmetic):
/// per level, the loss and the gradients of that level's fg and bg networks.
pub fn level_grads(model: &Model, rays: &Rays, target: &[[f64; 3]]) -> Vec<LevelGrad> {
    level_grads_mode(model, rays, target, NumericMode::Official)
}

/// One training iteration's gradients with deterministic samples in `mode`: official
/// arithmetic and sampling, or robust (correct bg pdf, robust inverted-sphere mapping and
/// compositing, and the robust compositing backward).
pub fn level_grads_mode(
    model: &Model,
    rays: &Rays,
    target: &[[f64; 3]],
    mode: NumericMode,
) -> Vec<LevelGrad> {
    level_grads_culled(model, rays, target, mode, None)
}

/// A sample's colour, σ and the forward's cache (for the backward).
type Cached = ([f64; 3], f64, Cache);

/// The forward of every sample of a ray at a level that the forward twin evaluated (`eval`
/// flags); None where it left a sample out (σ = 0, rgb = 0, no gradient).
#[allow(clippy::type_complexity)]
fn cached_forwards(
    level: &crate::model::NerfNet,
    cfg: &crate::model::ModelConfig,
    robust: bool,
    (o, d): ([f64; 3], [f64; 3]),
    de: &[f64],
    (fz, bz): (&[f64], &[f64]),
    (fg_eval, bg_eval): (&[bool], &[bool]),
) -> (Vec<Option<Cached>>, Vec<Option<Cached>>) {
    let fg = fz
        .iter()
        .zip(fg_eval)
        .map(|(&z, &eval)| {
            let p = [o[0] + z * d[0], o[1] + z * d[1], o[2] + z * d[2]];
            eval.then(|| forward_cached(&level.fg, cfg, &encode::embed(&p, cfg.max_freq_log2), de))
        })
        .collect();
    let bg = bz
        .iter()
        .zip(bg_eval)
        .map(|(&z, &eval)| {
            let p4 = if robust {
                sphere::depth2pts_outside_robust(o, d, z)
            } else {
                sphere::depth2pts_outside(o, d, z).0
            };
            eval.then(|| forward_cached(&level.bg, cfg, &encode::embed(&p4, cfg.max_freq_log2), de))
        })
        .collect();
    (fg, bg)
}

/// [`level_grads_mode`] of a training step that leaves out the samples in clear cells of
/// `grid` (every level): σ = 0 and rgb = 0 there (so the next level's samples follow the
/// culled weights), and no gradient through them. The cell of a sample is decided as the
/// renderer's twin does ([`super::render::render_culled`]): near a cell boundary an fp32
/// device may decide the other way.
pub fn level_grads_culled(
    model: &Model,
    rays: &Rays,
    target: &[[f64; 3]],
    mode: NumericMode,
    grid: Option<&crate::nerf::occupancy::Occupancy>,
) -> Vec<LevelGrad> {
    let cull = super::render::Cull {
        grid,
        segment: 1,
        ..Default::default()
    };
    level_grads_cull(model, rays, target, mode, &cull)
}

/// [`level_grads_mode`] of a training step that leaves out what `cull` says (its grid on
/// every level, early ray termination on the last; `spent_below` is not a training knob): the
/// samples the forward twin [`super::render::render_culled_flags`] did not evaluate have σ = 0
/// and rgb = 0 and get no gradient.
pub fn level_grads_cull(
    model: &Model,
    rays: &Rays,
    target: &[[f64; 3]],
    mode: NumericMode,
    cull: &super::render::Cull,
) -> Vec<LevelGrad> {
    let robust = mode == NumericMode::Robust;
    let cfg = &model.config;
    let (fwd, evaluated) =
        super::render::render_culled_flags(model, rays, mode, super::mlp::Storage::F64, cull)
            .expect("rays inside the sphere");
    let n = rays.len() as f64;
    let bounded = cfg.background.colour().map(|c| c.map(f64::from));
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
            // None: a sample left out (σ = 0, rgb = 0, no gradient).
            let [fg_eval, bg_eval] = &evaluated[m][r];
            let (fg, bg) = cached_forwards(
                level,
                cfg,
                robust,
                (o, d),
                &de,
                (fz, bz),
                (fg_eval, bg_eval),
            );
            let sigma = |x: &Option<Cached>| x.as_ref().map_or(0.0, |x| x.1);
            let colour = |x: &Option<Cached>| x.as_ref().map_or([0.0; 3], |x| x.0);
            let fs: Vec<f64> = fg.iter().map(sigma).collect();
            let fc: Vec<[f64; 3]> = fg.iter().map(colour).collect();
            let bs: Vec<f64> = bg.iter().map(sigma).collect();
            let bc: Vec<[f64; 3]> = bg.iter().map(colour).collect();
            let (f, mut b) = if robust {
                (
                    composite::fg_robust(fz, far, d_norm, &fs, &fc),
                    composite::bg_robust(bz, &bs, &bc),
                )
            } else {
                (
                    composite::fg(fz, far, d_norm, &fs, &fc),
                    composite::bg(bz, &bs, &bc),
                )
            };
            if let Some(c) = bounded {
                b.rgb = c; // the constant colour behind the foreground, no gradient
            }
            let rgb = [0, 1, 2].map(|c| f.rgb[c] + f.bg_lambda * b.rgb[c]);
            let gvec = [0, 1, 2].map(|c| 2.0 * (rgb[c] - target[r][c]) / (3.0 * n));
            g.loss += (0..3).map(|c| (rgb[c] - target[r][c]).powi(2)).sum::<f64>() / (3.0 * n);
            let gb = [0, 1, 2].map(|c| gvec[c] * f.bg_lambda);
            let (fgr, bgr) = if robust {
                (
                    fg_backward_robust(fz, far, d_norm, &fs, &fc, gvec, b.rgb),
                    bg_backward_robust(bz, &bs, &bc, gb),
                )
            } else {
                (
                    fg_backward_official(fz, far, d_norm, &fs, &fc, gvec, b.rgb),
                    bg_backward_official(bz, &bs, &bc, gb),
                )
            };
            for i in 0..fz.len() {
                let Some(fgi) = &fg[i] else { continue };
                let w = fgr.w[i];
                backward(
                    &level.fg,
                    cfg,
                    Volume::Fg,
                    &fgi.2,
                    gvec.map(|x| x * w),
                    fgr.d_sigma[i],
                    &mut g.fg,
                );
            }
            for i in 0..bz.len() {
                let Some(bgi) = &bg[i] else { continue };
                let w = bgr.w[i];
                backward(
                    &level.bg,
                    cfg,
                    Volume::Bg,
                    &bgi.2,
                    gb.map(|x| x * w),
                    bgr.d_sigma[i],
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
    // A bounded scene's model has no background tensors.
    for (volume, net, grads) in [
        (Volume::Fg, &level.fg, &g.fg),
        (Volume::Bg, &level.bg, &g.bg),
    ]
    .into_iter()
    .take(cfg.volumes().len())
    {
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
