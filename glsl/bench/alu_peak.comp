// alu_peak: the multiply-add ceiling of this device as its shader compiler sees it. Every
// invocation runs CHAINS independent vec4 multiply-add chains in registers for `iters` rounds of
// UNROLL steps, with no memory traffic in the loop; the sums go to `sink` so nothing is dead.
// FLOP = invocations · iters · UNROLL · CHAINS · 4 lanes · 2. No twin: it computes nothing.
#version 460
#extension GL_GOOGLE_include_directive : require
#include "abi/render.glsl"

layout(local_size_x = 64) in;
layout(constant_id = 0) const uint UNROLL = 4;
#define CHAINS 8u

layout(std430, binding = 0) writeonly buffer Sink_ { vec4 v[]; } sink;
layout(push_constant) uniform Push_ { AluPeakPush pc; };

void main() {
    uint id = (gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x) * 64u + gl_LocalInvocationID.x;
    vec4 m = vec4(pc.mul), b = vec4(pc.add);
    vec4 a[CHAINS];
    for (uint c = 0u; c < CHAINS; c++) a[c] = vec4(float(id + c) * 1e-6);
    for (uint i = 0u; i < pc.iters; i++)
        for (uint u = 0u; u < UNROLL; u++)
            for (uint c = 0u; c < CHAINS; c++) a[c] = fma(a[c], m, b);
    vec4 s = vec4(0.0);
    for (uint c = 0u; c < CHAINS; c++) s += a[c];
    sink.v[id] = s;
}
