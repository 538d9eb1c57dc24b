//! Training throughput (rays/s: gradients of both levels + one Adam step) for the tiny and paper
//! presets with seeded random weights on the selected device: `cargo bench --bench train`.

use nerfpp::gpu::{Context, ContextDesc};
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
}
