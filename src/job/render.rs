//! The render job: a camera path to a folder of frames ([`PathRender`]: its cameras read and
//! sized, the folder's frames record kept, the plan probed in the fast mode, every frame
//! rendered, checked and written, `render.json` written), or one view to a PNG
//! ([`ViewRender`]). Each is a settings struct whose defaults are the command line's.

use std::path::PathBuf;
use std::time::Instant;

use crate::frames_record::FramesRecord;
use crate::model::Model;
use crate::nerf::fast::Knobs;
use crate::nerf::job::{render_frame, Frame, FrameRecord, Summary};
use crate::nerf::Setting;
use crate::scene::dataset::{View, MAX_VIEW_PIXELS};
use crate::scene::formats::{self, ReadOptions};

use super::path::{frame_files, PathJob, OUTPUTS};
use super::plan::{job_plan, plan_job, PlanSettings};
use super::progress::{Event, Progress};
use super::tuning::{renderer, RenderTuning};
use super::JobError;

/// A camera path rendered to a folder of frames.
#[derive(Clone, Debug)]
pub struct PathRender {
    /// The model file (nerfpp safetensors or an official `.pth`).
    pub model: PathBuf,
    /// The cameras: a split folder (`intrinsics/` + `pose/`), a dataset (its split
    /// [`PathRender::split`]), a nerfstudio camera path or nerfpp's path JSON.
    pub path: PathBuf,
    /// The split of a dataset folder taken as the path.
    pub split: String,
    /// A nerfstudio camera path's dataparser transform, and the scene's similarity.
    pub path_transform: Option<PathBuf>,
    pub path_scene: Option<PathBuf>,
    /// Every frame's size: scaled, then width and height set, where given.
    pub scale: Option<f64>,
    pub width: Option<usize>,
    pub height: Option<usize>,
    /// The outputs of each frame ([`OUTPUTS`]).
    pub outputs: Vec<String>,
    /// Render every frame of the shard again, and start the folder's record anew.
    pub force: bool,
    /// This process renders the frames `i` with `i % N == K` of `(K, N)`.
    pub shard: (usize, usize),
    /// The time budget per frame, seconds (the fastest knob set that fits it).
    pub seconds_per_frame: Option<f64>,
    /// Image-space interpolation's tolerance.
    pub pixel_interp: Option<f32>,
    /// The near bound of every ray.
    pub min_depth: f32,
    /// The folder of the frames.
    pub out: PathBuf,
    pub tuning: RenderTuning,
}

impl PathRender {
    /// The job of `model` over the cameras of `path` into `out`, with the command line's
    /// defaults: colour frames, exact, one shard.
    pub fn new(
        model: impl Into<PathBuf>,
        path: impl Into<PathBuf>,
        out: impl Into<PathBuf>,
    ) -> Self {
        Self {
            model: model.into(),
            path: path.into(),
            split: "camera_path".into(),
            path_transform: None,
            path_scene: None,
            scale: None,
            width: None,
            height: None,
            outputs: vec!["rgb".into()],
            force: false,
            shard: (0, 1),
            seconds_per_frame: None,
            pixel_interp: None,
            min_depth: 1e-4,
            out: out.into(),
            tuning: RenderTuning::default(),
        }
    }
}

/// What a path job did; `render.json` (or `render.KofN.json` for a shard) holds it too.
#[derive(Debug)]
pub struct PathSummary {
    /// Every camera of the path at the size rendered.
    pub views: Vec<View>,
    /// The frame rate the path file states (a nerfstudio camera path's).
    pub path_fps: Option<f64>,
    pub rendered: usize,
    /// Frames of the shard already complete.
    pub skipped: usize,
    pub seconds: f64,
    pub seconds_per_frame: f64,
    pub rays_per_second: f64,
    pub device: String,
    pub driver: String,
    pub peak_device_bytes: u64,
    /// The frames' checks, where they followed a plan, and the plan's bound's z.
    pub checked: Option<(Summary, f64)>,
    /// The JSON summary's file.
    pub json: PathBuf,
}

impl PathRender {
    /// Runs the job on `ctx`: reads and sizes the cameras, takes the folder's frames record,
    /// renders this shard's unfinished frames (in the fast mode under a probed, checked plan)
    /// and writes the summary.
    pub fn run(
        &self,
        ctx: &crate::gpu::Context,
        progress: &dyn Progress,
    ) -> Result<PathSummary, JobError> {
        let loaded = Model::load_hashed(&self.model)?;
        let model = self.tuning.with_samples(loaded.model)?;
        self.check_outputs(&model)?;
        let (k, n) = self.shard;
        if !(n >= 1 && k < n) {
            return Err(JobError::setting(
                Setting::Shard,
                format!("{k}/{n}"),
                "need 0 ≤ K < N",
            ));
        }
        let (views, path_fps) = self.cameras()?;
        let record = self.begin_record(&model, loaded.sha256, &views)?;
        let job = PathJob {
            views: &views,
            out: &self.out,
            outputs: &self.outputs,
            shard: self.shard,
            force: self.force,
            min_depth: self.min_depth,
            record: Some(&record),
        };
        let mine = job.mine().len();
        let todo = job.todo();
        let skipped = mine - todo.len();
        job.remove_temp_files();
        let mut opts = self.tuning.options(false, &model);
        opts.all_levels = false; // every output is the last level's
        opts.background = self
            .outputs
            .iter()
            .any(|o| matches!(o.as_str(), "rgb" | "bg" | "bg_lambda"));
        let mut r = renderer(ctx, &model, &opts, progress)?;
        let cams: Vec<crate::rays::Camera> = todo.iter().map(|v| v.camera()).collect();
        // The fast mode and time budgets: a probe spanning this shard's frames picks the knob
        // sets; every frame then checks itself against exact rays (nerf::job).
        let base = opts.clone();
        let (opts, plan, probe) =
            job_plan(&self.plan_settings(true), &mut r, &cams, opts, progress)?;
        ctx.reset_peak();
        progress.event(&Event::Frames {
            todo: todo.len(),
            skipped,
        });
        let report = job
            .render(
                &mut r,
                &todo,
                &opts,
                plan.as_ref().map(|p| (p, &base)),
                progress,
            )
            .map_err(|e| JobError::from(e).within(self.path.display()))?;
        let secs = report.seconds;
        let spf = if todo.is_empty() {
            0.0
        } else {
            secs / todo.len() as f64
        };
        let rps = if secs > 0.0 {
            report.rays as f64 / secs
        } else {
            0.0
        };
        let info = ctx.info();
        // Per frame: the knobs kept, the estimated PSNR to exact with its bound, MLP work, seconds.
        let check = plan
            .as_ref()
            .map(|p| crate::nerf::job::summarise(&report.records, p.min_psnr, p.z));
        let summary = serde_json::json!({
            "frames_rendered": todo.len(), "frames_skipped": skipped, "shard": [k, n], "seconds": secs, "seconds_per_frame": spf,
            "rays_per_second": rps, "device": info.name, "driver": info.driver, "outputs": self.outputs, "numeric": opts.numeric.name(),
            "samples": model.config.cascade_samples, "background_pass": opts.background_pass(&model.config), "tile_rays": opts.tile_rays, "peak_device_bytes": ctx.peak_bytes(),
            "mlp_evals_per_ray": report.mlp_evals_per_ray, "knobs": plan.as_ref().map_or(Knobs::of(&opts), |p| p.first()), "fast": probe,
            "checked": check, "frames": report.records,
        });
        let json = job.summary_file();
        let text = serde_json::to_string_pretty(&summary).expect("a JSON value");
        crate::io::write_atomic(&json, text.as_bytes()).map_err(JobError::write(&json))?;
        Ok(PathSummary {
            views: views.clone(),
            path_fps,
            rendered: todo.len(),
            skipped,
            seconds: secs,
            seconds_per_frame: spf,
            rays_per_second: rps,
            device: info.name.clone(),
            driver: info.driver.clone(),
            peak_device_bytes: ctx.peak_bytes(),
            checked: check.zip(plan.as_ref().map(|p| p.z)),
            json,
        })
    }

    fn plan_settings(&self, plots: bool) -> PlanSettings<'_> {
        PlanSettings {
            tuning: &self.tuning,
            seconds_per_frame: self.seconds_per_frame,
            pixel_interp: self.pixel_interp,
            min_depth: self.min_depth,
            plots: plots.then_some((self.out.as_path(), self.model.as_path())),
        }
    }

    /// Every camera of the path at its rendered size, checked (names as file stems), and the
    /// frame rate its file states.
    pub fn cameras(&self) -> Result<(Vec<View>, Option<f64>), JobError> {
        let src = &self.path;
        let (mut views, fps) = self.read_path()?;
        if views.is_empty() {
            return Err(JobError::Input {
                path: src.clone(),
                why: "the path has no cameras".into(),
            });
        }
        for v in &mut views {
            let (w, h) = self.frame_size(v)?;
            *v = v.resized(w, h);
            // Every camera of the path, whatever file it came from, at the size rendered.
            v.camera().check().map_err(|why| JobError::Input {
                path: src.clone(),
                why: format!("frame `{}`: {why}", v.name),
            })?;
            // A name read from a path file never becomes a path unchecked.
            crate::scene::names::check(&v.name, src)?;
        }
        Ok((views, fps))
    }

    /// The cameras of the path, and the frame rate the path file states (nerfstudio's `fps`).
    fn read_path(&self) -> Result<(Vec<View>, Option<f64>), JobError> {
        let path = &self.path;
        // A split folder itself (intrinsics/ + pose/, e.g. a dataset's camera_path/).
        if path.join("pose").is_dir() && path.join("intrinsics").is_dir() {
            return Ok((formats::nerfpp::read_split(path, None, 1)?, None));
        }
        if path.is_dir() {
            let ds = formats::read(path, formats::Format::Auto, &ReadOptions::default())?;
            let views = ds
                .splits
                .get(&self.split)
                .cloned()
                .ok_or_else(|| JobError::Input {
                    path: path.clone(),
                    why: format!(
                        "no split `{}` (has: {})",
                        self.split,
                        ds.splits.keys().cloned().collect::<Vec<_>>().join(", ")
                    ),
                })?;
            return Ok((views, None));
        }
        let dp = self
            .path_transform
            .as_deref()
            .map(crate::scene::nerfstudio::DataparserTransform::read)
            .transpose()?;
        let scene = self
            .path_scene
            .as_deref()
            .map(crate::scene::nerfstudio::scene_similarity)
            .transpose()?;
        Ok(crate::scene::camera_file::read_camera_file(
            path,
            dp.as_ref(),
            scene.as_ref(),
        )?)
    }

    /// A path camera's frame size after the scale, the width and the height.
    fn frame_size(&self, v: &View) -> Result<(usize, usize), JobError> {
        let (mut w, mut h) = (v.width, v.height);
        if let Some(s) = self.scale {
            if !(s > 0.0 && s.is_finite()) {
                return Err(JobError::setting(Setting::Scale, s, "must be positive"));
            }
            (w, h) = (
                ((w as f64) * s).round().max(1.0) as usize,
                ((h as f64) * s).round().max(1.0) as usize,
            );
        }
        (w, h) = (self.width.unwrap_or(w), self.height.unwrap_or(h));
        check_size(w, h).map_err(|why| JobError::Input {
            path: self.path.clone(),
            why: format!("camera `{}` at the size rendered: {why}", v.name),
        })?;
        Ok((w, h))
    }

    /// Known outputs, and no background output of a bounded model.
    fn check_outputs(&self, model: &Model) -> Result<(), JobError> {
        for o in &self.outputs {
            if !OUTPUTS.contains(&o.as_str()) {
                return Err(JobError::setting(
                    Setting::Outputs,
                    "",
                    format!("unknown output `{o}` (choose from {})", OUTPUTS.join(", ")),
                ));
            }
            if o == "bg" && !model.config.background.is_nerf() {
                return Err(JobError::setting(Setting::Outputs, "bg", format!(
                    "{} is a bounded scene (background `none`): it has no background volume to render (fg, rgb, depth, bg_lambda and weights_sum are there)",
                    self.model.display()
                )));
            }
        }
        Ok(())
    }

    /// What the frames come from, frame by frame, and one process per output folder (shards of
    /// one job side by side, each shard once), held until the job ends: a re-run with another
    /// model or other settings never keeps frames of the old one while render.json describes
    /// the new.
    fn begin_record(
        &self,
        model: &Model,
        model_sha256: String,
        views: &[View],
    ) -> Result<FramesRecord, JobError> {
        let key = self.frames_key(model, model_sha256, views);
        let names: Vec<String> = views.iter().map(|v| v.name.clone()).collect();
        Ok(FramesRecord::begin(
            &self.out,
            key,
            &names,
            self.shard,
            self.force,
            &|name| {
                frame_files(&self.out, name, &self.outputs)
                    .into_iter()
                    .map(|(_, p)| p)
                    .collect()
            },
        )?)
    }
}

impl PathRender {
    /// The key of the job's frames (`frames.json`): the model file's SHA-256 (`model_sha256`,
    /// of the bytes that were parsed) and that of every setting that changes a pixel (numeric
    /// mode, sample counts, MLP path, the approximation knobs as asked for, the near bound, each
    /// frame's camera and size), so that a re-run never mixes frames of another model or other
    /// settings with the new ones. The tile size is left out: it changes no pixel.
    pub fn frames_key(
        &self,
        model: &Model,
        model_sha256: String,
        views: &[View],
    ) -> crate::frames_record::FramesKey {
        use sha2::Digest as _;
        let mut tuning = self.tuning.clone();
        tuning.tile_rays = 0;
        let mut h = sha2::Sha256::new();
        // The settings' debug form: the same text the keys of earlier versions hashed.
        h.update(format!(
            "{tuning:?}|{:?}|{}|{:?}",
            model.config, self.min_depth, self.seconds_per_frame
        ));
        if let Some(t) = self.pixel_interp {
            // Appended only where given, so the keys of folders made before interpolation hold.
            h.update(format!("|pixel-interp {t}"));
        }
        h.update(crate::train::dataset_sha256(views));
        crate::frames_record::FramesKey {
            model: self.model.display().to_string(),
            model_sha256,
            settings_sha256: crate::train::hex(&h.finalize()),
        }
    }
}

/// A view's size: both sides positive, at most [`MAX_VIEW_PIXELS`] pixels (larger sizes are a
/// typo or a hostile camera file, and would allocate their rays on the host without bound).
fn check_size(w: usize, h: usize) -> Result<(), String> {
    if w == 0 || h == 0 {
        return Err(format!("width and height must be positive (got {w}x{h})"));
    }
    if (w as u64).saturating_mul(h as u64) > MAX_VIEW_PIXELS {
        return Err(format!(
            "{w}x{h} is more than the {MAX_VIEW_PIXELS} pixels a view may have"
        ));
    }
    Ok(())
}

/// One view to a PNG, from an intrinsics and a pose file (NeRF++'s 4x4 text matrices).
#[derive(Clone, Debug)]
pub struct ViewRender {
    pub model: PathBuf,
    pub intrinsics: PathBuf,
    pub pose: PathBuf,
    pub width: usize,
    pub height: usize,
    pub min_depth: f32,
    /// Image-space interpolation's tolerance (the view then checks itself, as a path's frame).
    pub pixel_interp: Option<f32>,
    /// The time budget, seconds (the fastest knob set that fits it).
    pub seconds_per_frame: Option<f64>,
    /// The PNG written.
    pub out: PathBuf,
    pub tuning: RenderTuning,
}

impl ViewRender {
    /// The view of `model` through the camera of `intrinsics` and `pose` at `width` x `height`,
    /// into `out`, with the command line's defaults (exact).
    pub fn new(
        model: impl Into<PathBuf>,
        (intrinsics, pose): (impl Into<PathBuf>, impl Into<PathBuf>),
        (width, height): (usize, usize),
        out: impl Into<PathBuf>,
    ) -> Self {
        Self {
            model: model.into(),
            intrinsics: intrinsics.into(),
            pose: pose.into(),
            width,
            height,
            min_depth: 1e-4,
            pixel_interp: None,
            seconds_per_frame: None,
            out: out.into(),
            tuning: RenderTuning::default(),
        }
    }
}

/// What a single view's render did.
#[derive(Debug)]
pub struct ViewSummary {
    pub seconds: f64,
    pub rays_per_second: f64,
    pub device: String,
    /// Its check, where it followed a plan (the fast mode), and the plan's bound's z.
    pub check: Option<(FrameRecord, f64)>,
}

impl ViewRender {
    /// Renders the view on `ctx` (in the fast mode under a probed, checked plan, as a path's
    /// frame) and writes the PNG.
    pub fn run(
        &self,
        ctx: &crate::gpu::Context,
        progress: &dyn Progress,
    ) -> Result<ViewSummary, JobError> {
        use crate::scene::matrix_txt;
        let model = self.tuning.with_samples(Model::load(&self.model)?)?;
        let (w, h) = (self.width, self.height);
        check_size(w, h).map_err(|why| JobError::setting(Setting::Size, "", why))?;
        let (kp, pp) = (&self.intrinsics, &self.pose);
        let k = matrix_txt::load(kp)?;
        matrix_txt::check_intrinsics(&k, kp)?;
        let c2w = matrix_txt::load(pp)?;
        matrix_txt::check_pose(&c2w, pp)?;
        let cam = crate::rays::Camera {
            width: w,
            height: h,
            intrinsics: k,
            c2w,
        };
        cam.check().map_err(|why| JobError::Input {
            path: kp.clone(),
            why,
        })?;
        let rays = cam.rays(self.min_depth);
        crate::nerf::check_rays(&rays)
            .map_err(|e| JobError::from(e).within(format!("camera {}", pp.display())))?;
        let mut opts = self.tuning.options(false, &model);
        opts.all_levels = false; // the image is the last level's
        let mut r = renderer(ctx, &model, &opts, progress)?;
        let settings = PlanSettings {
            tuning: &self.tuning,
            seconds_per_frame: self.seconds_per_frame,
            pixel_interp: self.pixel_interp,
            min_depth: self.min_depth,
            plots: None,
        };
        // The fast mode: the view checks itself like a path's frame (nerf::job).
        let plan = plan_job(
            &settings,
            &mut r,
            std::slice::from_ref(&cam),
            &opts,
            progress,
        )?;
        let t = Instant::now();
        let (out, check) = match &plan {
            Some((plan, _)) if !plan.is_exact() => {
                let frame = Frame {
                    camera: &cam,
                    min_depth: self.min_depth,
                    index: 0,
                    name: "view",
                };
                let (out, rec) = render_frame(&mut r, &frame, &opts, plan, &|_, _| {})?;
                (out, Some((rec, plan.z)))
            }
            _ => (r.render(&rays, &opts)?, None),
        };
        let seconds = t.elapsed().as_secs_f64();
        let fine = out.levels.last().ok_or(crate::nerf::RenderError::NoLevel)?;
        crate::image_io::write_png(&self.out, w, h, &fine.rgb)
            .map_err(JobError::write(&self.out))?;
        Ok(ViewSummary {
            seconds,
            rays_per_second: rays.len() as f64 / seconds,
            device: ctx.info().name.clone(),
            check,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::check_size;

    #[test]
    fn a_view_has_positive_sides_and_bounded_pixels() {
        assert!(check_size(1, 1).is_ok());
        assert!(check_size(0, 5).unwrap_err().contains("positive"));
        assert!(check_size(1 << 15, 1 << 14)
            .unwrap_err()
            .contains("pixels a view may have"));
    }
}
