// mlp_bwd_fg / mlp_bwd_bg: backward of the NeRF MLP for one sample per invocation, from the
// activation record written by mlp_fwd_train_* and the per-sample (∂rgb, ∂σ) of composite_bwd,
// to the pre-activation gradients of every layer (the gradient record) — the input of wgrad.
// Weights are read through the arena's four-output blocks: (Wᵀ dy)_i = Σ_ob W4[ob][i]·dy4[ob].
// Twin: src/reference/backward.rs (backward).
#version 460
#extension GL_GOOGLE_include_directive : require
#include "abi/render.glsl"

layout(local_size_x = 64) in;

layout(std430, binding = 0) readonly buffer Params_ { vec4 v[]; } params;
layout(std430, binding = 1) readonly buffer Nets_ { NetDesc v[]; } nets;
layout(std430, binding = 2) readonly buffer Acts_ { float v[]; } acts;
layout(std430, binding = 3) readonly buffer DRaw_ { vec4 v[]; } d_raw;
layout(std430, binding = 4) writeonly buffer Grads_ { float v[]; } grec;
layout(push_constant) uniform Push_ { TrainPush pc; };

#include "lib/train_record.glsl"

float dy[MAX_WIDTH + 4];
float dx[MAX_WIDTH + MAX_POS_EMBED + 4];

// dx[0 .. n_in) = Wᵀ dy for layer L (dy holds n_out entries, zero-padded to whole blocks).
void back_linear(LayerDesc L, uint n_in) {
    uint blocks = (L.n_out + 3u) / 4u;
    for (uint i = 0u; i < n_in; i++) {
        float acc = 0.0;
        for (uint ob = 0u; ob < blocks; ob++)
            acc += dot(params.v[L.w_off + ob * L.n_in + i], vec4(dy[4u * ob], dy[4u * ob + 1u], dy[4u * ob + 2u], dy[4u * ob + 3u]));
        dx[i] = acc;
    }
}

void clear_dy() {
    for (uint k = 0u; k < MAX_WIDTH + 4u; k++) dy[k] = 0.0;
}

void main() {
    uint s = gl_GlobalInvocationID.x;
    if (s >= pc.n_samples) return;
    NetDesc net = nets.v[pc.net];
    uint a = s * pc.rec_stride;
    uint gb = s * pc.grec_stride;
    vec4 d = d_raw.v[s];
    uint nb = net.n_base, w = net.width;

    // rgb = sigmoid(logits)
    clear_dy();
    for (uint k = 0u; k < 3u; k++) {
        float c = acts.v[a + rec_rgb(net) + k];
        dy[k] = d[k] * c * (1.0 - c);
        grec.v[gb + grec_logits(net) + k] = dy[k];
    }
    back_linear(net.layers[nb + 3u], w / 2u);                  // rgb2 → z0 (post-ReLU)
    clear_dy();
    for (uint k = 0u; k < w / 2u; k++) {
        dy[k] = acts.v[a + rec_z0(net) + k] > 0.0 ? dx[k] : 0.0;
        grec.v[gb + grec_z0(net) + k] = dy[k];
    }
    back_linear(net.layers[nb + 2u], 256u);                    // rgb0 → r (the view part needs none)
    clear_dy();
    for (uint k = 0u; k < 256u; k++) {
        dy[k] = dx[k];
        grec.v[gb + grec_r(net) + k] = dy[k];
    }
    back_linear(net.layers[nb + 1u], w);                       // remap → h
    float h_grad[MAX_WIDTH];
    for (uint k = 0u; k < w; k++) h_grad[k] = dx[k];
    float sp = acts.v[a + rec_sigma(net)];
    float ds = d.w * (sp > 0.0 ? 1.0 : (sp < 0.0 ? -1.0 : 0.0));   // d|s|/ds, 0 at 0 as torch
    grec.v[gb + grec_sigma(net)] = ds;
    LayerDesc Ls = net.layers[nb];
    for (uint k = 0u; k < w; k++) h_grad[k] += params.v[Ls.w_off + k].x * ds;

    // Base layers, last to first.
    for (uint li = nb; li-- > 0u;) {
        clear_dy();
        for (uint k = 0u; k < w; k++) {
            dy[k] = acts.v[a + rec_h(net, li) + k] > 0.0 ? h_grad[k] : 0.0;
            grec.v[gb + grec_pre(net, li) + k] = dy[k];
        }
        if (li == 0u) break;
        LayerDesc L = net.layers[li];
        back_linear(L, L.n_in);
        bool skip = ((net.skip_mask >> li) & 1u) != 0u;
        uint off = skip ? net.pos_embed_dim : 0u;                 // the encoded position needs no gradient
        for (uint k = 0u; k < w; k++) h_grad[k] = dx[off + k];
    }
}
