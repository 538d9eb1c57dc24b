//! The cooperative-matrix MLP path (glsl/mlp/mlp_fwd_coopmat.comp): which tile shape a device
//! offers, and the fp16 parameter arena the kernel reads. Twin of its arithmetic:
//! [`crate::reference::mlp_fwd::Storage::F16`].
//!
//! Arena layout (per net, per layer, in the order of [`crate::model::MlpNet::layers`]): weights
//! fp16 `[n_out_pad][pitch]` row-major, where the pitch is the layer's input segments each padded
//! to the shape's K (`[pos | h]` for a skip layer, `[remap | dir]` for the view branch), padding
//! zero; biases fp32 replicated over the shape's M rows, `[M][n_out_pad]`, `n_out_pad` a multiple
//! of N and of K. The net descriptors reuse [`NetDesc`] with `w_off` in fp16 elements, `b_off` in fp32
//! elements, `n_in = pitch`, `n_out = n_out_pad`.

use crate::abi::render::{LayerDesc, NetDesc, MAX_WIDTH};
use crate::gpu::{CoopMatShape, DeviceInfo};
use crate::model::{Model, Volume, REMAP_WIDTH};
use crate::nerf::params::{net_index, Unsupported};
use crate::nerf::{MlpChoice, RenderError, Setting};

/// Samples per workgroup the coopmat kernel can take (`TILE_M`, specialisation constant 5; the
/// kernel holds up to 128, one sample per invocation), preferred first: each hidden layer's
/// weights are read once per workgroup, so larger tiles read them less often. The shared memory
/// decides ([`shared_bytes`]): 128 needs 181 KiB, 64 needs 90 KiB (more than the 48 KiB NVIDIA's
/// Vulkan driver and the 64 KiB AMD's and Intel's report, so they run 32), 32 needs 45 KiB, and
/// lavapipe's 32 KiB takes 16. Only 32 and 16 have run on a device so far.
pub const TILE_M_CHOICES: [u32; 4] = [128, 64, 32, 16];
/// Padded widths the kernel's shared memory holds (`POS_PITCH − 8`, `DIR_PITCH − 8`).
pub const MAX_POS_PAD: usize = 96;
pub const MAX_DIR_PAD: usize = 32;

/// Shared memory the kernel declares for `tile_m` samples: fp16 rows of pos (96 + 8), dir
/// (32 + 8) and two hidden buffers (256 + 8), the fp32 head logits (16), and per sample its id,
/// point and view direction (1 + 4 + 4 words).
pub const fn shared_bytes(tile_m: u32) -> u32 {
    tile_m * (104 + 40 + 264 + 264) * 2 + tile_m * (16 + 9) * 4
}

/// One fp16×fp16→fp32 subgroup shape (M×N×K).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Shape {
    pub m: u32,
    pub n: u32,
    pub k: u32,
}

impl std::fmt::Display for Shape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}x{}x{}", self.m, self.n, self.k)
    }
}

/// Why the kernels cannot use a shape a driver lists, or None where they can. The kernels take
/// fp16×fp16→fp32 subgroup matrices; M must divide the backward's 16-sample tile (and so the
/// forward's and the weight gradient's); N must divide 16, the columns of the σ/rgb head logits
/// the forward stores; K must divide 16, to which the encodings' pitches and every layer's
/// width are padded. The fp16 shapes drivers list — NVIDIA's 16x16x16 and 16x8x16, AMD's
/// 16x16x16, Intel's 8x16x16, lavapipe's 8x8x8 — all pass.
pub fn refusal(s: &CoopMatShape) -> Option<String> {
    let types = [&s.a, &s.b, &s.c, &s.result];
    if types != ["f16", "f16", "f32", "f32"] {
        return Some(format!(
            "{}×{}+{}→{}: the kernels take fp16×fp16→fp32",
            s.a, s.b, s.c, s.result
        ));
    }
    if !s.scope.to_ascii_uppercase().contains("SUBGROUP") {
        return Some(format!(
            "scope {}: the kernels take subgroup matrices",
            s.scope
        ));
    }
    let divides = |x: u32, of: u32| x > 0 && of % x == 0;
    if !divides(s.m, crate::abi::render::BWD_COOPMAT_TILE_M as u32) {
        return Some(format!(
            "M = {} does not divide the backward's 16-sample tile",
            s.m
        ));
    }
    if !divides(s.n, 16) {
        return Some(format!(
            "N = {} does not divide the 16 head-logit columns",
            s.n
        ));
    }
    if !divides(s.k, 16) {
        return Some(format!("K = {} does not divide the padding of 16", s.k));
    }
    None
}

fn usable(s: &CoopMatShape) -> bool {
    refusal(s).is_none()
}

/// Why the cooperative-matrix weight gradient cannot run `shape` with subgroups of up to
/// `max_subgroup` invocations, or None: its 128 invocations deal (TM/M)·(TN/N) sub-tiles to
/// 128/subgroup subgroups, each holding at most `WGRAD_COOPMAT_MAX_SUB`.
pub fn wgrad_refusal(shape: Shape, max_subgroup: u32) -> Option<String> {
    use crate::abi::render::{WGRAD_COOPMAT_MAX_SUB, WGRAD_COOPMAT_TM, WGRAD_COOPMAT_TN};
    let subs = (WGRAD_COOPMAT_TM as u32 / shape.m) * (WGRAD_COOPMAT_TN as u32 / shape.n);
    let groups = (128 / max_subgroup.clamp(1, 128)).max(1);
    (subs > groups * WGRAD_COOPMAT_MAX_SUB as u32).then(|| {
        format!(
            "{shape}: {subs} sub-tiles per workgroup, more than {groups} subgroups of {max_subgroup} hold ({} each)",
            WGRAD_COOPMAT_MAX_SUB
        )
    })
}

/// Samples per workgroup for `shape` on `info`'s device: the largest of [`TILE_M_CHOICES`] that
/// is a multiple of the shape's M and whose [`shared_bytes`] the device has.
pub fn tile_samples(info: &DeviceInfo, shape: Shape) -> Option<u32> {
    TILE_M_CHOICES
        .into_iter()
        .find(|&t| t % shape.m == 0 && shared_bytes(t) <= info.max_shared_memory)
}

/// The shape the kernel uses on `info`'s device: the largest usable one (16x16x16 preferred)
/// that some [`tile_samples`] fits; None where there is none.
pub fn choose_shape(info: &DeviceInfo) -> Option<Shape> {
    info.cooperative_matrix
        .iter()
        .filter(|s| usable(s))
        .map(|s| Shape {
            m: s.m,
            n: s.n,
            k: s.k,
        })
        .filter(|&s| tile_samples(info, s).is_some())
        .max_by_key(|s| (s.m * s.n * s.k, s.k))
}

/// What the cooperative-matrix kernels run with on a device: the subgroup shape and the
/// forward kernel's samples per workgroup.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Plan {
    pub shape: Shape,
    pub tile_m: u32,
}

/// Resolves `--mlp` on `info`'s device, for the renderer and the trainer alike: `Ok(None)` is
/// the portable path (asked for, or `auto` where [`auto_shape`] declines), `Ok(Some(plan))` the
/// cooperative-matrix one, and `Err` a forced `coopmat` the device cannot run, saying why.
pub fn resolve(info: &DeviceInfo, choice: MlpChoice) -> Result<Option<Plan>, RenderError> {
    let shape = match choice {
        MlpChoice::Portable | MlpChoice::Layered => return Ok(None),
        MlpChoice::Auto => match auto_shape(info) {
            Ok(s) => s,
            Err(why) => {
                log::info!("MLP path auto: portable kernel ({why})");
                return Ok(None);
            }
        },
        MlpChoice::Coopmat => {
            let s = choose_shape(info).ok_or_else(|| {
                RenderError::setting(
                    Setting::Mlp,
                    "coopmat",
                    format!(
                        "device `{}` offers no fp16×fp16→fp32 subgroup cooperative-matrix shape{}",
                        info.name,
                        if info.cooperative_matrix.is_empty() {
                            " (VK_KHR_cooperative_matrix absent)"
                        } else {
                            ""
                        }
                    ),
                )
            })?;
            if !(info.shader_float16 && info.storage_16bit) {
                return Err(RenderError::setting(
                    Setting::Mlp,
                    "coopmat",
                    format!(
                        "device `{}` lacks shaderFloat16 or 16-bit storage",
                        info.name
                    ),
                ));
            }
            s
        }
    };
    // choose_shape only returns shapes some tile fits.
    Ok(tile_samples(info, shape).map(|tile_m| Plan { shape, tile_m }))
}

/// What `--mlp auto` takes on `info`'s device: the coopmat shape, or why the portable kernel.
/// CPU devices are left on the portable kernel even where they list shapes: lavapipe (Mesa
/// 26.2) emulates the 8x8x8 matrices and ran the tiny preset at 520 rays/s against the
/// portable kernel's 2,793 on the same 2 cores. `--mlp coopmat` still forces them.
pub fn auto_shape(info: &DeviceInfo) -> Result<Shape, &'static str> {
    let shape = choose_shape(info).ok_or("no fp16×fp16→fp32 subgroup shape the kernel can use")?;
    if !(info.shader_float16 && info.storage_16bit) {
        return Err("no shaderFloat16 or 16-bit storage");
    }
    if info.kind == "CPU" {
        return Err("a CPU device emulates the matrices: slower than the portable kernel");
    }
    Ok(shape)
}

fn pad(n: usize, to: u32) -> usize {
    n.div_ceil(to as usize) * to as usize
}

/// The fp16 weights (or what stands for each), the replicated fp32 biases and the net
/// descriptors.
pub type PackedAs<T> = (Vec<T>, Vec<f32>, Vec<NetDesc>);
pub type Packed = PackedAs<half::f16>;

/// The fp16 arena, the replicated fp32 biases and the net descriptors for `shape`.
pub fn pack(model: &Model, shape: Shape) -> Result<Packed, Unsupported> {
    arena_with(model, shape, half::f16::ZERO, |w, _| half::f16::from_f32(w))
}

/// [`pack`] with, for every element of the fp16 arena, the index of the float it copies in the
/// fp32 arena of [`crate::nerf::params::pack`] instead of its value (`u32::MAX`: padding, always
/// zero); biases and descriptors as [`pack`]'s. The trainer refreshes the fp16 weights from the
/// fp32 ones before every gradient pass through this map (`pack_f16`).
pub fn source_map(model: &Model, shape: Shape) -> Result<PackedAs<u32>, Unsupported> {
    arena_with(model, shape, u32::MAX, |_, src| src)
}

/// [`pack`]'s layout with each element made by `elem(weight, fp32 arena float index)`,
/// padding `zero`.
fn arena_with<T: Clone>(
    model: &Model,
    shape: Shape,
    zero: T,
    elem: impl Fn(f32, u32) -> T,
) -> Result<PackedAs<T>, Unsupported> {
    let fp32_nets = crate::nerf::params::pack(model)?.1;
    let cfg = &model.config;
    let need = |what: &'static str, ok: bool, max: usize, found: usize| {
        if ok {
            Ok(())
        } else {
            Err(Unsupported { what, max, found })
        }
    };
    let w = cfg.netwidth;
    for (what, v) in [
        ("hidden width", w),
        ("view-branch width", w / 2),
        ("remap width", REMAP_WIDTH),
    ] {
        let ok = v % shape.n as usize == 0 && v % shape.k as usize == 0 && v <= MAX_WIDTH;
        need(what, ok, MAX_WIDTH, v)?;
    }
    let p_pad = pad(cfg.pos_embed_dim(Volume::Bg), shape.k);
    let d_pad = pad(cfg.dir_embed_dim(), shape.k);
    need(
        "padded position encoding",
        p_pad <= MAX_POS_PAD,
        MAX_POS_PAD,
        p_pad,
    )?;
    need(
        "padded direction encoding",
        d_pad <= MAX_DIR_PAD,
        MAX_DIR_PAD,
        d_pad,
    )?;
    let mut w16: Vec<T> = Vec::new();
    let mut bias: Vec<f32> = Vec::new();
    let mut nets = crate::nerf::params::descriptors(model)?;
    for (m, level) in model.levels.iter().enumerate() {
        for volume in Volume::ALL {
            let net = level.net(volume);
            let pe = cfg.pos_embed_dim(volume);
            let pp = pad(pe, shape.k);
            let dd = cfg.dir_embed_dim();
            let desc = &mut nets[net_index(m, volume)];
            let src_desc = &fp32_nets[net_index(m, volume)];
            let n_base = cfg.netdepth;
            for (li, (slot, layer)) in desc.layers.iter_mut().zip(net.layers()).enumerate() {
                // Input segments (real width, padded width) in column order.
                let segs: Vec<(usize, usize)> = if li == 0 {
                    vec![(pe, pp)]
                } else if li < n_base && cfg.skip_before(li) {
                    vec![(pe, pp), (w, w)]
                } else if li == n_base + 2 {
                    vec![(REMAP_WIDTH, REMAP_WIDTH), (dd, pad(dd, shape.k))]
                } else {
                    vec![(layer.n_in, layer.n_in)]
                };
                debug_assert_eq!(segs.iter().map(|s| s.0).sum::<usize>(), layer.n_in);
                let pitch: usize = segs.iter().map(|s| s.1).sum();
                // A multiple of N (the forward's output tiles) and of K (the backward's K blocks
                // run over a layer's outputs); both divide 16, so the larger is their lcm.
                let n_out_pad = pad(layer.n_out, shape.n.max(shape.k));
                let w_off = w16.len() as u32;
                let sl = src_desc.layers[li];
                for o in 0..n_out_pad {
                    let (mut col, mut src) = (0usize, 0usize);
                    let mut row = vec![zero.clone(); pitch];
                    for &(real, padded) in &segs {
                        if o < layer.n_out {
                            for i in 0..real {
                                let c = src + i;
                                let at = 4 * (sl.w_off + (o as u32 / 4) * sl.n_in + c as u32)
                                    + o as u32 % 4;
                                row[col + i] = elem(layer.weight[o * layer.n_in + c], at);
                            }
                        }
                        col += padded;
                        src += real;
                    }
                    w16.extend(row);
                }
                let b_off = bias.len() as u32;
                for _ in 0..shape.m {
                    for o in 0..n_out_pad {
                        bias.push(if o < layer.n_out { layer.bias[o] } else { 0.0 });
                    }
                }
                *slot = LayerDesc {
                    w_off,
                    b_off,
                    n_in: pitch as u32,
                    n_out: n_out_pad as u32,
                };
            }
        }
    }
    Ok((w16, bias, nets))
}
