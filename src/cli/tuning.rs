//! The flags that tune a render (`RenderTuning`: batching, MLP path and tile, the knobs that
//! leave samples out, `--fast`), shared by render, eval, bench and demo; the renderer they
//! build; and the `--fast` probe of a job.

use clap::Args;

use super::{MlpArg, NumericArg};

/// A job's ground truth, frame by frame: the image of frame `i` (row-major linear colours of
/// its camera's size). Only the probed frames are asked for.
pub type Truth<'a> = &'a dyn Fn(usize) -> anyhow::Result<Vec<[f64; 3]>>;

/// The probe of a job of `cams` (see [`nerfpp::nerf::fast`]): every knob set, with grids
/// sized to the job, on rays spanning its frames (about a tenth of the exact job), against
/// the exact render, under a budget of `budget` dB, and against the frames' images where
/// `truth` gives them; the table goes to stderr.
pub fn probe_job(
    renderer: &mut nerfpp::nerf::Renderer,
    cams: &[nerfpp::rays::Camera],
    min_depth: f32,
    opts: &nerfpp::nerf::RenderOptions,
    budget: f64,
    truth: Option<Truth<'_>>,
) -> anyhow::Result<nerfpp::nerf::fast::Probe> {
    use anyhow::Context as _;
    use nerfpp::nerf::fast;
    fast::check_budget(budget)?;
    let job_rays: usize = cams.iter().map(|c| c.width * c.height).sum();
    // Grids sized to the job (their build is a fixed cost a short job cannot carry).
    let grid = fast::grid_for_job(job_rays, renderer.config(), opts.empty_grid);
    let knobs = fast::candidates(grid);
    let n_rays = fast::probe_size(job_rays, knobs.len());
    let rays = fast::path_probe(cams, min_depth, n_rays);
    nerfpp::nerf::check_rays(&rays).context("the probe's rays")?;
    // The probed pixels' ground truth, in the probe's order.
    let truth = match truth {
        Some(image_of) => {
            let mut t = Vec::with_capacity(rays.len());
            for (f, at) in fast::path_probe_pixels(cams, n_rays) {
                let img = image_of(f)?;
                anyhow::ensure!(
                    img.len() == cams[f].width * cams[f].height,
                    "frame {f}: its image has {} pixels, its camera {}x{}",
                    img.len(),
                    cams[f].width,
                    cams[f].height
                );
                t.extend(at.iter().map(|&(p, _)| img[p]));
            }
            Some(t)
        }
        None => None,
    };
    eprintln!(
        "--fast: probing {} knob sets on {} rays from {} of the {} frames (about {:.0} % of the exact job), budget ≥ {budget} dB PSNR to the exact render ...",
        knobs.len(),
        rays.len(),
        cams.len().min(fast::PROBE_FRAMES),
        cams.len(),
        100.0 * (knobs.len() + 2) as f64 * rays.len() as f64 / job_rays.max(1) as f64
    );
    let (_, p) = fast::choose_with_truth(
        renderer,
        &rays,
        truth.as_deref(),
        opts,
        budget,
        &knobs,
        &probe_progress,
    )?;
    eprintln!("{}", p.report());
    Ok(p)
}

/// A plot title's subject: the model file's name (None: the bundled model), the device, the
/// frame size.
pub fn plot_subject(
    model: Option<&std::path::Path>,
    device: &str,
    (w, h): (usize, usize),
) -> String {
    let name = model.map_or_else(
        || "the bundled model".into(),
        |m| {
            m.file_name().map_or_else(
                || m.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            )
        },
    );
    format!("{name} on {device}, {w}x{h}")
}

/// What a probe plot's quality axis measures against.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlotAgainst {
    /// The exact render (`render --fast`): the exact render at the top.
    Exact,
    /// The probed views' images (`eval --fast`, `demo`): the exact render among the points.
    Truth,
}

/// The probe's quality-against-time plot: PSNR (to the exact render or to the images, as
/// `against` says) against the seconds a frame of `frame_rays` rays takes at each set's
/// probe rate, the exact render a point of its own, the Pareto front drawn, `first` (the
/// job's set) in red, the budget drawn (a line on the PSNR-to-exact axis; hollow markers for
/// the sets outside it otherwise); `subject` (model, device, frame size) in the title.
pub fn write_probe_plot(
    path: &std::path::Path,
    p: &nerfpp::nerf::fast::Probe,
    (frame_rays, subject): (usize, &str),
    first: nerfpp::nerf::fast::Knobs,
    against: PlotAgainst,
) -> anyhow::Result<()> {
    use nerfpp::nerf::fast::Knobs;
    use nerfpp::plot::{Budget, Point, Scatter};
    let rate = p.exact_rays_per_s.max(1e-9);
    let truth = against == PlotAgainst::Truth;
    anyhow::ensure!(
        !truth || p.exact_psnr_to_truth.is_some(),
        "{}: the probe has no ground truth to plot against",
        path.display()
    );
    let mut points = vec![Point {
        label: "exact render".into(),
        seconds: frame_rays as f64 / rate,
        value: if truth {
            p.exact_psnr_to_truth.unwrap_or(f64::NAN)
        } else {
            f64::INFINITY
        },
        within_budget: None,
    }];
    points.extend(p.rows.iter().map(|r| {
        Point {
            label: r
                .flags
                .replace("--", "")
                .replace("empty-below", "empty")
                .replace("adaptive-samples", "adaptive"),
            seconds: frame_rays as f64 / (rate * r.speedup.max(1e-9)),
            value: if truth {
                r.psnr_to_truth.unwrap_or(f64::NAN)
            } else {
                r.psnr_to_exact
            },
            within_budget: Some(r.within_budget),
        }
    }));
    let chosen = if first == Knobs::exact() {
        Some(0)
    } else {
        p.rows.iter().position(|r| r.knobs == first).map(|i| i + 1)
    };
    let budget_label = format!("budget {} dB", p.min_psnr);
    let outside = format!(
        "outside the budget: under {} dB PSNR to the exact render on the probe",
        p.min_psnr
    );
    let (title, y) = if truth {
        (
            format!("{subject}: the probe's knob sets, PSNR to the images against seconds per view ({} probe rays)", p.rays),
            "PSNR to the images on the probe's pixels (dB)",
        )
    } else {
        (
            format!("{subject}: the probe's knob sets, PSNR to the exact render against seconds per frame ({} probe rays)", p.rays),
            "PSNR to the exact render (dB)",
        )
    };
    let scatter = Scatter {
        title: &title,
        x_label: if truth {
            "seconds per view"
        } else {
            "seconds per frame"
        },
        y_label: y,
        points: &points,
        chosen: chosen.map(|c| {
            (
                c,
                "the set the job starts with (the fastest within the budget)",
            )
        }),
        budget_line: (!truth).then_some(Budget {
            value: p.min_psnr,
            label: &budget_label,
            meaning: "the PSNR to the exact render every frame must keep",
        }),
        outside_budget: Some(&outside),
    };
    let drawn = nerfpp::plot::scatter_png(path, &scatter)?;
    eprintln!(
        "quality against time: {}{}",
        path.display(),
        if drawn.has_font {
            ""
        } else {
            " (no TrueType font found: drawn without text; set NERFPP_FONT)"
        }
    );
    Ok(())
}

/// A probe's progress on stderr: `knob set i/n`, then a newline.
pub fn probe_progress(i: usize, n: usize) {
    if i < n {
        eprint!("\r  knob set {}/{n} ", i + 1);
    } else {
        eprintln!();
    }
}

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

/// A renderer for `opts`, with its occupancy grids built up front (and said so on stderr)
/// where `--empty-below` asks for them, so that the build is not hidden in the first frame.
pub fn renderer(
    ctx: &nerfpp::gpu::Context,
    model: &nerfpp::model::Model,
    opts: &nerfpp::nerf::RenderOptions,
) -> anyhow::Result<nerfpp::nerf::Renderer> {
    let mut r = nerfpp::nerf::Renderer::new(ctx, model, opts)?;
    if opts.empty_below > 0.0 {
        let t = std::time::Instant::now();
        let [a_fg, a_bg] =
            nerfpp::nerf::occupancy::cell_opacity(opts.empty_thresholds(), opts.empty_grid);
        eprintln!(
            "building occupancy grids ({}³ fg, {}⁴ bg cells, σ < {} fg, {} bg: opacity α < {a_fg:.2e} over a fg cell edge, {a_bg:.2e} over a bg 1/r bin) ...",
            opts.empty_grid,
            nerfpp::nerf::occupancy::bg_res_for(opts.empty_grid),
            opts.empty_thresholds()[0],
            opts.empty_thresholds()[1]
        );
        let g = r.occupancy(opts.empty_grid, opts.empty_thresholds())?;
        let last = g.levels.len() - 1;
        eprintln!(
            "occupancy grids built in {:.1} s: last level {:.0} % of the fg cells, {:.0} % of the bg cells occupied",
            t.elapsed().as_secs_f64(),
            100.0 * g.occupied_fraction(last),
            100.0 * g.bg_occupied_fraction(last)
        );
    }
    if opts.coarse_lattice {
        let t = std::time::Instant::now();
        eprintln!(
            "building the coarse levels' density lattices ({}³ cells) ...",
            opts.empty_grid
        );
        r.density_lattices(opts.empty_grid)?;
        eprintln!(
            "density lattices built in {:.1} s",
            t.elapsed().as_secs_f64()
        );
    }
    Ok(r)
}

impl RenderTuning {
    /// `model` with the sample counts of `--samples`, where given.
    pub fn with_samples(
        &self,
        mut model: nerfpp::model::Model,
    ) -> anyhow::Result<nerfpp::model::Model> {
        if let Some(s) = &self.samples {
            let levels = model.config.cascade_samples.len();
            let list = s
                .iter()
                .map(|n| n.to_string())
                .collect::<Vec<_>>()
                .join(",");
            anyhow::ensure!(
                s.len() == levels,
                "--samples {list}: the model has {levels} cascade levels, so give {levels} counts"
            );
            model.config.cascade_samples = s.clone();
            // What every model file must satisfy, and what the fused kernels hold.
            model
                .config
                .validate()
                .map_err(|e| anyhow::anyhow!("--samples {list}: {e}"))?;
            nerfpp::nerf::params::descriptors(&model)
                .map_err(|e| anyhow::anyhow!("--samples {list}: {e}"))?;
        }
        Ok(model)
    }

    /// Whether `--fast` (or `--min-psnr`) asks for a probe.
    pub fn fast(&self) -> bool {
        self.fast || self.min_psnr.is_some()
    }

    /// With `--fast`: probes the knob sets on rays spanning `cams` (against `truth` too, where
    /// given) and returns the chosen options and the figures (see [`RenderTuning::probe`]);
    /// else `opts` as they are.
    pub fn choose(
        &self,
        renderer: &mut nerfpp::nerf::Renderer,
        cams: &[nerfpp::rays::Camera],
        min_depth: f32,
        opts: nerfpp::nerf::RenderOptions,
        truth: Option<Truth<'_>>,
    ) -> anyhow::Result<(
        nerfpp::nerf::RenderOptions,
        Option<nerfpp::nerf::fast::Probe>,
    )> {
        if !self.fast() || cams.is_empty() {
            return Ok((opts, None));
        }
        let p = self.probe(renderer, cams, min_depth, &opts, truth)?;
        Ok((p.chosen.apply(&opts), Some(p)))
    }

    /// The probe of a job of `cams` under `--min-psnr` (see [`probe_job`]).
    pub fn probe(
        &self,
        renderer: &mut nerfpp::nerf::Renderer,
        cams: &[nerfpp::rays::Camera],
        min_depth: f32,
        opts: &nerfpp::nerf::RenderOptions,
        truth: Option<Truth<'_>>,
    ) -> anyhow::Result<nerfpp::nerf::fast::Probe> {
        let budget = self
            .min_psnr
            .unwrap_or(nerfpp::nerf::fast::DEFAULT_MIN_PSNR);
        probe_job(renderer, cams, min_depth, opts, budget, truth)
    }

    pub fn options(
        &self,
        debug: bool,
        model: &nerfpp::model::Model,
    ) -> nerfpp::nerf::RenderOptions {
        nerfpp::nerf::RenderOptions {
            tile_rays: self.tile_rays,
            debug,
            all_levels: true,
            spent_below: self.skip_spent,
            stop_below: self.early_stop,
            segment: self.segment,
            empty_below: self.empty_below,
            empty_below_bg: self.empty_below_bg,
            empty_grid: self.empty_grid,
            coarse_lattice: self.coarse_lattice,
            adaptive: self.adaptive_samples,
            mlp_spt: self.mlp_spt,
            mlp_acc: self.mlp_acc,
            mlp_unroll: self.mlp_unroll,
            numeric: self
                .numeric
                .map(Into::into)
                .unwrap_or_else(|| model.numeric_mode()),
            // A bounded scene has no background volume.
            background: model.config.background.is_nerf(),
            mlp: self.mlp.into(),
            bg_pdf: None,
        }
    }
}
