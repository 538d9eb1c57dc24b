// cull_fg / cull_bg: leave out the samples a render does not need before the fused MLP runs.
// The samples tested are one segment of every ray's (CullPush.seg_first, seg_len; all of them
// where seg_len = 0), each tested once; the live ones are appended to `live` (count in
// live[0], ids from live[LIVE_IDS], one atomic per subgroup), the others get raw = 0 (σ = 0,
// rgb = 0: no weight, no colour) and no MLP work. The MLP kernels then take the list
// (MlpFwdPush.compacted). A sample is left out when
//   cull_fg: its point o + z·d lies in a clear cell of the occupancy grid (known-empty space);
//   cull_bg: its ray's foreground transmittance (spent[ray].rgb_lambda.w, from a foreground-only
//            composite) is below spent_below — the background adds less than that to any output —
//            or its point (x', y', z', 1/r) lies in a clear cell of the background grid;
//   both:    its interval is empty (empty_intervals: per-ray importance counts' unused slots),
//            or early ray termination, its ray's transmittance so far (trans[ray]: the segments
//            before this one composited by march_*, the foreground's included for cull_bg) is
//            below stop_below.
// With from_mask, nothing is tested: the list is of the samples whose mask is set (training
// gathers the kept samples of every segment for the backward this way).
// Twin: src/reference/cull.rs (`fg_left_out`, `bg_left_out`), strung together by
// src/reference/render.rs (`render_culled`).
#version 460
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_ballot : require
#extension GL_KHR_memory_scope_semantics : require
#include "abi/render.glsl"
#include "lib/occupancy.glsl"
#include "lib/sphere.glsl"

layout(local_size_x = 64) in;
#include "lib/spec.glsl"

layout(std430, binding = 0) readonly buffer Rays_ { RayIn v[]; } rays;
layout(std430, binding = 1) readonly buffer Z_ { float v[]; } z;
layout(std430, binding = 2) writeonly buffer Raw_ { vec4 v[]; } raw;
layout(std430, binding = 3) buffer Live_ { uint v[]; } live;
layout(std430, binding = 4) readonly buffer Occ_ { uint v[]; } occ;
layout(std430, binding = 6) readonly buffer Trans_ { float v[]; } trans;
layout(std430, binding = 7) buffer Mask_ { uint v[]; } mask;
#ifdef VOLUME_BG
layout(std430, binding = 5) readonly buffer Spent_ { RayOut v[]; } spent;
#endif
layout(push_constant) uniform Push_ { CullPush pc; };

void main() {
    uint wg = gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x;   // 2-D grid
    uint item = wg * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    uint spr = pc.samples_per_ray;
    uint seg = pc.seg_len == 0u ? spr : pc.seg_len;
    uint n_items = pc.n_samples / spr * seg;
    bool exists = item < n_items;
    uint it = min(item, n_items - 1u);
    uint ray = it / seg;
    uint j = pc.seg_first + it % seg;   // near → far position along the ray
#ifdef VOLUME_BG
    uint sid = ray * spr + (spr - 1u - j);   // stored far → near
#else
    uint sid = ray * spr + j;
#endif
    uint s = sid;
    bool keep = !(pc.stop_below > 0.0 && trans.v[ray] < pc.stop_below);
#ifdef VOLUME_BG
    if (keep && pc.spent_below > 0.0) keep = spent.v[ray].rgb_lambda.w >= pc.spent_below;
    if (keep && pc.grid_res > 0u) {
        // The point the background MLP evaluates (glsl/mlp/mlp_fwd.comp).
        vec3 o = rays.v[ray].origin_near.xyz, d = rays.v[ray].dir.xyz;
        vec4 p = ROBUST ? depth2pts_outside_robust(o, d, z.v[s]) : depth2pts_outside(o, d, z.v[s]);
        uint c = occupancy_bg_cell(p, pc.grid_res);
        keep = ((occ.v[pc.grid_word + c / 32u] >> (c % 32u)) & 1u) != 0u;
    }
#else
    if (keep && pc.grid_res > 0u) {
        // Not contracted into an fma, so that the twin's f32 point is the same.
        precise vec3 p = rays.v[ray].origin_near.xyz + z.v[s] * rays.v[ray].dir.xyz;
        uint c = occupancy_cell(p, pc.grid_res);
        keep = ((occ.v[pc.grid_word + c / 32u] >> (c % 32u)) & 1u) != 0u;
    }
#endif
    if (keep && pc.empty_intervals != 0u) {
        // An empty interval (α = 0 whatever σ is): fg [z_j, z_{j+1}]; bg, stored far → near,
        // [z_{i−1}, z_i] in 1/r (the farthest, i = 0, reaches to infinity).
#ifdef VOLUME_BG
        keep = !(j + 1u < spr && z.v[s] == z.v[s - 1u]);
#else
        keep = !(j + 1u < spr && z.v[s] == z.v[s + 1u]);
#endif
    }
    if (pc.from_mask != 0u) {
        // The segments' decisions, gathered into one list (their raw and mask are written).
        keep = exists && mask.v[sid] != 0u;
    } else {
        keep = keep && exists;
        if (exists && !keep) raw.v[sid] = vec4(0.0);
        if (exists && pc.write_mask != 0u) mask.v[sid] = keep ? 1u : 0u;
    }
    uvec4 ballot = subgroupBallot(keep);
    uint n = subgroupBallotBitCount(ballot);
    uint base = 0u;
    // Relaxed, queue-family scope (no device-scope memory model needed): the list is read by
    // the next dispatch, after a barrier.
    if (subgroupElect() && n > 0u) base = atomicAdd(live.v[0], n, gl_ScopeQueueFamily,
                                                          gl_StorageSemanticsNone, gl_SemanticsRelaxed);
    base = subgroupBroadcastFirst(base);
    if (keep) live.v[LIVE_IDS + base + subgroupBallotExclusiveBitCount(ballot)] = sid;
}
