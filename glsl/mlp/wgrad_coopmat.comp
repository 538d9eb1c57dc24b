// wgrad_coopmat: wgrad on cooperative matrices (VK_KHR_cooperative_matrix, fp16 A/B, fp32
// accumulators). The same partial sums as glsl/mlp/wgrad.comp — workgroup (x, y, z) sums
// chunk chunk_first + z of the samples for one tile of the layer into `part`, in wgrad's
// chunk-major [n_out][n_in + 1] layout, so wgrad_reduce adds them up in order as before —
// computed as dW_tile = dYᵀ · X: A = the tile's pre-activation gradients (TM outputs × KS samples),
// B = its inputs (KS samples × TN columns; column n_in is the bias's constant 1).
// Each step stages KS samples of A and B in shared memory as fp16, then every subgroup
// multiplies its CM_M×CM_N sub-tiles. fp16 range: the gradients of a first-layer output can be
// 1e-7 and less (below fp16's normal range), so each output row o of A is scaled by a power of
// two (f16_row_scale of the row's largest |gradient| over the chunk, found by a first pass), and
// row o of the sums is divided by it again; both operands are clamped to the fp16 range
// (lib/fp16.glsl), so no Inf can appear. Twin: src/reference/wgrad.rs (accumulate), through
// wgrad (tests/train_gpu.rs compares the two kernels within the fp16 budget).
#version 460
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_cooperative_matrix : require
#extension GL_KHR_memory_scope_semantics : require
#extension GL_EXT_shader_explicit_arithmetic_types_float16 : require
#extension GL_EXT_shader_16bit_storage : require
#extension GL_KHR_shader_subgroup_basic : require
#include "abi/render.glsl"
#include "lib/fp16.glsl"

// Tile shape from vkGetPhysicalDeviceCooperativeMatrixPropertiesKHR, as the forward kernel.
#define SPEC_COOPMAT
#include "lib/spec.glsl"
// 128 invocations: the (TM/CM_M)·(TN/CM_N) sub-tiles are dealt to gl_NumSubgroups subgroups.
layout(local_size_x = 128) in;
const uint TM = WGRAD_COOPMAT_TM;    // outputs per workgroup
const uint TN = WGRAD_COOPMAT_TN;    // input columns per workgroup
const uint KS = 32u;    // samples per staging step (a multiple of CM_K)
const uint MAX_SUB = WGRAD_COOPMAT_MAX_SUB;   // sub-tiles one subgroup may hold (the host checks)

layout(std430, binding = 0) readonly buffer Nets_ { NetDesc v[]; } nets;
layout(std430, binding = 1) readonly buffer Acts_ { float v[]; } acts;
layout(std430, binding = 2) readonly buffer Grec_ { float v[]; } grec;
layout(std430, binding = 3) writeonly buffer Part_ { float v[]; } part;
layout(push_constant) uniform Push_ { WgradPush pc; };

#include "lib/train_record.glsl"

const uint A_PITCH = KS + 8u;   // fp16 rows, padded against bank conflicts
const uint B_PITCH = TN + 8u;
shared float16_t s_a[TM * A_PITCH];   // A[o][s]
shared float16_t s_b[KS * B_PITCH];   // B[s][i]
shared float s_c[TM * TN];            // the finished tile (fp32)
shared float s_rmax[128];             // per-thread partial row maxima
shared float s_rscale[TM];            // 2^e_o per output row

#define ACC coopmat<float, gl_ScopeSubgroup, CM_M, CM_N, gl_MatrixUseAccumulator>
#define MAT_A coopmat<float16_t, gl_ScopeSubgroup, CM_M, CM_K, gl_MatrixUseA>
#define MAT_B coopmat<float16_t, gl_ScopeSubgroup, CM_K, CM_N, gl_MatrixUseB>

void main() {
    NetDesc net = nets.v[pc.net];
    LayerDesc L = net.layers[pc.layer];
    uint cols = L.n_in + 1u;
    uint i0 = gl_WorkGroupID.x * TN, o0 = gl_WorkGroupID.y * TM;
    uint s0 = (pc.chunk_first + gl_WorkGroupID.z) * pc.chunk_samples;
    uint s1 = min(s0 + pc.chunk_samples, pc.n_samples);
    uint lid = gl_LocalInvocationID.x, nthreads = gl_WorkGroupSize.x;

    // Thread → (column, first sample row) of B and (output, first sample row) of A, fixed for
    // the whole loop, so each thread resolves its record offsets once.
    uint b_col = lid % TN, b_row0 = lid / TN, b_rows = nthreads / TN;
    uint i = i0 + b_col;
    uint xo = rec_input(net, pc.layer, i < L.n_in ? i : 0u);
    float keep = i < L.n_in ? 1.0 : 0.0, one = i == L.n_in ? 1.0 : 0.0;
    uint a_out = lid % TM, a_row0 = lid / TM, a_rows = nthreads / TM;
    uint o = o0 + a_out;
    uint go = grec_layer(net, pc.layer) + min(o, L.n_out - 1u);
    float o_keep = o < L.n_out ? 1.0 : 0.0;

    // Row scales: the largest |gradient| of each output over the chunk → 2^(13 − ⌊log2 max⌋).
    float m = 0.0;
    for (uint s = s0 + a_row0; s < s1; s += a_rows) m = max(m, abs(grec.v[s * pc.grec_stride + go]));
    s_rmax[lid] = m;
    barrier();
    if (lid < TM) {
        float mx = 0.0;
        for (uint r = 0u; r < a_rows; r++) mx = max(mx, s_rmax[r * TM + lid]);
        s_rscale[lid] = f16_row_scale(mx);
    }
    barrier();
    float row_scale = s_rscale[a_out] * o_keep;

    uint rbs = TM / CM_M, cbs = TN / CM_N, subs = rbs * cbs;
    ACC acc[MAX_SUB];
    for (uint j = 0u; j < MAX_SUB; j++) acc[j] = ACC(0.0);

    for (uint sb = s0; sb < s1; sb += KS) {
        for (uint r = b_row0; r < KS; r += b_rows) {
            uint s = sb + r;
            float x = s < s1 ? acts.v[s * pc.rec_stride + xo] * keep + one : 0.0;
            s_b[r * B_PITCH + b_col] = to_f16(x);
        }
        for (uint r = a_row0; r < KS; r += a_rows) {
            uint s = sb + r;
            float g = s < s1 ? grec.v[s * pc.grec_stride + go] * row_scale : 0.0;
            s_a[a_out * A_PITCH + r] = to_f16(g);
        }
        barrier();
        for (uint j = 0u; j < MAX_SUB; j++) {
            uint t = gl_SubgroupID + j * gl_NumSubgroups;
            if (t >= subs) break;
            uint rb = t % rbs, cb = t / rbs;
            for (uint kb = 0u; kb < KS / CM_K; kb++) {
                MAT_A a;
                coopMatLoad(a, s_a, rb * CM_M * A_PITCH + kb * CM_K, A_PITCH,
                            gl_CooperativeMatrixLayoutRowMajor);
                MAT_B b;
                coopMatLoad(b, s_b, kb * CM_K * B_PITCH + cb * CM_N, B_PITCH,
                            gl_CooperativeMatrixLayoutRowMajor);
                acc[j] = coopMatMulAdd(a, b, acc[j]);
            }
        }
        barrier();
    }
    for (uint j = 0u; j < MAX_SUB; j++) {
        uint t = gl_SubgroupID + j * gl_NumSubgroups;
        if (t >= subs) break;
        uint rb = t % rbs, cb = t / rbs;
        coopMatStore(acc[j], s_c, rb * CM_M * TN + cb * CM_N, TN, gl_CooperativeMatrixLayoutRowMajor);
    }
    barrier();
    uint base = gl_WorkGroupID.z * L.n_out * cols;
    for (uint e = lid; e < TM * TN; e += nthreads) {
        uint oo = o0 + e / TN, ii = i0 + e % TN;
        if (oo < L.n_out && ii < cols) part.v[base + oo * cols + ii] = s_c[e] / s_rscale[e / TN];
    }
}
