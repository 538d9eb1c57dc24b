//! Throughput measurement shared by `nerfpp bench` and `benches/`: the forward timing and the
//! per-stage GPU time table ([`stages`]), and the device probes ([`probes`]).

pub mod probes;
pub mod stages;

pub use probes::*;
pub use stages::*;
