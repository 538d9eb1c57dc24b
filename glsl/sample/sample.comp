// sample_fg / sample_bg: where the samples of one level go along each ray.
// Twin: src/reference/sample.rs (+ sphere.rs for the far bound).
//   level 0, fg: far = intersect_sphere(o, d); z[i] = near + i·(far − near)/(N−1)
//   level 0, bg: z[i] = torch.linspace(0, 1, N)[i]              (1/r, ascending)
//   level >0   : z = sort(z_prev ∪ sample_pdf(mid(z_prev), w_prev[1:-1], n_new))
//   per-ray importance counts (SamplePush.adaptive > 0): w = ceil(adaptive·c), c the volume's
//                share of the ray's colour at the previous level (its RayOut: fg Σ w_fg, bg
//                bg_lambda·Σ w_bg); w ≥ n_new: all of them; w = 0: none; else the largest
//                power of two s with w·s ≤ n_new, and the samples at u = linspace(0, 1,
//                n_new)[o + j·s], o = (s − 1)/2, j = 0, 1, … while o + j·s < n_new (a subset of
//                the exact render's samples, between w and 2w of them); the other slots repeat
//                z_prev[0] (empty intervals, left out by cull_*).
// In:  rays [n_rays] RayIn; z_prev, w_prev [n_rays][n_prev] (level > 0; bg weights in the
//      official flipped order, paired with ascending bins as the official code does).
// Out: z_out [n_rays][n_prev + n_new]; far [n_rays] (fg, level 0).
#version 460
#extension GL_GOOGLE_include_directive : require
#include "abi/render.glsl"
#include "lib/sphere.glsl"
#include "lib/sample_pdf.glsl"

layout(local_size_x = 64) in;
// Numeric mode: false = official arithmetic, true = robust (see docs/USAGE.md, "Numeric modes").
#include "lib/spec.glsl"
// Background importance pdf: -1 as the numeric mode says (official: mirrored, robust: correct),
// 0 mirrored (the official quirk), 1 correctly ordered — to measure the quirk on its own.
layout(constant_id = 11) const int BG_PDF = -1;

layout(std430, binding = 0) readonly buffer Rays_ { RayIn v[]; } rays;
layout(std430, binding = 1) readonly buffer ZPrev_ { float v[]; } z_prev;
layout(std430, binding = 2) readonly buffer WPrev_ { float v[]; } w_prev;
layout(std430, binding = 3) writeonly buffer ZOut_ { float v[]; } z_out;
layout(std430, binding = 4) buffer Far_ { float v[]; } far;
// The previous level's per-ray results (per-ray importance counts only).
layout(std430, binding = 5) readonly buffer PrevOut_ { RayOut v[]; } prev_out;
layout(push_constant) uniform Push_ { SamplePush pc; };

float cdf_buf[MAX_SAMPLES];
float new_z[MAX_SAMPLES];

// The official perturb_samples: each sample uniformly inside [mid_{i−1}, mid_i] (the first and
// last intervals end at the first and last sample).
void perturb_samples(uint r) {
    uint n = pc.n_new;
    float prev_mid = new_z[0];
    for (uint i = 0u; i < n; i++) {
        float upper = i + 1u < n ? 0.5 * (new_z[i] + new_z[i + 1u]) : new_z[i];
        float lower = prev_mid;
        prev_mid = upper;
        new_z[i] = lower + (upper - lower) * uniform01(pc.seed, pc.ray_base + r, i);
    }
}

void main() {
    uint r = gl_GlobalInvocationID.x;
    if (r >= pc.n_rays) return;
    uint n_out = pc.n_prev + pc.n_new;
    uint out_base = r * n_out;
    if (pc.level == 0u) {
#ifdef VOLUME_BG
        for (uint i = 0u; i < pc.n_new; i++) new_z[i] = torch_linspace01(i, pc.n_new);
        if (pc.perturb != 0u) perturb_samples(r);
        for (uint i = 0u; i < pc.n_new; i++) z_out.v[out_base + i] = new_z[i];
#else
        vec3 o = rays.v[r].origin_near.xyz;
        vec3 d = rays.v[r].dir.xyz;
        float near = rays.v[r].origin_near.w;
        float f = ROBUST ? intersect_sphere_robust(o, d) : intersect_sphere(o, d);
        far.v[r] = f;
        // Robust: an empty foreground when far < near (camera on the sphere looking out).
        precise float step = (ROBUST ? max(f - near, 0.0) : f - near) / float(pc.n_new - 1u);
        for (uint i = 0u; i < pc.n_new; i++) {
            precise float t = float(i) * step;
            precise float z = near + t;
            new_z[i] = z;
        }
        if (pc.perturb != 0u) perturb_samples(r);
        for (uint i = 0u; i < pc.n_new; i++) z_out.v[out_base + i] = new_z[i];
#endif
        return;
    }

    // Importance sampling from the previous level: M = n_prev − 2 weights, M + 1 bins.
    uint in_base = r * pc.n_prev;
    uint m = pc.n_prev - 2u;
    // The background weights are stored in the official flipped order (index 0 = 1/r = 1). The
    // official code pairs them with ascending bins anyway (mirrored pdf); robust mode un-flips.
#ifdef VOLUME_BG
    bool unflip = BG_PDF < 0 ? ROBUST : BG_PDF == 1;
#else
    bool unflip = false;
#endif
    float total = 0.0;
    for (uint k = 0u; k < m; k++) total += w_prev.v[in_base + (unflip ? m - k : k + 1u)] + TINY_NUMBER;
    cdf_buf[0] = 0.0;
    float acc = 0.0;
    for (uint k = 0u; k < m; k++) {
        acc += (w_prev.v[in_base + (unflip ? m - k : k + 1u)] + TINY_NUMBER) / total;
        cdf_buf[k + 1u] = ROBUST ? min(acc, 1.0) : acc;
    }
    // Per-ray importance counts: n_draw of the n_new slots drawn — every stride-th of the exact
    // render's u, from offset (stride − 1)/2 — the rest repeat z_prev[0].
    uint n_draw = pc.n_new;
    uint stride = 1u;
    uint offset = 0u;
    if (pc.adaptive > 0.0) {
        RayOut po = prev_out.v[r];
#ifdef VOLUME_BG
        float c = po.rgb_lambda.w * po.far_sums.z;
#else
        float c = po.far_sums.y;
#endif
        float want = c < 0.0 ? 0.0 : ceil(pc.adaptive * c);   // NaN stays NaN
        if (want < float(pc.n_new)) {   // NaN → all of them
            uint w = uint(want);
            if (w == 0u) {
                n_draw = 0u;
            } else {
                while (w * stride * 2u <= pc.n_new) stride *= 2u;
                offset = (stride - 1u) / 2u;
                n_draw = (pc.n_new - offset + stride - 1u) / stride;
            }
        }
    }
    // Deterministic u = linspace(0, 1, n); training draws u ~ U[0, 1) and sorts it (sample_pdf is
    // elementwise in u, and the result is sorted below anyway).
    float u_buf[MAX_SAMPLES];
    for (uint j = 0u; j < n_draw; j++) u_buf[j] = pc.perturb != 0u ? uniform01(pc.seed, pc.ray_base + r, 4096u + j) : torch_linspace01(offset + j * stride, pc.n_new);
    if (pc.perturb != 0u) {
        for (uint j = 1u; j < n_draw; j++) {
            float v = u_buf[j];
            uint i = j;
            while (i > 0u && u_buf[i - 1u] > v) { u_buf[i] = u_buf[i - 1u]; i--; }
            u_buf[i] = v;
        }
    }
    uint gap = pc.n_new - n_draw;   // slots left unused (0 without per-ray counts)
    uint above = 0u;
    for (uint j = 0u; j < n_draw; j++) {
        float u = u_buf[j];
        // above = #{k < M : u ≥ cdf[k]}; u ascends and cdf is non-decreasing.
        while (above < m && u >= cdf_buf[above]) above++;
        uint below = above == 0u ? 0u : above - 1u;
        float denom = cdf_buf[above] - cdf_buf[below];
        if (denom < TINY_NUMBER) denom = 1.0;
        float t = (u - cdf_buf[below]) / denom;
        float bin_lo = 0.5 * (z_prev.v[in_base + below] + z_prev.v[in_base + below + 1u]);
        float bin_hi = 0.5 * (z_prev.v[in_base + above] + z_prev.v[in_base + above + 1u]);
        new_z[gap + j] = bin_lo + t * (bin_hi - bin_lo + TINY_NUMBER);
    }
    // The samples ascend up to ±1e-6 (the bin-width quirk): insertion sort is linear here.
    for (uint j = gap + 1u; j < pc.n_new; j++) {
        float v = new_z[j];
        uint i = j;
        while (i > gap && new_z[i - 1u] > v) { new_z[i] = new_z[i - 1u]; i--; }
        new_z[i] = v;
    }
    // The unused slots in front, as copies of z_prev[0] (the merge puts z_prev[0] first, then
    // its copies: only the last of them has an interval); the drawn samples after them.
    for (uint j = 0u; j < gap; j++) new_z[j] = z_prev.v[in_base];
    // Merge with the (sorted) previous samples.
    uint a = 0u, b = 0u;
    for (uint i = 0u; i < n_out; i++) {
        bool take_prev = b >= pc.n_new || (a < pc.n_prev && z_prev.v[in_base + a] <= new_z[b]);
        if (take_prev) { z_out.v[out_base + i] = z_prev.v[in_base + a]; a++; }
        else { z_out.v[out_base + i] = new_z[b]; b++; }
    }
}
