//! One dense layer of the layered MLP (glsl/mlp/mlp_layer.comp) on its own: pipeline creation
//! plus first dispatch (the JIT) in seconds, then the best of five timed dispatches in GFLOP/s,
//! and the largest error against an f64 twin on every 97th sample and output.
//! `cargo run --release --example layer_probe -- N_IN N_OUT BLOCKS SAMPLES`
//! (default 256 256 4 65536; docs/PERFORMANCE.md, "The layered MLP"). Set
//! `MESA_SHADER_CACHE_DISABLE=true` to time the compile.

use std::time::Instant;

use anyhow::{ensure, Context as _};
use nerfpp::abi::layer::MlpFwdLayerPush;
use nerfpp::gpu::{Buffer, Context, ContextDesc, Pipeline, Recorder};
use nerfpp::kernels::k;

fn main() -> anyhow::Result<()> {
    let a: Vec<u32> = std::env::args()
        .skip(1)
        .map(|s| s.parse().with_context(|| format!("`{s}`: not a number")))
        .collect::<anyhow::Result<_>>()?;
    let arg = |i: usize, d: u32| a.get(i).copied().unwrap_or(d);
    let (n_in, n_out, blocks) = (arg(0, 256), arg(1, 256), arg(2, 4));
    let tiles = arg(3, 65536).div_ceil(64).max(1);
    ensure!(
        (1..=512).contains(&n_in) && (1..=512).contains(&n_out) && (1..=8).contains(&blocks),
        "N_IN and N_OUT must be 1..=512, BLOCKS 1..=8"
    );
    let ctx = Context::new(&ContextDesc::from_env()?)?;
    println!("device: {} ({})", ctx.info().name, ctx.info().driver);
    let t = Instant::now();
    let spec = [("N0", n_in), ("N1", 0), ("BLOCKS", blocks), ("RELU", 1)];
    let pipe = Pipeline::new(&ctx, k::MLP_FWD_LAYER, &spec)?;
    // The arena's layout: [⌈n_out/4⌉][n_in] vec4 weight blocks, then the bias blocks.
    let nb = n_out.div_ceil(4);
    let w = |i: usize| ((i * 7919 % 1000) as f32 / 1000.0 - 0.5) * 0.1;
    let arena: Vec<f32> = (0..((nb * n_in + nb) * 4) as usize).map(w).collect();
    let gx = nb.div_ceil(blocks);
    let rows = n_in + gx * blocks * 4;
    let samples = (tiles * 64) as usize;
    let xs: Vec<f32> = (0..rows as usize * samples)
        .map(|i| (i % 977) as f32 / 977.0 - 0.3)
        .collect();
    let params = Buffer::from_slice(&ctx, "probe.params", &arena)?;
    let x = Buffer::from_slice(&ctx, "probe.x", &xs)?;
    let push = MlpFwdLayerPush {
        b_off: nb * n_in,
        n_in,
        n_out,
        out_row: n_in,
        rows,
        ..Default::default()
    };
    let run = || -> anyhow::Result<f64> {
        let t = Instant::now();
        let mut rec = Recorder::new(&ctx)?;
        let bind = [("params", &params), ("x", &x)];
        rec.dispatch(&pipe, &bind, &push, [gx, tiles, 1])?;
        rec.finish()?;
        Ok(t.elapsed().as_secs_f64())
    };
    run()?;
    let jit = t.elapsed().as_secs_f64();
    let mut best = f64::MAX;
    for _ in 0..5 {
        best = best.min(run()?);
    }
    let out: Vec<f32> = x.download(rows as usize * samples)?;
    // Tile-major: sample j's row r is at (j / 64 · rows + r) · 64 + j % 64.
    let at = |j: usize, r: usize| (j / 64 * rows as usize + r) * 64 + j % 64;
    let mut err = 0f64;
    for j in (0..samples).step_by(97) {
        for o in (0..n_out as usize).step_by(7) {
            let (blk, c) = (o / 4, o % 4);
            let bias = arena[((nb * n_in) as usize + blk) * 4 + c] as f64;
            let pre = (0..n_in as usize).fold(bias, |s, i| {
                s + arena[(blk * n_in as usize + i) * 4 + c] as f64 * xs[at(j, i)] as f64
            });
            let got = out[at(j, n_in as usize + o)] as f64;
            err = err.max((got - pre.max(0.0)).abs());
        }
    }
    let flop = 2.0 * n_in as f64 * n_out as f64 * samples as f64;
    println!(
        "{n_in} x {n_out}, {} outputs per invocation, {samples} samples: pipeline + first \
         dispatch {jit:.2} s; best {best:.4} s = {:.1} GFLOP/s; max |GPU − f64 twin| {err:.1e}",
        4 * blocks,
        flop / best / 1e9
    );
    ensure!(
        err < 1e-3,
        "the layer's outputs differ from the twin by {err:.1e}"
    );
    Ok(())
}
