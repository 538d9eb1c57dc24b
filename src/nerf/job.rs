//! A render job whose error budget holds frame by frame: every frame rendered with a set of
//! approximations ([`Knobs`]) checks itself against the exact render on a random subset of its
//! pixels (stratified over the image, leaning on the render's edges), and a frame whose bound falls below the budget is rendered again with
//! the next milder set, ultimately exactly. The check (which pixels, how the frame's error is
//! estimated from them, and its bound) is [`crate::nerf::check`]'s.
//!
//! **The guarantee.** A frame is accepted when its lower bound
//! PSNR_lo = −10·log10(m + D), D the skew-corrected margin at z·se, z =
//! [`crate::nerf::check::BOUND_Z`] (one-sided 99 % under the normal approximation; see
//! [`crate::nerf::check`]), is at or above the budget: *every frame written has an estimated
//! PSNR to the exact render ≥ the budget at one-sided 99 % confidence under the normal
//! approximation*, or was rendered exactly. The normal approximation is optimistic where a
//! frame's error sits in a few pixels: measured over simulated checks
//! (`examples/check_coverage.rs`), that bound held in 91 % of them on the official-trained
//! built-in scene's test views (95 % at z = 1.645: 85 %), 99.5 % on nerfpp's own model of the
//! scene, and in about 80 % where the density lattice put the error in a dozen interior pixels
//! that the draw's proxy does not mark (docs/PERFORMANCE.md). The frame's
//! record holds the estimate, the bound, the set used, the sets that failed before it, and
//! the seconds of the frame and of its check.

use crate::nerf::check::{check_seed, rays_at, CheckDesign, Estimate};
use crate::nerf::fast::Knobs;
use crate::nerf::{RenderError, RenderOptions, Renderer};
use crate::output::RenderOutput;
use crate::rays::Camera;

/// One try of a frame with one knob set.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Attempt {
    pub knobs: Knobs,
    pub flags: String,
    /// The check's estimate (None for the exact render, which needs none).
    pub estimate: Option<Estimate>,
    pub accepted: bool,
    pub seconds: f64,
    /// MLP evaluations per pixel of the frame.
    pub mlp_evals_per_ray: f64,
    /// The rays this render traced (fewer than the frame's pixels under
    /// [`Knobs::pixel_interp`]).
    pub rays_traced: usize,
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

/// One knob set of a plan's chain and its speed-up over the exact render per ray traced,
/// which sizes its renders' checks (with the rays an interpolated render leaves out:
/// [`check`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rung {
    pub knobs: Knobs,
    pub speedup: f64,
}

impl Rung {
    pub fn new(knobs: Knobs, speedup: f64) -> Rung {
        Rung { knobs, speedup }
    }

    /// The exact render (speed-up 1, never checked).
    pub fn exact() -> Rung {
        Rung::new(Knobs::exact(), 1.0)
    }

    /// `knobs` at the speed-up the probe measured for their per-ray approximations (the
    /// probe's rays cannot measure interpolation, so its tolerance is left out of the
    /// lookup; the rays an interpolated frame leaves out size its check in [`check`]); 1 for
    /// the exact render and for a set the probe did not measure.
    pub fn probed(knobs: Knobs, probe: &crate::nerf::fast::Probe) -> Rung {
        let per_ray = knobs.interpolated(0.0);
        let speedup = if per_ray == Knobs::exact() {
            1.0
        } else {
            probe.row(&per_ray).map_or(1.0, |r| r.speedup)
        };
        Rung::new(knobs, speedup)
    }
}

/// A checked job's plan: the knob sets to try on each frame, first to last, each with its
/// speed-up (the last one should be [`Rung::exact`], which is accepted without a check), the
/// budget in dB, `z`, and the pixels to check per frame (None:
/// [`crate::nerf::check::check_rays_for`] each frame).
#[derive(Clone, Debug)]
pub struct Plan {
    pub chain: Vec<Rung>,
    pub min_psnr: f64,
    pub z: f64,
    pub check_rays: Option<usize>,
}

impl Plan {
    /// The knob set every frame starts with.
    pub fn first(&self) -> Knobs {
        self.chain.first().map_or(Knobs::exact(), |r| r.knobs)
    }

    /// Whether the plan is the exact render alone (nothing to check). An empty chain is not:
    /// [`render_frame`] refuses it ([`RenderError::EmptyPlan`]).
    pub fn is_exact(&self) -> bool {
        !self.chain.is_empty() && self.chain.iter().all(|r| r.knobs == Knobs::exact())
    }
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

/// Renders one frame under `plan`: the frame with each knob set of the chain, each render
/// checked (its check's pixels drawn from it and rendered exactly), until one's bound holds
/// (or the exact one renders it). Returns the kept
/// render and the frame's record. `base` gives every other option.
pub fn render_frame(
    r: &mut Renderer,
    frame: &Frame<'_>,
    base: &RenderOptions,
    plan: &Plan,
    progress: &dyn Fn(usize, usize),
) -> Result<(RenderOutput, FrameRecord), RenderError> {
    let mut attempts = Vec::new();
    let (mut seconds, mut check_seconds) = (0.0, 0.0);
    let last = plan.chain.len().saturating_sub(1);
    for (i, rung) in plan.chain.iter().enumerate() {
        let knobs = &rung.knobs;
        let t = std::time::Instant::now();
        let (out, traced) = knobs.render(r, frame.camera, frame.min_depth, base, progress)?;
        let secs = t.elapsed().as_secs_f64();
        seconds += secs;
        let evals = out.mlp_evals_per_ray();
        let est = if *knobs == Knobs::exact() {
            None
        } else {
            let t = std::time::Instant::now();
            let est = check(r, frame, base, plan, &out, traced, i)?;
            check_seconds += t.elapsed().as_secs_f64();
            Some(est)
        };
        let accepted = est.is_none_or(|e| i == last || e.psnr_lower >= plan.min_psnr);
        attempts.push(Attempt {
            knobs: *knobs,
            flags: knobs.flags(),
            estimate: est,
            accepted,
            seconds: secs,
            mlp_evals_per_ray: evals,
            rays_traced: traced,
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
    Err(RenderError::EmptyPlan)
}

/// The check of one approximate render `out` of `frame` (its `attempt`-th, by
/// [`CheckDesign::run`]): pixels drawn along the render's edges
/// ([`crate::nerf::check::edge_proxy`]; keyed by the frame and the attempt), rendered exactly,
/// and the frame's error estimated from them; where that estimate is less precise than the
/// check aims at, a second draw adds to it ([`crate::nerf::check::extension_rays`]; not where
/// the plan fixes the check's size), an independent draw of the same density. (Leaning the
/// second draw on the neighbourhoods of the first one's errors as well was measured and lost:
/// on the official-trained built-in scene's test view 0049, 20 checks of about 600 rays each
/// came within 1 dB in 4 of 20 against 15 of 20.)
///
/// The check is sized to a share of this render's time: the speed-up of the plan's
/// `attempt`-th rung (1 past its end), and, where the render `traced` fewer rays than the
/// frame has pixels (interpolation), that much faster again.
pub fn check(
    r: &mut Renderer,
    frame: &Frame<'_>,
    base: &RenderOptions,
    plan: &Plan,
    out: &RenderOutput,
    traced: usize,
    attempt: usize,
) -> Result<Estimate, RenderError> {
    let cam = frame.camera;
    let pixels = cam.width * cam.height;
    let rung = plan.chain.get(attempt).map_or(1.0, |r| r.speedup);
    let speedup = rung * pixels as f64 / traced.clamp(1, pixels) as f64;
    let level = out.levels.last().ok_or(RenderError::NoLevel)?;
    let exact_opts = Knobs::exact().apply(base);
    let seed = check_seed(frame.index as u64, attempt as u64);
    CheckDesign::default().run(
        (cam.width, cam.height),
        level,
        plan.check_rays,
        speedup,
        seed,
        plan.z,
        |px| {
            let sub = rays_at(cam, px.iter().copied(), frame.min_depth);
            let mut exact = r.render(&sub, &exact_opts)?;
            Ok(exact.levels.pop().ok_or(RenderError::NoLevel)?.rgb)
        },
    )
}

/// The chain a checked job's frames follow: `first`, then the probe's sets within the budget
/// that measured milder than it (a higher PSNR to exact on the probe), the fastest of them
/// first, then the exact render; at most `milder` sets between `first` and exact. Each rung
/// carries its own probe speed-up ([`Rung::probed`]), so a milder set's check is sized to
/// that set's render, not to the first one's.
///
/// With image-space interpolation (`interp` > 0; [`crate::nerf::pixel_interp::DEFAULT_TOL`]
/// by default), every one of those sets is tried interpolated, the exact render's included,
/// and the exact render alone comes last: `first`+i, milder+i, exact+i, exact. The probe's
/// scattered rays cannot measure interpolation, so each frame's check does. Measured on the
/// official-trained built-in-scene model (docs/PERFORMANCE.md), interpolation costs 0.5–2.5 dB
/// of PSNR to exact over the probe's sets and renders about half the pixels, so a set with it
/// is faster than the same set without and about as close to exact as the next milder set
/// without it: the exact render interpolated (56–60 dB, about half the exact time) stands
/// where the mildest set alone stood.
pub fn chain(
    first: Knobs,
    probe: &crate::nerf::fast::Probe,
    milder: usize,
    interp: f32,
) -> Vec<Rung> {
    let mut v = vec![first];
    if first != Knobs::exact() {
        let first_psnr = probe
            .row(&first)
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
    }
    if interp > 0.0 {
        v = v.iter().map(|k| k.interpolated(interp)).collect();
        v.push(Knobs::exact());
    }
    v.into_iter().map(|k| Rung::probed(k, probe)).collect()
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
            .is_some_and(|a| Some(a.knobs) != plan.chain.first().map(|r| r.knobs));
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
            "every frame either rendered exactly or with an estimated PSNR to the exact render whose one-sided {} lower bound (normal approximation, z = {z:.3}, from a random subset of its pixels, stratified and leaning on the render's edges, rendered exactly) is ≥ {min_psnr} dB",
            confidence_words(z)
        ),
    }
}

/// The one-sided confidence of a bound at `z` in words ("99 %"), as the reports print it.
pub fn confidence_words(z: f64) -> String {
    format!("{:.0} %", 100.0 * normal_cdf(z))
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
    use crate::nerf::check::Z_95;

    #[test]
    fn frames_start_where_the_last_one_was_kept_and_retry_faster_sets() {
        let k = |e: f32| Knobs {
            early_stop: e,
            segment: 8,
            ..Knobs::exact()
        };
        let plan = Plan {
            chain: vec![
                Rung::new(k(0.1), 2.0),
                Rung::new(k(0.01), 1.5),
                Rung::exact(),
            ],
            min_psnr: 45.0,
            z: Z_95,
            check_rays: None,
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
                    rays_traced: 0,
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
        assert_eq!(
            l.plan(&plan).chain,
            vec![Rung::new(k(0.01), 1.5), Rung::exact()]
        );
        // Kept there RETRY_AFTER times: one set faster again.
        for _ in 0..Ladder::RETRY_AFTER {
            l.update(&plan, &mut rec(1));
        }
        assert_eq!(l.plan(&plan).chain, plan.chain);
    }

    #[test]
    fn the_chain_tries_every_set_interpolated_then_exact() {
        use crate::nerf::fast::{Probe, ProbeRow};
        let k = |e: f32| Knobs {
            early_stop: e,
            segment: 8,
            ..Knobs::exact()
        };
        let row = |knobs: Knobs, speedup: f64, psnr: f64| ProbeRow {
            knobs,
            flags: knobs.flags(),
            seconds: 1.0 / speedup,
            rays_per_s: speedup,
            speedup,
            psnr_to_exact: psnr,
            psnr_to_truth: None,
            max_abs_error: 0.0,
            mlp_evals_per_ray: 100.0 / speedup,
            grid_seconds: 0.0,
            within_budget: psnr >= 45.0,
        };
        let probe = Probe {
            rays: 100,
            min_psnr: 45.0,
            exact_seconds: 1.0,
            exact_seconds_after: 1.0,
            exact_rays_per_s: 100.0,
            exact_mlp_evals_per_ray: 100.0,
            exact_psnr_to_truth: None,
            // Fastest first: 0.1 (chosen), 0.05 (milder, within budget), 0.2 (over budget).
            rows: vec![
                row(k(0.1), 2.0, 50.0),
                row(k(0.05), 1.5, 55.0),
                row(k(0.2), 3.0, 40.0),
            ],
            chosen: k(0.1),
            chosen_flags: k(0.1).flags(),
            speedup: 2.0,
            probe_seconds: 1.0,
        };
        let t = 0.08;
        // Every rung carries its own set's probe speed-up (interpolated: the set's per-ray
        // speed-up; the exact render 1), not the first set's.
        let r = Rung::new;
        assert_eq!(
            chain(k(0.1), &probe, 1, 0.0),
            vec![r(k(0.1), 2.0), r(k(0.05), 1.5), Rung::exact()]
        );
        assert_eq!(
            chain(k(0.1), &probe, 1, t),
            vec![
                r(k(0.1).interpolated(t), 2.0),
                r(k(0.05).interpolated(t), 1.5),
                r(Knobs::exact().interpolated(t), 1.0),
                Rung::exact()
            ]
        );
        assert_eq!(
            chain(Knobs::exact(), &probe, 1, t),
            vec![r(Knobs::exact().interpolated(t), 1.0), Rung::exact()]
        );
        assert_eq!(chain(Knobs::exact(), &probe, 1, 0.0), vec![Rung::exact()]);
        // A set the probe did not measure counts as exact.
        assert_eq!(Rung::probed(k(0.3), &probe), r(k(0.3), 1.0));
    }

    #[test]
    fn the_report_states_its_confidence() {
        assert!((normal_cdf(Z_95) - 0.95).abs() < 1e-6);
    }
}
