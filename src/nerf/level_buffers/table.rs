//! The one table of a workspace's buffers: each buffer's name, how it grows with the rays (per
//! ray, per ray of each level, per sample of each level, per sample of the last level) and its
//! memory. The renderer's tile and the trainer's chunk are both allocated from it, sized by it
//! ([`Table::bytes`]) and checked by it against the device's limits ([`Table::check`],
//! [`Table::max_rays`]), as one workspace allocation serves every stage.

use crate::abi::render::{RayIn, RayOut, LIVE_IDS};
use crate::gpu::{DeviceInfo, Memory};
use crate::model::ModelConfig;

/// How a buffer of a workspace grows with its rays.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Per {
    /// One buffer: bytes per ray.
    Ray,
    /// One buffer per level: bytes per ray.
    LevelRay,
    /// One buffer per level: bytes per sample of that level.
    LevelSample,
    /// One buffer for every level: bytes per sample of the last (largest) level.
    LastSample,
    /// One buffer: bytes per level, whatever the rays.
    Level,
}

/// One buffer (or one per level) of a workspace.
#[derive(Clone, Copy, Debug)]
pub struct Entry {
    /// The name of the kernels' binding it fills (and the buffer's debug name).
    pub name: &'static str,
    pub per: Per,
    /// Bytes per unit of `per` (0: a token buffer, bound but never read).
    pub bytes: u64,
    /// Bytes on top, whatever the rays (a list's header, a fixed-size buffer).
    pub fixed: u64,
    pub memory: Memory,
}

impl Entry {
    /// A device buffer of `bytes` per unit of `per`.
    pub const fn new(name: &'static str, per: Per, bytes: u64) -> Self {
        Entry {
            name,
            per,
            bytes,
            fixed: 0,
            memory: Memory::Device,
        }
    }

    /// A device buffer of `bytes`, whatever the rays.
    pub const fn fixed(name: &'static str, bytes: u64) -> Self {
        Entry {
            fixed: bytes,
            ..Entry::new(name, Per::Ray, 0)
        }
    }

    /// Bytes of its buffer at level `m` for `n` rays (at least 16).
    pub fn buffer_bytes(&self, cfg: &ModelConfig, m: usize, n: usize) -> u64 {
        let n = n as u64;
        let last = cfg.cascade_samples.len() - 1;
        let units = match self.per {
            Per::Ray | Per::LevelRay => n,
            Per::LevelSample => n * cfg.samples_at(m) as u64,
            Per::LastSample => n * cfg.samples_at(last) as u64,
            Per::Level => cfg.cascade_samples.len() as u64,
        };
        (self.fixed + units * self.bytes).max(16)
    }

    /// The levels it has a buffer for: every level, or only the first.
    pub fn levels(&self, cfg: &ModelConfig) -> usize {
        match self.per {
            Per::LevelRay | Per::LevelSample => cfg.cascade_samples.len(),
            Per::Ray | Per::LastSample | Per::Level => 1,
        }
    }
}

/// What a workspace's level buffers hold beyond what every forward needs.
#[derive(Clone, Copy, Debug)]
pub struct Layout {
    /// Raw MLP outputs for every level (the backward reads each); else one buffer sized for
    /// the last level that every level writes in turn.
    pub raw_per_level: bool,
    /// The background's buffers at full size; else token buffers (a bounded scene: no stage
    /// evaluates or reads its background, and debug output reports none).
    pub background: bool,
    /// The buffers of a forward that leaves samples out.
    pub cull: Option<CullLayout>,
}

/// The buffers of a forward that leaves samples out (see [`super::CullBuffers`]).
#[derive(Clone, Copy, Debug)]
pub struct CullLayout {
    /// The per-sample masks of what was evaluated (the training backward reads them).
    pub masks: bool,
    /// Where the evaluated-sample counts live (host-visible where the host reads them after
    /// every tile).
    pub stats: Memory,
}

/// A workspace's buffers, in allocation order.
#[derive(Clone, Debug)]
pub struct Table {
    entries: Vec<Entry>,
}

/// Why a workspace of some rays does not fit the device, and the most rays that would.
#[derive(Clone, Debug, PartialEq)]
pub enum Limit {
    /// Its largest buffer exceeds `maxStorageBufferRange`.
    Range {
        name: &'static str,
        bytes: u64,
        limit: u64,
        rays: usize,
    },
    /// Its per-sample dispatches index more samples than the device's grid and 31-bit indices.
    Samples {
        items: u64,
        max_items: u64,
        grid: [u32; 2],
        rays: usize,
    },
    /// Its `copies` workspaces exceed the device-local heap.
    Memory { bytes: u64, heap: u64, copies: u64 },
}

impl Limit {
    /// The limit with its advised rays rounded down to a multiple of `quantum` (at least one).
    pub fn in_multiples_of(mut self, quantum: usize) -> Self {
        let q = quantum.max(1);
        if let Limit::Range { rays, .. } | Limit::Samples { rays, .. } = &mut self {
            *rays = (*rays / q).max(1) * q;
        }
        self
    }

    /// The limit in words, advising `unit`s (tiles, chunks) of the size that fits.
    pub fn describe(&self, unit: &str) -> String {
        let mib = |b: u64| b as f64 / (1u64 << 20) as f64;
        match self {
            Limit::Range {
                name,
                bytes,
                limit,
                rays,
            } => format!(
                "its largest buffer ({name}: {:.1} MiB) exceeds the device's maxStorageBufferRange ({:.1} MiB); use {unit} of at most {rays} rays",
                mib(*bytes),
                mib(*limit)
            ),
            Limit::Samples {
                items,
                max_items,
                grid: [gx, gy],
                rays,
            } => format!(
                "{items} samples per dispatch exceed what the device can index ({max_items}: maxComputeWorkGroupCount {gx}x{gy} of 64, 31-bit indices); use {unit} of at most {rays} rays"
            ),
            Limit::Memory {
                bytes,
                heap,
                copies,
            } => format!(
                "{copies} workspace(s) of its buffers need {:.1} MiB, more than the device's {:.1} MiB of device-local memory; use smaller {unit}",
                mib(*bytes),
                mib(*heap)
            ),
        }
    }
}

impl Table {
    /// What every forward reads and writes: the rays, their far bounds, a placeholder for
    /// level 0's previous level, each level's depths, weights and results, the raw MLP outputs,
    /// and (with `layout.cull`) the compaction buffers.
    pub fn levels(layout: &Layout) -> Self {
        let bg = u64::from(layout.background);
        let raw = if layout.raw_per_level {
            Per::LevelSample
        } else {
            Per::LastSample
        };
        let mut entries = vec![
            Entry::new("rays", Per::Ray, std::mem::size_of::<RayIn>() as u64),
            Entry::new("far", Per::Ray, 4),
            Entry::fixed("dummy", 16),
            Entry::new("fg_z", Per::LevelSample, 4),
            Entry::new("bg_z", Per::LevelSample, 4 * bg),
            Entry::new("fg_w", Per::LevelSample, 4),
            Entry::new("bg_w", Per::LevelSample, 4 * bg),
            Entry::new("fg_raw", raw, 16),
            Entry::new("bg_raw", raw, 16 * bg),
            Entry::new("out", Per::LevelRay, std::mem::size_of::<RayOut>() as u64),
        ];
        if let Some(c) = layout.cull {
            let list = |name| Entry {
                fixed: LIVE_IDS as u64 * 4,
                ..Entry::new(name, Per::LastSample, 4)
            };
            entries.extend([
                list("live_fg"),
                Entry {
                    bytes: 4 * bg,
                    fixed: LIVE_IDS as u64 * 4 * bg,
                    ..list("live_bg")
                },
            ]);
            if c.masks {
                entries.extend([
                    Entry::new("mask_fg", Per::LastSample, 4),
                    Entry::new("mask_bg", Per::LastSample, 4 * bg),
                ]);
            }
            entries.extend([
                Entry::fixed("dispatch_args", 16),
                Entry::new("trans", Per::Ray, 4),
                // A u32 per level and volume, forward and backward.
                Entry {
                    memory: c.stats,
                    ..Entry::new("mlp_evals", Per::Level, 16)
                },
            ]);
        }
        Table { entries }
    }

    /// The table with `more` buffers after its own.
    pub fn with(mut self, more: impl IntoIterator<Item = Entry>) -> Self {
        self.entries.extend(more);
        self
    }

    pub fn entries(&self) -> &[Entry] {
        &self.entries
    }

    /// The entry called `name`.
    pub fn entry(&self, name: &str) -> Option<(usize, &Entry)> {
        self.entries
            .iter()
            .enumerate()
            .find(|(_, e)| e.name == name)
    }

    /// Bytes of every buffer of a workspace for `n` rays (host staging counted, whether or
    /// not the device's buffers need it).
    pub fn bytes(&self, cfg: &ModelConfig, n: usize) -> u64 {
        self.entries
            .iter()
            .flat_map(|e| (0..e.levels(cfg)).map(move |m| e.buffer_bytes(cfg, m, n)))
            .sum()
    }

    /// The largest single buffer for `n` rays: its name and bytes.
    pub fn largest(&self, cfg: &ModelConfig, n: usize) -> (&'static str, u64) {
        self.entries
            .iter()
            .flat_map(|e| (0..e.levels(cfg)).map(move |m| (e.name, e.buffer_bytes(cfg, m, n))))
            .fold(("", 0), |a, b| if b.1 > a.1 { b } else { a })
    }

    /// Checks `copies` workspaces of `n` rays against the device: the largest buffer against
    /// `maxStorageBufferRange`, the per-sample dispatches against `maxComputeWorkGroupCount`
    /// and 31-bit sample indices, the workspaces against the device-local heap (where the
    /// device reports one).
    pub fn check(
        &self,
        cfg: &ModelConfig,
        info: &DeviceInfo,
        n: usize,
        copies: u64,
    ) -> Result<(), Limit> {
        let (name, bytes) = self.largest(cfg, n);
        if bytes > info.max_storage_buffer_range {
            return Err(Limit::Range {
                name,
                bytes,
                limit: info.max_storage_buffer_range,
                rays: self.most(n, |k| {
                    self.largest(cfg, k).1 <= info.max_storage_buffer_range
                }),
            });
        }
        let n_max = cfg.samples_at(cfg.cascade_samples.len() - 1) as u64;
        let max_items = max_samples(info);
        let items = n as u64 * n_max;
        if items > max_items {
            let [gx, gy, _] = info.max_workgroup_count;
            return Err(Limit::Samples {
                items,
                max_items,
                grid: [gx, gy],
                rays: (max_items / n_max).max(1) as usize,
            });
        }
        let heap = info.device_local_bytes;
        let bytes = copies * self.bytes(cfg, n);
        if heap > 0 && bytes > heap {
            return Err(Limit::Memory {
                bytes,
                heap,
                copies,
            });
        }
        Ok(())
    }

    /// The most rays (at least 1) whose `copies` workspaces pass [`Table::check`] and take at
    /// most `budget` bytes.
    pub fn max_rays(
        &self,
        cfg: &ModelConfig,
        info: &DeviceInfo,
        budget: u64,
        copies: u64,
    ) -> usize {
        self.most(i32::MAX as usize, |n| {
            copies * self.bytes(cfg, n) <= budget && self.check(cfg, info, n, copies).is_ok()
        })
    }

    /// The largest n ≤ `hi` with `fits(n)` (monotone: true up to some n), at least 1.
    fn most(&self, hi: usize, fits: impl Fn(usize) -> bool) -> usize {
        let (mut lo, mut hi) = (1usize, hi.max(1));
        if fits(hi) {
            return hi;
        }
        // fits(lo) or lo = 1; !fits(hi).
        while hi - lo > 1 {
            let mid = lo + (hi - lo) / 2;
            if fits(mid) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    }
}

/// Samples one per-sample dispatch can index: a grid of 64-wide groups within
/// `maxComputeWorkGroupCount` (x at most 65,535), and 31-bit indices.
pub fn max_samples(info: &DeviceInfo) -> u64 {
    let [gx, gy, _] = info.max_workgroup_count;
    (gx.min(65_535) as u64 * gy as u64 * 64).min(i32::MAX as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn device(range: u64, heap: u64) -> DeviceInfo {
        DeviceInfo {
            max_storage_buffer_range: range,
            device_local_bytes: heap,
            max_workgroup_count: [65_535, 65_535, 65_535],
            ..Default::default()
        }
    }

    fn layouts() -> Vec<Layout> {
        let cull = Some(CullLayout {
            masks: true,
            stats: Memory::Device,
        });
        vec![
            Layout {
                raw_per_level: false,
                background: true,
                cull: None,
            },
            Layout {
                raw_per_level: true,
                background: false,
                cull,
            },
        ]
    }

    /// The most rays a budget and the device's limits allow pass the check, one more does
    /// not; each refusal advises a size that passes that limit.
    #[test]
    fn the_most_rays_fit_and_one_more_does_not() {
        let cfg = ModelConfig::tiny();
        for layout in layouts() {
            let t = Table::levels(&layout);
            for (range, heap, budget) in [
                (1u64 << 20, 1u64 << 34, 1u64 << 30),
                (1 << 30, 1 << 34, 1 << 22),
                (1 << 30, 1 << 24, 1 << 40),
            ] {
                let info = device(range, heap);
                let n = t.max_rays(&cfg, &info, budget, 2);
                assert!(t.check(&cfg, &info, n, 2).is_ok());
                assert!(2 * t.bytes(&cfg, n) <= budget);
                let over =
                    t.check(&cfg, &info, n + 1, 2).is_err() || 2 * t.bytes(&cfg, n + 1) > budget;
                assert!(over, "{n} + 1 rays fit too ({range}, {heap}, {budget})");
                match t.check(&cfg, &info, 4 * n, 2) {
                    Err(Limit::Range { rays, .. }) => {
                        assert!(t.largest(&cfg, rays).1 <= range);
                        assert!(t.largest(&cfg, rays + 1).1 > range);
                    }
                    Err(Limit::Memory { bytes, heap: h, .. }) => assert!(bytes > h),
                    Err(Limit::Samples {
                        items, max_items, ..
                    }) => assert!(items > max_items),
                    Ok(()) => assert!(2 * t.bytes(&cfg, 4 * n) > budget),
                }
            }
        }
    }

    /// The table's bytes are its buffers' (each entry once per level where per level), and a
    /// token entry still takes its 16 bytes.
    #[test]
    fn bytes_add_up_the_buffers() {
        let cfg = ModelConfig::tiny();
        let levels = cfg.cascade_samples.len();
        let t = Table::levels(&layouts()[1]);
        let n = 1000;
        let by_hand: u64 = t
            .entries()
            .iter()
            .map(|e| match e.per {
                Per::LevelRay | Per::LevelSample => {
                    (0..levels).map(|m| e.buffer_bytes(&cfg, m, n)).sum()
                }
                _ => e.buffer_bytes(&cfg, 0, n),
            })
            .sum();
        assert_eq!(t.bytes(&cfg, n), by_hand);
        let (_, bg_z) = t.entry("bg_z").expect("bg_z");
        assert_eq!(bg_z.buffer_bytes(&cfg, 0, n), 16);
        let (_, fg_z) = t.entry("fg_z").expect("fg_z");
        assert_eq!(
            fg_z.buffer_bytes(&cfg, levels - 1, n),
            4 * (n * cfg.samples_at(levels - 1)) as u64
        );
    }

    #[test]
    fn advice_rounds_to_the_quantum() {
        let l = Limit::Range {
            name: "acts_fg",
            bytes: 10,
            limit: 5,
            rays: 1000,
        };
        let Limit::Range { rays, .. } = l.clone().in_multiples_of(48) else {
            unreachable!()
        };
        assert_eq!(rays, 960);
        let Limit::Range { rays, .. } = l.in_multiples_of(4096) else {
            unreachable!()
        };
        assert_eq!(rays, 4096);
        assert!(Limit::Memory {
            bytes: 3 << 20,
            heap: 1 << 20,
            copies: 2
        }
        .describe("tiles")
        .contains("use smaller tiles"));
    }
}
