//! Which pixels a check renders exactly: uniform strata (the probe's, [`stratified_pixels`]),
//! and the frame check's draw, strata of a density that leans on where the approximate render
//! has edges ([`edge_proxy`], [`proxy_draws`]).

use crate::rays::{Camera, Rays};

/// A 64-bit mix (splitmix64's finaliser): the pixel draws' generator.
pub(crate) fn mix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// About `n` distinct pixels of a `width`×`height` image, one per cell of a grid of
/// ⌈√(n·w/h)⌉ columns and ⌈n/columns⌉ rows (so a few more than `n` where the grid does not
/// divide it), drawn uniformly within each cell with `seed`: `(row-major index, weight)`, the
/// weight being the cell's share of the image (cells differ by a pixel row or column, and a
/// draw stands for its cell). Every pixel, each of weight 1/N, when `n` ≥ the image; none when
/// `n` is 0. Sorted by pixel.
pub fn stratified_pixels(width: usize, height: usize, n: usize, seed: u64) -> Vec<(usize, f64)> {
    let total = width * height;
    if n >= total {
        return (0..total).map(|p| (p, 1.0 / total as f64)).collect();
    }
    if n == 0 {
        return Vec::new();
    }
    // Columns × rows ≥ n, cells as square as the aspect allows, no more cells than pixels on
    // either axis.
    let cols = ((n as f64 * width as f64 / height as f64).sqrt().ceil() as usize).clamp(1, width);
    let rows = n.div_ceil(cols).clamp(1, height);
    let mut out = Vec::with_capacity(cols * rows);
    let mut state = mix(seed);
    let mut draw = |span: usize| {
        state = mix(state);
        // A multiply-shift draw in [0, span): bias below 2^-32 for the spans here.
        (((state >> 32) * span as u64) >> 32) as usize
    };
    for r in 0..rows {
        let (y0, y1) = (r * height / rows, (r + 1) * height / rows);
        for c in 0..cols {
            let (x0, x1) = (c * width / cols, (c + 1) * width / cols);
            if x1 > x0 && y1 > y0 {
                let (u, v) = (x0 + draw(x1 - x0), y0 + draw(y1 - y0));
                out.push((v * width + u, ((x1 - x0) * (y1 - y0)) as f64 / total as f64));
            }
        }
    }
    out.sort_unstable_by_key(|p| p.0);
    out
}

/// The rays of `camera` through `pixels` (row-major indices).
pub fn rays_at(camera: &Camera, pixels: impl IntoIterator<Item = usize>, min_depth: f32) -> Rays {
    let mut rays = Rays::default();
    for p in pixels {
        let (o, d) = camera.ray(p % camera.width, p / camera.width);
        rays.origin.push(o);
        rays.dir.push(d);
        rays.min_depth.push(min_depth);
    }
    rays
}

/// The share of a check's draw density placed by [`edge_proxy`]; the rest is uniform. A
/// defensive mixture: whatever the proxy, a pixel's density is at least (1 − PROXY_SHARE)/N,
/// so the estimate's variance is at most 1/(1 − PROXY_SHARE) = 2× a uniform draw's, and where
/// the proxy points at the error it is far less (measured on the official-trained built-in
/// scene's test views with the probe's set: 0.15–0.25× the uniform draw's variance). A share
/// of 0.9 was better there (bound at 95 % covering the truth in 93 % of 1,600 simulated checks
/// against 85 %) but worse on nerfpp's own model of the scene (95.4 % against 96.2 %; within
/// 1 dB 92 % against 97 %) and where the density lattice errs inside the object (77 % against
/// 79 %): `examples/check_coverage.rs`, docs/PERFORMANCE.md.
pub const PROXY_SHARE: f64 = 0.5;

/// The largest absolute difference between `v` at each pixel and at its 8 neighbours.
fn local_range(v: &[f64], width: usize, height: usize) -> Vec<f64> {
    (0..width * height)
        .map(|i| {
            let (x, y) = (i % width, i / width);
            let mut m = 0.0f64;
            for ny in y.saturating_sub(1)..(y + 2).min(height) {
                for nx in x.saturating_sub(1)..(x + 2).min(width) {
                    let d = (v[i] - v[ny * width + nx]).abs();
                    if d.is_finite() {
                        m = m.max(d);
                    }
                }
            }
            m
        })
        .collect()
}

/// Where a frame's approximations are likely to err, from the approximate render alone: at
/// each pixel, the largest difference to its 8 neighbours in foreground opacity plus the same
/// in mean colour. Silhouettes and colour edges are where a skipped or re-placed sample moves a
/// pixel most (on the official-trained built-in scene, the worst 0.1 % of a test view's pixels
/// held 37–80 % of its squared error, all on an object's silhouette). `fg_opacity` may be
/// empty (colour alone then).
pub fn edge_proxy(rgb: &[[f64; 3]], fg_opacity: &[f64], width: usize, height: usize) -> Vec<f64> {
    let n = width * height;
    let lum: Vec<f64> = (0..n)
        .map(|i| rgb.get(i).map_or(0.0, |c| (c[0] + c[1] + c[2]) / 3.0))
        .collect();
    let mut p = local_range(&lum, width, height);
    if fg_opacity.len() == n {
        for (p, o) in p.iter_mut().zip(local_range(fg_opacity, width, height)) {
            *p += o;
        }
    }
    p
}

/// The Hilbert curve's index of cell (x, y) of a 2^order × 2^order grid: consecutive indices
/// are neighbouring cells, so consecutive stretches of the curve are compact regions.
fn hilbert(order: u32, mut x: u64, mut y: u64) -> u64 {
    let n = 1u64 << order;
    let mut d = 0;
    let mut s = n / 2;
    while s > 0 {
        let rx = u64::from(x & s > 0);
        let ry = u64::from(y & s > 0);
        d += s * s * ((3 * rx) ^ ry);
        if ry == 0 {
            if rx == 1 {
                x = n - 1 - x;
                y = n - 1 - y;
            }
            std::mem::swap(&mut x, &mut y);
        }
        s /= 2;
    }
    d
}

/// The pixels of a `width`×`height` image along the Hilbert curve of the smallest
/// power-of-two square that holds it.
pub fn hilbert_order(width: usize, height: usize) -> Vec<usize> {
    let side = width.max(height).max(1).next_power_of_two();
    let order = side.trailing_zeros();
    let mut px: Vec<(u64, usize)> = (0..width * height)
        .map(|i| (hilbert(order, (i % width) as u64, (i / width) as u64), i))
        .collect();
    px.sort_unstable();
    px.into_iter().map(|p| p.1).collect()
}

/// [`hilbert_order`] of `width`×`height`, kept for the next call: a job checks every frame
/// (and each frame's second draw, and each fallback's) at one resolution, and the curve
/// (a sort of every pixel: 0.13 s at 1280x720 on this project's 2-core CPU) depends on
/// nothing else. One curve is kept, whatever the resolutions asked for.
fn curve(width: usize, height: usize) -> std::sync::Arc<[usize]> {
    use std::sync::{Arc, Mutex};
    type Kept = Option<(usize, usize, Arc<[usize]>)>;
    static KEPT: Mutex<Kept> = Mutex::new(None);
    let mut kept = KEPT.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    match &*kept {
        Some((w, h, order)) if (*w, *h) == (width, height) => order.clone(),
        _ => {
            let order: Arc<[usize]> = hilbert_order(width, height).into();
            *kept = Some((width, height, order.clone()));
            order
        }
    }
}

/// One pixel of a check and the density it was drawn with (the densities of a frame's pixels
/// sum to 1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Draw {
    pub pixel: usize,
    pub q: f64,
}

/// A check's pixels: one draw per stratum in stratum order (a pixel may be drawn by more than
/// one stratum), or, where `census`, every pixel of the frame once.
#[derive(Clone, Debug, PartialEq)]
pub struct CheckDraw {
    pub draws: Vec<Draw>,
    pub census: bool,
}

/// `n` pixels of a `width`×`height` frame for its check, drawn by [`Population::draw`] from a
/// population whose density puts [`PROXY_SHARE`] on `proxy`.
pub fn proxy_draws(width: usize, height: usize, n: usize, proxy: &[f64], seed: u64) -> CheckDraw {
    Population::new(width, height, proxy, PROXY_SHARE).draw(n, seed)
}

/// The pixels a frame's checks draw from, and with what density: q_i = (1 − s)/N + s·p_i/Σp
/// (share s, proxy p ≥ 0, uniform where it sums to nothing), laid along the Hilbert curve
/// ([`hilbert_order`]). Built once per frame: its first draw and a second one share it.
pub struct Population {
    /// The pixels in curve order and their running density.
    order: std::sync::Arc<[usize]>,
    running: Vec<f64>,
    density: Vec<f64>,
}

impl Population {
    pub fn new(width: usize, height: usize, proxy: &[f64], share: f64) -> Self {
        let total = width * height;
        let p = |i: usize| proxy.get(i).copied().filter(|v| v.is_finite() && *v > 0.0);
        let sum: f64 = (0..total).filter_map(p).sum();
        let s = if sum > 0.0 {
            share.clamp(0.0, 1.0)
        } else {
            0.0
        };
        let density: Vec<f64> = (0..total)
            .map(|i| {
                (1.0 - s) / total.max(1) as f64
                    + s * p(i).unwrap_or(0.0) / sum.max(f64::MIN_POSITIVE)
            })
            .collect();
        let order = curve(width, height);
        let mut acc = 0.0;
        let running = order
            .iter()
            .map(|&i| {
                acc += density[i];
                acc
            })
            .collect();
        Self {
            order,
            running,
            density,
        }
    }

    /// `n` strata of equal density over the frame, one pixel drawn per stratum (stratum k
    /// draws the pixel where the running density crosses (k + u_k)/n, u_k uniform from
    /// `seed`): probability-proportional-to-size sampling that is also stratified over the
    /// image. Every pixel where `n` ≥ the frame (`census`).
    pub fn draw(&self, n: usize, seed: u64) -> CheckDraw {
        let total = self.order.len();
        if n >= total {
            let q = 1.0 / total.max(1) as f64;
            return CheckDraw {
                draws: (0..total).map(|pixel| Draw { pixel, q }).collect(),
                census: true,
            };
        }
        let acc = self.running.last().copied().unwrap_or(0.0);
        let mut state = mix(seed ^ 0x5eed_c4ec_0000_0000);
        let draws = (0..n)
            .map(|k| {
                state = mix(state);
                let u = (k as f64 + (state >> 11) as f64 / (1u64 << 53) as f64) / n as f64 * acc;
                let at = self.running.partition_point(|&r| r <= u).min(total - 1);
                let pixel = self.order[at];
                Draw {
                    pixel,
                    q: self.density[pixel] / acc,
                }
            })
            .collect();
        CheckDraw {
            draws,
            census: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strata_cover_the_image_with_distinct_pixels() {
        for &(w, h, n) in &[
            (96, 72, 256),
            (1280, 720, 4096),
            (7, 3, 5),
            (1, 100, 10),
            (10, 10, 100),
            (10, 10, 1000),
        ] {
            let drawn = stratified_pixels(w, h, n, 3);
            let p: Vec<usize> = drawn.iter().map(|d| d.0).collect();
            assert!(
                p.len() >= n.min(w * h) && p.len() <= n.min(w * h) + w,
                "{w}x{h} n={n}: {}",
                p.len()
            );
            let share: f64 = drawn.iter().map(|d| d.1).sum();
            assert!((share - 1.0).abs() < 1e-12, "the cells tile the image");
            assert!(p.windows(2).all(|x| x[0] < x[1]), "distinct, sorted");
            assert!(p.iter().all(|&i| i < w * h));
            // Every quarter of the image gets about a quarter of the draws (strata, not luck).
            if n >= 64 && w >= 4 && h >= 4 {
                for (qx, qy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let k = p
                        .iter()
                        .filter(|&&i| (i % w) * 2 / w == qx && (i / w) * 2 / h == qy)
                        .count() as f64;
                    assert!(
                        (k / p.len() as f64 - 0.25).abs() < 0.08,
                        "{w}x{h}: quarter ({qx},{qy}) has {k}"
                    );
                }
            }
        }
        // The draw is keyed by the seed: the same frame draws the same pixels.
        assert_eq!(
            stratified_pixels(96, 72, 256, 5),
            stratified_pixels(96, 72, 256, 5)
        );
        assert_ne!(
            stratified_pixels(96, 72, 256, 5),
            stratified_pixels(96, 72, 256, 6)
        );
    }

    #[test]
    fn the_kept_curve_is_the_resolutions_own() {
        for (w, h) in [(96, 72), (7, 3), (96, 72), (72, 96), (96, 72)] {
            assert_eq!(&*curve(w, h), &hilbert_order(w, h)[..], "{w}x{h}");
        }
    }

    #[test]
    fn the_hilbert_order_visits_every_pixel_once_stepping_to_neighbours() {
        for (w, h) in [(1, 1), (4, 4), (16, 16), (96, 72), (7, 3)] {
            let o = hilbert_order(w, h);
            let mut seen = o.clone();
            seen.sort_unstable();
            assert_eq!(seen, (0..w * h).collect::<Vec<_>>(), "{w}x{h}");
            if w == h && w.is_power_of_two() {
                for s in o.windows(2) {
                    let (a, b) = ((s[0] % w, s[0] / w), (s[1] % w, s[1] / w));
                    assert_eq!(
                        a.0.abs_diff(b.0) + a.1.abs_diff(b.1),
                        1,
                        "{w}x{h}: {a:?} → {b:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn proxy_draws_follow_their_density_and_strata() {
        let (w, h) = (96, 72);
        let total = w * h;
        // A proxy that marks one column.
        let proxy: Vec<f64> = (0..total)
            .map(|i| f64::from(u8::from(i % w == 40)))
            .collect();
        let check = proxy_draws(w, h, 256, &proxy, 9);
        assert!(!check.census);
        assert_eq!(check.draws.len(), 256);
        let marked = (1.0 - PROXY_SHARE) / total as f64 + PROXY_SHARE / h as f64;
        let plain = (1.0 - PROXY_SHARE) / total as f64;
        for d in &check.draws {
            let want = if d.pixel % w == 40 { marked } else { plain };
            assert!(
                (d.q - want).abs() < 1e-12 * want.max(1.0),
                "pixel {}: q {}",
                d.pixel,
                d.q
            );
        }
        // Half the density sits on the column: half the strata draw from it (± a stratum
        // where the column's stretches begin and end).
        let on = check.draws.iter().filter(|d| d.pixel % w == 40).count();
        assert!(
            (on as i64 - 128).abs() <= 2 * h as i64 / 8 + 2,
            "{on} of 256 on the column"
        );
        // The same frame draws the same pixels; another draws others.
        assert_eq!(check, proxy_draws(w, h, 256, &proxy, 9));
        assert_ne!(check, proxy_draws(w, h, 256, &proxy, 10));
        // No proxy (or one that is all zero, or not finite): the uniform density.
        for p in [Vec::new(), vec![0.0; total], vec![f64::NAN; total]] {
            let u = proxy_draws(w, h, 256, &p, 1);
            assert!(u
                .draws
                .iter()
                .all(|d| (d.q - 1.0 / total as f64).abs() < 1e-15));
        }
    }

    #[test]
    fn the_edge_proxy_marks_edges_and_nothing_on_flat_colour() {
        let (w, h) = (8, 4);
        let rgb: Vec<[f64; 3]> = (0..w * h)
            .map(|i| if i % w < 4 { [0.0; 3] } else { [1.0; 3] })
            .collect();
        let op = vec![1.0; w * h];
        let p = edge_proxy(&rgb, &op, w, h);
        for (i, v) in p.iter().enumerate() {
            let want = if i % w == 3 || i % w == 4 { 1.0 } else { 0.0 };
            assert_eq!(*v, want, "pixel {i}");
        }
        let mut op2 = op.clone();
        op2[0] = 0.5;
        assert_eq!(edge_proxy(&rgb, &op2, w, h)[1], 0.5, "opacity edges count");
    }
}
