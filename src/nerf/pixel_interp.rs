//! `--pixel-interp TOL`: a frame rendered on a lattice of every other pixel, and the pixels
//! between lattice pixels that agree filled in by their mean instead of rendered.
//!
//! **Definition.** In a `w`×`h` frame, a coordinate x is *between* when it is odd and x + 1 < w
//! (likewise y). A pixel with neither coordinate between is a *lattice* pixel (every even x and
//! y, and the last column or row where the size is even): it is rendered. Any other pixel
//! lies between two lattice pixels along each of its between axes — two *corners* (x ± 1, or
//! y ± 1) or four (both). Its *neighbourhood* is its corners and, for each corner, the lattice
//! pixel one lattice step further out along each between axis (x ∓ 3 beside x ∓ 1, and so on,
//! where inside the frame). Where every colour channel and the foreground opacity span at
//! most TOL over the neighbourhood, the pixel is the mean of its corners in every per-ray
//! output (colour, foreground and background colour, depths, λ, opacity, far bound); elsewhere
//! it is rendered. Only lattice values decide, so the frame is [`interpolate`] of the full
//! render with the same options (the twin; tested bit for bit on the GPU): rendered pixels are
//! the full render's pixels, and a filled pixel is the mean of its corners' values. The
//! per-sample arrays (`render-rays --debug`) are not filled.
//!
//! **What it costs.** There is no error bound: a feature thinner than the lattice step that
//! neither the corners nor the next lattice pixels see is smoothed away. A checked job
//! ([`crate::nerf::job`]) measures every interpolated frame against exact pixels like any other
//! approximate frame, and renders it again without interpolation where the bound misses the
//! budget. Measured on the official-trained built-in-scene model's 8 test views at 96x72 (16+32;
//! docs/PERFORMANCE.md, `examples/pixel_interp_study.rs`): over the probe's usual set (early
//! stop, the grids, per-ray importance counts at 32) TOL 0.08 renders 51–55 % of the pixels
//! and costs 0.5–2.5 dB of PSNR to exact, the frames at 50.9–55.8 dB.

use crate::nerf::check::rays_at;
use crate::nerf::{RenderError, RenderOptions, Renderer};
use crate::output::{LevelOutput, RenderOutput};
use crate::rays::Camera;

/// The tolerance `--fast` uses (colour and opacity span over a pixel's neighbourhood).
pub const DEFAULT_TOL: f32 = 0.08;

/// How one pixel of an interpolated frame gets its value.
#[derive(Clone, Debug, PartialEq)]
pub enum Fill {
    /// Rendered in the first pass.
    Lattice,
    /// Rendered in the second pass: its neighbourhood spans more than the tolerance.
    Render,
    /// The mean of these lattice pixels (two or four, row-major indices).
    Mean(Corners),
}

/// A filled pixel's corners: two or four, held inline (a 1280x720 frame has ~700,000 of them).
pub type Corners = smallvec::SmallVec<[usize; 4]>;

fn between(v: usize, n: usize) -> bool {
    v % 2 == 1 && v + 1 < n
}

/// The lattice pixels of a `w`×`h` frame (row-major, ascending).
pub fn lattice(w: usize, h: usize) -> Vec<usize> {
    (0..w * h)
        .filter(|&p| !between(p % w, w) && !between(p / w, h))
        .collect()
}

/// What every non-lattice pixel of a `w`×`h` frame becomes, given the lattice pixels' colour
/// and foreground opacity (`value(p)` for lattice `p`) and the tolerance (see the module).
pub fn decide(w: usize, h: usize, tol: f64, value: impl Fn(usize) -> ([f64; 3], f64)) -> Vec<Fill> {
    let mut fills = Vec::with_capacity(w * h);
    for p in 0..w * h {
        let (x, y) = (p % w, p / w);
        let (bx, by) = (between(x, w), between(y, h));
        if !bx && !by {
            fills.push(Fill::Lattice);
            continue;
        }
        let xs: &[usize] = &if bx { [x - 1, x + 1] } else { [x, x] }[..if bx { 2 } else { 1 }];
        let ys: &[usize] = &if by { [y - 1, y + 1] } else { [y, y] }[..if by { 2 } else { 1 }];
        let mut corners = Corners::new();
        // Corners and their next lattice pixels out: at most 4 + 4·2.
        let mut hood = smallvec::SmallVec::<[usize; 12]>::new();
        for &cy in ys {
            for &cx in xs {
                corners.push(cy * w + cx);
                hood.push(cy * w + cx);
                // One lattice step further out, away from the pixel.
                if bx {
                    if cx < x && cx >= 2 {
                        hood.push(cy * w + cx - 2);
                    } else if cx > x && cx + 2 < w {
                        hood.push(cy * w + cx + 2);
                    }
                }
                if by {
                    if cy < y && cy >= 2 {
                        hood.push((cy - 2) * w + cx);
                    } else if cy > y && cy + 2 < h {
                        hood.push((cy + 2) * w + cx);
                    }
                }
            }
        }
        let mut lo = [f64::INFINITY; 4];
        let mut hi = [f64::NEG_INFINITY; 4];
        let mut finite = true;
        for &q in &hood {
            let (c, o) = value(q);
            for (k, v) in [c[0], c[1], c[2], o].into_iter().enumerate() {
                finite &= v.is_finite();
                lo[k] = lo[k].min(v);
                hi[k] = hi[k].max(v);
            }
        }
        // A value that is not finite renders the pixel (min and max would skip a NaN).
        let smooth = finite && (0..4).all(|k| hi[k] - lo[k] <= tol);
        fills.push(if smooth {
            Fill::Mean(corners)
        } else {
            Fill::Render
        });
    }
    fills
}

/// The per-ray outputs of `src`'s ray `i` written to `dst`'s ray `p` (`dst` full-sized).
fn put(dst: &mut LevelOutput, p: usize, src: &LevelOutput, i: usize) {
    dst.rgb[p] = src.rgb[i];
    dst.fg_rgb[p] = src.fg_rgb[i];
    dst.bg_rgb[p] = src.bg_rgb[i];
    dst.fg_depth[p] = src.fg_depth[i];
    dst.bg_depth[p] = src.bg_depth[i];
    dst.bg_lambda[p] = src.bg_lambda[i];
    dst.fg_weights_sum[p] = src.fg_weights_sum[i];
    if !src.fg_z_max.is_empty() {
        dst.fg_z_max[p] = src.fg_z_max[i];
    }
}

/// Pixel `p` of `l` as the mean of `corners` in every per-ray output.
fn mean_into(l: &mut LevelOutput, p: usize, corners: &[usize]) {
    let n = corners.len() as f64;
    let m3 = |v: &[[f64; 3]]| {
        let mut s = [0.0; 3];
        for &q in corners {
            for k in 0..3 {
                s[k] += v[q][k];
            }
        }
        s.map(|x| x / n)
    };
    let m1 = |v: &[f64]| corners.iter().map(|&q| v[q]).sum::<f64>() / n;
    l.rgb[p] = m3(&l.rgb);
    l.fg_rgb[p] = m3(&l.fg_rgb);
    l.bg_rgb[p] = m3(&l.bg_rgb);
    l.fg_depth[p] = m1(&l.fg_depth);
    l.bg_depth[p] = m1(&l.bg_depth);
    l.bg_lambda[p] = m1(&l.bg_lambda);
    l.fg_weights_sum[p] = m1(&l.fg_weights_sum);
    if !l.fg_z_max.is_empty() {
        l.fg_z_max[p] = m1(&l.fg_z_max);
    }
}

fn sized(n: usize, n_samples: usize, with_far: bool) -> LevelOutput {
    LevelOutput {
        n_rays: n,
        n_samples,
        rgb: vec![[0.0; 3]; n],
        fg_rgb: vec![[0.0; 3]; n],
        bg_rgb: vec![[0.0; 3]; n],
        fg_depth: vec![0.0; n],
        bg_depth: vec![0.0; n],
        bg_lambda: vec![0.0; n],
        fg_weights_sum: vec![0.0; n],
        fg_z_max: if with_far { vec![0.0; n] } else { Vec::new() },
        ..Default::default()
    }
}

/// The twin: the interpolated frame of `full`, a complete render (row-major, `w`×`h`), and
/// the number of pixels a render by [`render`] would have rendered.
pub fn interpolate(full: &LevelOutput, w: usize, h: usize, tol: f32) -> (LevelOutput, usize) {
    let fills = decide(w, h, tol as f64, |p| (full.rgb[p], full.fg_weights_sum[p]));
    let mut l = sized(w * h, full.n_samples, !full.fg_z_max.is_empty());
    let mut rendered = 0;
    for (p, f) in fills.iter().enumerate() {
        if !matches!(f, Fill::Mean(_)) {
            put(&mut l, p, full, p);
            rendered += 1;
        }
    }
    for (p, f) in fills.iter().enumerate() {
        if let Fill::Mean(c) = f {
            mean_into(&mut l, p, c);
        }
    }
    (l, rendered)
}

/// Renders `cam`'s frame with `opts` under interpolation at `tol`: the lattice, then the
/// pixels [`decide`] says to render, the rest filled in. The last level only (where `opts`
/// asks for every level, the earlier ones are not returned); `mlp_evals` holds both passes,
/// so [`RenderOutput::mlp_evals_per_ray`] is per pixel of the frame. `progress(done, total)`
/// counts rays over both passes.
pub fn render(
    r: &mut Renderer,
    cam: &Camera,
    min_depth: f32,
    opts: &RenderOptions,
    tol: f32,
    progress: &dyn Fn(usize, usize),
) -> Result<(RenderOutput, usize), RenderError> {
    let (w, h) = (cam.width, cam.height);
    let first = lattice(w, h);
    let rays = rays_at(cam, first.iter().copied(), min_depth);
    crate::nerf::check_rays(&rays)?;
    let n1 = first.len();
    let mut a = r.render_with_progress(&rays, opts, &|d, _| progress(d, w * h))?;
    let la = a.levels.pop().ok_or(RenderError::NoLevel)?;
    let mut l = sized(w * h, la.n_samples, !la.fg_z_max.is_empty());
    for (i, &p) in first.iter().enumerate() {
        put(&mut l, p, &la, i);
    }
    let fills = decide(w, h, tol as f64, |p| (l.rgb[p], l.fg_weights_sum[p]));
    let second: Vec<usize> = (0..w * h).filter(|&p| fills[p] == Fill::Render).collect();
    let mut evals = a.mlp_evals;
    if !second.is_empty() {
        let rays = rays_at(cam, second.iter().copied(), min_depth);
        crate::nerf::check_rays(&rays)?;
        let n2 = second.len();
        let mut b = r.render_with_progress(&rays, opts, &|d, _| progress(n1 + d, n1 + n2))?;
        let lb = b.levels.pop().ok_or(RenderError::NoLevel)?;
        for (i, &p) in second.iter().enumerate() {
            put(&mut l, p, &lb, i);
        }
        for (e, f) in evals.iter_mut().zip(&b.mlp_evals) {
            e[0] += f[0];
            e[1] += f[1];
        }
    }
    for (p, f) in fills.iter().enumerate() {
        if let Fill::Mean(c) = f {
            mean_into(&mut l, p, c);
        }
    }
    Ok((
        RenderOutput {
            levels: vec![l],
            mlp_evals: evals,
        },
        n1 + second.len(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A frame whose colour is `f(x, y)` on every channel, opacity 0.
    fn frame(w: usize, h: usize, f: impl Fn(usize, usize) -> f64) -> LevelOutput {
        let mut l = sized(w * h, 1, false);
        for p in 0..w * h {
            let v = f(p % w, p / w);
            l.rgb[p] = [v; 3];
        }
        l
    }

    #[test]
    fn the_lattice_is_every_even_pixel_and_the_last_row_and_column_of_an_even_size() {
        assert_eq!(lattice(5, 3), vec![0, 2, 4, 10, 12, 14]);
        // 4 wide: x = 3 is odd but has no right neighbour, so it is rendered.
        assert_eq!(lattice(4, 2), vec![0, 2, 3, 4, 6, 7]);
    }

    #[test]
    fn a_linear_ramp_is_filled_exactly_and_a_step_is_rendered() {
        let (w, h) = (9, 7);
        let ramp = frame(w, h, |x, y| 0.01 * x as f64 + 0.005 * y as f64);
        let (l, rendered) = interpolate(&ramp, w, h, 0.08);
        assert_eq!(rendered, lattice(w, h).len());
        for p in 0..w * h {
            assert!((l.rgb[p][0] - ramp.rgb[p][0]).abs() < 1e-12, "pixel {p}");
        }
        // A step of 0.5 between x = 4 and 5: every pixel whose neighbourhood crosses it renders.
        let step = frame(w, h, |x, _| if x <= 4 { 0.0 } else { 0.5 });
        let fills = decide(w, h, 0.08, |p| (step.rgb[p], 0.0));
        for y in 0..h {
            for x in [3, 5, 7] {
                let f = &fills[y * w + x];
                // x = 3: corners 2 and 4, one further out 0 and 6 (6 is across the step).
                assert_eq!(*f, Fill::Render, "({x}, {y})");
            }
            assert!(matches!(fills[y * w + 1], Fill::Mean(_)), "(1, {y})");
        }
        let (l, _) = interpolate(&step, w, h, 0.08);
        for p in 0..w * h {
            assert_eq!(l.rgb[p], step.rgb[p], "pixel {p}: a step is kept sharp");
        }
    }

    #[test]
    fn opacity_alone_can_refuse_a_pixel_and_nan_is_rendered() {
        let (w, h) = (5, 5);
        let flat = frame(w, h, |_, _| 0.3);
        let fills = decide(w, h, 0.08, |p| {
            (flat.rgb[p], if p % w < 2 { 0.0 } else { 1.0 })
        });
        assert_eq!(fills[w + 1], Fill::Render);
        let fills = decide(w, h, 0.08, |p| {
            (if p == 0 { [f64::NAN; 3] } else { flat.rgb[p] }, 0.0)
        });
        assert_eq!(fills[1], Fill::Render);
        // (3, 1) has (0, 0) one step further out; (3, 3) does not.
        assert_eq!(fills[w + 3], Fill::Render);
        assert_eq!(
            fills[3 * w + 3],
            Fill::Mean(Corners::from_slice(&[12, 14, 22, 24]))
        );
    }
}
