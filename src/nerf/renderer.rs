//! The GPU forward renderer. Per tile of rays, each cascade level is one readable list of
//! dispatches: `sample_fg`, `sample_bg` → (`cull_fg`, `cull_bg`, where samples are left out) →
//! `mlp_fwd_fg`, `mlp_fwd_bg` → `composite_fwd`;
//! the fine level samples from the coarse level's weights. fg and bg are two instances of the
//! same stages, joined in `composite_fwd` via `bg_lambda`.

use crate::abi::render::{MlpPush, RayIn, RayOut, LIVE_IDS};
use crate::gpu::{Buffer, Context, GpuError, Memory, Pipeline, Recorder};
use crate::kernels::k;
use crate::model::{Model, ModelConfig, NumericMode};
use crate::nerf::forward::{record_level, ForwardPipes, GridRef, LevelIo, LevelOptions, MlpParams};
use crate::nerf::occupancy::{Occupancy, SigmaSource, GRID_RES};
use crate::nerf::params::{pack, Unsupported};
use crate::output::{LevelOutput, RenderOutput};
use crate::reference::rays::Rays;

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error(transparent)]
    Gpu(#[from] GpuError),
    #[error(transparent)]
    Unsupported(#[from] Unsupported),
    #[error("ray {index}: {reason}")]
    BadRay { index: usize, reason: String },
    #[error("{0}")]
    Option(String),
}

/// Options of a forward render.
#[derive(Clone, Debug)]
pub struct RenderOptions {
    /// Rays per GPU batch: device memory is bounded by this, not by the number of rays.
    pub tile_rays: usize,
    /// Return per-sample depths and weights (`fg_z_vals`, `bg_z_vals`, `fg_weights`, `bg_weights`).
    pub debug: bool,
    /// Return every cascade level. `false`: only the last level is returned (`levels` has one
    /// entry), and the levels before it are evaluated only as far as it needs — σ, then the
    /// weights its importance samples come from — leaving out their colour branches (remap, view
    /// branch, rgb head). The last level's results are the same either way.
    pub all_levels: bool,
    /// Leave out the last level's background behind a spent foreground: rays whose foreground
    /// transmittance (`bg_lambda`) is below this get no background MLP work (`cull_bg` drops
    /// their samples), which changes every output by less than this value. 0 (the default):
    /// exact.
    pub skip_spent: f32,
    /// Leave out samples in known-empty space: cells of the occupancy grids
    /// ([`crate::nerf::occupancy`], foreground and background) where the level's σ stays below
    /// this get σ = 0 and no MLP work. 0 (the default): exact. The grids are built from the
    /// model on first use.
    pub empty_below: f32,
    /// Cells per axis of the foreground grid (the background's: a quarter, at least 4).
    pub empty_grid: u32,
    /// Samples each invocation of the fused MLP carries (specialisation constant `SPT`, 1..=8;
    /// 0 = default). More samples reuse each weight load more often but need more private memory.
    pub mlp_spt: u32,
    /// Vec4 output blocks per fused-MLP tile (specialisation constant `ACC_V`, 1..=8; 0 = default).
    /// More blocks reuse each activation read more often but need more registers.
    pub mlp_acc: u32,
    /// Inputs per unrolled chunk of the fused MLP's multiply-add loop (specialisation constant
    /// `KU`, 1..=16; 0 = default). Chunks keep the accumulators out of llvmpipe's masked
    /// loop-carried stores; see [`MlpTile`].
    pub mlp_unroll: u32,
    /// Official arithmetic or robust numerics (specialisation constant `ROBUST` of every stage).
    pub numeric: NumericMode,
    /// Evaluate the background volume. `false` leaves out its sampling and MLP passes entirely
    /// (for foreground-only outputs): then `bg_rgb = 0` and `rgb = fg_rgb`.
    pub background: bool,
    /// Fused-MLP implementation: portable fp32, cooperative-matrix fp16, or the latter where
    /// the device offers a usable shape (auto).
    pub mlp: MlpChoice,
    /// Background importance pdf of the fine level; `None`: as the numeric mode says
    /// (official: mirrored, robust: correct). Set it to measure the quirk on its own.
    pub bg_pdf: Option<BgPdf>,
}

/// Order of the background weights the fine level's importance samples are drawn from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum BgPdf {
    /// The official quirk: flipped weights paired with ascending bins.
    Mirrored,
    /// Weights and bins in the same order.
    Correct,
}

/// Which fused-MLP implementation runs (`--mlp`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum MlpChoice {
    /// Cooperative matrices where the device lists an fp16×fp16→fp32 subgroup shape the
    /// kernel can use, else portable.
    #[default]
    Auto,
    /// Plain fp32 FMA loops (runs everywhere, lavapipe included).
    Portable,
    /// VK_KHR_cooperative_matrix, fp16 weights and activations, fp32 accumulators; an error
    /// where the device has no usable shape.
    Coopmat,
}

/// The cooperative-matrix MLP's resources.
struct CoopMlp {
    shape: super::coopmat::Shape,
    /// Samples per workgroup (`TILE_M`).
    tile_m: u32,
    w16: Buffer,
    bias: Buffer,
    nets: Buffer,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            tile_rays: 4096,
            debug: false,
            all_levels: true,
            skip_spent: 0.0,
            empty_below: 0.0,
            empty_grid: 64,
            mlp_spt: 0,
            mlp_acc: 0,
            mlp_unroll: 0,
            numeric: NumericMode::Official,
            background: true,
            mlp: MlpChoice::Auto,
            bg_pdf: None,
        }
    }
}

/// Largest number of samples one invocation of the fused MLP may carry.
pub const MAX_SAMPLES_PER_THREAD: u32 = 8;

/// Largest number of vec4 output blocks one fused-MLP tile may hold.
pub const MAX_ACC_BLOCKS: u32 = 8;

/// Largest number of inputs per unrolled chunk of the fused MLP's multiply-add loop.
pub const MAX_UNROLL: u32 = 16;

/// The portable fused MLP's tile: `spt` samples per invocation x `4·acc` output neurons, the
/// input loop in unrolled chunks of `unroll` (specialisation constants `SPT`, `ACC_V`, `KU` of
/// glsl/mlp/mlp_fwd.comp). Every shape gives the same numbers; only the speed differs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MlpTile {
    pub spt: u32,
    pub acc: u32,
    pub unroll: u32,
}

impl MlpTile {
    /// The fastest shape measured for this driver (docs/PERFORMANCE.md). Mesa 26's llvmpipe
    /// keeps a 4 x 8 register tile in registers when 8 inputs are unrolled (1.15–1.8x on the
    /// tiny preset, interleaved runs); Mesa 25's bounds-checked scalar weight loads favour 8 samples x 16 outputs, not
    /// unrolled (which is also what other devices get: untuned).
    pub fn default_for(driver: &str) -> Self {
        match mesa_major(driver) {
            Some(major) if major >= 26 && driver.contains("llvmpipe") => Self::CHUNKED,
            _ => Self::LARGE,
        }
    }

    /// The large tile: 8 samples x 16 outputs, inputs one at a time (Mesa 25, other devices).
    pub const LARGE: Self = Self {
        spt: 8,
        acc: 4,
        unroll: 1,
    };
    /// The register-sized tile: 4 samples x 8 outputs, inputs in chunks of 8 (Mesa 26+ llvmpipe).
    pub const CHUNKED: Self = Self {
        spt: 4,
        acc: 2,
        unroll: 8,
    };

    /// The options' shape, each 0 taken from `default_for(driver)`, with the ranges checked.
    pub fn resolve(opts: &RenderOptions, driver: &str) -> Result<Self, RenderError> {
        let d = Self::default_for(driver);
        let pick = |v: u32, default: u32, max: u32, flag: &str, what: &str| match v {
            0 => Ok(default),
            n if n <= max => Ok(n),
            n => Err(RenderError::Option(format!(
                "--{flag} {n}: {what} must be 1..={max}"
            ))),
        };
        Ok(Self {
            spt: pick(
                opts.mlp_spt,
                d.spt,
                MAX_SAMPLES_PER_THREAD,
                "mlp-spt",
                "samples per invocation",
            )?,
            acc: pick(
                opts.mlp_acc,
                d.acc,
                MAX_ACC_BLOCKS,
                "mlp-acc",
                "vec4 output blocks per tile",
            )?,
            unroll: pick(
                opts.mlp_unroll,
                d.unroll,
                MAX_UNROLL,
                "mlp-unroll",
                "inputs per unrolled chunk",
            )?,
        })
    }
}

/// The major version in a driver string such as "llvmpipe Mesa 26.2.6-1 (LLVM 22.1.0)".
fn mesa_major(driver: &str) -> Option<u32> {
    let rest = &driver[driver.find("Mesa ")? + 5..];
    rest.split('.').next()?.parse().ok()
}

/// Checks the leaving-out options: thresholds in range, a grid resolution the grid accepts.
fn check_empty(opts: &RenderOptions) -> Result<(), RenderError> {
    if !(0.0..1.0).contains(&opts.skip_spent) {
        return Err(RenderError::Option(format!(
            "--skip-spent {}: a transmittance threshold in [0, 1) (0 = exact)",
            opts.skip_spent
        )));
    }
    check_threshold(opts.empty_below)?;
    if opts.empty_below > 0.0 {
        check_grid(opts.empty_grid)?;
    }
    Ok(())
}

/// Checks an empty-space density threshold (σ below it counts as empty; 0 = exact).
fn check_threshold(sigma_below: f32) -> Result<(), RenderError> {
    if !(sigma_below >= 0.0 && sigma_below.is_finite()) {
        return Err(RenderError::Option(format!(
            "--empty-below {sigma_below}: a density threshold ≥ 0 (0 = exact)"
        )));
    }
    Ok(())
}

/// Checks an occupancy-grid resolution (cells per axis of the foreground grid).
fn check_grid(res: u32) -> Result<(), RenderError> {
    if !GRID_RES.contains(&res) {
        return Err(RenderError::Option(format!(
            "--empty-grid {res}: cells per axis must be {}..={}",
            GRID_RES.start(),
            GRID_RES.end()
        )));
    }
    Ok(())
}

/// The GPU's σ for [`Occupancy::build`].
struct GpuSigma<'r>(&'r Renderer);

impl SigmaSource for GpuSigma<'_> {
    type Error = RenderError;
    fn sigma(
        &mut self,
        level: usize,
        volume: crate::model::Volume,
        points: &[[f32; 4]],
    ) -> Result<Vec<f32>, RenderError> {
        self.0.sigma(level, volume, points)
    }
}

/// Rejects rays NeRF++ cannot render, naming the ray: non-finite or zero input; origins on or
/// outside the unit sphere (the official check misses those whose line still crosses the sphere,
/// and then samples behind the camera); lines that miss the sphere (the official code raises).
pub fn check_rays(rays: &Rays) -> Result<(), RenderError> {
    for i in 0..rays.len() {
        let (o, d, near) = (rays.origin[i], rays.dir[i], rays.min_depth[i]);
        let bad = |reason: String| Err(RenderError::BadRay { index: i, reason });
        if !o.iter().chain(&d).all(|v| v.is_finite()) || !near.is_finite() {
            return bad(format!(
                "non-finite origin {o:?} / direction {d:?} / min_depth {near}"
            ));
        }
        let dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        if dd == 0.0 {
            return bad("zero direction".into());
        }
        let oo = o[0] * o[0] + o[1] * o[1] + o[2] * o[2];
        if !(oo < 1.0) {
            return bad(format!("origin {o:?} is on or outside the unit sphere (|o| = {:.6}); cameras must lie inside it: normalise the scene", oo.sqrt()));
        }
        // intersect_sphere in float32, as the official code computes it.
        let d1 = -(d[0] * o[0] + d[1] * o[1] + d[2] * o[2]) / dd;
        let p = [o[0] + d1 * d[0], o[1] + d1 * d[1], o[2] + d1 * d[2]];
        if !(p[0] * p[0] + p[1] * p[1] + p[2] * p[2] < 1.0) {
            return bad(format!("origin {o:?} direction {d:?}: the ray's line does not cross the unit sphere (cameras must lie inside it; normalise the scene)"));
        }
    }
    Ok(())
}

/// Per-tile device buffers, allocated once for the largest tile. The renderer keeps two, so
/// that the host fills tile k + 1 and reads tile k − 1 while the GPU runs tile k.
struct Workspace {
    tile: usize,
    rays: Buffer,
    /// Host-visible staging for `rays` and `out` where the device buffers are not mapped.
    rays_up: Option<Buffer>,
    out_down: Vec<Option<Buffer>>,
    /// The tile in flight in this workspace: frame, first ray, ray count, timeline value.
    pending: Option<(usize, usize, usize, u64)>,
    far: Buffer,
    dummy: Buffer,
    fg_raw: Buffer,
    bg_raw: Buffer,
    /// Per level: z and weights of both volumes, and the per-ray result.
    fg_z: Vec<Buffer>,
    bg_z: Vec<Buffer>,
    fg_w: Vec<Buffer>,
    bg_w: Vec<Buffer>,
    out: Vec<Buffer>,
    /// Compacted sample lists of the fg and bg MLP, allocated only for renders that leave
    /// samples out.
    live: Option<[Buffer; 2]>,
}

pub struct Renderer {
    ctx: Context,
    config: ModelConfig,
    pipes: ForwardPipes,
    params: Buffer,
    nets: Buffer,
    mlp: MlpTile,
    numeric: NumericMode,
    coop: Option<CoopMlp>,
    ws: Vec<Workspace>,
    /// The occupancy grids in use and their device copies (fg, bg).
    occupancy: Option<(Occupancy, [Buffer; 2])>,
}

impl Renderer {
    pub fn new(ctx: &Context, model: &Model, opts: &RenderOptions) -> Result<Self, RenderError> {
        let (arena, nets) = pack(model)?;
        let tile = MlpTile::resolve(opts, &ctx.info().driver)?;
        let robust = ("ROBUST", u32::from(opts.numeric == NumericMode::Robust));
        check_empty(opts)?;
        let coop = Self::coop_mlp(ctx, model, opts.mlp)?;
        let (mlp_fg, mlp_bg) = match &coop {
            Some(c) => {
                let spec = [
                    ("CM_M", c.shape.m),
                    ("CM_N", c.shape.n),
                    ("CM_K", c.shape.k),
                    ("TILE_M", c.tile_m),
                    robust,
                ];
                (
                    Pipeline::new(ctx, k::MLP_FWD_COOPMAT_FG, &spec)?,
                    Pipeline::new(ctx, k::MLP_FWD_COOPMAT_BG, &spec)?,
                )
            }
            None => {
                let spec = [("SPT", tile.spt), ("ACC_V", tile.acc), ("KU", tile.unroll), robust];
                (
                    Pipeline::new(ctx, k::MLP_FWD_FG, &spec)?,
                    Pipeline::new(ctx, k::MLP_FWD_BG, &spec)?,
                )
            }
        };
        let pipes = ForwardPipes {
            sample_fg: Pipeline::new(ctx, k::SAMPLE_FG, &[robust])?,
            sample_bg: Pipeline::new(
                ctx,
                k::SAMPLE_BG,
                &[
                    robust,
                    (
                        "BG_PDF",
                        match opts.bg_pdf {
                            None => u32::MAX, // -1: as the numeric mode says
                            Some(BgPdf::Mirrored) => 0,
                            Some(BgPdf::Correct) => 1,
                        },
                    ),
                ],
            )?,
            mlp_fg,
            mlp_bg,
            composite: Pipeline::new(ctx, k::COMPOSITE_FWD, &[robust])?,
            // Built on first use: an exact render never compacts.
            cull: None,
        };
        Ok(Self {
            ctx: ctx.clone(),
            config: model.config.clone(),
            pipes,
            params: Buffer::from_slice(ctx, "params", &arena)?,
            nets: Buffer::from_slice(ctx, "nets", &nets)?,
            mlp: tile,
            numeric: opts.numeric,
            coop,
            ws: Vec::new(),
            occupancy: None,
        })
    }

    /// The occupancy grids of this model at `res` foreground cells per axis and threshold
    /// `sigma_below`, built on the GPU from the model's own nets (σ at every lattice point, see
    /// [`crate::nerf::occupancy`]) and kept for later renders.
    pub fn occupancy(&mut self, res: u32, sigma_below: f32) -> Result<&Occupancy, RenderError> {
        check_threshold(sigma_below)?;
        check_grid(res)?;
        let fresh = !matches!(&self.occupancy, Some((o, _)) if o.res == res && o.sigma_below == sigma_below);
        if fresh {
            let levels = self.config.cascade_samples.len();
            let grid = Occupancy::build(res, sigma_below, levels, GpuSigma(self))?;
            self.set_occupancy(grid)?;
        }
        Ok(&self.occupancy.as_ref().expect("set above").0)
    }

    /// Uses `grid` (e.g. one built by the twin, or loaded) for renders with `empty_below > 0`
    /// whose resolution and threshold match it.
    pub fn set_occupancy(&mut self, grid: Occupancy) -> Result<(), RenderError> {
        let levels = self.config.cascade_samples.len();
        let words = Occupancy::words_per_level(grid.res);
        let bg_words = Occupancy::bg_words_per_level(grid.bg_res());
        let fits = |l: &[Vec<u32>], w: usize| l.len() == levels && l.iter().all(|l| l.len() == w);
        if !fits(&grid.levels, words) || !fits(&grid.bg_levels, bg_words) {
            return Err(RenderError::Option(format!(
                "occupancy grids ({} + {} levels, {}³ fg and {}⁴ bg cells) do not fit this model's {levels} levels",
                grid.levels.len(),
                grid.bg_levels.len(),
                grid.res,
                grid.bg_res()
            )));
        }
        let fg = Buffer::from_slice(&self.ctx, "occupancy.fg", &grid.words())?;
        let bg = Buffer::from_slice(&self.ctx, "occupancy.bg", &grid.bg_words())?;
        self.occupancy = Some((grid, [fg, bg]));
        Ok(())
    }

    /// σ of the `volume` net of `level` at raw positions `points` (foreground: x, y, z;
    /// background: x', y', z', 1/r), with the fused MLP in use (fp32 or fp16), σ only.
    pub fn sigma(
        &self,
        level: usize,
        volume: crate::model::Volume,
        points: &[[f32; 4]],
    ) -> Result<Vec<f32>, RenderError> {
        const BATCH: usize = 65_536;
        let ctx = &self.ctx;
        let mut sigma = Vec::with_capacity(points.len());
        let n_max = points.len().min(BATCH).max(1);
        let mut rays = Buffer::new(
            ctx,
            "sigma.rays",
            (n_max * std::mem::size_of::<RayIn>()) as u64,
            Memory::Upload,
        )?;
        let z = Buffer::from_slice(ctx, "sigma.z", &vec![0f32; n_max])?;
        let raw = Buffer::new(ctx, "sigma.raw", (n_max * 16) as u64, Memory::Readback)?;
        for chunk in points.chunks(BATCH) {
            let ray_in: Vec<RayIn> = chunk
                .iter()
                .map(|&p| RayIn {
                    origin_near: p,
                    dir: [0.0, 0.0, 1.0, 0.0],
                })
                .collect();
            rays.upload(&ray_in)?;
            let push = MlpPush {
                n_samples: chunk.len() as u32,
                samples_per_ray: 1,
                net: crate::nerf::params::net_index(level, volume) as u32,
                colour: 0,
                direct: 1,
                ..Default::default()
            };
            let mut bind: Vec<(&str, &Buffer)> =
                vec![("rays", &rays), ("z", &z), ("raw", &raw), ("live", &z)];
            let pipe = match volume {
                crate::model::Volume::Fg => &self.pipes.mlp_fg,
                crate::model::Volume::Bg => &self.pipes.mlp_bg,
            };
            let per_group = self.mlp_params().bind(pipe, &mut bind);
            let mut rec = Recorder::new(ctx)?;
            rec.stage("occupancy");
            rec.dispatch(pipe, &bind, &push, crate::gpu::grid(chunk.len(), per_group))?;
            rec.finish()?;
            let out: Vec<[f32; 4]> = raw.download(chunk.len())?;
            sigma.extend(out.iter().map(|v| v[3]));
        }
        Ok(sigma)
    }

    /// How the fused MLP in use reads its parameters.
    fn mlp_params(&self) -> MlpParams<'_> {
        match &self.coop {
            Some(c) => MlpParams::Coopmat {
                w16: &c.w16,
                bias: &c.bias,
                nets: &c.nets,
                tile_m: c.tile_m,
            },
            None => MlpParams::Portable {
                params: &self.params,
                nets: &self.nets,
                spt: self.mlp.spt,
            },
        }
    }

    /// Resolves `choice` on this device and model: the coopmat resources, or None (portable).
    fn coop_mlp(
        ctx: &Context,
        model: &Model,
        choice: MlpChoice,
    ) -> Result<Option<CoopMlp>, RenderError> {
        use super::coopmat;
        let Some(plan) = coopmat::resolve(ctx.info(), choice).map_err(RenderError::Option)? else {
            return Ok(None);
        };
        let (w16, bias, nets) = match coopmat::pack(model, plan.shape) {
            Ok(p) => p,
            Err(e) if choice == MlpChoice::Auto => {
                log::warn!("cooperative-matrix MLP not used: {e}; portable path instead");
                return Ok(None);
            }
            Err(e) => return Err(e.into()),
        };
        let bits: Vec<u16> = w16.iter().map(|h| h.to_bits()).collect();
        Ok(Some(CoopMlp {
            shape: plan.shape,
            tile_m: plan.tile_m,
            w16: Buffer::from_slice(ctx, "params_f16", &bits)?,
            bias: Buffer::from_slice(ctx, "bias_rep", &bias)?,
            nets: Buffer::from_slice(ctx, "nets_coopmat", &nets)?,
        }))
    }

    /// The fused-MLP path in use, in words (for `info`/`bench`).
    pub fn mlp_path(&self) -> String {
        match &self.coop {
            Some(c) => format!(
                "cooperative matrix fp16 ({} tiles, fp32 accumulators, {} samples per workgroup)",
                c.shape, c.tile_m
            ),
            None => format!(
                "portable fp32, {} samples per invocation, {} outputs per tile, inputs unrolled by {}",
                self.mlp.spt,
                4 * self.mlp.acc,
                self.mlp.unroll
            ),
        }
    }

    /// The cooperative-matrix tile shape in use, if any.
    pub fn coopmat_shape(&self) -> Option<super::coopmat::Shape> {
        self.coop.as_ref().map(|c| c.shape)
    }

    pub fn context(&self) -> &Context {
        &self.ctx
    }

    /// The portable fused MLP's tile (samples, vec4 output blocks, unrolled inputs).
    pub fn mlp_shape(&self) -> MlpTile {
        self.mlp
    }

    /// Bytes of one workspace for tiles of `tile` rays, and its largest buffer (name, bytes).
    fn workspace_bytes(&self, tile: usize, live: bool) -> (u128, (&'static str, u128)) {
        let levels = self.config.cascade_samples.len();
        let n_max = self.config.samples_at(levels - 1) as u128;
        let t = tile as u128;
        let raw = t * n_max * 16; // fg_raw / bg_raw: one vec4 per sample
        let per_level: u128 = (0..levels)
            .map(|m| t * self.config.samples_at(m) as u128 * 4 * 4) // fg_z, bg_z, fg_w, bg_w
            .sum();
        let rays = t * (std::mem::size_of::<RayIn>() as u128 * 2 + 4)
            + t * levels as u128 * std::mem::size_of::<RayOut>() as u128 * 2;
        let lists = if live {
            2 * (LIVE_IDS as u128 + t * n_max) * 4
        } else {
            0
        };
        (2 * raw + per_level + rays + lists, ("fg_raw", raw))
    }

    /// Checks tiles of `tile` rays against the device's limits: the largest buffer against
    /// `maxStorageBufferRange`, the per-sample dispatches against `maxComputeWorkGroupCount`
    /// and 32-bit sample indices, the two workspaces against the device-local heap.
    fn check_tile(&self, tile: usize, live: bool) -> Result<(), RenderError> {
        let info = self.ctx.info();
        let levels = self.config.cascade_samples.len();
        let n_max = self.config.samples_at(levels - 1) as u128;
        let (total, (name, largest)) = self.workspace_bytes(tile, live);
        let mib = |b: u128| b as f64 / (1u64 << 20) as f64;
        let fits = |limit: u128| (limit / (n_max * 16)).max(1);
        if largest > info.max_storage_buffer_range as u128 {
            return Err(RenderError::Option(format!(
                "--tile-rays {tile}: a tile's largest buffer ({name}: {tile} rays × {n_max} samples × 16 bytes = {:.1} MiB) exceeds the device's maxStorageBufferRange ({:.1} MiB); use --tile-rays ≤ {}",
                mib(largest),
                mib(info.max_storage_buffer_range as u128),
                fits(info.max_storage_buffer_range as u128)
            )));
        }
        let items = tile as u128 * n_max;
        let [gx, gy, _] = info.max_workgroup_count;
        let max_items = (gx.min(65_535) as u128 * gy as u128 * 64).min(i32::MAX as u128);
        if items > max_items {
            return Err(RenderError::Option(format!(
                "--tile-rays {tile}: {items} samples per dispatch exceed what the device can index ({max_items}: maxComputeWorkGroupCount {gx}x{gy} of 64, 31-bit indices); use --tile-rays ≤ {}",
                max_items / n_max
            )));
        }
        let heap = info.device_local_bytes as u128;
        if heap > 0 && 2 * total > heap {
            return Err(RenderError::Option(format!(
                "--tile-rays {tile}: two tile workspaces need {:.1} MiB, more than the device's {:.1} MiB of device-local memory; use a smaller --tile-rays",
                mib(2 * total),
                mib(heap)
            )));
        }
        Ok(())
    }

    /// Two workspaces for tiles of up to `tile` rays, with sample lists where `live`.
    fn workspace(&mut self, tile: usize, live: bool) -> Result<(), GpuError> {
        if self.ws.len() == 2 && self.ws[0].tile >= tile && (!live || self.ws[0].live.is_some()) {
            return Ok(());
        }
        self.ws.clear();
        for slot in 0..2 {
            let ws = self.new_workspace(tile, slot, live)?;
            self.ws.push(ws);
        }
        Ok(())
    }

    fn new_workspace(&self, tile: usize, slot: usize, live: bool) -> Result<Workspace, GpuError> {
        let ctx = &self.ctx;
        let levels = self.config.cascade_samples.len();
        let n_max = self.config.samples_at(levels - 1);
        let f = 4u64;
        let buf = |name: &str, bytes: u64, memory: Memory| {
            Buffer::new(ctx, &format!("{name}#{slot}"), bytes, memory)
        };
        let per_level = |name: &str| -> Result<Vec<Buffer>, GpuError> {
            (0..levels)
                .map(|m| {
                    let bytes = (tile * self.config.samples_at(m)) as u64 * f;
                    buf(&format!("{name}[{m}]"), bytes, Memory::Device)
                })
                .collect()
        };
        let ray_bytes = (tile * std::mem::size_of::<RayIn>()) as u64;
        let out_bytes = (tile * std::mem::size_of::<RayOut>()) as u64;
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
            far: buf("far", tile as u64 * f, Memory::Device)?,
            dummy: buf("dummy", 16, Memory::Device)?,
            fg_raw: buf("fg_raw", (tile * n_max) as u64 * 16, Memory::Device)?,
            bg_raw: buf("bg_raw", (tile * n_max) as u64 * 16, Memory::Device)?,
            fg_z: per_level("fg_z")?,
            bg_z: per_level("bg_z")?,
            fg_w: per_level("fg_w")?,
            bg_w: per_level("bg_w")?,
            out,
            live: if live {
                let bytes = ((LIVE_IDS + tile * n_max) * 4) as u64;
                Some([
                    buf("live_fg", bytes, Memory::Device)?,
                    buf("live_bg", bytes, Memory::Device)?,
                ])
            } else {
                None
            },
        })
    }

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
            return Err(RenderError::Option(format!(
                "renderer built for {} numerics, asked for {}",
                self.numeric.name(),
                opts.numeric.name()
            )));
        }
        check_empty(opts)?;
        if opts.empty_below > 0.0 {
            self.occupancy(opts.empty_grid, opts.empty_below)?;
        }
        if opts.tile_rays == 0 {
            return Err(RenderError::Option(
                "--tile-rays 0: a tile needs at least one ray".into(),
            ));
        }
        let live = opts.skip_spent > 0.0 || opts.empty_below > 0.0;
        if live && self.pipes.cull.is_none() {
            let robust = ("ROBUST", u32::from(self.numeric == NumericMode::Robust));
            self.pipes.cull = Some([
                Pipeline::new(&self.ctx, k::CULL_FG, &[robust])?,
                Pipeline::new(&self.ctx, k::CULL_BG, &[robust])?,
            ]);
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
                "out of device memory for tiles of {tile} rays ({e}); retrying with {} (--tile-rays sets it)",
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
        let ray_in: Vec<RayIn> = (0..n)
            .map(|i| {
                let (o, d) = (rays.origin[i], rays.dir[i]);
                RayIn {
                    origin_near: [o[0], o[1], o[2], rays.min_depth[i]],
                    dir: [d[0], d[1], d[2], 0.0],
                }
            })
            .collect();
        let ws = &mut self.ws[slot];
        debug_assert!(
            ws.pending.is_none(),
            "workspace reused before it was collected"
        );
        match ws.rays_up.as_mut() {
            Some(up) => up.upload(&ray_in)?,
            None => ws.rays.upload(&ray_in)?,
        }
        let ws = &self.ws[slot];
        let p = &self.pipes;
        let mut rec = Recorder::new(&self.ctx)?;
        if let Some(up) = &ws.rays_up {
            rec.copy(
                up,
                &ws.rays,
                (n * std::mem::size_of::<RayIn>()) as u64,
                "upload",
            );
        }
        let mlp = self.mlp_params();
        // Set above (`occupancy`) wherever empty_below > 0.
        let grid = (opts.empty_below > 0.0)
            .then_some(self.occupancy.as_ref())
            .flatten()
            .map(|(g, bits)| (bits, g.res, g.bg_res()));
        for m in 0..levels {
            rec.stage(&format!("L{m}"));
            let prev = if m == 0 {
                [&ws.dummy; 4]
            } else {
                [
                    &ws.fg_z[m - 1],
                    &ws.fg_w[m - 1],
                    &ws.bg_z[m - 1],
                    &ws.bg_w[m - 1],
                ]
            };
            let io = LevelIo {
                n_rays: n,
                rays: &ws.rays,
                far: &ws.far,
                prev,
                fg_z: &ws.fg_z[m],
                bg_z: &ws.bg_z[m],
                fg_w: &ws.fg_w[m],
                bg_w: &ws.bg_w[m],
                fg_raw: &ws.fg_raw,
                bg_raw: &ws.bg_raw,
                out: &ws.out[m],
                acts: None,
                live: ws.live.as_ref().map(|l| [&l[0], &l[1]]),
                grid: grid.map(|(bits, res, bg_res)| {
                    [
                        GridRef {
                            bits: &bits[0],
                            res,
                            word: (m * Occupancy::words_per_level(res)) as u32,
                        },
                        GridRef {
                            bits: &bits[1],
                            res: bg_res,
                            word: (m * Occupancy::bg_words_per_level(bg_res)) as u32,
                        },
                    ]
                }),
            };
            let level = LevelOptions {
                perturb_seed: None,
                background: opts.background,
                write_weights: opts.debug || m + 1 < levels,
                colour: opts.all_levels || m + 1 == levels,
                // Earlier levels' background weights place the last level's samples: exact.
                spent_below: if m + 1 == levels {
                    opts.skip_spent
                } else {
                    0.0
                },
            };
            record_level(&mut rec, p, &cfg, m, &io, &mlp, level)?;
        }
        rec.stage("");
        let first_out = self.first_returned(opts);
        for (m, down) in ws.out_down.iter().enumerate().skip(first_out) {
            if let Some(down) = down {
                let bytes = (n * std::mem::size_of::<RayOut>()) as u64;
                rec.copy(&ws.out[m], down, bytes, "download");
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
        for m in first_out..cfg.cascade_samples.len() {
            let res: Vec<RayOut> = match &ws.out_down[m] {
                Some(down) => down.download(n)?,
                None => ws.out[m].download(n)?,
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
                lo.fg_weights_sum.push(r.far_pad[1] as f64);
            }
            if opts.debug {
                let n_s = cfg.samples_at(m);
                let rows = |b: &Buffer| -> Result<Vec<Vec<f64>>, GpuError> {
                    let v: Vec<f32> = b.download(n * n_s)?;
                    Ok(v.chunks(n_s)
                        .map(|c| c.iter().map(|x| *x as f64).collect())
                        .collect())
                };
                lo.fg_z_max.extend(res.iter().map(|r| r.far_pad[0] as f64));
                lo.fg_z_vals.extend(rows(&ws.fg_z[m])?);
                lo.bg_z_vals.extend(rows(&ws.bg_z[m])?);
                lo.fg_weights.extend(rows(&ws.fg_w[m])?);
                lo.bg_weights.extend(rows(&ws.bg_w[m])?);
            }
        }
        Ok(Some(first + n))
    }
}

/// Evaluates the inverted-sphere mapping on the GPU for `(origin, direction, 1/r)` triples
/// (the `bg_points` kernel; the background MLP computes the same points inline).
pub fn bg_points(
    ctx: &Context,
    items: &[([f32; 3], [f32; 3], f32)],
    numeric: NumericMode,
) -> Result<Vec<[f32; 4]>, RenderError> {
    let pipe = Pipeline::new(
        ctx,
        k::BG_POINTS,
        &[("ROBUST", u32::from(numeric == NumericMode::Robust))],
    )?;
    let input: Vec<RayIn> = items
        .iter()
        .map(|(o, d, z)| RayIn {
            origin_near: [o[0], o[1], o[2], 0.0],
            dir: [d[0], d[1], d[2], *z],
        })
        .collect();
    let rays = Buffer::from_slice(ctx, "bg_points.rays", &input)?;
    let pts = Buffer::new(
        ctx,
        "bg_points.pts",
        (items.len() * 16) as u64,
        Memory::Device,
    )?;
    let mut rec = Recorder::new(ctx)?;
    rec.dispatch(
        &pipe,
        &[("rays", &rays), ("pts", &pts)],
        &crate::abi::render::CountPush {
            n: items.len() as u32,
            ..Default::default()
        },
        [(items.len() as u32).div_ceil(64), 1, 1],
    )?;
    rec.finish()?;
    Ok(pts.download(items.len())?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mlp_tile_defaults_follow_the_driver() {
        let old = "llvmpipe Mesa 25.0.7-2~bpo12+1 (LLVM 15.0.6)";
        let new = "llvmpipe Mesa 26.2.6-1 (LLVM 22.1.0)";
        assert_eq!(mesa_major(old), Some(25));
        assert_eq!(mesa_major(new), Some(26));
        assert_eq!(mesa_major("NVIDIA 580.95.05"), None);
        let big = MlpTile {
            spt: 8,
            acc: 4,
            unroll: 1,
        };
        assert_eq!(MlpTile::default_for(old), big);
        assert_eq!(MlpTile::default_for("NVIDIA 580.95.05"), big);
        assert_eq!(
            MlpTile::default_for(new),
            MlpTile {
                spt: 4,
                acc: 2,
                unroll: 8
            }
        );
        // Options override the defaults field by field, within range.
        let opts = RenderOptions {
            mlp_unroll: 3,
            ..Default::default()
        };
        let t = MlpTile::resolve(&opts, new).expect("in range");
        assert_eq!((t.spt, t.acc, t.unroll), (4, 2, 3));
        let opts = RenderOptions {
            mlp_unroll: MAX_UNROLL + 1,
            ..Default::default()
        };
        let err = MlpTile::resolve(&opts, old).expect_err("out of range");
        assert!(err.to_string().contains("--mlp-unroll 17"), "{err}");
    }
}
