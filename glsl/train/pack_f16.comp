// pack_f16: refreshes the cooperative-matrix fp16 weight arena from the fp32 parameter arena
// after an Adam step: w16[e] = fp16(params[src[e]]), 0 where src[e] = 0xFFFFFFFF (padding).
// The map is src/nerf/coopmat.rs `source_map` (tested against `pack` in tests/coopmat.rs).
// Twin: src/reference/pack_f16.rs (pack_f16).
#version 460
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_shader_explicit_arithmetic_types_float16 : require
#extension GL_EXT_shader_16bit_storage : require
#include "abi/render.glsl"
#include "lib/fp16.glsl"

layout(local_size_x = 64) in;

layout(std430, binding = 0) readonly buffer Params_ { vec4 v[]; } params;
layout(std430, binding = 1) readonly buffer Src_ { uint v[]; } src;
layout(std430, binding = 2) writeonly buffer W16_ { float16_t v[]; } w16;
layout(push_constant) uniform Push_ { PackF16Push pc; };

void main() {
    uint e = gl_GlobalInvocationID.y * gl_NumWorkGroups.x * 64u + gl_GlobalInvocationID.x;
    if (e >= pc.n) return;
    uint s = src.v[e];
    float w = s == 0xFFFFFFFFu ? 0.0 : params.v[s / 4u][s % 4u];
    w16.v[e] = to_f16(w);
}
