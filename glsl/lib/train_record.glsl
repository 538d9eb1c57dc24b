// Per-sample training records of one net (float offsets), derived from its NetDesc only.
// Twin: rec_size / grec_size in src/nerf/train_step/workspace.rs (the same formulas;
// tests/train_gpu.rs checks GPU results).
//   activations: [pos_embed P | dir_embed D | h_0 .. h_{nb-1} (W each, post-ReLU) | r (256) |
//                 z0 (W/2, post-ReLU rgb0) | sigma pre-activation (1) | rgb (3)]
//   gradients:   [dpre_0 .. dpre_{nb-1} (W each) | dsigma_pre (1) | dr (256) | dz0 (W/2) | dlogits (3)]
#ifndef LIB_TRAIN_RECORD_GLSL
#define LIB_TRAIN_RECORD_GLSL

uint rec_pos(NetDesc n) { return 0u; }
uint rec_dir(NetDesc n) { return n.pos_embed_dim; }
uint rec_h(NetDesc n, uint l) { return n.pos_embed_dim + n.dir_embed_dim + l * n.width; }
uint rec_r(NetDesc n) { return rec_h(n, n.n_base); }
uint rec_z0(NetDesc n) { return rec_r(n) + 256u; }
uint rec_sigma(NetDesc n) { return rec_z0(n) + n.width / 2u; }
uint rec_rgb(NetDesc n) { return rec_sigma(n) + 1u; }
uint rec_size(NetDesc n) { return rec_rgb(n) + 3u; }

uint grec_pre(NetDesc n, uint l) { return l * n.width; }
uint grec_sigma(NetDesc n) { return n.n_base * n.width; }
uint grec_r(NetDesc n) { return grec_sigma(n) + 1u; }
uint grec_z0(NetDesc n) { return grec_r(n) + 256u; }
uint grec_logits(NetDesc n) { return grec_z0(n) + n.width / 2u; }
uint grec_size(NetDesc n) { return grec_logits(n) + 3u; }

// Gradient-record offset of layer `li` (NetDesc order: base…, sigma, remap, rgb0, rgb2).
uint grec_layer(NetDesc n, uint li) {
    if (li < n.n_base) return grec_pre(n, li);
    if (li == n.n_base) return grec_sigma(n);
    if (li == n.n_base + 1u) return grec_r(n);
    if (li == n.n_base + 2u) return grec_z0(n);
    return grec_logits(n);
}

// Activation-record offset of input column `i` of layer `li`.
uint rec_input(NetDesc n, uint li, uint i) {
    if (li == 0u) return rec_pos(n) + i;
    if (li < n.n_base) {
        bool skip = ((n.skip_mask >> li) & 1u) != 0u;
        if (skip && i < n.pos_embed_dim) return rec_pos(n) + i;
        return rec_h(n, li - 1u) + (skip ? i - n.pos_embed_dim : i);
    }
    if (li <= n.n_base + 1u) return rec_h(n, n.n_base - 1u) + i;     // sigma, remap
    if (li == n.n_base + 2u) return i < 256u ? rec_r(n) + i : rec_dir(n) + (i - 256u);
    return rec_z0(n) + i;                                            // rgb2
}

#endif
