//! A frame's check: a subset of its pixels rendered exactly, and the frame's error to the
//! exact render estimated from it, with a one-sided bound.
//!
//! **The draw** ([`proxy_draws`]). Squared errors to the exact render are not spread evenly:
//! they sit on silhouettes and edges, often in a few dozen pixels of a frame. The check draws
//! its n pixels with a density q_i that leans on where the approximate frame has edges
//! ([`edge_proxy`]), mixed half and half with the uniform density so that no pixel is left
//! unlikely ([`PROXY_SHARE`]); the pixels are laid along a Hilbert curve and cut into n strata
//! of equal density, one pixel per stratum, drawn with a generator keyed by the frame, so a
//! re-run draws the same pixels. Those pixels are rendered exactly
//! ([`crate::nerf::fast::Knobs::exact`]) and compared with the same pixels of the
//! approximate frame: d_j = Σ_c (approx_c − exact_c)² / 3 is pixel j's squared error.
//!
//! **The estimate** ([`estimate`]). The frame's mean squared error to the exact render (over
//! all N pixels, what [`crate::metrics::psnr`] measures against a full exact render) is
//! m = (1/n) Σ_j y_j with y_j = d_j / (N q_j): unbiased whatever the proxy (each stratum's
//! draw, divided by its density, estimates the stratum's share). Its variance is estimated from
//! the successive differences of neighbouring strata, v = Σ_k (y_k − y_{k−1})² / (2n(n − 1))
//! (Wolter's estimator for one draw per stratum along a curve; it can only overstate the
//! variance where neighbouring strata differ). The bound
//! is −10·log10(m + D), D the margin of Johnson's (1978) modified t at z·√v
//! ([`johnson_margin`]: squared errors are skewed to the right, and a mean of skewed draws
//! falls below the truth more often than a normal one). It rests on the central limit theorem: an error confined to
//! fewer pixels than the strata see (one thin edge that the proxy does not mark) can be
//! missed altogether, which no subset can rule out.

mod draw;

pub use draw::{
    edge_proxy, hilbert_order, proxy_draws, rays_at, stratified_pixels, CheckDraw, Draw,
    Population, PROXY_SHARE,
};

/// One-sided 95 % quantile of the standard normal distribution.
pub const Z_95: f64 = 1.644_853_626_951_472_2;
/// One-sided 99 % quantile of the standard normal distribution: a frame check's bound
/// multiplier. A frame's squared errors sit in so few pixels that the normal approximation
/// at 95 % is optimistic: over simulated checks (`examples/check_coverage.rs`, the probe's
/// set) its bound covered the true error in 85 % of them on the official-trained built-in
/// scene's test views, 96 % on nerfpp's own model of the scene; at 99 % in 91 % and 99.5 %.
/// Where the density lattice puts the error in a dozen interior pixels that the draw's proxy
/// does not mark, neither holds (79 % and 80 %): no multiplier makes up for pixels a draw
/// never meets.
pub const BOUND_Z: f64 = 2.326_347_874_040_841;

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

/// The relative standard error a check aims at: its estimate within ±1 dB of the truth at
/// 95 % (two-sided), 1.96 · se/m ≤ 10^0.1 − 1.
pub const TARGET_REL_SE: f64 = 0.132;
/// The share of a frame's time a check may grow to when its first draw is less precise than
/// [`TARGET_REL_SE`] (an error on a few pixels, which a small draw sees too seldom).
pub const EXTENDED_CHECK_SHARE: f64 = 0.15;

/// Pixels to add to a check whose first draw gave `first`, on a frame of `pixels` rendered
/// `speedup` times faster than exactly: none where its relative standard error is within
/// [`TARGET_REL_SE`] (or the frame matched exactly); else as many as the normal approximation
/// says reach it (the standard error falls as 1/√n), within [`EXTENDED_CHECK_SHARE`] of the
/// frame's time and [`MAX_CHECK_RAYS`] in all.
pub fn extension_rays(first: &Estimate, pixels: usize, speedup: f64) -> usize {
    if !(first.mse > 0.0 && first.mse_se / first.mse > TARGET_REL_SE) {
        return 0;
    }
    let cap = ((EXTENDED_CHECK_SHARE * pixels as f64 / speedup.max(1.0)) as usize)
        .min(MAX_CHECK_RAYS)
        .min(pixels);
    let want = (first.rays as f64 * (first.mse_se / first.mse / TARGET_REL_SE).powi(2)).ceil();
    (want.min(cap as f64) as usize).saturating_sub(first.rays)
}

/// The key of a frame's check: its frame's index and the attempt (the knob set tried), one
/// seed for both of its draws ([`CheckDesign::run`]).
pub fn check_seed(index: u64, attempt: u64) -> u64 {
    index << 16 | attempt << 8
}

/// How a frame's check draws its pixels ([`Population`]). A job checks with the default; the
/// study of the check (`examples/check_coverage.rs`) compares others.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CheckDesign {
    /// The share of the draw density placed by [`edge_proxy`] (the rest is uniform).
    pub proxy_share: f64,
}

impl Default for CheckDesign {
    fn default() -> Self {
        Self {
            proxy_share: PROXY_SHARE,
        }
    }
}

impl CheckDesign {
    /// One frame's check (`frame` the approximate render's last level, what the proxy reads,
    /// rendered `speedup` times faster than exactly): [`check_rays_for`] pixels (or `fixed`)
    /// drawn from the frame's population, rendered exactly by `exact_at` (the colours of the
    /// pixels it is given, in order); then, unless `fixed`, where the first estimate is less
    /// precise than [`TARGET_REL_SE`], a second, independent draw of the same population of
    /// [`extension_rays`] pixels (`seed` keys both).
    #[allow(clippy::too_many_arguments)]
    pub fn run<E>(
        &self,
        (width, height): (usize, usize),
        frame: &crate::output::LevelOutput,
        fixed: Option<usize>,
        speedup: f64,
        seed: u64,
        z: f64,
        mut exact_at: impl FnMut(&[usize]) -> Result<Vec<[f64; 3]>, E>,
    ) -> Result<Estimate, E> {
        let pixels = width * height;
        let first = fixed
            .unwrap_or_else(|| check_rays_for(pixels, speedup))
            .min(pixels);
        let approx = &frame.rgb;
        let proxy = edge_proxy(approx, &frame.fg_weights_sum, width, height);
        let pop = Population::new(width, height, &proxy, self.proxy_share);
        let mut take = |d: CheckDraw| -> Result<Drawn, E> {
            let px: Vec<usize> = d.draws.iter().map(|d| d.pixel).collect();
            let exact = exact_at(&px)?;
            let approx = px.iter().map(|&p| approx[p]).collect();
            Ok((d, approx, exact))
        };
        let one = take(pop.draw(first, seed))?;
        let est = estimate_parts(&[part(&one)], pixels, z);
        let more = if fixed.is_some() {
            0
        } else {
            extension_rays(&est, pixels, speedup)
        };
        if more == 0 {
            return Ok(est);
        }
        let two = take(pop.draw(more, seed | 1))?;
        Ok(estimate_parts(&[part(&one), part(&two)], pixels, z))
    }

    /// [`CheckDesign::run`] as a job sizes it, on a frame of `size` rendered `speedup` times
    /// faster than exactly, whose exact colours are already known (`exact`: a study of the
    /// check itself, many draws of one frame without rendering any).
    pub fn simulate(
        &self,
        size: (usize, usize),
        frame: &crate::output::LevelOutput,
        exact: &[[f64; 3]],
        speedup: f64,
        z: f64,
        index: u64,
    ) -> Estimate {
        let run = self.run::<std::convert::Infallible>(
            size,
            frame,
            None,
            speedup,
            check_seed(index, 0),
            z,
            |px| Ok(px.iter().map(|&p| exact[p]).collect()),
        );
        match run {
            Ok(e) => e,
            Err(never) => match never {},
        }
    }
}

/// A drawn check: its pixels, their approximate and their exact colours.
type Drawn = (CheckDraw, Vec<[f64; 3]>, Vec<[f64; 3]>);

/// A drawn check as an estimate's part.
fn part(d: &Drawn) -> Part<'_> {
    Part {
        approx: &d.1,
        exact: &d.2,
        check: &d.0,
    }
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
/// pixels of `check` (in its order) of a frame of `pixels` pixels (see the module doc), with
/// bound multiplier `z`.
pub fn estimate(
    approx: &[[f64; 3]],
    exact: &[[f64; 3]],
    check: &CheckDraw,
    pixels: usize,
    z: f64,
) -> Estimate {
    estimate_parts(
        &[Part {
            approx,
            exact,
            check,
        }],
        pixels,
        z,
    )
}

/// One independent draw of a check and its colours ([`estimate_parts`]).
#[derive(Clone, Copy)]
pub struct Part<'a> {
    pub approx: &'a [[f64; 3]],
    pub exact: &'a [[f64; 3]],
    pub check: &'a CheckDraw,
}

/// [`estimate`] over several independent draws of the same frame (a check extended with a
/// second draw): the y_j of all of them averaged (each draw's mean is unbiased, so their
/// mean weighted by size is), its variance Σ n_i² v_i / (Σ n_i)², the skew from all y_j.
pub fn estimate_parts(parts: &[Part<'_>], pixels: usize, z: f64) -> Estimate {
    let total = pixels.max(1) as f64;
    let ys: Vec<Vec<f64>> = parts
        .iter()
        .map(|p| {
            p.approx
                .iter()
                .zip(p.exact)
                .zip(&p.check.draws)
                .map(|((a, e), d)| {
                    let sq = (0..3).map(|c| (a[c] - e[c]).powi(2)).sum::<f64>() / 3.0;
                    sq / (total * d.q.max(f64::MIN_POSITIVE))
                })
                .collect()
        })
        .collect();
    let census = parts
        .iter()
        .zip(&ys)
        .find(|(p, y)| p.check.census && !y.is_empty());
    let y: Vec<f64> = match census {
        Some((_, y)) => y.clone(),
        None => ys.concat(),
    };
    let n = y.len();
    let mean = y.iter().sum::<f64>() / n.max(1) as f64;
    if census.is_some() || n < 2 {
        return Estimate {
            rays: n,
            mse: mean,
            mse_se: 0.0,
            psnr: db(mean),
            psnr_lower: db(mean),
        };
    }
    // Successive differences of neighbouring strata: E (y_k − y_{k−1})² = Var y_k + Var y_{k−1}
    // + (their means' difference)², so Σ_k (y_k − y_{k−1})² / (2n(n − 1)) estimates the
    // variance of a draw's mean, overstating it by the strata's differences only; n_i² of
    // that per draw, summed, over n² is the pooled mean's.
    let var_n2: f64 = ys
        .iter()
        .filter(|y| y.len() >= 2)
        .map(|y| {
            let k = y.len();
            let sd: f64 = y.windows(2).map(|p| (p[1] - p[0]).powi(2)).sum();
            sd / (2 * k * (k - 1)) as f64 * (k * k) as f64
        })
        .sum();
    let se = (var_n2 / (n * n) as f64).sqrt();
    let moment = |k: i32| y.iter().map(|v| (v - mean).powi(k)).sum::<f64>() / n as f64;
    let (m2, m3) = (moment(2), moment(3));
    Estimate {
        rays: n,
        mse: mean,
        mse_se: se,
        psnr: db(mean),
        psnr_lower: db(mean + johnson_margin(m2, m3, n, z * se)),
    }
}

/// How far above the mean the upper bound of a mean of `n` right-skewed draws lies, from
/// Johnson's (1978) modified t, t = ((x̄ − μ) + λ + κ(x̄ − μ)²)/se with λ = μ₃/(6σ²n) and
/// κ = μ₃/(3σ⁴) (`m2`, `m3` the draws' second and third central moments; `zse` = z·se): the
/// bound μ = x̄ + D solves κD² − D + λ + zse = 0 (its smaller root; where the quadratic has
/// none, its vertex 1/(2κ), the largest margin the statistic is monotone to). A mean of
/// right-skewed draws falls below the truth more often than a normal one; the margin grows with
/// the skew. Left-skewed draws (μ₃ < 0; squared errors seldom are) get the normal margin.
fn johnson_margin(m2: f64, m3: f64, n: usize, zse: f64) -> f64 {
    if !(m2 > 0.0 && m3 > 0.0 && n > 2) {
        return zse;
    }
    let lam = m3 / (6.0 * m2 * n as f64);
    let kappa = m3 / (3.0 * m2 * m2);
    let c = lam + zse;
    let disc = 1.0 - 4.0 * kappa * c;
    if disc > 0.0 {
        (1.0 - disc.sqrt()) / (2.0 * kappa)
    } else {
        1.0 / (2.0 * kappa)
    }
}

#[cfg(test)]
mod tests {
    use super::draw::mix;
    use super::*;

    fn uniform(seed: &mut u64) -> f64 {
        *seed = mix(*seed);
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    /// A synthetic frame whose true MSE is known. `Spread`: an error over a region (a quarter
    /// of the image) and a little everywhere; `Edge`: two flat halves with an edge at x = w/3,
    /// the error on the edge's two columns (0.3 % of the pixels hold most of it: a silhouette).
    #[derive(Clone, Copy)]
    enum Kind {
        Spread,
        Edge,
    }

    fn frame(w: usize, h: usize, kind: Kind, seed: u64) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
        let mut s = seed;
        let exact: Vec<[f64; 3]> = (0..w * h)
            .map(|i| match kind {
                Kind::Spread => [uniform(&mut s), uniform(&mut s), uniform(&mut s)],
                Kind::Edge => {
                    let v = if i % w < w / 3 { 0.2 } else { 0.7 };
                    [v, v * 0.9, v * 0.5]
                }
            })
            .collect();
        let approx = exact
            .iter()
            .enumerate()
            .map(|(i, e)| {
                let (u, v) = (i % w, i / w);
                let err = match kind {
                    Kind::Spread if u > w / 2 && v > h / 3 => 0.02 * (uniform(&mut s) - 0.3),
                    Kind::Edge if u + 1 == w / 3 || u == w / 3 => 0.05 * uniform(&mut s),
                    _ => 0.001 * (uniform(&mut s) - 0.5),
                };
                [e[0] + err, e[1] - err, e[2] + 0.5 * err]
            })
            .collect();
        (approx, exact)
    }

    fn true_psnr(approx: &[[f64; 3]], exact: &[[f64; 3]]) -> f64 {
        let se: f64 = approx
            .iter()
            .zip(exact)
            .map(|(a, e)| (0..3).map(|c| (a[c] - e[c]).powi(2)).sum::<f64>())
            .sum();
        -10.0 * (se / (3 * approx.len()) as f64).log10()
    }

    /// Trials of a 256-pixel check of a 96x72 frame: (bound covered, estimate within 1 dB,
    /// mean of the MSE estimates over the true MSE).
    fn trials(kind: Kind, with_proxy: bool, trials: u64) -> (usize, usize, f64) {
        let (w, h) = (96, 72);
        let (mut covered, mut within_1db, mut ratio) = (0, 0, 0.0);
        for t in 0..trials {
            let (approx, exact) = frame(w, h, kind, 1000 + t);
            let truth = true_psnr(&approx, &exact);
            let proxy = if with_proxy {
                edge_proxy(&approx, &[], w, h)
            } else {
                Vec::new()
            };
            let check = proxy_draws(w, h, 256, &proxy, t);
            let a: Vec<_> = check.draws.iter().map(|d| approx[d.pixel]).collect();
            let e: Vec<_> = check.draws.iter().map(|d| exact[d.pixel]).collect();
            let est = estimate(&a, &e, &check, w * h, Z_95);
            covered += usize::from(est.psnr_lower <= truth);
            let true_mse = 10f64.powf(-truth / 10.0);
            within_1db += usize::from((est.psnr - truth).abs() <= 1.0);
            ratio += est.mse / true_mse / trials as f64;
        }
        (covered, within_1db, ratio)
    }

    #[test]
    fn the_bound_covers_the_true_error_at_its_confidence() {
        let n = 400;
        for (kind, proxy, name) in [
            (Kind::Spread, true, "spread"),
            (Kind::Edge, true, "edge"),
            (Kind::Spread, false, "spread, uniform draw"),
        ] {
            let (covered, within, ratio) = trials(kind, proxy, n);
            eprintln!("{name}: 256 of 6,912 pixels: bound covered {covered}/{n}, estimate within 1 dB {within}/{n}, mean estimate / truth {ratio:.3}");
            // 95 %: at least 93 % of trials (400 trials: binomial sd ≈ 1.1 %).
            assert!(
                covered as f64 >= 0.93 * n as f64,
                "{name}: bound covered {covered}/{n}"
            );
            // Unbiased: the mean of 400 estimates within a few of their standard errors.
            assert!(
                (ratio - 1.0).abs() < 0.05,
                "{name}: mean estimate / truth {ratio}"
            );
        }
    }

    /// The standard error is the estimate's or more: over many draws of one frame, the mean of
    /// se² is at least the variance of the estimates, and close to it where neighbouring
    /// strata are alike (the spread error; on the edge frame the differences between strata
    /// on and off the edge add to it, which only makes the bound safer).
    #[test]
    fn the_standard_error_is_calibrated() {
        let (w, h) = (96, 72);
        for (kind, most) in [(Kind::Spread, 1.3), (Kind::Edge, 3.0)] {
            let (approx, exact) = frame(w, h, kind, 7);
            let proxy = edge_proxy(&approx, &[], w, h);
            let t = 1000;
            let (mut m1, mut m2, mut v) = (0.0, 0.0, 0.0);
            for s in 0..t {
                let c = proxy_draws(w, h, 256, &proxy, s);
                let a: Vec<_> = c.draws.iter().map(|d| approx[d.pixel]).collect();
                let e: Vec<_> = c.draws.iter().map(|d| exact[d.pixel]).collect();
                let est = estimate(&a, &e, &c, w * h, Z_95);
                m1 += est.mse / t as f64;
                m2 += est.mse.powi(2) / t as f64;
                v += est.mse_se.powi(2) / t as f64;
            }
            let emp = m2 - m1 * m1;
            assert!(
                v / emp > 0.85 && v / emp < most,
                "mean se² {v:e} against the estimates' variance {emp:e}"
            );
        }
    }

    /// Where the error sits on an edge, the proxy's draw finds it: the estimate is within
    /// 1 dB far more often than a uniform draw's of the same size, and it stays unbiased.
    #[test]
    fn drawing_along_edges_beats_a_uniform_draw_where_the_error_is_on_an_edge() {
        let n = 200;
        let (_, leaning, ratio) = trials(Kind::Edge, true, n);
        let (_, flat, flat_ratio) = trials(Kind::Edge, false, n);
        eprintln!("edge frame, 256 pixels: within 1 dB {leaning}/{n} with the proxy, {flat}/{n} uniform; mean estimate / truth {ratio:.3} and {flat_ratio:.3}");
        assert!(
            leaning as f64 >= 0.95 * n as f64,
            "with the proxy: {leaning}/{n}"
        );
        assert!(
            leaning > flat + n as usize / 10,
            "{leaning} vs {flat} of {n}"
        );
        assert!((flat_ratio - 1.0).abs() < 0.1, "uniform: {flat_ratio}");
    }

    /// The study's check is the job's: a first draw of the frame's population, and a second
    /// independent one of the same population where the first is imprecise, pooled.
    #[test]
    fn a_simulated_check_is_the_first_draw_and_its_extension() {
        let (w, h) = (96, 72);
        let mut grown = 0;
        for (kind, seed) in [(Kind::Edge, 3), (Kind::Spread, 4), (Kind::Edge, 5)] {
            let (approx, exact) = frame(w, h, kind, seed);
            let level = crate::output::LevelOutput {
                rgb: approx.clone(),
                ..Default::default()
            };
            let proxy = edge_proxy(&approx, &[], w, h);
            let colours = |d: &CheckDraw, of: &[[f64; 3]]| -> Vec<[f64; 3]> {
                d.draws.iter().map(|d| of[d.pixel]).collect()
            };
            for index in 0..4u64 {
                let got = CheckDesign::default().simulate((w, h), &level, &exact, 1.7, Z_95, index);
                let one = proxy_draws(w, h, check_rays_for(w * h, 1.7), &proxy, index << 16);
                let (a1, e1) = (colours(&one, &approx), colours(&one, &exact));
                let first = estimate(&a1, &e1, &one, w * h, Z_95);
                let more = extension_rays(&first, w * h, 1.7);
                let want = if more == 0 {
                    first
                } else {
                    grown += 1;
                    let two = proxy_draws(w, h, more, &proxy, index << 16 | 1);
                    let (a2, e2) = (colours(&two, &approx), colours(&two, &exact));
                    let part = |a, e, c| Part {
                        approx: a,
                        exact: e,
                        check: c,
                    };
                    estimate_parts(&[part(&a1, &e1, &one), part(&a2, &e2, &two)], w * h, Z_95)
                };
                assert_eq!(got, want, "frame {seed}, check {index}");
            }
        }
        assert!(grown > 0, "some first draws were imprecise and grew");
    }

    #[test]
    fn a_check_of_every_pixel_is_exact_and_an_identical_frame_is_capped() {
        let (approx, exact) = frame(8, 6, Kind::Spread, 1);
        let all = proxy_draws(8, 6, 100, &[], 0);
        assert!(all.census);
        assert_eq!(all.draws.len(), 48);
        let est = estimate(&approx, &exact, &all, 48, Z_95);
        assert_eq!(est.mse_se, 0.0);
        assert_eq!(est.psnr, est.psnr_lower);
        assert!((est.psnr - true_psnr(&approx, &exact)).abs() < 1e-9);
        let same = estimate(&exact, &exact, &all, 48, Z_95);
        assert_eq!(same.psnr, crate::metrics::PSNR_IDENTICAL_DB);
    }

    #[test]
    fn an_imprecise_check_grows_towards_its_target_within_its_share() {
        let est = |rays: usize, mse: f64, mse_se: f64| Estimate {
            rays,
            mse,
            mse_se,
            psnr: 0.0,
            psnr_lower: 0.0,
        };
        let px = 1280 * 720;
        assert_eq!(
            extension_rays(&est(256, 1e-5, 1e-6), px, 2.0),
            0,
            "precise enough"
        );
        assert_eq!(extension_rays(&est(256, 0.0, 0.0), px, 2.0), 0, "exact");
        // se/m = 2 × the target: four times the rays.
        let r = extension_rays(&est(256, 1e-5, 2.0 * TARGET_REL_SE * 1e-5), px, 2.0);
        assert!((767..=769).contains(&r), "{r}");
        // Capped by the share of the frame's time, and by MAX_CHECK_RAYS.
        let small = 96 * 72;
        let r = extension_rays(&est(256, 1e-5, 1e-5), small, 1.6);
        assert_eq!(
            r,
            (EXTENDED_CHECK_SHARE * small as f64 / 1.6) as usize - 256
        );
        assert_eq!(
            extension_rays(&est(256, 1e-5, 1e-5), px, 1.0),
            MAX_CHECK_RAYS - 256
        );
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
