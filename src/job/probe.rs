//! The knob-set probe of a job ([`crate::nerf::fast`]) sized to the job's cameras, and its
//! quality-against-time plot.

use crate::nerf::fast::{self, Knobs, Probe};
use crate::nerf::{RenderOptions, Renderer};
use crate::rays::Camera;

use super::progress::{Event, Progress};
use super::JobError;

/// A job's ground truth, frame by frame: the image of frame `i` (row-major linear colours of
/// its camera's size). Only the probed frames are asked for.
pub type Truth<'a> = &'a dyn Fn(usize) -> Result<Vec<[f64; 3]>, JobError>;

/// The probe of a job of `cams`: every knob set, with grids sized to the job, on rays
/// spanning its frames (about a tenth of the exact job), against the exact render under a
/// budget of `budget` dB, and against the frames' images where `truth` gives them.
pub fn probe_job(
    renderer: &mut Renderer,
    cams: &[Camera],
    min_depth: f32,
    opts: &RenderOptions,
    budget: f64,
    truth: Option<Truth<'_>>,
    progress: &dyn Progress,
) -> Result<Probe, JobError> {
    fast::check_budget(budget)?;
    let job_rays: usize = cams.iter().map(|c| c.width * c.height).sum();
    // Grids sized to the job (their build is a fixed cost a short job cannot carry).
    let grid = fast::grid_for_job(job_rays, renderer.config(), opts.empty_grid);
    let knobs = fast::candidates(grid);
    let n_rays = fast::probe_size(job_rays, knobs.len());
    let rays = fast::path_probe(cams, min_depth, n_rays);
    crate::nerf::check_rays(&rays).map_err(|e| JobError::from(e).within("the probe's rays"))?;
    // The probed pixels' ground truth, in the probe's order.
    let truth = match truth {
        Some(image_of) => {
            let mut t = Vec::with_capacity(rays.len());
            for (f, at) in fast::path_probe_pixels(cams, n_rays) {
                let img = image_of(f)?;
                if img.len() != cams[f].width * cams[f].height {
                    return Err(crate::nerf::RenderError::Mismatch {
                        what: "pixels of a probed frame's image, against its camera",
                        got: img.len(),
                        want: cams[f].width * cams[f].height,
                    }
                    .into());
                }
                t.extend(at.iter().map(|&(p, _)| img[p]));
            }
            Some(t)
        }
        None => None,
    };
    progress.event(&Event::ProbeStarted {
        sets: knobs.len(),
        rays: rays.len(),
        frames_probed: cams.len().min(fast::PROBE_FRAMES),
        frames: cams.len(),
        share: (knobs.len() + 2) as f64 * rays.len() as f64 / job_rays.max(1) as f64,
        budget,
    });
    let step = |done: usize, of: usize| progress.event(&Event::ProbeStep { done, of });
    let (_, p) = fast::choose_with_truth(
        renderer,
        &rays,
        truth.as_deref(),
        opts,
        budget,
        &knobs,
        &step,
    )?;
    progress.event(&Event::Probed(&p));
    Ok(p)
}

/// A plot title's subject: the model file's name (None: the bundled model), the device, the
/// frame size.
pub fn plot_subject(
    model: Option<&std::path::Path>,
    device: &str,
    (w, h): (usize, usize),
) -> String {
    let name = model.map_or_else(
        || "the bundled model".into(),
        |m| {
            m.file_name().map_or_else(
                || m.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            )
        },
    );
    format!("{name} on {device}, {w}x{h}")
}

/// What a probe plot's quality axis measures against.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlotAgainst {
    /// The exact render (a path job): the exact render at the top.
    Exact,
    /// The probed views' images (an evaluation, the demo): the exact render among the points.
    Truth,
}

/// The probe's quality-against-time plot: PSNR (to the exact render or to the images, as
/// `against` says) against the seconds a frame of `frame_rays` rays takes at each set's
/// probe rate, the exact render a point of its own, the Pareto front drawn, `first` (the
/// job's set) in red, the budget drawn (a line on the PSNR-to-exact axis; hollow markers for
/// the sets outside it otherwise); `subject` (model, device, frame size) in the title.
pub fn write_probe_plot(
    path: &std::path::Path,
    p: &Probe,
    (frame_rays, subject): (usize, &str),
    first: Knobs,
    against: PlotAgainst,
    progress: &dyn Progress,
) -> Result<(), JobError> {
    use crate::plot::{Budget, Point, Scatter};
    let rate = p.exact_rays_per_s.max(1e-9);
    let truth = against == PlotAgainst::Truth;
    if truth && p.exact_psnr_to_truth.is_none() {
        return Err(JobError::Input {
            path: path.into(),
            why: "the probe has no ground truth to plot against".into(),
        });
    }
    let mut points = vec![Point {
        label: "exact render".into(),
        seconds: frame_rays as f64 / rate,
        value: if truth {
            p.exact_psnr_to_truth.unwrap_or(f64::NAN)
        } else {
            f64::INFINITY
        },
        within_budget: None,
    }];
    points.extend(p.rows.iter().map(|r| {
        Point {
            label: r
                .flags
                .replace("--", "")
                .replace("empty-below", "empty")
                .replace("adaptive-samples", "adaptive"),
            seconds: frame_rays as f64 / (rate * r.speedup.max(1e-9)),
            value: if truth {
                r.psnr_to_truth.unwrap_or(f64::NAN)
            } else {
                r.psnr_to_exact
            },
            within_budget: Some(r.within_budget),
        }
    }));
    let chosen = if first == Knobs::exact() {
        Some(0)
    } else {
        p.rows.iter().position(|r| r.knobs == first).map(|i| i + 1)
    };
    let budget_label = format!("budget {} dB", p.min_psnr);
    let outside = format!(
        "outside the budget: under {} dB PSNR to the exact render on the probe",
        p.min_psnr
    );
    let (title, y) = if truth {
        (
            format!("{subject}: the probe's knob sets, PSNR to the images against seconds per view ({} probe rays)", p.rays),
            "PSNR to the images on the probe's pixels (dB)",
        )
    } else {
        (
            format!("{subject}: the probe's knob sets, PSNR to the exact render against seconds per frame ({} probe rays)", p.rays),
            "PSNR to the exact render (dB)",
        )
    };
    let scatter = Scatter {
        title: &title,
        x_label: if truth {
            "seconds per view"
        } else {
            "seconds per frame"
        },
        y_label: y,
        points: &points,
        chosen: chosen.map(|c| {
            (
                c,
                "the set the job starts with (the fastest within the budget)",
            )
        }),
        budget_line: (!truth).then_some(Budget {
            value: p.min_psnr,
            label: &budget_label,
            meaning: "the PSNR to the exact render every frame must keep",
        }),
        outside_budget: Some(&outside),
    };
    let drawn = crate::plot::scatter_png(path, &scatter)?;
    progress.event(&Event::Plot {
        path,
        has_font: drawn.has_font,
    });
    Ok(())
}
