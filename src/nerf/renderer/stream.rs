//! Streaming tiles through the GPU: two workspaces in turn (the host fills tile k + 1 and reads
//! tile k − 1 while the GPU runs tile k, frame boundaries included; the workspaces are
//! [`super::workspace`]'s), and the upload, dispatch list and read-back of one tile.

use super::Renderer;
use crate::abi::render::{RayIn, RayOut};
use crate::gpu::{Buffer, GpuError, Recorder};
use crate::model::Volume;
use crate::nerf::forward::{record_level, CullPipes, GridRef, LevelIo, LevelOptions};
use crate::nerf::level_buffers::ray_records;
use crate::nerf::options::{
    check_empty, check_lattice, check_rays, RenderError, RenderOptions, Setting,
};
use crate::output::{LevelOutput, RenderOutput};
use crate::rays::Rays;

impl Renderer {
    /// Index of the first cascade level a render with `opts` returns.
    fn first_returned(&self, opts: &RenderOptions) -> usize {
        if opts.all_levels {
            0
        } else {
            self.config.cascade_samples.len() - 1
        }
    }

    /// Renders `rays` through every cascade level (numeric mode as given to [`Renderer::new`]).
    /// Like [`Renderer::render`] without [`check_rays`]: rays outside the official domain are
    /// rendered with whatever the numeric mode gives (for the extreme-case tests).
    pub fn render_unchecked(
        &mut self,
        rays: &Rays,
        opts: &RenderOptions,
    ) -> Result<RenderOutput, RenderError> {
        self.render_impl(rays, opts, &|_, _| {})
    }

    pub fn render(
        &mut self,
        rays: &Rays,
        opts: &RenderOptions,
    ) -> Result<RenderOutput, RenderError> {
        check_rays(rays)?;
        self.render_impl(rays, opts, &|_, _| {})
    }

    /// [`Renderer::render`] with `progress(rays_done, rays_total)` after every tile.
    pub fn render_with_progress(
        &mut self,
        rays: &Rays,
        opts: &RenderOptions,
        progress: &dyn Fn(usize, usize),
    ) -> Result<RenderOutput, RenderError> {
        check_rays(rays)?;
        self.render_impl(rays, opts, progress)
    }

    fn render_impl(
        &mut self,
        rays: &Rays,
        opts: &RenderOptions,
        progress: &dyn Fn(usize, usize),
    ) -> Result<RenderOutput, RenderError> {
        let tile = opts.tile_rays.max(1).min(rays.len().max(1));
        let mut result = None;
        self.render_stream(
            std::iter::once(Ok(rays)),
            tile,
            opts,
            &|_, done, total| progress(done, total),
            &mut |_, out| {
                result = Some(out);
                Ok(())
            },
        )?;
        Ok(result.expect("one frame rendered"))
    }

    /// Renders a sequence of frames with one tile pipeline across them: the host fills tile
    /// k + 1 and reads tile k − 1 while the GPU runs tile k, frame boundaries included, so the
    /// GPU is not left idle between frames. `sink(frame, output)` receives each frame, in order,
    /// as soon as its last tile is read back; `progress(frame, rays_done, rays_total)` follows
    /// every tile. Rays are not checked here (see [`check_rays`]); a frame that fails to come
    /// (`Err` from `frames`) stops the stream with that error.
    pub fn render_frames(
        &mut self,
        frames: impl Iterator<Item = Result<Rays, RenderError>>,
        opts: &RenderOptions,
        progress: &dyn Fn(usize, usize, usize),
        sink: &mut dyn FnMut(usize, RenderOutput) -> Result<(), RenderError>,
    ) -> Result<(), RenderError> {
        self.render_stream(frames, opts.tile_rays.max(1), opts, progress, sink)
    }

    fn render_stream<R: std::borrow::Borrow<Rays>>(
        &mut self,
        frames: impl Iterator<Item = Result<R, RenderError>>,
        tile: usize,
        opts: &RenderOptions,
        progress: &dyn Fn(usize, usize, usize),
        sink: &mut dyn FnMut(usize, RenderOutput) -> Result<(), RenderError>,
    ) -> Result<(), RenderError> {
        if opts.numeric != self.numeric {
            return Err(RenderError::Numerics {
                built: self.numeric.name(),
                asked: opts.numeric.name(),
            });
        }
        check_empty(opts)?;
        check_lattice(opts)?;
        if opts.empty_below > 0.0 {
            self.occupancy(opts.empty_grid, opts.empty_thresholds())?;
        }
        if opts.coarse_lattice {
            self.density_lattices(opts.empty_grid)?;
        }
        if opts.adaptive > 0.0 && self.config.cascade_samples.len() < 2 {
            return Err(RenderError::setting(
                Setting::AdaptiveSamples,
                opts.adaptive,
                "this model has a single cascade level, so there are no importance samples to count per ray",
            ));
        }
        if opts.tile_rays == 0 {
            return Err(RenderError::setting(
                Setting::TileRays,
                0,
                "a tile needs at least one ray",
            ));
        }
        let live = leaves_out(opts, self.config.cascade_samples.len());
        if live && self.pipes.cull.is_none() {
            self.pipes.cull = Some(CullPipes::new(&self.ctx, self.numeric)?);
        }
        let mut tile = tile;
        self.check_tile(tile, live)?;
        if let Err(e) = self.workspace(tile, live) {
            // Out of memory before the first tile: halve the tile once and say so.
            if !e.is_out_of_memory() || tile < 2 {
                return Err(e.into());
            }
            self.ws.clear();
            log::warn!(
                "out of device memory for tiles of {tile} rays ({e}); retrying with {} (the tile_rays option sets it)",
                tile / 2
            );
            tile /= 2;
            self.workspace(tile, live)?;
        }
        let samples: Vec<usize> = (0..self.config.cascade_samples.len())
            .map(|m| self.config.samples_at(m))
            .collect();
        let first = self.first_returned(opts);
        let empty = |n: usize| RenderOutput {
            mlp_evals: vec![[0; 2]; samples.len()],
            levels: samples[first..]
                .iter()
                .map(|&n_samples| LevelOutput {
                    n_rays: n,
                    n_samples,
                    ..Default::default()
                })
                .collect(),
        };
        // Frames whose tiles are in flight or being read back, oldest first.
        let mut open: std::collections::VecDeque<(usize, RenderOutput)> = Default::default();
        let finish_ready =
            |open: &mut std::collections::VecDeque<(usize, RenderOutput)>,
             sink: &mut dyn FnMut(usize, RenderOutput) -> Result<(), RenderError>|
             -> Result<(), RenderError> {
                while let Some((_, out)) = open.front() {
                    if out.levels[0].rgb.len() < out.levels[0].n_rays {
                        break;
                    }
                    let (f, out) = open.pop_front().expect("front exists");
                    sink(f, out)?;
                }
                Ok(())
            };
        // Two workspaces in turn: before tile t is submitted into slot t % 2, tile t − 2 is
        // collected from it; tile t − 1 keeps the GPU busy meanwhile.
        let mut t = 0usize;
        let result = (|| -> Result<(), RenderError> {
            for (f, rays) in frames.enumerate() {
                let rays = rays?;
                let rays: &Rays = rays.borrow();
                open.push_back((f, empty(rays.len())));
                let mut start = 0;
                while start < rays.len() {
                    let end = (start + tile).min(rays.len());
                    let slot = t % 2;
                    self.collect_into(slot, opts, &mut open, progress)?;
                    finish_ready(&mut open, sink)?;
                    self.submit_tile(slot, &rays.slice(start, end), (f, start), opts)?;
                    start = end;
                    t += 1;
                }
            }
            for slot in [t % 2, (t + 1) % 2] {
                self.collect_into(slot, opts, &mut open, progress)?;
                finish_ready(&mut open, sink)?;
            }
            Ok(())
        })();
        if result.is_err() {
            // Leave no tile pending for the next render.
            let _ = self.ctx.wait_idle();
            for ws in &mut self.ws {
                ws.pending = None;
            }
        }
        result
    }

    /// Collects the tile pending in `slot` into its frame's output (the oldest open frame
    /// whose rays it continues).
    fn collect_into(
        &mut self,
        slot: usize,
        opts: &RenderOptions,
        open: &mut std::collections::VecDeque<(usize, RenderOutput)>,
        progress: &dyn Fn(usize, usize, usize),
    ) -> Result<(), RenderError> {
        let Some((frame, _, _, _)) = self.ws[slot].pending else {
            return Ok(());
        };
        let (_, out) = open
            .iter_mut()
            .find(|(f, _)| *f == frame)
            .expect("the tile's frame is open");
        if let Some(done) = self.collect(slot, opts, out)? {
            progress(frame, done, out.levels[0].n_rays);
        }
        Ok(())
    }

    /// Uploads one tile into workspace `slot` and submits its dispatches without waiting.
    fn submit_tile(
        &mut self,
        slot: usize,
        rays: &Rays,
        (frame, first): (usize, usize),
        opts: &RenderOptions,
    ) -> Result<(), RenderError> {
        let n = rays.len();
        let cfg = self.config.clone();
        let levels = cfg.cascade_samples.len();
        let ray_in = ray_records(rays);
        let ws = &mut self.ws[slot];
        debug_assert!(
            ws.pending.is_none(),
            "workspace reused before it was collected"
        );
        match ws.rays_up.as_mut() {
            Some(up) => up.upload(&ray_in)?,
            None => ws.buffers.rays.upload(&ray_in)?,
        }
        let ws = &self.ws[slot];
        let b = &ws.buffers;
        let p = &self.pipes;
        let mut rec = Recorder::new(&self.ctx)?;
        if let Some(up) = &ws.rays_up {
            rec.copy(
                up,
                &b.rays,
                (n * std::mem::size_of::<RayIn>()) as u64,
                "upload",
            );
        }
        if let Some(c) = &b.cull {
            rec.fill(&c.stats, c.stats.size(), 0, "stats reset");
        }
        let mlp = self.mlp_params();
        // Set above (`occupancy`) wherever empty_below > 0.
        let grid = (opts.empty_below > 0.0)
            .then_some(self.occupancy.as_ref())
            .flatten();
        for m in 0..levels {
            rec.stage(&format!("L{m}"));
            let io = LevelIo {
                grid: grid.map(|(g, bits)| GridRef::level(g, bits, m)),
                // Set above (`density_lattices`) wherever coarse_lattice is.
                lattice: match &self.lattices {
                    Some((l, buf)) if opts.lattice_at(m, levels) => {
                        Some(crate::nerf::forward::LatticeRef {
                            sigma: buf,
                            res: l[m].res,
                            first: (m * l[m].sigma.len()) as u32,
                        })
                    }
                    _ => None,
                },
                ..b.io(m, n)
            };
            let level = level_options(opts, m, levels);
            record_level(&mut rec, p, &cfg, m, &io, &mlp, level)?;
        }
        rec.stage("");
        let first_out = self.first_returned(opts);
        for (m, down) in ws.out_down.iter().enumerate().skip(first_out) {
            if let Some(down) = down {
                let bytes = (n * std::mem::size_of::<RayOut>()) as u64;
                rec.copy(&b.levels[m].out, down, bytes, "download");
            }
        }
        let value = rec.submit()?;
        self.ws[slot].pending = Some((frame, first, n, value));
        Ok(())
    }

    /// Waits for the tile pending in workspace `slot` (if any) and appends its results to
    /// `out`; returns the number of rays complete after it.
    fn collect(
        &mut self,
        slot: usize,
        opts: &RenderOptions,
        out: &mut RenderOutput,
    ) -> Result<Option<usize>, RenderError> {
        let Some((_, first, n, value)) = self.ws[slot].pending.take() else {
            return Ok(None);
        };
        self.ctx.wait(value)?;
        let first_out = self.first_returned(opts);
        let cfg = &self.config;
        let ws = &self.ws[slot];
        let levels = cfg.cascade_samples.len();
        let counted: Option<Vec<u32>> = match &ws.buffers.cull {
            Some(c) => Some(c.stats.download(2 * levels)?),
            None => None,
        };
        for m in 0..levels {
            let lo = &mut out.mlp_evals[m];
            let level = level_options(opts, m, levels);
            for (v, volume) in [Volume::Fg, Volume::Bg].into_iter().enumerate() {
                if volume == Volume::Bg && !opts.background_pass(cfg) {
                    continue;
                }
                let lattice = opts.lattice_at(m, levels) && volume == Volume::Fg;
                lo[v] += match &counted {
                    _ if lattice => 0,
                    Some(c) if level.culls(volume, opts.empty_below > 0.0) => c[2 * m + v] as u64,
                    _ => (n * cfg.samples_at(m)) as u64,
                };
            }
        }
        for m in first_out..cfg.cascade_samples.len() {
            let res: Vec<RayOut> = match &ws.out_down[m] {
                Some(down) => down.download(n)?,
                None => ws.buffers.levels[m].out.download(n)?,
            };
            let lo = &mut out.levels[m - first_out];
            for r in &res {
                let v = |a: &[f32; 4]| [a[0] as f64, a[1] as f64, a[2] as f64];
                lo.rgb.push(v(&r.rgb_lambda));
                lo.bg_lambda.push(r.rgb_lambda[3] as f64);
                lo.fg_rgb.push(v(&r.fg_rgb_depth));
                lo.fg_depth.push(r.fg_rgb_depth[3] as f64);
                lo.bg_rgb.push(v(&r.bg_rgb_depth));
                lo.bg_depth.push(r.bg_rgb_depth[3] as f64);
                lo.fg_weights_sum.push(r.far_sums[1] as f64);
            }
            if opts.debug {
                let n_s = cfg.samples_at(m);
                let rows = |b: &Buffer| -> Result<Vec<Vec<f64>>, GpuError> {
                    let v: Vec<f32> = b.download(n * n_s)?;
                    Ok(v.chunks(n_s)
                        .map(|c| c.iter().map(|x| *x as f64).collect())
                        .collect())
                };
                lo.fg_z_max.extend(res.iter().map(|r| r.far_sums[0] as f64));
                let l = &ws.buffers.levels[m];
                lo.fg_z_vals.extend(rows(&l.fg_z)?);
                lo.fg_weights.extend(rows(&l.fg_w)?);
                if opts.background_pass(cfg) {
                    lo.bg_z_vals.extend(rows(&l.bg_z)?);
                    lo.bg_weights.extend(rows(&l.bg_w)?);
                } else {
                    // No background pass wrote them: no background samples.
                    let zeros = vec![vec![0.0; n_s]; n];
                    lo.bg_z_vals.extend(zeros.iter().cloned());
                    lo.bg_weights.extend(zeros);
                }
            }
        }
        Ok(Some(first + n))
    }
}

/// Whether a render with `opts` of a model with `levels` cascade levels leaves samples out (and
/// so needs the compaction stages): its last level culls (the approximations act there, the
/// occupancy grid on every level).
fn leaves_out(opts: &RenderOptions, levels: usize) -> bool {
    level_options(opts, levels - 1, levels).culls(Volume::Bg, opts.empty_below > 0.0)
}

/// What level `m` of `levels` does under `opts`: the approximations act on the last level only
/// (earlier levels' weights place its samples), the occupancy grid on every level.
fn level_options(opts: &RenderOptions, m: usize, levels: usize) -> LevelOptions {
    let last = m + 1 == levels;
    LevelOptions {
        perturb_seed: None,
        ray_base: 0,
        background: opts.background,
        write_weights: opts.debug || !last,
        colour: opts.all_levels || last,
        spent_below: if last { opts.spent_below } else { 0.0 },
        stop_below: if last { opts.stop_below } else { 0.0 },
        segment: opts.segment,
        adaptive: if last && m > 0 { opts.adaptive } else { 0.0 },
    }
}
