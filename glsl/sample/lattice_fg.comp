// lattice_fg: a level's foreground σ from its density lattice instead of its MLP (the levels
// before the last, which only place the last level's samples). Per sample, raw = (0, 0, 0, σ):
// σ is the trilinear interpolation of the lattice's corner values at the point o + z·d (f32,
// not contracted into an fma), rgb is 0 as the σ-only MLP leaves it.
//   u = clamp((p + 1)·(res/2), 0, res); i = min(⌊u⌋, res − 1); f = u − i;
//   σ = Σ_{c ∈ {0,1}³} Π_a (c_a ? f_a : 1 − f_a) · lattice[i + c],
// corner (ix, iy, iz) at (iz·(res + 1) + iy)·(res + 1) + ix.
// Twin: src/reference/lattice_fg.rs (`sigma_at`).
#version 460
#extension GL_GOOGLE_include_directive : require
#include "abi/render.glsl"

layout(local_size_x = 64) in;

layout(std430, binding = 0) readonly buffer Rays_ { RayIn v[]; } rays;
layout(std430, binding = 1) readonly buffer Z_ { float v[]; } z;
layout(std430, binding = 2) writeonly buffer Raw_ { vec4 v[]; } raw;
layout(std430, binding = 3) readonly buffer Lattice_ { float v[]; } lattice;
layout(push_constant) uniform Push_ { LatticeFgPush pc; };

void main() {
    uint wg = gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x;   // 2-D grid
    uint s = wg * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
    if (s >= pc.n_samples) return;
    uint ray = s / pc.samples_per_ray;
    precise vec3 p = rays.v[ray].origin_near.xyz + z.v[s] * rays.v[ray].dir.xyz;
    float res = float(pc.res);
    precise vec3 u = clamp((p + 1.0) * (0.5 * res), vec3(0.0), vec3(res));
    uvec3 i = min(uvec3(floor(u)), uvec3(pc.res - 1u));
    precise vec3 f = u - vec3(i);
    uint n = pc.res + 1u;
    float sigma = 0.0;
    for (uint k = 0u; k < 8u; k++) {
        uvec3 c = uvec3(k & 1u, (k >> 1u) & 1u, k >> 2u);
        vec3 w = mix(1.0 - f, f, bvec3(c));
        uvec3 q = i + c;
        sigma += w.x * w.y * w.z * lattice.v[pc.first + (q.z * n + q.y) * n + q.x];
    }
    raw.v[s] = vec4(0.0, 0.0, 0.0, sigma);
}
