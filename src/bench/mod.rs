//! Throughput measurement shared by `nerfpp bench` and `benches/`: the forward timing and the
//! per-stage GPU time table ([`stages`]), the knob table ([`knobs`]), and the device probes
//! ([`probes`]).

pub mod knobs;
pub mod probes;
pub mod stages;

pub use knobs::{knob_table, KnobRow};
pub use probes::*;
pub use stages::*;
