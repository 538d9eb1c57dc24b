//! A render job whose error budget holds frame by frame: every frame rendered with a set of
//! approximations ([`Knobs`]) checks itself against the exact render on a stratified random
//! subset of its pixels, and a frame whose bound falls below the budget is rendered again with
//! the next milder set, ultimately exactly.
//!
//! **The check.** A frame of N pixels is cut into n strata (a grid of ⌈√(n·w/h)⌉ columns by
//! as many rows as fill n, equal-area up to rounding); one pixel per stratum is drawn with a
//! generator keyed by the frame's index, so a re-run draws the same pixels. Those n rays are
//! rendered exactly ([`Knobs::exact`]) and compared with the same pixels of the approximate
//! frame: d_j = Σ_c (approx_c − exact_c)² / 3 is pixel j's squared error, and the frame's
//! mean squared error to the exact render (over all N pixels, what [`crate::metrics::psnr`]
//! measures against a full exact render) is estimated by m = mean d_j with standard error
//! se = s/√n · √(1 − n/N) (s the sample standard deviation; the finite-population factor makes
//! a subset of every pixel exact). That is the simple-random-sampling error, which
//! stratification with one draw per stratum can only lower: the bound is conservative in
//! that respect. It rests on the central limit theorem, i.e. on n being large for the tail of
//! the d_j: an error confined to fewer pixels than about N/n (a thin edge) can be missed
//! altogether, which no subset can rule out.
//!
//! **The guarantee.** A frame is accepted when its lower bound
//! PSNR_lo = −10·log10(m + z·se), z = [`Z_95`] (one-sided 95 %), is at or above the budget:
//! *every frame written has an estimated PSNR to the exact render ≥ the budget at 95 %
//! one-sided confidence under the normal approximation*, or was rendered exactly. The frame's
//! record holds the estimate, the bound, the set used, the sets that failed before it, and
//! the seconds of the frame and of its check.

use crate::nerf::fast::Knobs;
use crate::nerf::{RenderError, RenderOptions, Renderer};
use crate::output::RenderOutput;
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

/// One try of a frame with one knob set.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Attempt {
    pub knobs: Knobs,
    pub flags: String,
    /// The check's estimate (None for the exact render, which needs none).
    pub estimate: Option<Estimate>,
    pub accepted: bool,
    pub seconds: f64,
    pub mlp_evals_per_ray: f64,
}

/// What one frame of a checked job did.
#[derive(Clone, Debug, serde::Serialize)]
pub struct FrameRecord {
    /// The frame's name (its files' stem) and index in the job.
    pub name: String,
    pub frame: usize,
    /// The knob set whose render was kept.
    pub flags: String,
    /// Its estimate (None: rendered exactly).
    pub estimate: Option<Estimate>,
    /// Every set tried, in order (the last one kept).
    pub attempts: Vec<Attempt>,
    /// Whether a milder set than the first one tried had to render it (a job that starts
    /// frames along a [`Ladder`] says: than the job's first set).
    pub fell_back: bool,
    pub mlp_evals_per_ray: f64,
    /// Seconds of the kept render and every failed one.
    pub seconds: f64,
    /// Seconds of the exact render of the check's pixels.
    pub check_seconds: f64,
}

/// A checked job's plan: the knob sets to try on each frame, first to last (the last one
/// should be [`Knobs::exact`], which is accepted without a check), the budget in dB, `z`, and
/// the pixels to check per frame (None: [`check_rays_for`] each frame).
#[derive(Clone, Debug)]
pub struct Plan {
    pub chain: Vec<Knobs>,
    pub min_psnr: f64,
    pub z: f64,
    pub check_rays: Option<usize>,
    /// The first set's speed-up over the exact render (sizes the check).
    pub speedup: f64,
}

/// One frame of a job: its camera and the near bound of its rays.
pub struct Frame<'a> {
    pub camera: &'a Camera,
    pub min_depth: f32,
    /// The frame's index in the job (keys its pixel draw).
    pub index: usize,
    /// Its name, for the record.
    pub name: &'a str,
}

/// Renders one frame under `plan`: the check's pixels exactly, then the frame with each knob
/// set of the chain until one's bound holds (or the exact one renders it). Returns the kept
/// render and the frame's record. `base` gives every other option.
pub fn render_frame(
    r: &mut Renderer,
    frame: &Frame<'_>,
    base: &RenderOptions,
    plan: &Plan,
    progress: &dyn Fn(usize, usize),
) -> Result<(RenderOutput, FrameRecord), RenderError> {
    let cam = frame.camera;
    let pixels = cam.width * cam.height;
    let rays = cam.rays(frame.min_depth);
    crate::nerf::check_rays(&rays)?;
    let needs_check = plan.chain.iter().any(|k| *k != Knobs::exact());
    let (exact_at, check_pixels, check_seconds) = if needs_check {
        let n = plan
            .check_rays
            .unwrap_or_else(|| check_rays_for(pixels, plan.speedup))
            .min(pixels);
        let at = stratified_pixels(cam.width, cam.height, n, frame.index as u64);
        let sub = rays_at(cam, &at, frame.min_depth);
        let t = std::time::Instant::now();
        let mut out = r.render(&sub, &Knobs::exact().apply(base))?;
        let secs = t.elapsed().as_secs_f64();
        let rgb = out.levels.pop().map(|l| l.rgb).unwrap_or_default();
        (rgb, at, secs)
    } else {
        (Vec::new(), Vec::new(), 0.0)
    };
    let mut attempts = Vec::new();
    let mut seconds = 0.0;
    let last = plan.chain.len().saturating_sub(1);
    for (i, knobs) in plan.chain.iter().enumerate() {
        let opts = knobs.apply(base);
        let t = std::time::Instant::now();
        let out = r.render_with_progress(&rays, &opts, progress)?;
        let secs = t.elapsed().as_secs_f64();
        seconds += secs;
        let evals = out.mlp_evals_per_ray();
        let exact = *knobs == Knobs::exact();
        let est = (!exact).then(|| {
            let rgb = &out.levels.last().map(|l| &l.rgb[..]).unwrap_or(&[]);
            let approx: Vec<[f64; 3]> = check_pixels.iter().map(|&(p, _)| rgb[p]).collect();
            let weights: Vec<f64> = check_pixels.iter().map(|&(_, w)| w).collect();
            estimate(&approx, &exact_at, &weights, pixels, plan.z)
        });
        let accepted = exact || i == last || est.is_some_and(|e| e.psnr_lower >= plan.min_psnr);
        attempts.push(Attempt {
            knobs: *knobs,
            flags: knobs.flags(),
            estimate: est,
            accepted,
            seconds: secs,
            mlp_evals_per_ray: evals,
        });
        if accepted {
            let record = FrameRecord {
                name: frame.name.to_string(),
                frame: frame.index,
                flags: knobs.flags(),
                estimate: est,
                fell_back: i > 0,
                attempts,
                mlp_evals_per_ray: evals,
                seconds,
                check_seconds,
            };
            return Ok((out, record));
        }
    }
    Err(RenderError::Option(
        "a checked render needs at least one knob set".into(),
    ))
}

/// The fallback chain after `first`: the probe's sets within the budget that measured milder
/// than it (a higher PSNR to exact on the probe), the fastest of them first, then the exact
/// render. At most `milder` sets are kept between `first` and exact.
pub fn chain(first: Knobs, probe: &crate::nerf::fast::Probe, milder: usize) -> Vec<Knobs> {
    let mut v = vec![first];
    if first == Knobs::exact() {
        return v;
    }
    let first_psnr = probe
        .rows
        .iter()
        .find(|r| r.knobs == first)
        .map_or(f64::NEG_INFINITY, |r| r.psnr_to_exact);
    let mut rows: Vec<&crate::nerf::fast::ProbeRow> = probe
        .rows
        .iter()
        .filter(|r| {
            r.within_budget
                && r.knobs != first
                && r.psnr_to_exact > first_psnr
                && r.speedup > 1.0
                && r.mlp_evals_per_ray < probe.exact_mlp_evals_per_ray
        })
        .collect();
    rows.sort_by(|a, b| b.speedup.total_cmp(&a.speedup));
    v.extend(rows.iter().take(milder).map(|r| r.knobs));
    v.push(Knobs::exact());
    v
}

/// Where along a plan's chain each frame starts. Frames of a path look alike, so a frame
/// starts with the set the previous frame kept (not the exact render: a frame that needed it
/// starts the next one on the mildest approximate set); after [`Ladder::RETRY_AFTER`] frames
/// kept at the start, the next starts one set faster again.
#[derive(Clone, Debug, Default)]
pub struct Ladder {
    start: usize,
    kept_in_a_row: usize,
}

impl Ladder {
    pub const RETRY_AFTER: usize = 4;

    /// The plan for the next frame: `plan`'s chain from this ladder's start.
    pub fn plan(&self, plan: &Plan) -> Plan {
        let start = self.start.min(plan.chain.len().saturating_sub(1));
        Plan {
            chain: plan.chain[start..].to_vec(),
            ..plan.clone()
        }
    }

    /// Moves the start after a frame rendered with [`Ladder::plan`] of `plan`, and states the
    /// frame's `fell_back` in the job's terms: kept with another set than the job's first.
    pub fn update(&mut self, plan: &Plan, record: &mut FrameRecord) {
        record.fell_back = record
            .attempts
            .last()
            .is_some_and(|a| Some(&a.knobs) != plan.chain.first());
        let n = plan.chain.len();
        if n < 2 {
            return;
        }
        let kept = self.start.min(n - 1) + record.attempts.len().saturating_sub(1);
        if kept > self.start {
            self.start = kept.min(n - 2);
            self.kept_in_a_row = 0;
        } else {
            self.kept_in_a_row += 1;
            if self.kept_in_a_row >= Self::RETRY_AFTER && self.start > 0 {
                self.start -= 1;
                self.kept_in_a_row = 0;
            }
        }
    }
}

/// A checked job's totals.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Summary {
    pub frames: usize,
    /// Frames a milder set than the first rendered.
    pub fell_back: usize,
    /// Frames rendered exactly in the end (as the last resort or by plan).
    pub exact: usize,
    /// The lowest estimated PSNR of a kept approximate frame, and the lowest bound.
    pub min_psnr_estimate: Option<f64>,
    pub min_psnr_lower: Option<f64>,
    /// Seconds of the checks over seconds of the whole job's frames and checks.
    pub check_share: f64,
    /// The guarantee, in words.
    pub guarantee: String,
}

/// The totals of `records` under a budget of `min_psnr` dB.
pub fn summarise(records: &[FrameRecord], min_psnr: f64, z: f64) -> Summary {
    let checks: f64 = records.iter().map(|r| r.check_seconds).sum();
    let frames: f64 = records.iter().map(|r| r.seconds).sum();
    let approx = || records.iter().filter_map(|r| r.estimate);
    let min = |f: fn(&Estimate) -> f64| approx().map(|e| f(&e)).reduce(f64::min);
    Summary {
        frames: records.len(),
        fell_back: records.iter().filter(|r| r.fell_back).count(),
        exact: records.iter().filter(|r| r.estimate.is_none()).count(),
        min_psnr_estimate: min(|e| e.psnr),
        min_psnr_lower: min(|e| e.psnr_lower),
        check_share: if checks + frames > 0.0 { checks / (checks + frames) } else { 0.0 },
        guarantee: format!(
            "every frame either rendered exactly or with an estimated PSNR to the exact render whose one-sided {:.0} % lower bound (normal approximation, z = {z:.3}, from a stratified random subset of its pixels rendered exactly) is ≥ {min_psnr} dB",
            100.0 * normal_cdf(z)
        ),
    }
}

/// Φ(z), by the Abramowitz–Stegun 7.1.26 erf (|error| < 1.5e-7): for the report's words only.
fn normal_cdf(z: f64) -> f64 {
    let x = z.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * x);
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf = 1.0 - poly * (-x * x).exp();
    if z >= 0.0 {
        0.5 * (1.0 + erf)
    } else {
        0.5 * (1.0 - erf)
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
    fn frames_start_where_the_last_one_was_kept_and_retry_faster_sets() {
        let k = |e: f32| Knobs {
            early_stop: e,
            segment: 8,
            ..Knobs::exact()
        };
        let plan = Plan {
            chain: vec![k(0.1), k(0.01), Knobs::exact()],
            min_psnr: 45.0,
            z: Z_95,
            check_rays: None,
            speedup: 2.0,
        };
        let rec = |tries: usize| FrameRecord {
            name: String::new(),
            frame: 0,
            flags: String::new(),
            estimate: None,
            attempts: (0..tries)
                .map(|_| Attempt {
                    knobs: Knobs::exact(),
                    flags: String::new(),
                    estimate: None,
                    accepted: false,
                    seconds: 0.0,
                    mlp_evals_per_ray: 0.0,
                })
                .collect(),
            fell_back: tries > 1,
            mlp_evals_per_ray: 0.0,
            seconds: 0.0,
            check_seconds: 0.0,
        };
        let mut l = Ladder::default();
        assert_eq!(l.plan(&plan).chain, plan.chain);
        // Down to exact: the next frame starts on the mildest approximate set, not exact.
        l.update(&plan, &mut rec(3));
        assert_eq!(l.plan(&plan).chain, vec![k(0.01), Knobs::exact()]);
        // Kept there RETRY_AFTER times: one set faster again.
        for _ in 0..Ladder::RETRY_AFTER {
            l.update(&plan, &mut rec(1));
        }
        assert_eq!(l.plan(&plan).chain, plan.chain);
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
        assert!((normal_cdf(Z_95) - 0.95).abs() < 1e-6);
    }
}
