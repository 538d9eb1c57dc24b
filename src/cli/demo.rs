//! `nerfpp demo`: the README's main job. Renders the built-in scene's camera path with the
//! bundled model — trained by the official NeRF++ code on that scene — twice: exactly, and with
//! `--fast` (the knobs a probe of the first frames picks within 45 dB of the exact render);
//! evaluates every frame of both against the exact ray-traced ground truth, and prints the two
//! side by side: seconds per frame, MLP evaluations per ray, PSNR/SSIM.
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
}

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
    let truth: Vec<Vec<[f64; 3]>> = path.iter().map(|v| synth::render_view(v).0).collect();
    for (v, gt) in path.iter().zip(&truth) {
        let gfile = gt_dir.join(format!("{}.png", v.name));
        nerfpp::image_io::write_png(&gfile, v.width, v.height, gt)
            .with_context(|| format!("cannot write {}", gfile.display()))?;
    }
    let t0 = Instant::now();
    let exact = render_pass(&mut renderer, &path, &truth, &opts, &frames, "exact")?;
    // --fast: the probe spreads over the whole path, as `render --fast`'s does.
    let cams: Vec<_> = path.iter().map(|v| v.camera()).collect();
    let probe = super::probe_job(
        &mut renderer,
        &cams,
        1e-4,
        &opts,
        nerfpp::nerf::fast::DEFAULT_MIN_PSNR,
    )?;
    let fast_opts = probe.chosen.apply(&opts);
    let fast = render_pass(
        &mut renderer,
        &path,
        &truth,
        &fast_opts,
        &fast_frames,
        "fast",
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
    println!(
        "{:<12} {:>11} {:>10} {:>12} {:>10} {:>8}  knobs",
        "", "s/frame", "rays/s", "MLP evals", "PSNR", "SSIM"
    );
    for (name, p) in [("exact", &exact), ("--fast", &fast)] {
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
    println!(
        "--fast      {:.2}x the exact render's speed, {:+.3} dB against the ground truth ({:.1} s in all, probe {:.1} s)",
        exact.seconds_per_frame / fast.seconds_per_frame,
        fast.mean_psnr - exact.mean_psnr,
        t0.elapsed().as_secs_f64(),
        probe.probe_seconds
    );
    let summary = serde_json::json!({
        "exact": exact, "fast": fast, "probe": probe,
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

/// Renders every view of `path` with `opts` into `dir` and scores it against `truth`.
fn render_pass(
    renderer: &mut nerfpp::nerf::Renderer,
    path: &[nerfpp::scene::dataset::View],
    truth: &[Vec<[f64; 3]>],
    opts: &nerfpp::nerf::RenderOptions,
    dir: &std::path::Path,
    label: &str,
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
    for (v, gt) in path.iter().zip(truth) {
        let rays = v.camera().rays(1e-4);
        rays_total += rays.len();
        let t = Instant::now();
        let out = renderer.render(&rays, opts)?;
        let secs = t.elapsed().as_secs_f64();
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
        });
        bar.inc(1);
    }
    bar.finish_and_clear();
    let n = rows.len() as f64;
    Ok(Pass {
        knobs: nerfpp::nerf::fast::Knobs::of(opts).flags(),
        mean_psnr: rows.iter().map(|r| r.psnr).sum::<f64>() / n,
        mean_ssim: rows.iter().map(|r| r.ssim).sum::<f64>() / n,
        seconds_per_frame: render_secs / n,
        rays_per_second: rays_total as f64 / render_secs,
        mlp_evals_per_ray: rows.iter().map(|r| r.mlp_evals_per_ray).sum::<f64>() / n,
        frames: rows,
    })
}
