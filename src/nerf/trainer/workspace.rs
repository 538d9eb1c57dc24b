//! The trainer's per-chunk device buffers: what one chunk of rays reads and writes per level
//! (samples, activation and gradient records, the compacted lists of a forward that leaves
//! samples out), their sizes per ray and per sample, allocated once for the largest chunk.

use crate::abi::render::{NetDesc, RayIn, RayOut, LIVE_IDS};
use crate::gpu::{Buffer, Context, GpuError, Memory};
use crate::model::{ModelConfig, Volume};
use crate::nerf::params::net_index;
use crate::nerf::train_layout::{grec_size, rec_size};

/// The per-chunk device buffers, allocated once for the largest chunk a step records.
pub(super) struct TrainWorkspace {
    /// Rays the buffers hold.
    pub(super) n: usize,
    pub(super) rays_b: Buffer,
    pub(super) target_b: Buffer,
    pub(super) far: Buffer,
    pub(super) dummy: Buffer,
    pub(super) fg_z: Vec<Buffer>,
    pub(super) bg_z: Vec<Buffer>,
    pub(super) fg_w: Vec<Buffer>,
    pub(super) bg_w: Vec<Buffer>,
    pub(super) fg_raw: Vec<Buffer>,
    pub(super) bg_raw: Vec<Buffer>,
    pub(super) d_fg: Vec<Buffer>,
    pub(super) d_bg: Vec<Buffer>,
    pub(super) acts_fg: Vec<Buffer>,
    pub(super) acts_bg: Vec<Buffer>,
    pub(super) gr_fg: Vec<Buffer>,
    pub(super) gr_bg: Vec<Buffer>,
    pub(super) out: Vec<Buffer>,
    pub(super) sq_err: Vec<Buffer>,
    pub(super) rec_fg: u32,
    pub(super) rec_bg: u32,
    pub(super) grec_fg: u32,
    pub(super) grec_bg: u32,
    /// Where the occupancy grid leaves samples out: the forward's lists and masks.
    pub(super) cull: Option<TrainCull>,
}

/// The buffers of a training forward that leaves samples out (per volume: the compacted list
/// and the per-sample mask of the level being recorded; the indirect grid, the transmittance
/// the cull kernels bind, the counts of evaluated samples).
pub(super) struct TrainCull {
    pub(super) live: [Buffer; 2],
    pub(super) mask: [Buffer; 2],
    pub(super) args: Buffer,
    pub(super) trans: Buffer,
    pub(super) stats: Buffer,
}

/// Bytes per ray of [`TrainCull`] for `n_max` samples per ray: a list and a mask per volume
/// with a network (`volumes`), and the transmittance.
pub(super) fn cull_bytes_per_ray(n_max: u64, volumes: u64) -> u64 {
    volumes * (4 * n_max + 4 * n_max) + 4
}

/// Record sizes (floats per sample) of the two volumes: activations fg, bg; gradients fg, bg.
/// A bounded scene's background has none (no stage evaluates it).
pub(super) fn record_sizes(cfg: &ModelConfig, nets: &[NetDesc]) -> [u32; 4] {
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
pub(super) fn per_sample_bytes(cfg: &ModelConfig, rec: [u32; 4]) -> [(&'static str, u64); 12] {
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
pub(super) const PER_RAY_BYTES: u64 = std::mem::size_of::<RayIn>() as u64 + 16 + 4;
pub(super) const PER_RAY_LEVEL_BYTES: u64 = std::mem::size_of::<RayOut>() as u64 + 4;

/// Device bytes of a workspace for `n` rays (every buffer [`TrainWorkspace::new`] allocates,
/// with the grid's [`TrainCull`] where `culls`).
pub(super) fn workspace_bytes(cfg: &ModelConfig, nets: &[NetDesc], n: usize, culls: bool) -> u64 {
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
    pub(super) fn new(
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
