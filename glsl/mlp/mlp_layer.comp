// mlp_fwd_layer: one dense layer of the layered MLP over a slice of samples (CPU drivers whose code
// generator keeps straight-line code straight: Mesa >= 26 llvmpipe; src/nerf/forward/layered.rs).
// One sample per invocation; a workgroup's 64 samples are a tile whose rows are contiguous
// (x[(tile · rows + row) · 64 + lane]), so a subgroup's loads of one input are one vector and
// every weight address is uniform (a scalar load and a broadcast per multiply-add). The input
// loops have specialisation-constant trip counts and are unrolled at pipeline creation: the
// kernel is one straight block (no loop, no early return, hence no execution mask and no
// bounds check), and every lane computes and writes its own column (columns past the slice's
// samples are padding, never read back). An invocation holds 4·BLOCKS consecutive outputs; the
// grid's x picks the output group and y the tile (x first, so one tile's inputs stay in cache
// for all of its groups). Over a compacted list the grid is sized on the device
// (dispatch_args_slices.comp). Arithmetic: acc = bias, then fma over the first segment's inputs and
// then the second's, in input order, exactly as lib/tile_ops_portable.glsl: the outputs are
// bit-identical to mlp_fwd_* (tests/layered_mlp.rs). Twin: src/reference/mlp_fwd.rs.
#version 460
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
#include "abi/layer.glsl"

#define WG 64
layout(local_size_x = WG) in;
layout(constant_id = 0) const uint N0 = 64;      // inputs of the first segment
layout(constant_id = 1) const uint N1 = 0;       // inputs of the second (skip / view concat)
layout(constant_id = 2) const uint BLOCKS = 2;   // vec4 output blocks per invocation
layout(constant_id = 3) const uint RELU = 1;     // 1: max(·, 0) on the outputs

layout(std430, binding = 0) readonly buffer Params_ { vec4 v[]; } params;
layout(std430, binding = 1) buffer X_ { float v[]; } x;
layout(push_constant) uniform Push_ { MlpFwdLayerPush pc; };

void main() {
    uint base = gl_WorkGroupID.y * pc.rows * WG + gl_LocalInvocationID.x;   // row r: base + r·WG
    uint blocks = (pc.n_out + 3u) / 4u;
    uint ob0 = gl_WorkGroupID.x * BLOCKS;
    vec4 acc[BLOCKS];
    uint w[BLOCKS];
    [[unroll]] for (uint k = 0u; k < BLOCKS; k++) {
        uint b = min(ob0 + k, blocks - 1u);
        acc[k] = params.v[pc.b_off + b];
        w[k] = pc.w_off + b * pc.n_in;
    }
    [[unroll]] for (uint i = 0u; i < N0; i++) {
        vec4 a = vec4(x.v[base + (pc.in0_row + i) * WG]);
        [[unroll]] for (uint k = 0u; k < BLOCKS; k++) acc[k] = fma(params.v[w[k] + i], a, acc[k]);
    }
    [[unroll]] for (uint i = 0u; i < N1; i++) {
        vec4 a = vec4(x.v[base + (pc.in1_row + i) * WG]);
        [[unroll]] for (uint k = 0u; k < BLOCKS; k++) acc[k] = fma(params.v[w[k] + N0 + i], a, acc[k]);
    }
    [[unroll]] for (uint k = 0u; k < BLOCKS; k++) {
        vec4 o = RELU != 0u ? max(acc[k], vec4(0.0)) : acc[k];
        uint row = pc.out_row + 4u * (ob0 + k);
        [[unroll]] for (uint c = 0u; c < 4u; c++) x.v[base + (row + c) * WG] = o[c];
    }
}
