//! The official deterministic two-level render (`render_single_image` → `NerfNet.forward` per
//! level) on the CPU twin's stages, in f64.

use super::cull::{bg_left_out, fg_left_out, Cull};
use super::march::{bg_factor, fg_factor};
use super::sample::resample;
use super::{bg_points, composite_fwd, mlp_fwd, sample, sphere, to64};
use crate::model::{MlpNet, Model, ModelConfig, NumericMode, Volume};
use crate::output::{LevelOutput, RenderOutput};
use crate::rays::Rays;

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
    st: mlp_fwd::Storage,
) -> ([f64; 3], f64) {
    let pe = mlp_fwd::embed(pos, cfg.max_freq_log2);
    let de = mlp_fwd::embed(&dir, cfg.max_freq_log2_viewdirs);
    debug_assert_eq!(pe.len(), cfg.pos_embed_dim(volume));
    mlp_fwd::forward_storage(net, cfg, &pe, &de, st)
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
    render_storage(model, rays, mode, mlp_fwd::Storage::F64)
}

/// [`render_mode`] with the MLPs' storage precision `st` (`F16`: the cooperative-matrix twin).
pub fn render_storage(
    model: &Model,
    rays: &Rays,
    mode: NumericMode,
    st: mlp_fwd::Storage,
) -> Result<RenderOutput, TwinError> {
    render_culled(model, rays, mode, st, &Cull::default())
}

/// [`render_storage`] leaving out what `cull` says. (Near a cell boundary or the threshold,
/// an fp32 device may decide a sample the other way; compare decisions where that matters.)
pub fn render_culled(
    model: &Model,
    rays: &Rays,
    mode: NumericMode,
    st: mlp_fwd::Storage,
    cull: &Cull,
) -> Result<RenderOutput, TwinError> {
    Ok(render_culled_flags(model, rays, mode, st, cull)?.0)
}

/// Which samples a render evaluated: per level, per ray, [foreground (as `fg_z_vals`),
/// background (as `bg_z_vals`, ascending 1/r)].
pub type Evaluated = Vec<Vec<[Vec<bool>; 2]>>;

/// Appends ray `r`'s results at a level to `out` (Eq. 4: fg + bg_lambda · bg).
fn push_ray(
    out: &mut LevelOutput,
    f: composite_fwd::FgComposite,
    b: composite_fwd::BgComposite,
    far: f64,
    fg_z: &[f64],
    bg_z: &[f64],
) {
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
    out.fg_z_vals.push(fg_z.to_vec());
    out.bg_z_vals.push(bg_z.to_vec());
    out.fg_weights.push(f.weights);
    out.bg_weights.push(b.weights_flipped);
}

/// What a ray's samples at one level are evaluated with.
#[derive(Clone, Copy)]
struct Sampling<'a> {
    cfg: &'a ModelConfig,
    st: mlp_fwd::Storage,
    cull: &'a Cull<'a>,
    robust: bool,
    m: usize,
    /// Per-ray importance counts at this level (empty intervals get no MLP work).
    adaptive: bool,
    /// Early ray termination at this level, in segments of `seg` samples.
    stop: bool,
    seg: usize,
    /// The last level (the coarse lattice applies before it).
    last: bool,
    o: [f64; 3],
    d: [f64; 3],
    /// The ray in f32, as the device forms its points for the grid and the lattice.
    o32: [f32; 3],
    d32: [f32; 3],
    viewdir: [f64; 3],
}

/// The foreground samples of a ray (`fg_z` near to far): σ, rgb and whether each was
/// evaluated — not where early ray termination's transmittance `t_dec` (updated per segment,
/// the last segment's factors carried on into the background) is spent, where the coarse
/// lattice gives σ, in an empty interval, or in a clear grid cell. `evals` counts the MLP
/// evaluations.
fn fg_samples(
    at: &Sampling<'_>,
    net: &MlpNet,
    fg_z: &[f64],
    (far, d_norm): (f64, f64),
    t_dec: &mut f64,
    evals: &mut u64,
) -> (Vec<f64>, Vec<[f64; 3]>, Vec<bool>) {
    let Sampling {
        cfg,
        st,
        cull,
        robust,
        m,
        last,
        adaptive,
        stop,
        seg,
        o,
        d,
        o32,
        d32,
        viewdir,
    } = *at;
    let n_s = fg_z.len();
    let (mut fg_sigma, mut fg_rgb) = (Vec::new(), Vec::new());
    let mut fg_eval = Vec::with_capacity(n_s);
    for (i, &z) in fg_z.iter().enumerate() {
        if stop && i % seg == 0 && i > 0 {
            fg_factor(t_dec, i - seg..i, fg_z, &fg_sigma, far, d_norm, robust);
        }
        // The device's point for the grid and the lattice: f32 multiply, then f32 add (not
        // fused).
        let z32 = z as f32;
        let p32 = [0, 1, 2].map(|i| o32[i] + z32 * d32[i]);
        let spent = stop && *t_dec < cull.stop_below;
        let empty_interval = adaptive && i + 1 < n_s && fg_z[i] == fg_z[i + 1];
        let (rgb, sigma, evaluated) = match fg_left_out(cull, m, last, spent, empty_interval, p32) {
            Some(sigma) => ([0.0; 3], sigma, false),
            None => {
                let p = [o[0] + z * d[0], o[1] + z * d[1], o[2] + z * d[2]];
                *evals += 1;
                let (rgb, s) = eval(net, cfg, Volume::Fg, &p, viewdir, st);
                (rgb, s, true)
            }
        };
        fg_rgb.push(rgb);
        fg_sigma.push(sigma);
        fg_eval.push(evaluated);
    }
    if stop {
        // The last segment's factors, carried into the background.
        let first = (n_s - 1) / seg * seg;
        fg_factor(t_dec, first..n_s, fg_z, &fg_sigma, far, d_norm, robust);
    }
    (fg_sigma, fg_rgb, fg_eval)
}

/// The background samples of a ray (`bg_z` ascending 1/r; near → far is descending 1/r, so
/// position j along the ray is `bg_z[n − 1 − j]`): σ, rgb and whether each was evaluated.
/// `skip`: none is (a bounded scene, or the background behind a spent foreground). `t_dec`:
/// early ray termination's transmittance, carried on from the foreground; `evals` counts the
/// MLP evaluations.
fn bg_samples(
    at: &Sampling<'_>,
    net: &MlpNet,
    bg_z: &[f64],
    skip: bool,
    t_dec: &mut f64,
    evals: &mut u64,
) -> (Vec<f64>, Vec<[f64; 3]>, Vec<bool>) {
    let Sampling {
        cfg,
        st,
        cull,
        robust,
        m,
        adaptive,
        stop,
        seg,
        o,
        d,
        viewdir,
        ..
    } = *at;
    let nb = bg_z.len();
    let (mut bg_sigma, mut bg_rgb) = (vec![0.0; nb], vec![[0.0; 3]; nb]);
    let mut bg_eval = vec![false; nb];
    for j in 0..nb {
        let i = nb - 1 - j;
        if stop && j % seg == 0 && j > 0 {
            bg_factor(t_dec, j - seg..j, bg_z, &bg_sigma, robust);
        }
        let z = bg_z[i];
        let p4 = bg_points::bg_point(o, d, z, robust);
        // An empty interval: [bg_z[i − 1], bg_z[i]] in 1/r.
        let empty_interval = adaptive && i > 0 && bg_z[i] == bg_z[i - 1];
        let spent = stop && *t_dec < cull.stop_below;
        if bg_left_out(cull, m, skip, spent, empty_interval, p4) {
            continue;
        }
        let (rgb, s) = eval(net, cfg, Volume::Bg, &p4, viewdir, st);
        *evals += 1;
        bg_rgb[i] = rgb;
        bg_sigma[i] = s;
        bg_eval[i] = true;
    }
    (bg_sigma, bg_rgb, bg_eval)
}

/// [`render_culled`], also returning which samples it evaluated (the training twin gives
/// exactly those a gradient).
pub fn render_culled_flags(
    model: &Model,
    rays: &Rays,
    mode: NumericMode,
    st: mlp_fwd::Storage,
    cull: &Cull,
) -> Result<(RenderOutput, Evaluated), TwinError> {
    let robust = mode == NumericMode::Robust;
    let cfg = &model.config;
    let bounded = cfg.background.colour();
    let n_levels = model.levels.len();
    let mut evals = vec![[0u64; 2]; n_levels];
    let mut flags: Evaluated = vec![Vec::with_capacity(rays.len()); n_levels];
    let mut levels: Vec<LevelOutput> = (0..n_levels)
        .map(|m| LevelOutput {
            n_rays: rays.len(),
            n_samples: cfg.samples_at(m),
            ..Default::default()
        })
        .collect();
    for r in 0..rays.len() {
        let (o, d) = (to64(rays.origin[r]), to64(rays.dir[r]));
        let near = rays.min_depth[r] as f64;
        let far = if robust {
            sphere::intersect_sphere_robust(o, d)
        } else {
            sphere::intersect_sphere(o, d)
        }
        .ok_or(TwinError::OutsideSphere { index: r })?;
        let d_norm = super::norm(d);
        let viewdir = d.map(|x| x / d_norm);
        let n0 = cfg.cascade_samples[0];
        let mut fg_z = sample::fg_uniform(near, if robust { far.max(near) } else { far }, n0);
        let mut bg_z: Vec<f64> = sample::torch_linspace_f32(0.0, 1.0, n0)
            .into_iter()
            .map(f64::from)
            .collect();
        for (m, level) in model.levels.iter().enumerate() {
            let last = m + 1 == n_levels;
            let adaptive = last && m > 0 && cull.adaptive > 0.0;
            if m > 0 {
                let draws = adaptive.then_some(cull.adaptive);
                (fg_z, bg_z) = resample(
                    &levels[m - 1],
                    r,
                    &fg_z,
                    &bg_z,
                    cfg.cascade_samples[m],
                    draws,
                    robust,
                );
            }
            let stop = last && cull.stop_below > 0.0;
            let seg = cull.segment.max(1);
            let at = Sampling {
                cfg,
                st,
                cull,
                robust,
                m,
                last,
                adaptive,
                stop,
                seg,
                o,
                d,
                o32: rays.origin[r],
                d32: rays.dir[r],
                viewdir,
            };
            // Early ray termination's transmittance in front of the current segment.
            let mut t_dec = 1.0f64;
            let (fg_sigma, fg_rgb, fg_eval) = fg_samples(
                &at,
                &level.fg,
                &fg_z,
                (far, d_norm),
                &mut t_dec,
                &mut evals[m][0],
            );
            let f = if robust {
                composite_fwd::fg_robust(&fg_z, far, d_norm, &fg_sigma, &fg_rgb)
            } else {
                composite_fwd::fg(&fg_z, far, d_norm, &fg_sigma, &fg_rgb)
            };
            let spent =
                m + 1 == n_levels && cull.spent_below > 0.0 && f.bg_lambda < cull.spent_below;
            let skip_bg = bounded.is_some() || spent;
            let (bg_sigma, bg_rgb, bg_eval) =
                bg_samples(&at, &level.bg, &bg_z, skip_bg, &mut t_dec, &mut evals[m][1]);
            let mut b = if robust {
                composite_fwd::bg_robust(&bg_z, &bg_sigma, &bg_rgb)
            } else {
                composite_fwd::bg(&bg_z, &bg_sigma, &bg_rgb)
            };
            if let Some(c) = bounded {
                // A bounded scene: the constant colour behind the foreground.
                b.rgb = c.map(f64::from);
            }
            push_ray(&mut levels[m], f, b, far, &fg_z, &bg_z);
            flags[m].push([fg_eval, bg_eval]);
        }
    }
    Ok((
        RenderOutput {
            levels,
            mlp_evals: evals,
        },
        flags,
    ))
}
