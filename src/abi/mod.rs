//! `#[repr(C)]` Pod structs shared with the shaders: one Rust file per `glsl/abi/*.glsl` header.

pub mod render;
