// dispatch_args_slices: the indirect grids of the layered MLP over a compacted sample list (written
// by cull_*): slice s of slice_tiles·64 list entries gets ceil(rest / 64) tiles (0 past the
// list's end; a zero grid is a valid empty dispatch), once per distinct x extent of the
// layered dispatches. With slice0 = 0 it also adds the list's length to stats[stat] (what
// dispatch_args does for the fused MLP).
#version 460
#extension GL_GOOGLE_include_directive : require
#include "abi/layer.glsl"

layout(local_size_x = 64) in;

layout(std430, binding = 0) readonly buffer Live_ { uint v[]; } live;
layout(std430, binding = 1) writeonly buffer Args_ { uint v[]; } args;
layout(std430, binding = 2) buffer Stats_ { uint v[]; } stats;
layout(push_constant) uniform Push_ { DispatchArgsSlicesPush pc; };

void main() {
    uint n = live.v[0];
    uint i = gl_GlobalInvocationID.x;
    if (i == 0u && pc.slice0 == 0u) stats.v[pc.stat] += n;
    if (i >= pc.n_slices * pc.n_gx) return;
    uint s = pc.slice0 + i / pc.n_gx, g = i % pc.n_gx;
    uint first = s * pc.slice_tiles * 64u;
    uint rest = n > first ? n - first : 0u;
    uint tiles = min((rest + 63u) / 64u, pc.slice_tiles);
    uint gx = g < 4u ? pc.gx0[g] : pc.gx1[g - 4u];
    args.v[3u * i] = gx;
    args.v[3u * i + 1u] = tiles;
    args.v[3u * i + 2u] = 1u;
}
