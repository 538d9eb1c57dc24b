// cull_fg / cull_bg: leave out the samples a render does not need before the fused MLP runs.
// Every sample of the batch is tested once; the live ones are appended to `live` (count in
// live[0], ids from live[LIVE_IDS], one atomic per subgroup), the others get raw = 0 (σ = 0,
// rgb = 0: no weight, no colour) and no MLP work. The MLP kernels then take the list
// (MlpPush.compacted). A sample is left out when
//   cull_fg: its point o + z·d lies in a clear cell of the occupancy grid (known-empty space);
//   cull_bg: its ray's foreground transmittance (spent[ray].rgb_lambda.w, from a foreground-only
//            composite) is below spent_below — the background adds less than that to any output —
//            or its point (x', y', z', 1/r) lies in a clear cell of the background grid.
// Twin: src/nerf/occupancy.rs (`occupied`) and src/reference/render.rs (`render_culled`).
#version 460
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_ballot : require
#extension GL_KHR_memory_scope_semantics : require
#include "abi/render.glsl"
#include "lib/occupancy.glsl"
#include "lib/sphere.glsl"

layout(local_size_x = 64) in;
layout(constant_id = 10) const bool ROBUST = false;   // the background mapping of the MLP

layout(std430, binding = 0) readonly buffer Rays_ { RayIn v[]; } rays;
layout(std430, binding = 1) readonly buffer Z_ { float v[]; } z;
layout(std430, binding = 2) writeonly buffer Raw_ { vec4 v[]; } raw;
layout(std430, binding = 3) buffer Live_ { uint v[]; } live;
layout(std430, binding = 4) readonly buffer Occ_ { uint v[]; } occ;
#ifdef VOLUME_BG
layout(std430, binding = 5) readonly buffer Spent_ { RayOut v[]; } spent;
#endif
layout(push_constant) uniform Push_ { CullPush pc; };

void main() {
    uint wg = gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x;   // 2-D grid
    uint sid = wg * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    bool exists = sid < pc.n_samples;
    uint s = min(sid, pc.n_samples - 1u);
    uint ray = s / pc.samples_per_ray;
    bool keep = true;
#ifdef VOLUME_BG
    if (pc.spent_below > 0.0) keep = spent.v[ray].rgb_lambda.w >= pc.spent_below;
    if (keep && pc.grid_res > 0u) {
        // The point the background MLP evaluates (glsl/mlp/mlp_fwd.comp).
        vec3 o = rays.v[ray].origin_near.xyz, d = rays.v[ray].dir.xyz;
        vec4 p = ROBUST ? depth2pts_outside_robust(o, d, z.v[s]) : depth2pts_outside(o, d, z.v[s]);
        uint c = occupancy_bg_cell(p, pc.grid_res);
        keep = ((occ.v[pc.grid_word + c / 32u] >> (c % 32u)) & 1u) != 0u;
    }
#else
    if (pc.grid_res > 0u) {
        // Not contracted into an fma, so that the twin's f32 point is the same.
        precise vec3 p = rays.v[ray].origin_near.xyz + z.v[s] * rays.v[ray].dir.xyz;
        uint c = occupancy_cell(p, pc.grid_res);
        keep = ((occ.v[pc.grid_word + c / 32u] >> (c % 32u)) & 1u) != 0u;
    }
#endif
    keep = keep && exists;
    if (exists && !keep) raw.v[sid] = vec4(0.0);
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
