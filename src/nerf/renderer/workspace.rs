//! A tile's device buffers: the two workspaces the renderer streams tiles through. Their
//! buffers are the level layer's ([`LevelBuffers`], sized by its [`Table`]) plus the host
//! staging of the rays and results where the device buffers are not host-mapped.

use super::Renderer;
use crate::abi::render::{RayIn, RayOut};
use crate::gpu::{Buffer, GpuError, Memory};
use crate::model::ModelConfig;
use crate::nerf::level_buffers::{Alloc, CullLayout, Entry, Layout, LevelBuffers, Per, Table};
use crate::nerf::options::{RenderError, Setting};

/// Per-tile device buffers, allocated once for the largest tile. The renderer keeps two, so
/// that the host fills tile k + 1 and reads tile k − 1 while the GPU runs tile k.
pub(super) struct Workspace {
    pub(super) tile: usize,
    pub(super) buffers: LevelBuffers,
    /// Host-visible staging for `rays` and each level's `out` where the device buffers are not
    /// mapped.
    pub(super) rays_up: Option<Buffer>,
    pub(super) out_down: Vec<Option<Buffer>>,
    /// The tile in flight in this workspace: frame, first ray, ray count, timeline value.
    pub(super) pending: Option<(usize, usize, usize, u64)>,
}

/// The renderer's workspace table: the level layer with one raw-output buffer that every level
/// writes in turn, background buffers where the scene has a background network (`cfg`), the
/// compaction buffers where `live` (their counts host-visible), and the host staging of the
/// rays and results (allocated where the device buffers are not host-mapped).
pub(super) fn table(cfg: &ModelConfig, live: bool) -> Table {
    let staging = |name, per, bytes, memory| Entry {
        memory,
        ..Entry::new(name, per, bytes)
    };
    Table::levels(&Layout {
        raw_per_level: false,
        background: cfg.background.is_nerf(),
        cull: live.then_some(CullLayout {
            masks: false,
            stats: Memory::Readback,
        }),
    })
    .with([
        staging(
            "rays.upload",
            Per::Ray,
            std::mem::size_of::<RayIn>() as u64,
            Memory::Upload,
        ),
        staging(
            "out.readback",
            Per::LevelRay,
            std::mem::size_of::<RayOut>() as u64,
            Memory::Readback,
        ),
    ])
}

impl Renderer {
    /// Checks tiles of `tile` rays against the device's limits: the largest buffer against
    /// `maxStorageBufferRange`, the per-sample dispatches against `maxComputeWorkGroupCount`
    /// and 32-bit sample indices, the two workspaces against the device-local heap.
    pub(super) fn check_tile(&self, tile: usize, live: bool) -> Result<(), RenderError> {
        table(&self.config, live)
            .check(&self.config, self.ctx.info(), tile, 2)
            .map_err(|limit| RenderError::setting(Setting::TileRays, tile, limit.describe("tiles")))
    }

    /// Two workspaces for tiles of up to `tile` rays, with sample lists where `live`.
    pub(super) fn workspace(&mut self, tile: usize, live: bool) -> Result<(), GpuError> {
        if self.ws.len() == 2
            && self.ws[0].tile >= tile
            && (!live || self.ws[0].buffers.cull.is_some())
        {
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
        let table = table(&self.config, live);
        let suffix = format!("#{slot}");
        let mut alloc = Alloc::new(&self.ctx, &table, &self.config, tile, ("", &suffix));
        let buffers = LevelBuffers::new(&mut alloc)?;
        let rays_up = alloc
            .take_where("rays.upload", |_| !buffers.rays.is_mapped())?
            .remove(0);
        let out_down = alloc.take_where("out.readback", |m| !buffers.levels[m].out.is_mapped())?;
        debug_assert!(alloc.untaken().is_empty(), "{:?}", alloc.untaken());
        Ok(Workspace {
            tile,
            buffers,
            rays_up,
            out_down,
            pending: None,
        })
    }
}
