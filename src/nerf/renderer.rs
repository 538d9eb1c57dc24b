//! The GPU forward renderer. Per tile of rays, each cascade level is one readable list of
//! dispatches: `sample_fg`, `sample_bg` → (`cull_fg`, `cull_bg`, where samples are left out) →
//! `mlp_fwd_fg`, `mlp_fwd_bg` → `composite_fwd`;
//! the fine level samples from the coarse level's weights. fg and bg are two instances of the
//! same stages, joined in `composite_fwd` via `bg_lambda`.

use crate::abi::render::{MlpFwdPush, RayIn};
use crate::gpu::{Buffer, Context, Memory, Pipeline, Recorder};
use crate::kernels::k;
use crate::model::{Model, ModelConfig, NumericMode};
use crate::nerf::forward::{ForwardPipes, LayeredMlp, MlpKernels, MlpParams};
use crate::nerf::lattice::{DensityLattice, FgLattice};
use crate::nerf::occupancy::{Occupancy, SigmaSource};
use crate::nerf::options::{
    check_empty, check_grid, check_threshold, MlpChoice, MlpTile, RenderError, RenderOptions,
    Setting,
};
use crate::nerf::params::pack;

mod stream;
mod workspace;
use workspace::Workspace;

/// The cooperative-matrix MLP's resources.
struct CoopMlp {
    shape: super::coopmat::Shape,
    /// Samples per workgroup (`TILE_M`).
    tile_m: u32,
    w16: Buffer,
    bias: Buffer,
    nets: Buffer,
}
/// The GPU's σ for [`Occupancy::build`] of grids at `res` cells per axis, kept for the next
/// build at the same resolution (the lattice depends on the resolution only, so grids of other
/// thresholds need no new σ).
struct GpuSigma<'r> {
    renderer: &'r Renderer,
    res: u32,
}

impl SigmaSource for GpuSigma<'_> {
    type Error = RenderError;
    fn has_background(&self) -> bool {
        self.renderer.config.background.is_nerf()
    }
    fn sigma(
        &mut self,
        level: usize,
        volume: crate::model::Volume,
        points: &[[f32; 4]],
    ) -> Result<Vec<f32>, RenderError> {
        let mut cache = self.renderer.lattice_sigma.borrow_mut();
        if cache.0 != self.res {
            *cache = (self.res, Default::default());
        }
        let key = (level, volume == crate::model::Volume::Bg);
        if let Some(s) = cache.1.get(&key).filter(|s| s.len() == points.len()) {
            return Ok(s.clone());
        }
        let s = self.renderer.sigma(level, volume, points)?;
        cache.1.insert(key, s.clone());
        Ok(s)
    }
}

/// σ at the occupancy lattice of one resolution, per (level, background).
type LatticeSigma = (u32, std::collections::HashMap<(usize, bool), Vec<f32>>);

pub struct Renderer {
    ctx: Context,
    config: ModelConfig,
    pipes: ForwardPipes,
    params: Buffer,
    nets: Buffer,
    mlp: MlpTile,
    numeric: NumericMode,
    coop: Option<CoopMlp>,
    ws: Vec<Workspace>,
    /// The occupancy grids in use and their device copies (fg, bg).
    occupancy: Option<(Occupancy, [Buffer; 2])>,
    /// σ at the lattice the last grids were built from (see [`GpuSigma`]).
    lattice_sigma: std::cell::RefCell<LatticeSigma>,
    /// The density lattices in use (levels before the last) and their device copy.
    lattices: Option<(Vec<DensityLattice>, Buffer)>,
}

impl Renderer {
    pub fn new(ctx: &Context, model: &Model, opts: &RenderOptions) -> Result<Self, RenderError> {
        let (arena, nets) = pack(model)?;
        let tile = MlpTile::resolve(opts, ctx.info())?;
        check_empty(opts)?;
        let coop = Self::coop_mlp(ctx, model, opts.mlp)?;
        let mlp = match &coop {
            Some(c) => MlpKernels::Coopmat {
                shape: c.shape,
                tile_m: c.tile_m,
            },
            None => MlpKernels::Portable { tile, train: false },
        };
        // The compaction stages are built on first use: an exact render never compacts.
        let mut pipes = ForwardPipes::new(ctx, &model.config, opts.numeric, mlp, opts.bg_pdf)?;
        if coop.is_none() && opts.mlp.layered(ctx.info()) {
            pipes.layered = Some(LayeredMlp::new(ctx, &nets, opts.numeric)?);
        }
        Ok(Self {
            ctx: ctx.clone(),
            config: model.config.clone(),
            pipes,
            params: Buffer::from_slice(ctx, "params", &arena)?,
            nets: Buffer::from_slice(ctx, "nets", &nets)?,
            mlp: tile,
            numeric: opts.numeric,
            coop,
            ws: Vec::new(),
            occupancy: None,
            lattice_sigma: Default::default(),
            lattices: None,
        })
    }

    /// The occupancy grids of this model at `res` foreground cells per axis and thresholds
    /// `sigma_below` (foreground, background), built on the GPU from the model's own nets (σ at every lattice point, see
    /// [`crate::nerf::occupancy`]) and kept for later renders.
    pub fn occupancy(
        &mut self,
        res: u32,
        sigma_below: [f32; 2],
    ) -> Result<&Occupancy, RenderError> {
        check_threshold(sigma_below[0], Setting::EmptyBelow)?;
        check_threshold(sigma_below[1], Setting::EmptyBelowBg)?;
        check_grid(res)?;
        let fresh = !matches!(&self.occupancy, Some((o, _)) if o.res == res && o.sigma_below == sigma_below);
        if fresh {
            let levels = self.config.cascade_samples.len();
            let sigma = GpuSigma {
                renderer: self,
                res,
            };
            let grid = Occupancy::build(res, sigma_below, levels, sigma)?;
            self.set_occupancy(grid)?;
        }
        Ok(&self.occupancy.as_ref().expect("set above").0)
    }

    /// The density lattices of the levels before the last at `res` cells per axis (σ of each
    /// level's foreground net at the occupancy lattice's corners, on the GPU; shared with the
    /// occupancy grids of that resolution), kept for later renders.
    pub fn density_lattices(&mut self, res: u32) -> Result<&[DensityLattice], RenderError> {
        check_grid(res)?;
        let coarse = self.config.cascade_samples.len().saturating_sub(1);
        if coarse == 0 {
            return Err(RenderError::setting(
                Setting::CoarseLattice,
                "",
                "this model has a single cascade level, so there is no coarse level whose σ a lattice could give",
            ));
        }
        if !matches!(&self.lattices, Some((l, _)) if l.first().is_some_and(|l| l.res == res)) {
            let per_level = (res as u64 + 1).pow(3) * 4;
            let max = self.ctx.info().max_storage_buffer_range;
            if per_level * coarse as u64 > max {
                return Err(RenderError::setting(
                    Setting::EmptyGrid,
                    res,
                    format!(
                        "the density lattices take {:.1} MiB, more than the device's maxStorageBufferRange ({:.1} MiB); use a smaller resolution",
                        (per_level * coarse as u64) as f64 / (1u64 << 20) as f64,
                        max as f64 / (1u64 << 20) as f64
                    ),
                ));
            }
            let points = FgLattice::new(res);
            let mut sigma = GpuSigma {
                renderer: self,
                res,
            };
            let lattices = (0..coarse)
                .map(|m| {
                    let s = sigma.sigma(m, crate::model::Volume::Fg, &points.points)?;
                    DensityLattice::from_sigma(&points, &s)
                })
                .collect::<Result<Vec<_>, _>>()?;
            self.set_density_lattices(lattices)?;
        }
        Ok(&self.lattices.as_ref().expect("set above").0)
    }

    /// Uses `lattices` (one per level before the last, e.g. built by the twin) for renders
    /// with `coarse_lattice` at their resolution.
    pub fn set_density_lattices(
        &mut self,
        lattices: Vec<DensityLattice>,
    ) -> Result<(), RenderError> {
        let coarse = self.config.cascade_samples.len().saturating_sub(1);
        let res = lattices.first().map_or(0, |l| l.res);
        if lattices.len() != coarse
            || lattices
                .iter()
                .any(|l| l.res != res || l.sigma.len() != (res as usize + 1).pow(3))
        {
            return Err(RenderError::Mismatch {
                what:
                    "density lattices (their resolution and corners) for the levels before the last",
                got: lattices.len(),
                want: coarse,
            });
        }
        let all: Vec<f32> = lattices
            .iter()
            .flat_map(|l| l.sigma.iter().copied())
            .collect();
        let buf = Buffer::from_slice(&self.ctx, "density_lattice", &all)?;
        if self.pipes.lattice_fg.is_none() {
            self.pipes.lattice_fg = Some(Pipeline::new(&self.ctx, k::LATTICE_FG, &[])?);
        }
        self.lattices = Some((lattices, buf));
        Ok(())
    }

    /// Uses `grid` (e.g. one built by the twin, or loaded) for renders with `empty_below > 0`
    /// whose resolution and threshold match it.
    pub fn set_occupancy(&mut self, grid: Occupancy) -> Result<(), RenderError> {
        grid.check_fits(self.config.cascade_samples.len())?;
        grid.check_device(self.ctx.info().max_storage_buffer_range, Setting::EmptyGrid)?;
        let fg = Buffer::from_slice(&self.ctx, "occupancy.fg", &grid.words())?;
        let bg = Buffer::from_slice(&self.ctx, "occupancy.bg", &grid.bg_words())?;
        self.occupancy = Some((grid, [fg, bg]));
        Ok(())
    }

    /// σ of the `volume` net of `level` at raw positions `points` (foreground: x, y, z;
    /// background: x', y', z', 1/r), with the fused MLP in use (fp32 or fp16), σ only.
    pub fn sigma(
        &self,
        level: usize,
        volume: crate::model::Volume,
        points: &[[f32; 4]],
    ) -> Result<Vec<f32>, RenderError> {
        const BATCH: usize = 65_536;
        let ctx = &self.ctx;
        let mut sigma = Vec::with_capacity(points.len());
        let n_max = points.len().min(BATCH).max(1);
        let mut rays = Buffer::new(
            ctx,
            "sigma.rays",
            (n_max * std::mem::size_of::<RayIn>()) as u64,
            Memory::Upload,
        )?;
        let z = Buffer::from_slice(ctx, "sigma.z", &vec![0f32; n_max])?;
        let raw = Buffer::new(ctx, "sigma.raw", (n_max * 16) as u64, Memory::Readback)?;
        for chunk in points.chunks(BATCH) {
            let ray_in: Vec<RayIn> = chunk
                .iter()
                .map(|&p| RayIn {
                    origin_near: p,
                    dir: [0.0, 0.0, 1.0, 0.0],
                })
                .collect();
            rays.upload(&ray_in)?;
            let push = MlpFwdPush {
                n_samples: chunk.len() as u32,
                samples_per_ray: 1,
                net: crate::nerf::params::net_index(level, volume) as u32,
                colour: 0,
                direct: 1,
                ..Default::default()
            };
            let mut bind: Vec<(&str, &Buffer)> =
                vec![("rays", &rays), ("z", &z), ("raw", &raw), ("live", &z)];
            let pipe = match volume {
                crate::model::Volume::Fg => &self.pipes.mlp_fwd_fg,
                crate::model::Volume::Bg => &self.pipes.mlp_fwd_bg,
            };
            let per_group = self.mlp_params().bind(pipe, &mut bind);
            let mut rec = Recorder::new(ctx)?;
            rec.stage("occupancy");
            rec.dispatch(pipe, &bind, &push, crate::gpu::grid(chunk.len(), per_group))?;
            rec.finish()?;
            let out: Vec<[f32; 4]> = raw.download(chunk.len())?;
            sigma.extend(out.iter().map(|v| v[3]));
        }
        Ok(sigma)
    }

    /// How the fused MLP in use reads its parameters.
    fn mlp_params(&self) -> MlpParams<'_> {
        match &self.coop {
            Some(c) => MlpParams::Coopmat {
                w16: &c.w16,
                bias: &c.bias,
                nets: &c.nets,
                tile_m: c.tile_m,
            },
            None => MlpParams::Portable {
                params: &self.params,
                nets: &self.nets,
                spt: self.mlp.spt,
            },
        }
    }

    /// Resolves `choice` on this device and model: the coopmat resources, or None (portable).
    fn coop_mlp(
        ctx: &Context,
        model: &Model,
        choice: MlpChoice,
    ) -> Result<Option<CoopMlp>, RenderError> {
        use super::coopmat;
        let Some(plan) = coopmat::resolve(ctx.info(), choice)? else {
            return Ok(None);
        };
        let (w16, bias, nets) = match coopmat::pack(model, plan.shape) {
            Ok(p) => p,
            Err(e) if choice == MlpChoice::Auto => {
                log::warn!("cooperative-matrix MLP not used: {e}; portable path instead");
                return Ok(None);
            }
            Err(e) => return Err(e.into()),
        };
        let bits: Vec<u16> = w16.iter().map(|h| h.to_bits()).collect();
        Ok(Some(CoopMlp {
            shape: plan.shape,
            tile_m: plan.tile_m,
            w16: Buffer::from_slice(ctx, "params_f16", &bits)?,
            bias: Buffer::from_slice(ctx, "bias_rep", &bias)?,
            nets: Buffer::from_slice(ctx, "nets_coopmat", &nets)?,
        }))
    }

    /// The MLP path in use, in words (for `info`/`bench`).
    pub fn mlp_path(&self) -> String {
        match (&self.coop, self.layered()) {
            (Some(c), _) => format!(
                "cooperative matrix fp16 ({} tiles, fp32 accumulators, {} samples per workgroup)",
                c.shape, c.tile_m
            ),
            (None, Some(l)) => l.describe(),
            (None, None) => format!(
                "portable fp32, {} samples per invocation, {} outputs per tile, inputs unrolled by {}",
                self.mlp.spt,
                4 * self.mlp.acc,
                self.mlp.unroll
            ),
        }
    }

    /// The layered MLP, where it runs the levels instead of the fused kernel.
    pub fn layered(&self) -> Option<&LayeredMlp> {
        self.pipes.layered.as_ref()
    }

    /// The cooperative-matrix tile shape in use, if any.
    pub fn coopmat_shape(&self) -> Option<super::coopmat::Shape> {
        self.coop.as_ref().map(|c| c.shape)
    }

    pub fn context(&self) -> &Context {
        &self.ctx
    }

    /// The architecture this renderer runs (the model's, with any `--samples` applied).
    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// The portable fused MLP's tile (samples, vec4 output blocks, unrolled inputs).
    pub fn mlp_shape(&self) -> MlpTile {
        self.mlp
    }
}

/// Evaluates the inverted-sphere mapping on the GPU for `(origin, direction, 1/r)` triples
/// (the `bg_points` kernel; the background MLP computes the same points inline).
pub fn bg_points(
    ctx: &Context,
    items: &[([f32; 3], [f32; 3], f32)],
    numeric: NumericMode,
) -> Result<Vec<[f32; 4]>, RenderError> {
    let pipe = Pipeline::new(ctx, k::BG_POINTS, &[numeric.spec()])?;
    let input: Vec<RayIn> = items
        .iter()
        .map(|(o, d, z)| RayIn {
            origin_near: [o[0], o[1], o[2], 0.0],
            dir: [d[0], d[1], d[2], *z],
        })
        .collect();
    let rays = Buffer::from_slice(ctx, "bg_points.rays", &input)?;
    let pts = Buffer::new(
        ctx,
        "bg_points.pts",
        (items.len() * 16) as u64,
        Memory::Device,
    )?;
    let mut rec = Recorder::new(ctx)?;
    rec.dispatch(
        &pipe,
        &[("rays", &rays), ("pts", &pts)],
        &crate::abi::render::BgPointsPush {
            n: items.len() as u32,
            ..Default::default()
        },
        [(items.len() as u32).div_ceil(64), 1, 1],
    )?;
    rec.finish()?;
    Ok(pts.download(items.len())?)
}
