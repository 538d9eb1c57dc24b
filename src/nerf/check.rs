//! A frame's check: a stratified random subset of its pixels rendered exactly, and the
//! frame's error to the exact render estimated from it, with a one-sided bound.
//!
//! **The check.** A frame of N pixels is cut into n strata (a grid of ⌈√(n·w/h)⌉ columns by
//! as many rows as fill n, equal-area up to rounding); one pixel per stratum is drawn with a
//! generator keyed by the frame's index, so a re-run draws the same pixels. Those n rays are
//! rendered exactly ([`crate::nerf::fast::Knobs::exact`]) and compared with the same pixels of the approximate
//! frame: d_j = Σ_c (approx_c − exact_c)² / 3 is pixel j's squared error, and the frame's
//! mean squared error to the exact render (over all N pixels, what [`crate::metrics::psnr`]
//! measures against a full exact render) is estimated by m = mean d_j with standard error
//! se = s/√n · √(1 − n/N) (s the sample standard deviation; the finite-population factor makes
//! a subset of every pixel exact). That is the simple-random-sampling error, which
//! stratification with one draw per stratum can only lower: the bound is conservative in
//! that respect. It rests on the central limit theorem, i.e. on n being large for the tail of
//! the d_j: an error confined to fewer pixels than about N/n (a thin edge) can be missed
//! altogether, which no subset can rule out.

use crate::rays::{Camera, Rays};

/// One-sided 95 % quantile of the standard normal distribution.
pub const Z_95: f64 = 1.644_853_626_951_472_2;

/// Fewest pixels a frame's check takes (below that, the standard error is too coarse to
/// hold a budget of 45 dB on frames that keep it by less than a few dB).
pub const MIN_CHECK_RAYS: usize = 256;
/// Most pixels a frame's check takes.
pub const MAX_CHECK_RAYS: usize = 4096;
/// The share of a frame's time the check is sized to (before the bounds above).
pub const CHECK_SHARE: f64 = 0.05;

/// Pixels to check on a frame of `pixels` rendered `speedup` times faster than exactly: the
/// check renders its rays exactly, so CHECK_SHARE of the frame's time buys
/// CHECK_SHARE · pixels / speedup of them, within [`MIN_CHECK_RAYS`]..=[`MAX_CHECK_RAYS`] and
/// never more than the frame has.
pub fn check_rays_for(pixels: usize, speedup: f64) -> usize {
    let share = (CHECK_SHARE * pixels as f64 / speedup.max(1.0)).floor() as usize;
    share.clamp(MIN_CHECK_RAYS, MAX_CHECK_RAYS).min(pixels)
}

/// A 64-bit mix (splitmix64's finaliser): the pixel draws' generator.
fn mix(mut x: u64) -> u64 {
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
pub fn rays_at(camera: &Camera, pixels: &[(usize, f64)], min_depth: f32) -> Rays {
    let mut rays = Rays::default();
    for &(p, _) in pixels {
        let (o, d) = camera.ray(p % camera.width, p / camera.width);
        rays.origin.push(o);
        rays.dir.push(d);
        rays.min_depth.push(min_depth);
    }
    rays
}

/// A frame's error to the exact render, estimated from a subset of its pixels.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Estimate {
    /// Pixels checked.
    pub rays: usize,
    /// Estimated mean squared error (per channel) to the exact render.
    pub mse: f64,
    /// Its standard error.
    pub mse_se: f64,
    /// −10·log10(mse), dB (capped at [`crate::metrics::PSNR_IDENTICAL_DB`] where the subset
    /// matched exactly).
    pub psnr: f64,
    /// −10·log10(mse + z·se): the one-sided lower bound at the confidence of `z`.
    pub psnr_lower: f64,
}

fn db(mse: f64) -> f64 {
    if mse > 0.0 {
        (-10.0 * mse.log10()).min(crate::metrics::PSNR_IDENTICAL_DB)
    } else {
        crate::metrics::PSNR_IDENTICAL_DB
    }
}

/// Estimates a frame's MSE to the exact render from `approx` and `exact` colours at the
/// pixels of [`stratified_pixels`] (their `weights`, summing to 1) of a frame of `pixels`
/// pixels (see the module doc), with bound multiplier `z`.
pub fn estimate(
    approx: &[[f64; 3]],
    exact: &[[f64; 3]],
    weights: &[f64],
    pixels: usize,
    z: f64,
) -> Estimate {
    let n = approx.len().min(exact.len()).min(weights.len());
    let d: Vec<f64> = approx
        .iter()
        .zip(exact)
        .map(|(a, e)| (0..3).map(|c| (a[c] - e[c]).powi(2)).sum::<f64>() / 3.0)
        .take(n)
        .collect();
    let w = &weights[..n];
    let wsum: f64 = w.iter().sum::<f64>().max(f64::MIN_POSITIVE);
    // The weighted mean (each draw stands for its cell), and the variance of a weighted mean
    // of independent draws, Σ w_j² (d_j − m)² · n/(n − 1), which one draw per stratum can
    // only overstate.
    let mean = d.iter().zip(w).map(|(x, w)| w * x).sum::<f64>() / wsum;
    let bessel = if n > 1 {
        n as f64 / (n - 1) as f64
    } else {
        0.0
    };
    let var_mean = d
        .iter()
        .zip(w)
        .map(|(x, w)| (w / wsum).powi(2) * (x - mean).powi(2))
        .sum::<f64>()
        * bessel;
    let fpc = (1.0 - n as f64 / pixels.max(n).max(1) as f64).max(0.0);
    let se = (var_mean * fpc).sqrt();
    // Squared errors are skewed to the right (most pixels near zero, a few large), and a mean
    // of skewed draws falls below the truth more often than a normal one: Johnson's (1978)
    // correction moves the bound up by μ₃ / (6 σ² n), μ₃ and σ² the draws' third and second
    // central moments.
    let moment = |k: i32| {
        d.iter()
            .zip(w)
            .map(|(x, w)| w / wsum * (x - mean).powi(k))
            .sum::<f64>()
    };
    let (m2, m3) = (moment(2), moment(3));
    let skew = if m2 > 0.0 && n > 2 {
        (m3 / (6.0 * m2 * n as f64)).max(0.0) * fpc
    } else {
        0.0
    };
    Estimate {
        rays: n,
        mse: mean,
        mse_se: se,
        psnr: db(mean),
        psnr_lower: db(mean + skew + z * se),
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

    /// A synthetic frame: most pixels exact, an error concentrated in a region (the case a
    /// first-frames probe misses), the whole frame's true MSE known.
    fn frame(w: usize, h: usize, seed: u64) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
        let mut s = seed;
        let mut next = || {
            s = mix(s);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let exact: Vec<[f64; 3]> = (0..w * h).map(|_| [next(), next(), next()]).collect();
        let approx = exact
            .iter()
            .enumerate()
            .map(|(i, e)| {
                let (u, v) = (i % w, i / w);
                let err = if u > w / 2 && v > h / 3 {
                    0.02 * (next() - 0.3)
                } else {
                    0.001 * (next() - 0.5)
                };
                [e[0] + err, e[1] - err, e[2] + 0.5 * err]
            })
            .collect();
        (approx, exact)
    }

    #[test]
    fn the_bound_covers_the_true_error_at_its_confidence() {
        let (w, h) = (96, 72);
        let (mut covered, mut calibrated, mut within_1db, trials) = (0, 0, 0, 400);
        for t in 0..trials {
            let (approx, exact) = frame(w, h, 1000 + t);
            let truth = -10.0 * {
                let se: f64 = approx
                    .iter()
                    .zip(&exact)
                    .map(|(a, e)| (0..3).map(|c| (a[c] - e[c]).powi(2)).sum::<f64>())
                    .sum();
                (se / (3 * w * h) as f64).log10()
            };
            let at = stratified_pixels(w, h, 256, t);
            let a: Vec<_> = at.iter().map(|&(p, _)| approx[p]).collect();
            let e: Vec<_> = at.iter().map(|&(p, _)| exact[p]).collect();
            let wt: Vec<_> = at.iter().map(|&(_, w)| w).collect();
            let est = estimate(&a, &e, &wt, w * h, Z_95);
            covered += usize::from(est.psnr_lower <= truth);
            // The standard error is calibrated: the two-sided 95 % interval holds the truth.
            let true_mse = 10f64.powf(-truth / 10.0);
            calibrated += usize::from((est.mse - true_mse).abs() <= 1.96 * est.mse_se);
            within_1db += usize::from((est.psnr - truth).abs() <= 1.0);
        }
        // 95 %: at least 93 % of trials (400 trials: binomial sd ≈ 1.1 %).
        assert!(
            covered as f64 >= 0.93 * trials as f64,
            "one-sided bound covered {covered}/{trials}"
        );
        assert!(
            calibrated as f64 >= 0.93 * trials as f64,
            "two-sided interval covered {calibrated}/{trials}"
        );
        eprintln!("256 of 6,912 pixels: bound covered {covered}/{trials}, interval {calibrated}/{trials}, estimate within 1 dB {within_1db}/{trials}");
    }

    #[test]
    fn a_check_of_every_pixel_is_exact_and_an_identical_frame_is_capped() {
        let (approx, exact) = frame(8, 6, 1);
        let all = stratified_pixels(8, 6, 100, 0);
        assert_eq!(all.len(), 48);
        let wt: Vec<f64> = all.iter().map(|d| d.1).collect();
        let est = estimate(&approx, &exact, &wt, 48, Z_95);
        assert_eq!(est.mse_se, 0.0);
        assert_eq!(est.psnr, est.psnr_lower);
        let same = estimate(&exact, &exact, &wt, 48, Z_95);
        assert_eq!(same.psnr, crate::metrics::PSNR_IDENTICAL_DB);
    }

    #[test]
    fn the_check_is_sized_to_its_share_within_bounds() {
        assert_eq!(check_rays_for(96 * 72, 2.6), MIN_CHECK_RAYS);
        assert_eq!(check_rays_for(1280 * 720, 2.0), MAX_CHECK_RAYS);
        assert_eq!(
            check_rays_for(1920 * 1080, 40.0),
            (0.05 * 1920.0 * 1080.0 / 40.0) as usize
        );
        assert_eq!(check_rays_for(100, 1.0), 100);
    }
}
