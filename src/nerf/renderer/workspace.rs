//! A tile's device buffers: the two workspaces the renderer streams tiles through, their sizes
//! per tile, and the check of those sizes against the device's limits and memory.

use super::Renderer;
use crate::abi::render::{RayIn, RayOut, LIVE_IDS};
use crate::gpu::{Buffer, GpuError, Memory};
use crate::nerf::options::{RenderError, Setting};

/// Bytes of each buffer of a workspace (see [`Renderer::tile_sizes`]).
pub(super) struct TileSizes {
    pub(super) rays: u64,
    pub(super) out: u64,
    pub(super) far: u64,
    /// fg_raw / bg_raw: one vec4 per sample of the last level.
    pub(super) raw: u64,
    /// fg_z, bg_z, fg_w, bg_w of each level: one float per sample.
    pub(super) per_level: Vec<u64>,
    /// live_fg / live_bg: the compacted sample lists.
    pub(super) live: u64,
    /// The MLP's indirect grid (a `VkDispatchIndirectCommand`, padded).
    pub(super) args: u64,
    /// Evaluated-sample counts: a u32 per level and volume.
    pub(super) stats: u64,
}

/// Per-tile device buffers, allocated once for the largest tile. The renderer keeps two, so
/// that the host fills tile k + 1 and reads tile k − 1 while the GPU runs tile k.
pub(super) struct Workspace {
    pub(super) tile: usize,
    pub(super) rays: Buffer,
    /// Host-visible staging for `rays` and `out` where the device buffers are not mapped.
    pub(super) rays_up: Option<Buffer>,
    pub(super) out_down: Vec<Option<Buffer>>,
    /// The tile in flight in this workspace: frame, first ray, ray count, timeline value.
    pub(super) pending: Option<(usize, usize, usize, u64)>,
    pub(super) far: Buffer,
    pub(super) dummy: Buffer,
    pub(super) fg_raw: Buffer,
    pub(super) bg_raw: Buffer,
    /// Per level: z and weights of both volumes, and the per-ray result.
    pub(super) fg_z: Vec<Buffer>,
    pub(super) bg_z: Vec<Buffer>,
    pub(super) fg_w: Vec<Buffer>,
    pub(super) bg_w: Vec<Buffer>,
    pub(super) out: Vec<Buffer>,
    /// What leaving samples out needs, allocated only for renders that do.
    pub(super) cull: Option<CullBuffers>,
}

/// The compacted sample lists of the fg and bg MLP, the MLP's indirect grid, the rays'
/// transmittance (early ray termination) and the counts of evaluated samples per level and
/// volume (host-visible).
pub(super) struct CullBuffers {
    pub(super) live: [Buffer; 2],
    pub(super) args: Buffer,
    pub(super) trans: Buffer,
    pub(super) stats: Buffer,
}

impl Renderer {
    /// The buffer sizes of a workspace for tiles of `tile` rays: what [`Self::new_workspace`]
    /// allocates and [`Self::check_tile`] checks.
    pub(super) fn tile_sizes(&self, tile: usize) -> TileSizes {
        let levels = self.config.cascade_samples.len();
        let t = tile as u64;
        let n_max = self.config.samples_at(levels - 1) as u64;
        TileSizes {
            rays: t * std::mem::size_of::<RayIn>() as u64,
            out: t * std::mem::size_of::<RayOut>() as u64,
            far: t * 4,
            raw: t * n_max * 16,
            per_level: (0..levels)
                .map(|m| t * self.config.samples_at(m) as u64 * 4)
                .collect(),
            live: (LIVE_IDS as u64 + t * n_max) * 4,
            args: 16,
            stats: 2 * levels as u64 * 4,
        }
    }

    /// Bytes of one workspace for tiles of `tile` rays (at most: staging buffers counted), and
    /// its largest buffer (name, bytes).
    pub(super) fn workspace_bytes(&self, tile: usize, live: bool) -> (u128, (&'static str, u128)) {
        let s = self.tile_sizes(tile);
        let levels = s.per_level.len() as u64;
        let total = 2 * s.rays
            + s.far
            + 2 * levels * s.out
            + 2 * s.raw
            + 4 * s.per_level.iter().sum::<u64>()
            + if live {
                2 * s.live + s.far + s.args + s.stats
            } else {
                0
            };
        (total as u128, ("fg_raw", s.raw as u128))
    }

    /// Checks tiles of `tile` rays against the device's limits: the largest buffer against
    /// `maxStorageBufferRange`, the per-sample dispatches against `maxComputeWorkGroupCount`
    /// and 32-bit sample indices, the two workspaces against the device-local heap.
    pub(super) fn check_tile(&self, tile: usize, live: bool) -> Result<(), RenderError> {
        let info = self.ctx.info();
        let levels = self.config.cascade_samples.len();
        let n_max = self.config.samples_at(levels - 1) as u128;
        let (total, (name, largest)) = self.workspace_bytes(tile, live);
        let mib = |b: u128| b as f64 / (1u64 << 20) as f64;
        let fits = |limit: u128| (limit / (n_max * 16)).max(1);
        if largest > info.max_storage_buffer_range as u128 {
            return Err(RenderError::setting(
                Setting::TileRays,
                tile,
                format!(
                    "a tile's largest buffer ({name}: {tile} rays × {n_max} samples × 16 bytes = {:.1} MiB) exceeds the device's maxStorageBufferRange ({:.1} MiB); use tiles of at most {} rays",
                    mib(largest),
                    mib(info.max_storage_buffer_range as u128),
                    fits(info.max_storage_buffer_range as u128)
                ),
            ));
        }
        let items = tile as u128 * n_max;
        let [gx, gy, _] = info.max_workgroup_count;
        let max_items = (gx.min(65_535) as u128 * gy as u128 * 64).min(i32::MAX as u128);
        if items > max_items {
            return Err(RenderError::setting(
                Setting::TileRays,
                tile,
                format!(
                    "{items} samples per dispatch exceed what the device can index ({max_items}: maxComputeWorkGroupCount {gx}x{gy} of 64, 31-bit indices); use tiles of at most {} rays",
                    max_items / n_max
                ),
            ));
        }
        let heap = info.device_local_bytes as u128;
        if heap > 0 && 2 * total > heap {
            return Err(RenderError::setting(
                Setting::TileRays,
                tile,
                format!(
                    "two tile workspaces need {:.1} MiB, more than the device's {:.1} MiB of device-local memory; use smaller tiles",
                    mib(2 * total),
                    mib(heap)
                ),
            ));
        }
        Ok(())
    }

    /// Two workspaces for tiles of up to `tile` rays, with sample lists where `live`.
    pub(super) fn workspace(&mut self, tile: usize, live: bool) -> Result<(), GpuError> {
        if self.ws.len() == 2 && self.ws[0].tile >= tile && (!live || self.ws[0].cull.is_some()) {
            return Ok(());
        }
        self.ws.clear();
        for slot in 0..2 {
            let ws = self.new_workspace(tile, slot, live)?;
            self.ws.push(ws);
        }
        Ok(())
    }

    pub(super) fn new_workspace(
        &self,
        tile: usize,
        slot: usize,
        live: bool,
    ) -> Result<Workspace, GpuError> {
        let ctx = &self.ctx;
        let sizes = self.tile_sizes(tile);
        let levels = sizes.per_level.len();
        let buf = |name: &str, bytes: u64, memory: Memory| {
            Buffer::new(ctx, &format!("{name}#{slot}"), bytes, memory)
        };
        let per_level = |name: &str| -> Result<Vec<Buffer>, GpuError> {
            (0..levels)
                .map(|m| buf(&format!("{name}[{m}]"), sizes.per_level[m], Memory::Device))
                .collect()
        };
        let (ray_bytes, out_bytes) = (sizes.rays, sizes.out);
        let rays = buf("rays", ray_bytes, Memory::Device)?;
        let rays_up = if rays.is_mapped() {
            None
        } else {
            Some(buf("rays.upload", ray_bytes, Memory::Upload)?)
        };
        let out: Vec<Buffer> = (0..levels)
            .map(|m| buf(&format!("out[{m}]"), out_bytes, Memory::Device))
            .collect::<Result<_, _>>()?;
        let out_down = out
            .iter()
            .enumerate()
            .map(|(m, o)| {
                if o.is_mapped() {
                    Ok(None)
                } else {
                    buf(&format!("out[{m}].readback"), out_bytes, Memory::Readback).map(Some)
                }
            })
            .collect::<Result<_, GpuError>>()?;
        Ok(Workspace {
            tile,
            rays,
            rays_up,
            out_down,
            pending: None,
            far: buf("far", sizes.far, Memory::Device)?,
            dummy: buf("dummy", 16, Memory::Device)?,
            fg_raw: buf("fg_raw", sizes.raw, Memory::Device)?,
            bg_raw: buf("bg_raw", sizes.raw, Memory::Device)?,
            fg_z: per_level("fg_z")?,
            bg_z: per_level("bg_z")?,
            fg_w: per_level("fg_w")?,
            bg_w: per_level("bg_w")?,
            out,
            cull: if live {
                Some(CullBuffers {
                    live: [
                        buf("live_fg", sizes.live, Memory::Device)?,
                        buf("live_bg", sizes.live, Memory::Device)?,
                    ],
                    args: buf("dispatch_args", sizes.args, Memory::Device)?,
                    trans: buf("trans", sizes.far, Memory::Device)?,
                    stats: buf("mlp_evals", sizes.stats, Memory::Readback)?,
                })
            } else {
                None
            },
        })
    }
}
