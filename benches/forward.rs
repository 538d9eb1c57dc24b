//! Forward-render throughput of the tiny and paper configurations (seeded random weights) on the
//! selected Vulkan device: `cargo bench --bench forward` (set NERFPP_BENCH_RAYS to change the batch).

use nerfpp::gpu::{Context, ContextDesc};
use nerfpp::model::{Model, ModelConfig};
use nerfpp::nerf::{RenderOptions, Renderer};

fn main() {
    let ctx = match ContextDesc::from_env().and_then(|d| Context::new(&d)) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("forward bench skipped: no Vulkan device ({e})");
            return;
        }
    };
    println!("device: {} ({})", ctx.info().name, ctx.info().driver);
    let rays_env = std::env::var("NERFPP_BENCH_RAYS")
        .ok()
        .and_then(|v| v.parse().ok());
    for (name, cfg, default_rays) in [
        ("tiny", ModelConfig::tiny(), 4096usize),
        ("paper", ModelConfig::paper(), 256),
    ] {
        let n = rays_env.unwrap_or(default_rays);
        let model = Model::random(cfg, 0);
        let opts = RenderOptions::default();
        let mut r = Renderer::new(&ctx, &model, &opts).expect("renderer");
        let side = (n as f64).sqrt().ceil() as usize;
        let rays = nerfpp::bench::timing_camera(side, side)
            .rays(1e-4)
            .slice(0, n);
        let t = nerfpp::bench::forward(&mut r, &model, &rays, &opts, 3).expect("render");
        println!(
            "forward/{name}: {} rays in {:.3} s: {:.0} rays/s, {:.1} MLP GFLOP/s, 1280x720 ≈ {:.0} s",
            t.rays, t.seconds, t.rays_per_s, t.mlp_gflops, 1280.0 * 720.0 / t.rays_per_s
        );
        // What render, eval and camera paths run: the coarse level for its weights only.
        let last = RenderOptions {
            all_levels: false,
            ..opts.clone()
        };
        let t = nerfpp::bench::forward(&mut r, &model, &rays, &last, 3).expect("render");
        println!(
            "forward/{name}/last-level: {:.0} rays/s, {:.1} MLP GFLOP/s, 1280x720 ≈ {:.0} s",
            t.rays_per_s,
            t.mlp_gflops,
            1280.0 * 720.0 / t.rays_per_s
        );
    }
    let c = nerfpp::bench::alu_ceiling(&ctx).expect("alu_peak");
    println!(
        "ceiling: {:.1} GFLOP/s fp32 multiply-add in registers (alu_peak, unroll {})",
        c.gflops, c.unroll
    );
}
