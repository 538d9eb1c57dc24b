// composite_fwd: volume compositing of both volumes, joined by Eq. 4 (official NerfNet.forward).
// Twin: src/reference/composite_fwd.rs.
//   fg: dist_i = |d|·(z_{i+1} − z_i), last = |d|·(far − z_{N−1}); α = 1 − exp(−σ·dist);
//       T = cumprod(1 − α + TINY); w_i = α_i·T_{i−1}; bg_lambda = T_{N−1}
//   bg: flipped to near→far; dist in 1/r units, last = HUGE_NUMBER; same transmittance rule;
//       bg_rgb = bg_lambda·Σ w·rgb, bg_depth = bg_lambda·Σ w·(1/r)
//   bounded scene: bg_rgb = bg_lambda·BG_RGB (a constant), bg_depth = 0
// In:  rays, far [n_rays]; fg_z, bg_z [n_rays][N]; fg_raw, bg_raw [n_rays·N] vec4(rgb, σ).
// Out: out [n_rays] RayOut; fg_w [n_rays][N]; bg_w [n_rays][N] (official flipped order).
#version 460
#extension GL_GOOGLE_include_directive : require
#include "abi/render.glsl"
#include "lib/sphere.glsl"

layout(local_size_x = 64) in;
// Numeric mode: false = official arithmetic, true = robust: optical depths σ·δ with no Inf·0 and
// no negative intervals, α = 1 − exp(−τ) without cancellation, transmittance exp(−Σ τ) with no
// TINY_NUMBER fudge (weights sum to ≤ 1), the last bg interval as its limit (α = 1 where σ > 0).
#define SPEC_BOUNDED
#include "lib/spec.glsl"

layout(std430, binding = 0) readonly buffer Rays_ { RayIn v[]; } rays;
layout(std430, binding = 1) readonly buffer Far_ { float v[]; } far;
layout(std430, binding = 2) readonly buffer FgZ_ { float v[]; } fg_z;
layout(std430, binding = 3) readonly buffer BgZ_ { float v[]; } bg_z;
layout(std430, binding = 4) readonly buffer FgRaw_ { vec4 v[]; } fg_raw;
layout(std430, binding = 5) readonly buffer BgRaw_ { vec4 v[]; } bg_raw;
layout(std430, binding = 6) writeonly buffer Out_ { RayOut v[]; } result;
layout(std430, binding = 7) writeonly buffer FgW_ { float v[]; } fg_w;
layout(std430, binding = 8) writeonly buffer BgW_ { float v[]; } bg_w;
layout(push_constant) uniform Push_ { CompositeFwdPush pc; };

void main() {
    uint r = gl_GlobalInvocationID.x;
    if (r >= pc.n_rays) return;
    uint n = pc.n_samples;
    uint base = r * n;
    float d_norm = length(rays.v[r].dir.xyz);
    float f = far.v[r];

    // Foreground.
    float t_excl = 1.0;
    float tau_sum = 0.0;
    float fg_wsum = 0.0;
    vec3 fg_rgb = vec3(0.0);
    float fg_depth = 0.0;
    for (uint i = 0u; i < n; i++) {
        float zi = fg_z.v[base + i];
        float next = i + 1u < n ? fg_z.v[base + i + 1u] : f;
        float dist = d_norm * (next - zi);
        vec4 rs = fg_raw.v[base + i];
        float alpha, w;
        if (ROBUST) {
            float tau = optical_depth(rs.w, dist);
            alpha = alpha_from_tau(tau);
            w = alpha * exp(-tau_sum);
            tau_sum += tau;
        } else {
            float e = exp(-rs.w * dist);
            alpha = 1.0 - e;
            w = alpha * t_excl;
            t_excl *= e + TINY_NUMBER;   // 1 − α + TINY (see OFFICIAL_FACTOR in lib/sphere.glsl)
        }
        if (pc.write_weights != 0u) fg_w.v[base + i] = w;
        fg_wsum += w;
        fg_rgb += w * rs.xyz;
        fg_depth += w * zi;
    }
    float bg_lambda = ROBUST ? exp(-tau_sum) : t_excl;

    // Background, near → far (descending 1/r); skipped when no output needs it.
    t_excl = 1.0;
    tau_sum = 0.0;
    vec3 bg_rgb = vec3(0.0);
    float bg_depth = 0.0;
    float bg_wsum = 0.0;
    for (uint j = 0u; j < n && pc.skip_bg == 0u && !BOUNDED; j++) {
        uint i = n - 1u - j;
        float zi = bg_z.v[base + i];
        vec4 rs = bg_raw.v[base + i];
        float alpha, w;
        if (ROBUST) {
            bool last = j + 1u == n;
            float tau = last ? 0.0 : optical_depth(rs.w, zi - bg_z.v[base + i - 1u]);
            alpha = last ? (rs.w > 0.0 ? 1.0 : 0.0) : alpha_from_tau(tau);
            w = alpha * exp(-tau_sum);
            tau_sum += tau;
        } else {
            float dist = j + 1u < n ? zi - bg_z.v[base + i - 1u] : HUGE_NUMBER;
            float e = exp(-rs.w * dist);
            alpha = 1.0 - e;
            w = alpha * t_excl;
            t_excl *= e + TINY_NUMBER;   // 1 − α + TINY (see OFFICIAL_FACTOR in lib/sphere.glsl)
        }
        if (pc.write_weights != 0u) bg_w.v[base + j] = w;
        bg_wsum += w;
        bg_rgb += w * rs.xyz;
        bg_depth += w * zi;
    }
    if (BOUNDED) bg_rgb = vec3(BG_R, BG_G, BG_B);
    bg_rgb *= bg_lambda;
    bg_depth *= bg_lambda;

    RayOut o;
    o.rgb_lambda = vec4(fg_rgb + bg_rgb, bg_lambda);
    o.fg_rgb_depth = vec4(fg_rgb, fg_depth);
    o.bg_rgb_depth = vec4(bg_rgb, bg_depth);
    o.far_sums = vec4(f, fg_wsum, bg_wsum, 0.0);
    result.v[r] = o;
}
