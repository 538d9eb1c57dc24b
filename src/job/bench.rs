//! The render benchmark: forward throughput of a model (or a preset with seeded random
//! weights) on timed rays, every level and the last level alone, against the device's
//! multiply-add ceiling, with the 1280x720 frame extrapolated, the GPU time per stage and,
//! where asked, the knob table and its plot. The suite of fixed cases that compares machines
//! is [`crate::bench::suite`].

use std::path::PathBuf;

use crate::bench::{AluCeiling, KnobRow, StageRow, Throughput};
use crate::model::{Model, ModelConfig};
use crate::nerf::RenderOptions;

use super::progress::{Event, Progress};
use super::tuning::{renderer, RenderTuning};
use super::JobError;

/// What the benchmark measures; `Default` is the command line's (the tiny preset, 4,096 rays,
/// 3 repeats, a 1280x720 frame, no knob table).
#[derive(Clone, Debug)]
pub struct Bench {
    /// A model file (None: [`Bench::preset`] with seeded random weights).
    pub model: Option<PathBuf>,
    /// `tiny` or `paper`.
    pub preset: String,
    /// Rays timed, and timed renders (the median is kept, after one warm-up).
    pub rays: usize,
    pub repeats: usize,
    /// The frame the throughput is extrapolated to.
    pub frame: (usize, usize),
    /// The knob table on a frame of this size, its plot at [`Bench::plot`] (None: no table).
    pub knobs: Option<(usize, usize)>,
    pub plot: PathBuf,
    pub tuning: RenderTuning,
}

impl Default for Bench {
    fn default() -> Self {
        Self {
            model: None,
            preset: "tiny".into(),
            rays: 4096,
            repeats: 3,
            frame: (1280, 720),
            knobs: None,
            plot: "bench_knobs.png".into(),
            tuning: RenderTuning::default(),
        }
    }
}

/// The MLP path and tile a benchmark ran.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct MlpPath {
    /// The path in words (portable fp32, layered fp32 or cooperative matrices, with the shape).
    pub path: String,
    pub coopmat_shape: Option<String>,
    /// Samples one invocation computes (the layered MLP: 1).
    pub samples_per_invocation: u32,
    /// Outputs one invocation accumulates (the fused tile's, or a layered dispatch's).
    pub outputs_per_tile: u32,
    /// Inputs unrolled per step of the loop (the layered MLP: its widest layer, unrolled whole).
    pub unroll: u32,
}

impl MlpPath {
    /// The path and tile `r` runs: the fused kernel's tile, or where the layered MLP runs, its
    /// one sample per invocation, its outputs per invocation and its inputs unrolled whole.
    pub fn of(r: &crate::nerf::Renderer) -> Self {
        let tile = r.mlp_shape();
        let (spt, outs, unroll) = match r.layered() {
            Some(l) => (1, l.outputs_per_invocation(), l.widest_input()),
            None => (tile.spt, 4 * tile.acc, tile.unroll),
        };
        MlpPath {
            path: r.mlp_path(),
            coopmat_shape: r.coopmat_shape().map(|s| s.to_string()),
            samples_per_invocation: spt,
            outputs_per_tile: outs,
            unroll,
        }
    }
}

/// What the benchmark measured.
#[derive(Debug)]
pub struct BenchReport {
    pub device: crate::gpu::DeviceInfo,
    /// Where the weights came from, in words.
    pub origin: String,
    pub config: ModelConfig,
    /// The numeric mode it ran in.
    pub numeric: crate::model::NumericMode,
    /// Timed renders per figure (the median kept).
    pub repeats: usize,
    pub mlp: MlpPath,
    /// Every level returned.
    pub throughput: Throughput,
    /// Only the last level returned (as render, eval and camera paths do).
    pub last_level: Throughput,
    /// Whether the last level's coarse levels took their σ from the density lattice.
    pub coarse_lattice: bool,
    pub ceiling: AluCeiling,
    /// The extrapolated frame: its size and seconds.
    pub frame: (usize, usize, f64),
    pub peak_device_bytes: u64,
    /// GPU time per stage (empty where the device has no timestamps: why, then).
    pub stages: Result<(Vec<StageRow>, f64), String>,
    pub knobs: Vec<KnobRow>,
}

impl Bench {
    /// The model benchmarked and where its weights came from.
    pub fn model(&self) -> Result<(Model, String), JobError> {
        let (model, origin) = match &self.model {
            Some(p) => (Model::load(p)?, format!("model {}", p.display())),
            None => {
                let cfg = match self.preset.as_str() {
                    "tiny" => ModelConfig::tiny(),
                    "paper" => ModelConfig::paper(),
                    other => {
                        return Err(JobError::setting(
                            crate::nerf::Setting::Preset,
                            other,
                            "unknown preset (tiny, paper)",
                        ))
                    }
                };
                (
                    Model::random(cfg, 0),
                    format!("preset {} with seeded random weights (seed 0)", self.preset),
                )
            }
        };
        Ok((self.tuning.with_samples(model)?, origin))
    }

    /// Runs the benchmark on `ctx`.
    pub fn run(
        &self,
        ctx: &crate::gpu::Context,
        progress: &dyn Progress,
    ) -> Result<BenchReport, JobError> {
        let (model, origin) = self.model()?;
        let opts = self.tuning.options(false, &model);
        let mut r = renderer(ctx, &model, &opts, progress)?;
        let side = (self.rays as f64).sqrt().ceil() as usize;
        let mut rays = crate::bench::timing_camera(side, side).rays(1e-4);
        rays = rays.slice(0, self.rays.min(rays.len()));
        // Every level returned; the coarse levels' density lattice applies where only the last is.
        let all_opts = RenderOptions {
            coarse_lattice: false,
            ..opts.clone()
        };
        let t = crate::bench::forward(&mut r, &model, &rays, &all_opts, self.repeats)?;
        // What `render`, `eval` and camera paths run: the same last level, earlier levels σ only.
        let last_opts = RenderOptions {
            all_levels: false,
            ..opts.clone()
        };
        let t_last = crate::bench::forward(&mut r, &model, &rays, &last_opts, self.repeats)?;
        let (w, h) = self.frame;
        let frame_s = (w * h) as f64 / t.rays_per_s;
        let ceiling = crate::bench::alu_ceiling(ctx)?;
        let stages = stage_rows(
            ctx,
            &mut r,
            &rays,
            if opts.coarse_lattice {
                &last_opts
            } else {
                &all_opts
            },
        )?;
        let knobs = match self.knobs {
            Some(size) => {
                let rows =
                    crate::bench::knob_table(ctx, &model, &opts, size, self.tuning.budget())?;
                self.knob_plot(ctx, &rows, size, progress)?;
                rows
            }
            None => Vec::new(),
        };
        Ok(BenchReport {
            device: ctx.info().clone(),
            origin,
            config: model.config.clone(),
            numeric: opts.numeric,
            repeats: self.repeats,
            mlp: MlpPath::of(&r),
            throughput: t,
            last_level: t_last,
            coarse_lattice: opts.coarse_lattice,
            ceiling,
            frame: (w, h, frame_s),
            peak_device_bytes: ctx.peak_bytes(),
            stages,
            knobs,
        })
    }

    /// The knob table's plot: each knob's error against its time.
    fn knob_plot(
        &self,
        ctx: &crate::gpu::Context,
        rows: &[KnobRow],
        (w, h): (usize, usize),
        progress: &dyn Progress,
    ) -> Result<(), JobError> {
        let points: Vec<crate::plot::Point> = rows
            .iter()
            .map(|r| crate::plot::Point {
                label: r.knob.clone(),
                seconds: r.seconds,
                value: r.psnr_to_reference,
                within_budget: None,
            })
            .collect();
        let title = format!(
            "{}: each speed knob's PSNR to the fp32 exact render against its seconds per {w}x{h} frame",
            ctx.info().name,
        );
        let budget = self.tuning.budget();
        let label = format!("{budget} dB");
        let drawn = crate::plot::scatter_png(
            &self.plot,
            &crate::plot::Scatter {
                title: &title,
                x_label: "seconds per frame",
                y_label: "PSNR to the fp32 exact render (dB)",
                points: &points,
                chosen: None,
                budget_line: Some(crate::plot::Budget {
                    value: budget,
                    label: &label,
                    meaning:
                        "the PSNR to exact that the fast mode holds every frame to (its budget)",
                }),
                outside_budget: None,
            },
        )?;
        progress.event(&Event::Plot {
            path: &self.plot,
            has_font: drawn.has_font,
        });
        Ok(())
    }
}

/// Renders the timed rays once more with timestamp queries on: GPU time per stage (ray setup
/// and sampling, MLP per volume and level, compositing, transfers) and the wall time around
/// them; a device without timestamps gives why instead.
fn stage_rows(
    ctx: &crate::gpu::Context,
    renderer: &mut crate::nerf::Renderer,
    rays: &crate::rays::Rays,
    opts: &RenderOptions,
) -> Result<Result<(Vec<StageRow>, f64), String>, JobError> {
    if let Err(e) = ctx.set_profiling(true) {
        return Ok(Err(e.to_string()));
    }
    let t = std::time::Instant::now();
    let r = renderer.render(rays, opts);
    let wall = t.elapsed().as_secs_f64();
    let profile = ctx.profile()?.unwrap_or_default();
    ctx.set_profiling(false)?;
    r?;
    Ok(Ok((crate::bench::stage_rows(&profile, wall), wall)))
}
