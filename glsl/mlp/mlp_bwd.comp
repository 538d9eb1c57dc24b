// mlp_bwd: backward of the NeRF MLP, from the activation record written by mlp_fwd_train_*
// and the per-sample (∂rgb, ∂σ) of composite_bwd, to the pre-activation gradients of every
// layer (the gradient record) — the input of wgrad. Like the forward kernel, each invocation
// carries SPT samples through the whole network with its rows in a private array, and the
// products Wᵀ·dy go through the tile interface (tile_mac_t: one uniform weight vec4 and one dot
// per block of four outputs, feeding SPT samples).
// Twin: src/reference/mlp_bwd.rs (sample_grads).
#version 460
#extension GL_GOOGLE_include_directive : require
#include "abi/render.glsl"

#define WG 64
layout(local_size_x = WG) in;
layout(constant_id = 0) const uint SPT = 4;     // samples per invocation
layout(constant_id = 1) const uint ACC_V = 4;   // vec4 blocks of inputs per tile

layout(std430, binding = 0) readonly buffer Params_ { vec4 v[]; } params;
layout(std430, binding = 1) readonly buffer Nets_ { NetDesc v[]; } nets;
layout(std430, binding = 2) readonly buffer Acts_ { float v[]; } acts;
layout(std430, binding = 3) readonly buffer DRaw_ { vec4 v[]; } d_raw;
layout(std430, binding = 4) writeonly buffer Grads_ { float v[]; } grec;
// The samples to carry back where pc.compacted: the training forward's list (count, then ids).
layout(std430, binding = 5) readonly buffer Live_ { uint v[]; } live;
layout(push_constant) uniform Push_ { MlpBwdPush pc; };

// Per-sample rows: dy (the gradient entering a layer's outputs, zero-padded to whole blocks)
// and dx (its inputs' gradient; the widest input is a skip layer's or rgb0's).
#define DY_ROW 0u
#define DY_SIZE uint(MAX_WIDTH + 4)
#define DX_ROW DY_SIZE
#define DX_SIZE uint(MAX_WIDTH + MAX_POS_EMBED + 16)
#define ROWS (DY_SIZE + DX_SIZE)
float act[SPT * ROWS];

#include "lib/tile_ops_portable.glsl"
#include "lib/train_record.glsl"

uint sample_count() { return pc.compacted != 0u ? live.v[0] : pc.n_samples; }
uint sample_id(uint first, uint s) {
    uint j = min(first + s * WG, sample_count() - 1u);
    return pc.compacted != 0u ? live.v[LIVE_IDS + j] : j;
}
bool sample_valid(uint first, uint s) { return first + s * WG < sample_count(); }

// act[dx_row + i] = (Wᵀ dy)_i for the first n inputs of layer L.
void back_dense(LayerDesc L, uint n) {
    uint tiles = (n + 4u * ACC_V - 1u) / (4u * ACC_V);
    for (uint ib = 0u; ib < tiles; ib++) {
        vec4 acc[TILE_ACC];
        tile_zero(acc);
        tile_mac_t(acc, L, ib, DY_ROW, n);
        tile_store_n(acc, ib, DX_ROW, n);
    }
}

// dy = (record > 0 ? act[src + k] : 0) for k < n (ReLU backward; relu = false: identity), zero
// padding to the next block, and the result written to the gradient record at `grec_off`.
void set_dy(uint first, uint src, uint n, bool relu, uint rec_off, uint grec_off, NetDesc net) {
    uint stride = rec_size(net), gstride = grec_size(net);
    for (uint s = 0u; s < SPT; s++) {
        uint sid = sample_id(first, s);
        bool valid = sample_valid(first, s);
        for (uint k = 0u; k < n; k++) {
            float g = act[s * ROWS + src + k];
            if (relu && !(acts.v[sid * stride + rec_off + k] > 0.0)) g = 0.0;
            act[s * ROWS + DY_ROW + k] = g;
            if (valid) grec.v[sid * gstride + grec_off + k] = g;
        }
        for (uint k = n; k < 4u * ((n + 3u) / 4u); k++) act[s * ROWS + DY_ROW + k] = 0.0;
    }
}

void main() {
    uint wg = gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x;
    uint first = wg * WG * SPT + gl_LocalInvocationID.x;
    // No early return: uniform weight loads need every lane active; lanes past the end redo
    // the last sample and write nothing. (An empty list returns for the whole dispatch.)
    if (sample_count() == 0u) return;
    NetDesc net = nets.v[pc.net];
    uint nb = net.n_base, w = net.width;
    uint stride = rec_size(net), gstride = grec_size(net);

    // rgb = sigmoid(logits): dlogits = drgb · c (1 − c), staged in dx so set_dy can copy it.
    for (uint s = 0u; s < SPT; s++) {
        uint sid = sample_id(first, s);
        vec4 d = d_raw.v[sid];
        for (uint k = 0u; k < 3u; k++) {
            float c = acts.v[sid * stride + rec_rgb(net) + k];
            act[s * ROWS + DX_ROW + k] = d[k] * c * (1.0 - c);
        }
    }
    set_dy(first, DX_ROW, 3u, false, 0u, grec_logits(net), net);
    back_dense(net.layers[nb + 3u], w / 2u);                     // rgb2 → z0 (post-ReLU)
    set_dy(first, DX_ROW, w / 2u, true, rec_z0(net), grec_z0(net), net);
    back_dense(net.layers[nb + 2u], 256u);                       // rgb0 → r (the view part needs none)
    set_dy(first, DX_ROW, 256u, false, 0u, grec_r(net), net);
    back_dense(net.layers[nb + 1u], w);                          // remap → h
    // σ = |s|: ds = dσ · sign(s) (0 at 0, as torch), and h's gradient gets W_σᵀ ds.
    LayerDesc Ls = net.layers[nb];
    for (uint s = 0u; s < SPT; s++) {
        uint sid = sample_id(first, s);
        float sp = acts.v[sid * stride + rec_sigma(net)];
        float ds = d_raw.v[sid].w * (sp > 0.0 ? 1.0 : (sp < 0.0 ? -1.0 : 0.0));
        if (sample_valid(first, s)) grec.v[sid * gstride + grec_sigma(net)] = ds;
        for (uint k = 0u; k < w; k++) act[s * ROWS + DX_ROW + k] += params.v[Ls.w_off + k].x * ds;
    }
    // Base layers, last to first; hg = the row holding h_li's gradient.
    uint hg = DX_ROW;
    for (uint li = nb; li-- > 0u;) {
        set_dy(first, hg, w, true, rec_h(net, li), grec_pre(net, li), net);
        if (li == 0u) break;
        LayerDesc L = net.layers[li];
        back_dense(L, L.n_in);
        bool skip = ((net.skip_mask >> li) & 1u) != 0u;
        hg = DX_ROW + (skip ? net.pos_embed_dim : 0u);          // the encoded position needs no gradient
    }
}
