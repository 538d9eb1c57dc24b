//! `nerfpp demo`: the README's main job. Renders the built-in scene's camera path with the
//! bundled model (trained by nerfpp on that scene), evaluates every frame against the exact
//! ray-traced ground truth, and prints where the images are and the PSNR/SSIM/time summary.
//!
//! The bundled model is `assets/demo_model.safetensors`; regenerate it with
//! `nerfpp synth --out /tmp/demo_scene && nerfpp train --data /tmp/demo_scene --out /tmp/demo_train
//! --preset tiny --rays 256 --lr 1e-3 --minutes 40 && cp /tmp/demo_train/model.safetensors
//! assets/demo_model.safetensors`
//! (see the README).

use std::time::Instant;

use anyhow::Context as _;
use indicatif::{ProgressBar, ProgressStyle};

use super::DemoArgs;
use nerfpp::model::Model;
use nerfpp::scene::synth::{self, SynthOptions};

/// The model trained by nerfpp on the built-in scene (default [`SynthOptions`]).
pub const DEMO_MODEL: &[u8] = include_bytes!("../../assets/demo_model.safetensors");

#[derive(serde::Serialize)]
struct FrameRow {
    name: String,
    psnr: f64,
    ssim: f64,
    seconds: f64,
}

pub fn run(a: DemoArgs) -> anyhow::Result<()> {
    let model = match &a.model {
        Some(p) => Model::load(p)?,
        None => Model::from_bytes(
            DEMO_MODEL,
            std::path::Path::new("assets/demo_model.safetensors"),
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
    let gt_dir = a.out.join("ground_truth");
    for d in [&frames, &gt_dir] {
        std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
    }
    let ctx = a.device.context()?;
    let opts = nerfpp::nerf::RenderOptions {
        numeric,
        all_levels: false,
        ..Default::default()
    };
    let mut renderer = nerfpp::nerf::Renderer::new(&ctx, &model, &opts)?;
    let bar = ProgressBar::new(path.len() as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "demo  [{bar:40}] {pos}/{len} frames {elapsed_precise} ETA {eta}",
        )
        .expect("template")
        .progress_chars("=> "),
    );
    let t0 = Instant::now();
    let mut rows = Vec::new();
    let mut render_secs = 0.0;
    for v in &path {
        let rays = v.camera().rays(1e-4);
        let t = Instant::now();
        let out = renderer.render(&rays, &opts)?;
        let secs = t.elapsed().as_secs_f64();
        render_secs += secs;
        let pred = &out.levels.last().expect("a level").rgb;
        let (gt, _, _) = synth::render_view(v);
        let (w, h) = (v.width, v.height);
        let file = frames.join(format!("{}.png", v.name));
        nerfpp::image_io::write_png(&file, w, h, pred)
            .with_context(|| format!("cannot write {}", file.display()))?;
        let gfile = gt_dir.join(format!("{}.png", v.name));
        nerfpp::image_io::write_png(&gfile, w, h, &gt)
            .with_context(|| format!("cannot write {}", gfile.display()))?;
        rows.push(FrameRow {
            name: v.name.clone(),
            psnr: nerfpp::metrics::psnr(pred, &gt, None),
            ssim: nerfpp::metrics::ssim(pred, &gt, w, h, None)
                .with_context(|| format!("frame {}", v.name))?,
            seconds: secs,
        });
        bar.inc(1);
    }
    bar.finish_and_clear();
    let n = rows.len() as f64;
    let mean_psnr = rows.iter().map(|r| r.psnr).sum::<f64>() / n;
    let mean_ssim = rows.iter().map(|r| r.ssim).sum::<f64>() / n;
    let rays_total: usize = path.iter().map(|v| v.width * v.height).sum();
    let info = ctx.info();
    let origin = match &a.model {
        Some(p) => p.display().to_string(),
        None => format!(
            "bundled demo model ({} steps of nerfpp training on the built-in scene)",
            model
                .metadata
                .get("step")
                .map(String::as_str)
                .unwrap_or("?")
        ),
    };
    println!(
        "nerfpp demo: built-in scene, camera path of {} frames, {}x{}",
        path.len(),
        path[0].width,
        path[0].height
    );
    println!("model       {origin}, {} numerics", numeric.name());
    println!("device      {} ({})", info.name, info.driver);
    println!("frames      {}", frames.display());
    println!("truth       {} (exact ray tracing)", gt_dir.display());
    println!(
        "quality     mean PSNR {mean_psnr:.2} dB, mean SSIM {mean_ssim:.3} against the exact ground truth"
    );
    println!(
        "time        {:.2} s per frame, {:.0} rays/s ({:.1} s in all)",
        render_secs / n,
        rays_total as f64 / render_secs,
        t0.elapsed().as_secs_f64()
    );
    let summary = serde_json::json!({
        "frames": rows, "mean_psnr": mean_psnr, "mean_ssim": mean_ssim,
        "seconds_per_frame": render_secs / n, "rays_per_second": rays_total as f64 / render_secs,
        "device": info.name, "driver": info.driver, "model": origin, "numeric": numeric.name(),
    });
    let json = a.out.join("demo.json");
    nerfpp::io::write_atomic(&json, serde_json::to_string_pretty(&summary)?.as_bytes())
        .with_context(|| format!("cannot write {}", json.display()))?;
    println!("summary     {}", json.display());
    Ok(())
}
