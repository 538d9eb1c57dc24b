//! The evaluation: every view of a split rendered and compared with its image (PSNR, SSIM,
//! their masked variants, seconds per view), `eval.json` written; in the fast mode the probe
//! is scored against the images too and drawn (`NAME_fast.png` beside `NAME.json`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::model::Model;
use crate::scene::dataset::View;
use crate::scene::formats::{self, ReadOptions};

use super::probe::{plot_subject, write_probe_plot, PlotAgainst};
use super::progress::{Event, Progress};
use super::scores::scores;
pub use super::scores::{Means, ViewScores};
use super::tuning::{renderer, RenderTuning};
use super::JobError;

/// A split evaluated against its images.
#[derive(Clone, Debug)]
pub struct Evaluation {
    pub model: PathBuf,
    /// The dataset (any format `import` reads).
    pub data: PathBuf,
    pub split: String,
    /// At most this many of the split's views (those with an image).
    pub limit: Option<usize>,
    /// The results file.
    pub json: PathBuf,
    /// Where each view's truth | render | difference goes, where given.
    pub images: Option<PathBuf>,
    /// The colour RGBA images are composited over (None: the model's backdrop, else white).
    pub background: Option<[f32; 3]>,
    pub min_depth: f32,
    pub tuning: RenderTuning,
}

impl Evaluation {
    /// The evaluation of `model` on the test split of `data`, with the command line's
    /// defaults (exact, every view, `eval.json`).
    pub fn new(model: impl Into<PathBuf>, data: impl Into<PathBuf>) -> Self {
        Self {
            model: model.into(),
            data: data.into(),
            split: "test".into(),
            limit: None,
            json: "eval.json".into(),
            images: None,
            background: None,
            min_depth: 1e-4,
            tuning: RenderTuning::default(),
        }
    }

    /// Where the fast mode draws its probe's quality against time: beside the results JSON,
    /// `NAME_fast.png` for `NAME.json`.
    pub fn fast_plot(&self) -> PathBuf {
        let stem = self
            .json
            .file_stem()
            .map_or_else(|| "eval".into(), |s| s.to_string_lossy().into_owned());
        self.json.with_file_name(format!("{stem}_fast.png"))
    }
}

/// What an evaluation measured; the results file holds it too.
#[derive(Debug)]
pub struct EvalSummary {
    pub views: Vec<ViewScores>,
    /// Views whose render equals the image exactly.
    pub identical_views: usize,
    pub mean: Means,
    pub device: String,
}

impl Evaluation {
    /// Runs the evaluation on `ctx`; each view's scores go to `progress` as they come.
    pub fn run(
        &self,
        ctx: &crate::gpu::Context,
        progress: &dyn Progress,
    ) -> Result<EvalSummary, JobError> {
        let model = self.tuning.with_samples(Model::load(&self.model)?)?;
        let bgc = self
            .background
            .unwrap_or_else(|| model.config.background.colour().unwrap_or([1.0; 3]));
        let views = self.views()?;
        let mut opts = self.tuning.options(false, &model);
        opts.all_levels = false; // scores are the last level's
        let mut r = renderer(ctx, &model, &opts, progress)?;
        // The fast mode: the probe spreads over every view (up to fast::PROBE_FRAMES of them),
        // its pixels compared with the views' images too: the probe's error against the
        // truth, next to its time.
        let probe = if self.tuning.fast() {
            let cams: Vec<_> = views.iter().map(|v| v.camera()).collect();
            let image_of = |i: usize| -> Result<Vec<[f64; 3]>, JobError> {
                let img = views[i].image.as_ref().expect("retained above");
                let (_, _, px) = formats::nerfpp::load_rgb(img, bgc)?;
                Ok(px.iter().map(|p| p.map(f64::from)).collect())
            };
            let p = super::probe::probe_job(
                &mut r,
                &cams,
                self.min_depth,
                &opts,
                self.tuning.budget(),
                Some(&image_of),
                progress,
            )?;
            let v = &views[0];
            let subject = plot_subject(Some(&self.model), &ctx.info().name, (v.width, v.height));
            write_probe_plot(
                &self.fast_plot(),
                &p,
                (v.width * v.height, &subject),
                p.chosen,
                PlotAgainst::Truth,
                progress,
            )?;
            opts = p.chosen.apply(&opts);
            Some(p)
        } else {
            None
        };
        if let Some(dir) = &self.images {
            std::fs::create_dir_all(dir).map_err(JobError::write(dir))?;
        }
        let mut evals = 0.0;
        let mut rows = Vec::new();
        for (i, v) in views.iter().enumerate() {
            let (w, h, gt, mask) = load_truth(v, bgc)?;
            let t = Instant::now();
            let out = r
                .render(&v.camera().rays(self.min_depth), &opts)
                .map_err(|e| JobError::from(e).within(format!("view `{}`", v.name)))?;
            let seconds = t.elapsed().as_secs_f64();
            evals += out.mlp_evals_per_ray() / views.len() as f64;
            let pred = &out.levels.last().expect("a level").rgb;
            let row = scores(&v.name, pred, &gt, mask.as_deref(), (w, h), seconds)
                .map_err(|e| e.within(format!("view `{}`", v.name)))?;
            if let Some(dir) = &self.images {
                write_side_by_side(&dir.join(format!("{}.png", v.name)), w, h, &gt, pred)?;
            }
            progress.event(&Event::Scored {
                row: &row,
                index: i,
                of: views.len(),
            });
            rows.push(row);
        }
        let identical_views = rows.iter().filter(|r| r.identical).count();
        let mean = Means::of(&rows);
        let device = ctx.info().name.clone();
        let j = serde_json::json!({
            "model": self.model.display().to_string(), "samples": model.config.cascade_samples, "data": self.data.display().to_string(), "split": self.split, "device": device,
            "numeric": opts.numeric.name(), "views": rows, "mlp_evals_per_ray": evals, "fast": probe,
            "views_identical": identical_views,
            "views_identical_doc": format!("views whose render equals the ground truth exactly (PSNR +∞): counted at {} dB in psnr and the mean", crate::metrics::PSNR_IDENTICAL_DB),
            "mean": mean,
        });
        let text = serde_json::to_string_pretty(&j).expect("a JSON value");
        crate::io::write_atomic(&self.json, text.as_bytes())
            .map_err(JobError::write(&self.json))?;
        Ok(EvalSummary {
            views: rows,
            identical_views,
            mean,
            device,
        })
    }

    /// The views of the split that have an image, at most [`Evaluation::limit`] of them.
    pub fn views(&self) -> Result<Vec<View>, JobError> {
        let ds = formats::read(&self.data, formats::Format::Auto, &ReadOptions::default())?;
        let input = |why: String| JobError::Input {
            path: self.data.clone(),
            why,
        };
        let mut views = ds.splits.get(&self.split).cloned().ok_or_else(|| {
            input(format!(
                "no split `{}` (has: {})",
                self.split,
                ds.splits.keys().cloned().collect::<Vec<_>>().join(", ")
            ))
        })?;
        views.retain(|v| v.image.is_some());
        if views.is_empty() {
            return Err(input(format!(
                "split `{}` has no images to compare with",
                self.split
            )));
        }
        if let Some(l) = self.limit {
            views.truncate(l);
        }
        Ok(views)
    }
}

/// A view's image (composited on `bgc`) and mask, checked against its camera's size and
/// SSIM's window.
#[allow(clippy::type_complexity)]
fn load_truth(
    v: &View,
    bgc: [f32; 3],
) -> Result<(usize, usize, Vec<[f64; 3]>, Option<Vec<bool>>), JobError> {
    let img = v.image.as_ref().expect("retained above");
    let (w, h, gt) = formats::nerfpp::load_rgb(img, bgc)?;
    let input = |why: String| JobError::Input {
        path: img.clone(),
        why,
    };
    if (w, h) != (v.width, v.height) {
        return Err(input(format!(
            "image is {w}x{h}, camera says {}x{}",
            v.width, v.height
        )));
    }
    let m = crate::metrics::SSIM_MIN_SIZE;
    if w < m || h < m {
        return Err(input(format!(
            "image is {w}x{h}; SSIM needs at least {m}x{m} pixels"
        )));
    }
    let gt: Vec<[f64; 3]> = gt.iter().map(|p| p.map(f64::from)).collect();
    let mask: Option<Vec<bool>> = match &v.mask {
        Some(m) => {
            let (mw, mh, px) = formats::nerfpp::load_rgb(m, [0.0; 3])?;
            if (mw, mh) != (w, h) {
                return Err(JobError::Input {
                    path: m.clone(),
                    why: format!("mask is {mw}x{mh}, its image {} is {w}x{h}", img.display()),
                });
            }
            Some(px.iter().map(|p| p[0] > 0.5).collect())
        }
        None => None,
    };
    Ok((w, h, gt, mask))
}

/// The truth, the render and their difference (x4) side by side.
fn write_side_by_side(
    p: &Path,
    w: usize,
    h: usize,
    gt: &[[f64; 3]],
    pred: &[[f64; 3]],
) -> Result<(), JobError> {
    let mut side = vec![[0.0; 3]; 3 * w * h];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            side[y * 3 * w + x] = gt[i];
            side[y * 3 * w + w + x] = pred[i];
            side[y * 3 * w + 2 * w + x] =
                [0, 1, 2].map(|c| (4.0 * (pred[i][c] - gt[i][c]).abs()).min(1.0));
        }
    }
    crate::image_io::write_png(p, 3 * w, h, &side).map_err(JobError::write(p))
}
