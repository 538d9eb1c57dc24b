// Unit-sphere geometry. Twin: src/reference/sphere.rs (official intersect_sphere and
// depth2pts_outside arithmetic, float32).
#ifndef LIB_SPHERE_GLSL
#define LIB_SPHERE_GLSL

const float TINY_NUMBER = 1e-6;
const float HUGE_NUMBER = 1e10;
// OFFICIAL_FACTOR: the official transmittance factor 1 − α + TINY, α = 1 − e, e = exp(−σδ), is
// written e + TINY where e is at hand, and (1 + TINY) − α where only α is: in float32 the
// literal 1 − (1 − e) loses up to half an ulp of 1 (6e-8) to cancellation, which the official
// gradients are measurably further from (tests/train_gpu.rs: 7x on the worst tensor). The
// optimiser of the shaderc built from source made these rewrites itself; written out, every
// shaderc compiles the same arithmetic.
const float ONE_PLUS_TINY = 1.0 + TINY_NUMBER;

// asin to ~1 ulp on [-1, 1]. Drivers may lower GLSL asin to a short polynomial (NIR's is
// accurate to ~1e-5 only); this is the classic single-precision minimax form: |x| ≤ 0.5 directly,
// otherwise asin(x) = π/2 − 2·asin(√((1−x)/2)).
float asin_precise(float x) {
    float a = abs(x);
    bool big = a > 0.5;
    float z = big ? 0.5 * (1.0 - a) : a * a;
    float t = big ? sqrt(z) : a;
    float p = ((((4.2163199048e-2 * z + 2.4181311049e-2) * z + 4.5470025998e-2) * z + 7.4953002686e-2) * z
               + 1.6666752422e-1) * z * t + t;
    if (big) p = 1.5707963267948966 - 2.0 * p;
    return sign(x) * p;
}

// The official functions run in float32 torch ops: every product and sum rounded on its own
// (no fused multiply-add), 3-vector sums left to right. `precise` keeps the compiler from
// contracting or reordering, which matters where the arithmetic cancels (|o| → 1).
float dot3(vec3 a, vec3 b) {
    precise float x = a.x * b.x;
    precise float y = a.y * b.y;
    precise float z = a.z * b.z;
    precise float r = (x + y) + z;
    return r;
}
float norm3(vec3 a) { return sqrt(dot3(a, a)); }
vec3 axpy(float t, vec3 d, vec3 o) {   // o + t·d, rounded as two ops
    precise vec3 td = t * d;
    precise vec3 r = o + td;
    return r;
}
vec3 cross_exact(vec3 a, vec3 b) {
    precise float x0 = a.y * b.z;
    precise float x1 = a.z * b.y;
    precise float y0 = a.z * b.x;
    precise float y1 = a.x * b.z;
    precise float z0 = a.x * b.y;
    precise float z1 = a.y * b.x;
    precise vec3 r = vec3(x0 - x1, y0 - y1, z0 - z1);
    return r;
}

// Far ray parameter of the unit sphere; negative infinity where the chord midpoint is on or
// outside the sphere (the official code raises there; the host rejects such rays up front).
float intersect_sphere(vec3 o, vec3 d) {
    precise float d1 = -dot3(d, o) / dot3(d, d);
    vec3 p = axpy(d1, d, o);
    float p_norm_sq = dot3(p, p);
    if (!(p_norm_sq < 1.0)) return -1.0 / 0.0;
    precise float ds2 = sqrt(1.0 - p_norm_sq) / norm3(d);
    precise float r = d1 + ds2;
    return r;
}

// (x', y', z', 1/r) of the background point at inverse radius `depth` on the ray
// (official depth2pts_outside, op for op).
vec4 depth2pts_outside(vec3 o, vec3 d, float depth) {
    precise float d1 = -dot3(d, o) / dot3(d, d);
    vec3 p_mid = axpy(d1, d, o);
    float p_mid_norm = norm3(p_mid);
    precise float ray_d_cos = 1.0 / norm3(d);
    precise float m2 = p_mid_norm * p_mid_norm;
    precise float d2 = sqrt(1.0 - m2) * ray_d_cos;
    precise float t = d1 + d2;
    vec3 p_sphere = axpy(t, d, o);
    vec3 axis = cross_exact(o, p_sphere);
    // Where o × p_sphere is exactly 0 (o ∥ d, camera at the centre) the official code divides
    // 0/0 and returns NaN; the rotation angle is 0 there, so a zero axis gives its limit,
    // p_sphere, instead of a NaN that a later max() could silently turn into garbage.
    float an = norm3(axis);
    precise vec3 k = an > 0.0 ? axis / an : vec3(0.0);
    float phi = asin_precise(p_mid_norm);
    precise float md = p_mid_norm * depth;
    float theta = asin_precise(md);
    precise float a = phi - theta;
    float c = cos(a);
    float sn = sin(a);
    vec3 kxp = cross_exact(k, p_sphere);
    float kdp = dot3(k, p_sphere);
    precise float omc = 1.0 - c;
    precise vec3 term0 = p_sphere * c;
    precise vec3 term1 = kxp * sn;
    precise vec3 term2 = (k * kdp) * omc;
    precise vec3 p = (term0 + term1) + term2;
    precise vec3 pn = p / norm3(p);
    return vec4(pn, depth);
}

// ---- robust mode ----------------------------------------------------------------------------
// Far root of |o + t·d| = 1 without cancellation: a t² + 2 b t + c = 0, a = d·d, b = d·o,
// c = o·o − 1 < 0 inside the sphere, so the roots have opposite signs and the far one is positive.
float intersect_sphere_robust(vec3 o, vec3 d) {
    float a = dot(d, d);
    float b = dot(d, o);
    float c = dot(o, o) - 1.0;
    float disc = max(b * b - a * c, 0.0);
    float sq = sqrt(disc);
    return b <= 0.0 ? (sq - b) / a : -c / (b + sq);
}

// Inverted-sphere point with a well-conditioned rotation axis: o × p_sphere = t·(o × d), so the
// axis is (o × d)/|o × d|, and the chord distance is |o × d|/|d| (no 1 − m² cancellation). Where
// o × d = 0 (camera at the centre, rays through it) the rotation angle is 0 and the point is
// p_sphere itself: the limit the official formula's 0/0 stands for. 1/r = 0 gives the direction
// at infinity.
vec4 depth2pts_outside_robust(vec3 o, vec3 d, float depth) {
    float t = intersect_sphere_robust(o, d);
    vec3 p_sphere = o + t * d;
    p_sphere /= length(p_sphere);
    vec3 oxd = cross(o, d);
    float l = length(oxd);
    float m = clamp(l / length(d), 0.0, 1.0);
    float a = asin_precise(m) - asin_precise(m * clamp(depth, 0.0, 1.0));
    vec3 p = p_sphere;
    if (l > 0.0 && a != 0.0) {
        vec3 k = oxd / l;
        p = p_sphere * cos(a) + cross(k, p_sphere) * sin(a) + k * dot(k, p_sphere) * (1.0 - cos(a));
    }
    return vec4(p / length(p), depth);
}

// 1 − exp(−τ) for τ ≥ 0 (Inf allowed), without cancellation for small τ; in [0, 1].
float alpha_from_tau(float tau) {
    if (tau < 1e-3) return tau * (1.0 - tau * (0.5 - tau * (1.0 / 6.0)));
    return clamp(1.0 - exp(-tau), 0.0, 1.0);
}

// σ·δ that is never NaN: 0 where the interval is empty (σ = Inf included), Inf stays Inf.
float optical_depth(float sigma, float dist) {
    return (dist > 0.0 && sigma > 0.0) ? sigma * dist : 0.0;
}

#endif
