//! The backward pass of one cascade level as one list of dispatches: the forward list of
//! [`super::forward::record_level`] reversed. `composite_bwd` (the loss and the gradient of
//! every sample's raw outputs) → `mlp_bwd` per volume (the activation records back through
//! the MLP) → per layer `wgrad` (weight gradients, split over chunks of samples) and
//! `wgrad_reduce` (the chunks added up in order: deterministic) into the gradient arena. The
//! f64 twin of every stage is `reference::backward`.

use crate::abi::render::{
    CompositeBwdPush, DispatchArgsPush, MlpBwdPush, NetDesc, WgradPush, WgradReducePush,
};
use crate::gpu::{grid, Buffer, GpuError, Pipeline, Recorder};
use crate::kernels::k;
use crate::model::{ModelConfig, Volume};
use crate::nerf::params::net_index;

/// The portable backward kernels' tiles (their specialisation constants): `mlp_bwd` carries
/// `mlp_spt` samples x `4·mlp_acc` inputs per invocation (`SPT`, `ACC_V`), `wgrad` takes
/// `wgrad_outs` outputs x `wgrad_cpl` input columns per lane (`OUTS`, `CPL`). Every tile sums
/// each gradient in the same order, so every tile gives the same numbers bit for bit
/// (tests/train_gpu.rs); only the speed differs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BackwardTile {
    pub mlp_spt: u32,
    pub mlp_acc: u32,
    pub wgrad_outs: u32,
    pub wgrad_cpl: u32,
}

impl BackwardTile {
    /// The tile for a device. Measured with `cargo bench --bench train` (each kernel's GPU
    /// time over the training forward's in the same run, a ratio the device's drifting speed
    /// leaves alone; docs/PERFORMANCE.md):
    ///
    /// | device | tile | why |
    /// |---|---|---|
    /// | CPU, Mesa 25 llvmpipe (and other CPUs) | [`BackwardTile::WIDE`] | each uniform load (behind Mesa 25's bounds-check branch) feeds more work: tiny at 32 rays per step, mlp_bwd 1.14–1.37x the forward against 1.38–1.80x, wgrad 1.56–1.67x against 1.76–2.13x; small the same way; paper even |
    /// | CPU, Mesa ≥ 26 llvmpipe; GPUs | [`BackwardTile::NARROW`] | on Mesa 26 the wide tile was slower (tiny: mlp_bwd 2.3–2.4x the forward against 1.7–1.8x, wgrad 3.8x against 3.0–3.4x); on GPUs not measured, so the tile they had |
    pub fn default_for(info: &crate::gpu::DeviceInfo) -> Self {
        use crate::nerf::options::CpuDriver;
        match CpuDriver::of(info) {
            Some(CpuDriver::Other) => Self::WIDE,
            Some(CpuDriver::Llvmpipe26) | None => Self::NARROW,
        }
    }

    /// mlp_bwd 4 samples x 16 inputs; wgrad 16 outputs x 4 columns per lane.
    pub const NARROW: Self = Self {
        mlp_spt: 4,
        mlp_acc: 4,
        wgrad_outs: 16,
        wgrad_cpl: 4,
    };

    /// mlp_bwd 8 samples x 8 inputs; wgrad 8 outputs x 8 columns per lane (a workgroup of 8
    /// lanes takes 64 columns: a 64-input layer in one).
    pub const WIDE: Self = Self {
        mlp_spt: 8,
        mlp_acc: 2,
        wgrad_outs: 8,
        wgrad_cpl: 8,
    };
}
/// Chunks of samples per wgrad pass: the capacity of the partial-sum buffer (split-K).
pub const WGRAD_MAX_CHUNKS: u32 = 64;
/// Bytes of activation + gradient records per wgrad chunk (at most 1024 samples). Each chunk
/// leaves one partial sum per weight for `wgrad_reduce` to add, so small chunks trade cache
/// locality for reduce work: on llvmpipe (2 cores, training step + Adam, three rounds side by
/// side, docs/PERFORMANCE.md) 4 MiB against 512 KiB gave tiny at 1024 rays +15-49 % on Mesa 25
/// and no change on Mesa 26, paper at 64 rays +0-60 % on Mesa 25 and +33-80 % on Mesa 26.
const WGRAD_CHUNK_BYTES: usize = 4 << 20;
/// Samples per mlp_bwd_coopmat workgroup (its `TILE_M`, from the ABI header).
pub const BWD_COOPMAT_TILE: u32 = crate::abi::render::BWD_COOPMAT_TILE_M as u32;
/// Outputs × input columns of one wgrad_coopmat workgroup (its `TM`, `TN`, from the ABI header).
pub const WGRAD_COOPMAT_TILE: [u32; 2] = [
    crate::abi::render::WGRAD_COOPMAT_TM as u32,
    crate::abi::render::WGRAD_COOPMAT_TN as u32,
];

/// The wgrad permutation whose workgroup is one subgroup of the device (8 on llvmpipe, 32 on
/// NVIDIA, 64 on AMD wave64): its per-sample uniform loads then serve exactly one vector/warp.
pub fn wgrad_kernel(subgroup_size: u32) -> &'static crate::kernels::Kernel {
    match subgroup_size {
        0..=8 => k::WGRAD,
        9..=32 => k::WGRAD_32,
        _ => k::WGRAD_64,
    }
}

/// Rays' worth of samples a wgrad chunk holds at most: a level of few samples per ray (8)
/// keeps a chunk quantum of 16 rays instead of 128.
const WGRAD_CHUNK_RAYS: usize = 16;

/// Samples per wgrad chunk for records of `rec` + `grec` floats per sample at a level of
/// `samples_per_ray` samples per ray: a power of two (so that a training step split into chunks
/// of rays splits at block boundaries, see `Trainer::chunk_quantum`).
pub fn wgrad_chunk_samples(rec: u32, grec: u32, samples_per_ray: usize) -> u32 {
    let per_sample = 4 * (rec as usize + grec as usize);
    let s = (WGRAD_CHUNK_BYTES / per_sample)
        .min(WGRAD_CHUNK_RAYS * samples_per_ray)
        .clamp(16, 1024) as u32;
    1 << (31 - s.leading_zeros())
}

/// The backward kernels.
pub struct BackwardPipes {
    /// The tile `mlp_bwd` and `wgrad` were specialised for (their dispatch grids follow it).
    pub tile: BackwardTile,
    pub composite_bwd: Pipeline,
    pub mlp_bwd: Pipeline,
    pub wgrad: Pipeline,
    /// wgrad on cooperative matrices (`--mlp`), where chosen: same partial sums, fp16 operands.
    pub wgrad_coopmat: Option<Pipeline>,
    pub wgrad_reduce: Pipeline,
}

/// The weights the backward MLP reads: the fp32 parameters, or (cooperative matrices) the
/// fp16 arena `pack_f16` refreshed from them, with its own net descriptors.
pub enum BackwardWeights<'a> {
    Portable {
        params: &'a Buffer,
        nets: &'a Buffer,
    },
    Coopmat {
        pipe: &'a Pipeline,
        w16: &'a Buffer,
        nets: &'a Buffer,
    },
}

/// One volume's records at one level.
pub struct VolumeRecords<'a> {
    /// Activations the training forward stored, `rec` floats per sample.
    pub acts: &'a Buffer,
    /// ∂L/∂(raw outputs) of every sample (composite_bwd writes it).
    pub d_raw: &'a Buffer,
    /// Per-layer output gradients, `grec` floats per sample (mlp_bwd writes them).
    pub grec: &'a Buffer,
    pub rec: u32,
    pub grec_stride: u32,
}

/// The buffers of one level's backward pass (the forward's, plus the target and records).
pub struct LevelGrads<'a> {
    /// Rays of this chunk.
    pub n_rays: usize,
    /// Rays of the whole step (the loss is their mean).
    pub loss_rays: usize,
    /// Add to the gradient arena (a step's later chunks) instead of overwriting it.
    pub accumulate: bool,
    pub rays: &'a Buffer,
    pub far: &'a Buffer,
    pub target: &'a Buffer,
    pub fg_z: &'a Buffer,
    pub bg_z: &'a Buffer,
    pub fg_raw: &'a Buffer,
    pub bg_raw: &'a Buffer,
    pub out: &'a Buffer,
    /// Per-ray squared error (the level's loss).
    pub sq_err: &'a Buffer,
    /// Foreground, background.
    pub volumes: [VolumeRecords<'a>; 2],
    /// The net descriptors of the fp32 arena, its host copy, wgrad's partial sums and the
    /// gradient arena.
    pub nets: &'a Buffer,
    pub nets_host: &'a [NetDesc],
    pub wpart: &'a Buffer,
    pub grads: &'a Buffer,
    /// The training forward left samples out (occupancy): its lists and masks.
    pub compacted: Option<CompactedBackward<'a>>,
}

/// What the backward of a level whose forward left samples out reads: the forward's sample
/// lists (mlp_bwd carries back only those samples) and per-sample masks (wgrad skips the
/// others), and where `dispatch_args` writes mlp_bwd's grid.
pub struct CompactedBackward<'a> {
    pub live: [&'a Buffer; 2],
    pub mask: [&'a Buffer; 2],
    pub args: &'a Buffer,
    pub stats: &'a Buffer,
    pub args_pipe: &'a Pipeline,
    /// stats[] entry of this level's volume 0 (volume 1 the next).
    pub stat: u32,
}

/// Records level `m`'s backward pass (after its forward in the same recorder): the forward's
/// list reversed, one step per stage.
pub fn record_level_backward<'a>(
    rec: &mut Recorder<'a>,
    pipes: &'a BackwardPipes,
    cfg: &ModelConfig,
    m: usize,
    io: &LevelGrads<'a>,
    weights: &BackwardWeights<'a>,
) -> Result<(), GpuError> {
    let n_s = cfg.samples_at(m);
    // composite_bwd: loss and ∂L/∂raw of both volumes.
    record_composite_bwd(rec, pipes, io, n_s)?;
    // A bounded scene has no background to carry back into.
    for (vol, r) in [(Volume::Fg, &io.volumes[0]), (Volume::Bg, &io.volumes[1])]
        .into_iter()
        .take(cfg.volumes().len())
    {
        let mp = MlpBwdPush {
            n_samples: (io.n_rays * n_s) as u32,
            net: net_index(m, vol) as u32,
            ..Default::default()
        };
        record_mlp_bwd(rec, pipes, io, weights, r, vol as usize, &mp)?;
        record_wgrad(rec, pipes, io, r, vol as usize, &mp, n_s)?;
    }
    Ok(())
}

/// `composite_bwd`: the level's loss and ∂L/∂raw of both volumes.
fn record_composite_bwd<'a>(
    rec: &mut Recorder<'a>,
    pipes: &'a BackwardPipes,
    io: &LevelGrads<'a>,
    n_s: usize,
) -> Result<(), GpuError> {
    let n = io.n_rays;
    let tp = CompositeBwdPush {
        n_rays: n as u32,
        n_samples: n_s as u32,
        loss_scale: 2.0 / (3.0 * io.loss_rays as f32),
        ..Default::default()
    };
    let [fg, bg] = &io.volumes;
    rec.dispatch(
        &pipes.composite_bwd,
        &[
            ("rays", io.rays),
            ("far", io.far),
            ("fg_z", io.fg_z),
            ("bg_z", io.bg_z),
            ("fg_raw", io.fg_raw),
            ("bg_raw", io.bg_raw),
            ("result", io.out),
            ("target", io.target),
            ("d_fg", fg.d_raw),
            ("d_bg", bg.d_raw),
            ("sq_err", io.sq_err),
        ],
        &tp,
        pipes.composite_bwd.groups(n, 1),
    )
}

/// `mlp_bwd` (or `mlp_bwd_coopmat`) of volume `v`: the same records in and out on either
/// path, only the weights differ; after a compacted forward only the samples it evaluated
/// (its list), on a grid the device sizes from the list's length.
fn record_mlp_bwd<'a>(
    rec: &mut Recorder<'a>,
    pipes: &'a BackwardPipes,
    io: &LevelGrads<'a>,
    weights: &BackwardWeights<'a>,
    r: &VolumeRecords<'a>,
    v: usize,
    mp: &MlpBwdPush,
) -> Result<(), GpuError> {
    let (pipe, w, nets, per_group) = match *weights {
        BackwardWeights::Coopmat { pipe, w16, nets } => {
            (pipe, ("w16", w16), nets, BWD_COOPMAT_TILE)
        }
        BackwardWeights::Portable { params, nets } => (
            &pipes.mlp_bwd,
            ("params", params),
            nets,
            pipes.mlp_bwd.per_group(pipes.tile.mlp_spt),
        ),
    };
    let mut bind = vec![
        w,
        ("nets", nets),
        ("acts", r.acts),
        ("d_raw", r.d_raw),
        ("grec", r.grec),
    ];
    match &io.compacted {
        Some(c) => {
            bind.push(("live", c.live[v]));
            pipe.keep_declared(&mut bind);
            let apush = DispatchArgsPush {
                per_group,
                stat: c.stat + v as u32,
                ..Default::default()
            };
            rec.dispatch(
                c.args_pipe,
                &[("live", c.live[v]), ("args", c.args), ("stats", c.stats)],
                &apush,
                [1, 1, 1],
            )?;
            let mp = MlpBwdPush {
                compacted: 1,
                ..*mp
            };
            rec.dispatch_indirect(pipe, &bind, &mp, c.args)
        }
        None => {
            if pipe.kernel.bindings.iter().any(|b| b.name == "live") {
                bind.push(("live", r.d_raw)); // not read (compacted = 0)
            }
            rec.dispatch(pipe, &bind, mp, grid(mp.n_samples as usize, per_group))
        }
    }
}

/// `wgrad` + `wgrad_reduce` of volume `v`, per layer, over chunks of samples. The
/// cooperative-matrix wgrad has no mask: a compacted level takes the portable one.
fn record_wgrad<'a>(
    rec: &mut Recorder<'a>,
    pipes: &'a BackwardPipes,
    io: &LevelGrads<'a>,
    r: &VolumeRecords<'a>,
    v: usize,
    mp: &MlpBwdPush,
    samples_per_ray: usize,
) -> Result<(), GpuError> {
    let desc = &io.nets_host[mp.net as usize];
    let chunk = wgrad_chunk_samples(r.rec, r.grec_stride, samples_per_ray);
    let chunks = mp.n_samples.div_ceil(chunk);
    for li in 0..(desc.n_base as usize + 4) {
        let l = &desc.layers[li];
        let elements = l.n_out.div_ceil(4) as usize * 4 * (l.n_in as usize + 1);
        for first in (0..chunks).step_by(WGRAD_MAX_CHUNKS as usize) {
            let wp = WgradPush {
                n_samples: mp.n_samples,
                net: mp.net,
                layer: li as u32,
                rec_stride: r.rec,
                grec_stride: r.grec_stride,
                chunk_samples: chunk,
                chunk_first: first,
                masked: u32::from(io.compacted.is_some()),
            };
            let reduce = WgradReducePush {
                net: mp.net,
                layer: li as u32,
                chunk_count: (chunks - first).min(WGRAD_MAX_CHUNKS),
                accumulate: u32::from(first > 0 || io.accumulate),
            };
            let coop = pipes
                .wgrad_coopmat
                .as_ref()
                .filter(|_| io.compacted.is_none());
            let (wgrad, tiles) = match coop {
                Some(pipe) => (
                    pipe,
                    [
                        (l.n_in + 1).div_ceil(WGRAD_COOPMAT_TILE[1]),
                        l.n_out.div_ceil(WGRAD_COOPMAT_TILE[0]),
                        reduce.chunk_count,
                    ],
                ),
                None => (
                    &pipes.wgrad,
                    [
                        // The weights' column tiles, then one of the bias gradients.
                        l.n_in.div_ceil(pipes.wgrad.per_group(pipes.tile.wgrad_cpl)) + 1,
                        l.n_out.div_ceil(pipes.tile.wgrad_outs),
                        reduce.chunk_count,
                    ],
                ),
            };
            let mask = io.compacted.as_ref().map_or(r.grec, |c| c.mask[v]);
            let mut bind = vec![
                ("nets", io.nets),
                ("acts", r.acts),
                ("grec", r.grec),
                ("part", io.wpart),
                ("mask", mask), // read where masked
            ];
            wgrad.keep_declared(&mut bind);
            rec.dispatch(wgrad, &bind, &wp, tiles)?;
            rec.dispatch(
                &pipes.wgrad_reduce,
                &[("nets", io.nets), ("part", io.wpart), ("grads", io.grads)],
                &reduce,
                pipes.wgrad_reduce.groups(elements, 1),
            )?;
        }
    }
    Ok(())
}
