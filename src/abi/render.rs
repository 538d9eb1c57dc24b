//! Twin of `glsl/abi/render.glsl`: the forward and training pipelines' shader/host structs and
//! constants, generated from the header by `build.rs` (build/abi.rs), so the layout is written
//! once. `tests/abi_layout.rs` checks every member offset against the SPIR-V.

include!(concat!(env!("OUT_DIR"), "/abi_render.rs"));
