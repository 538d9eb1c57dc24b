// adam: torch.optim.Adam over the whole parameter arena (vec4 elements; padding has zero
// gradient and stays zero): m ← β1 m + (1−β1) g, v ← β2 v + (1−β2) g²,
// p ← p − lr/(1−β1^t) · m / (√v/√(1−β2^t) + ε). Twin: src/reference/adam.rs (adam_step).
#version 460
#extension GL_GOOGLE_include_directive : require
#include "abi/render.glsl"

layout(local_size_x = 64) in;

layout(std430, binding = 0) buffer Params_ { vec4 v[]; } params;
layout(std430, binding = 1) readonly buffer GradArena_ { vec4 v[]; } grads;
layout(std430, binding = 2) buffer M_ { vec4 v[]; } adam_m;
layout(std430, binding = 3) buffer V_ { vec4 v[]; } adam_v;
layout(push_constant) uniform Push_ { AdamPush pc; };

void main() {
    uint i = gl_GlobalInvocationID.y * gl_NumWorkGroups.x * 64u + gl_GlobalInvocationID.x;
    if (i >= pc.n) return;
    vec4 g = grads.v[i];
    vec4 m = pc.beta1 * adam_m.v[i] + (1.0 - pc.beta1) * g;
    vec4 v = pc.beta2 * adam_v.v[i] + (1.0 - pc.beta2) * g * g;
    adam_m.v[i] = m;
    adam_v.v[i] = v;
    params.v[i] -= (pc.lr / pc.bias_c1) * m / (sqrt(v) / sqrt(pc.bias_c2) + pc.eps);
}
