//! What a batch of rays reads and writes on the device as it goes through the cascade's levels,
//! named by the kernels' bindings: one [`LevelBuffers`] that both the renderer's tiles and the
//! trainer's chunks record [`crate::nerf::forward::record_level`] from, allocated from one
//! [`Table`] of buffers and sizes that also sizes both against the device's limits.

use crate::abi::render::RayIn;
use crate::gpu::{Buffer, Context, GpuError};
use crate::model::ModelConfig;
use crate::nerf::forward::{CullIo, LevelIo};
use crate::rays::Rays;

mod table;
pub use table::{max_samples, CullLayout, Entry, Layout, Limit, Per, Table};

/// What one level writes: depths and weights of both volumes, and the per-ray result.
pub struct Level {
    pub fg_z: Buffer,
    pub bg_z: Buffer,
    pub fg_w: Buffer,
    pub bg_w: Buffer,
    pub out: Buffer,
}

/// The buffers of a forward that leaves samples out: the compacted sample lists of the fg and
/// bg MLP, the training backward's per-sample masks of what was evaluated, the MLP's indirect
/// grid, the rays' transmittance (early ray termination) and the counts of evaluated samples.
pub struct CullBuffers {
    pub live: [Buffer; 2],
    pub mask: Option<[Buffer; 2]>,
    pub args: Buffer,
    pub trans: Buffer,
    pub stats: Buffer,
}

/// The buffers every forward of a batch of rays reads and writes, level by level.
pub struct LevelBuffers {
    /// Rays the buffers hold.
    pub n: usize,
    pub rays: Buffer,
    pub far: Buffer,
    /// Bound where level 0 has no previous level.
    pub dummy: Buffer,
    pub levels: Vec<Level>,
    /// Raw MLP outputs (fg, bg): one per level, or one that every level writes in turn.
    pub raw: Vec<[Buffer; 2]>,
    pub cull: Option<CullBuffers>,
}

/// Allocates a workspace's buffers from its [`Table`], each entry once.
pub struct Alloc<'a> {
    ctx: &'a Context,
    table: &'a Table,
    cfg: &'a ModelConfig,
    n: usize,
    /// The buffers' debug names: `{prefix}{name}[{level}]{suffix}`.
    prefix: &'a str,
    suffix: &'a str,
    taken: Vec<bool>,
}

impl<'a> Alloc<'a> {
    pub fn new(
        ctx: &'a Context,
        table: &'a Table,
        cfg: &'a ModelConfig,
        n: usize,
        (prefix, suffix): (&'a str, &'a str),
    ) -> Self {
        Alloc {
            ctx,
            table,
            cfg,
            n,
            prefix,
            suffix,
            taken: vec![false; table.entries().len()],
        }
    }

    /// The buffers of entry `name`: one per level, or one. The entry must be in the table
    /// (the tables and their users are checked together: every workspace takes each entry
    /// once, debug-asserted).
    pub fn take(&mut self, name: &str) -> Result<Vec<Buffer>, GpuError> {
        Ok(self
            .take_where(name, |_| true)?
            .into_iter()
            .flatten()
            .collect())
    }

    /// The one buffer of entry `name`.
    pub fn one(&mut self, name: &str) -> Result<Buffer, GpuError> {
        Ok(self.take(name)?.remove(0))
    }

    /// The buffers of entry `name` where `want` says so per level (staging of the buffers that
    /// are not host-mapped); the entry counts as taken either way.
    pub fn take_where(
        &mut self,
        name: &str,
        want: impl Fn(usize) -> bool,
    ) -> Result<Vec<Option<Buffer>>, GpuError> {
        let (i, e) = self
            .table
            .entry(name)
            .unwrap_or_else(|| panic!("{name} is not in the workspace table"));
        debug_assert!(!self.taken[i], "{name} allocated twice");
        self.taken[i] = true;
        let per_level = matches!(e.per, Per::LevelRay | Per::LevelSample);
        (0..e.levels(self.cfg))
            .map(|m| {
                let label = if per_level {
                    format!("{}{name}[{m}]{}", self.prefix, self.suffix)
                } else {
                    format!("{}{name}{}", self.prefix, self.suffix)
                };
                want(m)
                    .then(|| {
                        Buffer::new(
                            self.ctx,
                            &label,
                            e.buffer_bytes(self.cfg, m, self.n),
                            e.memory,
                        )
                    })
                    .transpose()
            })
            .collect()
    }

    /// Entries of the table no one took (empty where the workspace allocates all of it).
    pub fn untaken(&self) -> Vec<&'static str> {
        self.table
            .entries()
            .iter()
            .zip(&self.taken)
            .filter(|(_, t)| !**t)
            .map(|(e, _)| e.name)
            .collect()
    }
}

impl LevelBuffers {
    /// The level buffers of [`Table::levels`] from `alloc`.
    pub fn new(alloc: &mut Alloc) -> Result<Self, GpuError> {
        let n = alloc.n;
        let rays = alloc.one("rays")?;
        let far = alloc.one("far")?;
        let dummy = alloc.one("dummy")?;
        let mut fg_z = alloc.take("fg_z")?.into_iter();
        let mut bg_z = alloc.take("bg_z")?.into_iter();
        let mut fg_w = alloc.take("fg_w")?.into_iter();
        let mut bg_w = alloc.take("bg_w")?.into_iter();
        let raw = alloc
            .take("fg_raw")?
            .into_iter()
            .zip(alloc.take("bg_raw")?)
            .map(|(f, b)| [f, b])
            .collect();
        let levels = alloc
            .take("out")?
            .into_iter()
            .map(|out| {
                let next = |it: &mut std::vec::IntoIter<Buffer>| it.next().expect("one per level");
                Level {
                    fg_z: next(&mut fg_z),
                    bg_z: next(&mut bg_z),
                    fg_w: next(&mut fg_w),
                    bg_w: next(&mut bg_w),
                    out,
                }
            })
            .collect();
        let cull = match alloc.table.entry("live_fg") {
            None => None,
            Some(_) => {
                let live = [alloc.one("live_fg")?, alloc.one("live_bg")?];
                let mask = match alloc.table.entry("mask_fg") {
                    Some(_) => Some([alloc.one("mask_fg")?, alloc.one("mask_bg")?]),
                    None => None,
                };
                Some(CullBuffers {
                    live,
                    mask,
                    args: alloc.one("dispatch_args")?,
                    trans: alloc.one("trans")?,
                    stats: alloc.one("mlp_evals")?,
                })
            }
        };
        Ok(LevelBuffers {
            n,
            rays,
            far,
            dummy,
            levels,
            raw,
            cull,
        })
    }

    /// Level `m`'s raw MLP outputs (fg, bg).
    pub fn raw(&self, m: usize) -> &[Buffer; 2] {
        &self.raw[m.min(self.raw.len() - 1)]
    }

    /// What level `m` reads and writes for the first `n_rays` rays: its previous level's
    /// depths, weights and results (level 0: the placeholder), its own, and the compaction
    /// buffers where the workspace has them. No activation records, grid or lattice: the
    /// caller adds those.
    pub fn io(&self, m: usize, n_rays: usize) -> LevelIo<'_> {
        let prev = match m.checked_sub(1).map(|p| &self.levels[p]) {
            None => [&self.dummy; 5],
            Some(p) => [&p.fg_z, &p.fg_w, &p.bg_z, &p.bg_w, &p.out],
        };
        let l = &self.levels[m];
        let [fg_raw, bg_raw] = self.raw(m);
        LevelIo {
            n_rays,
            rays: &self.rays,
            far: &self.far,
            prev,
            fg_z: &l.fg_z,
            bg_z: &l.bg_z,
            fg_w: &l.fg_w,
            bg_w: &l.bg_w,
            fg_raw,
            bg_raw,
            out: &l.out,
            acts: None,
            grid: None,
            lattice: None,
            cull_io: self.cull.as_ref().map(|c| CullIo {
                live: [&c.live[0], &c.live[1]],
                args: &c.args,
                trans: &c.trans,
                stats: &c.stats,
                mask: c.mask.as_ref().map(|[f, b]| [f, b]),
            }),
        }
    }
}

/// The rays as the kernels read them (`RayIn`: origin and near bound, direction).
pub fn ray_records(rays: &Rays) -> Vec<RayIn> {
    (0..rays.len())
        .map(|i| {
            let (o, d) = (rays.origin[i], rays.dir[i]);
            RayIn {
                origin_near: [o[0], o[1], o[2], rays.min_depth[i]],
                dir: [d[0], d[1], d[2], 0.0],
            }
        })
        .collect()
}
