// wgrad: weight and bias gradients of one layer, ∂W[o][i] = Σ_s dpre[s][o]·x[s][i] and
// ∂b[o] = Σ_s dpre[s][o], split over the samples (split-K): workgroup (x, y, z) sums chunk
// chunk_first + z of the samples for one tile of the layer and writes the partial sums to
// `part` (chunk-major, each chunk a [n_out][n_in + 1] matrix); wgrad_reduce then adds the
// chunks up in order, so the result is deterministic.
// Work split for SIMD-per-lane devices (llvmpipe runs a subgroup as one vector): a tile is
// LANES·CPL input columns (CPL per lane) times OUTS consecutive outputs; the dispatch's last
// column of workgroups sums the bias gradients (column n_in of `part`).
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

// The bias gradients ∂b[o] = Σ_s dpre[s][o] of outputs o0 .. o0 + OUTS over samples s0 .. s1:
// the dispatch's last column of workgroups. Lane l takes outputs o0 + l + LANES·k; consecutive
// lanes read consecutive outputs of a sample's gradient record. Written as column n_in of `part`.
void bias_tile(NetDesc net, LayerDesc L, uint o0, uint s0, uint s1, uint base) {
    const uint PER = (OUTS + LANES - 1u) / LANES;
    uint cols = L.n_in + 1u;
    uint g0 = grec_layer(net, pc.layer);
    uint oo[PER];
    float acc[PER];
    for (uint k = 0u; k < PER; k++) {
        oo[k] = o0 + LANES * k + gl_LocalInvocationID.x;
        acc[k] = 0.0;
    }
    for (uint s = s0; s < s1; s++) {
        if (pc.masked != 0u && mask.v[subgroupBroadcastFirst(s)] == 0u) continue;
        uint gb = s * pc.grec_stride + g0;
        for (uint k = 0u; k < PER; k++) acc[k] += grec.v[gb + min(oo[k], L.n_out - 1u)];
    }
    for (uint k = 0u; k < PER; k++) {
        bool mine = LANES * k + gl_LocalInvocationID.x < OUTS && oo[k] < L.n_out;
        if (mine) part.v[base + oo[k] * cols + L.n_in] = acc[k];
    }
}

void main() {
    NetDesc net = nets.v[pc.net];
    LayerDesc L = net.layers[pc.layer];
    uint cols = L.n_in + 1u;
    uint o0 = gl_WorkGroupID.y * OUTS;                       // uniform
    uint s0 = (pc.chunk_first + gl_WorkGroupID.z) * pc.chunk_samples;
    uint s1 = min(s0 + pc.chunk_samples, pc.n_samples);
    uint base = gl_WorkGroupID.z * L.n_out * cols;
    // The last column of workgroups sums the bias gradients; the others tile the weights'
    // n_in columns (the bias as a column of its own would add a tile of 32 to every 64-input
    // layer for one column: a third of the work).
    if (gl_WorkGroupID.x == gl_NumWorkGroups.x - 1u) {
        bias_tile(net, L, o0, s0, s1, base);
        return;
    }
    // Lane l takes columns base + LANES·c + l (c < CPL). Every lane runs the loop (uniform
    // loads need it); columns past n_in read column 0 and write nothing.
    uint col[CPL], xo[CPL];
    float keep[CPL];
    for (uint c = 0u; c < CPL; c++) {
        uint i = gl_WorkGroupID.x * LANES * CPL + LANES * c + gl_LocalInvocationID.x;
        col[c] = i;
        xo[c] = rec_input(net, pc.layer, i < L.n_in ? i : 0u);
        keep[c] = i < L.n_in ? 1.0 : 0.0;
    }
    uint g0 = grec_layer(net, pc.layer);
    float acc[CPL * OUTS];
    for (uint r = 0u; r < CPL * OUTS; r++) acc[r] = 0.0;
    for (uint s = s0; s < s1; s++) {
        // Samples the training forward left out carry no gradient (and have no records).
        if (pc.masked != 0u && mask.v[subgroupBroadcastFirst(s)] == 0u) continue;
        float x[CPL];
        for (uint c = 0u; c < CPL; c++) x[c] = acts.v[s * pc.rec_stride + xo[c]] * keep[c];
        uint gb = s * pc.grec_stride + g0;
        // The offsets are uniform by construction; subgroupBroadcastFirst makes them so for the
        // compiler too (llvmpipe 25 keeps loop counters per lane and would load lane by lane).
        for (uint r = 0u; r < OUTS; r++) {
            float g = grec.v[subgroupBroadcastFirst(gb + min(o0 + r, L.n_out - 1u))];
            for (uint c = 0u; c < CPL; c++) acc[c * OUTS + r] += g * x[c];
        }
    }
    for (uint c = 0u; c < CPL; c++) {
        uint i = col[c];
        if (i >= L.n_in) continue;
        for (uint r = 0u; r < OUTS; r++) {
            uint o = o0 + r;
            if (o >= L.n_out) break;
            part.v[base + o * cols + i] = acc[c * OUTS + r];
        }
    }
}
