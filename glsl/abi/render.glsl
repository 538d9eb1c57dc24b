// Shader/host interface of the forward pipeline. Twin: src/abi/render.rs (tests/abi_layout.rs
// checks every member offset against the Rust structs). std430, no vec3.
#ifndef ABI_RENDER_GLSL
#define ABI_RENDER_GLSL

// Largest architecture the fused kernels hold on chip (the paper's); the host rejects larger.
#define MAX_WIDTH 256          // hidden width W (remap is 256 too)
#define MAX_POS_EMBED 84       // 4 * (1 + 2 * 10)
#define MAX_DIR_EMBED 27       // 3 * (1 + 2 * 4)
#define MAX_LAYERS 16          // base layers + sigma + remap + rgb0 + rgb2
#define MAX_SAMPLES 512        // samples per ray at one level

// One ray: xyz of origin, w = near bound (min_depth); xyz of direction (not normalised).
struct RayIn {
    vec4 origin_near;
    vec4 dir;
};

// One nn.Linear inside the parameter arena (floats): W row-major [n_out][n_in], then b.
struct LayerDesc {
    uint w_off;
    uint b_off;
    uint n_in;
    uint n_out;
};

// One MLPNet (fg or bg of one level). Layers: base[0..n_base), sigma, remap, rgb0, rgb2.
struct NetDesc {
    LayerDesc layers[MAX_LAYERS];
    uint n_base;
    uint width;
    uint pos_freqs;
    uint dir_freqs;
    uint skip_mask;      // bit l: concat the encoded position in front of base layer l's input
    uint pos_dim;        // raw position dimension: 3 (fg) or 4 (bg)
    uint pos_embed_dim;
    uint dir_embed_dim;
};

// Per-ray result of one level.
struct RayOut {
    vec4 rgb_lambda;     // rgb = fg_rgb + bg_rgb, w = bg_lambda
    vec4 fg_rgb_depth;   // fg_rgb, w = fg_depth
    vec4 bg_rgb_depth;   // bg_rgb (times bg_lambda), w = bg_depth (times bg_lambda)
    vec4 far_sums;        // x = fg far bound, y = Σ fg weights (fg opacity), z = Σ bg weights
};

struct SamplePush {
    uint n_rays;
    uint level;          // 0: uniform samples; >0: importance samples from the previous level
    uint n_prev;         // samples per ray of the previous level (0 at level 0)
    uint n_new;          // samples added at this level
    uint perturb;        // 1: training sampling (perturbed level 0, random u in sample_pdf)
    uint seed;           // random stream of this iteration (hashed with ray and sample index)
    uint ray_base;       // index in the whole batch of this dispatch's ray 0 (the random stream is
                         // keyed by it, so a batch drawn in chunks of rays draws the same numbers)
    float adaptive;      // per-ray importance counts (level > 0; 0 = off, all n_new): a volume's
                         // ray draws k = min(n_new, ceil(adaptive·c)) samples, c = its share of
                         // the ray's colour at the previous level (fg: Σ w_fg; bg:
                         // bg_lambda·Σ w_bg, from its RayOut); its other n_new − k slots repeat the ray's
                         // first previous sample (empty intervals: no weight, no MLP work)
};

struct MlpFwdPush {
    uint n_samples;      // total samples in the batch (rays x samples per ray)
    uint samples_per_ray;
    uint net;            // index into nets[]
    uint colour;         // 1: the whole network; 0: σ only (remap, view branch, rgb left out; rgb = 0)
    uint compacted;      // 1: the samples are the list live[LIVE_IDS ..][0 .. live[0]) written by
                         // cull_* (the others were left out, their raw zeroed); 0: all of them
    uint direct;         // 1: rays[sample].origin_near is the raw position (x, y, z[, 1/r]) itself
                         // (σ probes for the occupancy grids); 0: points from rays and z
    uint pad1;
    uint pad2;
};

// Compacted sample lists (glsl/sample/cull.comp → the MLP kernels): live[0] = count, the
// sample ids from live[LIVE_IDS] on, in no particular order (every sample is independent).
#define LIVE_IDS 4u

// Largest x of a workgroup grid (the guaranteed maxComputeWorkGroupCount[0]); the rest goes in y
// and kernels index gl_WorkGroupID.y · gl_NumWorkGroups.x + gl_WorkGroupID.x.
#define MAX_GROUPS_X 65535u

struct CullPush {
    uint n_samples;      // total samples in the batch
    uint samples_per_ray;
    float spent_below;   // cull_bg: leave out rays whose fg transmittance (spent[ray].rgb_lambda.w)
                         // is below this; 0 = never
    uint grid_res;       // occupancy grid cells per axis (see lib/occupancy.glsl); 0 = no grid
    uint grid_word;      // first word of this net's grid in occ[]
    float stop_below;    // early ray termination: leave out the segment's samples of rays whose
                         // transmittance so far (trans[ray], glsl/composite/march.comp) is below
                         // this; 0 = never
    uint seg_first;      // the samples tested: per ray, positions seg_first .. seg_first + seg_len
    uint seg_len;        // in near → far order (bg: stored far → near, so index spr − 1 − j);
                         // seg_len = 0: all samples_per_ray of them
    uint write_mask;     // 1: mask[sample] = 1 if kept, 0 if left out (training: wgrad skips them)
    uint from_mask;      // 1: keep exactly the samples whose mask[sample] != 0 (training: the list
                         // of every segment's kept samples, for the backward), nothing else tested
    uint empty_intervals; // 1: leave out the samples whose interval is empty (fg: z[j] = z[j+1];
                         // bg: its 1/r equals the next nearer one's): α = 0 there whatever σ is,
                         // so leaving them out changes nothing (the slots per-ray importance
                         // counts leave unused, SamplePush.adaptive)
    uint pad1;
};

// march_fg / march_bg: a segment of each ray's samples, composited into its transmittance.
struct MarchPush {
    uint n_rays;
    uint samples_per_ray;
    uint seg_first;      // near → far positions seg_first .. seg_first + seg_len (as CullPush)
    uint seg_len;
};

// dispatch_args: the indirect dispatch of the MLP over a compacted list.
struct DispatchArgsPush {
    uint per_group;      // samples one MLP workgroup takes
    uint stat;           // index into stats[] the list's length is added to
    uint pad0;
    uint pad1;
};

// lattice_fg: a level's foreground σ from its density lattice.
struct LatticeFgPush {
    uint n_samples;      // total samples in the batch
    uint samples_per_ray;
    uint res;            // lattice cells per axis ((res + 1)³ corner values)
    uint first;          // this level's first corner value in lattice[]
};

struct CompositeFwdPush {
    uint n_rays;
    uint n_samples;      // per ray, fg and bg alike
    uint write_weights;  // 1: write fg_w / bg_w (needed for the next level or debug output)
    uint skip_bg;        // 1: no background volume (nobody asked for it): bg_rgb = 0
};

// bg_points: n sample points.
struct BgPointsPush {
    uint n;
    uint pad0;
    uint pad1;
    uint pad2;
};

// pack_f16: n fp16 weights refreshed from the fp32 arena.
struct PackF16Push {
    uint n;
    uint pad0;
    uint pad1;
    uint pad2;
};

// Training's backward, one struct per stage (the trainer's chunk is its rays).
// composite_bwd: the level's loss and its gradient to both volumes' raw outputs, per ray.
struct CompositeBwdPush {
    uint n_rays;          // rays in this chunk
    uint n_samples;       // per ray, fg and bg alike
    float loss_scale;     // 2 / (3 · rays in the whole batch): d mean((rgb − gt)²) / d rgb
    uint pad0;
};

// mlp_bwd / mlp_bwd_coopmat: the backward MLP of one volume's samples, from their records.
struct MlpBwdPush {
    uint n_samples;       // in total (rays x samples per ray)
    uint net;             // index into nets[]
    uint compacted;       // 1 = the samples are the list live[LIVE_IDS ..][0 .. live[0])
                          // the training forward evaluated (the others have no records); the
                          // cooperative-matrix kernel runs uncompacted levels only
    uint pad0;
};

// wgrad / wgrad_coopmat: one layer's weight gradient, split-K over chunks of samples.
struct WgradPush {
    uint n_samples;       // in total
    uint net;             // index into nets[]
    uint layer;           // layer index within the net
    uint rec_stride;      // floats per activation record
    uint grec_stride;     // floats per gradient record
    uint chunk_samples;   // samples per chunk
    uint chunk_first;     // first chunk of this pass
    uint masked;          // 1 = only samples with mask[s] != 0 (written by cull_*) count (wgrad)
};

// wgrad_reduce: a pass's chunk partials summed into the gradient arena.
struct WgradReducePush {
    uint net;             // index into nets[]
    uint layer;           // layer index within the net
    uint chunk_count;     // chunks in this pass (≤ the partial buffer's capacity)
    uint accumulate;      // 1 = add to the gradient arena, 0 = overwrite it
};

struct AdamPush {
    uint n;               // vec4s in the arena
    float lr;
    float beta1;
    float beta2;
    float eps;
    float bias_c1;        // 1 − β1^t
    float bias_c2;        // 1 − β2^t
    uint pad0;
};

struct AluPeakPush {
    uint iters;           // rounds of UNROLL·CHAINS vec4 multiply-adds (alu_peak)
    float mul;            // the chains compute a ← a·mul + add
    float add;
    uint pad0;
};

// Workgroup tiles of the cooperative-matrix training kernels (the host sizes their grids):
// samples per mlp_bwd_coopmat workgroup, outputs x input columns per wgrad_coopmat workgroup.
#define BWD_COOPMAT_TILE_M 16u
#define WGRAD_COOPMAT_TM 32u
#define WGRAD_COOPMAT_TN 32u
// Sub-tiles one subgroup of wgrad_coopmat holds (its 128 invocations deal (TM/M)·(TN/N) of them).
#define WGRAD_COOPMAT_MAX_SUB 4u

// The mlp_unrolled probe (glsl/bench/mlp_unrolled.comp): the widths of its private arrays, its
// samples per invocation, and the weights its shared memory holds (32 KiB).
#define MAX_UNROLLED_WIDTH 64
#define MAX_UNROLLED_SPT 4
#define MAX_UNROLLED_WEIGHTS 8192

struct MlpUnrolledPush {
    uint n_weights;       // floats of the weight arena, copied into shared memory
    float phase;          // inputs x_i = sin((id + i)·1e-3 + phase)
    uint pad0;
    uint pad1;
};

#endif
