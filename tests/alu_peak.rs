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

/// The fully unrolled MLP probe (glsl/bench/mlp_unrolled.comp) computes the network its twin
/// does, for every sample slot of an invocation: its GFLOP/s (examples/unrolled_probe.rs) are
/// only honest if every multiply-add runs. fp32: 2 layers of ≤ 17 products of magnitude ≤ 0.1,
/// summed into 4 partial sums of ≤ 4 outputs, stay within 1e-5 of f64; a wrong weight, input or
/// slot moves a sum by far more.
#[test]
fn unrolled_probe_matches_its_twin() {
    use nerfpp::bench::{
        unrolled_probe_twin, unrolled_probe_weights, UnrolledProbe, UnrolledShape,
    };
    let Some(ctx) = gpu() else { return };
    for shape in [
        UnrolledShape {
            n_in: 5,
            width: 16,
            depth: 2,
            spt: 2,
        },
        UnrolledShape {
            n_in: 16,
            width: 8,
            depth: 3,
            spt: 1,
        },
    ] {
        let probe = UnrolledProbe::new(&ctx, shape, 300).expect("kernel");
        probe.run(&ctx).expect("runs");
        let out = probe.output().expect("reads back");
        assert_eq!(out.len(), probe.samples());
        let weights = unrolled_probe_weights(&shape);
        for (i, got) in out.iter().enumerate() {
            let want = unrolled_probe_twin(&shape, &weights, i);
            for c in 0..4 {
                assert!(
                    (got[c] as f64 - want[c]).abs() < 1e-5,
                    "{shape:?} sample {i}[{c}]: {} vs twin {}",
                    got[c],
                    want[c]
                );
            }
        }
    }
    let too_big = UnrolledShape {
        n_in: 64,
        width: 64,
        depth: 3,
        spt: 1,
    };
    let e = UnrolledProbe::new(&ctx, too_big, 64)
        .err()
        .expect("refused");
    assert!(e.to_string().contains("shared memory"), "{e}");
    assert_no_validation_errors(&ctx);
}
