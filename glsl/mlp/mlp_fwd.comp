// mlp_fwd_fg / mlp_fwd_bg: the fused NeRF MLP forward. Each invocation carries SPT samples
// through the whole network — point → encoding → base layers (skip concat) → |σ| head,
// remap → view branch → sigmoid rgb — with every activation in its own private array, one
// dispatch for the whole network.
// Twin: src/reference/mlp_fwd.rs (encoding and MLP; bg points from bg_points.rs).
// In:  rays [n_rays] RayIn; z [n_samples] (fg: ray parameter t; bg: 1/r); params: the arena
//      in vec4 blocks (src/nerf/params.rs); nets [n_nets] NetDesc (offsets in vec4 units).
// Out: raw [n_samples] vec4(rgb, sigma).
#version 460
#extension GL_GOOGLE_include_directive : require
#include "abi/render.glsl"
#include "lib/sphere.glsl"
#include "lib/encode.glsl"

#define WG 64
layout(local_size_x = WG) in;
// Samples per invocation (each weight load feeds 4·SPT FMAs) and vec4 output blocks per tile
// (each activation read feeds 4·ACC_V FMAs).
layout(constant_id = 0) const uint SPT = 2;
layout(constant_id = 1) const uint ACC_V = 1;
// Inputs per unrolled chunk of the multiply-add loop (lib/tile_ops_portable.glsl, tile_mac).
layout(constant_id = 2) const uint KU = 1;
#define TILE_KU KU
// Numeric mode: false = official arithmetic, true = robust (see docs/USAGE.md, "Numeric modes").
#include "lib/spec.glsl"

layout(std430, binding = 0) readonly buffer Rays_ { RayIn v[]; } rays;
layout(std430, binding = 1) readonly buffer Z_ { float v[]; } z;
layout(std430, binding = 2) readonly buffer Params_ { vec4 v[]; } params;
layout(std430, binding = 3) readonly buffer Nets_ { NetDesc v[]; } nets;
layout(std430, binding = 4) writeonly buffer Raw_ { vec4 v[]; } raw;
layout(push_constant) uniform Push_ { MlpFwdPush pc; };
#ifdef TRAIN
// Per-sample activation records for the backward pass (glsl/lib/train_record.glsl).
layout(std430, binding = 5) writeonly buffer Acts_ { float v[]; } acts;
#endif
// The samples to evaluate where pc.compacted (glsl/sample/cull.comp): count, then ids.
layout(std430, binding = 6) readonly buffer Live_ { uint v[]; } live;

// Per-sample rows: encoded position, encoded view direction, two ping-pong hidden buffers.
#define POS_ROW 0u
#define DIR_ROW uint(MAX_POS_EMBED)
#define H0_ROW uint(MAX_POS_EMBED + MAX_DIR_EMBED)
#define H1_ROW uint(MAX_POS_EMBED + MAX_DIR_EMBED + MAX_WIDTH)
#define ROWS uint(MAX_POS_EMBED + MAX_DIR_EMBED + 2 * MAX_WIDTH)
float act[SPT * ROWS];
// The sample of each of this invocation's slots.
uint sids[SPT];

#include "lib/tile_ops_portable.glsl"
#include "lib/mlp_input.glsl"
#ifdef TRAIN
#include "lib/train_record.glsl"
// Copies rows [row, row + n) of every sample of this invocation into its record at `off`.
void store_rows(uint first, uint row, uint n, uint off, uint stride) {
    for (uint s = 0u; s < SPT; s++) {
        uint sid = sids[s];   // lanes past the end rewrite the last sample's record, unchanged
        for (uint k = 0u; k < n; k++) acts.v[sid * stride + off + k] = act[s * ROWS + row + k];
    }
}
#endif

// One dense layer over the concatenation of two input segments, output into `out_row`.
void dense(LayerDesc L, uint in0_row, uint n0, uint in1_row, uint n1, uint out_row, bool relu) {
    uint tiles = (L.n_out + 4u * ACC_V - 1u) / (4u * ACC_V);
    for (uint ob = 0u; ob < tiles; ob++) {
        vec4 acc[TILE_ACC];
        tile_load_bias(acc, L, ob);
        tile_mac(acc, L, ob, 0u, in0_row, n0);
        if (n1 > 0u) tile_mac(acc, L, ob, n0, in1_row, n1);
        tile_store(acc, L, ob, out_row, relu);
    }
}

void main() {
    uint wg = gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x;   // 2-D grid: x ≤ 65535
    uint first = wg * WG * SPT + gl_LocalInvocationID.x;
    // No early return: every lane stays active so that uniform weight loads stay scalar
    // broadcasts (llvmpipe needs invocation 0 active); lanes past the end redo the last sample.
    NetDesc net = nets.v[pc.net];
    // Slot j of this invocation's samples is sample_id(j) for j < n; workgroups past the end
    // of a compacted list have nothing to do.
    uint n = pc.n_samples;
    bool compacted = pc.compacted != 0u;
    if (compacted) {
        n = live.v[0];
        if (wg * WG * SPT >= n) return;   // uniform: the whole workgroup
    }
#define SAMPLE_ID(j) (compacted ? live.v[LIVE_IDS + min(j, n - 1u)] : min(j, n - 1u))

    // Points, view directions and their encodings.
    for (uint s = 0u; s < SPT; s++) {
        uint sid = SAMPLE_ID(first + s * WG);   // lanes past the end redo the last sample
        sids[s] = sid;
        vec4 pos;
        vec3 vdir;
        mlp_input(sid, pc.samples_per_ray, pc.direct != 0u, pos, vdir);
        for (uint e = 0u; e < net.pos_embed_dim; e++)
            act[s * ROWS + POS_ROW + e] = embed_entry(pos[e % net.pos_dim], e / net.pos_dim);
        for (uint e = 0u; e < net.dir_embed_dim; e++)
            act[s * ROWS + DIR_ROW + e] = embed_entry(vdir[e % 3u], e / 3u);
    }

#ifdef TRAIN
    uint stride = rec_size(net);
    store_rows(first, POS_ROW, net.pos_embed_dim, rec_pos(net), stride);
    store_rows(first, DIR_ROW, net.dir_embed_dim, rec_dir(net), stride);
#endif
    // Base layers, ping-ponging between H0 and H1.
    uint cur = H0_ROW, nxt = H1_ROW;
    dense(net.layers[0], POS_ROW, net.pos_embed_dim, 0u, 0u, cur, true);
#ifdef TRAIN
    store_rows(first, cur, net.width, rec_h(net, 0u), stride);
#endif
    for (uint l = 1u; l < net.n_base; l++) {
        bool skip = ((net.skip_mask >> l) & 1u) != 0u;
        if (skip) dense(net.layers[l], POS_ROW, net.pos_embed_dim, cur, net.width, nxt, true);
        else dense(net.layers[l], cur, net.width, 0u, 0u, nxt, true);
        uint t = cur; cur = nxt; nxt = t;
#ifdef TRAIN
        store_rows(first, cur, net.width, rec_h(net, l), stride);
#endif
    }
    // σ = |sigma_layer(h)|, remap (256, linear), view branch, rgb head; the colour branch only
    // where asked for (a level read only for its weights needs σ alone).
    vec4 sig[TILE_ACC];
    LayerDesc Ls = net.layers[net.n_base];
    tile_load_bias(sig, Ls, 0u);
    tile_mac(sig, Ls, 0u, 0u, cur, net.width);
    // (The trainer always asks for colour: its records need every layer.)
    vec4 lg[TILE_ACC];
    tile_zero(lg);
    bool colour = pc.colour != 0u;
    if (colour) {
    dense(net.layers[net.n_base + 1u], cur, net.width, 0u, 0u, nxt, false);
#ifdef TRAIN
    store_rows(first, nxt, 256u, rec_r(net), stride);
#endif
    dense(net.layers[net.n_base + 2u], nxt, 256u, DIR_ROW, net.dir_embed_dim, cur, true);
#ifdef TRAIN
    store_rows(first, cur, net.width / 2u, rec_z0(net), stride);
#endif
    LayerDesc Lr = net.layers[net.n_base + 3u];
    tile_load_bias(lg, Lr, 0u);
    tile_mac(lg, Lr, 0u, 0u, cur, net.width / 2u);
    }
    for (uint s = 0u; s < SPT; s++) {
        uint sid = sids[s];
        vec3 rgb = colour ? 1.0 / (1.0 + exp(-lg[s * ACC_V].xyz)) : vec3(0.0);
        if (first + s * WG < n) {
            raw.v[sid] = vec4(rgb, abs(sig[s * ACC_V].x));
#ifdef TRAIN
            acts.v[sid * stride + rec_sigma(net)] = sig[s * ACC_V].x;
            acts.v[sid * stride + rec_rgb(net)] = rgb.x;
            acts.v[sid * stride + rec_rgb(net) + 1u] = rgb.y;
            acts.v[sid * stride + rec_rgb(net) + 2u] = rgb.z;
#endif
        }
    }
}
