//! What a render is asked for ([`RenderOptions`]: tiles, levels, the MLP path and tile, the
//! approximations and their thresholds), the checks of those options and of the rays, and the
//! renderer's errors.

use crate::model::NumericMode;
use crate::nerf::occupancy::GRID_RES;
use crate::rays::Rays;

pub use crate::nerf::error::{RenderError, Setting};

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
    pub spent_below: f32,
    /// Early ray termination in the last level: its samples are evaluated in segments of
    /// `segment` per ray, near to far (foreground, then background), and a ray whose
    /// transmittance in front of a segment is below this gets no further MLP work (σ = 0 and
    /// rgb = 0 for the samples left). Every output moves by at most this times the largest value
    /// it can take (colour: 1 per channel; depth: the largest depth). 0 (the default): exact.
    pub stop_below: f32,
    /// Samples per ray and segment of early ray termination (1..=`MAX_SAMPLES`).
    pub segment: u32,
    /// Leave out samples in known-empty space: cells of the occupancy grids
    /// ([`crate::nerf::occupancy`], foreground and background) where the level's σ stays below
    /// this get σ = 0 and no MLP work. 0 (the default): exact. The grids are built from the
    /// model on first use.
    pub empty_below: f32,
    /// The background grid's threshold (σ per unit of 1/r, its intervals' unit); `None`: as
    /// `empty_below`. Used where `empty_below > 0`.
    pub empty_below_bg: Option<f32>,
    /// Cells per axis of the foreground grid (the background's: a quarter, at least 4), and of
    /// the density lattices of `coarse_lattice`.
    pub empty_grid: u32,
    /// The levels before the last take their foreground σ from a density lattice of their own
    /// net (`empty_grid` cells per axis, trilinear: [`crate::nerf::lattice::DensityLattice`])
    /// instead of its MLP: they only place the last level's samples, so the lattice places them
    /// at no MLP cost. An approximation (the last level's samples move), measured like the
    /// others; only where the last level alone is returned (`all_levels = false`). The lattice
    /// is the occupancy grid's: built on first use, shared with it.
    pub coarse_lattice: bool,
    /// Per-ray importance counts in the last level (0, the default: off, every ray draws all
    /// of its importance samples): a volume's ray draws a subset of the level's `n` new
    /// samples, every s-th of the exact render's, between w and 2w of them for w =
    /// ⌈adaptive·c⌉ (all where 2w > n; [`crate::reference::sample::adaptive_draws`]), `c` the
    /// volume's share of the ray's colour at the level before (foreground: its opacity Σ w;
    /// background: the foreground's transmittance `bg_lambda` times its own Σ w) — all of
    /// them for a volume that gives most of the colour, few for one that hardly colours the
    /// ray. The slots left unused get no MLP work and no weight (the render
    /// equals one with only the drawn samples). An approximation, measured like the others.
    pub adaptive: f32,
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
    /// fp32, one straight-line dispatch per layer over slices of samples (the same numbers
    /// as `Portable`); the default on Mesa ≥ 26 llvmpipe, where it is 2-3x faster.
    Layered,
}

impl MlpChoice {
    /// Whether the levels run the layered MLP on `info` (where no cooperative-matrix path was
    /// chosen): asked for, or by default on a CPU driver that keeps straight-line code
    /// straight (Mesa ≥ 26 llvmpipe; Mesa 25 unrolls it into minutes of compile and runs it
    /// slower than the fused kernel, docs/PERFORMANCE.md).
    pub fn layered(self, info: &crate::gpu::DeviceInfo) -> bool {
        match self {
            MlpChoice::Layered => true,
            MlpChoice::Auto => CpuDriver::of(info) == Some(CpuDriver::Llvmpipe26),
            MlpChoice::Portable | MlpChoice::Coopmat => false,
        }
    }
}

impl RenderOptions {
    /// Whether a render of a model of `cfg` runs the background volume: asked for
    /// ([`RenderOptions::background`]) and there (a bounded scene has none; `record_level`
    /// leaves it out whatever the options say).
    pub fn background_pass(&self, cfg: &crate::model::ModelConfig) -> bool {
        self.background && cfg.background.is_nerf()
    }

    /// Whether level `m` of `levels` takes its foreground σ from a density lattice
    /// ([`RenderOptions::coarse_lattice`]: every level before the last).
    pub fn lattice_at(&self, m: usize, levels: usize) -> bool {
        self.coarse_lattice && m + 1 < levels
    }

    /// The occupancy grids' thresholds, [foreground, background].
    pub fn empty_thresholds(&self) -> [f32; 2] {
        [
            self.empty_below,
            self.empty_below_bg.unwrap_or(self.empty_below),
        ]
    }
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            tile_rays: 4096,
            debug: false,
            all_levels: true,
            spent_below: 0.0,
            stop_below: 0.0,
            segment: 16,
            empty_below: 0.0,
            empty_below_bg: None,
            empty_grid: 128,
            coarse_lattice: false,
            adaptive: 0.0,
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
    /// The tile for a device, from what limits it:
    ///
    /// | device | tile | why |
    /// |---|---|---|
    /// | CPU, Mesa ≥ 26 llvmpipe | [`MlpTile::CHUNKED`] 4 x 8, 8 inputs per chunk | the 4 x 8 accumulators stay in the 32 ymm registers when 8 inputs are unrolled: 1.15–1.8x on the tiny preset (docs/PERFORMANCE.md) |
    /// | CPU, older Mesa | [`MlpTile::LARGE`] 8 x 16 | Mesa 25 loads each uniform weight behind a bounds-check branch; only 8 samples per load amortise it (measured fastest) |
    /// | GPU (any vendor) | [`MlpTile::GPU`] 1 x 16, 4 inputs per chunk | parallelism comes from the samples (a tile has 10⁵–10⁶), so one sample per invocation; its activations (`act[SPT·ROWS]`, 1 KiB at width 256, against 8 KiB for 8 samples) and 16 accumulators keep register pressure in the range a GPU holds without spilling to local memory at full occupancy; the unrolled chunk gives each weight load 4 independent FMAs |
    ///
    /// The GPU row is reasoned, not measured (no GPU was available when it was set); every
    /// tile gives the same numbers (tests/forward_oracle.rs runs them on lavapipe).
    pub fn default_for(info: &crate::gpu::DeviceInfo) -> Self {
        match CpuDriver::of(info) {
            None => Self::GPU,
            Some(CpuDriver::Llvmpipe26) => Self::CHUNKED,
            Some(CpuDriver::Other) => Self::LARGE,
        }
    }

    /// One sample per invocation, 16 outputs, 4 inputs per chunk (GPUs).
    pub const GPU: Self = Self {
        spt: 1,
        acc: 4,
        unroll: 4,
    };

    /// The large tile: 8 samples x 16 outputs, inputs one at a time (Mesa 25 and other CPUs).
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

    /// The options' shape, each 0 taken from `default_for(info)`, with the ranges checked.
    pub fn resolve(
        opts: &RenderOptions,
        info: &crate::gpu::DeviceInfo,
    ) -> Result<Self, RenderError> {
        let d = Self::default_for(info);
        let pick = |v: u32, default: u32, max: u32, setting: Setting, what: &str| match v {
            0 => Ok(default),
            n if n <= max => Ok(n),
            n => Err(RenderError::setting(
                setting,
                n,
                format!("{what} must be 1..={max}"),
            )),
        };
        Ok(Self {
            spt: pick(
                opts.mlp_spt,
                d.spt,
                MAX_SAMPLES_PER_THREAD,
                Setting::MlpSpt,
                "samples per invocation",
            )?,
            acc: pick(
                opts.mlp_acc,
                d.acc,
                MAX_ACC_BLOCKS,
                Setting::MlpAcc,
                "vec4 output blocks per tile",
            )?,
            unroll: pick(
                opts.mlp_unroll,
                d.unroll,
                MAX_UNROLL,
                Setting::MlpUnroll,
                "inputs per unrolled chunk",
            )?,
        })
    }
}

/// Which kind of CPU driver a device is, for the kernels' tile shapes (None: a GPU).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum CpuDriver {
    /// Mesa ≥ 26 llvmpipe: fused multiply-adds, vector gathers.
    Llvmpipe26,
    /// Mesa 25 llvmpipe (bounds-checked scalar uniform loads) and any other CPU driver.
    Other,
}

impl CpuDriver {
    pub(crate) fn of(info: &crate::gpu::DeviceInfo) -> Option<CpuDriver> {
        if info.kind != "CPU" {
            return None;
        }
        Some(match crate::gpu::mesa_major(&info.driver) {
            Some(major) if major >= 26 && info.driver.contains("llvmpipe") => Self::Llvmpipe26,
            _ => Self::Other,
        })
    }
}

/// Checks the leaving-out options: thresholds in range, a grid resolution the grid accepts.
pub(crate) fn check_empty(opts: &RenderOptions) -> Result<(), RenderError> {
    if !(0.0..1.0).contains(&opts.spent_below) {
        return Err(RenderError::setting(
            Setting::SpentBelow,
            opts.spent_below,
            "a transmittance threshold in [0, 1) (0 = exact)",
        ));
    }
    check_early_stop(opts.stop_below, opts.segment)?;
    check_threshold(opts.empty_below, Setting::EmptyBelow)?;
    if let Some(bg) = opts.empty_below_bg {
        check_threshold(bg, Setting::EmptyBelowBg)?;
        if opts.empty_below == 0.0 {
            return Err(RenderError::setting(
                Setting::EmptyBelowBg,
                bg,
                "needs the foreground's threshold too (the grids are built where it is > 0)",
            ));
        }
    }
    if !(opts.adaptive >= 0.0 && opts.adaptive.is_finite()) {
        return Err(RenderError::setting(
            Setting::AdaptiveSamples,
            opts.adaptive,
            "importance samples for a volume that gives a ray its whole colour, > 0 and finite (0 = off, every ray draws all of them)",
        ));
    }
    if opts.empty_below > 0.0 || opts.coarse_lattice {
        check_grid(opts.empty_grid)?;
    }
    Ok(())
}

/// Checks that a render with `opts` can use the coarse levels' density lattice: it computes
/// no colour for them, so only where the last level alone is returned.
pub(crate) fn check_lattice(opts: &RenderOptions) -> Result<(), RenderError> {
    if opts.coarse_lattice && opts.all_levels {
        return Err(RenderError::setting(
            Setting::CoarseLattice,
            "",
            "the levels before the last take σ from a lattice and compute no colour, so it applies where only the last level is returned (render, eval, bench), not where every level is (render-rays)",
        ));
    }
    Ok(())
}

/// Checks early ray termination's settings (the renderer's and the trainer's `--early-stop`,
/// `--segment`): a transmittance threshold in [0, 1) (0 = off) and 1..=MAX_SAMPLES samples
/// per segment.
pub fn check_early_stop(stop_below: f32, segment: u32) -> Result<(), RenderError> {
    if !(0.0..1.0).contains(&stop_below) {
        return Err(RenderError::setting(
            Setting::StopBelow,
            stop_below,
            "a transmittance threshold ε in (0, 1) (0 = exact, no early stop)",
        ));
    }
    let max_seg = crate::abi::render::MAX_SAMPLES as u32;
    if !(1..=max_seg).contains(&segment) {
        return Err(RenderError::setting(
            Setting::Segment,
            segment,
            format!("samples per ray and segment must be 1..={max_seg}"),
        ));
    }
    Ok(())
}

/// Checks an empty-space density threshold (σ below it counts as empty; 0 = exact).
pub(crate) fn check_threshold(sigma_below: f32, setting: Setting) -> Result<(), RenderError> {
    if !(sigma_below >= 0.0 && sigma_below.is_finite()) {
        return Err(RenderError::setting(
            setting,
            sigma_below,
            "a density threshold ≥ 0 (0 = exact)",
        ));
    }
    Ok(())
}

/// Checks an occupancy-grid resolution (cells per axis of the foreground grid).
pub(crate) fn check_grid(res: u32) -> Result<(), RenderError> {
    if !GRID_RES.contains(&res) {
        return Err(RenderError::setting(
            Setting::EmptyGrid,
            res,
            format!(
                "cells per axis must be {}..={}",
                GRID_RES.start(),
                GRID_RES.end()
            ),
        ));
    }
    Ok(())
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
        // The twin's intersect_sphere test, in float32 as the official code computes it.
        if !(crate::rays::chord_midpoint_sq_f32(o, d) < 1.0) {
            return bad(format!("origin {o:?} direction {d:?}: the ray's line does not cross the unit sphere (cameras must lie inside it; normalise the scene)"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mlp_tile_defaults_follow_the_driver() {
        let old = "llvmpipe Mesa 25.0.7-2~bpo12+1 (LLVM 15.0.6)";
        let new = "llvmpipe Mesa 26.2.6-1 (LLVM 22.1.0)";
        let mesa_major = crate::gpu::mesa_major;
        assert_eq!(mesa_major(old), Some(25));
        assert_eq!(mesa_major(new), Some(26));
        assert_eq!(mesa_major("NVIDIA 580.95.05"), None);
        let big = MlpTile {
            spt: 8,
            acc: 4,
            unroll: 1,
        };
        let dev = |driver: &str, kind: &str| crate::gpu::DeviceInfo {
            driver: driver.into(),
            kind: kind.into(),
            ..Default::default()
        };
        let (old, new) = (dev(old, "CPU"), dev(new, "CPU"));
        assert_eq!(MlpTile::default_for(&old), big);
        assert_eq!(
            MlpTile::default_for(&dev("NVIDIA 580.95.05", "discrete GPU")),
            MlpTile::GPU
        );
        assert_eq!(
            MlpTile::default_for(&dev("radv Mesa 26.0", "integrated GPU")),
            MlpTile::GPU
        );
        assert_eq!(
            MlpTile::default_for(&new),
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
        let t = MlpTile::resolve(&opts, &new).expect("in range");
        assert_eq!((t.spt, t.acc, t.unroll), (4, 2, 3));
        let opts = RenderOptions {
            mlp_unroll: MAX_UNROLL + 1,
            ..Default::default()
        };
        let err = MlpTile::resolve(&opts, &old).expect_err("out of range");
        assert!(
            matches!(&err, RenderError::Setting { setting: Setting::MlpUnroll, value, .. } if value == "17"),
            "{err}"
        );
    }
}
