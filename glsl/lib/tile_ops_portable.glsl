// Tile operations of the fused MLP, portable implementation (plain FMA loops; runs on lavapipe).
// A tile is ACC_N consecutive output neurons of one sample, held by one invocation. The layer
// loop (glsl/mlp/mlp_fwd.comp) only calls tile_load_bias / tile_mac / tile_store, so a
// cooperative-matrix implementation can replace this file without touching it.
// Activations live in shared memory transposed: act[row * TILE + sample].
#ifndef LIB_TILE_OPS_PORTABLE_GLSL
#define LIB_TILE_OPS_PORTABLE_GLSL

#define ACC_N 4
#define Tile vec4

// Bias of outputs [o0, o0 + ACC_N) of layer `L` (rows past n_out read the last row; not stored).
Tile tile_load_bias(LayerDesc L, uint o0) {
    uint last = L.n_out - 1u;
    return vec4(params.v[L.b_off + min(o0, last)], params.v[L.b_off + min(o0 + 1u, last)],
                params.v[L.b_off + min(o0 + 2u, last)], params.v[L.b_off + min(o0 + 3u, last)]);
}

// acc += W[o0 .. o0+ACC_N)[col0 .. col0+n) · act[in_row .. in_row+n)[s]
void tile_mac(inout Tile acc, LayerDesc L, uint o0, uint col0, uint in_row, uint n, uint s) {
    uint last = L.n_out - 1u;
    uint w0 = L.w_off + min(o0, last) * L.n_in + col0;
    uint w1 = L.w_off + min(o0 + 1u, last) * L.n_in + col0;
    uint w2 = L.w_off + min(o0 + 2u, last) * L.n_in + col0;
    uint w3 = L.w_off + min(o0 + 3u, last) * L.n_in + col0;
    for (uint i = 0u; i < n; i++) {
        float a = act[(in_row + i) * TILE + s];
        acc = fma(vec4(params.v[w0 + i], params.v[w1 + i], params.v[w2 + i], params.v[w3 + i]), vec4(a), acc);
    }
}

// act[out_row + o][s] = relu?(acc) for the outputs that exist.
void tile_store(Tile acc, LayerDesc L, uint o0, uint out_row, uint s, bool relu) {
    if (relu) acc = max(acc, vec4(0.0));
    for (uint j = 0u; j < ACC_N; j++)
        if (o0 + j < L.n_out) act[(out_row + o0 + j) * TILE + s] = acc[j];
}

#endif
