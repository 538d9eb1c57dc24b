//! The checked plan a job's frames follow ([`crate::nerf::job::Plan`]): in the fast mode or
//! under a time budget, the knob sets a probe over the job picks, with their milder fallbacks
//! and the exact render last; with interpolation alone, the job's own knobs interpolated.

use std::path::Path;

use crate::nerf::fast::{self, Knobs, Probe};
use crate::nerf::job::{self, Plan};
use crate::nerf::{check, RenderOptions, Renderer};
use crate::rays::Camera;

use super::probe::{plot_subject, probe_job, write_probe_plot, PlotAgainst};
use super::progress::{Event, Progress};
use super::tuning::RenderTuning;
use super::JobError;

/// What decides a job's plan.
pub struct PlanSettings<'a> {
    pub tuning: &'a RenderTuning,
    /// The time budget per frame, seconds (the fastest set that fits it).
    pub seconds_per_frame: Option<f64>,
    /// Image-space interpolation's tolerance (None: its default within a fast plan, off
    /// otherwise).
    pub pixel_interp: Option<f32>,
    pub min_depth: f32,
    /// Where the probe's plot goes (`fast.png` in this folder), and the model it names.
    pub plots: Option<(&'a Path, &'a Path)>,
}

/// The plan of a job of `cams` and the probe that made it. With the fast mode or a time
/// budget: a probe of knob sets on rays spanning the frames (sized to about a tenth of the
/// exact job) picks the first set (interpolated), the milder fallbacks and the exact render.
/// With interpolation alone: the job's knobs interpolated, every frame checked and none
/// falling back (no probe). None: exact.
pub fn plan_job(
    s: &PlanSettings<'_>,
    renderer: &mut Renderer,
    cams: &[Camera],
    opts: &RenderOptions,
    progress: &dyn Progress,
) -> Result<Option<(Plan, Option<Probe>)>, JobError> {
    let time = s.seconds_per_frame;
    if cams.is_empty() {
        return Ok(None);
    }
    if !(s.tuning.fast() || time.is_some()) {
        return Ok(match s.pixel_interp {
            Some(tol) if tol > 0.0 => Some((
                Plan {
                    // The job's own knobs, unmeasured (no probe): no speed-up of their own.
                    // Interpolation's share is the rays each frame leaves untraced, which
                    // `job::check` sizes the check by.
                    chain: vec![job::Rung::new(Knobs::of(opts).interpolated(tol), 1.0)],
                    min_psnr: 0.0,
                    z: check::BOUND_Z,
                    check_rays: None,
                },
                None,
            )),
            _ => None,
        });
    }
    let p = probe_job(
        renderer,
        cams,
        s.min_depth,
        opts,
        s.tuning.budget(),
        None,
        progress,
    )?;
    let job_rays: usize = cams.iter().map(|c| c.width * c.height).sum();
    let frame_rays = job_rays / cams.len();
    let (first, chain) = match time {
        None => (p.chosen, None),
        Some(seconds) => {
            let (k, predicted) = fast::for_time(
                &p,
                frame_rays,
                check::check_rays_for(frame_rays, 2.0),
                seconds,
            );
            progress.event(&Event::TimeBudget {
                seconds,
                knobs: k,
                predicted,
            });
            // A time budget alone keeps its set on every frame (the frames' PSNR reported);
            // with a PSNR budget, frames under it still fall back.
            (
                k,
                s.tuning
                    .min_psnr
                    .is_none()
                    .then(|| vec![job::Rung::probed(k, &p)]),
            )
        }
    };
    if let Some((dir, model)) = s.plots {
        // Plots live in a folder of their own: a frame is never named like one, and a video
        // never takes one for a frame.
        let plots = dir.join("plots");
        crate::io::owned::create_dir(&plots).map_err(|cause| JobError::Write {
            path: plots.clone(),
            cause,
        })?;
        let device = renderer.context().info().name.clone();
        let subject = plot_subject(Some(model), &device, (cams[0].width, cams[0].height));
        write_probe_plot(
            &plots.join("fast.png"),
            &p,
            (frame_rays, &subject),
            first,
            PlotAgainst::Exact,
            progress,
        )?;
    }
    let interp = s
        .pixel_interp
        .unwrap_or(crate::nerf::pixel_interp::DEFAULT_TOL);
    let chain = chain.unwrap_or_else(|| job::chain(first, &p, 1, interp));
    Ok(Some((
        Plan {
            chain,
            min_psnr: if time.is_some() && s.tuning.min_psnr.is_none() {
                0.0
            } else {
                p.min_psnr
            },
            z: check::BOUND_Z,
            check_rays: None,
        },
        Some(p),
    )))
}

/// The options a job starts with, its checked plan (None: every frame exactly) and the probe
/// that made it; where no set pays (or the exact render fits the time budget), the job renders
/// exactly and says so.
pub fn job_plan(
    s: &PlanSettings<'_>,
    renderer: &mut Renderer,
    cams: &[Camera],
    opts: RenderOptions,
    progress: &dyn Progress,
) -> Result<(RenderOptions, Option<Plan>, Option<Probe>), JobError> {
    Ok(match plan_job(s, renderer, cams, &opts, progress)? {
        None => (opts, None, None),
        Some((plan, probe)) if plan.is_exact() => {
            progress.event(&Event::Exact {
                by_time: s.seconds_per_frame.is_some(),
            });
            (Knobs::exact().apply(&opts), None, probe)
        }
        Some((plan, probe)) => (plan.first().apply(&opts), Some(plan), probe),
    })
}
