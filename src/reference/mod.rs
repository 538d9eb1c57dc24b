//! The CPU twin: a plain-Rust, f64 implementation of every GPU stage, written from the math
//! (and the official code's semantics, see `docs/ARCHITECTURE.md` "Official semantics"), never from the GLSL.
//! It is the readable specification and what every kernel test compares against.
//!
//! One file per kernel, named as the kernel (docs/ARCHITECTURE.md "Kernels"). Data flow:
//! [`crate::rays`] → [`sample`] (depths, importance sampling; [`sphere`] the far bound,
//! [`bg_points`] the inverted-sphere points) → [`cull`] (what is left out; [`dispatch_args`],
//! [`lattice_fg`]) → [`mlp_fwd`] (encoding and MLP) → [`composite_fwd`] ([`march`]: early
//! termination's transmittance); backward [`composite_bwd`] → [`mlp_bwd`] → [`wgrad`] →
//! [`adam`]. [`render`] strings the forward stages into the official two-level render,
//! [`backward`] the training step.

// One file per kernel (stage), named as the kernel: glsl/<stage>/<name>.comp.
pub mod adam;
pub mod bg_points;
pub mod composite_bwd;
pub mod composite_fwd;
pub mod cull;
pub mod dispatch_args;
pub mod lattice_fg;
pub mod march;
pub mod mlp_bwd;
pub mod mlp_bwd_coopmat;
pub mod mlp_fwd;
pub mod mlp_fwd_coopmat;
pub mod pack_f16;
pub mod sample;
pub mod wgrad;
// Shared geometry (glsl/lib/sphere.glsl's twin).
pub mod sphere;
// Compositions: the whole render, the whole training step, the grid build's σ source.
pub mod backward;
pub mod occupancy;
pub mod render;

/// `TINY_NUMBER` of the official `utils.py`.
pub const TINY_NUMBER: f64 = 1e-6;
/// `HUGE_NUMBER` of the official `utils.py`: the length of the last background interval.
pub const HUGE_NUMBER: f64 = 1e10;

pub type V3 = [f64; 3];

#[inline]
pub fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline]
pub fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
#[inline]
pub fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}
/// `a / |a|` (division, not a multiply by the reciprocal, so results stay bit-stable).
#[inline]
pub fn unit(a: V3) -> V3 {
    let l = norm(a);
    [a[0] / l, a[1] / l, a[2] / l]
}
#[inline]
pub fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline]
pub fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
#[inline]
pub fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
#[inline]
pub fn to64(v: [f32; 3]) -> V3 {
    [v[0] as f64, v[1] as f64, v[2] as f64]
}
