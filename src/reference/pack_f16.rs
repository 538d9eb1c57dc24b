//! The twin of `pack_f16` (glsl/train/pack_f16.comp): the cooperative-matrix kernels' fp16
//! weights from the fp32 parameter arena, through the map of where each fp16 element comes
//! from (`nerf::coopmat::source_map`; padding reads 0).

use half::f16;

/// The largest finite fp16.
pub const F16_MAX: f32 = 65504.0;

/// `x` as fp16, clamped to the finite range (lib/fp16.glsl `to_f16`).
pub fn to_f16(x: f32) -> f16 {
    f16::from_f32(x.clamp(-F16_MAX, F16_MAX))
}

/// The fp16 arena: element e is `to_f16` of fp32 arena float `src[e]` (`u32::MAX`: padding, 0).
pub fn pack_f16(params: &[f32], src: &[u32]) -> Vec<f16> {
    src.iter()
        .map(|&s| {
            to_f16(if s == u32::MAX {
                0.0
            } else {
                params[s as usize]
            })
        })
        .collect()
}
