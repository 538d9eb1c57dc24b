//! GPU gradients and optimisation. One iteration, per level m: the forward list of the renderer
//! ([`record_level`], with `mlp_fwd_train_*` storing every activation), then its mirror
//! ([`record_level_backward`]) into the gradient arena; finally one Adam step over the arena
//! ([`super::adam`]). This module holds the workspaces and the parameter arenas.

use crate::abi::render::{NetDesc, RayIn, RayOut};
use crate::gpu::{Buffer, Context, GpuError, Memory, Pipeline, Recorder};
use crate::kernels::k;
use crate::model::{Model, ModelConfig, NumericMode, Volume};
pub use crate::nerf::adam::AdamConfig;
use crate::nerf::adam::{record_adam, AdamArena};
use crate::nerf::backward::{
    record_level_backward, wgrad_kernel, BackwardPipes, BackwardWeights, LevelGrads, VolumeRecords,
    BWD_MLP_ACC, BWD_MLP_SPT, WGRAD_COLUMNS_PER_LANE, WGRAD_MAX_CHUNKS, WGRAD_OUTPUTS,
};
use crate::nerf::forward::{record_level, ForwardPipes, LevelIo, LevelOptions, MlpParams};
use crate::nerf::params::{net_index, pack, unpack};
use crate::nerf::train_layout::{grec_size, rec_size};
use crate::nerf::{check_rays, MlpChoice, MlpTile, RenderError};
use crate::reference::rays::Rays;

struct Pipes {
    forward: ForwardPipes,
    backward: BackwardPipes,
    adam: Pipeline,
}

/// The cooperative-matrix backward MLP: its kernels and the fp16 weight arena it reads,
/// refreshed from the fp32 parameters by `pack_f16` at the start of every gradient pass.
struct CoopBackward {
    pack: Pipeline,
    mlp_bwd: Pipeline,
    w16: Buffer,
    /// fp32 arena float index of every fp16 element (`coopmat::source_map`).
    src: Buffer,
    /// Net descriptors with fp16-arena layer offsets.
    nets: Buffer,
    n16: u32,
}

/// Per-batch device buffers, allocated once per batch size.
struct TrainWorkspace {
    n: usize,
    rays_b: Buffer,
    target_b: Buffer,
    far: Buffer,
    dummy: Buffer,
    fg_z: Vec<Buffer>,
    bg_z: Vec<Buffer>,
    fg_w: Vec<Buffer>,
    bg_w: Vec<Buffer>,
    fg_raw: Vec<Buffer>,
    bg_raw: Vec<Buffer>,
    d_fg: Vec<Buffer>,
    d_bg: Vec<Buffer>,
    acts_fg: Vec<Buffer>,
    acts_bg: Vec<Buffer>,
    gr_fg: Vec<Buffer>,
    gr_bg: Vec<Buffer>,
    out: Vec<Buffer>,
    sq_err: Vec<Buffer>,
    rec_fg: u32,
    rec_bg: u32,
    grec_fg: u32,
    grec_bg: u32,
}

impl TrainWorkspace {
    fn new(ctx: &Context, cfg: &ModelConfig, nets: &[NetDesc], n: usize) -> Result<Self, GpuError> {
        let levels = cfg.cascade_samples.len();
        let f = 4u64;
        let per_level = |name: &str, per_sample: u64| -> Result<Vec<Buffer>, GpuError> {
            (0..levels)
                .map(|m| {
                    Buffer::new(
                        ctx,
                        &format!("train.{name}[{m}]"),
                        (n * cfg.samples_at(m)) as u64 * per_sample,
                        Memory::Device,
                    )
                })
                .collect()
        };
        let (nd_fg, nd_bg) = (
            &nets[net_index(0, Volume::Fg)],
            &nets[net_index(0, Volume::Bg)],
        );
        let (rec_fg, rec_bg, grec_fg, grec_bg) = (
            rec_size(nd_fg),
            rec_size(nd_bg),
            grec_size(nd_fg),
            grec_size(nd_bg),
        );
        Ok(Self {
            n,
            rays_b: Buffer::new(
                ctx,
                "train.rays",
                (n * std::mem::size_of::<RayIn>()) as u64,
                Memory::Device,
            )?,
            target_b: Buffer::new(ctx, "train.target", n as u64 * 16, Memory::Device)?,
            far: Buffer::new(ctx, "train.far", n as u64 * f, Memory::Device)?,
            dummy: Buffer::new(ctx, "train.dummy", 16, Memory::Device)?,
            fg_z: per_level("fg_z", f)?,
            bg_z: per_level("bg_z", f)?,
            fg_w: per_level("fg_w", f)?,
            bg_w: per_level("bg_w", f)?,
            fg_raw: per_level("fg_raw", 16)?,
            bg_raw: per_level("bg_raw", 16)?,
            d_fg: per_level("d_fg", 16)?,
            d_bg: per_level("d_bg", 16)?,
            acts_fg: per_level("acts_fg", rec_fg as u64 * f)?,
            acts_bg: per_level("acts_bg", rec_bg as u64 * f)?,
            gr_fg: per_level("grec_fg", grec_fg as u64 * f)?,
            gr_bg: per_level("grec_bg", grec_bg as u64 * f)?,
            out: (0..levels)
                .map(|m| {
                    Buffer::new(
                        ctx,
                        &format!("train.out[{m}]"),
                        (n * std::mem::size_of::<RayOut>()) as u64,
                        Memory::Device,
                    )
                })
                .collect::<Result<_, _>>()?,
            sq_err: (0..levels)
                .map(|m| {
                    Buffer::new(
                        ctx,
                        &format!("train.sq_err[{m}]"),
                        n as u64 * f,
                        Memory::Device,
                    )
                })
                .collect::<Result<_, _>>()?,
            rec_fg,
            rec_bg,
            grec_fg,
            grec_bg,
        })
    }
}

pub struct Trainer {
    ctx: Context,
    template: Model,
    config: ModelConfig,
    pipes: Pipes,
    /// Samples per invocation of the training forward's tile (its dispatch grid).
    fwd_spt: u32,
    coop_bwd: Option<CoopBackward>,
    nets_host: Vec<NetDesc>,
    params: Buffer,
    grads: Buffer,
    /// wgrad's per-chunk partial sums of one layer (WGRAD_MAX_CHUNKS of the largest layer).
    wpart: Buffer,
    adam_m: Buffer,
    adam_v: Buffer,
    nets: Buffer,
    arena_len: usize,
    step: u32,
    ws: Option<TrainWorkspace>,
}

impl Trainer {
    /// Official arithmetic (the oracle gradient check's mode).
    pub fn new(ctx: &Context, model: &Model) -> Result<Self, RenderError> {
        Self::with_numeric(ctx, model, NumericMode::Official)
    }

    /// A trainer whose sampling, forward and compositing backward all use `numeric`'s
    /// arithmetic (robust: correct bg pdf, robust inverted-sphere mapping, optical-depth
    /// compositing and its division-free backward).
    pub fn with_numeric(
        ctx: &Context,
        model: &Model,
        numeric: NumericMode,
    ) -> Result<Self, RenderError> {
        Self::with_options(ctx, model, numeric, MlpChoice::Auto)
    }

    /// [`Trainer::with_numeric`] with the MLP path chosen as the renderer's `--mlp`: `auto`
    /// takes the cooperative-matrix weight-gradient kernel on a GPU that lists a usable shape,
    /// `coopmat` forces it (an error where the device has no shape), `portable` never.
    pub fn with_options(
        ctx: &Context,
        model: &Model,
        numeric: NumericMode,
        mlp: MlpChoice,
    ) -> Result<Self, RenderError> {
        let (arena, nets) = pack(model)?;
        let coop_shape = crate::nerf::coopmat::resolve(ctx.info(), mlp)
            .map_err(RenderError::Option)?
            .map(|p| p.shape);
        // The backward MLP's K blocks run over a layer's padded outputs: N must be a multiple
        // of K (16x16x16, 8x8x8 are); other shapes keep the portable backward MLP.
        let coop_bwd = match coop_shape {
            Some(s) if s.n % s.k == 0 => {
                // The fp16 weights themselves come from pack_f16 before every pass.
                let (src, _, nets16) = crate::nerf::coopmat::source_map(model, s)?;
                let spec = [("CM_M", s.m), ("CM_N", s.n), ("CM_K", s.k)];
                Some(CoopBackward {
                    pack: Pipeline::new(ctx, k::PACK_F16, &[])?,
                    mlp_bwd: Pipeline::new(ctx, k::MLP_BWD_COOPMAT, &spec)?,
                    w16: Buffer::new(
                        ctx,
                        "train.params_f16",
                        2 * src.len() as u64,
                        Memory::Device,
                    )?,
                    src: Buffer::from_slice(ctx, "train.f16_source", &src)?,
                    nets: Buffer::from_slice(ctx, "train.nets_f16", &nets16)?,
                    n16: src.len() as u32,
                })
            }
            _ => None,
        };
        let wgrad_coopmat = match coop_shape {
            Some(s) => Some(Pipeline::new(
                ctx,
                k::WGRAD_COOPMAT,
                &[("CM_M", s.m), ("CM_N", s.n), ("CM_K", s.k)],
            )?),
            None => None,
        };
        let robust = u32::from(numeric == NumericMode::Robust);
        let off = [("ROBUST", robust)];
        // The renderer's default tile shape for this driver (the grid of `mlp_fwd_train_*` is
        // derived from its samples per invocation).
        let tile = MlpTile::default_for(ctx.info());
        let mlp_spec = [
            ("SPT", tile.spt),
            ("ACC_V", tile.acc),
            ("KU", tile.unroll),
            ("ROBUST", robust),
        ];
        let pipes = Pipes {
            forward: ForwardPipes {
                sample_fg: Pipeline::new(ctx, k::SAMPLE_FG, &off)?,
                sample_bg: Pipeline::new(ctx, k::SAMPLE_BG, &off)?,
                mlp_fg: Pipeline::new(ctx, k::MLP_FWD_TRAIN_FG, &mlp_spec)?,
                mlp_bg: Pipeline::new(ctx, k::MLP_FWD_TRAIN_BG, &mlp_spec)?,
                composite: Pipeline::new(ctx, k::COMPOSITE_FWD, &off)?,
                cull: None,
            },
            backward: BackwardPipes {
                composite_bwd: Pipeline::new(ctx, k::COMPOSITE_BWD, &off)?,
                mlp_bwd: Pipeline::new(
                    ctx,
                    k::MLP_BWD,
                    &[("SPT", BWD_MLP_SPT), ("ACC_V", BWD_MLP_ACC)],
                )?,
                wgrad: Pipeline::new(
                    ctx,
                    wgrad_kernel(ctx.info().subgroup_size),
                    &[("OUTS", WGRAD_OUTPUTS), ("CPL", WGRAD_COLUMNS_PER_LANE)],
                )?,
                wgrad_coopmat,
                wgrad_reduce: Pipeline::new(ctx, k::WGRAD_REDUCE, &[])?,
            },
            adam: Pipeline::new(ctx, k::ADAM, &[])?,
        };
        let zeros = vec![[0f32; 4]; arena.len()];
        let largest = nets
            .iter()
            .flat_map(|n| n.layers[..n.n_base as usize + 4].iter())
            .map(|l| l.n_out as u64 * (l.n_in as u64 + 1))
            .max()
            .unwrap_or(1);
        let wpart = Buffer::new(
            ctx,
            "train.wgrad_partials",
            4 * largest * WGRAD_MAX_CHUNKS as u64,
            Memory::Device,
        )?;
        Ok(Self {
            ctx: ctx.clone(),
            template: model.clone(),
            config: model.config.clone(),
            pipes,
            fwd_spt: tile.spt,
            coop_bwd,
            params: Buffer::from_slice(ctx, "train.params", &arena)?,
            grads: Buffer::from_slice(ctx, "train.grads", &zeros)?,
            wpart,
            adam_m: Buffer::from_slice(ctx, "train.adam_m", &zeros)?,
            adam_v: Buffer::from_slice(ctx, "train.adam_v", &zeros)?,
            nets: Buffer::from_slice(ctx, "train.nets", &nets)?,
            nets_host: nets,
            arena_len: arena.len(),
            step: 0,
            ws: None,
        })
    }

    /// Checks a batch of `n` rays against the device's limits: the largest activation record
    /// buffer against `maxStorageBufferRange`, the per-sample dispatches against 31-bit indices.
    pub fn check_batch(&self, n: usize) -> Result<(), RenderError> {
        let info = self.ctx.info();
        let levels = self.config.cascade_samples.len();
        let n_max = self.config.samples_at(levels - 1) as u128;
        let rec = self
            .nets_host
            .iter()
            .map(|d| rec_size(d).max(grec_size(d)))
            .max()
            .unwrap_or(0) as u128;
        let largest = n as u128 * n_max * rec * 4;
        let limit = info.max_storage_buffer_range as u128;
        if largest > limit {
            return Err(RenderError::Option(format!(
                "--rays {n}: the largest activation buffer ({n} rays × {n_max} samples × {rec} floats = {:.1} MiB) exceeds the device's maxStorageBufferRange ({:.1} MiB); use --rays ≤ {}",
                largest as f64 / (1u64 << 20) as f64,
                limit as f64 / (1u64 << 20) as f64,
                (limit / (n_max * rec * 4)).max(1)
            )));
        }
        if n as u128 * n_max > i32::MAX as u128 {
            return Err(RenderError::Option(format!(
                "--rays {n}: {} samples exceed 31-bit sample indices",
                n as u128 * n_max
            )));
        }
        Ok(())
    }

    /// Fills the gradient arena for one batch (rays and their target colours); returns the
    /// loss of every level (`mean((rgb − gt)²)`). `seed`: `None` = deterministic sampling (as the
    /// oracle's gradient check); `Some(s)` = the official training sampling (perturbed level-0
    /// depths, random `u` in `sample_pdf`) from the random stream `s`.
    pub fn gradients(
        &mut self,
        rays: &Rays,
        target: &[[f32; 3]],
        seed: Option<u32>,
    ) -> Result<Vec<f64>, RenderError> {
        check_rays(rays)?;
        assert_eq!(rays.len(), target.len(), "one target colour per ray");
        let n = rays.len();
        if n == 0 {
            return Err(RenderError::Option(
                "--rays 0: a training batch needs at least one ray".into(),
            ));
        }
        self.check_batch(n)?;
        let ctx = &self.ctx;
        let cfg = &self.config;
        let levels = cfg.cascade_samples.len();
        let ray_in: Vec<RayIn> = (0..n)
            .map(|i| RayIn {
                origin_near: [
                    rays.origin[i][0],
                    rays.origin[i][1],
                    rays.origin[i][2],
                    rays.min_depth[i],
                ],
                dir: [rays.dir[i][0], rays.dir[i][1], rays.dir[i][2], 0.0],
            })
            .collect();
        let tgt: Vec<[f32; 4]> = target.iter().map(|t| [t[0], t[1], t[2], 0.0]).collect();
        if self.ws.as_ref().map(|w| w.n != n).unwrap_or(true) {
            self.ws = None;
            self.ws = Some(TrainWorkspace::new(ctx, cfg, &self.nets_host, n)?);
        }
        let ws = self.ws.as_mut().expect("allocated above");
        ws.rays_b.upload(&ray_in)?;
        ws.target_b.upload(&tgt)?;
        let ws = self.ws.as_ref().expect("allocated above");
        let TrainWorkspace {
            rays_b,
            target_b,
            far,
            dummy,
            fg_z,
            bg_z,
            fg_w,
            bg_w,
            fg_raw,
            bg_raw,
            d_fg,
            d_bg,
            acts_fg,
            acts_bg,
            gr_fg,
            gr_bg,
            out,
            sq_err,
            rec_fg,
            rec_bg,
            grec_fg,
            grec_bg,
            ..
        } = ws;
        let (rec_fg, rec_bg, grec_fg, grec_bg) = (*rec_fg, *rec_bg, *grec_fg, *grec_bg);
        let p = &self.pipes;
        let mut rec = Recorder::new(ctx)?;
        if let Some(c) = &self.coop_bwd {
            // The backward MLP's fp16 weights from the current parameters.
            rec.dispatch(
                &c.pack,
                &[("params", &self.params), ("src", &c.src), ("w16", &c.w16)],
                &crate::abi::render::CountPush {
                    n: c.n16,
                    ..Default::default()
                },
                c.pack.groups(c.n16 as usize, 1),
            )?;
        }
        for m in 0..levels {
            // Forward, storing activations (the renderer's level, with records and jitter).
            let prev = if m == 0 {
                [dummy; 4]
            } else {
                [&fg_z[m - 1], &fg_w[m - 1], &bg_z[m - 1], &bg_w[m - 1]]
            };
            let io = LevelIo {
                n_rays: n,
                rays: rays_b,
                far,
                prev,
                fg_z: &fg_z[m],
                bg_z: &bg_z[m],
                fg_w: &fg_w[m],
                bg_w: &bg_w[m],
                fg_raw: &fg_raw[m],
                bg_raw: &bg_raw[m],
                out: &out[m],
                acts: Some([&acts_fg[m], &acts_bg[m]]),
                grid: None,
                cull_io: None,
            };
            let mlp = MlpParams::Portable {
                params: &self.params,
                nets: &self.nets,
                spt: self.fwd_spt,
            };
            let level = LevelOptions {
                perturb_seed: seed,
                background: true,
                write_weights: true,
                colour: true, // every level has its own loss, and the records need every layer
                spent_below: 0.0,
                stop_below: 0.0,
                segment: 1,
            };
            record_level(&mut rec, &p.forward, cfg, m, &io, &mlp, level)?;
            // Backward: the same list reversed.
            let grads_io = LevelGrads {
                n_rays: n,
                rays: rays_b,
                far,
                target: target_b,
                fg_z: &fg_z[m],
                bg_z: &bg_z[m],
                fg_raw: &fg_raw[m],
                bg_raw: &bg_raw[m],
                out: &out[m],
                sq_err: &sq_err[m],
                volumes: [
                    VolumeRecords {
                        acts: &acts_fg[m],
                        d_raw: &d_fg[m],
                        grec: &gr_fg[m],
                        rec: rec_fg,
                        grec_stride: grec_fg,
                    },
                    VolumeRecords {
                        acts: &acts_bg[m],
                        d_raw: &d_bg[m],
                        grec: &gr_bg[m],
                        rec: rec_bg,
                        grec_stride: grec_bg,
                    },
                ],
                nets: &self.nets,
                nets_host: &self.nets_host,
                wpart: &self.wpart,
                grads: &self.grads,
            };
            let weights = match &self.coop_bwd {
                Some(c) => BackwardWeights::Coopmat {
                    pipe: &c.mlp_bwd,
                    w16: &c.w16,
                    nets: &c.nets,
                },
                None => BackwardWeights::Portable {
                    params: &self.params,
                    nets: &self.nets,
                },
            };
            record_level_backward(&mut rec, &p.backward, cfg, m, &grads_io, &weights)?;
        }
        rec.finish()?;
        let mut losses = Vec::new();
        for e in sq_err {
            let v: Vec<f32> = e.download(n)?;
            losses.push(v.iter().map(|x| *x as f64).sum::<f64>() / (3 * n) as f64);
        }
        Ok(losses)
    }

    /// The cooperative-matrix backward's fp16 weight arena as of the last gradient pass (raw
    /// fp16 bits, [`crate::nerf::coopmat::pack`]'s layout); None on the portable path.
    pub fn coopmat_weights(&self) -> Result<Option<Vec<u16>>, GpuError> {
        match &self.coop_bwd {
            Some(c) => Ok(Some(c.w16.download(c.n16 as usize)?)),
            None => Ok(None),
        }
    }

    /// The backward kernels in use, in words (for benches and logs).
    pub fn backward_path(&self) -> &'static str {
        match (
            self.coop_bwd.is_some(),
            self.pipes.backward.wgrad_coopmat.is_some(),
        ) {
            (true, true) => {
                "cooperative matrix fp16 (fp32 sums): backward MLP and weight gradients"
            }
            (false, true) => "cooperative matrix fp16 (fp32 sums): weight gradients",
            _ => "portable fp32",
        }
    }

    /// The gradients of the last [`Trainer::gradients`] call, as a model-shaped set of tensors.
    pub fn gradient_tensors(&self) -> Result<Model, GpuError> {
        Ok(unpack(
            &self.template,
            &self.grads.download::<[f32; 4]>(self.arena_len)?,
            &self.nets_host,
        ))
    }

    /// The current parameters.
    pub fn model(&self) -> Result<Model, GpuError> {
        Ok(unpack(
            &self.template,
            &self.params.download::<[f32; 4]>(self.arena_len)?,
            &self.nets_host,
        ))
    }

    /// Adam state for checkpoints: (m, v, step), arena layout.
    pub fn optimizer_state(&self) -> Result<(Vec<[f32; 4]>, Vec<[f32; 4]>, u32), GpuError> {
        Ok((
            self.adam_m.download(self.arena_len)?,
            self.adam_v.download(self.arena_len)?,
            self.step,
        ))
    }

    /// Restores Adam state saved by [`Trainer::optimizer_state`].
    pub fn set_optimizer_state(
        &mut self,
        m: &[[f32; 4]],
        v: &[[f32; 4]],
        step: u32,
    ) -> Result<(), RenderError> {
        if m.len() != self.arena_len || v.len() != self.arena_len {
            return Err(RenderError::Option(format!(
                "optimizer state has {} / {} entries, the model needs {}",
                m.len(),
                v.len(),
                self.arena_len
            )));
        }
        self.adam_m.upload(m)?;
        self.adam_v.upload(v)?;
        self.step = step;
        Ok(())
    }

    /// Adam steps taken so far.
    pub fn step(&self) -> u32 {
        self.step
    }

    /// One Adam step from the gradient arena (every level at once).
    pub fn adam_step(&mut self, adam: &AdamConfig) -> Result<(), GpuError> {
        self.step += 1;
        let mut rec = Recorder::new(&self.ctx)?;
        let arena = AdamArena {
            params: &self.params,
            grads: &self.grads,
            m: &self.adam_m,
            v: &self.adam_v,
            len: self.arena_len,
        };
        record_adam(&mut rec, &self.pipes.adam, &arena, adam, self.step)?;
        rec.finish()
    }
}
