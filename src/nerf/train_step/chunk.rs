//! How many rays one submission of the trainer records (a chunk): bounded by device memory
//! and by a time per submission, rounded to the MLP tile, and the chunks of a batch.

use super::workspace::{record_sizes, table};
use super::Trainer;
use crate::nerf::backward::wgrad_chunk_samples;
use crate::nerf::{RenderError, Setting};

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

impl Trainer {
    pub(super) fn with_first_chunk(mut self) -> Self {
        let macs = self.macs_per_ray().max(1.0);
        self.auto_rays = self.round_chunk((FIRST_CHUNK_MACS / macs) as usize);
        self
    }

    /// Multiply-adds one ray costs a training step (forward, backward MLP, weight gradients).
    pub(super) fn macs_per_ray(&self) -> f64 {
        self.config.train_macs_per_ray() as f64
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
                let block = wgrad_chunk_samples(r, g, cfg.samples_at(m)) as usize;
                q = q.max(block / gcd(block, cfg.samples_at(m)));
            }
        }
        q
    }

    /// The largest chunk this device holds: its workspace within [`CHUNK_MEMORY`] (and a
    /// quarter of the device-local heap), every buffer within `maxStorageBufferRange` and the
    /// dispatches within the device's grid and 31-bit sample indices; a multiple of
    /// [`Trainer::chunk_quantum`].
    pub fn chunk_cap(&self) -> usize {
        let info = self.ctx.info();
        let budget = CHUNK_MEMORY.min(info.device_local_bytes / 4).max(1);
        let rays =
            table(&self.config, &self.nets_host, true).max_rays(&self.config, info, budget, 1);
        let q = self.chunk_quantum();
        (rays / q).max(1) * q
    }

    pub(super) fn round_chunk(&self, rays: usize) -> usize {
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
        let bad = |why: String| Err(RenderError::setting(Setting::TrainChunk, rays, why));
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
        table(&self.config, &self.nets_host, true)
            .check(&self.config, self.ctx.info(), rays, 1)
            .or_else(|limit| bad(limit.in_multiples_of(q).describe("chunks")))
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
            .map(|w| {
                table(&self.config, &self.nets_host, w.buffers.cull.is_some())
                    .bytes(&self.config, w.buffers.n)
            })
            .unwrap_or(0)
    }
}

/// The rays `first .. first + len` of a step of `batch` rays.
pub(super) struct ChunkRange {
    /// First ray of the range this chunk belongs to (its gradient is summed from zero there).
    pub(super) start: usize,
    pub(super) first: usize,
    pub(super) len: usize,
    pub(super) batch: usize,
}

pub(super) fn gcd(a: usize, b: usize) -> usize {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}
