//! The trainer's per-chunk device buffers: the level layer's ([`LevelBuffers`], with raw
//! outputs kept per level and the masks of what a forward that leaves samples out evaluated)
//! and what the backward adds per level (target, raw-output gradients, activation and gradient
//! records, squared errors), allocated once for the largest chunk from one [`Table`].

use crate::abi::render::NetDesc;
use crate::gpu::{Buffer, Context, GpuError, Memory};
use crate::model::{ModelConfig, Volume};
use crate::nerf::level_buffers::{Alloc, CullLayout, Entry, Layout, LevelBuffers, Per, Table};
use crate::nerf::params::net_index;

/// What the backward of one level reads and writes beyond the forward's buffers.
pub(super) struct LevelRecords {
    /// d loss / d raw output per sample (fg, bg).
    pub(super) d_raw: [Buffer; 2],
    /// Activation records of the fg and bg MLP.
    pub(super) acts: [Buffer; 2],
    /// Gradient records of the fg and bg MLP.
    pub(super) grec: [Buffer; 2],
    /// Per-ray squared error of the level's colour.
    pub(super) sq_err: Buffer,
}

/// The per-chunk device buffers, allocated once for the largest chunk a step records.
pub(super) struct TrainWorkspace {
    pub(super) buffers: LevelBuffers,
    pub(super) target: Buffer,
    pub(super) records: Vec<LevelRecords>,
    /// Record sizes (floats per sample): activations fg, bg; gradients fg, bg.
    pub(super) rec: [u32; 4],
}

/// Floats per sample of an activation record (twin of `glsl/lib/train_record.glsl`):
/// `[pos P | dir D | h_0..h_{nb-1} (W) | r (256) | z0 (W/2) | σ_pre (1) | rgb (3)]`.
pub(super) fn rec_size(n: &NetDesc) -> u32 {
    n.pos_embed_dim + n.dir_embed_dim + n.n_base * n.width + 256 + n.width / 2 + 4
}

/// Floats per sample of a gradient record (twin of `glsl/lib/train_record.glsl`):
/// `[dpre_0..dpre_{nb-1} (W) | dσ_pre (1) | dr (256) | dz0 (W/2) | dlogits (3)]`.
pub(super) fn grec_size(n: &NetDesc) -> u32 {
    n.n_base * n.width + 1 + 256 + n.width / 2 + 3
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

/// The trainer's workspace table: the level layer (raw outputs per level, background buffers
/// only where the scene has a background network, the compaction buffers and masks where
/// `culls`) and the backward's buffers.
pub(super) fn table(cfg: &ModelConfig, nets: &[NetDesc], culls: bool) -> Table {
    let [rf, rb, gf, gb] = record_sizes(cfg, nets).map(|r| r as u64 * 4);
    let bg = u64::from(cfg.background.is_nerf());
    Table::levels(&Layout {
        raw_per_level: true,
        background: cfg.background.is_nerf(),
        cull: culls.then_some(CullLayout {
            masks: true,
            stats: Memory::Device,
        }),
    })
    .with([
        Entry::new("target", Per::Ray, 16),
        Entry::new("d_fg", Per::LevelSample, 16),
        Entry::new("d_bg", Per::LevelSample, 16 * bg),
        Entry::new("acts_fg", Per::LevelSample, rf),
        Entry::new("acts_bg", Per::LevelSample, rb),
        Entry::new("grec_fg", Per::LevelSample, gf),
        Entry::new("grec_bg", Per::LevelSample, gb),
        Entry::new("sq_err", Per::LevelRay, 4),
    ])
}

impl TrainWorkspace {
    pub(super) fn new(
        ctx: &Context,
        cfg: &ModelConfig,
        nets: &[NetDesc],
        n: usize,
        culls: bool,
    ) -> Result<Self, GpuError> {
        let table = table(cfg, nets, culls);
        let mut alloc = Alloc::new(ctx, &table, cfg, n, ("train.", ""));
        let buffers = LevelBuffers::new(&mut alloc)?;
        let target = alloc.one("target")?;
        let mut pair = |fg: &str, bg: &str| -> Result<Vec<[Buffer; 2]>, GpuError> {
            Ok(alloc
                .take(fg)?
                .into_iter()
                .zip(alloc.take(bg)?)
                .map(|(f, b)| [f, b])
                .collect())
        };
        let d_raw = pair("d_fg", "d_bg")?;
        let acts = pair("acts_fg", "acts_bg")?;
        let grec = pair("grec_fg", "grec_bg")?;
        let records = d_raw
            .into_iter()
            .zip(acts)
            .zip(grec)
            .zip(alloc.take("sq_err")?)
            .map(|(((d_raw, acts), grec), sq_err)| LevelRecords {
                d_raw,
                acts,
                grec,
                sq_err,
            })
            .collect();
        debug_assert!(alloc.untaken().is_empty(), "{:?}", alloc.untaken());
        Ok(Self {
            buffers,
            target,
            records,
            rec: record_sizes(cfg, nets),
        })
    }
}
