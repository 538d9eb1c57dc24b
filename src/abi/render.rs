//! Twin of `glsl/abi/render.glsl`: the forward pipeline's shader/host structs.
//! `tests/abi_layout.rs` checks these against the SPIR-V member offsets.

use bytemuck::{Pod, Zeroable};

pub const MAX_WIDTH: usize = 256;
pub const MAX_POS_EMBED: usize = 84;
pub const MAX_DIR_EMBED: usize = 27;
pub const MAX_LAYERS: usize = 16;
pub const MAX_SAMPLES: usize = 512;

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct RayIn {
    pub origin_near: [f32; 4],
    pub dir: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct LayerDesc {
    pub w_off: u32,
    pub b_off: u32,
    pub n_in: u32,
    pub n_out: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct NetDesc {
    pub layers: [LayerDesc; MAX_LAYERS],
    pub n_base: u32,
    pub width: u32,
    pub pos_freqs: u32,
    pub dir_freqs: u32,
    pub skip_mask: u32,
    pub pos_dim: u32,
    pub pos_embed_dim: u32,
    pub dir_embed_dim: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct RayOut {
    pub rgb_lambda: [f32; 4],
    pub fg_rgb_depth: [f32; 4],
    pub bg_rgb_depth: [f32; 4],
    /// x: the fg far bound, y: Σ fg weights (fg opacity), z: Σ bg weights (bg opacity).
    pub far_pad: [f32; 4],
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct SamplePush {
    pub n_rays: u32,
    pub level: u32,
    pub n_prev: u32,
    pub n_new: u32,
    pub perturb: u32,
    pub seed: u32,
    pub ray_base: u32,
    pub adaptive: f32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct MlpFwdPush {
    pub n_samples: u32,
    pub samples_per_ray: u32,
    pub net: u32,
    pub colour: u32,
    pub compacted: u32,
    pub direct: u32,
    pub pad1: u32,
    pub pad2: u32,
}

/// First sample id in a compacted list (`LIVE_IDS`); word 0 holds the count.
pub const LIVE_IDS: usize = 4;

/// Largest x of a workgroup grid (`MAX_GROUPS_X`: the guaranteed `maxComputeWorkGroupCount[0]`);
/// the rest goes in y.
pub const MAX_GROUPS_X: u32 = 65_535;

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct CullPush {
    pub n_samples: u32,
    pub samples_per_ray: u32,
    pub spent_below: f32,
    pub grid_res: u32,
    pub grid_word: u32,
    pub stop_below: f32,
    pub seg_first: u32,
    pub seg_len: u32,
    pub write_mask: u32,
    pub from_mask: u32,
    pub empty_intervals: u32,
    pub pad1: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct MarchPush {
    pub n_rays: u32,
    pub samples_per_ray: u32,
    pub seg_first: u32,
    pub seg_len: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct DispatchArgsPush {
    pub per_group: u32,
    pub stat: u32,
    pub pad0: u32,
    pub pad1: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct LatticeFgPush {
    pub n_samples: u32,
    pub samples_per_ray: u32,
    pub res: u32,
    pub first: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct CompositeFwdPush {
    pub n_rays: u32,
    pub n_samples: u32,
    pub write_weights: u32,
    pub skip_bg: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct BgPointsPush {
    pub n: u32,
    pub pad0: u32,
    pub pad1: u32,
    pub pad2: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct PackF16Push {
    pub n: u32,
    pub pad0: u32,
    pub pad1: u32,
    pub pad2: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct TrainPush {
    pub n_rays: u32,
    pub n_samples: u32,
    pub net: u32,
    pub layer: u32,
    pub samples_per_ray: u32,
    pub rec_stride: u32,
    pub grec_stride: u32,
    pub loss_scale: f32,
    pub chunk_samples: u32,
    pub chunk_first: u32,
    pub chunk_count: u32,
    pub accumulate: u32,
    pub compacted: u32,
    pub masked: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct AdamPush {
    pub n: u32,
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    pub bias_c1: f32,
    pub bias_c2: f32,
    pub pad0: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct AluPeakPush {
    pub iters: u32,
    pub mul: f32,
    pub add: f32,
    pub pad0: u32,
}

/// Workgroup tiles of the cooperative-matrix training kernels (`BWD_COOPMAT_TILE_M`,
/// `WGRAD_COOPMAT_TM`, `WGRAD_COOPMAT_TN` of the header).
pub const BWD_COOPMAT_TILE_M: usize = 16;
pub const WGRAD_COOPMAT_TM: usize = 32;
pub const WGRAD_COOPMAT_TN: usize = 32;
/// Sub-tiles one subgroup of wgrad_coopmat holds (`WGRAD_COOPMAT_MAX_SUB`): its 128
/// invocations deal (TM/M)·(TN/N) of them, so a shape needs 128/subgroup·MAX_SUB ≥ that.
pub const WGRAD_COOPMAT_MAX_SUB: usize = 4;

/// Limits of the `mlp_unrolled` probe (`MAX_UNROLLED_*`): widths of its private arrays,
/// samples per invocation, weights that fit its 32 KiB of shared memory.
pub const MAX_UNROLLED_WIDTH: usize = 64;
pub const MAX_UNROLLED_SPT: usize = 4;
pub const MAX_UNROLLED_WEIGHTS: usize = 8192;

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct MlpUnrolledPush {
    pub n_weights: u32,
    pub phase: f32,
    pub pad0: u32,
    pub pad1: u32,
}

use super::push_constants;
push_constants!(
    SamplePush,
    [n_rays, level, n_prev, n_new, perturb, seed, ray_base, adaptive]
);
push_constants!(
    MlpFwdPush,
    [
        n_samples,
        samples_per_ray,
        net,
        colour,
        compacted,
        direct,
        pad1,
        pad2
    ]
);
push_constants!(
    CullPush,
    [
        n_samples,
        samples_per_ray,
        spent_below,
        grid_res,
        grid_word,
        stop_below,
        seg_first,
        seg_len,
        write_mask,
        from_mask,
        empty_intervals,
        pad1
    ]
);
push_constants!(MarchPush, [n_rays, samples_per_ray, seg_first, seg_len]);
push_constants!(DispatchArgsPush, [per_group, stat, pad0, pad1]);
push_constants!(LatticeFgPush, [n_samples, samples_per_ray, res, first]);
push_constants!(
    CompositeFwdPush,
    [n_rays, n_samples, write_weights, skip_bg]
);
push_constants!(BgPointsPush, [n, pad0, pad1, pad2]);
push_constants!(PackF16Push, [n, pad0, pad1, pad2]);
push_constants!(
    TrainPush,
    [
        n_rays,
        n_samples,
        net,
        layer,
        samples_per_ray,
        rec_stride,
        grec_stride,
        loss_scale,
        chunk_samples,
        chunk_first,
        chunk_count,
        accumulate,
        compacted,
        masked,
    ]
);
push_constants!(AdamPush, [n, lr, beta1, beta2, eps, bias_c1, bias_c2, pad0]);
push_constants!(AluPeakPush, [iters, mul, add, pad0]);
push_constants!(MlpUnrolledPush, [n_weights, phase, pad0, pad1]);

/// Every push-constant struct: (GLSL name, members, size), for the tests that check each
/// against the SPIR-V and each kernel's push block against its twin.
pub const PUSH_STRUCTS: &[(&str, &[(&str, usize)], usize)] = {
    use super::PushConstants;
    const fn row<P: PushConstants>() -> (&'static str, &'static [(&'static str, usize)], usize) {
        (P::GLSL_NAME, P::MEMBERS, std::mem::size_of::<P>())
    }
    &[
        row::<SamplePush>(),
        row::<MlpFwdPush>(),
        row::<CullPush>(),
        row::<MarchPush>(),
        row::<DispatchArgsPush>(),
        row::<LatticeFgPush>(),
        row::<CompositeFwdPush>(),
        row::<BgPointsPush>(),
        row::<PackF16Push>(),
        row::<TrainPush>(),
        row::<AdamPush>(),
        row::<AluPeakPush>(),
        row::<MlpUnrolledPush>(),
    ]
};
