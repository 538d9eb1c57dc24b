// composite_bwd: gradient of the per-level loss mean((rgb − gt)²) through both volumes'
// compositing to per-sample (∂L/∂rgb, ∂L/∂σ). Twin: src/reference/composite_bwd.rs
// (fg_/bg_backward_official, fg_/bg_backward_robust).
// Official (TINY_NUMBER inside the cumprod, HUGE_NUMBER last bg interval):
//   f_i = 1 − α_i + TINY, T'_i = Π_{j<i} f_j, w_i = α_i T'_i, λ = Π f_i, rgb = Σ w c + λ·B
//   ∂L/∂α_i = (g·c_i) T'_i − (Σ_{k>i} (g·c_k) w_k + (g·B) λ) / f_i,  ∂α/∂σ = δ e^{−σδ}
// Robust (optical depths τ, T_i = exp(−Σ_{j<i} τ_j), no division, finite for τ ∈ [0, ∞]):
//   ∂L/∂τ_i = (g·c_i) T_{i+1} − Σ_{k>i} (g·c_k) w_k − (g·B) λ,  ∂τ/∂σ = δ on non-empty intervals;
//   the last bg interval (α a step in σ) passes no density gradient. Evaluated as
//   Σ_{k>i} (g·c_i − g·c_k) w_k + g·c_i·T_end (− g·B·λ for fg), which has no fp32 cancellation
//   where neighbouring colours agree (O(N²) per ray, negligible next to the MLPs).
// In:  rays, far, fg_z, bg_z [n_rays][N], fg_raw, bg_raw [n_rays·N], result [n_rays], target.
// Bounded scene (BOUNDED): B = BG_RGB, a constant, and no background gradient.
// Out: d_fg, d_bg [n_rays·N] vec4(∂rgb, ∂σ); sq_err [n_rays] (Σ over channels).
#version 460
#extension GL_GOOGLE_include_directive : require
#include "abi/render.glsl"
#include "lib/sphere.glsl"

layout(local_size_x = 64) in;
#define SPEC_BOUNDED
#include "lib/spec.glsl"

layout(std430, binding = 0) readonly buffer Rays_ { RayIn v[]; } rays;
layout(std430, binding = 1) readonly buffer Far_ { float v[]; } far;
layout(std430, binding = 2) readonly buffer FgZ_ { float v[]; } fg_z;
layout(std430, binding = 3) readonly buffer BgZ_ { float v[]; } bg_z;
layout(std430, binding = 4) readonly buffer FgRaw_ { vec4 v[]; } fg_raw;
layout(std430, binding = 5) readonly buffer BgRaw_ { vec4 v[]; } bg_raw;
layout(std430, binding = 6) readonly buffer Result_ { RayOut v[]; } result;
layout(std430, binding = 7) readonly buffer Target_ { vec4 v[]; } target;
layout(std430, binding = 8) writeonly buffer DFg_ { vec4 v[]; } d_fg;
layout(std430, binding = 9) writeonly buffer DBg_ { vec4 v[]; } d_bg;
layout(std430, binding = 10) writeonly buffer SqErr_ { float v[]; } sq_err;
layout(push_constant) uniform Push_ { CompositeBwdPush pc; };

float alpha_buf[MAX_SAMPLES];
float t_buf[MAX_SAMPLES];
float dist_buf[MAX_SAMPLES];

// Robust path (see the header). fg first needs the bg sum B; both use the same backward rule.
void robust_backward(uint r, vec3 g) {
    uint n = pc.n_samples;
    uint base = r * n;
    // Background forward, near → far (j), into alpha_buf (τ), t_buf (T_j), dist_buf (δ).
    float tau_sum = 0.0;
    // (A branch: written `BOUNDED ? vec3(..) : vec3(0)`, a specialisation-constant select of
    // vectors, it gave wrong values on Mesa 25 lavapipe.)
    vec3 bsum = vec3(0.0);
    if (BOUNDED) bsum = vec3(BG_R, BG_G, BG_B);
    for (uint j = 0u; j < n && !BOUNDED; j++) {
        uint i = n - 1u - j;
        bool last = j + 1u == n;
        float sigma = bg_raw.v[base + i].w;
        float dist = last ? 0.0 : bg_z.v[base + i] - bg_z.v[base + i - 1u];
        float tau = optical_depth(sigma, dist);
        float alpha = last ? (sigma > 0.0 ? 1.0 : 0.0) : alpha_from_tau(tau);
        float t = exp(-tau_sum);
        alpha_buf[j] = tau;
        t_buf[j] = t;
        dist_buf[j] = dist;
        bsum += alpha * t * bg_raw.v[base + i].xyz;
        tau_sum += tau;
    }
    // Foreground forward.
    float d_norm = length(rays.v[r].dir.xyz);
    float f = far.v[r];
    float fa[MAX_SAMPLES];
    float ft[MAX_SAMPLES];
    float fd[MAX_SAMPLES];
    tau_sum = 0.0;
    for (uint i = 0u; i < n; i++) {
        float zi = fg_z.v[base + i];
        float next = i + 1u < n ? fg_z.v[base + i + 1u] : f;
        float dist = d_norm * (next - zi);
        float tau = optical_depth(fg_raw.v[base + i].w, dist);
        fa[i] = tau;
        ft[i] = exp(-tau_sum);
        fd[i] = dist;
        tau_sum += tau;
    }
    float lambda = exp(-tau_sum);
    // Foreground backward. Σ_{k>i} w_k + λ = T_{i+1}, so ∂L/∂τ_i is evaluated in the
    // equivalent form Σ_{k>i} (g·c_i − g·c_k) w_k + (g·c_i − g·B) λ: where neighbouring colours
    // agree the terms vanish one by one instead of cancelling in a difference of sums (fp32).
    float gB = dot(g, bsum);
    for (uint i = 0u; i < n; i++) {
        vec4 rs = fg_raw.v[base + i];
        float gc = dot(g, rs.xyz);
        float d_tau = (gc - gB) * lambda;
        for (uint k = i + 1u; k < n; k++)
            d_tau += (gc - dot(g, fg_raw.v[base + k].xyz)) * alpha_from_tau(fa[k]) * ft[k];
        float w = alpha_from_tau(fa[i]) * ft[i];
        bool ok = fd[i] > 0.0 && !isinf(fa[i]);
        d_fg.v[base + i] = vec4(g * w, ok ? d_tau * fd[i] : 0.0);
    }
    if (BOUNDED) return;
    // Background backward, same form; the residual T after the last interval is
    // T_last·(1 − α_last) (0 where the last sample has density).
    vec3 gb = g * lambda;
    float last_sigma = bg_raw.v[base].w;
    float t_end = last_sigma > 0.0 ? 0.0 : t_buf[n - 1u];
    for (uint j = 0u; j < n; j++) {
        uint i = n - 1u - j;
        vec4 rs = bg_raw.v[base + i];
        bool last = j + 1u == n;
        float alpha = last ? (rs.w > 0.0 ? 1.0 : 0.0) : alpha_from_tau(alpha_buf[j]);
        float w = alpha * t_buf[j];
        float gc = dot(gb, rs.xyz);
        float d_tau = gc * t_end;
        for (uint k = j + 1u; k < n; k++) {
            uint ik = n - 1u - k;
            vec4 rk = bg_raw.v[base + ik];
            float ak = k + 1u == n ? (rk.w > 0.0 ? 1.0 : 0.0) : alpha_from_tau(alpha_buf[k]);
            d_tau += (gc - dot(gb, rk.xyz)) * ak * t_buf[k];
        }
        bool ok = !last && dist_buf[j] > 0.0 && !isinf(alpha_buf[j]);
        d_bg.v[base + i] = vec4(gb * w, ok ? d_tau * dist_buf[j] : 0.0);
    }
}

void main() {
    uint r = gl_GlobalInvocationID.x;
    if (r >= pc.n_rays) return;
    uint n = pc.n_samples;
    uint base = r * n;
    vec3 rgb = result.v[r].rgb_lambda.xyz;
    vec3 err = rgb - target.v[r].xyz;
    sq_err.v[r] = dot(err, err);
    vec3 g = pc.loss_scale * err;
    if (ROBUST) {
        robust_backward(r, g);
        return;
    }

    // Background sum B (before λ), near → far, and its weights.
    float t_excl = 1.0;
    // (A branch: written `BOUNDED ? vec3(..) : vec3(0)`, a specialisation-constant select of
    // vectors, it gave wrong values on Mesa 25 lavapipe.)
    vec3 bsum = vec3(0.0);
    if (BOUNDED) bsum = vec3(BG_R, BG_G, BG_B);
    for (uint j = 0u; j < n && !BOUNDED; j++) {
        uint i = n - 1u - j;
        float dist = j + 1u < n ? bg_z.v[base + i] - bg_z.v[base + i - 1u] : HUGE_NUMBER;
        float e = exp(-bg_raw.v[base + i].w * dist);
        float a = 1.0 - e;
        alpha_buf[j] = a;
        t_buf[j] = t_excl;
        dist_buf[j] = dist;
        bsum += a * t_excl * bg_raw.v[base + i].xyz;
        t_excl *= e + TINY_NUMBER;   // 1 − α + TINY (OFFICIAL_FACTOR, lib/sphere.glsl)
    }
    // Foreground forward quantities.
    float d_norm = length(rays.v[r].dir.xyz);
    float f = far.v[r];
    float fa[MAX_SAMPLES];
    float ft[MAX_SAMPLES];
    float fd[MAX_SAMPLES];
    t_excl = 1.0;
    for (uint i = 0u; i < n; i++) {
        float zi = fg_z.v[base + i];
        float next = i + 1u < n ? fg_z.v[base + i + 1u] : f;
        float dist = d_norm * (next - zi);
        float e = exp(-fg_raw.v[base + i].w * dist);
        float a = 1.0 - e;
        fa[i] = a;
        ft[i] = t_excl;
        fd[i] = dist;
        t_excl *= e + TINY_NUMBER;   // 1 − α + TINY (OFFICIAL_FACTOR, lib/sphere.glsl)
    }
    float lambda = t_excl;
    float d_lambda = dot(g, bsum);
    float suffix = 0.0;
    for (uint k = 0u; k < n; k++) {
        uint i = n - 1u - k;
        vec4 rs = fg_raw.v[base + i];
        float w = fa[i] * ft[i];
        float gc = dot(g, rs.xyz);
        float d_alpha = gc * ft[i] - (suffix + d_lambda * lambda) / (ONE_PLUS_TINY - fa[i]);
        suffix += gc * w;
        float d_sigma = d_alpha * fd[i] * exp(-rs.w * fd[i]);
        d_fg.v[base + i] = vec4(g * w, d_sigma);
    }
    if (BOUNDED) return;
    vec3 gb = g * lambda;
    suffix = 0.0;
    for (uint k = 0u; k < n; k++) {
        uint j = n - 1u - k;
        uint i = n - 1u - j;
        vec4 rs = bg_raw.v[base + i];
        float w = alpha_buf[j] * t_buf[j];
        float gc = dot(gb, rs.xyz);
        float d_alpha = gc * t_buf[j] - suffix / (ONE_PLUS_TINY - alpha_buf[j]);
        suffix += gc * w;
        float e = exp(-rs.w * dist_buf[j]);
        float d_sigma = e > 0.0 ? d_alpha * dist_buf[j] * e : 0.0;   // last interval: 1e10·0
        d_bg.v[base + i] = vec4(gb * w, d_sigma);
    }
}
