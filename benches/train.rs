//! Training throughput (rays/s: gradients of both levels + one Adam step) for the tiny and paper
//! presets with seeded random weights on the selected device: `cargo bench --bench train`.
//! Then the portable backward tiles side by side at tiny's default step (32 rays): each
//! backward kernel's GPU time over the training forward's in the same run, a ratio the device's
//! drifting speed leaves alone.

use nerfpp::gpu::{Context, ContextDesc};
use nerfpp::nerf::backward::BackwardTile;
use nerfpp::nerf::train_step::{AdamConfig, Trainer};
use nerfpp::train::TrainConfig;

fn main() {
    let ctx = match ContextDesc::from_env().and_then(|d| Context::new(&d)) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("train bench skipped: no Vulkan device ({e})");
            return;
        }
    };
    println!("device: {} ({})", ctx.info().name, ctx.info().driver);
    for (preset, n) in [("tiny", 1024usize), ("paper", 64)] {
        let cfg = TrainConfig::preset(preset).expect("preset");
        let model = nerfpp::train::init_model(&cfg);
        let mut t = Trainer::new(&ctx, &model).expect("trainer");
        let side = (n as f64).sqrt().ceil() as usize;
        let rays = nerfpp::bench::timing_camera(side, side)
            .rays(1e-4)
            .slice(0, n);
        let target = vec![[0.5f32; 3]; n];
        t.gradients(&rays, &target, Some(0)).expect("warm-up");
        let reps = 3;
        let t0 = std::time::Instant::now();
        for i in 0..reps {
            t.gradients(&rays, &target, Some(i + 1)).expect("gradients");
            t.adam_step(&AdamConfig::default()).expect("adam");
        }
        let s = t0.elapsed().as_secs_f64() / reps as f64;
        println!(
            "train/{preset}: {n} rays per iteration, {s:.3} s per iteration, {:.0} training rays/s (backward: {})",
            n as f64 / s,
            t.backward_path()
        );
        // Where one iteration's GPU time goes (timestamp queries).
        ctx.set_profiling(true).expect("profiling");
        let t1 = std::time::Instant::now();
        t.gradients(&rays, &target, Some(reps + 1))
            .expect("gradients");
        t.adam_step(&AdamConfig::default()).expect("adam");
        let wall = t1.elapsed().as_secs_f64();
        let profile = ctx.profile().expect("profile").expect("profiling on");
        ctx.set_profiling(false).expect("profiling");
        nerfpp::bench::print_stage_rows(&nerfpp::bench::stage_rows(&profile, wall));
    }
    backward_tiles(&ctx, "tiny", 32, 3, 10);
    backward_tiles(&ctx, "paper", 8, 1, 1);
}

/// The backward tiles in turn, `rounds` rounds of `steps` steps of `n` rays each: mlp_bwd and
/// wgrad (with its reduce) over the training forward.
fn backward_tiles(ctx: &Context, preset: &str, n: usize, rounds: usize, steps: u32) {
    let cfg = TrainConfig::preset(preset).expect("preset");
    let model = nerfpp::train::init_model(&cfg);
    let mut t = Trainer::new(ctx, &model).expect("trainer");
    let side = (n as f64).sqrt().ceil() as usize;
    let rays = nerfpp::bench::timing_camera(side, side)
        .rays(1e-4)
        .slice(0, n);
    let target = vec![[0.5f32; 3]; n];
    println!(
        "backward tiles, {preset} at {n} rays per step (device default {:?}):",
        t.backward_tile()
    );
    for round in 0..rounds {
        for (name, tile) in [
            ("narrow", BackwardTile::NARROW),
            ("wide", BackwardTile::WIDE),
        ] {
            t.set_backward_tile(tile).expect("tile");
            t.gradients(&rays, &target, Some(0)).expect("warm-up");
            ctx.set_profiling(true).expect("profiling");
            for i in 0..steps {
                t.gradients(&rays, &target, Some(i + 1)).expect("gradients");
            }
            let profile = ctx.profile().expect("profile").expect("profiling on");
            ctx.set_profiling(false).expect("profiling");
            let secs = |prefix: &str| -> f64 {
                profile
                    .stages
                    .iter()
                    .filter(|(k, _)| k.starts_with(prefix))
                    .map(|(_, v)| v.seconds)
                    .sum()
            };
            let fwd = secs("mlp_fwd_train").max(1e-12);
            println!(
                "  round {round} {name:<6}: forward {fwd:.3} s, mlp_bwd {:.3} s ({:.2}x the forward), wgrad {:.3} s ({:.2}x)",
                secs("mlp_bwd"),
                secs("mlp_bwd") / fwd,
                secs("wgrad"),
                secs("wgrad") / fwd
            );
        }
    }
}
