// mlp_fwd_head: the layered MLP's last stage (CPU drivers; see mlp/mlp_layer.comp): each
// invocation takes one sample of the slice and writes raw = (sigmoid(rgb logits), |σ|), as the
// fused kernel's end does (rgb = 0 where only σ was asked for). Twin: src/reference/mlp_fwd.rs.
#version 460
#extension GL_GOOGLE_include_directive : require
#include "abi/render.glsl"
#include "abi/layer.glsl"

#define WG 64
layout(local_size_x = WG) in;

layout(std430, binding = 0) readonly buffer X_ { float v[]; } x;
layout(std430, binding = 1) readonly buffer Live_ { uint v[]; } live;
layout(std430, binding = 2) writeonly buffer Raw_ { vec4 v[]; } raw;
layout(push_constant) uniform Push_ { MlpFwdHeadPush pc; };

void main() {
    bool compacted = pc.compacted != 0u;
    uint n = compacted ? live.v[0] : pc.n_samples;
    uint idx = pc.first + gl_WorkGroupID.y * WG + gl_LocalInvocationID.x;
    if (idx >= n) return;
    uint sid = compacted ? live.v[LIVE_IDS + idx] : idx;
    uint base = gl_WorkGroupID.y * pc.rows * WG + gl_LocalInvocationID.x;
    float sigma = x.v[base + pc.sig_row * WG];
    vec3 lg = vec3(x.v[base + pc.rgb_row * WG], x.v[base + (pc.rgb_row + 1u) * WG],
                   x.v[base + (pc.rgb_row + 2u) * WG]);
    vec3 rgb = pc.colour != 0u ? 1.0 / (1.0 + exp(-lg)) : vec3(0.0);
    raw.v[sid] = vec4(rgb, abs(sigma));
}
