//! The demo: the built-in scene's camera path rendered with the bundled model — trained by the
//! official NeRF++ code on that scene — twice, exactly and in the fast mode (the knobs a probe
//! spanning the path picks within 45 dB of the exact render, every frame checked against exact
//! pixels as a path job's frames are); every frame of both scored against the exact
//! ray-traced ground truth; `contact_sheet.png` (four frames: exact | fast | truth | the
//! difference magnified, their PSNRs under them), `fast.png` (the probe's PSNR to the truth
//! against seconds per frame, per knob set) and `demo.json` written.
//!
//! The bundled model is `assets/official_synth96_tiny.safetensors`: the official
//! implementation's checkpoint of 9,772 steps on the built-in scene at 96x72 (48 training
//! views, 16+32 samples, test PSNR 26.32 dB), its weights converted to nerfpp's safetensors
//! (docs/ARCHITECTURE.md).

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::model::{Model, NumericMode};
use crate::nerf::fast::Probe;
use crate::nerf::job::{self, FrameRecord, Plan, Summary};
use crate::nerf::{RenderOptions, Renderer, Setting};
use crate::output::RenderOutput;
use crate::scene::dataset::View;
use crate::scene::synth::{self, SynthOptions};

use super::probe::{plot_subject, probe_job, write_probe_plot, PlotAgainst};
use super::progress::{Event, Progress};
use super::JobError;

/// The model the official code trained on the built-in scene.
pub const DEMO_MODEL: &[u8] = include_bytes!("../../assets/official_synth96_tiny.safetensors");

/// [`DEMO_MODEL`] as a model.
pub fn bundled_model() -> Result<Model, JobError> {
    Ok(Model::from_bytes(
        DEMO_MODEL,
        Path::new("assets/official_synth96_tiny.safetensors"),
    )?)
}

/// The demo's settings; `Default` is the command line's (`nerfpp-demo`, every frame, the
/// bundled model in its own numeric mode).
#[derive(Clone, Debug)]
pub struct Demo {
    pub out: PathBuf,
    /// The first this many frames of the path (None: all).
    pub frames: Option<usize>,
    /// Another model of the built-in scene (None: the bundled one).
    pub model: Option<PathBuf>,
    pub numeric: Option<NumericMode>,
}

impl Default for Demo {
    fn default() -> Self {
        Self {
            out: "nerfpp-demo".into(),
            frames: None,
            model: None,
            numeric: None,
        }
    }
}

/// One frame of a pass.
#[derive(Clone, Debug, serde::Serialize)]
pub struct FrameRow {
    pub name: String,
    pub psnr: f64,
    pub ssim: f64,
    pub seconds: f64,
    pub mlp_evals_per_ray: f64,
    /// The frame's check (the fast pass: what a path job records per frame).
    pub check: Option<FrameRecord>,
}

/// One pass over the path: its rows and the seconds spent rendering.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Pass {
    pub knobs: String,
    pub frames: Vec<FrameRow>,
    pub mean_psnr: f64,
    pub mean_ssim: f64,
    pub seconds_per_frame: f64,
    pub rays_per_second: f64,
    pub mlp_evals_per_ray: f64,
    /// The frames' colours, for the contact sheet.
    #[serde(skip)]
    pub images: Vec<Vec<[f64; 3]>>,
}

/// What the demo did; `demo.json` holds it too.
#[derive(Debug)]
pub struct DemoSummary {
    /// The path's frames and their size.
    pub frames: usize,
    pub size: (usize, usize),
    /// Where the model came from, in words.
    pub origin: String,
    pub numeric: NumericMode,
    pub device: String,
    pub driver: String,
    /// The folders of the exact frames, the fast frames and the ground truth.
    pub exact_dir: PathBuf,
    pub fast_dir: PathBuf,
    pub truth_dir: PathBuf,
    pub exact: Pass,
    pub fast: Pass,
    /// The demo's seconds in all (probe, both passes, pictures).
    pub seconds: f64,
    pub probe: Probe,
    pub checked: Summary,
    pub sheet: PathBuf,
    /// Whether the contact sheet has its text (a TrueType font was found).
    pub sheet_has_font: bool,
    pub plot: PathBuf,
    pub json: PathBuf,
}

impl Demo {
    /// Runs the demo on `ctx`.
    pub fn run(
        &self,
        ctx: &crate::gpu::Context,
        progress: &dyn Progress,
    ) -> Result<DemoSummary, JobError> {
        let model = match &self.model {
            Some(p) => Model::load(p)?,
            None => bundled_model()?,
        };
        let numeric = self.numeric.unwrap_or_else(|| model.numeric_mode());
        let scene = synth::cameras(&SynthOptions::default());
        let mut path = scene.splits["camera_path"].clone();
        if let Some(n) = self.frames {
            path.truncate(n);
        }
        if path.is_empty() {
            return Err(JobError::setting(Setting::Frames, 0, "nothing to render"));
        }
        let exact_dir = self.out.join("frames");
        let fast_dir = self.out.join("frames_fast");
        let truth_dir = self.out.join("ground_truth");
        for d in [&exact_dir, &fast_dir, &truth_dir] {
            std::fs::create_dir_all(d).map_err(JobError::write(d))?;
        }
        let opts = RenderOptions {
            numeric,
            all_levels: false,
            ..Default::default()
        };
        let mut renderer = Renderer::new(ctx, &model, &opts)?;
        let truth = write_truth(&path, &truth_dir)?;
        let t0 = Instant::now();
        let exact = render_pass(
            &mut renderer,
            (&path, &truth),
            &exact_dir,
            "exact",
            progress,
            &mut |r, _, v| Ok((r.render(&v.camera().rays(1e-4), &opts)?, None)),
        )?;
        let (fast, probe, plan) =
            fast_pass(&mut renderer, (&path, &truth), &fast_dir, &opts, progress)?;
        let checks: Vec<_> = fast.frames.iter().filter_map(|f| f.check.clone()).collect();
        let checked = job::summarise(&checks, plan.min_psnr, plan.z);
        // The picture: a few frames side by side, and the probe's quality against time.
        let sheet = self.out.join("contact_sheet.png");
        let sheet_has_font = write_sheet(&sheet, (&path, &truth), &exact, &fast)?;
        let plot = self.out.join("fast.png");
        let v0 = &path[0];
        let info = ctx.info();
        let subject = plot_subject(self.model.as_deref(), &info.name, (v0.width, v0.height));
        write_probe_plot(
            &plot,
            &probe,
            (v0.width * v0.height, &subject),
            probe.chosen,
            PlotAgainst::Truth,
            progress,
        )?;
        let origin = match &self.model {
            Some(p) => p.display().to_string(),
            None => "bundled model (the official code's checkpoint of 9,772 steps on the built-in scene)".into(),
        };
        let summary = serde_json::json!({
            "exact": exact, "fast": fast, "probe": probe, "checked": checked,
            "contact_sheet": sheet.display().to_string(), "quality_vs_time": plot.display().to_string(),
            "frames": exact.frames, "mean_psnr": exact.mean_psnr, "mean_ssim": exact.mean_ssim,
            "seconds_per_frame": exact.seconds_per_frame, "rays_per_second": exact.rays_per_second,
            "device": info.name, "driver": info.driver, "model": origin, "numeric": numeric.name(),
        });
        let json = self.out.join("demo.json");
        let text = serde_json::to_string_pretty(&summary).expect("a JSON value");
        crate::io::write_atomic(&json, text.as_bytes()).map_err(JobError::write(&json))?;
        Ok(DemoSummary {
            frames: path.len(),
            size: (v0.width, v0.height),
            origin,
            numeric,
            device: info.name.clone(),
            driver: info.driver.clone(),
            exact_dir,
            fast_dir,
            truth_dir,
            exact,
            fast,
            seconds: t0.elapsed().as_secs_f64(),
            probe,
            checked,
            sheet,
            sheet_has_font,
            plot,
            json,
        })
    }
}

/// The path's exact ray-traced ground truth, written to `dir` as PNGs.
fn write_truth(path: &[View], dir: &Path) -> Result<Vec<Vec<[f64; 3]>>, JobError> {
    let truth: Vec<Vec<[f64; 3]>> = path.iter().map(|v| synth::render_view(v).0).collect();
    for (v, gt) in path.iter().zip(&truth) {
        let file = dir.join(format!("{}.png", v.name));
        crate::image_io::write_png(&file, v.width, v.height, gt).map_err(JobError::write(&file))?;
    }
    Ok(truth)
}

/// The path and its ground truth, frame by frame.
type PathTruth<'a> = (&'a [View], &'a [Vec<[f64; 3]>]);

/// The fast pass: a probe spanning the whole path (as a path job's does) picks the knobs, and
/// every frame checks itself against exact pixels and falls back where its bound breaks the
/// budget (nerf::job), as a path job's frames do.
fn fast_pass(
    renderer: &mut Renderer,
    (path, truth): PathTruth<'_>,
    dir: &Path,
    opts: &RenderOptions,
    progress: &dyn Progress,
) -> Result<(Pass, Probe, Plan), JobError> {
    let cams: Vec<_> = path.iter().map(|v| v.camera()).collect();
    let image_of = |i: usize| -> Result<Vec<[f64; 3]>, JobError> { Ok(truth[i].clone()) };
    let probe = probe_job(
        renderer,
        &cams,
        1e-4,
        opts,
        crate::nerf::fast::DEFAULT_MIN_PSNR,
        Some(&image_of),
        progress,
    )?;
    let plan = Plan {
        chain: job::chain(
            probe.chosen,
            &probe,
            1,
            crate::nerf::pixel_interp::DEFAULT_TOL,
        ),
        min_psnr: probe.min_psnr,
        z: crate::nerf::check::BOUND_Z,
        check_rays: None,
    };
    let mut ladder = job::Ladder::default();
    let pass = render_pass(
        renderer,
        (path, truth),
        dir,
        "fast",
        progress,
        &mut |r, i, v| {
            let cam = v.camera();
            let frame = job::Frame {
                camera: &cam,
                min_depth: 1e-4,
                index: i,
                name: &v.name,
            };
            let (out, mut rec) =
                job::render_frame(r, &frame, opts, &ladder.plan(&plan), &|_, _| {})?;
            ladder.update(&plan, &mut rec);
            Ok((out, Some(rec)))
        },
    )?;
    Ok((pass, probe, plan))
}

/// The contact sheet of four frames spread over the path: exact | fast | ground truth |
/// |fast − exact| ×50, each row captioned with its PSNRs (and the frame's check). Whether it
/// has its text.
fn write_sheet(
    file: &Path,
    (path, truth): PathTruth<'_>,
    exact: &Pass,
    fast: &Pass,
) -> Result<bool, JobError> {
    use crate::contact_sheet::{self, Row};
    let mut rows = Vec::new();
    for i in crate::nerf::probe_rays::evenly_spaced(path.len(), 4) {
        let (e, f) = (&exact.images[i], &fast.images[i]);
        let to_exact = crate::metrics::psnr(f, e, None)?;
        let check = fast.frames[i]
            .check
            .as_ref()
            .and_then(|c| c.estimate)
            .map(|e| format!(" (its check: {:.1} dB, bound {:.1})", e.psnr, e.psnr_lower))
            .unwrap_or_default();
        rows.push(Row {
            tiles: vec![
                e.clone(),
                f.clone(),
                truth[i].clone(),
                contact_sheet::difference(f, e, 50.0),
            ],
            caption: format!(
                "{}: fast {to_exact:.1} dB to exact{check}; to the truth exact {:.2}, fast {:.2} dB",
                path[i].name, exact.frames[i].psnr, fast.frames[i].psnr
            ),
        });
    }
    let (w, h) = (path[0].width, path[0].height);
    let title = format!(
        "the built-in scene's camera path, {} of {} frames at {w}x{h}: the exact render, the fast render, the exact ray-traced truth, and their difference",
        rows.len(),
        path.len(),
    );
    let drawn = contact_sheet::write(
        file,
        &title,
        &["exact", "fast", "ground truth", "|fast - exact| x50"],
        &rows,
        w,
        h,
        (400 / w.max(1)).clamp(1, 8) as u32,
    )?;
    Ok(drawn.has_font)
}

/// Renders one frame of a pass: its output and, for a checked frame, its record.
type FrameRender<'a> = dyn FnMut(&mut Renderer, usize, &View) -> Result<(RenderOutput, Option<FrameRecord>), JobError>
    + 'a;

/// Renders every view of `path` with `render` into `dir` and scores it against `truth`.
fn render_pass(
    renderer: &mut Renderer,
    (path, truth): PathTruth<'_>,
    dir: &Path,
    label: &str,
    progress: &dyn Progress,
    render: &mut FrameRender<'_>,
) -> Result<Pass, JobError> {
    let mut rows = Vec::new();
    let mut render_secs = 0.0;
    let mut rays_total = 0usize;
    let mut images = Vec::new();
    // The knob sets the frames kept, in order of first use.
    let mut kept: Vec<String> = Vec::new();
    for (i, (v, gt)) in path.iter().zip(truth).enumerate() {
        rays_total += v.width * v.height;
        let t = Instant::now();
        let (out, check) = render(renderer, i, v)?;
        let secs = t.elapsed().as_secs_f64();
        if let Some(c) = &check {
            if !kept.contains(&c.flags) {
                kept.push(c.flags.clone());
            }
        }
        render_secs += secs;
        let pred = &out.levels.last().expect("a level").rgb;
        let (w, h) = (v.width, v.height);
        let file = dir.join(format!("{}.png", v.name));
        crate::image_io::write_png(&file, w, h, pred).map_err(JobError::write(&file))?;
        let within =
            |e: crate::metrics::MetricError| JobError::from(e).within(format!("frame {}", v.name));
        rows.push(FrameRow {
            name: v.name.clone(),
            psnr: crate::metrics::psnr(pred, gt, None).map_err(within)?,
            ssim: crate::metrics::ssim(pred, gt, w, h, None).map_err(within)?,
            seconds: secs,
            mlp_evals_per_ray: out.mlp_evals_per_ray(),
            check,
        });
        images.push(pred.clone());
        progress.event(&Event::PassFrame {
            pass: label,
            done: i + 1,
            of: path.len(),
        });
    }
    let n = rows.len() as f64;
    Ok(Pass {
        knobs: if kept.is_empty() {
            "exact".into()
        } else {
            kept.join(" | ")
        },
        mean_psnr: rows.iter().map(|r| r.psnr).sum::<f64>() / n,
        mean_ssim: rows.iter().map(|r| r.ssim).sum::<f64>() / n,
        seconds_per_frame: render_secs / n,
        rays_per_second: rays_total as f64 / render_secs,
        mlp_evals_per_ray: rows.iter().map(|r| r.mlp_evals_per_ray).sum::<f64>() / n,
        frames: rows,
        images,
    })
}
