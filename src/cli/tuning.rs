//! The flags that tune a render (`RenderTuning`: batching, MLP path and tile, the knobs that
//! leave samples out, `--fast`), shared by render, eval, bench and demo, and the library's
//! settings they make ([`nerfpp::job::RenderTuning`]).

use clap::Args;

use super::{MlpArg, NumericArg};

/// How the forward renderer batches work.
#[derive(Args, Debug, Clone)]
pub struct RenderTuning {
    /// Rays per GPU batch (device memory is bounded by this, not by the image).
    #[arg(long, default_value_t = 4096)]
    pub tile_rays: usize,
    /// Samples each portable fused-MLP invocation carries (1..=8; 0 = the driver's default:
    /// 1 on GPUs, 4 on Mesa 26+ llvmpipe, 8 on other CPUs; `nerfpp info` prints it). Every
    /// tile shape gives the same numbers.
    #[arg(long, default_value_t = 0)]
    pub mlp_spt: u32,
    /// Vec4 output blocks per portable fused-MLP tile, i.e. 4·N output neurons (1..=8; 0 = the
    /// driver's default: 4 on GPUs and most CPUs, 2 on Mesa 26+ llvmpipe).
    #[arg(long, default_value_t = 0)]
    pub mlp_acc: u32,
    /// Inputs per unrolled chunk of the portable fused MLP's multiply-add loop (1..=16; 0 = the
    /// driver's default: 4 on GPUs, 8 on Mesa 26+ llvmpipe, 1 on other CPUs). Longer chunks
    /// compile longer.
    #[arg(long, default_value_t = 0)]
    pub mlp_unroll: u32,
    /// Numeric mode: `official` reproduces the official code's arithmetic and quirks, `robust`
    /// fixes what is broken (docs/USAGE.md, "Numeric modes"). Default: the model's metadata
    /// `numeric_mode`, else `official`.
    #[arg(long, value_enum)]
    pub numeric: Option<NumericArg>,
    /// Fused-MLP path: `auto` takes the cooperative-matrix fp16 kernel where the device lists
    /// a usable VK_KHR_cooperative_matrix shape (see `nerfpp info`), else the portable fp32
    /// kernel; `portable` / `coopmat` force one (coopmat fails clearly where unavailable).
    #[arg(long, value_enum, default_value = "auto")]
    pub mlp: MlpArg,
    /// Leave out the background behind a spent foreground: rays whose foreground transmittance
    /// is below EPS get no background MLP work at the last level, which changes every output by
    /// less than EPS (`bench --knobs` measures the saving and the error). 0: exact.
    #[arg(long, value_name = "EPS", default_value_t = 0.0)]
    pub skip_spent: f32,
    /// Early ray termination: the last level's samples are evaluated in segments of
    /// `--segment` per ray, near to far (foreground, then background), and a ray whose
    /// transmittance in front of a segment is below EPS gets no further MLP work. Every output
    /// moves by at most EPS times the largest value it can take. EPS in (0, 1); 0: exact.
    #[arg(long, value_name = "EPS", default_value_t = 0.0)]
    pub early_stop: f32,
    /// Samples per ray in each segment of `--early-stop` (1..=512): shorter segments stop
    /// sooner, at the cost of more (smaller) dispatches.
    #[arg(long, value_name = "N", default_value_t = 16)]
    pub segment: u32,
    /// The fastest approximations within an error budget: a probe of a few hundred to a few
    /// thousand rays spread over the whole job (about a tenth of its exact time) is rendered
    /// exactly and with each knob set (early ray termination, known-empty space, the coarse
    /// level's density lattice, per-ray importance counts, combined); the fastest whose PSNR
    /// to the exact render is at least `--min-psnr` is used (the exact render where none is).
    /// `render` then checks every frame: a random subset of its pixels (stratified over
    /// the image, leaning on the render's edges, where errors sit) is rendered exactly, and a frame whose estimated PSNR to exact has a 99 % lower bound
    /// under the budget is rendered again with a milder set, ultimately exactly (its first try
    /// is the set with `--pixel-interp`'s image-space interpolation on top); render.json
    /// holds each frame's knobs, estimate, bound and seconds. The probe's table goes to stderr
    /// and into the job's JSON summary. Overrides the knob flags above.
    #[arg(long)]
    pub fast: bool,
    /// Error budget of `--fast` (implies it): dB of PSNR to the exact render, measured on the
    /// probe and, for `render --path`, held on every frame. Default 45 (an error that costs ≤ 0.1 dB against the ground truth for renders up to
    /// ~32 dB PSNR).
    #[arg(long, value_name = "DB")]
    pub min_psnr: Option<f64>,
    /// Leave out samples in known-empty space: occupancy grids are built from the model's own
    /// nets (foreground: σ at every cell corner and centre; background: over (x', y', z', 1/r)
    /// alike; one cell of margin), and samples in cells where σ stays below SIGMA get σ = 0 and
    /// no MLP work. SIGMA is an opacity over a cell: a ray crossing a clear cell along an edge
    /// collects less than α = 1 − exp(−SIGMA·2/N) (N = --empty-grid; σ 0.1 at 128 cells: α <
    /// 1.6e-3), which the grid build prints. An approximation: `bench --knobs` measures its
    /// saving and error. 0: exact.
    #[arg(long, value_name = "SIGMA", default_value_t = 0.0)]
    pub empty_below: f32,
    /// The background grid's own threshold (with `--empty-below`; default: the same SIGMA).
    /// The background's σ is a density per unit of 1/r, the unit of its intervals, so the same
    /// opacity takes other values there than in the foreground.
    #[arg(long, value_name = "SIGMA")]
    pub empty_below_bg: Option<f32>,
    /// Cells per axis of the foreground occupancy grid over [-1, 1]³ (4..=256); the background
    /// grid has a quarter of it per axis (at least 4).
    #[arg(long, value_name = "N", default_value_t = 128)]
    pub empty_grid: u32,
    /// The coarse level's foreground σ from a density lattice of its own net (`--empty-grid`
    /// cells per axis, trilinear; built once, shared with the occupancy grid) instead of its
    /// MLP: the coarse level only places the fine level's samples, so they are placed at no
    /// MLP cost. An approximation (the fine samples move a little): `bench --knobs` measures it.
    /// Not for render-rays (it returns the coarse level too).
    #[arg(long)]
    pub coarse_lattice: bool,
    /// Per-ray importance counts in the last level: in each volume a ray draws w = ⌈K·c⌉ to
    /// 2w of the level's n importance samples — every s-th of the exact render's, s the
    /// largest power of two with w·s ≤ n, so all of them where 2w > n — c that volume's share
    /// of the ray's colour at the level before (foreground: its opacity; background: what the
    /// foreground lets through times the background's opacity): a volume that gives a ray most
    /// of its colour keeps every sample, one that hardly colours it few. 0: off (every ray
    /// draws all). An approximation: `bench --knobs` measures it (e.g. 32 at the paper's 64+128).
    #[arg(long, value_name = "K", default_value_t = 0.0)]
    pub adaptive_samples: f32,
    /// Samples per cascade level for this run, e.g. `64,128` (the paper's counts); default:
    /// the model's own (its config's `cascade_samples`). The weights are the same, only the
    /// quadrature changes: one count per level, each at least 3, the last level's sum within
    /// what the fused kernels hold (512).
    #[arg(long, value_name = "N,N", value_delimiter = ',')]
    pub samples: Option<Vec<usize>>,
}

impl RenderTuning {
    /// The library's settings these flags make.
    pub fn settings(&self) -> nerfpp::job::RenderTuning {
        nerfpp::job::RenderTuning {
            tile_rays: self.tile_rays,
            mlp_spt: self.mlp_spt,
            mlp_acc: self.mlp_acc,
            mlp_unroll: self.mlp_unroll,
            numeric: self.numeric.map(Into::into),
            mlp: self.mlp.into(),
            skip_spent: self.skip_spent,
            early_stop: self.early_stop,
            segment: self.segment,
            fast: self.fast,
            min_psnr: self.min_psnr,
            empty_below: self.empty_below,
            empty_below_bg: self.empty_below_bg,
            empty_grid: self.empty_grid,
            coarse_lattice: self.coarse_lattice,
            adaptive_samples: self.adaptive_samples,
            samples: self.samples.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use clap::Parser as _;

    #[derive(clap::Parser)]
    struct Flags {
        #[command(flatten)]
        tuning: super::RenderTuning,
    }

    /// No flag given: the library's defaults, and the same debug text (the frames key hashes
    /// it), flag for field.
    #[test]
    fn the_flags_defaults_are_the_librarys() {
        let flags = Flags::parse_from(["nerfpp"]).tuning;
        assert_eq!(flags.settings(), nerfpp::job::RenderTuning::default());
        let set = Flags::parse_from([
            "nerfpp",
            "--tile-rays",
            "7",
            "--mlp-spt",
            "2",
            "--mlp-acc",
            "3",
            "--mlp-unroll",
            "4",
            "--numeric",
            "robust",
            "--mlp",
            "portable",
            "--skip-spent",
            "0.5",
            "--early-stop",
            "0.25",
            "--segment",
            "8",
            "--fast",
            "--min-psnr",
            "40",
            "--empty-below",
            "0.1",
            "--empty-below-bg",
            "0.2",
            "--empty-grid",
            "64",
            "--coarse-lattice",
            "--adaptive-samples",
            "32",
            "--samples",
            "8,16",
        ])
        .tuning;
        let text = format!("{set:?}");
        assert_eq!(format!("{:?}", set.settings()), text);
        assert!(
            text.contains("numeric: Some(Robust)") && text.contains("samples: Some([8, 16])"),
            "{text}"
        );
    }
}
