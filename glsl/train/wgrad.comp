// wgrad_*: weight and bias gradients of one layer, reduced over every sample in a fixed order
// (deterministic): ∂W[o][i] = Σ_s dpre[s][o]·x[s][i], ∂b[o] = Σ_s dpre[s][o]. One invocation per
// (output block, 4 input columns incl. the bias): a 4x4 register tile, 16 FMAs per 8 loads, written into the gradient arena in the parameter arena's
// layout (four-output blocks), so Adam runs elementwise over the whole arena.
// Twin: src/reference/backward.rs (dense_back).
#version 460
#extension GL_GOOGLE_include_directive : require
#include "abi/render.glsl"

layout(local_size_x = 64) in;

layout(std430, binding = 0) readonly buffer Nets_ { NetDesc v[]; } nets;
layout(std430, binding = 1) readonly buffer Acts_ { float v[]; } acts;
layout(std430, binding = 2) readonly buffer Grec_ { float v[]; } grec;
layout(std430, binding = 3) buffer GradArena_ { vec4 v[]; } grads;
layout(push_constant) uniform Push_ { TrainPush pc; };

#include "lib/train_record.glsl"

void main() {
    NetDesc net = nets.v[pc.net];
    LayerDesc L = net.layers[pc.layer];
    uint blocks = (L.n_out + 3u) / 4u;
    uint cols = (L.n_in + 1u + 3u) / 4u;             // input columns (+ the bias) in groups of 4
    uint id = gl_GlobalInvocationID.y * gl_NumWorkGroups.x * 64u + gl_GlobalInvocationID.x;
    if (id >= blocks * cols) return;
    uint ob = id / cols;
    uint i0 = 4u * (id % cols);                      // columns i0 .. i0+3; column n_in is the bias
    uint g0 = grec_layer(net, pc.layer) + 4u * ob;
    uint xo[4];
    for (uint c = 0u; c < 4u; c++) xo[c] = i0 + c < L.n_in ? rec_input(net, pc.layer, i0 + c) : 0u;
    vec4 acc[4] = vec4[4](vec4(0.0), vec4(0.0), vec4(0.0), vec4(0.0));
    for (uint s = 0u; s < pc.n_samples; s++) {
        uint gb = s * pc.grec_stride + g0;
        vec4 dpre = vec4(grec.v[gb], 4u * ob + 1u < L.n_out ? grec.v[gb + 1u] : 0.0,
                         4u * ob + 2u < L.n_out ? grec.v[gb + 2u] : 0.0, 4u * ob + 3u < L.n_out ? grec.v[gb + 3u] : 0.0);
        uint ab = s * pc.rec_stride;
        for (uint c = 0u; c < 4u; c++) {
            uint i = i0 + c;
            float x = i < L.n_in ? acts.v[ab + xo[c]] : (i == L.n_in ? 1.0 : 0.0);
            acc[c] += dpre * x;
        }
    }
    for (uint c = 0u; c < 4u; c++) {
        uint i = i0 + c;
        if (i < L.n_in) grads.v[L.w_off + ob * L.n_in + i] = acc[c];
        else if (i == L.n_in) grads.v[L.b_off + ob] = acc[c];
    }
}
