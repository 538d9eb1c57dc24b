// mlp_fwd_coopmat_fg / _bg: the fused NeRF MLP forward on cooperative matrices
// (VK_KHR_cooperative_matrix, fp16 A/B, fp32 accumulators). Same network, inputs and outputs as
// glsl/mlp/mlp_fwd.comp (twin: src/reference/mlp_fwd.rs); chosen at run time where the device lists
// an fp16×fp16→fp32 subgroup shape (src/nerf/renderer.rs, `--mlp`).
// One workgroup carries TILE_M samples through every layer; activations
// stay in shared memory as fp16 (row pitch = padded width + 8 against bank conflicts); each
// subgroup computes CM_M×CM_N output tiles of a layer: accumulator ← replicated bias, then
// Σ over CM_K-wide input blocks of A (activations, shared) × B (Wᵀ block, fp16 weights,
// column-major load of row-major W), then ReLU, a clamp to the fp16 range (no Inf can reach
// the next layer) and an fp16 store into the next layer's buffer.
// Weights: fp16 arena, W [n_out_pad][pitch] row-major, pitch = the padded input segments in
// order (e.g. skip: [pos | h]); biases: fp32, each replicated over CM_M rows ([CM_M][n_out_pad])
// so a row-major load with that pitch gives every row the bias (src/nerf/coopmat.rs packs it).
// Net descriptors: NetDesc with w_off in fp16 elements, b_off in fp32 elements, n_in = pitch,
// n_out = padded outputs.
#version 460
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_cooperative_matrix : require
#extension GL_KHR_memory_scope_semantics : require
#extension GL_EXT_shader_explicit_arithmetic_types_float16 : require
#extension GL_EXT_shader_16bit_storage : require
#extension GL_KHR_shader_subgroup_basic : require
#include "abi/render.glsl"
#include "lib/fp16.glsl"
#include "lib/sphere.glsl"
#include "lib/encode.glsl"

// Tile shape from vkGetPhysicalDeviceCooperativeMatrixPropertiesKHR (16x16x16 on NVIDIA/AMD).
#define SPEC_COOPMAT
#include "lib/spec.glsl"
// 128 invocations: 4 subgroups on NVIDIA (32), 2 on AMD (64); tiles are dealt to
// gl_NumSubgroups subgroups, so any subgroup size that divides 128 works.
layout(local_size_x = 128) in;
// Samples per workgroup (a multiple of CM_M): 32, or 16 where shared memory is 32 KiB
// (src/nerf/coopmat.rs, tile_samples).
layout(constant_id = 5) const uint TILE_M = 32;

layout(std430, binding = 0) readonly buffer Rays_ { RayIn v[]; } rays;
layout(std430, binding = 1) readonly buffer Z_ { float v[]; } z;
layout(std430, binding = 2) readonly buffer W16_ { float16_t v[]; } w16;
layout(std430, binding = 3) readonly buffer Nets_ { NetDesc v[]; } nets;
layout(std430, binding = 4) writeonly buffer Raw_ { vec4 v[]; } raw;
layout(std430, binding = 5) readonly buffer Bias_ { float v[]; } bias;
// The samples to evaluate where pc.compacted (glsl/sample/cull.comp): count, then ids.
layout(std430, binding = 6) readonly buffer Live_ { uint v[]; } live;
layout(push_constant) uniform Push_ { MlpFwdPush pc; };

// Shared activations (fp16), one row per sample.
const uint POS_PITCH = 96u + 8u;          // ≥ MAX_POS_EMBED padded to CM_K
const uint DIR_PITCH = 32u + 8u;          // ≥ MAX_DIR_EMBED padded to CM_K
const uint H_PITCH = uint(MAX_WIDTH) + 8u;
shared float16_t s_pos[TILE_M * POS_PITCH];
shared float16_t s_dir[TILE_M * DIR_PITCH];
shared float16_t s_h0[TILE_M * H_PITCH];
shared float16_t s_h1[TILE_M * H_PITCH];
shared float s_head[TILE_M * 16u];         // σ and rgb logits (fp32), CM_N ≤ 16 columns used
// Per sample of the tile, computed once: its id, raw MLP position and unit view direction.
shared uint s_sid[TILE_M];
shared vec4 s_point[TILE_M];
shared vec4 s_vdir[TILE_M];

uint pad_k(uint n) { return (n + CM_K - 1u) / CM_K * CM_K; }

#define ACC coopmat<float, gl_ScopeSubgroup, CM_M, CM_N, gl_MatrixUseAccumulator>
#define ACC16 coopmat<float16_t, gl_ScopeSubgroup, CM_M, CM_N, gl_MatrixUseAccumulator>
#define MAT_A coopmat<float16_t, gl_ScopeSubgroup, CM_M, CM_K, gl_MatrixUseA>
#define MAT_B coopmat<float16_t, gl_ScopeSubgroup, CM_K, CM_N, gl_MatrixUseB>

// Buffers by id: 0 pos, 1 dir, 2 h0, 3 h1.
// acc += A(rows rb, input block kb of buffer `buf`) × Wᵀ(input columns col0 + kb·CM_K).
#define MAC_SEGMENT(SH, PITCH, n_seg, col0)                                                    \
    for (uint kb = 0u; kb < (n_seg) / CM_K; kb++) {                                          \
        MAT_A a;                                                                              \
        coopMatLoad(a, SH, rb * CM_M * PITCH + kb * CM_K, PITCH,                              \
                    gl_CooperativeMatrixLayoutRowMajor);                                     \
        MAT_B b;                                                                              \
        coopMatLoad(b, w16.v, L.w_off + cb * CM_N * L.n_in + (col0) + kb * CM_K, L.n_in,      \
                    gl_CooperativeMatrixLayoutColumnMajor);                                  \
        acc = coopMatMulAdd(a, b, acc);                                                       \
    }

ACC load_bias(LayerDesc L, uint cb) {
    ACC acc;
    coopMatLoad(acc, bias.v, L.b_off + cb * CM_N, L.n_out, gl_CooperativeMatrixLayoutRowMajor);
    return acc;
}

ACC finish(ACC acc, bool relu) {
    for (int i = 0; i < acc.length(); i++)
        acc[i] = relu ? clamp(acc[i], 0.0, F16_MAX) : clamp(acc[i], -F16_MAX, F16_MAX);
    return acc;
}

void store_h(ACC acc, uint out_buf, uint rb, uint cb) {
    ACC16 h = ACC16(acc);
    if (out_buf == 2u)
        coopMatStore(h, s_h0, rb * CM_M * H_PITCH + cb * CM_N, H_PITCH, gl_CooperativeMatrixLayoutRowMajor);
    else
        coopMatStore(h, s_h1, rb * CM_M * H_PITCH + cb * CM_N, H_PITCH, gl_CooperativeMatrixLayoutRowMajor);
}

// One dense layer: input segments [pos (if with_pos)] [buffer in_buf of width n_h]
// [dir (if with_dir)], output into out_buf. Every subgroup takes tiles t ≡ its id.
void dense(LayerDesc L, NetDesc net, bool with_pos, uint in_buf, uint n_h, bool with_dir,
           uint out_buf, bool relu) {
    uint rbs = TILE_M / CM_M, cbs = L.n_out / CM_N;
    uint p_pad = with_pos ? pad_k(net.pos_embed_dim) : 0u;
    for (uint t = gl_SubgroupID; t < rbs * cbs; t += gl_NumSubgroups) {
        uint rb = t % rbs, cb = t / rbs;
        ACC acc = load_bias(L, cb);
        if (with_pos) { MAC_SEGMENT(s_pos, POS_PITCH, p_pad, 0u) }
        if (in_buf == 2u) { MAC_SEGMENT(s_h0, H_PITCH, n_h, p_pad) }
        else { MAC_SEGMENT(s_h1, H_PITCH, n_h, p_pad) }
        if (with_dir) { MAC_SEGMENT(s_dir, DIR_PITCH, pad_k(net.dir_embed_dim), p_pad + n_h) }
        store_h(finish(acc, relu), out_buf, rb, cb);
    }
    barrier();
}

// A head with ≤ CM_N outputs (σ: 1, rgb: 3) from buffer in_buf, logits into s_head column 0…
void head(LayerDesc L, uint in_buf, uint n_h) {
    uint rbs = TILE_M / CM_M;
    for (uint t = gl_SubgroupID; t < rbs; t += gl_NumSubgroups) {
        uint rb = t, cb = 0u;
        ACC acc = load_bias(L, cb);
        uint p_pad = 0u;
        if (in_buf == 2u) { MAC_SEGMENT(s_h0, H_PITCH, n_h, p_pad) }
        else { MAC_SEGMENT(s_h1, H_PITCH, n_h, p_pad) }
        coopMatStore(acc, s_head, rb * CM_M * 16u, 16u, gl_CooperativeMatrixLayoutRowMajor);
    }
    barrier();
}

void main() {
    uint wg = gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x;   // 2-D grid
    uint first = wg * TILE_M;
    // Slot j of the tile is sample_id(j) for j < n; past the end of a compacted list there is
    // nothing to do (uniform: the whole workgroup).
    bool compacted = pc.compacted != 0u;
    uint n = compacted ? live.v[0] : pc.n_samples;
    if (first >= n) return;
#define SAMPLE_ID(j) (compacted ? live.v[LIVE_IDS + min(j, n - 1u)] : min(j, n - 1u))
    NetDesc net = nets.v[pc.net];
    uint nthreads = gl_WorkGroupSize.x;
    uint p_pad = pad_k(net.pos_embed_dim), d_pad = pad_k(net.dir_embed_dim);

    // The tile's samples: id, point, view direction (samples past the end redo the last one).
    for (uint s = gl_LocalInvocationID.x; s < TILE_M; s += nthreads) {
        uint sid = SAMPLE_ID(first + s);
        uint ray = sid / pc.samples_per_ray;
        vec3 o = rays.v[ray].origin_near.xyz;
        vec3 d = rays.v[ray].dir.xyz;
#ifdef VOLUME_BG
        vec4 pos = ROBUST ? depth2pts_outside_robust(o, d, z.v[sid]) : depth2pts_outside(o, d, z.v[sid]);
#else
        vec4 pos = vec4(o + z.v[sid] * d, 0.0);
#endif
        if (pc.direct != 0u) pos = rays.v[ray].origin_near;   // the raw position
        s_sid[s] = sid;
        s_point[s] = pos;
        s_vdir[s] = vec4(d / length(d), 0.0);
    }
    barrier();
    // Their encodings (fp32 → fp16, all within [-1, 1] up to the raw point); padding columns
    // are zero.
    for (uint e = gl_LocalInvocationID.x; e < TILE_M * (p_pad + d_pad); e += nthreads) {
        uint s = e / (p_pad + d_pad), c = e % (p_pad + d_pad);
        if (c < p_pad) {
            float v = c < net.pos_embed_dim ? embed_entry(s_point[s][c % net.pos_dim], c / net.pos_dim) : 0.0;
            s_pos[s * POS_PITCH + c] = to_f16(v);
        } else {
            uint cd = c - p_pad;
            float v = cd < net.dir_embed_dim ? embed_entry(s_vdir[s][cd % 3u], cd / 3u) : 0.0;
            s_dir[s * DIR_PITCH + cd] = float16_t(v);
        }
    }
    barrier();

    // Base layers, ping-ponging between h0 (2) and h1 (3).
    uint cur = 2u, nxt = 3u;
    dense(net.layers[0], net, true, cur, 0u, false, cur, true);
    for (uint l = 1u; l < net.n_base; l++) {
        bool skip = ((net.skip_mask >> l) & 1u) != 0u;
        dense(net.layers[l], net, skip, cur, net.width, false, nxt, true);
        uint t = cur; cur = nxt; nxt = t;
    }
    // σ head, remap (linear), view branch (remap ‖ dir), rgb head.
    head(net.layers[net.n_base], cur, net.width);
    float sigma_raw[1];   // TILE_M ≤ 128 invocations: one sample each at most
    for (uint s = gl_LocalInvocationID.x, k = 0u; s < TILE_M; s += nthreads, k++)
        sigma_raw[k] = s_head[s * 16u];
    barrier();
    bool colour = pc.colour != 0u;   // uniform: σ alone for a level read only for its weights
    if (colour) {
        dense(net.layers[net.n_base + 1u], net, false, cur, net.width, false, nxt, false);
        dense(net.layers[net.n_base + 2u], net, false, nxt, uint(MAX_WIDTH), true, cur, true);
        head(net.layers[net.n_base + 3u], cur, net.width / 2u);
    }
    for (uint s = gl_LocalInvocationID.x, k = 0u; s < TILE_M; s += nthreads, k++) {
        if (first + s < n) {
            uint sid = s_sid[s];
            vec3 lg = vec3(s_head[s * 16u], s_head[s * 16u + 1u], s_head[s * 16u + 2u]);
            vec3 rgb = colour ? 1.0 / (1.0 + exp(-lg)) : vec3(0.0);
            raw.v[sid] = vec4(rgb, abs(sigma_raw[k]));
        }
    }
}
