//! One cascade level of the forward pass, recorded once for the renderer and the trainer:
//! rays → samples (`sample_fg`, `sample_bg`) → encoding + fused MLP (`mlp_fwd_*`, fg and bg as two
//! instances of the same stage; where samples are left out, `cull_*` first compacts the ones
//! the MLP evaluates) → compositing (`composite_fwd`, Eq. 4). The trainer's variant
//! stores activation records (the `TRAIN` kernels) and perturbs the samples.

use crate::abi::render::{CompositeFwdPush, LatticeFgPush, MlpFwdPush, SamplePush};
use crate::gpu::{grid, Buffer, GpuError, Pipeline, Recorder};
use crate::kernels::k;
use crate::model::{ModelConfig, Volume};
use crate::nerf::params::net_index;
use crate::nerf::MlpTile;

mod culled;
mod layered;
use culled::record_culled_mlp;
pub use layered::LayeredMlp;

/// The pipelines of one level's forward pass.
pub struct ForwardPipes {
    pub sample_fg: Pipeline,
    pub sample_bg: Pipeline,
    pub mlp_fwd_fg: Pipeline,
    pub mlp_fwd_bg: Pipeline,
    pub composite_fwd: Pipeline,
    /// The stages that leave samples out (the renderer's; the trainer evaluates every sample).
    pub cull: Option<CullPipes>,
    /// `lattice_fg`: a level's foreground σ from its density lattice (the renderer's, on
    /// first use).
    pub lattice_fg: Option<Pipeline>,
    /// The layered MLP, where it replaces `mlp_fwd_*` for the levels (the renderer's on a CPU
    /// driver that keeps straight-line code straight). It comes beside the fused kernels, not as
    /// an [`MlpKernels`] choice instead of them: the σ probes and training's activation records
    /// still run `mlp_fwd_*`.
    pub layered: Option<LayeredMlp>,
}

/// Which fused-MLP kernels a level's forward runs (fg, bg: one source compiled twice).
pub enum MlpKernels {
    /// `mlp_fwd_*` at a tile shape; `train`: the `mlp_fwd_train_*` permutations, which store
    /// every activation for the backward.
    Portable { tile: MlpTile, train: bool },
    /// `mlp_fwd_coopmat_*` at a cooperative-matrix shape, `tile_m` samples per workgroup.
    Coopmat {
        shape: crate::nerf::coopmat::Shape,
        tile_m: u32,
    },
}

impl ForwardPipes {
    /// The forward's kernels of a model of `cfg` in `numeric`: sampling (the background's pdf
    /// as `bg_pdf` says, else as the numeric mode does), the fused MLP of `mlp`, compositing.
    /// The stages that leave samples out and the density lattice are built on first use.
    pub fn new(
        ctx: &crate::gpu::Context,
        cfg: &ModelConfig,
        numeric: crate::model::NumericMode,
        mlp: MlpKernels,
        bg_pdf: Option<crate::nerf::BgPdf>,
    ) -> Result<Self, GpuError> {
        let robust = numeric.spec();
        let (mlp_fwd_fg, mlp_fwd_bg) = match mlp {
            MlpKernels::Portable { tile, train } => {
                let spec = [
                    ("SPT", tile.spt),
                    ("ACC_V", tile.acc),
                    ("KU", tile.unroll),
                    robust,
                ];
                let (fg, bg) = if train {
                    (k::MLP_FWD_TRAIN_FG, k::MLP_FWD_TRAIN_BG)
                } else {
                    (k::MLP_FWD_FG, k::MLP_FWD_BG)
                };
                (
                    Pipeline::new(ctx, fg, &spec)?,
                    Pipeline::new(ctx, bg, &spec)?,
                )
            }
            MlpKernels::Coopmat { shape, tile_m } => {
                let spec = [
                    ("CM_M", shape.m),
                    ("CM_N", shape.n),
                    ("CM_K", shape.k),
                    ("TILE_M", tile_m),
                    robust,
                ];
                (
                    Pipeline::new(ctx, k::MLP_FWD_COOPMAT_FG, &spec)?,
                    Pipeline::new(ctx, k::MLP_FWD_COOPMAT_BG, &spec)?,
                )
            }
        };
        let bg_pdf = match bg_pdf {
            None => u32::MAX, // -1: as the numeric mode says
            Some(crate::nerf::BgPdf::Mirrored) => 0,
            Some(crate::nerf::BgPdf::Correct) => 1,
        };
        Ok(ForwardPipes {
            sample_fg: Pipeline::new(ctx, k::SAMPLE_FG, &[robust])?,
            sample_bg: Pipeline::new(ctx, k::SAMPLE_BG, &[robust, ("BG_PDF", bg_pdf)])?,
            mlp_fwd_fg,
            mlp_fwd_bg,
            composite_fwd: Pipeline::new(ctx, k::COMPOSITE_FWD, &composite_spec(cfg, numeric))?,
            cull: None,
            lattice_fg: None,
            layered: None,
        })
    }
}

/// The pipelines of a level that leaves samples out: compaction, the indirect grid of the MLP
/// over what is left, and early ray termination's running transmittance.
pub struct CullPipes {
    /// `cull_fg`, `cull_bg`.
    pub cull: [Pipeline; 2],
    /// `march_fg`, `march_bg`.
    pub march: [Pipeline; 2],
    /// `dispatch_args`.
    pub dispatch_args: Pipeline,
}

impl CullPipes {
    /// The kernels that leave samples out, in `numeric`'s background mapping and compositing.
    pub fn new(
        ctx: &crate::gpu::Context,
        numeric: crate::model::NumericMode,
    ) -> Result<Self, GpuError> {
        let robust = [numeric.spec()];
        Ok(Self {
            cull: [
                Pipeline::new(ctx, k::CULL_FG, &robust)?,
                Pipeline::new(ctx, k::CULL_BG, &robust)?,
            ],
            march: [
                Pipeline::new(ctx, k::MARCH_FG, &robust)?,
                Pipeline::new(ctx, k::MARCH_BG, &robust)?,
            ],
            dispatch_args: Pipeline::new(ctx, k::DISPATCH_ARGS, &[])?,
        })
    }
}

/// Specialisation constants of `composite_fwd` and `composite_bwd` for a model of `cfg` in
/// `numeric`: the numeric mode and, for a bounded scene, its constant background colour.
pub fn composite_spec(
    cfg: &ModelConfig,
    numeric: crate::model::NumericMode,
) -> [(&'static str, u32); 5] {
    let rgb = cfg.background.colour();
    let c = rgb.unwrap_or([0.0; 3]);
    [
        numeric.spec(),
        ("BOUNDED", u32::from(rgb.is_some())),
        ("BG_R", c[0].to_bits()),
        ("BG_G", c[1].to_bits()),
        ("BG_B", c[2].to_bits()),
    ]
}

/// One level's occupancy grid of one volume on the device (see [`crate::nerf::occupancy`]).
#[derive(Clone, Copy)]
pub struct GridRef<'a> {
    pub bits: &'a Buffer,
    /// Cells per axis.
    pub res: u32,
    /// First word of this level's grid in `bits`.
    pub word: u32,
}

impl<'a> GridRef<'a> {
    /// Level `m`'s [foreground, background] grids of `grid`, whose words are in `bits`
    /// ([`Occupancy::words`], [`Occupancy::bg_words`]).
    pub fn level(
        grid: &crate::nerf::occupancy::Occupancy,
        bits: &'a [Buffer; 2],
        m: usize,
    ) -> [GridRef<'a>; 2] {
        use crate::nerf::occupancy::Occupancy;
        let (res, bg_res) = (grid.res, grid.bg_res());
        [
            GridRef {
                bits: &bits[0],
                res,
                word: (m * Occupancy::words_per_level(res)) as u32,
            },
            GridRef {
                bits: &bits[1],
                res: bg_res,
                word: (m * Occupancy::bg_words_per_level(bg_res)) as u32,
            },
        ]
    }
}

/// One level's density lattice on the device (see [`crate::nerf::lattice::DensityLattice`]).
#[derive(Clone, Copy)]
pub struct LatticeRef<'a> {
    /// Every level's corner values, level after level.
    pub sigma: &'a Buffer,
    /// Cells per axis.
    pub res: u32,
    /// This level's first value in `sigma`.
    pub first: u32,
}

/// How the fused MLP reads its parameters, and how many samples one workgroup takes.
pub enum MlpParams<'a> {
    /// The fp32 arena of [`crate::nerf::params`]; `spt` samples per invocation (the kernel's
    /// specialisation constant `SPT`).
    Portable {
        params: &'a Buffer,
        nets: &'a Buffer,
        spt: u32,
    },
    /// The fp16 arena of [`crate::nerf::coopmat`], `tile_m` samples per workgroup.
    Coopmat {
        w16: &'a Buffer,
        bias: &'a Buffer,
        nets: &'a Buffer,
        tile_m: u32,
    },
}

impl<'a> MlpParams<'a> {
    /// Adds the parameter buffers to a dispatch of `pipe` (the MLP kernel) to its bindings;
    /// returns the samples one of its workgroups takes.
    pub fn bind(&self, pipe: &Pipeline, bind: &mut Vec<(&'static str, &'a Buffer)>) -> u32 {
        match *self {
            MlpParams::Portable { params, nets, spt } => {
                bind.extend([("params", params), ("nets", nets)]);
                pipe.kernel.local_size[0] * spt
            }
            MlpParams::Coopmat {
                w16,
                bias,
                nets,
                tile_m,
            } => {
                bind.extend([("w16", w16), ("bias", bias), ("nets", nets)]);
                tile_m
            }
        }
    }
}

/// The buffers one level reads and writes.
pub struct LevelIo<'a> {
    pub n_rays: usize,
    pub rays: &'a Buffer,
    pub far: &'a Buffer,
    /// Depths and weights of the previous level (fg z, fg w, bg z, bg w) and its per-ray
    /// results (`RayOut`: opacities and `bg_lambda` for per-ray importance counts); level 0:
    /// anything.
    pub prev: [&'a Buffer; 5],
    pub fg_z: &'a Buffer,
    pub bg_z: &'a Buffer,
    pub fg_w: &'a Buffer,
    pub bg_w: &'a Buffer,
    pub fg_raw: &'a Buffer,
    pub bg_raw: &'a Buffer,
    pub out: &'a Buffer,
    /// Activation records of the fg and bg MLP (the `TRAIN` kernels only).
    pub acts: Option<[&'a Buffer; 2]>,
    /// Leave out the samples in the clear cells of these grids (fg, bg; known-empty space:
    /// σ = 0 there, no MLP work).
    pub grid: Option<[GridRef<'a>; 2]>,
    /// Take the foreground's σ from this density lattice instead of the MLP (rgb = 0, every
    /// sample; the grid does not apply to the foreground then).
    pub lattice: Option<LatticeRef<'a>>,
    /// What leaving samples out needs: the compacted sample lists of the fg and bg MLP
    /// (`LIVE_IDS` + the level's samples, u32), the indirect grid of each MLP dispatch (12
    /// bytes), the per-ray transmittance of early ray termination (a float per ray) and the
    /// counts of evaluated samples (`stats[2·level + volume]`, u32, added to).
    pub cull_io: Option<CullIo<'a>>,
}

/// Buffers of a level that leaves samples out (see [`LevelIo::cull_io`]).
#[derive(Clone, Copy)]
pub struct CullIo<'a> {
    pub live: [&'a Buffer; 2],
    pub args: &'a Buffer,
    pub trans: &'a Buffer,
    pub stats: &'a Buffer,
    /// Training: per sample of each volume, 1 = evaluated, 0 = left out (the backward's
    /// weight gradients skip the latter). None: not written.
    pub mask: Option<[&'a Buffer; 2]>,
}

/// What varies between the renderer's and the trainer's use of a level.
#[derive(Clone, Copy, Debug)]
pub struct LevelOptions {
    /// Training sampling (perturbed level 0, random `u` in `sample_pdf`) with this seed.
    pub perturb_seed: Option<u32>,
    /// Index in the whole training batch of this level's ray 0: the random stream is keyed by
    /// it, so a batch recorded in chunks of rays draws the numbers the whole batch draws.
    pub ray_base: u32,
    /// Evaluate the background volume (its sampling and MLP; else bg_rgb = 0). A bounded
    /// scene has none to evaluate whatever this says (its compositing adds the constant).
    pub background: bool,
    /// Write per-sample weights (needed by the next level, the backward pass or debug output).
    pub write_weights: bool,
    /// Evaluate the colour branch of the MLPs (remap, view branch, rgb head). `false` for a level
    /// read only for its weights: σ alone, and the level's composited colours are 0.
    pub colour: bool,
    /// Leave out the background of rays whose foreground transmittance is below this (0: never):
    /// a foreground-only composite runs first, and `cull_bg` drops every sample of a spent ray
    /// before the background MLP. Changes any output by less than this.
    pub spent_below: f32,
    /// Early ray termination (0: never): the level's samples are evaluated in segments of
    /// `segment` samples per ray, near to far, the foreground's and then the background's; a
    /// segment of a ray whose transmittance in front of it is below this gets no MLP work
    /// (σ = 0, rgb = 0 there). Changes any output by at most this times its largest value.
    pub stop_below: f32,
    /// Samples per ray and segment of early ray termination (≥ 1).
    pub segment: u32,
    /// Per-ray importance counts (level > 0; 0: off, every ray draws all of the level's new
    /// samples): a volume's ray draws a subset of them, every s-th of the exact render's
    /// ([`crate::reference::sample::adaptive_draws`] of `c`), `c` its
    /// share of the ray's colour at the previous level (fg: Σ w_fg; bg: bg_lambda·Σ w_bg); the unused slots repeat the ray's first previous sample, so their intervals are
    /// empty, and `cull_*` gives them no MLP work (which changes nothing: α = 0 there).
    pub adaptive: f32,
}

impl LevelOptions {
    /// Whether `volume` of this level leaves samples out (and so runs compacted).
    pub fn culls(&self, volume: Volume, grid: bool) -> bool {
        grid || self.stop_below > 0.0
            || self.adaptive > 0.0
            || (volume == Volume::Bg && self.spent_below > 0.0)
    }
}

/// One volume's MLP at a level: its pipeline, where its samples' depths are and where its
/// raw outputs go.
#[derive(Clone, Copy)]
pub(super) struct VolumeMlp<'a> {
    pipe: &'a Pipeline,
    z: &'a Buffer,
    raw: &'a Buffer,
    volume: Volume,
    /// 0: fg, 1: bg (the index of the per-volume buffers and pipelines).
    v: usize,
}

/// A level's sizes: its index, rays and samples per ray.
#[derive(Clone, Copy)]
pub(super) struct LevelSize {
    m: usize,
    n: usize,
    n_s: usize,
}

impl LevelSize {
    fn samples(&self) -> usize {
        self.n * self.n_s
    }
}

/// Records level `m` for the `io.n_rays` rays: one line per stage, a variant (the density
/// lattice, the compacted MLP) swapping one of them.
pub fn record_level<'a>(
    rec: &mut Recorder<'a>,
    pipes: &'a ForwardPipes,
    cfg: &ModelConfig,
    m: usize,
    io: &LevelIo<'a>,
    mlp: &MlpParams<'a>,
    opts: LevelOptions,
) -> Result<(), GpuError> {
    let size = LevelSize {
        m,
        n: io.n_rays,
        n_s: cfg.samples_at(m),
    };
    let opts = LevelOptions {
        background: opts.background && cfg.background.is_nerf(),
        ..opts
    };
    // rays → samples
    record_samples(rec, pipes, cfg, io, &opts, size)?;
    // samples → encoding → MLP
    let volumes = [
        VolumeMlp {
            pipe: &pipes.mlp_fwd_fg,
            z: io.fg_z,
            raw: io.fg_raw,
            volume: Volume::Fg,
            v: 0,
        },
        VolumeMlp {
            pipe: &pipes.mlp_fwd_bg,
            z: io.bg_z,
            raw: io.bg_raw,
            volume: Volume::Bg,
            v: 1,
        },
    ];
    for vm in volumes
        .into_iter()
        .take(if opts.background { 2 } else { 1 })
    {
        let push = MlpFwdPush {
            n_samples: size.samples() as u32,
            samples_per_ray: size.n_s as u32,
            net: net_index(m, vm.volume) as u32,
            colour: u32::from(opts.colour),
            ..Default::default()
        };
        match (vm.volume, io.lattice) {
            (Volume::Fg, Some(lat)) => record_lattice(rec, pipes, io, vm, lat, size)?,
            _ if opts.culls(vm.volume, io.grid.is_some()) => {
                record_culled_mlp(rec, pipes, io, mlp, &opts, vm, push, size)?
            }
            _ => record_mlp(rec, pipes, io, mlp, vm, &push, size)?,
        }
    }
    // MLP → compositing
    record_composite(rec, pipes, io, size, opts.write_weights, !opts.background)
}

/// rays → samples: `sample_fg`, and `sample_bg` where the background runs.
fn record_samples<'a>(
    rec: &mut Recorder<'a>,
    pipes: &'a ForwardPipes,
    cfg: &ModelConfig,
    io: &LevelIo<'a>,
    opts: &LevelOptions,
    size: LevelSize,
) -> Result<(), GpuError> {
    let LevelSize { m, n, .. } = size;
    let n_prev = if m == 0 { 0 } else { cfg.samples_at(m - 1) };
    let sp = SamplePush {
        n_rays: n as u32,
        level: m as u32,
        n_prev: n_prev as u32,
        n_new: cfg.cascade_samples[m] as u32,
        perturb: u32::from(opts.perturb_seed.is_some()),
        seed: opts.perturb_seed.unwrap_or(0),
        ray_base: opts.ray_base,
        adaptive: opts.adaptive,
    };
    let [fz_prev, fw_prev, bz_prev, bw_prev, out_prev] = io.prev;
    rec.dispatch(
        &pipes.sample_fg,
        &[
            ("rays", io.rays),
            ("z_prev", fz_prev),
            ("w_prev", fw_prev),
            ("z_out", io.fg_z),
            ("far", io.far),
            ("prev_out", out_prev),
        ],
        &sp,
        pipes.sample_fg.groups(n, 1),
    )?;
    if opts.background {
        rec.dispatch(
            &pipes.sample_bg,
            &[
                ("z_prev", bz_prev),
                ("w_prev", bw_prev),
                ("z_out", io.bg_z),
                ("prev_out", out_prev),
            ],
            &sp,
            pipes.sample_bg.groups(n, 1),
        )?;
    }
    Ok(())
}

/// MLP → compositing: `composite_fwd` (both volumes, Eq. 4; `skip_bg`: the foreground alone).
pub(super) fn record_composite<'a>(
    rec: &mut Recorder<'a>,
    pipes: &'a ForwardPipes,
    io: &LevelIo<'a>,
    size: LevelSize,
    write_weights: bool,
    skip_bg: bool,
) -> Result<(), GpuError> {
    let push = CompositeFwdPush {
        n_rays: size.n as u32,
        n_samples: size.n_s as u32,
        write_weights: u32::from(write_weights),
        skip_bg: u32::from(skip_bg),
    };
    rec.dispatch(
        &pipes.composite_fwd,
        &[
            ("rays", io.rays),
            ("far", io.far),
            ("fg_z", io.fg_z),
            ("bg_z", io.bg_z),
            ("fg_raw", io.fg_raw),
            ("bg_raw", io.bg_raw),
            ("result", io.out),
            ("fg_w", io.fg_w),
            ("bg_w", io.bg_w),
        ],
        &push,
        pipes.composite_fwd.groups(size.n, 1),
    )
}

/// The foreground's σ from a density lattice instead of its MLP (`lattice_fg`).
fn record_lattice<'a>(
    rec: &mut Recorder<'a>,
    pipes: &'a ForwardPipes,
    io: &LevelIo<'a>,
    vm: VolumeMlp<'a>,
    lat: LatticeRef<'a>,
    size: LevelSize,
) -> Result<(), GpuError> {
    let Some(pipe) = pipes.lattice_fg.as_ref() else {
        return Err(GpuError::Layout {
            kernel: "lattice_fg".into(),
            reason: "a density lattice without its pipeline".into(),
        });
    };
    let total = size.samples();
    let push = LatticeFgPush {
        n_samples: total as u32,
        samples_per_ray: size.n_s as u32,
        res: lat.res,
        first: lat.first,
    };
    rec.dispatch(
        pipe,
        &[
            ("rays", io.rays),
            ("z", vm.z),
            ("raw", vm.raw),
            ("lattice", lat.sigma),
        ],
        &push,
        pipe.groups(total, 1),
    )
}

/// The bindings every MLP dispatch of a volume has: rays, depths, outputs, and (training) the
/// activation records.
pub(super) fn mlp_bindings<'a>(
    io: &LevelIo<'a>,
    vm: VolumeMlp<'a>,
) -> Vec<(&'static str, &'a Buffer)> {
    let mut bind = vec![("rays", io.rays), ("z", vm.z), ("raw", vm.raw)];
    if let Some(acts) = io.acts {
        bind.push(("acts", acts[vm.v]));
    }
    bind
}

/// The MLP over every sample of the volume (`mlp_fwd_*`, one direct dispatch).
fn record_mlp<'a>(
    rec: &mut Recorder<'a>,
    pipes: &'a ForwardPipes,
    io: &LevelIo<'a>,
    mlp: &MlpParams<'a>,
    vm: VolumeMlp<'a>,
    push: &MlpFwdPush,
    size: LevelSize,
) -> Result<(), GpuError> {
    if let Some(l) = layered(pipes, mlp, io) {
        return l
            .0
            .record(rec, l.1, l.2, [io.rays, vm.z, vm.raw], vm.v, push, None);
    }
    let mut bind = mlp_bindings(io, vm);
    if vm.pipe.kernel.bindings.iter().any(|b| b.name == "live") {
        bind.push(("live", vm.z)); // not read (compacted = 0)
    }
    let per_group = mlp.bind(vm.pipe, &mut bind);
    rec.dispatch(vm.pipe, &bind, push, grid(size.samples(), per_group))
}

/// The layered MLP and the fp32 arena it reads, where the level runs it (not for training's
/// records, which only the fused kernel writes).
pub(super) fn layered<'a>(
    pipes: &'a ForwardPipes,
    mlp: &MlpParams<'a>,
    io: &LevelIo<'a>,
) -> Option<(&'a LayeredMlp, &'a Buffer, &'a Buffer)> {
    match (&pipes.layered, mlp, io.acts) {
        (Some(l), MlpParams::Portable { params, nets, .. }, None) => Some((l, params, nets)),
        _ => None,
    }
}
