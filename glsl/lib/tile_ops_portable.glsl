// Tile operations of the fused MLP, portable implementation (plain FMA loops; runs on lavapipe).
// A tile is 4·ACC_V consecutive output neurons × SPT samples, held by one invocation. Weights
// are packed in blocks of four outputs ([⌈n_out/4⌉][n_in] vec4, see src/nerf/params.rs), so each
// uniform vec4 load feeds 4·SPT FMAs and each activation read feeds 4·ACC_V FMAs. Every
// invocation walks the same outputs: weight addresses are uniform across the subgroup
// (broadcast loads), activations are per-invocation (`act`).
// The layer loop in glsl/mlp/mlp_fwd.comp only calls tile_load_bias / tile_mac / tile_store, so
// a cooperative-matrix implementation can replace this file without touching it.
#ifndef LIB_TILE_OPS_PORTABLE_GLSL
#define LIB_TILE_OPS_PORTABLE_GLSL

const uint TILE_ACC = SPT * ACC_V;
#ifndef TILE_KU
#define TILE_KU 1u   // kernels that do not specialise the chunk
#endif

// acc[s][k] = bias of the four outputs of block ob·ACC_V + k.
void tile_load_bias(inout vec4 acc[TILE_ACC], LayerDesc L, uint ob) {
    uint blocks = (L.n_out + 3u) / 4u;
    for (uint k = 0u; k < ACC_V; k++) {
        vec4 b = params.v[L.b_off + min(ob * ACC_V + k, blocks - 1u)];
        for (uint s = 0u; s < SPT; s++) acc[s * ACC_V + k] = b;
    }
}

// One input's multiply-adds: acc[s][k] += W4[k](i) · act[s][in_row + i], with w[k] the address
// of the tile's k-th weight block at its first input.
void tile_step(inout vec4 acc[TILE_ACC], uint w[ACC_V], uint i, uint in_row) {
    vec4 wv[ACC_V];
    for (uint k = 0u; k < ACC_V; k++) wv[k] = params.v[w[k] + i];
    for (uint s = 0u; s < SPT; s++) {
        vec4 a = vec4(act[s * ROWS + in_row + i]);
        for (uint k = 0u; k < ACC_V; k++) acc[s * ACC_V + k] = fma(wv[k], a, acc[s * ACC_V + k]);
    }
}

// acc[s][k] += W[block ob·ACC_V + k][col0 + i] · act[s][in_row + i], i < n.
// The inputs go in chunks of TILE_KU (specialisation constant KU of the including kernel, default
// 1), each chunk one unrolled straight-line block: llvmpipe keeps every value carried around a
// loop in memory and writes it back through the execution mask (load, blend, store) on every
// iteration, so accumulating a whole chunk in SSA values makes that one masked write per chunk
// instead of per input. It pays where the accumulators also fit in registers (a small tile,
// e.g. 4 samples x 8 outputs at KU 8 on Mesa 26); Mesa 25's bounds-checked scalar weight loads
// favour the large tile at KU 1 (docs/PERFORMANCE.md).
void tile_mac(inout vec4 acc[TILE_ACC], LayerDesc L, uint ob, uint col0, uint in_row, uint n) {
    uint blocks = (L.n_out + 3u) / 4u;
    uint w[ACC_V];
    for (uint k = 0u; k < ACC_V; k++) w[k] = L.w_off + min(ob * ACC_V + k, blocks - 1u) * L.n_in + col0;
    uint i = 0u;
    for (; i + TILE_KU <= n; i += TILE_KU)
        for (uint u = 0u; u < TILE_KU; u++) tile_step(acc, w, i + u, in_row);
    for (; i < n; i++) tile_step(acc, w, i, in_row);   // the last n mod KU inputs
}

// act[s][out_row + o] = relu?(acc) for the outputs o of the tile that exist.
void tile_store(vec4 acc[TILE_ACC], LayerDesc L, uint ob, uint out_row, bool relu) {
    for (uint s = 0u; s < SPT; s++)
        for (uint k = 0u; k < ACC_V; k++) {
            vec4 a = relu ? max(acc[s * ACC_V + k], vec4(0.0)) : acc[s * ACC_V + k];
            uint o0 = 4u * (ob * ACC_V + k);
            for (uint j = 0u; j < 4u; j++)
                if (o0 + j < L.n_out) act[s * ROWS + out_row + o0 + j] = a[j];
        }
}

// Backward (transposed) tiles: the tile's outputs are 4·ACC_V consecutive *inputs* of layer L,
// reduced over its outputs: acc[s][k][c] += Σ_o W[o][i]·act[s][dy_row + o] with
// i = 4·(ib·ACC_V + k) + c. The arena's four-output blocks make that one uniform vec4 load and
// one dot product per (block, input): W4[ob][i]·dy4[s][ob]. `dy` must be zero-padded to whole
// blocks. Inputs past n_in read the last one and are not stored.
void tile_mac_t(inout vec4 acc[TILE_ACC], LayerDesc L, uint ib, uint dy_row, uint n_in) {
    uint blocks = (L.n_out + 3u) / 4u;
    uint col[4 * ACC_V];
    for (uint k = 0u; k < 4u * ACC_V; k++) col[k] = L.w_off + min(4u * ib * ACC_V + k, n_in - 1u);
    for (uint ob = 0u; ob < blocks; ob++) {
        vec4 dy[SPT];
        for (uint s = 0u; s < SPT; s++) {
            uint r = s * ROWS + dy_row + 4u * ob;
            dy[s] = vec4(act[r], act[r + 1u], act[r + 2u], act[r + 3u]);
        }
        for (uint k = 0u; k < ACC_V; k++)
            for (uint c = 0u; c < 4u; c++) {
                vec4 w = params.v[col[4u * k + c] + ob * L.n_in];
                for (uint s = 0u; s < SPT; s++) acc[s * ACC_V + k][c] += dot(w, dy[s]);
            }
    }
}

void tile_zero(out vec4 acc[TILE_ACC]) {
    for (uint k = 0u; k < TILE_ACC; k++) acc[k] = vec4(0.0);
}

// act[s][out_row + o] = acc for the tile's outputs o < n.
void tile_store_n(vec4 acc[TILE_ACC], uint ob, uint out_row, uint n) {
    for (uint s = 0u; s < SPT; s++)
        for (uint k = 0u; k < ACC_V; k++) {
            uint o0 = 4u * (ob * ACC_V + k);
            for (uint j = 0u; j < 4u; j++)
                if (o0 + j < n) act[s * ROWS + out_row + o0 + j] = acc[s * ACC_V + k][j];
        }
}

#endif
