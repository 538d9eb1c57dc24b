//! Twin of `glsl/abi/layer.glsl`: the layered MLP's push constants, generated from the header
//! by `build.rs` (build/abi.rs). `tests/abi_layout.rs` checks every member offset against the
//! SPIR-V.

include!(concat!(env!("OUT_DIR"), "/abi_layer.rs"));
