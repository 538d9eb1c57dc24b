//! The official deterministic two-level render (`render_single_image` → `NerfNet.forward` per
//! level) on the CPU twin's stages, in f64.

use super::{composite, encode, mlp, sample, sphere, to64};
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
    /// Early ray termination in the last level (0: off): its samples in segments of `segment`
    /// per ray, near to far (foreground, then background); a segment is left out when the
    /// ray's transmittance in front of it is below this. That transmittance is the product of
    /// the evaluated samples' factors as the compositing has them (official: 1 − α + TINY,
    /// robust: exp(−τ)), the foreground's carried into the background (glsl/composite/march.comp).
    pub stop_below: f64,
    /// Samples per segment (with `stop_below`).
    pub segment: usize,
    /// Density lattices of the levels before the last (empty: none): level m takes its
    /// foreground σ from `coarse_lattice[m]` (trilinear, at every sample; no MLP, rgb = 0; the
    /// grid does not apply there), so the lattice places the last level's samples
    /// ([`crate::nerf::lattice::DensityLattice`]).
    pub coarse_lattice: &'a [crate::nerf::lattice::DensityLattice],
    /// Per-ray importance counts in the last level (0: off): a volume's ray draws a subset of
    /// the level's `n` importance samples ([`adaptive_draws`]: between w = ⌈adaptive·c⌉ and
    /// 2w of them, every s-th of the exact render's), `c` its share of the ray's colour at
    /// the level before (fg: Σ w_fg; bg: bg_lambda·Σ w_bg); the other slots repeat the ray's
    /// first sample of the level before, and samples whose interval is empty get no MLP work
    /// (α = 0 there anyway).
    pub adaptive: f64,
}

/// Per-ray importance counts: of a level's `n` importance samples (u = linspace(0, 1, n)[i]),
/// a volume whose share of the ray's colour is `c` draws `(count, stride, offset)`: the
/// samples i = offset + j·stride, j < count. With w = ⌈adaptive·c⌉: all of them where w ≥ n
/// (or NaN), none where w = 0, else s the largest power of two with w·s ≤ n, offset (s − 1)/2
/// and every s-th from there (count between w and 2w). A subset of the exact render's
/// samples, not new ones: a volume whose w exceeds n/2 keeps them all (its render is the
/// exact one), and the others keep evenly spaced quantiles of the same pdf. (Drawing
/// linspace(0, 1, w) instead moves every sample of an opaque surface a little, and its colour
/// with them: on the official-trained built-in-scene model that put 93 % of a view's squared
/// error in 1 % of its pixels, the rays whose coarse opacity was 0.92–0.96.)
pub fn adaptive_draws(adaptive: f64, c: f64, n: usize) -> (usize, usize, usize) {
    let want = if c < 0.0 { 0.0 } else { (adaptive * c).ceil() };
    if !(want < n as f64) {
        return (n, 1, 0);
    }
    let w = want as usize;
    if w == 0 {
        return (0, 1, 0);
    }
    let mut stride = 1;
    while w * stride * 2 <= n {
        stride *= 2;
    }
    let offset = (stride - 1) / 2;
    (n.saturating_sub(offset).div_ceil(stride), stride, offset)
}

/// One sample's transmittance factor, as the compositing has it (σ ≥ 0 after activation).
fn trans_factor(sigma: f64, dist: f64, robust: bool) -> f64 {
    if robust {
        let tau = if dist > 0.0 && sigma > 0.0 {
            sigma * dist
        } else {
            0.0
        };
        (-tau).exp()
    } else {
        1.0 - (1.0 - (-sigma * dist).exp()) + 1e-6
    }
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
    Ok(render_culled_flags(model, rays, mode, st, cull)?.0)
}

/// Which samples a render evaluated: per level, per ray, [foreground (as `fg_z_vals`),
/// background (as `bg_z_vals`, ascending 1/r)].
pub type Evaluated = Vec<Vec<[Vec<bool>; 2]>>;

/// A level's depths after the previous level's: its importance samples drawn from `prev`'s
/// weights of ray `r` (fg and bg), merged with the previous depths. `draws`: per-ray importance
/// counts at this K (a subset of the exact render's u, the other slots repeating the first
/// previous depth); None: all `n_new` of them.
fn resample(
    prev: &LevelOutput,
    r: usize,
    fg_z: &[f64],
    bg_z: &[f64],
    n_new: usize,
    draws: Option<f64>,
    robust: bool,
) -> (Vec<f64>, Vec<f64>) {
    // The u of the drawn samples: every stride-th of the exact render's.
    let u = |c: f64| -> Vec<f64> {
        let (count, stride, offset) = match draws {
            Some(k) => adaptive_draws(k, c, n_new),
            None => (n_new, 1, 0),
        };
        sample::torch_linspace_f32(0.0, 1.0, n_new)
            .into_iter()
            .skip(offset)
            .step_by(stride)
            .take(count)
            .map(f64::from)
            .collect()
    };
    let fw = &prev.fg_weights[r];
    let fg_share: f64 = fw.iter().sum();
    let uf = u(fg_share);
    let mut fs = sample::sample_pdf(&sample::midpoints(fg_z), &fw[1..fw.len() - 1], &uf);
    fs.resize(n_new, fg_z[0]);
    // Official quirk: the flipped bg weights are paired with ascending bins; robust mode
    // un-flips them first.
    let mut bw = prev.bg_weights[r].clone();
    let bg_share = prev.bg_lambda[r] * bw.iter().sum::<f64>();
    let ub = u(bg_share);
    if robust {
        bw.reverse();
    }
    let mut bs = sample::sample_pdf(&sample::midpoints(bg_z), &bw[1..bw.len() - 1], &ub);
    bs.resize(n_new, bg_z[0]);
    (
        sample::sorted_union(fg_z, &fs),
        sample::sorted_union(bg_z, &bs),
    )
}

/// Multiplies `t` by the foreground samples `range`'s factors of the transmittance (early ray
/// termination), one after another.
fn fg_factor(
    t: &mut f64,
    range: std::ops::Range<usize>,
    fg_z: &[f64],
    fg_sigma: &[f64],
    far: f64,
    d_norm: f64,
    robust: bool,
) {
    let n_s = fg_z.len();
    for j in range {
        let next = if j + 1 < n_s { fg_z[j + 1] } else { far };
        *t *= trans_factor(fg_sigma[j], d_norm * (next - fg_z[j]), robust);
    }
}

/// Multiplies `t` by the background samples `range`'s factors of the transmittance (near to
/// far: position j is `bg_z[n − 1 − j]`; early ray termination), one after another.
fn bg_factor(
    t: &mut f64,
    range: std::ops::Range<usize>,
    bg_z: &[f64],
    bg_sigma: &[f64],
    robust: bool,
) {
    let nb = bg_z.len();
    for jj in range {
        let ii = nb - 1 - jj;
        let dist = if jj + 1 < nb {
            bg_z[ii] - bg_z[ii - 1]
        } else {
            1e10
        };
        *t *= if robust && jj + 1 == nb {
            if bg_sigma[ii] > 0.0 {
                0.0
            } else {
                1.0
            }
        } else {
            trans_factor(bg_sigma[ii], dist, robust)
        };
    }
}

/// Appends ray `r`'s results at a level to `out` (Eq. 4: fg + bg_lambda · bg).
fn push_ray(
    out: &mut LevelOutput,
    f: composite::FgComposite,
    b: composite::BgComposite,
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
    st: mlp::Storage,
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
        let (rgb, sigma, evaluated) = if stop && *t_dec < cull.stop_below {
            ([0.0; 3], 0.0, false)
        } else if let Some(lat) = cull.coarse_lattice.get(m).filter(|_| !last) {
            ([0.0; 3], lat.at(p32), false)
        } else if adaptive && i + 1 < n_s && fg_z[i] == fg_z[i + 1] {
            // An empty interval.
            ([0.0; 3], 0.0, false)
        } else if cull.grid.is_some_and(|g| !g.occupied(m, p32)) {
            ([0.0; 3], 0.0, false)
        } else {
            let p = [o[0] + z * d[0], o[1] + z * d[1], o[2] + z * d[2]];
            *evals += 1;
            let (rgb, s) = eval(net, cfg, Volume::Fg, &p, viewdir, st);
            (rgb, s, true)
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
        let p4 = if robust {
            sphere::depth2pts_outside_robust(o, d, z)
        } else {
            sphere::depth2pts_outside(o, d, z).0
        };
        let empty = cull
            .grid
            .is_some_and(|g| !g.bg_occupied(m, p4.map(|v| v as f32)));
        // An empty interval: [bg_z[i − 1], bg_z[i]] in 1/r.
        let empty = empty || (adaptive && i > 0 && bg_z[i] == bg_z[i - 1]);
        if skip || empty || (stop && *t_dec < cull.stop_below) {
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
    st: mlp::Storage,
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
                composite::fg_robust(&fg_z, far, d_norm, &fg_sigma, &fg_rgb)
            } else {
                composite::fg(&fg_z, far, d_norm, &fg_sigma, &fg_rgb)
            };
            let spent =
                m + 1 == n_levels && cull.spent_below > 0.0 && f.bg_lambda < cull.spent_below;
            let skip_bg = bounded.is_some() || spent;
            let (bg_sigma, bg_rgb, bg_eval) =
                bg_samples(&at, &level.bg, &bg_z, skip_bg, &mut t_dec, &mut evals[m][1]);
            let mut b = if robust {
                composite::bg_robust(&bg_z, &bg_sigma, &bg_rgb)
            } else {
                composite::bg(&bg_z, &bg_sigma, &bg_rgb)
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

#[cfg(test)]
mod tests {
    use super::adaptive_draws;

    /// The drawn samples are a subset of the exact render's, between w and 2w of them, all of
    /// them where 2w > n, none where c = 0, spread over the whole of u.
    #[test]
    fn adaptive_draws_are_a_subset_of_w_to_2w_exact_samples() {
        for n in [1usize, 2, 5, 16, 32, 48, 128] {
            for k in [1.0, 8.0, 16.0, 32.0, 64.0] {
                for step in 0..=100 {
                    let c = step as f64 / 100.0;
                    let (count, stride, offset) = adaptive_draws(k, c, n);
                    let w = (k * c).ceil() as usize;
                    let last = offset + count.saturating_sub(1) * stride;
                    assert!(count == 0 || last < n, "n {n} K {k} c {c}: index {last}");
                    if w == 0 {
                        assert_eq!(count, 0, "n {n} K {k} c {c}");
                    } else if 2 * w > n {
                        assert_eq!((count, stride, offset), (n, 1, 0), "n {n} K {k} c {c}");
                    } else {
                        assert!(stride.is_power_of_two() && w * stride <= n && 2 * w * stride > n);
                        assert!((w..=2 * w).contains(&count), "n {n} K {k} c {c}: {count}");
                        // Evenly spread: the first and the last gap to the ends under a stride.
                        assert!(
                            offset < stride && n - 1 - last < stride,
                            "n {n} K {k} c {c}"
                        );
                    }
                }
            }
        }
        assert_eq!(adaptive_draws(32.0, f64::NAN, 32), (32, 1, 0));
        assert_eq!(adaptive_draws(32.0, 0.25, 32), (8, 4, 1)); // u index 1, 5, …, 29
    }
}
