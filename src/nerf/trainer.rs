//! GPU gradients and optimisation. One iteration, per level m: the forward list of the renderer
//! ([`record_level`], with `mlp_fwd_train_*` storing every activation), then its mirror
//! ([`record_level_backward`]) into the gradient arena; finally one Adam step over the arena
//! ([`super::adam`]). This module holds the workspaces and the parameter arenas.

use crate::abi::render::{NetDesc, RayIn, RayOut, LIVE_IDS};
use crate::gpu::{Buffer, Context, GpuError, Memory, Pipeline, Recorder};
use crate::kernels::k;
use crate::model::{Model, ModelConfig, NumericMode, Volume};
pub use crate::nerf::adam::AdamConfig;
use crate::nerf::adam::{record_adam, AdamArena};
use crate::nerf::backward::{
    record_level_backward, wgrad_chunk_samples, wgrad_kernel, BackwardPipes, BackwardWeights,
    CompactedBackward, LevelGrads, VolumeRecords, BWD_MLP_ACC, BWD_MLP_SPT, WGRAD_COLUMNS_PER_LANE,
    WGRAD_MAX_CHUNKS, WGRAD_OUTPUTS,
};
use crate::nerf::forward::{
    composite_spec, record_level, CullIo, CullPipes, ForwardPipes, GridRef, LevelIo, LevelOptions,
    MlpParams,
};
use crate::nerf::occupancy::Occupancy;
use crate::nerf::params::{net_index, pack, unpack};
use crate::nerf::train_layout::{grec_size, rec_size};
use crate::nerf::{check_rays, MlpChoice, MlpTile, RenderError};
use crate::rays::Rays;

struct Pipes {
    forward: ForwardPipes,
    backward: BackwardPipes,
    adam: Pipeline,
}

/// The cooperative-matrix backward MLP: its kernels and the fp16 weight arena it reads,
/// refreshed from the fp32 parameters by `pack_f16` at the start of every gradient pass.
struct CoopBackward {
    pack: Pipeline,
    mlp_bwd: Pipeline,
    w16: Buffer,
    /// fp32 arena float index of every fp16 element (`coopmat::source_map`).
    src: Buffer,
    /// Net descriptors with fp16-arena layer offsets.
    nets: Buffer,
    n16: u32,
}

/// The per-chunk device buffers, allocated once for the largest chunk a step records.
struct TrainWorkspace {
    /// Rays the buffers hold.
    n: usize,
    rays_b: Buffer,
    target_b: Buffer,
    far: Buffer,
    dummy: Buffer,
    fg_z: Vec<Buffer>,
    bg_z: Vec<Buffer>,
    fg_w: Vec<Buffer>,
    bg_w: Vec<Buffer>,
    fg_raw: Vec<Buffer>,
    bg_raw: Vec<Buffer>,
    d_fg: Vec<Buffer>,
    d_bg: Vec<Buffer>,
    acts_fg: Vec<Buffer>,
    acts_bg: Vec<Buffer>,
    gr_fg: Vec<Buffer>,
    gr_bg: Vec<Buffer>,
    out: Vec<Buffer>,
    sq_err: Vec<Buffer>,
    rec_fg: u32,
    rec_bg: u32,
    grec_fg: u32,
    grec_bg: u32,
    /// Where the occupancy grid leaves samples out: the forward's lists and masks.
    cull: Option<TrainCull>,
}

/// The buffers of a training forward that leaves samples out (per volume: the compacted list
/// and the per-sample mask of the level being recorded; the indirect grid, the transmittance
/// the cull kernels bind, the counts of evaluated samples).
struct TrainCull {
    live: [Buffer; 2],
    mask: [Buffer; 2],
    args: Buffer,
    trans: Buffer,
    stats: Buffer,
}

/// Bytes per ray of [`TrainCull`] for `n_max` samples per ray: a list and a mask per volume
/// with a network (`volumes`), and the transmittance.
fn cull_bytes_per_ray(n_max: u64, volumes: u64) -> u64 {
    volumes * (4 * n_max + 4 * n_max) + 4
}

/// Record sizes (floats per sample) of the two volumes: activations fg, bg; gradients fg, bg.
/// A bounded scene's background has none (no stage evaluates it).
fn record_sizes(cfg: &ModelConfig, nets: &[NetDesc]) -> [u32; 4] {
    let (fg, bg) = (
        &nets[net_index(0, Volume::Fg)],
        &nets[net_index(0, Volume::Bg)],
    );
    if cfg.background.is_nerf() {
        [rec_size(fg), rec_size(bg), grec_size(fg), grec_size(bg)]
    } else {
        [rec_size(fg), 0, grec_size(fg), 0]
    }
}

/// Bytes per sample of each per-level buffer of the workspace, in allocation order: the one
/// table [`TrainWorkspace::new`] allocates from and [`workspace_bytes`] sizes chunks by. A
/// bounded scene's background buffers are 0 per sample (allocated at a token size: bound,
/// never read).
fn per_sample_bytes(cfg: &ModelConfig, rec: [u32; 4]) -> [(&'static str, u64); 12] {
    let [rf, rb, gf, gb] = rec.map(|r| r as u64 * 4);
    let bg = u64::from(cfg.background.is_nerf());
    [
        ("fg_z", 4),
        ("bg_z", 4 * bg),
        ("fg_w", 4),
        ("bg_w", 4 * bg),
        ("fg_raw", 16),
        ("bg_raw", 16 * bg),
        ("d_fg", 16),
        ("d_bg", 16 * bg),
        ("acts_fg", rf),
        ("acts_bg", rb),
        ("grec_fg", gf),
        ("grec_bg", gb),
    ]
}

/// Bytes per ray of the per-ray buffers: rays, target, far (once); out, sq_err (per level).
const PER_RAY_BYTES: u64 = std::mem::size_of::<RayIn>() as u64 + 16 + 4;
const PER_RAY_LEVEL_BYTES: u64 = std::mem::size_of::<RayOut>() as u64 + 4;

/// Device bytes of a workspace for `n` rays (every buffer [`TrainWorkspace::new`] allocates,
/// with the grid's [`TrainCull`] where `culls`).
fn workspace_bytes(cfg: &ModelConfig, nets: &[NetDesc], n: usize, culls: bool) -> u64 {
    let per_sample: u64 = per_sample_bytes(cfg, record_sizes(cfg, nets))
        .iter()
        .map(|(_, b)| b)
        .sum();
    let samples: u64 = (0..cfg.cascade_samples.len())
        .map(|m| cfg.samples_at(m) as u64)
        .sum();
    let levels = cfg.cascade_samples.len() as u64;
    let plain =
        n as u64 * (samples * per_sample + PER_RAY_BYTES + levels * PER_RAY_LEVEL_BYTES) + 16;
    if !culls {
        return plain;
    }
    let n_max = cfg.samples_at(cfg.cascade_samples.len() - 1) as u64;
    let volumes = cfg.volumes().len() as u64;
    plain
        + n as u64 * cull_bytes_per_ray(n_max, volumes)
        + volumes * LIVE_IDS as u64 * 4
        + 16
        + 16 * levels
}

impl TrainWorkspace {
    fn new(
        ctx: &Context,
        cfg: &ModelConfig,
        nets: &[NetDesc],
        n: usize,
        culls: bool,
    ) -> Result<Self, GpuError> {
        let levels = cfg.cascade_samples.len();
        let n_max = cfg.samples_at(levels - 1) as u64;
        let cull = if culls {
            let dev = |name: &str, bytes: u64| Buffer::new(ctx, name, bytes, Memory::Device);
            let list = (LIVE_IDS as u64 + n as u64 * n_max) * 4;
            let mask = n as u64 * n_max * 4;
            // A bounded scene's background is never culled: token buffers.
            let bg = |bytes: u64| if cfg.background.is_nerf() { bytes } else { 16 };
            Some(TrainCull {
                live: [dev("train.live_fg", list)?, dev("train.live_bg", bg(list))?],
                mask: [dev("train.mask_fg", mask)?, dev("train.mask_bg", bg(mask))?],
                args: dev("train.cull_args", 16)?,
                trans: dev("train.cull_trans", n as u64 * 4)?,
                // Forward, then backward: per level and volume.
                stats: dev("train.cull_stats", 16 * levels as u64)?,
            })
        } else {
            None
        };
        let rec = record_sizes(cfg, nets);
        let mut per_level = per_sample_bytes(cfg, rec)
            .into_iter()
            .map(|(name, per_sample)| {
                (0..levels)
                    .map(|m| {
                        Buffer::new(
                            ctx,
                            &format!("train.{name}[{m}]"),
                            ((n * cfg.samples_at(m)) as u64 * per_sample).max(16),
                            Memory::Device,
                        )
                    })
                    .collect::<Result<Vec<_>, _>>()
            });
        let mut next = || per_level.next().expect("twelve per-level buffers");
        let per_ray = |name: &str, bytes: u64| -> Result<Vec<Buffer>, GpuError> {
            (0..levels)
                .map(|m| {
                    Buffer::new(
                        ctx,
                        &format!("train.{name}[{m}]"),
                        n as u64 * bytes,
                        Memory::Device,
                    )
                })
                .collect()
        };
        Ok(Self {
            n,
            rays_b: Buffer::new(
                ctx,
                "train.rays",
                (n * std::mem::size_of::<RayIn>()) as u64,
                Memory::Device,
            )?,
            target_b: Buffer::new(ctx, "train.target", n as u64 * 16, Memory::Device)?,
            far: Buffer::new(ctx, "train.far", n as u64 * 4, Memory::Device)?,
            dummy: Buffer::new(ctx, "train.dummy", 16, Memory::Device)?,
            fg_z: next()?,
            bg_z: next()?,
            fg_w: next()?,
            bg_w: next()?,
            fg_raw: next()?,
            bg_raw: next()?,
            d_fg: next()?,
            d_bg: next()?,
            acts_fg: next()?,
            acts_bg: next()?,
            gr_fg: next()?,
            gr_bg: next()?,
            out: per_ray("out", std::mem::size_of::<RayOut>() as u64)?,
            sq_err: per_ray("sq_err", 4)?,
            rec_fg: rec[0],
            rec_bg: rec[1],
            grec_fg: rec[2],
            grec_bg: rec[3],
            cull,
        })
    }
}

/// How a step's rays are split into chunks. Each chunk is its own submission; the gradient
/// of a step is the same, bit for bit, whatever the split (the weight gradients' sample
/// blocks never straddle a chunk, and the chunks add up in order).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrainChunk {
    /// This many rays per chunk (`--train-chunk`): a multiple of
    /// [`Trainer::chunk_quantum`], at most the memory bound of [`Trainer::check_chunk`].
    Fixed(usize),
    /// Chosen from the device: at most [`Trainer::chunk_cap`] rays (a share of its memory),
    /// resized after every full chunk so that one submission takes about [`CHUNK_SECONDS`].
    Auto,
}

/// Device memory the automatic chunk's workspace may take: a quarter of the device-local
/// heap, at most this.
pub const CHUNK_MEMORY: u64 = 1 << 30;
/// Seconds one submission of the automatic chunk aims at (far inside the GPU wait's limit
/// and a desktop GPU's watchdog).
pub const CHUNK_SECONDS: f64 = 2.0;
/// Multiply-adds the automatic chunk's first step records per submission (before a
/// submission has been timed): about a second on a 2-core lavapipe (4–5 GMAC/s).
const FIRST_CHUNK_MACS: f64 = 4e9;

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
        let coop_shape = crate::nerf::coopmat::resolve(ctx.info(), mlp)
            .map_err(RenderError::Option)?
            .map(|p| p.shape);
        // The backward MLP's K blocks run over a layer's outputs, padded to a multiple of N and
        // K by the arena (checked at every listed shape by reference::mlp_bwd_coopmat).
        let coop_bwd = match coop_shape {
            Some(s) => {
                // The fp16 weights themselves come from pack_f16 before every pass.
                let (src, _, nets16) = crate::nerf::coopmat::source_map(model, s)?;
                let spec = [("CM_M", s.m), ("CM_N", s.n), ("CM_K", s.k)];
                Some(CoopBackward {
                    pack: Pipeline::new(ctx, k::PACK_F16, &[])?,
                    mlp_bwd: Pipeline::new(ctx, k::MLP_BWD_COOPMAT, &spec)?,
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
            _ => None,
        };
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
        let wgrad_coopmat = match wgrad_coop_shape {
            Some(s) => Some(Pipeline::new(
                ctx,
                k::WGRAD_COOPMAT,
                &[("CM_M", s.m), ("CM_N", s.n), ("CM_K", s.k)],
            )?),
            None => None,
        };
        let off = [numeric.spec()];
        // The renderer's default tile shape for this driver (the grid of `mlp_fwd_train_*` is
        // derived from its samples per invocation).
        let tile = MlpTile::default_for(ctx.info());
        let mlp_spec = [
            ("SPT", tile.spt),
            ("ACC_V", tile.acc),
            ("KU", tile.unroll),
            numeric.spec(),
        ];
        let pipes = Pipes {
            forward: ForwardPipes {
                sample_fg: Pipeline::new(ctx, k::SAMPLE_FG, &off)?,
                sample_bg: Pipeline::new(ctx, k::SAMPLE_BG, &off)?,
                mlp_fg: Pipeline::new(ctx, k::MLP_FWD_TRAIN_FG, &mlp_spec)?,
                mlp_bg: Pipeline::new(ctx, k::MLP_FWD_TRAIN_BG, &mlp_spec)?,
                composite: Pipeline::new(
                    ctx,
                    k::COMPOSITE_FWD,
                    &composite_spec(&model.config, numeric),
                )?,
                cull: None,
                lattice: None,
            },
            backward: BackwardPipes {
                composite_bwd: Pipeline::new(
                    ctx,
                    k::COMPOSITE_BWD,
                    &composite_spec(&model.config, numeric),
                )?,
                mlp_bwd: Pipeline::new(
                    ctx,
                    k::MLP_BWD,
                    &[("SPT", BWD_MLP_SPT), ("ACC_V", BWD_MLP_ACC)],
                )?,
                wgrad: Pipeline::new(
                    ctx,
                    wgrad_kernel(ctx.info().subgroup_size),
                    &[("OUTS", WGRAD_OUTPUTS), ("CPL", WGRAD_COLUMNS_PER_LANE)],
                )?,
                wgrad_coopmat,
                wgrad_reduce: Pipeline::new(ctx, k::WGRAD_REDUCE, &[])?,
            },
            adam: Pipeline::new(ctx, k::ADAM, &[])?,
        };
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

    fn with_first_chunk(mut self) -> Self {
        let macs = self.macs_per_ray().max(1.0);
        self.auto_rays = self.round_chunk((FIRST_CHUNK_MACS / macs) as usize);
        self
    }

    /// Multiply-adds one ray costs a training step (forward, backward MLP, weight gradients).
    fn macs_per_ray(&self) -> f64 {
        let cfg = &self.config;
        (0..cfg.cascade_samples.len())
            .map(|m| {
                let per_sample: f64 = cfg
                    .volumes()
                    .iter()
                    .map(|&v| {
                        let d = &self.nets_host[net_index(m, v)];
                        d.layers[..d.n_base as usize + 4]
                            .iter()
                            .map(|l| l.n_in as f64 * l.n_out as f64)
                            .sum::<f64>()
                    })
                    .sum();
                3.0 * per_sample * cfg.samples_at(m) as f64
            })
            .sum()
    }

    /// Rays a chunk is a multiple of (except a step's last): every level's weight-gradient
    /// sample blocks then end where a chunk ends, so a step recorded in chunks adds up the
    /// same partial sums in the same order as one recorded whole.
    pub fn chunk_quantum(&self) -> usize {
        let cfg = &self.config;
        let rec = record_sizes(cfg, &self.nets_host);
        let mut q = 1;
        for m in 0..cfg.cascade_samples.len() {
            for (r, g) in [(rec[0], rec[2]), (rec[1], rec[3])]
                .into_iter()
                .take(cfg.volumes().len())
            {
                let block = wgrad_chunk_samples(r, g) as usize;
                q = q.max(block / gcd(block, cfg.samples_at(m)));
            }
        }
        q
    }

    /// The largest chunk this device holds: its workspace within [`CHUNK_MEMORY`] (and a
    /// quarter of the device-local heap), every buffer within `maxStorageBufferRange` and 31-bit
    /// sample indices; a multiple of [`Trainer::chunk_quantum`].
    pub fn chunk_cap(&self) -> usize {
        let info = self.ctx.info();
        let budget = CHUNK_MEMORY.min(info.device_local_bytes / 4).max(1);
        let per_ray = workspace_bytes(&self.config, &self.nets_host, 1, true).max(1);
        let (largest, n_max) = self.largest_record_per_ray();
        let by_range = info.max_storage_buffer_range / largest.max(1);
        let by_index = i32::MAX as u64 / n_max.max(1);
        let q = self.chunk_quantum() as u64;
        let rays = (budget / per_ray).min(by_range).min(by_index);
        ((rays / q).max(1) * q) as usize
    }

    /// Bytes per ray of the largest single buffer (a record buffer of the last level), and the
    /// last level's samples per ray.
    fn largest_record_per_ray(&self) -> (u64, u64) {
        let levels = self.config.cascade_samples.len();
        let n_max = self.config.samples_at(levels - 1) as u64;
        let rec = record_sizes(&self.config, &self.nets_host)
            .into_iter()
            .max()
            .unwrap_or(0) as u64;
        (n_max * rec * 4, n_max)
    }

    fn round_chunk(&self, rays: usize) -> usize {
        let q = self.chunk_quantum();
        ((rays / q).max(1) * q).min(self.chunk_cap())
    }

    /// Sets how a step's rays are split (see [`TrainChunk`]); a fixed chunk is checked by
    /// [`Trainer::check_chunk`].
    pub fn set_chunk(&mut self, chunk: TrainChunk) -> Result<(), RenderError> {
        if let TrainChunk::Fixed(c) = chunk {
            self.check_chunk(c)?;
        }
        self.chunk = chunk;
        Ok(())
    }

    /// Checks a `--train-chunk` of `rays`: at least one quantum, a multiple of it, and every
    /// buffer of its workspace within the device's limits.
    pub fn check_chunk(&self, rays: usize) -> Result<(), RenderError> {
        let q = self.chunk_quantum();
        let bad = |why: String| Err(RenderError::Option(format!("--train-chunk {rays}: {why}")));
        if rays == 0 {
            return bad("a chunk needs at least one ray".into());
        }
        if rays % q != 0 {
            let lo = (rays / q) * q;
            let nearest = if lo == 0 {
                format!("{q}")
            } else {
                format!("{lo} or {}", lo + q)
            };
            return bad(format!(
                "must be a multiple of {q} rays (this model's weight-gradient blocks), so that the gradient is the same as the whole step's; use {nearest}"
            ));
        }
        let info = self.ctx.info();
        let (largest, n_max) = self.largest_record_per_ray();
        let limit = info.max_storage_buffer_range as u128;
        if rays as u128 * largest as u128 > limit {
            return bad(format!(
                "its largest activation buffer ({:.1} MiB) exceeds the device's maxStorageBufferRange ({:.1} MiB); use at most {} rays",
                (rays as u128 * largest as u128) as f64 / (1u64 << 20) as f64,
                limit as f64 / (1u64 << 20) as f64,
                ((limit / largest.max(1) as u128) as usize / q * q).max(q)
            ));
        }
        if rays as u128 * n_max as u128 > i32::MAX as u128 {
            return bad(format!(
                "{} samples exceed 31-bit sample indices",
                rays as u128 * n_max as u128
            ));
        }
        let bytes = workspace_bytes(&self.config, &self.nets_host, rays, true);
        if bytes > info.device_local_bytes {
            return bad(format!(
                "its buffers ({:.1} MiB) exceed the device's memory ({:.1} MiB)",
                bytes as f64 / (1u64 << 20) as f64,
                info.device_local_bytes as f64 / (1u64 << 20) as f64
            ));
        }
        Ok(())
    }

    /// Rays per chunk the next step records with `n` rays.
    pub fn chunk_rays(&self, n: usize) -> usize {
        match self.chunk {
            TrainChunk::Fixed(c) => c,
            TrainChunk::Auto => self.auto_rays,
        }
        .min(n)
        .max(1)
    }

    /// Device bytes of the workspace the trainer holds now (0 before the first step).
    pub fn workspace_bytes(&self) -> u64 {
        self.ws
            .as_ref()
            .map(|w| workspace_bytes(&self.config, &self.nets_host, w.n, w.cull.is_some()))
            .unwrap_or(0)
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
        grid.check_fits(self.config.cascade_samples.len())
            .map_err(RenderError::Option)?;
        grid.check_device(self.ctx.info().max_storage_buffer_range, "--grid")
            .map_err(RenderError::Option)?;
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
        let evaluated = self.evaluated.iter().flatten().sum::<u64>() as f64;
        let held = self.config.volumes().len()
            * self.last_rays
            * (0..self.config.cascade_samples.len())
                .map(|m| self.config.samples_at(m))
                .sum::<usize>();
        if held == 0 {
            1.0
        } else {
            evaluated / held as f64
        }
    }

    /// Checks a step of `n` rays against the chunking: a fixed chunk may not exceed it.
    pub fn check_batch(&self, n: usize) -> Result<(), RenderError> {
        if n == 0 {
            return Err(RenderError::Option(
                "--rays 0: a training batch needs at least one ray".into(),
            ));
        }
        match self.chunk {
            TrainChunk::Fixed(c) if c > n => Err(RenderError::Option(format!(
                "--train-chunk {c} is larger than the step's {n} rays (--rays): use at most {n}"
            ))),
            _ => Ok(()),
        }
    }

    /// Fills the gradient arena for one batch (rays and their target colours); returns the
    /// loss of every level (`mean((rgb − gt)²)`). `seed`: `None` = deterministic sampling (as the
    /// oracle's gradient check); `Some(s)` = the official training sampling (perturbed level-0
    /// depths, random `u` in `sample_pdf`) from the random stream `s`. The rays are recorded in
    /// chunks ([`TrainChunk`]), each its own submission, their gradients added up in order.
    pub fn gradients(
        &mut self,
        rays: &Rays,
        target: &[[f32; 3]],
        seed: Option<u32>,
    ) -> Result<Vec<f64>, RenderError> {
        check_rays(rays)?;
        assert_eq!(rays.len(), target.len(), "one target colour per ray");
        let n = rays.len();
        if n == 0 {
            return Err(RenderError::Option(
                "--rays 0: a training batch needs at least one ray".into(),
            ));
        }
        let levels = self.config.cascade_samples.len();
        let ray_in: Vec<RayIn> = (0..n)
            .map(|i| RayIn {
                origin_near: [
                    rays.origin[i][0],
                    rays.origin[i][1],
                    rays.origin[i][2],
                    rays.min_depth[i],
                ],
                dir: [rays.dir[i][0], rays.dir[i][1], rays.dir[i][2], 0.0],
            })
            .collect();
        let tgt: Vec<[f32; 4]> = target.iter().map(|t| [t[0], t[1], t[2], 0.0]).collect();
        // The workspace holds the largest chunk a step of this size records.
        let hold = match self.chunk {
            TrainChunk::Fixed(c) => c.min(n),
            TrainChunk::Auto => self.chunk_cap().min(n),
        };
        let culls = self.grid.is_some() || self.stop.is_some();
        if self
            .ws
            .as_ref()
            .map(|w| w.n != hold || w.cull.is_some() != culls)
            .unwrap_or(true)
        {
            self.ws = None;
            self.ws = Some(TrainWorkspace::new(
                &self.ctx,
                &self.config,
                &self.nets_host,
                hold,
                culls,
            )?);
        }
        let mut sq_err: Vec<Vec<f32>> = vec![Vec::with_capacity(n); levels];
        let mut first = 0;
        while first < n {
            let chunk = self.chunk_rays(n);
            let len = chunk.min(n - first);
            let t = std::time::Instant::now();
            let ws = self.ws.as_mut().expect("allocated above");
            ws.rays_b.upload(&ray_in[first..first + len])?;
            ws.target_b.upload(&tgt[first..first + len])?;
            let part = ChunkRange {
                first,
                len,
                batch: n,
            };
            self.record_chunk(&part, seed)?;
            let ws = self.ws.as_ref().expect("allocated above");
            for (m, e) in ws.sq_err.iter().enumerate() {
                sq_err[m].extend(e.download::<f32>(len)?);
            }
            if self.chunk == TrainChunk::Auto && len == chunk {
                // Aim the next submission at CHUNK_SECONDS (at most 4x either way), from a
                // full chunk's time (a step's short last chunk is mostly fixed overhead).
                let scale = (CHUNK_SECONDS / t.elapsed().as_secs_f64().max(1e-6)).clamp(0.25, 4.0);
                self.auto_rays = self.round_chunk((chunk as f64 * scale) as usize);
            }
            first += len;
        }
        // What the forward evaluated (its lists' lengths, summed over the chunks).
        self.last_rays = n;
        let counted: Option<Vec<u32>> = match &self.ws.as_ref().expect("allocated above").cull {
            Some(c) => Some(c.stats.download(2 * levels)?),
            None => None,
        };
        let vols = self.config.volumes().len();
        self.evaluated = (0..levels)
            .map(|m| match &counted {
                Some(st) if self.level_culls(m) => [st[2 * m] as u64, st[2 * m + 1] as u64],
                _ => {
                    let all = (self.config.samples_at(m) * n) as u64;
                    [all, if vols == 2 { all } else { 0 }]
                }
            })
            .collect();
        Ok(sq_err
            .iter()
            .map(|v| v.iter().map(|x| *x as f64).sum::<f64>() / (3 * n) as f64)
            .collect())
    }

    /// Records and submits the forward and backward passes of the rays `part` of one step
    /// (already uploaded to the workspace), adding their gradients to the arena (the first
    /// chunk overwrites it).
    fn record_chunk(&self, part: &ChunkRange, seed: Option<u32>) -> Result<(), RenderError> {
        let ctx = &self.ctx;
        let cfg = &self.config;
        let levels = cfg.cascade_samples.len();
        let n = part.len;
        let ws = self.ws.as_ref().expect("allocated by gradients");
        let TrainWorkspace {
            rays_b,
            target_b,
            far,
            dummy,
            fg_z,
            bg_z,
            fg_w,
            bg_w,
            fg_raw,
            bg_raw,
            d_fg,
            d_bg,
            acts_fg,
            acts_bg,
            gr_fg,
            gr_bg,
            out,
            sq_err,
            rec_fg,
            rec_bg,
            grec_fg,
            grec_bg,
            ..
        } = ws;
        let (rec_fg, rec_bg, grec_fg, grec_bg) = (*rec_fg, *rec_bg, *grec_fg, *grec_bg);
        let p = &self.pipes;
        let mut rec = Recorder::new(ctx)?;
        // Buffers of the levels that leave samples out (a grid or early ray termination).
        let cull = ws.cull.as_ref();
        if let (Some(c), 0) = (cull, part.first) {
            rec.fill(&c.stats, 16 * levels as u64, 0, "cull stats reset");
        }
        if let (Some(c), 0, None) = (&self.coop_bwd, part.first, cull) {
            // The backward MLP's fp16 weights from the current parameters (once a step).
            rec.dispatch(
                &c.pack,
                &[("params", &self.params), ("src", &c.src), ("w16", &c.w16)],
                &crate::abi::render::CountPush {
                    n: c.n16,
                    ..Default::default()
                },
                c.pack.groups(c.n16 as usize, 1),
            )?;
        }
        for m in 0..levels {
            // Forward, storing activations (the renderer's level, with records and jitter).
            let prev = if m == 0 {
                [dummy; 5]
            } else {
                [
                    &fg_z[m - 1],
                    &fg_w[m - 1],
                    &bg_z[m - 1],
                    &bg_w[m - 1],
                    &out[m - 1],
                ]
            };
            let io = LevelIo {
                n_rays: n,
                rays: rays_b,
                far,
                prev,
                fg_z: &fg_z[m],
                bg_z: &bg_z[m],
                fg_w: &fg_w[m],
                bg_w: &bg_w[m],
                fg_raw: &fg_raw[m],
                bg_raw: &bg_raw[m],
                out: &out[m],
                acts: Some([&acts_fg[m], &acts_bg[m]]),
                grid: self
                    .grid
                    .as_ref()
                    .map(|(g, bits)| GridRef::level(g, bits, m)),
                lattice: None,
                cull_io: cull.map(|c| CullIo {
                    live: [&c.live[0], &c.live[1]],
                    args: &c.args,
                    trans: &c.trans,
                    stats: &c.stats,
                    mask: Some([&c.mask[0], &c.mask[1]]),
                }),
            };
            let mlp = MlpParams::Portable {
                params: &self.params,
                nets: &self.nets,
                spt: self.fwd_spt,
            };
            let level = LevelOptions {
                perturb_seed: seed,
                ray_base: part.first as u32,
                background: true,
                write_weights: true,
                colour: true, // every level has its own loss, and the records need every layer
                spent_below: 0.0,
                stop_below: match self.stop {
                    Some((below, _)) if m + 1 == levels => below,
                    _ => 0.0,
                },
                segment: self.stop.map_or(1, |(_, seg)| seg),
                adaptive: 0.0,
            };
            record_level(&mut rec, &p.forward, cfg, m, &io, &mlp, level)?;
            // Backward: the same list reversed.
            let grads_io = LevelGrads {
                n_rays: n,
                loss_rays: part.batch,
                accumulate: part.first > 0,
                rays: rays_b,
                far,
                target: target_b,
                fg_z: &fg_z[m],
                bg_z: &bg_z[m],
                fg_raw: &fg_raw[m],
                bg_raw: &bg_raw[m],
                out: &out[m],
                sq_err: &sq_err[m],
                volumes: [
                    VolumeRecords {
                        acts: &acts_fg[m],
                        d_raw: &d_fg[m],
                        grec: &gr_fg[m],
                        rec: rec_fg,
                        grec_stride: grec_fg,
                    },
                    VolumeRecords {
                        acts: &acts_bg[m],
                        d_raw: &d_bg[m],
                        grec: &gr_bg[m],
                        rec: rec_bg,
                        grec_stride: grec_bg,
                    },
                ],
                nets: &self.nets,
                nets_host: &self.nets_host,
                wpart: &self.wpart,
                grads: &self.grads,
                compacted: cull
                    .filter(|_| self.level_culls(m))
                    .map(|c| CompactedBackward {
                        live: [&c.live[0], &c.live[1]],
                        mask: [&c.mask[0], &c.mask[1]],
                        args: &c.args,
                        stats: &c.stats,
                        args_pipe: &p.forward.cull.as_ref().expect("with the cull buffers").args,
                        stat: (2 * (levels + m)) as u32,
                    }),
            };
            let weights = match self.coop_bwd.as_ref().filter(|_| cull.is_none()) {
                Some(c) => BackwardWeights::Coopmat {
                    pipe: &c.mlp_bwd,
                    w16: &c.w16,
                    nets: &c.nets,
                },
                None => BackwardWeights::Portable {
                    params: &self.params,
                    nets: &self.nets,
                },
            };
            record_level_backward(&mut rec, &p.backward, cfg, m, &grads_io, &weights)?;
        }
        rec.finish()?;
        Ok(())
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

    /// The gradients of the last [`Trainer::gradients`] call, as a model-shaped set of tensors.
    pub fn gradient_tensors(&self) -> Result<Model, GpuError> {
        Ok(unpack(
            &self.template,
            &self.grads.download::<[f32; 4]>(self.arena_len)?,
            &self.nets_host,
        ))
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
            return Err(RenderError::Option(format!(
                "optimizer state has {} / {} entries, the model needs {}",
                m.len(),
                v.len(),
                self.arena_len
            )));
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

/// The rays `first .. first + len` of a step of `batch` rays.
struct ChunkRange {
    first: usize,
    len: usize,
    batch: usize,
}

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}
