// The MLP's inputs of one sample: its point (fg: o + t·d; bg: the inverted-sphere point of
// depth 1/r; direct: the ray's origin_near itself) and its unit view direction. One source for
// the fused kernel (mlp/mlp_fwd.comp) and the layered one's encoding (mlp/mlp_encode.comp).
// The including kernel declares `rays` (RayIn) and `z` (float) and includes lib/sphere.glsl
// and lib/spec.glsl. Twin: src/reference/mlp_fwd.rs (bg points: bg_points.rs).
#ifndef LIB_MLP_INPUT_GLSL
#define LIB_MLP_INPUT_GLSL

void mlp_input(uint sid, uint samples_per_ray, bool direct, out vec4 pos, out vec3 vdir) {
    uint ray = sid / samples_per_ray;
    vec3 o = rays.v[ray].origin_near.xyz;
    vec3 d = rays.v[ray].dir.xyz;
    float zs = z.v[sid];
#ifdef VOLUME_BG
    pos = ROBUST ? depth2pts_outside_robust(o, d, zs) : depth2pts_outside(o, d, zs);
#else
    pos = vec4(o + zs * d, 0.0);
#endif
    if (direct) pos = rays.v[ray].origin_near;   // the raw position itself
    vdir = d / length(d);
}

#endif
