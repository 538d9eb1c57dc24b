//! The arithmetic-ceiling probe of `nerfpp bench` (glsl/bench/alu_peak.comp) against its CPU
//! twin: the ceiling is only honest if the kernel really runs every multiply-add it is credited
//! with, so its output must be the closed form of exactly that many steps.

mod common;
use common::*;
use nerfpp::bench::{alu_peak_twin, AluPeak, ALU_PEAK_INVOCATIONS};

#[test]
fn alu_peak_runs_every_step_it_is_credited_with() {
    let Some(ctx) = gpu() else { return };
    for (unroll, iters) in [(1u32, 100u32), (4, 32), (6, 25)] {
        let peak = AluPeak::new(&ctx, unroll).expect("kernel");
        let secs = peak.run(&ctx, iters).expect("runs");
        assert!(secs > 0.0);
        let out = peak.output().expect("reads back");
        assert_eq!(out.len(), ALU_PEAK_INVOCATIONS);
        // fp32: ≤ 2 roundings of 2⁻²⁴ per step on values ≤ 1, over ≤ 150 steps and 8 chains, is
        // < 2e-4; one step more or less moves the sum by > 6e-3.
        for i in [0, 1, 777, ALU_PEAK_INVOCATIONS - 1] {
            let n = peak.steps(iters);
            let want = alu_peak_twin(i, n);
            let step = (alu_peak_twin(i, n + 1) - want).abs();
            assert!(step > 6e-3, "one step moves the sum by {step}");
            for c in 0..4 {
                let got = out[i][c] as f64;
                assert!(
                    (got - want).abs() < 1e-3,
                    "unroll {unroll} iters {iters} invocation {i}: {got} vs twin {want}"
                );
            }
        }
    }
    assert_no_validation_errors(&ctx);
}
