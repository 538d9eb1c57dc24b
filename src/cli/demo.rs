//! `nerfpp demo`: the README's main job. Renders the built-in scene's camera path with the
//! bundled model — trained by the official NeRF++ code on that scene — twice: exactly, and with
//! `--fast` (the knobs a probe spanning the path picks within 45 dB of the exact render, every
//! frame checked against exact pixels as `render --fast` checks it); evaluates every frame of
//! both against the exact ray-traced ground truth, prints the two side by side (seconds per
//! frame, MLP evaluations per ray, PSNR/SSIM, the checks), and draws `contact_sheet.png` (four
//! frames: exact | --fast | truth | the difference magnified, their PSNRs under them) and
//! `fast.png` (the probe's PSNR to the truth against seconds per frame, per knob set).
//!
//! The bundled model is `assets/official_synth96_tiny.safetensors`: the official implementation's
//! checkpoint of 9,772 steps on the built-in scene at 96x72 (48 training views, 16+32 samples,
//! test PSNR 26.32 dB), its weights converted to nerfpp's safetensors (docs/ARCHITECTURE.md).

use std::time::Instant;

use anyhow::Context as _;
use indicatif::{ProgressBar, ProgressStyle};

use super::DemoArgs;
use nerfpp::model::Model;
use nerfpp::scene::synth::{self, SynthOptions};

/// The model the official code trained on the built-in scene.
pub const DEMO_MODEL: &[u8] = include_bytes!("../../assets/official_synth96_tiny.safetensors");

#[derive(serde::Serialize)]
struct FrameRow {
    name: String,
    psnr: f64,
    ssim: f64,
    seconds: f64,
    mlp_evals_per_ray: f64,
    /// The frame's check (`--fast`: what `render --fast` records per frame).
    check: Option<nerfpp::nerf::job::FrameRecord>,
}

/// One pass over the path: its rows and the seconds spent rendering.
#[derive(serde::Serialize)]
struct Pass {
    knobs: String,
    frames: Vec<FrameRow>,
    mean_psnr: f64,
    mean_ssim: f64,
    seconds_per_frame: f64,
    rays_per_second: f64,
    mlp_evals_per_ray: f64,
    /// The frames' colours, for the contact sheet.
    #[serde(skip)]
    images: Vec<Vec<[f64; 3]>>,
}

/// Renders one frame of a pass: its output and, for a checked frame, its record.
type FrameRender<'a> = dyn FnMut(
        &mut nerfpp::nerf::Renderer,
        usize,
        &nerfpp::scene::dataset::View,
    ) -> anyhow::Result<(
        nerfpp::output::RenderOutput,
        Option<nerfpp::nerf::job::FrameRecord>,
    )> + 'a;

pub fn run(a: DemoArgs) -> anyhow::Result<()> {
    let model = match &a.model {
        Some(p) => Model::load(p)?,
        None => Model::from_bytes(
            DEMO_MODEL,
            std::path::Path::new("assets/official_synth96_tiny.safetensors"),
        )
        .context("the bundled demo model")?,
    };
    let numeric = a
        .numeric
        .map(Into::into)
        .unwrap_or_else(|| model.numeric_mode());
    let scene = synth::cameras(&SynthOptions::default());
    let mut path = scene.splits["camera_path"].clone();
    if let Some(n) = a.frames {
        path.truncate(n);
    }
    anyhow::ensure!(!path.is_empty(), "--frames 0: nothing to render");
    let frames = a.out.join("frames");
    let fast_frames = a.out.join("frames_fast");
    let gt_dir = a.out.join("ground_truth");
    for d in [&frames, &fast_frames, &gt_dir] {
        std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
    }
    let ctx = a.device.context()?;
    let opts = nerfpp::nerf::RenderOptions {
        numeric,
        all_levels: false,
        ..Default::default()
    };
    let mut renderer = nerfpp::nerf::Renderer::new(&ctx, &model, &opts)?;
    let truth = write_truth(&path, &gt_dir)?;
    let t0 = Instant::now();
    let exact = render_pass(
        &mut renderer,
        &path,
        &truth,
        &frames,
        "exact",
        &mut |r, _, v| Ok((r.render(&v.camera().rays(1e-4), &opts)?, None)),
    )?;
    // --fast: the probe spreads over the whole path, as `render --fast`'s does, and every
    // frame checks itself against exact pixels and falls back where its bound breaks the
    // budget (nerf::job), as `render --fast`'s frames do.
    let (fast, probe, plan) = fast_pass(&mut renderer, &path, &truth, &fast_frames, &opts)?;
    let checks: Vec<_> = fast.frames.iter().filter_map(|f| f.check.clone()).collect();
    let checked = nerfpp::nerf::job::summarise(&checks, plan.min_psnr, plan.z);
    // The picture: a few frames side by side, and the probe's quality against time.
    let sheet = a.out.join("contact_sheet.png");
    write_sheet(&sheet, &path, &truth, &exact, &fast)?;
    let plot = a.out.join("fast.png");
    let v0 = &path[0];
    let subject =
        super::tuning::plot_subject(a.model.as_deref(), &ctx.info().name, (v0.width, v0.height));
    super::tuning::write_probe_plot(
        &plot,
        &probe,
        (v0.width * v0.height, &subject),
        probe.chosen,
        super::tuning::PlotAgainst::Truth,
    )?;
    let info = ctx.info();
    let origin = match &a.model {
        Some(p) => p.display().to_string(),
        None => {
            "bundled model (the official code's checkpoint of 9,772 steps on the built-in scene)"
                .into()
        }
    };
    println!(
        "nerfpp demo: built-in scene, camera path of {} frames, {}x{}",
        path.len(),
        path[0].width,
        path[0].height
    );
    println!("model       {origin}, {} numerics", numeric.name());
    println!("device      {} ({})", info.name, info.driver);
    println!(
        "frames      {} (exact), {} (--fast)",
        frames.display(),
        fast_frames.display()
    );
    println!("truth       {} (exact ray tracing)", gt_dir.display());
    print_passes(&exact, &fast);
    println!(
        "--fast      {:.2}x the exact render's speed, {:+.3} dB against the ground truth ({:.1} s in all, probe {:.1} s)",
        exact.seconds_per_frame / fast.seconds_per_frame,
        fast.mean_psnr - exact.mean_psnr,
        t0.elapsed().as_secs_f64(),
        probe.probe_seconds
    );
    println!(
        "checked     {} frames, {} fell back to a milder set ({} rendered exactly); lowest estimated PSNR to exact {}; the checks took {:.1} % of the time",
        checked.frames,
        checked.fell_back,
        checked.exact,
        checked
            .min_psnr_estimate
            .map_or_else(|| "-".into(), |v| format!("{v:.2} dB")),
        100.0 * checked.check_share
    );
    println!(
        "pictures    {} (frames side by side), {} (quality against time)",
        sheet.display(),
        plot.display()
    );
    let summary = serde_json::json!({
        "exact": exact, "fast": fast, "probe": probe, "checked": checked,
        "contact_sheet": sheet.display().to_string(), "quality_vs_time": plot.display().to_string(),
        "frames": exact.frames, "mean_psnr": exact.mean_psnr, "mean_ssim": exact.mean_ssim,
        "seconds_per_frame": exact.seconds_per_frame, "rays_per_second": exact.rays_per_second,
        "device": info.name, "driver": info.driver, "model": origin, "numeric": numeric.name(),
    });
    let json = a.out.join("demo.json");
    nerfpp::io::write_atomic(&json, serde_json::to_string_pretty(&summary)?.as_bytes())
        .with_context(|| format!("cannot write {}", json.display()))?;
    println!("summary     {}", json.display());
    Ok(())
}

/// The path's exact ray-traced ground truth, written to `dir` as PNGs.
fn write_truth(
    path: &[nerfpp::scene::dataset::View],
    dir: &std::path::Path,
) -> anyhow::Result<Vec<Vec<[f64; 3]>>> {
    let truth: Vec<Vec<[f64; 3]>> = path.iter().map(|v| synth::render_view(v).0).collect();
    for (v, gt) in path.iter().zip(&truth) {
        let gfile = dir.join(format!("{}.png", v.name));
        nerfpp::image_io::write_png(&gfile, v.width, v.height, gt)
            .with_context(|| format!("cannot write {}", gfile.display()))?;
    }
    Ok(truth)
}

/// The `--fast` pass: a probe spanning the whole path (as `render --fast`'s does) picks the
/// knobs, and every frame checks itself against exact pixels and falls back where its bound
/// breaks the budget (nerf::job), as `render --fast`'s frames do.
fn fast_pass(
    renderer: &mut nerfpp::nerf::Renderer,
    path: &[nerfpp::scene::dataset::View],
    truth: &[Vec<[f64; 3]>],
    dir: &std::path::Path,
    opts: &nerfpp::nerf::RenderOptions,
) -> anyhow::Result<(Pass, nerfpp::nerf::fast::Probe, nerfpp::nerf::job::Plan)> {
    let cams: Vec<_> = path.iter().map(|v| v.camera()).collect();
    let image_of = |i: usize| -> anyhow::Result<Vec<[f64; 3]>> { Ok(truth[i].clone()) };
    let probe = super::probe_job(
        renderer,
        &cams,
        1e-4,
        opts,
        nerfpp::nerf::fast::DEFAULT_MIN_PSNR,
        Some(&image_of),
    )?;
    let plan = nerfpp::nerf::job::Plan {
        chain: nerfpp::nerf::job::chain(
            probe.chosen,
            &probe,
            1,
            nerfpp::nerf::pixel_interp::DEFAULT_TOL,
        ),
        min_psnr: probe.min_psnr,
        z: nerfpp::nerf::check::BOUND_Z,
        check_rays: None,
    };
    let mut ladder = nerfpp::nerf::job::Ladder::default();
    let pass = render_pass(renderer, path, truth, dir, "fast", &mut |r, i, v| {
        let cam = v.camera();
        let frame = nerfpp::nerf::job::Frame {
            camera: &cam,
            min_depth: 1e-4,
            index: i,
            name: &v.name,
        };
        let (out, mut rec) =
            nerfpp::nerf::job::render_frame(r, &frame, opts, &ladder.plan(&plan), &|_, _| {})?;
        ladder.update(&plan, &mut rec);
        Ok((out, Some(rec)))
    })?;
    Ok((pass, probe, plan))
}

/// The two passes side by side: seconds per frame, rays per second, MLP work, PSNR, SSIM.
fn print_passes(exact: &Pass, fast: &Pass) {
    println!(
        "{:<12} {:>11} {:>10} {:>12} {:>10} {:>8}  knobs",
        "", "s/frame", "rays/s", "MLP evals", "PSNR", "SSIM"
    );
    for (name, p) in [("exact", exact), ("--fast", fast)] {
        println!(
            "{name:<12} {:>11.3} {:>10.0} {:>12.1} {:>10.2} {:>8.3}  {}",
            p.seconds_per_frame,
            p.rays_per_second,
            p.mlp_evals_per_ray,
            p.mean_psnr,
            p.mean_ssim,
            p.knobs
        );
    }
}

/// The contact sheet of four frames spread over the path: exact | --fast | ground truth |
/// |fast − exact| ×50, each row captioned with its PSNRs (and the frame's check).
fn write_sheet(
    file: &std::path::Path,
    path: &[nerfpp::scene::dataset::View],
    truth: &[Vec<[f64; 3]>],
    exact: &Pass,
    fast: &Pass,
) -> anyhow::Result<()> {
    use nerfpp::contact_sheet::{self, Row};
    let mut rows = Vec::new();
    for i in nerfpp::nerf::probe_rays::evenly_spaced(path.len(), 4) {
        let (e, f) = (&exact.images[i], &fast.images[i]);
        let to_exact = nerfpp::metrics::psnr(f, e, None)?;
        let check = fast.frames[i]
            .check
            .as_ref()
            .and_then(|c| c.estimate)
            .map(|e| format!(" (its check: {:.1} dB, bound {:.1})", e.psnr, e.psnr_lower))
            .unwrap_or_default();
        rows.push(Row {
            tiles: vec![
                e.clone(),
                f.clone(),
                truth[i].clone(),
                contact_sheet::difference(f, e, 50.0),
            ],
            caption: format!(
                "{}: --fast {to_exact:.1} dB to exact{check}; to the truth exact {:.2}, --fast {:.2} dB",
                path[i].name, exact.frames[i].psnr, fast.frames[i].psnr
            ),
        });
    }
    let (w, h) = (path[0].width, path[0].height);
    let title = format!(
        "the built-in scene's camera path, {} of {} frames at {}x{}: the exact render, --fast, the exact ray-traced truth, and their difference",
        rows.len(),
        path.len(),
        path[0].width,
        path[0].height
    );
    let drawn = contact_sheet::write(
        file,
        &title,
        &["exact", "--fast", "ground truth", "|fast - exact| x50"],
        &rows,
        w,
        h,
        (400 / w.max(1)).clamp(1, 8) as u32,
    )?;
    if !drawn.has_font {
        eprintln!(
            "{}: no TrueType font found: drawn without text (set NERFPP_FONT)",
            file.display()
        );
    }
    Ok(())
}

/// Renders every view of `path` with `render` into `dir` and scores it against `truth`.
fn render_pass(
    renderer: &mut nerfpp::nerf::Renderer,
    path: &[nerfpp::scene::dataset::View],
    truth: &[Vec<[f64; 3]>],
    dir: &std::path::Path,
    label: &str,
    render: &mut FrameRender<'_>,
) -> anyhow::Result<Pass> {
    let bar = ProgressBar::new(path.len() as u64);
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{label:<5} [{{bar:40}}] {{pos}}/{{len}} frames {{elapsed_precise}} ETA {{eta}}"
        ))
        .expect("template")
        .progress_chars("=> "),
    );
    let mut rows = Vec::new();
    let mut render_secs = 0.0;
    let mut rays_total = 0usize;
    let mut images = Vec::new();
    // The knob sets the frames kept, in order of first use.
    let mut kept: Vec<String> = Vec::new();
    for (i, (v, gt)) in path.iter().zip(truth).enumerate() {
        rays_total += v.width * v.height;
        let t = Instant::now();
        let (out, check) = render(renderer, i, v)?;
        let secs = t.elapsed().as_secs_f64();
        if let Some(c) = &check {
            if !kept.contains(&c.flags) {
                kept.push(c.flags.clone());
            }
        }
        render_secs += secs;
        let pred = &out.levels.last().expect("a level").rgb;
        let (w, h) = (v.width, v.height);
        let file = dir.join(format!("{}.png", v.name));
        nerfpp::image_io::write_png(&file, w, h, pred)
            .with_context(|| format!("cannot write {}", file.display()))?;
        rows.push(FrameRow {
            name: v.name.clone(),
            psnr: nerfpp::metrics::psnr(pred, gt, None)
                .with_context(|| format!("frame {}", v.name))?,
            ssim: nerfpp::metrics::ssim(pred, gt, w, h, None)
                .with_context(|| format!("frame {}", v.name))?,
            seconds: secs,
            mlp_evals_per_ray: out.mlp_evals_per_ray(),
            check,
        });
        images.push(pred.clone());
        bar.inc(1);
    }
    bar.finish_and_clear();
    let n = rows.len() as f64;
    Ok(Pass {
        knobs: if kept.is_empty() {
            "exact".into()
        } else {
            kept.join(" | ")
        },
        mean_psnr: rows.iter().map(|r| r.psnr).sum::<f64>() / n,
        mean_ssim: rows.iter().map(|r| r.ssim).sum::<f64>() / n,
        seconds_per_frame: render_secs / n,
        rays_per_second: rays_total as f64 / render_secs,
        mlp_evals_per_ray: rows.iter().map(|r| r.mlp_evals_per_ray).sum::<f64>() / n,
        frames: rows,
        images,
    })
}
