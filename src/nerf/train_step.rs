//! One training step on the device: gradients and the optimiser (the run around the steps —
//! the loop, checkpoints, curves — is [`crate::train`]). One iteration, per level m: the forward list of the renderer
//! ([`record_level`], with `mlp_fwd_train_*` storing every activation), then its mirror
//! ([`record_level_backward`]) into the gradient arena; finally one Adam step over the arena
//! ([`super::adam`]). This module holds the trainer, its pipelines and the parameter arenas;
//! [`workspace`] the per-chunk buffers, [`chunk`] how many rays a submission records, and
//! [`record`] the gradient pass.

use crate::abi::render::NetDesc;
use crate::gpu::{Buffer, Context, GpuError, Memory, Pipeline, Recorder};
use crate::kernels::k;
use crate::model::{Model, ModelConfig, NumericMode};
pub use crate::nerf::adam::AdamConfig;
use crate::nerf::adam::{record_adam, AdamArena};
use crate::nerf::backward::{wgrad_kernel, BackwardPipes, BackwardTile, WGRAD_MAX_CHUNKS};
use crate::nerf::forward::{composite_spec, CullPipes, ForwardPipes, MlpKernels};
use crate::nerf::occupancy::Occupancy;
use crate::nerf::params::{pack, unpack};
use crate::nerf::{MlpChoice, MlpTile, RenderError, Setting};

mod chunk;
mod record;
mod workspace;

pub use chunk::{TrainChunk, CHUNK_MEMORY, CHUNK_SECONDS};
pub use record::RangePass;
use workspace::TrainWorkspace;

struct Pipes {
    forward: ForwardPipes,
    backward: BackwardPipes,
    adam: Pipeline,
}

/// The cooperative-matrix backward MLP: its kernels and the fp16 weight arena it reads,
/// refreshed from the fp32 parameters by `pack_f16` at the start of every gradient pass.
struct CoopBackward {
    pack_f16: Pipeline,
    mlp_bwd_coopmat: Pipeline,
    w16: Buffer,
    /// fp32 arena float index of every fp16 element (`coopmat::source_map`).
    src: Buffer,
    /// Net descriptors with fp16-arena layer offsets.
    nets: Buffer,
    n16: u32,
}

impl Pipes {
    /// The trainer's kernels: the forward's `TRAIN` permutations at `tile`, the backward's,
    /// Adam.
    fn new(
        ctx: &Context,
        model: &Model,
        numeric: NumericMode,
        tile: MlpTile,
        bwd: BackwardTile,
        wgrad_coopmat: Option<Pipeline>,
    ) -> Result<Self, RenderError> {
        let mlp = MlpKernels::Portable { tile, train: true };
        Ok(Pipes {
            forward: ForwardPipes::new(ctx, &model.config, numeric, mlp, None)?,
            backward: BackwardPipes {
                composite_bwd: Pipeline::new(
                    ctx,
                    k::COMPOSITE_BWD,
                    &composite_spec(&model.config, numeric),
                )?,
                tile: bwd,
                mlp_bwd: mlp_bwd_pipe(ctx, bwd)?,
                wgrad: wgrad_pipe(ctx, bwd)?,
                wgrad_coopmat,
                wgrad_reduce: Pipeline::new(ctx, k::WGRAD_REDUCE, &[])?,
            },
            adam: Pipeline::new(ctx, k::ADAM, &[])?,
        })
    }
}

/// The portable backward MLP at `t`.
fn mlp_bwd_pipe(ctx: &Context, t: BackwardTile) -> Result<Pipeline, GpuError> {
    Pipeline::new(ctx, k::MLP_BWD, &[("SPT", t.mlp_spt), ("ACC_V", t.mlp_acc)])
}

/// The portable weight gradient at `t`, in the permutation of the device's subgroup size.
fn wgrad_pipe(ctx: &Context, t: BackwardTile) -> Result<Pipeline, GpuError> {
    Pipeline::new(
        ctx,
        wgrad_kernel(ctx.info().subgroup_size),
        &[("OUTS", t.wgrad_outs), ("CPL", t.wgrad_cpl)],
    )
}

impl CoopBackward {
    /// The cooperative-matrix backward MLP at `s`: its kernels, the fp16 arena (filled by
    /// pack_f16 before every pass) and its map from the fp32 arena. The backward MLP's K
    /// blocks run over a layer's outputs, padded to a multiple of N and K by the arena
    /// (checked at every listed shape by reference::mlp_bwd_coopmat).
    fn new(
        ctx: &Context,
        model: &Model,
        s: crate::nerf::coopmat::Shape,
    ) -> Result<Self, RenderError> {
        let (src, _, nets16) = crate::nerf::coopmat::source_map(model, s)?;
        let spec = [("CM_M", s.m), ("CM_N", s.n), ("CM_K", s.k)];
        Ok(CoopBackward {
            pack_f16: Pipeline::new(ctx, k::PACK_F16, &[])?,
            mlp_bwd_coopmat: Pipeline::new(ctx, k::MLP_BWD_COOPMAT, &spec)?,
            w16: Buffer::new(
                ctx,
                "train.params_f16",
                2 * src.len() as u64,
                Memory::Device,
            )?,
            src: Buffer::from_slice(ctx, "train.f16_source", &src)?,
            nets: Buffer::from_slice(ctx, "train.nets_f16", &nets16)?,
            n16: src.len() as u32,
        })
    }
}

/// The cooperative-matrix weight gradient at `coop_shape`, where it fits the device.
fn wgrad_coopmat(
    ctx: &Context,
    coop_shape: Option<crate::nerf::coopmat::Shape>,
) -> Result<Option<Pipeline>, RenderError> {
    // The weight gradient deals its sub-tiles to the workgroup's subgroups; a shape too
    // fine for the device's widest subgroup keeps the portable wgrad.
    let max_subgroup = ctx.info().max_subgroup_size.max(ctx.info().subgroup_size);
    let wgrad_coop_shape =
        coop_shape.filter(
            |&s| match crate::nerf::coopmat::wgrad_refusal(s, max_subgroup) {
                Some(why) => {
                    log::info!("portable weight gradient: {why}");
                    false
                }
                None => true,
            },
        );
    Ok(match wgrad_coop_shape {
        Some(s) => Some(Pipeline::new(
            ctx,
            k::WGRAD_COOPMAT,
            &[("CM_M", s.m), ("CM_N", s.n), ("CM_K", s.k)],
        )?),
        None => None,
    })
}

pub struct Trainer {
    ctx: Context,
    template: Model,
    config: ModelConfig,
    pipes: Pipes,
    /// Samples per invocation of the training forward's tile (its dispatch grid).
    fwd_spt: u32,
    coop_bwd: Option<CoopBackward>,
    nets_host: Vec<NetDesc>,
    params: Buffer,
    grads: Buffer,
    /// wgrad's per-chunk partial sums of one layer (WGRAD_MAX_CHUNKS of the largest layer).
    wpart: Buffer,
    adam_m: Buffer,
    adam_v: Buffer,
    nets: Buffer,
    arena_len: usize,
    step: u32,
    ws: Option<TrainWorkspace>,
    chunk: TrainChunk,
    /// Rays of the automatic chunk's next step.
    auto_rays: usize,
    /// The occupancy grid the forward leaves samples out by, on the device (fg, bg bits).
    grid: Option<(Occupancy, [Buffer; 2])>,
    /// Early ray termination in the last level: (transmittance below which a ray's remaining
    /// samples get no MLP work, samples per segment).
    stop: Option<(f32, u32)>,
    numeric: NumericMode,
    /// Samples the last step's forward evaluated, per level and volume, and its rays.
    evaluated: Vec<[u64; 2]>,
    last_rays: usize,
}

impl Trainer {
    /// Official arithmetic (the oracle gradient check's mode).
    pub fn new(ctx: &Context, model: &Model) -> Result<Self, RenderError> {
        Self::with_numeric(ctx, model, NumericMode::Official)
    }

    /// A trainer whose sampling, forward and compositing backward all use `numeric`'s
    /// arithmetic (robust: correct bg pdf, robust inverted-sphere mapping, optical-depth
    /// compositing and its division-free backward).
    pub fn with_numeric(
        ctx: &Context,
        model: &Model,
        numeric: NumericMode,
    ) -> Result<Self, RenderError> {
        Self::with_options(ctx, model, numeric, MlpChoice::Auto)
    }

    /// [`Trainer::with_numeric`] with the MLP path chosen as the renderer's `--mlp`: `auto`
    /// takes the cooperative-matrix weight-gradient kernel on a GPU that lists a usable shape,
    /// `coopmat` forces it (an error where the device has no shape), `portable` never.
    pub fn with_options(
        ctx: &Context,
        model: &Model,
        numeric: NumericMode,
        mlp: MlpChoice,
    ) -> Result<Self, RenderError> {
        let (arena, nets) = pack(model)?;
        let coop_shape = crate::nerf::coopmat::resolve(ctx.info(), mlp)?.map(|p| p.shape);
        // The backward MLP's K blocks run over a layer's outputs, padded to a multiple of N and
        // K by the arena (checked at every listed shape by reference::mlp_bwd_coopmat).
        let coop_bwd = match coop_shape {
            Some(shape) => Some(CoopBackward::new(ctx, model, shape)?),
            None => None,
        };
        let wgrad_coopmat = wgrad_coopmat(ctx, coop_shape)?;
        // The renderer's default tile shape for this driver (the grid of `mlp_fwd_train_*` is
        // derived from its samples per invocation).
        let tile = MlpTile::default_for(ctx.info());
        let bwd = BackwardTile::default_for(ctx.info());
        let pipes = Pipes::new(ctx, model, numeric, tile, bwd, wgrad_coopmat)?;
        let zeros = vec![[0f32; 4]; arena.len()];
        let largest = nets
            .iter()
            .flat_map(|n| n.layers[..n.n_base as usize + 4].iter())
            .map(|l| l.n_out as u64 * (l.n_in as u64 + 1))
            .max()
            .unwrap_or(1);
        let wpart = Buffer::new(
            ctx,
            "train.wgrad_partials",
            4 * largest * WGRAD_MAX_CHUNKS as u64,
            Memory::Device,
        )?;
        Ok(Self {
            ctx: ctx.clone(),
            template: model.clone(),
            config: model.config.clone(),
            pipes,
            fwd_spt: tile.spt,
            coop_bwd,
            params: Buffer::from_slice(ctx, "train.params", &arena)?,
            grads: Buffer::from_slice(ctx, "train.grads", &zeros)?,
            wpart,
            adam_m: Buffer::from_slice(ctx, "train.adam_m", &zeros)?,
            adam_v: Buffer::from_slice(ctx, "train.adam_v", &zeros)?,
            nets: Buffer::from_slice(ctx, "train.nets", &nets)?,
            nets_host: nets,
            arena_len: arena.len(),
            step: 0,
            ws: None,
            chunk: TrainChunk::Auto,
            auto_rays: 0,
            grid: None,
            stop: None,
            numeric,
            evaluated: Vec::new(),
            last_rays: 0,
        }
        .with_first_chunk())
    }

    /// Leaves out, from the next step on, the samples in clear cells of `grid` (every level, as
    /// the renderer's `--empty-below`): σ = 0 and rgb = 0 there, and no MLP work forward or
    /// backward (the samples get no gradient). `None`: every sample, bit-identical to a trainer
    /// that never had a grid. Such steps take the portable backward kernels (the
    /// cooperative-matrix ones read no sample lists).
    pub fn set_occupancy(&mut self, grid: Option<Occupancy>) -> Result<(), RenderError> {
        let Some(grid) = grid else {
            self.grid = None;
            return Ok(());
        };
        grid.check_fits(self.config.cascade_samples.len())?;
        grid.check_device(self.ctx.info().max_storage_buffer_range, Setting::Grid)?;
        if self.pipes.forward.cull.is_none() {
            self.pipes.forward.cull = Some(CullPipes::new(&self.ctx, self.numeric)?);
        }
        let fg = Buffer::from_slice(&self.ctx, "train.occupancy_fg", &grid.words())?;
        let bg = Buffer::from_slice(&self.ctx, "train.occupancy_bg", &grid.bg_words())?;
        self.grid = Some((grid, [fg, bg]));
        Ok(())
    }

    /// Early ray termination in the last level, from the next step on (as the renderer's
    /// `--early-stop`): its samples are evaluated in segments of `segment` per ray, near to far,
    /// the foreground's and then the background's, and a segment of a ray whose transmittance in
    /// front of it is below `stop_below` gets no MLP work forward or backward (σ = 0, rgb = 0
    /// there, no gradient). `stop_below` = 0: off, bit-identical to a trainer that never had it.
    pub fn set_early_stop(&mut self, stop_below: f32, segment: u32) -> Result<(), RenderError> {
        crate::nerf::options::check_early_stop(stop_below, segment)?;
        if stop_below == 0.0 {
            self.stop = None;
            return Ok(());
        }
        if self.pipes.forward.cull.is_none() {
            self.pipes.forward.cull = Some(CullPipes::new(&self.ctx, self.numeric)?);
        }
        self.stop = Some((stop_below, segment));
        Ok(())
    }

    /// Whether level `m` leaves samples out (an occupancy grid: every level; early ray
    /// termination: the last).
    fn level_culls(&self, m: usize) -> bool {
        self.grid.is_some() || (self.stop.is_some() && m + 1 == self.config.cascade_samples.len())
    }

    /// The occupancy grid in use ([`Trainer::set_occupancy`]).
    pub fn occupancy(&self) -> Option<&Occupancy> {
        self.grid.as_ref().map(|g| &g.0)
    }

    /// Samples the last step's forward evaluated, per level and volume (all of them without a
    /// grid).
    pub fn evaluated(&self) -> &[[u64; 2]] {
        &self.evaluated
    }

    /// The share of the last step's samples its forward evaluated (1 without a grid).
    pub fn evaluated_share(&self) -> f64 {
        self.evaluated_share_of(&self.evaluated, self.last_rays)
    }

    /// The share of the samples of `rays` rays that `evaluated` (per level and volume) counts
    /// (1 for no rays).
    pub fn evaluated_share_of(&self, evaluated: &[[u64; 2]], rays: usize) -> f64 {
        let held = self.config.volumes().len()
            * rays
            * (0..self.config.cascade_samples.len())
                .map(|m| self.config.samples_at(m))
                .sum::<usize>();
        if held == 0 {
            1.0
        } else {
            evaluated.iter().flatten().sum::<u64>() as f64 / held as f64
        }
    }

    /// The cooperative-matrix backward's fp16 weight arena as of the last gradient pass (raw
    /// fp16 bits, [`crate::nerf::coopmat::pack`]'s layout); None on the portable path.
    pub fn coopmat_weights(&self) -> Result<Option<Vec<u16>>, GpuError> {
        match &self.coop_bwd {
            Some(c) => Ok(Some(c.w16.download(c.n16 as usize)?)),
            None => Ok(None),
        }
    }

    /// The backward kernels in use, in words (for benches and logs).
    pub fn backward_path(&self) -> &'static str {
        match (
            self.coop_bwd.is_some(),
            self.pipes.backward.wgrad_coopmat.is_some(),
        ) {
            (true, true) => {
                "cooperative matrix fp16 (fp32 sums): backward MLP and weight gradients"
            }
            (false, true) => "cooperative matrix fp16 (fp32 sums): weight gradients",
            (true, false) => "cooperative matrix fp16 (fp32 sums): backward MLP",
            _ => "portable fp32",
        }
    }

    /// The portable backward kernels' tile ([`BackwardTile::default_for`] the device).
    pub fn backward_tile(&self) -> BackwardTile {
        self.pipes.backward.tile
    }

    /// Respecialises the portable backward kernels at `tile` (the gradient stays the same bit
    /// for bit; tests and benchmarks compare tiles with it).
    pub fn set_backward_tile(&mut self, tile: BackwardTile) -> Result<(), GpuError> {
        let b = &mut self.pipes.backward;
        b.mlp_bwd = mlp_bwd_pipe(&self.ctx, tile)?;
        b.wgrad = wgrad_pipe(&self.ctx, tile)?;
        b.tile = tile;
        Ok(())
    }

    /// The gradients of the last [`Trainer::gradients`] call, as a model-shaped set of tensors.
    pub fn gradient_tensors(&self) -> Result<Model, GpuError> {
        Ok(unpack(
            &self.template,
            &self.grads.download::<[f32; 4]>(self.arena_len)?,
            &self.nets_host,
        ))
    }

    /// The gradient arena as it stands (the fp32 arena layout, [`Trainer::model`]'s order).
    pub fn gradient_arena(&self) -> Result<Vec<[f32; 4]>, GpuError> {
        self.grads.download(self.arena_len)
    }

    /// Replaces the gradient arena (a step's gradient added up elsewhere, for
    /// [`Trainer::adam_step`]).
    pub fn set_gradient_arena(&mut self, grads: &[[f32; 4]]) -> Result<(), RenderError> {
        self.check_arena(grads.len(), "gradient arena entries")?;
        Ok(self.grads.upload(grads)?)
    }

    /// The parameter arena as it stands.
    pub fn param_arena(&self) -> Result<Vec<[f32; 4]>, GpuError> {
        self.params.download(self.arena_len)
    }

    /// Replaces the parameters (another device's after its Adam step); the step count follows.
    pub fn set_param_arena(&mut self, params: &[[f32; 4]], step: u32) -> Result<(), RenderError> {
        self.check_arena(params.len(), "parameter arena entries")?;
        self.params.upload(params)?;
        self.step = step;
        Ok(())
    }

    fn check_arena(&self, got: usize, what: &'static str) -> Result<(), RenderError> {
        if got == self.arena_len {
            Ok(())
        } else {
            Err(RenderError::Mismatch {
                what,
                got,
                want: self.arena_len,
            })
        }
    }

    /// The current parameters.
    pub fn model(&self) -> Result<Model, GpuError> {
        Ok(unpack(
            &self.template,
            &self.params.download::<[f32; 4]>(self.arena_len)?,
            &self.nets_host,
        ))
    }

    /// Adam state for checkpoints: (m, v, step), arena layout.
    pub fn optimizer_state(&self) -> Result<(Vec<[f32; 4]>, Vec<[f32; 4]>, u32), GpuError> {
        Ok((
            self.adam_m.download(self.arena_len)?,
            self.adam_v.download(self.arena_len)?,
            self.step,
        ))
    }

    /// Restores Adam state saved by [`Trainer::optimizer_state`].
    pub fn set_optimizer_state(
        &mut self,
        m: &[[f32; 4]],
        v: &[[f32; 4]],
        step: u32,
    ) -> Result<(), RenderError> {
        if m.len() != self.arena_len || v.len() != self.arena_len {
            return Err(RenderError::Mismatch {
                what: "optimizer state entries (first or second moments)",
                got: if m.len() != self.arena_len {
                    m.len()
                } else {
                    v.len()
                },
                want: self.arena_len,
            });
        }
        self.adam_m.upload(m)?;
        self.adam_v.upload(v)?;
        self.step = step;
        Ok(())
    }

    /// Adam steps taken so far.
    pub fn step(&self) -> u32 {
        self.step
    }

    /// One Adam step from the gradient arena (every level at once).
    pub fn adam_step(&mut self, adam: &AdamConfig) -> Result<(), GpuError> {
        self.step += 1;
        let mut rec = Recorder::new(&self.ctx)?;
        let arena = AdamArena {
            params: &self.params,
            grads: &self.grads,
            m: &self.adam_m,
            v: &self.adam_v,
            len: self.arena_len,
        };
        record_adam(&mut rec, &self.pipes.adam, &arena, adam, self.step)?;
        rec.finish()
    }
}
