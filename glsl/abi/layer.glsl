// Shader/host interface of the layered MLP for CPU drivers (glsl/mlp/mlp_layer.comp,
// mlp_encode.comp, mlp_fwd_head.comp). Twin: src/abi/layer.rs (generated; tests/abi_layout.rs checks
// the member offsets against the SPIR-V). std430, no vec3.
#ifndef ABI_LAYER_GLSL
#define ABI_LAYER_GLSL

// One dense layer of mlp_fwd_layer over a slice of samples.
struct MlpFwdLayerPush {
    uint w_off;          // the layer's weights in the arena (vec4 units), [⌈n_out/4⌉][n_in]
    uint b_off;          // its bias blocks
    uint n_in;           // the layer's inputs (the arena's row length)
    uint n_out;          // its outputs
    uint in0_row;        // first row of the first input segment
    uint in1_row;        // first row of the second (N1 > 0)
    uint out_row;        // first output row (4·BLOCKS rows per grid row y are written)
    uint rows;           // rows of a workgroup's tile: x[(group · rows + row) · WG + lane]
    uint first;          // the slice's first sample (compacted: its index in the live list)
    uint compacted;      // 1: workgroups at or past live[0] − first have nothing to do
    uint pad0;
    uint pad1;
};

// mlp_fwd_encode_* over a slice of samples (one per invocation; the grid's y is the slice's
// tile of 64 samples).
struct MlpFwdEncodePush {
    uint n_samples;      // samples of the dispatch (compacted: read from live[0] instead)
    uint samples_per_ray;
    uint net;            // index into nets[]
    uint first;          // the slice's first sample (compacted: its index in the live list)
    uint rows;           // rows of a tile (as MlpFwdLayerPush)
    uint compacted;      // 1: the samples are live[LIVE_IDS ..][0 .. live[0])
    uint dir_row;        // first row of the encoded view direction (the position's is row 0)
    uint pad0;
};

// mlp_fwd_head over a slice of samples (as mlp_fwd_encode_*).
struct MlpFwdHeadPush {
    uint n_samples;      // samples of the dispatch (compacted: read from live[0] instead)
    uint first;          // the slice's first sample (compacted: its index in the live list)
    uint rows;           // rows of a tile
    uint compacted;      // 1: the samples are live[LIVE_IDS ..][0 .. live[0])
    uint colour;         // 1: rgb from the rgb rows; 0: σ only (rgb = 0)
    uint sig_row;        // the σ layer's output row
    uint rgb_row;        // the rgb layer's first output row
    uint pad0;
};

// dispatch_args_slices: the indirect grids of a compacted list's slices, one per distinct x of the
// layered MLP's dispatches: args[(s − slice0) · n_gx + g] = (gx[g], tiles of slice s, 1).
struct DispatchArgsSlicesPush {
    uint slice0;         // first slice of this batch
    uint n_slices;       // slices in this batch (≤ MAX_SLICE_ARGS / n_gx)
    uint slice_tiles;    // tiles of 64 samples per slice
    uint n_gx;           // distinct x extents (≤ 8)
    uint stat;           // index into stats[] the list's length is added to (slice0 = 0 only)
    uint pad0;
    uint pad1;
    uint pad2;
    uvec4 gx0;           // the x extents 0..3
    uvec4 gx1;           // 4..7
};

// Indirect grids one dispatch_args_slices dispatch writes at most.
#define MAX_SLICE_ARGS 512

#endif
