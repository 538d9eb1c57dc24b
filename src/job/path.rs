//! A camera path rendered to a folder of frames, the core of [`super::render::PathRender`]. It owns which
//! frames a shard renders and which are already complete (a re-run keeps finished frames, a
//! killed run's temporary files are removed), the files each frame's outputs go to (each written
//! atomically), and the render loop: exactly, through one tile pipeline across all frames, or
//! frame by frame under a checked plan ([`crate::nerf::job`]: every frame checks itself against
//! exact rays and falls back to a milder knob set where its bound misses the budget). Frames are
//! encoded and written on a second thread while the next one renders.
//!
//! What it leaves to [`super::render`]: reading the path, the folder lock and the frames record
//! (what the frames were made from), the probe that makes the plan and `render.json`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::progress::Progress;
use crate::nerf::job::{render_frame, Frame, FrameRecord, Ladder, Plan};
use crate::nerf::{RenderError, RenderOptions, Renderer};
use crate::output::LevelOutput;
use crate::rays::Camera;
use crate::scene::dataset::View;

/// The outputs a frame can have: `rgb`, `fg`, `bg` as PNG, the rest as one-channel EXR.
pub const OUTPUTS: [&str; 6] = ["rgb", "depth", "fg", "bg", "bg_lambda", "weights_sum"];

/// The files one frame's outputs go to: `NAME.png` (rgb), `NAME_fg.png`, `NAME_bg.png`,
/// `NAME_OUTPUT.exr`.
pub fn frame_files(dir: &Path, name: &str, outputs: &[String]) -> Vec<(String, PathBuf)> {
    outputs
        .iter()
        .map(|o| {
            let file = match o.as_str() {
                "rgb" => format!("{name}.png"),
                "fg" | "bg" => format!("{name}_{o}.png"),
                _ => format!("{name}_{o}.exr"),
            };
            (o.clone(), dir.join(file))
        })
        .collect()
}

/// Writes the requested outputs of one frame (each file atomically).
pub fn write_frame(
    dir: &Path,
    outputs: &[String],
    name: &str,
    (w, h): (usize, usize),
    l: &LevelOutput,
) -> Result<(), RenderError> {
    use crate::image_io::{write_exr_channel, write_png};
    let f32s = |v: &[f64]| v.iter().map(|x| *x as f32).collect::<Vec<_>>();
    for (o, file) in frame_files(dir, name, outputs) {
        let res = match o.as_str() {
            "rgb" => write_png(&file, w, h, &l.rgb),
            "fg" => write_png(&file, w, h, &l.fg_rgb),
            "bg" => write_png(&file, w, h, &l.bg_rgb),
            "depth" => write_exr_channel(&file, w, h, "Z", &f32s(&l.fg_depth)),
            "bg_lambda" => write_exr_channel(&file, w, h, "Y", &f32s(&l.bg_lambda)),
            _ => write_exr_channel(&file, w, h, "Y", &f32s(&l.fg_weights_sum)),
        };
        res.map_err(|e| RenderError::File {
            path: file.clone(),
            why: format!("cannot write: {e}"),
        })?;
    }
    Ok(())
}

/// What a path job renders and where.
pub struct PathJob<'a> {
    /// Every camera of the path (names already checked as file stems).
    pub views: &'a [View],
    /// The folder the frames go to.
    pub out: &'a Path,
    /// The outputs of each frame ([`OUTPUTS`]).
    pub outputs: &'a [String],
    /// This process renders the frames `i` with `i % count == index`.
    pub shard: (usize, usize),
    /// Render every frame of the shard again, complete or not.
    pub force: bool,
    /// The near bound of every ray.
    pub min_depth: f32,
    /// The folder's frames record ([`crate::frames_record`]): a frame is finished only where it
    /// records it, and each frame written is recorded. `None`: a frame is finished where its
    /// files exist (a caller that keeps no record).
    pub record: Option<&'a crate::frames_record::FramesRecord>,
}

/// What a job did.
#[derive(Debug, Default)]
pub struct PathReport {
    /// Frames rendered and written.
    pub rendered: usize,
    /// Rays rendered (the kept renders').
    pub rays: usize,
    /// Wall-clock seconds of the render loop, writes included.
    pub seconds: f64,
    /// MLP evaluations per ray, averaged over the frames.
    pub mlp_evals_per_ray: f64,
    /// Per frame of a checked job: the knobs kept, the estimate and its bound, the tries.
    pub records: Vec<FrameRecord>,
}

impl<'a> PathJob<'a> {
    /// This shard's frames.
    pub fn mine(&self) -> Vec<&'a View> {
        let (k, n) = self.shard;
        self.views
            .iter()
            .enumerate()
            .filter(|(i, _)| i % n.max(1) == k)
            .map(|(_, v)| v)
            .collect()
    }

    /// This shard's frames still to render: all with `force`, else those the record does not
    /// have as finished with these outputs, or missing a file.
    pub fn todo(&self) -> Vec<&'a View> {
        self.mine()
            .into_iter()
            .filter(|v| {
                self.force
                    || self
                        .record
                        .is_some_and(|r| !r.is_finished(&v.name, self.outputs))
                    || !frame_files(self.out, &v.name, self.outputs)
                        .iter()
                        .all(|(_, p)| p.is_file())
            })
            .collect()
    }

    /// The file this shard's summary goes to: `render.json`, or `render.KofN.json` for shard k
    /// of n.
    pub fn summary_file(&self) -> PathBuf {
        let (k, n) = self.shard;
        self.out.join(if n > 1 {
            format!("render.{k}of{n}.json")
        } else {
            "render.json".into()
        })
    }

    /// Removes the temporary files a killed run left for this shard's frames and its summary
    /// (no other shard writes them).
    pub fn remove_temp_files(&self) {
        crate::io::remove_temp_files_of(&self.summary_file());
        for v in self.mine() {
            for (_, p) in frame_files(self.out, &v.name, self.outputs) {
                crate::io::remove_temp_files_of(&p);
            }
        }
    }

    /// Renders `todo` (frames of [`Self::views`]) and writes their outputs: with `opts` through
    /// one tile pipeline across the frames where `plan` is None, else each frame under the
    /// plan (knob sets applied to `base`), starting along a [`Ladder`]. The writer runs on a
    /// second thread; a failed write stops the job and is the error returned.
    pub fn render(
        &self,
        renderer: &mut Renderer,
        todo: &[&View],
        opts: &RenderOptions,
        plan: Option<(&Plan, &RenderOptions)>,
        progress: &dyn Progress,
    ) -> Result<PathReport, RenderError> {
        let t0 = Instant::now();
        let (tx, rx) = std::sync::mpsc::sync_channel::<(String, (usize, usize), LevelOutput)>(1);
        let mut report = PathReport::default();
        std::thread::scope(|scope| -> Result<(), RenderError> {
            let writer = scope.spawn(move || -> Result<(), RenderError> {
                for (name, size, l) in rx {
                    write_frame(self.out, self.outputs, &name, size, &l)?;
                    if let Some(r) = self.record {
                        r.finish(&name, self.outputs)
                            .map_err(|e| RenderError::File {
                                path: self.out.join(crate::frames_record::FRAMES_RECORD),
                                why: e.to_string(),
                            })?;
                    }
                    progress.frame_written();
                }
                Ok(())
            });
            let rendered = match plan {
                None => self.render_exact(renderer, todo, opts, progress, &tx, &mut report),
                Some((plan, base)) => {
                    self.render_checked(renderer, todo, plan, base, progress, &tx, &mut report)
                }
            };
            drop(tx);
            let written = writer.join().map_err(|_| RenderError::WriterPanicked)?;
            // A failed write stopped the render: its error is the one that says why.
            written.and(rendered)
        })?;
        report.seconds = t0.elapsed().as_secs_f64();
        Ok(report)
    }

    fn render_exact(
        &self,
        renderer: &mut Renderer,
        todo: &[&View],
        opts: &RenderOptions,
        progress: &dyn Progress,
        tx: &std::sync::mpsc::SyncSender<(String, (usize, usize), LevelOutput)>,
        report: &mut PathReport,
    ) -> Result<(), RenderError> {
        let mut rays_total = 0usize;
        let frames = todo.iter().map(|v| {
            let rays = v.camera().rays(self.min_depth);
            crate::nerf::check_rays(&rays).map_err(|e| RenderError::Frame {
                name: v.name.clone(),
                cause: Box::new(e),
            })?;
            rays_total += rays.len();
            Ok(rays)
        });
        let mut evals = 0.0;
        let n = todo.len().max(1) as f64;
        let sent = renderer.render_frames(
            frames,
            opts,
            &|_, done, total| progress.rays(done, total),
            &mut |f, mut out| {
                evals += out.mlp_evals_per_ray() / n;
                let v = todo[f];
                let l = out.levels.pop().ok_or(RenderError::NoLevel)?;
                // A send fails only when the writer stopped (a failed write): stop rendering
                // at once; the writer's error is the one reported.
                tx.send((v.name.clone(), (v.width, v.height), l))
                    .map_err(|_| RenderError::WriterStopped)
            },
        );
        report.rendered = todo.len();
        report.rays = rays_total;
        report.mlp_evals_per_ray = evals;
        sent
    }

    #[allow(clippy::too_many_arguments)]
    fn render_checked(
        &self,
        renderer: &mut Renderer,
        todo: &[&View],
        plan: &Plan,
        base: &RenderOptions,
        progress: &dyn Progress,
        tx: &std::sync::mpsc::SyncSender<(String, (usize, usize), LevelOutput)>,
        report: &mut PathReport,
    ) -> Result<(), RenderError> {
        let mut ladder = Ladder::default();
        let n = todo.len().max(1) as f64;
        for (f, v) in todo.iter().enumerate() {
            let this = ladder.plan(plan);
            let index = self
                .views
                .iter()
                .position(|w| std::ptr::eq(w, *v))
                .unwrap_or(f);
            let camera: Camera = v.camera();
            let spec = Frame {
                camera: &camera,
                min_depth: self.min_depth,
                index,
                name: &v.name,
            };
            let (mut out, mut rec) = render_frame(renderer, &spec, base, &this, &|done, total| {
                progress.rays(done, total)
            })
            .map_err(|e| RenderError::Frame {
                name: v.name.clone(),
                cause: Box::new(e),
            })?;
            ladder.update(plan, &mut rec);
            report.rays += v.width * v.height;
            report.mlp_evals_per_ray += rec.mlp_evals_per_ray / n;
            if rec.attempts.len() > 1 {
                progress.note(&fallback_note(&v.name, plan.min_psnr, &rec));
            }
            let l = out.levels.pop().ok_or(RenderError::NoLevel)?;
            report.records.push(rec);
            report.rendered += 1;
            if tx.send((v.name.clone(), (v.width, v.height), l)).is_err() {
                // The writer stopped (a failed write): its error is the one reported.
                return Ok(());
            }
        }
        Ok(())
    }
}

/// The line a frame that fell back prints: the sets that missed the budget, with their
/// estimates, and the one that rendered it.
pub fn fallback_note(name: &str, min_psnr: f64, rec: &FrameRecord) -> String {
    let tried: Vec<String> = rec.attempts[..rec.attempts.len().saturating_sub(1)]
        .iter()
        .map(|a| match a.estimate {
            Some(e) => format!(
                "{} (estimated {:.2} dB, bound {:.2} dB)",
                a.flags, e.psnr, e.psnr_lower
            ),
            None => a.flags.clone(),
        })
        .collect();
    format!(
        "frame `{name}`: under the {min_psnr} dB budget with {}; rendered with {}",
        tried.join(", then "),
        rec.flags
    )
}
