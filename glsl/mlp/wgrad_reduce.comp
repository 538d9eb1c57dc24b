// wgrad_reduce: adds up wgrad's per-chunk partial sums of one layer in chunk order (so the
// gradient is deterministic) and writes them into the gradient arena in the parameter arena's
// layout (four-output blocks; the padding outputs of the last block get 0), overwriting it or,
// for the second and later passes over the chunks of one layer, adding to it.
// Twin: src/reference/wgrad.rs (accumulate).
#version 460
#extension GL_GOOGLE_include_directive : require
#include "abi/render.glsl"

layout(local_size_x = 64) in;

layout(std430, binding = 0) readonly buffer Nets_ { NetDesc v[]; } nets;
layout(std430, binding = 1) readonly buffer Part_ { float v[]; } part;
layout(std430, binding = 2) buffer GradArena_ { vec4 v[]; } grads;
layout(push_constant) uniform Push_ { WgradReducePush pc; };

void main() {
    NetDesc net = nets.v[pc.net];
    LayerDesc L = net.layers[pc.layer];
    uint cols = L.n_in + 1u;
    uint padded = 4u * ((L.n_out + 3u) / 4u);
    uint e = gl_GlobalInvocationID.y * gl_NumWorkGroups.x * 64u + gl_GlobalInvocationID.x;
    if (e >= padded * cols) return;
    uint o = e / cols, i = e % cols;
    uint a = i < L.n_in ? L.w_off + (o / 4u) * L.n_in + i : L.b_off + o / 4u;
    float g = pc.accumulate != 0u ? grads.v[a][o % 4u] : 0.0;
    if (o < L.n_out)
        for (uint z = 0u; z < pc.chunk_count; z++) g += part.v[z * L.n_out * cols + e];
    grads.v[a][o % 4u] = g;
}
