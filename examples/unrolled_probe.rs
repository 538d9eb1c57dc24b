//! What llvmpipe does with an MLP that has no control flow (glsl/bench/mlp_unrolled.comp,
//! docs/PERFORMANCE.md): pipeline-creation and first-dispatch (JIT) seconds, then the best of
//! three timed runs in GFLOP/s, and the largest error against the f64 twin.
//! `cargo run --release --example unrolled_probe -- [N_IN WIDTH DEPTH SPT [SAMPLES]]`
//! (default 39 64 2 1 131072). Set `MESA_SHADER_CACHE_DISABLE=true` to time the compile.

use std::time::Instant;

use nerfpp::bench::{unrolled_probe_twin, unrolled_probe_weights, UnrolledProbe, UnrolledShape};
use nerfpp::gpu::{Context, ContextDesc};

fn main() -> anyhow::Result<()> {
    let a: Vec<u64> = std::env::args()
        .skip(1)
        .map(|s| s.parse().map_err(|e| anyhow::anyhow!("`{s}`: {e}")))
        .collect::<anyhow::Result<_>>()?;
    let arg = |i: usize, d: u64| a.get(i).copied().unwrap_or(d);
    let shape = UnrolledShape {
        n_in: arg(0, 39) as u32,
        width: arg(1, 64) as u32,
        depth: arg(2, 2) as u32,
        spt: arg(3, 1) as u32,
    };
    let ctx = Context::new(&ContextDesc::from_env()?)?;
    println!("device: {} ({})", ctx.info().name, ctx.info().driver);
    let t = Instant::now();
    let probe = UnrolledProbe::new(&ctx, shape, arg(4, 131_072) as usize)?;
    let create = t.elapsed().as_secs_f64();
    let first = probe.run(&ctx)?;
    let best = (0..3)
        .map(|_| probe.run(&ctx))
        .collect::<Result<Vec<_>, _>>()?
        .into_iter()
        .fold(f64::MAX, f64::min);
    let n = probe.samples();
    let flop = 2.0 * shape.macs() as f64 * n as f64;
    let out = probe.output()?;
    let weights = unrolled_probe_weights(&shape);
    let err = (0..n)
        .step_by(997)
        .flat_map(|i| {
            let (got, want) = (out[i], unrolled_probe_twin(&shape, &weights, i));
            (0..4).map(move |c| (got[c] as f64 - want[c]).abs())
        })
        .fold(0.0, f64::max);
    println!(
        "{shape:?}: {} multiply-adds per sample; pipeline {create:.2} s, first dispatch {first:.2} s; \
         {n} samples in {best:.4} s = {:.1} GFLOP/s; max |GPU − twin| {err:.1e}",
        shape.macs(),
        flop / best / 1e9
    );
    Ok(())
}
