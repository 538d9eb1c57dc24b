// Unit-sphere geometry. Twin: src/reference/sphere.rs (official intersect_sphere and
// depth2pts_outside arithmetic, float32).
#ifndef LIB_SPHERE_GLSL
#define LIB_SPHERE_GLSL

const float TINY_NUMBER = 1e-6;
const float HUGE_NUMBER = 1e10;

// Far ray parameter of the unit sphere; negative infinity where the chord midpoint is on or
// outside the sphere (the official code raises there; the host rejects such rays up front).
float intersect_sphere(vec3 o, vec3 d) {
    float d1 = -dot(d, o) / dot(d, d);
    vec3 p = o + d1 * d;
    float p_norm_sq = dot(p, p);
    if (!(p_norm_sq < 1.0)) return -1.0 / 0.0;
    return d1 + sqrt(1.0 - p_norm_sq) / length(d);
}

// (x', y', z', 1/r) of the background point at inverse radius `depth` on the ray.
vec4 depth2pts_outside(vec3 o, vec3 d, float depth) {
    float d1 = -dot(d, o) / dot(d, d);
    vec3 p_mid = o + d1 * d;
    float p_mid_norm = length(p_mid);
    float ray_d_cos = 1.0 / length(d);
    float d2 = sqrt(1.0 - p_mid_norm * p_mid_norm) * ray_d_cos;
    vec3 p_sphere = o + (d1 + d2) * d;
    vec3 axis = cross(o, p_sphere);
    axis = axis / length(axis);
    float phi = asin(p_mid_norm);
    float theta = asin(p_mid_norm * depth);
    float a = phi - theta;
    float c = cos(a);
    vec3 p = p_sphere * c + cross(axis, p_sphere) * sin(a) + axis * dot(axis, p_sphere) * (1.0 - c);
    return vec4(p / length(p), depth);
}

#endif
