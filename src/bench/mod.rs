//! Throughput measurement shared by `nerfpp bench` and `benches/`: the forward timing and the
//! per-stage GPU time table ([`stages`]), the knob table ([`knobs`]), and the device probes
//! ([`probes`]).

pub mod knobs;
pub mod probes;
pub mod stages;

pub use knobs::{knob_table, KnobRow};
pub use probes::{
    alu_ceiling, alu_peak_flop, alu_peak_twin, unrolled_probe_twin, unrolled_probe_weights,
    AluCeiling, AluPeak, UnrolledProbe, UnrolledShape, ALU_PEAK_ADD, ALU_PEAK_CHAINS,
    ALU_PEAK_INVOCATIONS, ALU_PEAK_MUL,
};
pub use stages::{
    forward, forward_kept, macs_per_ray_with, print_stage_rows, stage_rows, timing_camera,
    StageRow, Throughput,
};
