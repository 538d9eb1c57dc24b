// bg_points: the inverted-sphere points (x', y', z', 1/r) of given (ray, 1/r) pairs — the
// mapping the background MLP evaluates, exposed for tests and debug output.
// Twin: src/reference/bg_points.rs (bg_point; the mappings in sphere.rs).
// In:  rays [n] RayIn with dir.w = 1/r.   Out: pts [n] vec4.
#version 460
#extension GL_GOOGLE_include_directive : require
#include "abi/render.glsl"
#include "lib/sphere.glsl"

layout(local_size_x = 64) in;
#include "lib/spec.glsl"
layout(std430, binding = 0) readonly buffer Rays_ { RayIn v[]; } rays;
layout(std430, binding = 1) writeonly buffer Pts_ { vec4 v[]; } pts;
layout(push_constant) uniform Push_ { BgPointsPush pc; };

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.n) return;
    RayIn r = rays.v[i];
    pts.v[i] = ROBUST ? depth2pts_outside_robust(r.origin_near.xyz, r.dir.xyz, r.dir.w)
                      : depth2pts_outside(r.origin_near.xyz, r.dir.xyz, r.dir.w);
}
