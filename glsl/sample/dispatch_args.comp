// dispatch_args: the workgroup grid of the fused MLP over a compacted sample list (written by
// cull_*), for vkCmdDispatchIndirect: ceil(live[0] / per_group) workgroups, x ≤ MAX_GROUPS_X and
// the rest in y (as the host's grid()), at least one in x so that the grid is valid. Also adds
// the list's length to stats[stat]: how many samples the MLP evaluates (bench, render.json).
#version 460
#extension GL_GOOGLE_include_directive : require
#include "abi/render.glsl"

layout(local_size_x = 1) in;

layout(std430, binding = 0) readonly buffer Live_ { uint v[]; } live;
layout(std430, binding = 1) writeonly buffer Args_ { uint v[]; } args;
layout(std430, binding = 2) buffer Stats_ { uint v[]; } stats;
layout(push_constant) uniform Push_ { DispatchArgsPush pc; };

void main() {
    uint n = live.v[0];
    uint groups = (n + pc.per_group - 1u) / pc.per_group;
    uint gx = clamp(groups, 1u, MAX_GROUPS_X);
    args.v[0] = gx;
    args.v[1] = groups == 0u ? 0u : (groups + gx - 1u) / gx;
    args.v[2] = 1u;
    stats.v[pc.stat] += n;
}
