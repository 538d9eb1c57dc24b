// mlp_fwd_encode_fg / mlp_fwd_encode_bg: the layered MLP's first stage (CPU drivers; see
// mlp/mlp_layer.comp): each invocation takes one sample of the slice and writes its encoded
// position (rows 0 ..) and view direction (rows dir_row ..) into its column of the tile.
// Lanes past the last sample encode the last one again (their column is padding, never
// written back). Twin: src/reference/mlp_fwd.rs.
#version 460
#extension GL_GOOGLE_include_directive : require
#include "abi/render.glsl"
#include "abi/layer.glsl"
#include "lib/sphere.glsl"
#include "lib/encode.glsl"

#define WG 64
layout(local_size_x = WG) in;
#include "lib/spec.glsl"

layout(std430, binding = 0) readonly buffer Rays_ { RayIn v[]; } rays;
layout(std430, binding = 1) readonly buffer Z_ { float v[]; } z;
layout(std430, binding = 2) readonly buffer Nets_ { NetDesc v[]; } nets;
layout(std430, binding = 3) readonly buffer Live_ { uint v[]; } live;
layout(std430, binding = 4) writeonly buffer X_ { float v[]; } x;
layout(push_constant) uniform Push_ { MlpFwdEncodePush pc; };

#include "lib/mlp_input.glsl"

void main() {
    bool compacted = pc.compacted != 0u;
    uint n = compacted ? live.v[0] : pc.n_samples;
    uint idx = min(pc.first + gl_WorkGroupID.y * WG + gl_LocalInvocationID.x, n - 1u);
    uint sid = compacted ? live.v[LIVE_IDS + idx] : idx;
    uint base = gl_WorkGroupID.y * pc.rows * WG + gl_LocalInvocationID.x;
    NetDesc net = nets.v[pc.net];
    vec4 pos;
    vec3 vdir;
    mlp_input(sid, pc.samples_per_ray, false, pos, vdir);
    for (uint e = 0u; e < net.pos_embed_dim; e++)
        x.v[base + e * WG] = embed_entry(pos[e % net.pos_dim], e / net.pos_dim);
    for (uint e = 0u; e < net.dir_embed_dim; e++)
        x.v[base + (pc.dir_row + e) * WG] = embed_entry(vdir[e % 3u], e / 3u);
}
