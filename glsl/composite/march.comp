// march_fg / march_bg: early ray termination's running transmittance. Composites one segment of
// each ray's samples (MarchPush.seg_first .. + seg_len, near → far; the background's are stored
// far → near) into trans[ray], the transmittance in front of the next segment: the product over
// the segment of each sample's transmittance factor as composite_fwd has it —
//   official: 1 − α + TINY_NUMBER with α = 1 − exp(−σ·dist);  robust: exp(−optical_depth(σ, dist))
// (dist as composite_fwd: fg |d|·Δz, the last one to far; bg Δ(1/r), the farthest HUGE_NUMBER /
// its limit). Samples left out have σ = 0 (raw zeroed), a factor of 1 (+ TINY). trans starts at 1
// for the foreground's first segment and runs on through the background, so that for cull_bg it
// is bg_lambda times the background's transmittance so far.
// Twin: src/reference/march.rs (`fg_factor`, `bg_factor`; the `stop_below` decision in cull.rs).
#version 460
#extension GL_GOOGLE_include_directive : require
#include "abi/render.glsl"
#include "lib/sphere.glsl"

layout(local_size_x = 64) in;
#include "lib/spec.glsl"

layout(std430, binding = 0) readonly buffer Rays_ { RayIn v[]; } rays;
layout(std430, binding = 1) readonly buffer Far_ { float v[]; } far;
layout(std430, binding = 2) readonly buffer Z_ { float v[]; } z;
layout(std430, binding = 3) readonly buffer Raw_ { vec4 v[]; } raw;
layout(std430, binding = 4) buffer Trans_ { float v[]; } trans;
layout(push_constant) uniform Push_ { MarchPush pc; };

void main() {
    uint r = gl_GlobalInvocationID.x;
    if (r >= pc.n_rays) return;
    uint n = pc.samples_per_ray;
    uint base = r * n;
    uint end = min(pc.seg_first + pc.seg_len, n);
    float t = trans.v[r];
#ifndef VOLUME_BG
    float d_norm = length(rays.v[r].dir.xyz);
    float f = far.v[r];
#endif
    for (uint j = pc.seg_first; j < end; j++) {
#ifdef VOLUME_BG
        uint i = n - 1u - j;
        float sigma = raw.v[base + i].w;
        bool last = j + 1u == n;
        float dist = last ? HUGE_NUMBER : z.v[base + i] - z.v[base + i - 1u];
        if (ROBUST) {
            t *= last ? (sigma > 0.0 ? 0.0 : 1.0) : exp(-optical_depth(sigma, dist));
        } else {
            t *= exp(-sigma * dist) + TINY_NUMBER;   // OFFICIAL_FACTOR (lib/sphere.glsl)
        }
#else
        float zi = z.v[base + j];
        float next = j + 1u < n ? z.v[base + j + 1u] : f;
        float dist = d_norm * (next - zi);
        float sigma = raw.v[base + j].w;
        if (ROBUST) {
            t *= exp(-optical_depth(sigma, dist));
        } else {
            t *= exp(-sigma * dist) + TINY_NUMBER;   // OFFICIAL_FACTOR (lib/sphere.glsl)
        }
#endif
    }
    trans.v[r] = t;
}
