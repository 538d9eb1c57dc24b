//! One gradient pass: the batch cut into chunks, each recorded as one submission — per level
//! the forward list (activations stored), then its mirror into the gradient arena.

use super::chunk::{ChunkRange, TrainChunk, CHUNK_SECONDS};
use super::workspace::TrainWorkspace;
use super::Trainer;
use crate::gpu::{Buffer, Recorder};
use crate::nerf::backward::{
    record_level_backward, BackwardWeights, CompactedBackward, LevelGrads, VolumeRecords,
};
use crate::nerf::forward::{record_level, GridRef, LevelIo, LevelOptions, MlpParams};
use crate::nerf::level_buffers::ray_records;
use crate::nerf::{check_rays, RenderError, Setting};
use crate::rays::Rays;

impl Trainer {
    /// Checks a step of `n` rays against the chunking: a fixed chunk may not exceed it.
    pub fn check_batch(&self, n: usize) -> Result<(), RenderError> {
        if n == 0 {
            return Err(RenderError::setting(
                Setting::Rays,
                0,
                "a training batch needs at least one ray",
            ));
        }
        match self.chunk {
            TrainChunk::Fixed(c) if c > n => Err(RenderError::setting(
                Setting::TrainChunk,
                c,
                format!("larger than the step's {n} rays: use at most {n}"),
            )),
            _ => Ok(()),
        }
    }

    /// Records one gradient pass of the first rays of a batch (one chunk quantum of them) and
    /// throws it away, so that every kernel of a step but Adam's has been dispatched once: some
    /// drivers compile a kernel at its first dispatch (lavapipe: about a minute for the tiny
    /// preset's, on two cores with a cold shader cache), which a timed run keeps off its clock.
    /// Leaves no trace: the next [`Trainer::gradients`] overwrites the gradient arena and what
    /// it reports, and the automatic chunk size is kept.
    pub fn warm_up(
        &mut self,
        rays: &Rays,
        target: &[[f32; 3]],
        seed: Option<u32>,
    ) -> Result<(), RenderError> {
        let n = self.chunk_quantum().min(rays.len());
        let chunk = self.auto_rays;
        let done = self.gradients(&rays.slice(0, n), &target[..n], seed);
        self.auto_rays = chunk;
        done.map(|_| ())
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
        let n = rays.len();
        let pass = self.range_gradients(rays, target, seed, 0..n)?;
        Ok(pass.losses(n))
    }

    /// The gradient of the rays `range` of the step `rays` alone, summed from zero into the
    /// gradient arena as [`Trainer::gradients`] sums the whole step (the same chunks, the
    /// random stream keyed by the ray's index in the step, the loss the step's mean): a range
    /// of several, added up in order, is how a step is spread over devices
    /// ([`crate::nerf::data_parallel`]). `range` starts at a multiple of
    /// [`Trainer::chunk_quantum`].
    pub fn range_gradients(
        &mut self,
        rays: &Rays,
        target: &[[f32; 3]],
        seed: Option<u32>,
        range: std::ops::Range<usize>,
    ) -> Result<RangePass, RenderError> {
        assert_eq!(rays.len(), target.len(), "one target colour per ray");
        let n = rays.len();
        if n == 0 || range.is_empty() {
            return Err(RenderError::setting(
                Setting::Rays,
                0,
                "a training batch needs at least one ray",
            ));
        }
        if range.end > n {
            return Err(RenderError::setting(
                Setting::Rays,
                format!("{}..{}", range.start, range.end),
                format!("the range of rays lies outside the step's {n}"),
            ));
        }
        // Only this range's rays are checked and converted (a step spread over devices passes
        // each its own ranges of the same rays).
        let mine = rays.slice(range.start, range.end);
        check_rays(&mine)?;
        let levels = self.config.cascade_samples.len();
        let ray_in = ray_records(&mine);
        let tgt: Vec<[f32; 4]> = target[range.clone()]
            .iter()
            .map(|t| [t[0], t[1], t[2], 0.0])
            .collect();
        // The workspace holds the largest chunk a step of this size records.
        let hold = match self.chunk {
            TrainChunk::Fixed(c) => c.min(n),
            TrainChunk::Auto => self.chunk_cap().min(n),
        };
        let culls = self.grid.is_some() || self.stop.is_some();
        if self
            .ws
            .as_ref()
            .map(|w| w.buffers.n != hold || w.buffers.cull.is_some() != culls)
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
        let mut sq_err: Vec<Vec<f32>> = vec![Vec::with_capacity(range.len()); levels];
        let mut first = range.start;
        while first < range.end {
            let chunk = self.chunk_rays(n);
            let len = chunk.min(range.end - first);
            let t = std::time::Instant::now();
            let ws = self.ws.as_mut().expect("allocated above");
            let at = first - range.start;
            ws.buffers.rays.upload(&ray_in[at..at + len])?;
            ws.target.upload(&tgt[at..at + len])?;
            let part = ChunkRange {
                start: range.start,
                first,
                len,
                batch: n,
            };
            self.record_chunk(&part, seed)?;
            let ws = self.ws.as_ref().expect("allocated above");
            for (m, r) in ws.records.iter().enumerate() {
                sq_err[m].extend(r.sq_err.download::<f32>(len)?);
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
        self.last_rays = range.len();
        let counted: Option<Vec<u32>> =
            match &self.ws.as_ref().expect("allocated above").buffers.cull {
                Some(c) => Some(c.stats.download(2 * levels)?),
                None => None,
            };
        let vols = self.config.volumes().len();
        self.evaluated = (0..levels)
            .map(|m| match &counted {
                Some(st) if self.level_culls(m) => [st[2 * m] as u64, st[2 * m + 1] as u64],
                _ => {
                    let all = (self.config.samples_at(m) * range.len()) as u64;
                    [all, if vols == 2 { all } else { 0 }]
                }
            })
            .collect();
        Ok(RangePass {
            sq_err,
            evaluated: self.evaluated.clone(),
        })
    }

    /// The training forward's options at level `m` of the chunk `part`.
    fn level_options(&self, m: usize, part: &ChunkRange, seed: Option<u32>) -> LevelOptions {
        let levels = self.config.cascade_samples.len();
        LevelOptions {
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
        }
    }

    /// The weights the backward MLP reads: the fp16 arena where the cooperative-matrix
    /// backward runs (only without compaction), else the fp32 parameters.
    fn backward_weights(&self, uncompacted: bool) -> BackwardWeights<'_> {
        match self.coop_bwd.as_ref().filter(|_| uncompacted) {
            Some(c) => BackwardWeights::Coopmat {
                pipe: &c.mlp_bwd_coopmat,
                w16: &c.w16,
                nets: &c.nets,
            },
            None => BackwardWeights::Portable {
                params: &self.params,
                nets: &self.nets,
            },
        }
    }

    /// Records and submits the forward and backward passes of the rays `part` of one step
    /// (already uploaded to the workspace), adding their gradients to the arena (the first
    /// chunk overwrites it).
    fn record_chunk(&self, part: &ChunkRange, seed: Option<u32>) -> Result<(), RenderError> {
        let levels = self.config.cascade_samples.len();
        let ws = self.ws.as_ref().expect("allocated by gradients");
        let mut rec = Recorder::new(&self.ctx)?;
        // Buffers of the levels that leave samples out (a grid or early ray termination).
        let cull = ws.buffers.cull.as_ref();
        let opens_range = part.first == part.start;
        if let (Some(c), true) = (cull, opens_range) {
            rec.fill(&c.stats, 16 * levels as u64, 0, "cull stats reset");
        }
        if let (Some(c), true, None) = (&self.coop_bwd, opens_range, cull) {
            // The backward MLP's fp16 weights from the current parameters (once a range).
            rec.dispatch(
                &c.pack_f16,
                &[("params", &self.params), ("src", &c.src), ("w16", &c.w16)],
                &crate::abi::render::PackF16Push {
                    n: c.n16,
                    ..Default::default()
                },
                c.pack_f16.groups(c.n16 as usize, 1),
            )?;
        }
        let mlp = MlpParams::Portable {
            params: &self.params,
            nets: &self.nets,
            spt: self.fwd_spt,
        };
        let weights = self.backward_weights(cull.is_none());
        for m in 0..levels {
            // Forward, storing activations (the renderer's level, with records and jitter).
            let io = self.level_io(ws, m, part.len);
            let level = self.level_options(m, part, seed);
            record_level(
                &mut rec,
                &self.pipes.forward,
                &self.config,
                m,
                &io,
                &mlp,
                level,
            )?;
            // Backward: the same list reversed.
            let grads = self.level_grads(ws, m, part);
            record_level_backward(
                &mut rec,
                &self.pipes.backward,
                &self.config,
                m,
                &grads,
                &weights,
            )?;
        }
        rec.finish()?;
        Ok(())
    }

    /// What the training forward of level `m` reads and writes in `ws` for `n` rays: the
    /// level layer's buffers, the activation records, the grid.
    fn level_io<'a>(&'a self, ws: &'a TrainWorkspace, m: usize, n: usize) -> LevelIo<'a> {
        let [fg, bg] = &ws.records[m].acts;
        LevelIo {
            acts: Some([fg, bg]),
            grid: self
                .grid
                .as_ref()
                .map(|(g, bits)| GridRef::level(g, bits, m)),
            ..ws.buffers.io(m, n)
        }
    }

    /// What the backward of level `m` reads and writes in `ws` for the chunk `part`: the
    /// forward's buffers, the target, the records, the gradient arena, and the forward's
    /// lists and masks where it left samples out.
    fn level_grads<'a>(
        &'a self,
        ws: &'a TrainWorkspace,
        m: usize,
        part: &ChunkRange,
    ) -> LevelGrads<'a> {
        let levels = self.config.cascade_samples.len();
        let volume =
            |acts: &'a Buffer, d_raw: &'a Buffer, grec: &'a Buffer, rec, stride| VolumeRecords {
                acts,
                d_raw,
                grec,
                rec,
                grec_stride: stride,
            };
        let (b, r) = (&ws.buffers, &ws.records[m]);
        let (l, [fg_raw, bg_raw]) = (&b.levels[m], b.raw(m));
        let [rec_fg, rec_bg, grec_fg, grec_bg] = ws.rec;
        LevelGrads {
            n_rays: part.len,
            loss_rays: part.batch,
            accumulate: part.first > part.start,
            rays: &b.rays,
            far: &b.far,
            target: &ws.target,
            fg_z: &l.fg_z,
            bg_z: &l.bg_z,
            fg_raw,
            bg_raw,
            out: &l.out,
            sq_err: &r.sq_err,
            volumes: [
                volume(&r.acts[0], &r.d_raw[0], &r.grec[0], rec_fg, grec_fg),
                volume(&r.acts[1], &r.d_raw[1], &r.grec[1], rec_bg, grec_bg),
            ],
            nets: &self.nets,
            nets_host: &self.nets_host,
            wpart: &self.wpart,
            grads: &self.grads,
            compacted: b.cull.as_ref().filter(|_| self.level_culls(m)).map(|c| {
                let [mask_fg, mask_bg] = c.mask.as_ref().expect("the trainer's masks");
                CompactedBackward {
                    live: [&c.live[0], &c.live[1]],
                    mask: [mask_fg, mask_bg],
                    args: &c.args,
                    stats: &c.stats,
                    args_pipe: &self
                        .pipes
                        .forward
                        .cull
                        .as_ref()
                        .expect("with the cull buffers")
                        .dispatch_args,
                    stat: (2 * (levels + m)) as u32,
                }
            }),
        }
    }
}

/// What one [`Trainer::range_gradients`] pass leaves besides the gradient arena.
#[derive(Clone, Debug)]
pub struct RangePass {
    /// Per level, each ray's squared error summed over its channels (the loss's terms).
    pub sq_err: Vec<Vec<f32>>,
    /// Samples the forward evaluated, per level and volume.
    pub evaluated: Vec<[u64; 2]>,
}

impl RangePass {
    /// Every level's loss over a step of `n` rays whose squared errors are these, in order.
    pub fn losses(&self, n: usize) -> Vec<f64> {
        self.sq_err
            .iter()
            .map(|v| v.iter().map(|x| *x as f64).sum::<f64>() / (3 * n) as f64)
            .collect()
    }
}
