//! How a render is tuned ([`RenderTuning`]: batching, MLP path and tile, the knobs that leave
//! samples out, the fast mode's budget), shared by the path job, the single view, the
//! evaluation and the benchmark; the [`RenderOptions`] it makes for a model, and the renderer
//! built for them with its grids up front.

use crate::model::{Model, NumericMode};
use crate::nerf::{MlpChoice, RenderOptions, Renderer, Setting};

use super::progress::{Event, Progress};
use super::JobError;

/// How a render is tuned. `Default` is the command line's defaults: exact, the driver's MLP
/// tile, the model's own numeric mode and sample counts. Each field is documented where the
/// command line's `--help` says it (docs/CLI.md), under the flag of the same name.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderTuning {
    /// Rays per GPU batch (device memory is bounded by this, not by the image).
    pub tile_rays: usize,
    /// Samples per portable fused-MLP invocation (0: the driver's default).
    pub mlp_spt: u32,
    /// Vec4 output blocks per portable fused-MLP tile (0: the driver's default).
    pub mlp_acc: u32,
    /// Inputs per unrolled chunk of the portable fused MLP (0: the driver's default).
    pub mlp_unroll: u32,
    /// Numeric mode (None: the model's metadata, else official).
    pub numeric: Option<NumericMode>,
    /// Fused-MLP path.
    pub mlp: MlpChoice,
    /// No background work behind a foreground whose transmittance is below this (0: exact).
    pub skip_spent: f32,
    /// Early ray termination below this transmittance (0: exact).
    pub early_stop: f32,
    /// Samples per ray in each segment of early termination.
    pub segment: u32,
    /// The fastest knob set within [`RenderTuning::min_psnr`] of the exact render, chosen by
    /// a probe and checked on every frame.
    pub fast: bool,
    /// The fast mode's budget in dB of PSNR to the exact render (implies `fast`; None: 45).
    pub min_psnr: Option<f64>,
    /// Known-empty space below this σ left out (0: exact).
    pub empty_below: f32,
    /// The background grid's own threshold (None: `empty_below`).
    pub empty_below_bg: Option<f32>,
    /// Cells per axis of the foreground occupancy grid.
    pub empty_grid: u32,
    /// The coarse level's foreground σ from a density lattice.
    pub coarse_lattice: bool,
    /// Per-ray importance counts in the last level (0: off).
    pub adaptive_samples: f32,
    /// Samples per cascade level (None: the model's own).
    pub samples: Option<Vec<usize>>,
}

impl Default for RenderTuning {
    fn default() -> Self {
        Self {
            tile_rays: 4096,
            mlp_spt: 0,
            mlp_acc: 0,
            mlp_unroll: 0,
            numeric: None,
            mlp: MlpChoice::Auto,
            skip_spent: 0.0,
            early_stop: 0.0,
            segment: 16,
            fast: false,
            min_psnr: None,
            empty_below: 0.0,
            empty_below_bg: None,
            empty_grid: 128,
            coarse_lattice: false,
            adaptive_samples: 0.0,
            samples: None,
        }
    }
}

impl RenderTuning {
    /// `model` with the sample counts of [`RenderTuning::samples`], where given.
    pub fn with_samples(&self, mut model: Model) -> Result<Model, JobError> {
        if let Some(s) = &self.samples {
            let levels = model.config.cascade_samples.len();
            let list = s
                .iter()
                .map(|n| n.to_string())
                .collect::<Vec<_>>()
                .join(",");
            if s.len() != levels {
                return Err(JobError::setting(
                    Setting::Samples,
                    list,
                    format!("the model has {levels} cascade levels, so give {levels} counts"),
                ));
            }
            model.config.cascade_samples = s.clone();
            // What every model file must satisfy, and what the fused kernels hold.
            let bad = |e: String| JobError::setting(Setting::Samples, &list, e);
            model.config.validate().map_err(|e| bad(e.to_string()))?;
            crate::nerf::params::descriptors(&model).map_err(|e| bad(e.to_string()))?;
        }
        Ok(model)
    }

    /// Whether the fast mode (or its budget) asks for a probe.
    pub fn fast(&self) -> bool {
        self.fast || self.min_psnr.is_some()
    }

    /// The fast mode's budget (dB of PSNR to the exact render).
    pub fn budget(&self) -> f64 {
        self.min_psnr.unwrap_or(crate::nerf::fast::DEFAULT_MIN_PSNR)
    }

    /// The render options these settings make for `model` (every level returned; a caller
    /// that keeps only the last sets `all_levels` off).
    pub fn options(&self, debug: bool, model: &Model) -> RenderOptions {
        RenderOptions {
            tile_rays: self.tile_rays,
            debug,
            all_levels: true,
            spent_below: self.skip_spent,
            stop_below: self.early_stop,
            segment: self.segment,
            empty_below: self.empty_below,
            empty_below_bg: self.empty_below_bg,
            empty_grid: self.empty_grid,
            coarse_lattice: self.coarse_lattice,
            adaptive: self.adaptive_samples,
            mlp_spt: self.mlp_spt,
            mlp_acc: self.mlp_acc,
            mlp_unroll: self.mlp_unroll,
            numeric: self.numeric.unwrap_or_else(|| model.numeric_mode()),
            // A bounded scene has no background volume.
            background: model.config.background.is_nerf(),
            mlp: self.mlp,
            bg_pdf: None,
        }
    }
}

/// A renderer for `opts`, with its occupancy grids and density lattices built up front (and
/// said so to `progress`) where `opts` asks for them, so that the build is not hidden in the
/// first frame.
pub fn renderer(
    ctx: &crate::gpu::Context,
    model: &Model,
    opts: &RenderOptions,
    progress: &dyn Progress,
) -> Result<Renderer, JobError> {
    use crate::nerf::occupancy;
    let mut r = Renderer::new(ctx, model, opts)?;
    if opts.empty_below > 0.0 {
        let t = std::time::Instant::now();
        progress.event(&Event::GridsBuilding {
            fg_cells: opts.empty_grid,
            bg_cells: occupancy::bg_res_for(opts.empty_grid),
            thresholds: opts.empty_thresholds(),
            opacity: occupancy::cell_opacity(opts.empty_thresholds(), opts.empty_grid),
        });
        let g = r.occupancy(opts.empty_grid, opts.empty_thresholds())?;
        let last = g.levels.len() - 1;
        progress.event(&Event::GridsBuilt {
            seconds: t.elapsed().as_secs_f64(),
            fg_occupied: g.occupied_fraction(last),
            bg_occupied: g.bg_occupied_fraction(last),
        });
    }
    if opts.coarse_lattice {
        let t = std::time::Instant::now();
        progress.event(&Event::LatticesBuilding {
            cells: opts.empty_grid,
        });
        r.density_lattices(opts.empty_grid)?;
        progress.event(&Event::LatticesBuilt {
            seconds: t.elapsed().as_secs_f64(),
        });
    }
    Ok(r)
}
