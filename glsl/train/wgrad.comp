// wgrad_*: weight and bias gradients of one layer, reduced over every sample in a fixed order
// (deterministic): ∂W[o][i] = Σ_s dpre[s][o]·x[s][i], ∂b[o] = Σ_s dpre[s][o]. One invocation per
// (16 outputs, 4 input columns incl. the bias): a 16x4 register tile, written into the gradient arena in the parameter arena's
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

// Blocks of four outputs per invocation: consecutive lanes share their output blocks (uniform,
// broadcast dY loads) and take consecutive column groups (one activation gather per 4·OB FMAs).
#define OB 4u

void main() {
    NetDesc net = nets.v[pc.net];
    LayerDesc L = net.layers[pc.layer];
    uint blocks = (L.n_out + 3u) / 4u;
    uint groups = (blocks + OB - 1u) / OB;
    uint cols = (L.n_in + 1u + 3u) / 4u;             // input columns (+ the bias) in groups of 4
    uint id = gl_GlobalInvocationID.y * gl_NumWorkGroups.x * 64u + gl_GlobalInvocationID.x;
    if (id >= groups * cols) return;
    uint ob0 = OB * (id / cols);
    uint i0 = 4u * (id % cols);                      // columns i0 .. i0+3; column n_in is the bias
    uint xo[4];
    for (uint c = 0u; c < 4u; c++) xo[c] = i0 + c < L.n_in ? rec_input(net, pc.layer, i0 + c) : 0u;
    uint g0 = grec_layer(net, pc.layer) + 4u * ob0;
    uint outs = min(L.n_out - 4u * ob0, 4u * OB);    // valid outputs of this invocation
    vec4 acc[OB * 4u];
    for (uint k = 0u; k < OB * 4u; k++) acc[k] = vec4(0.0);
    for (uint s = 0u; s < pc.n_samples; s++) {
        uint gb = s * pc.grec_stride + g0;
        vec4 dpre[OB];
        for (uint b = 0u; b < OB; b++)
            dpre[b] = vec4(4u * b < outs ? grec.v[gb + 4u * b] : 0.0, 4u * b + 1u < outs ? grec.v[gb + 4u * b + 1u] : 0.0,
                           4u * b + 2u < outs ? grec.v[gb + 4u * b + 2u] : 0.0, 4u * b + 3u < outs ? grec.v[gb + 4u * b + 3u] : 0.0);
        uint ab = s * pc.rec_stride;
        for (uint c = 0u; c < 4u; c++) {
            uint i = i0 + c;
            float x = i < L.n_in ? acts.v[ab + xo[c]] : (i == L.n_in ? 1.0 : 0.0);
            for (uint b = 0u; b < OB; b++) acc[c * OB + b] += dpre[b] * x;
        }
    }
    for (uint b = 0u; b < OB; b++) {
        uint ob = ob0 + b;
        if (ob >= blocks) break;
        for (uint c = 0u; c < 4u; c++) {
            uint i = i0 + c;
            if (i < L.n_in) grads.v[L.w_off + ob * L.n_in + i] = acc[c * OB + b];
            else if (i == L.n_in) grads.v[L.b_off + ob] = acc[c * OB + b];
        }
    }
}
