// mlp_bwd_coopmat: glsl/mlp/mlp_bwd.comp on cooperative matrices (fp16 A/B, fp32
// accumulators): the same gradient record from the same activation record and (∂rgb, ∂σ).
// One workgroup carries TILE_M samples through the whole backward network. Per layer, the
// entering gradient dy (TILE_M × n_out) sits in shared memory as fp16 and dx = dy · W comes from
// CM_M×CM_N tiles of A = dy, B = the layer's rows of the fp16 weight arena (row-major, the
// forward kernel's arena, refreshed from the fp32 one by pack_f16), stored as fp32 in shared.
// fp16 range: each sample's dy row is scaled by a power of two that maps its largest |value|
// to [2^13, 2^14) and dx inherits the scale, which is divided out (exactly) before the ReLU
// mask, the gradient record and the next layer's rescale; both operands are clamped to
// ±65504. The σ head (one output) is a rank-1 fp32 update of dx.
// Twin: src/reference/mlp_bwd_coopmat.rs (its tile walk) and src/reference/mlp_bwd.rs, through
// mlp_bwd (tests/train_gpu.rs compares).
#version 460
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_cooperative_matrix : require
#extension GL_KHR_memory_scope_semantics : require
#extension GL_EXT_shader_explicit_arithmetic_types_float16 : require
#extension GL_EXT_shader_16bit_storage : require
#extension GL_KHR_shader_subgroup_basic : require
#include "abi/render.glsl"
#include "lib/fp16.glsl"

#define SPEC_COOPMAT
#include "lib/spec.glsl"
layout(local_size_x = 128) in;
const uint TILE_M = BWD_COOPMAT_TILE_M;   // samples per workgroup (shared memory: < 32 KiB)

layout(std430, binding = 0) readonly buffer W16_ { float16_t v[]; } w16;
layout(std430, binding = 1) readonly buffer Nets_ { NetDesc v[]; } nets;   // fp16-arena offsets
layout(std430, binding = 2) readonly buffer Acts_ { float v[]; } acts;
layout(std430, binding = 3) readonly buffer DRaw_ { vec4 v[]; } d_raw;
layout(std430, binding = 4) writeonly buffer Grads_ { float v[]; } grec;
layout(push_constant) uniform Push_ { MlpBwdPush pc; };

#include "lib/train_record.glsl"

const uint DY_PITCH = uint(MAX_WIDTH) + 8u;   // fp16 dy rows (≤ 256 outputs, padded)
const uint DX_PITCH = uint(MAX_WIDTH) + 4u;   // fp32 dx rows (≤ 256 inputs needed)
shared float16_t s_dy[TILE_M * DY_PITCH];
shared float s_dx[TILE_M * DX_PITCH];
shared float s_scale[TILE_M];                 // the power of two in s_dx's rows
shared float s_red[128];
shared float s_ds[TILE_M];

#define ACC coopmat<float, gl_ScopeSubgroup, CM_M, CM_N, gl_MatrixUseAccumulator>
#define MAT_A coopmat<float16_t, gl_ScopeSubgroup, CM_M, CM_K, gl_MatrixUseA>
#define MAT_B coopmat<float16_t, gl_ScopeSubgroup, CM_K, CM_N, gl_MatrixUseB>

uint first_sample() { return (gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x) * TILE_M; }

// dy ← s_dx (scale divided out), masked by record > 0 where relu, written to the gradient record
// at grec_off (k < n) and as the next product's A operand (fp16, rescaled, zero up to k_pad).
void set_dy(NetDesc net, uint n, bool relu, uint rec_off, uint grec_off, uint k_pad) {
    uint tps = gl_WorkGroupSize.x / TILE_M;
    uint lid = gl_LocalInvocationID.x, s = lid / tps, j = lid % tps;
    uint first = first_sample();
    uint sid = min(first + s, pc.n_samples - 1u);
    bool valid = first + s < pc.n_samples;
    uint stride = rec_size(net), gstride = grec_size(net);
    float sc = s_scale[s], m = 0.0;
    for (uint k = j; k < n; k += tps) {
        float g = s_dx[s * DX_PITCH + k] / sc;
        if (relu && !(acts.v[sid * stride + rec_off + k] > 0.0)) g = 0.0;
        if (valid) grec.v[sid * gstride + grec_off + k] = g;
        s_dx[s * DX_PITCH + k] = g;
        m = max(m, abs(g));
    }
    s_red[lid] = m;
    barrier();
    if (j == 0u) {
        float mx = 0.0;
        for (uint r = 0u; r < tps; r++) mx = max(mx, s_red[s * tps + r]);
        s_scale[s] = f16_row_scale(mx);
    }
    barrier();
    float ns = s_scale[s];
    for (uint k = j; k < k_pad; k += tps) {
        float g = k < n ? s_dx[s * DX_PITCH + k] * ns : 0.0;
        s_dy[s * DY_PITCH + k] = to_f16(g);
    }
    barrier();
}

// s_dx[s][c] = Σ_o dy[s][o] · W[o][col0 + c] for c < n_cols (scaled as dy's rows).
void back(LayerDesc L, uint col0, uint n_cols) {
    uint rbs = TILE_M / CM_M, cbs = n_cols / CM_N;
    for (uint t = gl_SubgroupID; t < rbs * cbs; t += gl_NumSubgroups) {
        uint rb = t % rbs, cb = t / rbs;
        ACC acc = ACC(0.0);
        for (uint kb = 0u; kb < L.n_out / CM_K; kb++) {
            MAT_A a;
            coopMatLoad(a, s_dy, rb * CM_M * DY_PITCH + kb * CM_K, DY_PITCH,
                        gl_CooperativeMatrixLayoutRowMajor);
            MAT_B b;
            coopMatLoad(b, w16.v, L.w_off + kb * CM_K * L.n_in + col0 + cb * CM_N, L.n_in,
                        gl_CooperativeMatrixLayoutRowMajor);
            acc = coopMatMulAdd(a, b, acc);
        }
        coopMatStore(acc, s_dx, rb * CM_M * DX_PITCH + cb * CM_N, DX_PITCH,
                     gl_CooperativeMatrixLayoutRowMajor);
    }
    barrier();
}

void main() {
    NetDesc net = nets.v[pc.net];
    uint nb = net.n_base, w = net.width;
    uint first = first_sample();
    uint stride = rec_size(net), gstride = grec_size(net);
    uint lid = gl_LocalInvocationID.x, nthreads = gl_WorkGroupSize.x;

    // rgb = sigmoid(logits): dlogits = drgb · c (1 − c), staged in s_dx (scale 1).
    for (uint e = lid; e < TILE_M * 3u; e += nthreads) {
        uint s = e / 3u, k = e % 3u;
        uint sid = min(first + s, pc.n_samples - 1u);
        float c = acts.v[sid * stride + rec_rgb(net) + k];
        s_dx[s * DX_PITCH + k] = d_raw.v[sid][k] * c * (1.0 - c);
        if (k == 0u) s_scale[s] = 1.0;
    }
    barrier();
    LayerDesc L2 = net.layers[nb + 3u], L1 = net.layers[nb + 2u], Lr = net.layers[nb + 1u];
    set_dy(net, 3u, false, 0u, grec_logits(net), L2.n_out);
    back(L2, 0u, w / 2u);                                         // rgb2 → z0 (post-ReLU)
    set_dy(net, w / 2u, true, rec_z0(net), grec_z0(net), L1.n_out);
    back(L1, 0u, 256u);                                           // rgb0 → r (the view part needs none)
    set_dy(net, 256u, false, 0u, grec_r(net), Lr.n_out);
    back(Lr, 0u, w);                                              // remap → h
    // σ = |s|: ds = dσ · sign(s) (0 at 0, as torch); h's gradient gets W_σᵀ ds (rank 1, fp32
    // sums of fp16 weights), in s_dx's scale.
    LayerDesc Ls = net.layers[nb];
    for (uint s = lid; s < TILE_M; s += nthreads) {
        uint sid = min(first + s, pc.n_samples - 1u);
        float sp = acts.v[sid * stride + rec_sigma(net)];
        float ds = d_raw.v[sid].w * (sp > 0.0 ? 1.0 : (sp < 0.0 ? -1.0 : 0.0));
        if (first + s < pc.n_samples) grec.v[sid * gstride + grec_sigma(net)] = ds;
        s_ds[s] = ds;
    }
    barrier();
    for (uint e = lid; e < TILE_M * w; e += nthreads) {
        uint s = e / w, k = e % w;
        s_dx[s * DX_PITCH + k] += float(w16.v[Ls.w_off + k]) * s_ds[s] * s_scale[s];
    }
    barrier();
    // Base layers, last to first; a skip layer's h columns follow the padded position block.
    for (uint li = nb; li-- > 0u;) {
        LayerDesc L = net.layers[li];
        set_dy(net, w, true, rec_h(net, li), grec_pre(net, li), L.n_out);
        if (li == 0u) break;
        bool skip = ((net.skip_mask >> li) & 1u) != 0u;
        uint p_pad = (net.pos_embed_dim + CM_K - 1u) / CM_K * CM_K;
        back(L, skip ? p_pad : 0u, w);
    }
}
