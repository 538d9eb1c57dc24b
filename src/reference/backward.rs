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
use super::mlp_bwd::{backward, forward_cached, Cache};
use super::wgrad::MlpGrad;
use super::{composite_fwd, mlp_fwd, to64};
use crate::model::{MlpNet, Model, ModelConfig, NerfNet, NumericMode, Volume};
use crate::rays::Rays;

/// Gradients of one level (`fg_net`, `bg_net`) and its loss.
#[derive(Clone, Debug)]
pub struct LevelGrad {
    pub loss: f64,
    pub fg: MlpGrad,
    pub bg: MlpGrad,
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
            eval.then(|| forward_cached(&level.fg, cfg, &mlp_fwd::embed(&p, cfg.max_freq_log2), de))
        })
        .collect();
    let bg = bz
        .iter()
        .zip(bg_eval)
        .map(|(&z, &eval)| {
            let p4 = super::bg_points::bg_point(o, d, z, robust);
            eval.then(|| {
                forward_cached(&level.bg, cfg, &mlp_fwd::embed(&p4, cfg.max_freq_log2), de)
            })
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
    let cull = super::cull::Cull {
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
    cull: &super::cull::Cull,
) -> Vec<LevelGrad> {
    let robust = mode == NumericMode::Robust;
    let cfg = &model.config;
    let (fwd, evaluated) =
        super::render::render_culled_flags(model, rays, mode, mlp_fwd::Storage::F64, cull)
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
            let de = mlp_fwd::embed(&vdir, cfg.max_freq_log2_viewdirs);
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
                    composite_fwd::fg_robust(fz, far, d_norm, &fs, &fc),
                    composite_fwd::bg_robust(bz, &bs, &bc),
                )
            } else {
                (
                    composite_fwd::fg(fz, far, d_norm, &fs, &fc),
                    composite_fwd::bg(bz, &bs, &bc),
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
