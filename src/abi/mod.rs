//! `#[repr(C)]` Pod structs shared with the shaders: one Rust file per `glsl/abi/*.glsl` header.

pub mod layer;
pub mod render;

/// A push-constant struct: the name of its GLSL twin and its member offsets, which
/// [`crate::gpu::Recorder::dispatch`] checks against the kernel's reflected push block (name,
/// member names and offsets, size) at every dispatch.
pub trait PushConstants: bytemuck::Pod {
    const GLSL_NAME: &'static str;
    const MEMBERS: &'static [(&'static str, usize)];
}

/// Kernels without push constants.
impl PushConstants for () {
    const GLSL_NAME: &'static str = "";
    const MEMBERS: &'static [(&'static str, usize)] = &[];
}
