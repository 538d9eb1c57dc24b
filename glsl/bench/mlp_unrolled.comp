// mlp_unrolled: a probe of what llvmpipe does with an MLP that has no control flow at all
// (`examples/unrolled_probe.rs`; docs/PERFORMANCE.md). Every loop is unrolled at pipeline
// creation (the architecture is in specialisation constants), so activations are SSA values and
// the weights, copied once per workgroup into shared memory, are read outside any loop: plain
// scalar loads with no bounds check and no execution mask. Not a renderer kernel: its price is
// compile time that grows faster than the network.
// Network: NIN → W → … → W (DEPTH ReLU layers), weights [layer][out][in + 1] (bias last);
// invocation inputs x_i = sin((id + i)·1e-3 + pc.phase); out: per sample Σ over outputs o of
// h[o], split by o mod 4 into a vec4. Twin: src/bench.rs `unrolled_probe_twin`.
#version 460
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
#include "abi/render.glsl"

#define WG 64
layout(local_size_x = WG) in;
layout(constant_id = 0) const uint NIN = 39;    // inputs, ≤ MAX_UNROLLED_WIDTH
layout(constant_id = 1) const uint W = 64;      // hidden width, ≤ MAX_UNROLLED_WIDTH
layout(constant_id = 2) const uint DEPTH = 2;   // layers
layout(constant_id = 3) const uint S = 1;       // samples per invocation, ≤ MAX_UNROLLED_SPT

layout(std430, binding = 0) readonly buffer Params_ { float v[]; } params;
layout(std430, binding = 1) writeonly buffer Sink_ { vec4 v[]; } sink;
layout(push_constant) uniform Push_ { MlpUnrolledPush pc; };

shared float wsh[MAX_UNROLLED_WEIGHTS];

// One dense ReLU layer x ← max(W·x + b, 0) over N_IN inputs, weights from wsh[OFF].
#define LAYER(N_IN, OFF)                                                                          \
    {                                                                                             \
        [[unroll]] for (uint o = 0u; o < W; o++) {                                                \
            uint row = (OFF) + o * ((N_IN) + 1u);                                                 \
            float a[MAX_UNROLLED_SPT];                                                            \
            [[unroll]] for (uint s = 0u; s < S; s++) a[s] = wsh[row + (N_IN)];                    \
            [[unroll]] for (uint i = 0u; i < (N_IN); i++) {                                       \
                float w = wsh[row + i];                                                           \
                [[unroll]] for (uint s = 0u; s < S; s++) a[s] = fma(w, x[s][i], a[s]);            \
            }                                                                                     \
            [[unroll]] for (uint s = 0u; s < S; s++) h[s][o] = max(a[s], 0.0);                    \
        }                                                                                         \
        [[unroll]] for (uint s = 0u; s < S; s++)                                                  \
            [[unroll]] for (uint o = 0u; o < W; o++) x[s][o] = h[s][o];                           \
    }

void main() {
    uint wg = gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x;
    uint id = wg * WG * S + gl_LocalInvocationID.x;
    for (uint i = gl_LocalInvocationID.x; i < pc.n_weights; i += WG) wsh[i] = params.v[i];
    barrier();
    float x[MAX_UNROLLED_SPT][MAX_UNROLLED_WIDTH];
    float h[MAX_UNROLLED_SPT][MAX_UNROLLED_WIDTH];
    [[unroll]] for (uint s = 0u; s < S; s++)
        [[unroll]] for (uint i = 0u; i < NIN; i++) x[s][i] = sin(float(id + s * WG + i) * 1e-3 + pc.phase);
    // The first layer, then the hidden ones: every trip count a constant of its own, so that
    // NIR unrolls each loop without first having to unroll the layer loop around it.
    LAYER(NIN, 0u);
    [[unroll]] for (uint l = 1u; l < DEPTH; l++) LAYER(W, W * (NIN + 1u) + (l - 1u) * W * (W + 1u));
    [[unroll]] for (uint s = 0u; s < S; s++) {
        vec4 r = vec4(0.0);
        [[unroll]] for (uint o = 0u; o < W; o++) r[o % 4u] += x[s][o];
        sink.v[id + s * WG] = r;
    }
}
