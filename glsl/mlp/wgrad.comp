// wgrad: weight and bias gradients of one layer, ∂W[o][i] = Σ_s dpre[s][o]·x[s][i] and
// ∂b[o] = Σ_s dpre[s][o], split over the samples (split-K): workgroup (x, y, z) sums chunk
// chunk_first + z of the samples for one tile of the layer and writes the partial sums to
// `part` (chunk-major, each chunk a [n_out][n_in + 1] matrix); wgrad_reduce then adds the
// chunks up in order, so the result is deterministic.
// Work split for SIMD-per-lane devices (llvmpipe runs a subgroup as one vector): a tile is
// LANES·CPL input columns (CPL per lane; column n_in is the bias) times OUTS consecutive outputs.
// The outputs come from the workgroup id, so each sample's OUTS pre-activation gradients are
// uniform (scalar loads, broadcast, each feeding CPL FMAs per lane) and the CPL activations per
// lane and sample are the only per-lane loads, each feeding OUTS FMAs. Consecutive workgroups share a
// chunk, so its records are read from cache by every tile instead of from memory.
// Twin: src/reference/wgrad.rs (accumulate).
#version 460
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_ballot : require
#include "abi/render.glsl"

// A workgroup is one subgroup: LANES = 8 (llvmpipe's vector), 32 (NVIDIA), 64 (AMD wave64);
// the host picks the permutation that matches the device's subgroup size.
layout(local_size_x = LANES) in;
layout(constant_id = 1) const uint OUTS = 16;   // outputs per workgroup
layout(constant_id = 2) const uint CPL = 4;     // input columns per lane, 8 apart

layout(std430, binding = 0) readonly buffer Nets_ { NetDesc v[]; } nets;
layout(std430, binding = 1) readonly buffer Acts_ { float v[]; } acts;
layout(std430, binding = 2) readonly buffer Grec_ { float v[]; } grec;
layout(std430, binding = 3) writeonly buffer Part_ { float v[]; } part;
layout(std430, binding = 4) readonly buffer Mask_ { uint v[]; } mask;   // where pc.masked
layout(push_constant) uniform Push_ { WgradPush pc; };

#include "lib/train_record.glsl"

void main() {
    NetDesc net = nets.v[pc.net];
    LayerDesc L = net.layers[pc.layer];
    uint cols = L.n_in + 1u;
    uint o0 = gl_WorkGroupID.y * OUTS;                       // uniform
    uint s0 = (pc.chunk_first + gl_WorkGroupID.z) * pc.chunk_samples;
    uint s1 = min(s0 + pc.chunk_samples, pc.n_samples);
    // Lane l takes columns base + LANES·c + l (c < CPL); column n_in is the bias. Every lane runs
    // the loop (uniform loads need it); columns past the bias read column 0 and write nothing.
    uint col[CPL], xo[CPL];
    float keep[CPL], one[CPL];
    for (uint c = 0u; c < CPL; c++) {
        uint i = gl_WorkGroupID.x * LANES * CPL + LANES * c + gl_LocalInvocationID.x;
        col[c] = i;
        xo[c] = rec_input(net, pc.layer, i < L.n_in ? i : 0u);
        keep[c] = i < L.n_in ? 1.0 : 0.0;
        one[c] = i == L.n_in ? 1.0 : 0.0;
    }
    uint g0 = grec_layer(net, pc.layer);
    float acc[CPL * OUTS];
    for (uint r = 0u; r < CPL * OUTS; r++) acc[r] = 0.0;
    for (uint s = s0; s < s1; s++) {
        // Samples the training forward left out carry no gradient (and have no records).
        if (pc.masked != 0u && mask.v[subgroupBroadcastFirst(s)] == 0u) continue;
        float x[CPL];
        for (uint c = 0u; c < CPL; c++) x[c] = acts.v[s * pc.rec_stride + xo[c]] * keep[c] + one[c];
        uint gb = s * pc.grec_stride + g0;
        // The offsets are uniform by construction; subgroupBroadcastFirst makes them so for the
        // compiler too (llvmpipe 25 keeps loop counters per lane and would load lane by lane).
        for (uint r = 0u; r < OUTS; r++) {
            float g = grec.v[subgroupBroadcastFirst(gb + min(o0 + r, L.n_out - 1u))];
            for (uint c = 0u; c < CPL; c++) acc[c * OUTS + r] += g * x[c];
        }
    }
    uint base = gl_WorkGroupID.z * L.n_out * cols;
    for (uint c = 0u; c < CPL; c++) {
        uint i = col[c];
        if (i >= cols) continue;
        for (uint r = 0u; r < OUTS; r++) {
            uint o = o0 + r;
            if (o >= L.n_out) break;
            part.v[base + o * cols + i] = acc[c * OUTS + r];
        }
    }
}
