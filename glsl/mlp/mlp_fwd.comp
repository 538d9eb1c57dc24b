// mlp_fwd_fg / mlp_fwd_bg: the fused NeRF MLP forward for a tile of TILE samples per workgroup:
// point → encoding → base layers (skip concat) → |σ| head, remap → view branch → sigmoid rgb,
// all activations kept in shared memory, one dispatch for the whole network.
// Twin: src/reference/mlp.rs (+ encode.rs; points from sphere.rs for bg).
// In:  rays [n_rays] RayIn; z [n_samples] (fg: ray parameter t; bg: 1/r); params (arena);
//      nets [n_nets] NetDesc.
// Out: raw [n_samples] vec4(rgb, sigma).
#version 460
#extension GL_GOOGLE_include_directive : require
#include "abi/render.glsl"
#include "lib/sphere.glsl"
#include "lib/encode.glsl"

#define WG 64
layout(local_size_x = WG) in;
// Samples per workgroup; WG / TILE invocations share the outputs of each sample.
layout(constant_id = 0) const uint TILE = 8;

layout(std430, binding = 0) readonly buffer Rays_ { RayIn v[]; } rays;
layout(std430, binding = 1) readonly buffer Z_ { float v[]; } z;
layout(std430, binding = 2) readonly buffer Params_ { float v[]; } params;
layout(std430, binding = 3) readonly buffer Nets_ { NetDesc v[]; } nets;
layout(std430, binding = 4) writeonly buffer Raw_ { vec4 v[]; } raw;
layout(push_constant) uniform Push_ { MlpPush pc; };

// Shared rows: [0, MAX_POS_EMBED) encoded position, then the encoded view direction, then two
// ping-pong hidden buffers of MAX_WIDTH rows.
#define POS_ROW 0u
#define DIR_ROW uint(MAX_POS_EMBED)
#define H0_ROW uint(MAX_POS_EMBED + MAX_DIR_EMBED)
#define H1_ROW uint(MAX_POS_EMBED + MAX_DIR_EMBED + MAX_WIDTH)
#define ROWS (MAX_POS_EMBED + MAX_DIR_EMBED + 2 * MAX_WIDTH)
shared float act[ROWS * TILE];
shared float sigma_s[TILE];

#include "lib/tile_ops_portable.glsl"

// One dense layer over the concatenation of two input segments, output into `out_row`.
void dense(LayerDesc L, uint in0_row, uint n0, uint in1_row, uint n1, uint out_row, bool relu, uint s, uint g, uint n_groups) {
    for (uint o0 = g * ACC_N; o0 < L.n_out; o0 += n_groups * ACC_N) {
        Tile acc = tile_load_bias(L, o0);
        tile_mac(acc, L, o0, 0u, in0_row, n0, s);
        if (n1 > 0u) tile_mac(acc, L, o0, n0, in1_row, n1, s);
        tile_store(acc, L, o0, out_row, s, relu);
    }
    barrier();
}

void main() {
    uint n_groups = WG / TILE;
    uint lid = gl_LocalInvocationID.x;
    uint s = lid % TILE;          // sample within the tile
    uint g = lid / TILE;          // output group
    uint wg = gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x;   // 2-D grid: x ≤ 65535
    uint sample_id = wg * TILE + s;
    bool live = sample_id < pc.n_samples;
    uint sid = live ? sample_id : pc.n_samples - 1u;   // dead lanes recompute the last sample
    NetDesc net = nets.v[pc.net];

    // Point and view direction of this sample, then its encodings (entries split over groups).
    uint ray = sid / pc.samples_per_ray;
    vec3 o = rays.v[ray].origin_near.xyz;
    vec3 d = rays.v[ray].dir.xyz;
    float zs = z.v[sid];
#ifdef VOLUME_BG
    vec4 pos = depth2pts_outside(o, d, zs);
#else
    vec4 pos = vec4(o + zs * d, 0.0);
#endif
    vec3 vdir = d / length(d);
    for (uint e = g; e < net.pos_embed_dim; e += n_groups) {
        uint comp = e % net.pos_dim;
        act[(POS_ROW + e) * TILE + s] = embed_entry(pos[comp], e / net.pos_dim);
    }
    for (uint e = g; e < net.dir_embed_dim; e += n_groups) {
        act[(DIR_ROW + e) * TILE + s] = embed_entry(vdir[e % 3u], e / 3u);
    }
    barrier();

    // Base layers, ping-ponging between H0 and H1.
    uint cur = H0_ROW, nxt = H1_ROW;
    dense(net.layers[0], POS_ROW, net.pos_embed_dim, 0u, 0u, cur, true, s, g, n_groups);
    for (uint l = 1u; l < net.n_base; l++) {
        bool skip = ((net.skip_mask >> l) & 1u) != 0u;
        if (skip) dense(net.layers[l], POS_ROW, net.pos_embed_dim, cur, net.width, nxt, true, s, g, n_groups);
        else dense(net.layers[l], cur, net.width, 0u, 0u, nxt, true, s, g, n_groups);
        uint t = cur; cur = nxt; nxt = t;
    }
    // σ = |sigma_layer(h)|, remap (256, linear), view branch, rgb head.
    LayerDesc Ls = net.layers[net.n_base];
    if (g == 0u) {
        Tile acc = tile_load_bias(Ls, 0u);
        tile_mac(acc, Ls, 0u, 0u, cur, net.width, s);
        sigma_s[s] = abs(acc.x);
    }
    dense(net.layers[net.n_base + 1u], cur, net.width, 0u, 0u, nxt, false, s, g, n_groups);
    dense(net.layers[net.n_base + 2u], nxt, 256u, DIR_ROW, net.dir_embed_dim, cur, true, s, g, n_groups);
    if (g == 0u) {
        LayerDesc Lr = net.layers[net.n_base + 3u];
        Tile acc = tile_load_bias(Lr, 0u);
        tile_mac(acc, Lr, 0u, 0u, cur, net.width / 2u, s);
        vec3 rgb = 1.0 / (1.0 + exp(-acc.xyz));
        if (live) raw.v[sample_id] = vec4(rgb, sigma_s[s]);
    }
}
