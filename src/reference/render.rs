//! The official deterministic two-level render (`render_single_image` → `NerfNet.forward` per
//! level) on the CPU twin's stages, in f64.

use super::{composite, encode, mlp, sample, sphere, to64};
use crate::model::{MlpNet, Model, ModelConfig, NumericMode, Volume};
use crate::output::{LevelOutput, RenderOutput};
use crate::reference::rays::Rays;

/// Why the twin could not render a ray.
#[derive(Debug, thiserror::Error)]
pub enum TwinError {
    #[error("ray {index}: its line does not cross the unit sphere (the official intersect_sphere raises)")]
    OutsideSphere { index: usize },
}

fn eval(
    net: &MlpNet,
    cfg: &ModelConfig,
    volume: Volume,
    pos: &[f64],
    dir: [f64; 3],
    st: mlp::Storage,
) -> ([f64; 3], f64) {
    let pe = encode::embed(pos, cfg.max_freq_log2);
    let de = encode::embed(&dir, cfg.max_freq_log2_viewdirs);
    debug_assert_eq!(pe.len(), cfg.pos_embed_dim(volume));
    mlp::forward_storage(net, cfg, &pe, &de, st)
}

/// Renders every ray at every level with the official arithmetic, keeping per-sample arrays.
pub fn render(model: &Model, rays: &Rays) -> Result<RenderOutput, TwinError> {
    render_mode(model, rays, NumericMode::Official)
}

/// Renders every ray at every level in `mode`, keeping per-sample debug arrays.
pub fn render_mode(
    model: &Model,
    rays: &Rays,
    mode: NumericMode,
) -> Result<RenderOutput, TwinError> {
    render_storage(model, rays, mode, mlp::Storage::F64)
}

/// [`render_mode`] with the MLPs' storage precision `st` (`F16`: the cooperative-matrix twin).
pub fn render_storage(
    model: &Model,
    rays: &Rays,
    mode: NumericMode,
    st: mlp::Storage,
) -> Result<RenderOutput, TwinError> {
    render_culled(model, rays, mode, st, &Cull::default())
}

/// Samples a render leaves out (the renderer's `empty_below` and `skip_spent`): σ = 0 and
/// rgb = 0 there, everything else as the exact render.
#[derive(Clone, Copy, Debug, Default)]
pub struct Cull<'a> {
    /// Samples whose f32 point lies in a clear cell of these grids (every level; fg: o + z·d,
    /// bg: (x', y', z', 1/r)).
    pub grid: Option<&'a crate::nerf::occupancy::Occupancy>,
    /// Background samples of the last level's rays whose foreground transmittance is below this.
    pub spent_below: f64,
}

/// [`render_storage`] leaving out what `cull` says. (Near a cell boundary or the threshold,
/// an fp32 device may decide a sample the other way; compare decisions where that matters.)
pub fn render_culled(
    model: &Model,
    rays: &Rays,
    mode: NumericMode,
    st: mlp::Storage,
    cull: &Cull,
) -> Result<RenderOutput, TwinError> {
    let robust = mode == NumericMode::Robust;
    let cfg = &model.config;
    let n_levels = model.levels.len();
    let mut levels: Vec<LevelOutput> = (0..n_levels)
        .map(|m| LevelOutput {
            n_rays: rays.len(),
            n_samples: cfg.samples_at(m),
            ..Default::default()
        })
        .collect();
    for r in 0..rays.len() {
        let o = to64(rays.origin[r]);
        let d = to64(rays.dir[r]);
        let near = rays.min_depth[r] as f64;
        let far = if robust {
            sphere::intersect_sphere_robust(o, d)
        } else {
            sphere::intersect_sphere(o, d)
        }
        .ok_or(TwinError::OutsideSphere { index: r })?;
        let d_norm = super::norm(d);
        let viewdir = [d[0] / d_norm, d[1] / d_norm, d[2] / d_norm];

        let n0 = cfg.cascade_samples[0];
        let mut fg_z = sample::fg_uniform(near, if robust { far.max(near) } else { far }, n0);
        let mut bg_z: Vec<f64> = sample::torch_linspace_f32(0.0, 1.0, n0)
            .into_iter()
            .map(f64::from)
            .collect();
        for (m, level) in model.levels.iter().enumerate() {
            if m > 0 {
                let prev = &levels[m - 1];
                let u: Vec<f64> = sample::torch_linspace_f32(0.0, 1.0, cfg.cascade_samples[m])
                    .into_iter()
                    .map(f64::from)
                    .collect();
                let fw = &prev.fg_weights[r];
                let fs = sample::sample_pdf(&sample::midpoints(&fg_z), &fw[1..fw.len() - 1], &u);
                // Official quirk: the flipped bg weights are paired with ascending bins; robust
                // mode un-flips them first.
                let mut bw = prev.bg_weights[r].clone();
                if robust {
                    bw.reverse();
                }
                let bs = sample::sample_pdf(&sample::midpoints(&bg_z), &bw[1..bw.len() - 1], &u);
                fg_z = sample::sorted_union(&fg_z, &fs);
                bg_z = sample::sorted_union(&bg_z, &bs);
            }
            let (mut fg_sigma, mut fg_rgb) = (Vec::new(), Vec::new());
            for &z in &fg_z {
                let p = [o[0] + z * d[0], o[1] + z * d[1], o[2] + z * d[2]];
                if let Some(g) = cull.grid {
                    // The device's point: f32 multiply, then f32 add (not fused).
                    let (o32, d32, z32) = (rays.origin[r], rays.dir[r], z as f32);
                    let p32 = [0, 1, 2].map(|i| o32[i] + z32 * d32[i]);
                    if !g.occupied(m, p32) {
                        fg_rgb.push([0.0; 3]);
                        fg_sigma.push(0.0);
                        continue;
                    }
                }
                let (rgb, s) = eval(&level.fg, cfg, Volume::Fg, &p, viewdir, st);
                fg_rgb.push(rgb);
                fg_sigma.push(s);
            }
            let f = if robust {
                composite::fg_robust(&fg_z, far, d_norm, &fg_sigma, &fg_rgb)
            } else {
                composite::fg(&fg_z, far, d_norm, &fg_sigma, &fg_rgb)
            };
            let spent =
                m + 1 == n_levels && cull.spent_below > 0.0 && f.bg_lambda < cull.spent_below;
            let (mut bg_sigma, mut bg_rgb) = (Vec::new(), Vec::new());
            for &z in &bg_z {
                let p4 = if robust {
                    sphere::depth2pts_outside_robust(o, d, z)
                } else {
                    sphere::depth2pts_outside(o, d, z).0
                };
                let empty = cull
                    .grid
                    .is_some_and(|g| !g.bg_occupied(m, p4.map(|v| v as f32)));
                if spent || empty {
                    bg_rgb.push([0.0; 3]);
                    bg_sigma.push(0.0);
                    continue;
                }
                let (rgb, s) = eval(&level.bg, cfg, Volume::Bg, &p4, viewdir, st);
                bg_rgb.push(rgb);
                bg_sigma.push(s);
            }
            let b = if robust {
                composite::bg_robust(&bg_z, &bg_sigma, &bg_rgb)
            } else {
                composite::bg(&bg_z, &bg_sigma, &bg_rgb)
            };
            let out = &mut levels[m];
            let bg_rgb_l = [
                b.rgb[0] * f.bg_lambda,
                b.rgb[1] * f.bg_lambda,
                b.rgb[2] * f.bg_lambda,
            ];
            out.rgb.push([
                f.rgb[0] + bg_rgb_l[0],
                f.rgb[1] + bg_rgb_l[1],
                f.rgb[2] + bg_rgb_l[2],
            ]);
            out.fg_rgb.push(f.rgb);
            out.bg_rgb.push(bg_rgb_l);
            out.fg_depth.push(f.depth);
            out.bg_depth.push(b.depth * f.bg_lambda);
            out.bg_lambda.push(f.bg_lambda);
            out.fg_z_max.push(far);
            out.fg_z_vals.push(fg_z.clone());
            out.bg_z_vals.push(bg_z.clone());
            out.fg_weights.push(f.weights);
            out.bg_weights.push(b.weights_flipped);
        }
    }
    Ok(RenderOutput { levels })
}
