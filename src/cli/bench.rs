//! `nerfpp bench`: forward throughput, with the device and the weights' origin stated.

use anyhow::Context as _;

use super::BenchArgs;
use nerfpp::model::{Model, ModelConfig};

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    let (model, origin) = match &args.model {
        Some(p) => (Model::load(p)?, format!("model {}", p.display())),
        None => {
            let cfg = match args.preset.as_str() {
                "tiny" => ModelConfig::tiny(),
                "paper" => ModelConfig::paper(),
                other => anyhow::bail!("unknown preset `{other}` (tiny, paper)"),
            };
            (
                Model::random(cfg, 0),
                format!("preset {} with seeded random weights (seed 0)", args.preset),
            )
        }
    };
    let ctx = args.device.context()?;
    let opts = args.tuning.options(false, &model);
    let mut renderer = nerfpp::nerf::Renderer::new(&ctx, &model, &opts)?;
    let side = (args.rays as f64).sqrt().ceil() as usize;
    let mut rays = nerfpp::bench::timing_camera(side, side).rays(1e-4);
    rays = rays.slice(0, args.rays.min(rays.len()));
    let t = nerfpp::bench::forward(&mut renderer, &model, &rays, &opts, args.repeats)?;
    let frame_rays = args.width * args.height;
    let frame_s = frame_rays as f64 / t.rays_per_s;
    let info = ctx.info();
    println!("device      {} ({}, {})", info.name, info.kind, info.driver);
    println!("weights     {origin}");
    println!(
        "config      {}x{}, samples {:?}, {} MLP evaluations per ray",
        model.config.netdepth,
        model.config.netwidth,
        model.config.cascade_samples,
        t.mlp_evals_per_ray
    );
    let (spt, acc) = renderer.mlp_shape();
    println!(
        "MLP path    portable fp32, {spt} samples per invocation, {} outputs per tile",
        4 * acc
    );
    println!(
        "timed       {} rays, median of {} after a warm-up: {:.3} s",
        t.rays, args.repeats, t.seconds
    );
    println!(
        "throughput  {:.0} rays/s, {:.1} GFLOP/s in the MLPs",
        t.rays_per_s, t.mlp_gflops
    );
    println!(
        "frame       {}x{}: {:.1} s (extrapolated from the timed rays)",
        args.width, args.height, frame_s
    );
    println!(
        "peak device memory {:.1} MiB",
        ctx.peak_bytes() as f64 / (1 << 20) as f64
    );
    if let Some(path) = &args.json {
        let v = serde_json::json!({
            "device": info.name, "driver": info.driver, "weights": origin, "config": model.config,
            "mlp_samples_per_invocation": spt, "mlp_outputs_per_tile": 4 * acc, "throughput": t, "frame": {"width": args.width, "height": args.height, "seconds_extrapolated": frame_s},
            "peak_device_bytes": ctx.peak_bytes(),
        });
        nerfpp::io::write_atomic(path, serde_json::to_string_pretty(&v)?.as_bytes())
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}
