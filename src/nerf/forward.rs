//! One cascade level of the forward pass, recorded once for the renderer and the trainer:
//! rays → samples (`sample_fg`, `sample_bg`) → encoding + fused MLP (`mlp_fwd_*`, fg and bg as two
//! instances of the same stage; where samples are left out, `cull_*` first compacts the ones
//! the MLP evaluates) → compositing (`composite_fwd`, Eq. 4). The trainer's variant
//! stores activation records (the `TRAIN` kernels) and perturbs the samples.

use crate::abi::render::{CompositePush, CullPush, MlpPush, SamplePush, LIVE_IDS};
use crate::gpu::{grid, Buffer, GpuError, Pipeline, Recorder};
use crate::model::{ModelConfig, Volume};
use crate::nerf::params::net_index;

/// The pipelines of one level's forward pass.
pub struct ForwardPipes {
    pub sample_fg: Pipeline,
    pub sample_bg: Pipeline,
    pub mlp_fg: Pipeline,
    pub mlp_bg: Pipeline,
    pub composite: Pipeline,
    /// `cull_fg`, `cull_bg` (the renderer's; the trainer evaluates every sample).
    pub cull: Option<[Pipeline; 2]>,
}

/// One level's occupancy grid of one volume on the device (see [`crate::nerf::occupancy`]).
#[derive(Clone, Copy)]
pub struct GridRef<'a> {
    pub bits: &'a Buffer,
    /// Cells per axis.
    pub res: u32,
    /// First word of this level's grid in `bits`.
    pub word: u32,
}

/// How the fused MLP reads its parameters, and how many samples one workgroup takes.
pub enum MlpParams<'a> {
    /// The fp32 arena of [`crate::nerf::params`]; `spt` samples per invocation (the kernel's
    /// specialisation constant `SPT`).
    Portable {
        params: &'a Buffer,
        nets: &'a Buffer,
        spt: u32,
    },
    /// The fp16 arena of [`crate::nerf::coopmat`], `tile_m` samples per workgroup.
    Coopmat {
        w16: &'a Buffer,
        bias: &'a Buffer,
        nets: &'a Buffer,
        tile_m: u32,
    },
}

impl<'a> MlpParams<'a> {
    /// Adds the parameter buffers to a dispatch of `pipe` (the MLP kernel) to its bindings;
    /// returns the samples one of its workgroups takes.
    pub fn bind(&self, pipe: &Pipeline, bind: &mut Vec<(&'static str, &'a Buffer)>) -> u32 {
        match *self {
            MlpParams::Portable { params, nets, spt } => {
                bind.extend([("params", params), ("nets", nets)]);
                pipe.kernel.local_size[0] * spt
            }
            MlpParams::Coopmat {
                w16,
                bias,
                nets,
                tile_m,
            } => {
                bind.extend([("w16", w16), ("bias", bias), ("nets", nets)]);
                tile_m
            }
        }
    }
}

/// The buffers one level reads and writes.
pub struct LevelIo<'a> {
    pub n_rays: usize,
    pub rays: &'a Buffer,
    pub far: &'a Buffer,
    /// Depths and weights of the previous level (fg z, fg w, bg z, bg w); level 0: anything.
    pub prev: [&'a Buffer; 4],
    pub fg_z: &'a Buffer,
    pub bg_z: &'a Buffer,
    pub fg_w: &'a Buffer,
    pub bg_w: &'a Buffer,
    pub fg_raw: &'a Buffer,
    pub bg_raw: &'a Buffer,
    pub out: &'a Buffer,
    /// Activation records of the fg and bg MLP (the `TRAIN` kernels only).
    pub acts: Option<[&'a Buffer; 2]>,
    /// Compacted sample lists of the fg and bg MLP (`LIVE_IDS` + the level's samples, u32),
    /// needed where samples are left out.
    pub live: Option<[&'a Buffer; 2]>,
    /// Leave out the samples in the clear cells of these grids (fg, bg; known-empty space:
    /// σ = 0 there, no MLP work).
    pub grid: Option<[GridRef<'a>; 2]>,
}

/// What varies between the renderer's and the trainer's use of a level.
#[derive(Clone, Copy, Debug)]
pub struct LevelOptions {
    /// Training sampling (perturbed level 0, random `u` in `sample_pdf`) with this seed.
    pub perturb_seed: Option<u32>,
    /// Evaluate the background volume (its sampling and MLP; else bg_rgb = 0).
    pub background: bool,
    /// Write per-sample weights (needed by the next level, the backward pass or debug output).
    pub write_weights: bool,
    /// Evaluate the colour branch of the MLPs (remap, view branch, rgb head). `false` for a level
    /// read only for its weights: σ alone, and the level's composited colours are 0.
    pub colour: bool,
    /// Leave out the background of rays whose foreground transmittance is below this (0: never):
    /// a foreground-only composite runs first, and `cull_bg` drops every sample of a spent ray
    /// before the background MLP. Changes any output by less than this.
    pub spent_below: f32,
}

/// Records level `m` for the `io.n_rays` rays.
pub fn record_level<'a>(
    rec: &mut Recorder<'a>,
    pipes: &'a ForwardPipes,
    cfg: &ModelConfig,
    m: usize,
    io: &LevelIo<'a>,
    mlp: &MlpParams<'a>,
    opts: LevelOptions,
) -> Result<(), GpuError> {
    let n = io.n_rays;
    let n_prev = if m == 0 { 0 } else { cfg.samples_at(m - 1) };
    let n_s = cfg.samples_at(m);
    let sp = SamplePush {
        n_rays: n as u32,
        level: m as u32,
        n_prev: n_prev as u32,
        n_new: cfg.cascade_samples[m] as u32,
        perturb: u32::from(opts.perturb_seed.is_some()),
        seed: opts.perturb_seed.unwrap_or(0),
    };
    let [fz_prev, fw_prev, bz_prev, bw_prev] = io.prev;
    // rays → samples
    rec.dispatch(
        &pipes.sample_fg,
        &[
            ("rays", io.rays),
            ("z_prev", fz_prev),
            ("w_prev", fw_prev),
            ("z_out", io.fg_z),
            ("far", io.far),
        ],
        &sp,
        pipes.sample_fg.groups(n, 1),
    )?;
    if opts.background {
        rec.dispatch(
            &pipes.sample_bg,
            &[("z_prev", bz_prev), ("w_prev", bw_prev), ("z_out", io.bg_z)],
            &sp,
            pipes.sample_bg.groups(n, 1),
        )?;
    }
    // samples → encoding → MLP
    let total = n * n_s;
    let volumes = [
        (&pipes.mlp_fg, io.fg_z, io.fg_raw, Volume::Fg, 0),
        (&pipes.mlp_bg, io.bg_z, io.bg_raw, Volume::Bg, 1),
    ];
    let composite = |rec: &mut Recorder<'a>, skip_bg: bool| {
        let push = CompositePush {
            n_rays: n as u32,
            n_samples: n_s as u32,
            write_weights: u32::from(opts.write_weights),
            skip_bg: u32::from(skip_bg),
        };
        rec.dispatch(
            &pipes.composite,
            &[
                ("rays", io.rays),
                ("far", io.far),
                ("fg_z", io.fg_z),
                ("bg_z", io.bg_z),
                ("fg_raw", io.fg_raw),
                ("bg_raw", io.bg_raw),
                ("result", io.out),
                ("fg_w", io.fg_w),
                ("bg_w", io.bg_w),
            ],
            &push,
            pipes.composite.groups(n, 1),
        )
    };
    for (pipe, z, raw, volume, v) in volumes
        .into_iter()
        .take(if opts.background { 2 } else { 1 })
    {
        // Which samples this volume leaves out, if any.
        let grid_ref = io.grid.map(|g| g[v]);
        let spent = volume == Volume::Bg && opts.spent_below > 0.0;
        let cull = (grid_ref.is_some() || spent).then(|| CullPush {
            spent_below: if spent { opts.spent_below } else { 0.0 },
            grid_res: grid_ref.map_or(0, |g| g.res),
            grid_word: grid_ref.map_or(0, |g| g.word),
            ..Default::default()
        });
        let mut push = MlpPush {
            n_samples: total as u32,
            samples_per_ray: n_s as u32,
            net: net_index(m, volume) as u32,
            colour: u32::from(opts.colour),
            ..Default::default()
        };
        let mut bind: Vec<(&'static str, &'a Buffer)> =
            vec![("rays", io.rays), ("z", z), ("raw", raw)];
        if let Some(cull) = cull {
            let (Some(pipes_cull), Some(live)) = (pipes.cull.as_ref(), io.live) else {
                return Err(GpuError::Layout {
                    kernel: pipe.kernel.name.into(),
                    reason: "samples left out without cull pipelines or live lists".into(),
                });
            };
            let mut cbind: Vec<(&str, &'a Buffer)> =
                vec![("rays", io.rays), ("z", z), ("raw", raw), ("live", live[v])];
            // Unused bindings get any buffer (the kernel does not read them then).
            cbind.push(("occ", grid_ref.map_or(live[v], |g| g.bits)));
            if volume == Volume::Bg {
                if spent {
                    // The foreground's transmittance per ray, before the background runs.
                    composite(rec, true)?;
                }
                cbind.push(("spent", io.out));
            }
            // Bind only what the kernel declares (the compiler drops bindings it never reads).
            let declared =
                |name: &str| pipes_cull[v].kernel.bindings.iter().any(|b| b.name == name);
            cbind.retain(|(name, _)| declared(name));
            rec.fill(live[v], (LIVE_IDS * 4) as u64, 0, "cull reset");
            let cpush = CullPush {
                n_samples: total as u32,
                samples_per_ray: n_s as u32,
                ..cull
            };
            rec.dispatch(
                &pipes_cull[v],
                &cbind,
                &cpush,
                pipes_cull[v].groups(total, 1),
            )?;
            push.compacted = 1;
            bind.push(("live", live[v]));
        } else if pipe.kernel.bindings.iter().any(|b| b.name == "live") {
            bind.push(("live", z)); // not read (compacted = 0)
        }
        if let Some(acts) = io.acts {
            bind.push(("acts", acts[v]));
        }
        let per_group = mlp.bind(pipe, &mut bind);
        rec.dispatch(pipe, &bind, &push, grid(total, per_group))?;
    }
    // MLP → compositing
    composite(rec, !opts.background)
}
