//! The cooperative-matrix kernels' shape logic at every fp16 shape a real driver lists — NVIDIA
//! 16x16x16 and 16x8x16, AMD 16x16x16, Intel 8x16x16, lavapipe 8x8x8, and 16x16x8 — on the
//! twins of the tile walks (`reference::mlp_fwd_coopmat`, `reference::mlp_bwd_coopmat`), with
//! no device: the arena's padding and pitches, the forward's and the backward's tiles, and the
//! fp16 row scaling of the backward's dy, each against the f64 / fp16-storage twins; and the
//! shape choice refusing what the kernels cannot run, with the reason. (On a device that lists
//! a shape, tests/coopmat.rs and tests/train_gpu.rs run the kernels themselves.)

mod common;
use common::*;
use nerfpp::gpu::{CoopMatShape, DeviceInfo};
use nerfpp::model::{MlpNet, Model, Volume};
use nerfpp::nerf::coopmat::{choose_shape, pack, refusal, wgrad_refusal, Shape};
use nerfpp::reference::mlp_bwd::sample_grads;
use nerfpp::reference::mlp_bwd_coopmat::{self as bwd, SampleActs};
use nerfpp::reference::mlp_fwd::{forward_storage, Storage};
use nerfpp::reference::mlp_fwd_coopmat::{self as fwd, Arena, Layout};

const fn sh(m: u32, n: u32, k: u32) -> Shape {
    Shape { m, n, k }
}
/// The fp16×fp16→fp32 subgroup shapes drivers list.
const DRIVER_SHAPES: [Shape; 5] = [
    sh(16, 16, 16),
    sh(16, 8, 16),
    sh(8, 16, 16),
    sh(16, 16, 8),
    sh(8, 8, 8),
];

/// A small deterministic generator (xorshift), uniform in [-1, 1).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

/// `n` samples' encodings for `volume`'s net: points in [-1, 1]^dim and unit view directions.
fn inputs(model: &Model, volume: Volume, n: usize, seed: u64) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let cfg = &model.config;
    let mut r = Rng(seed);
    let enc = |x: &[f64], f| nerfpp::reference::mlp_fwd::embed(x, f);
    (0..n)
        .map(|_| {
            let p: Vec<f64> = (0..volume.input_dim()).map(|_| r.next()).collect();
            let d = [r.next(), r.next(), r.next() + 1.5];
            let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            (
                enc(&p, cfg.max_freq_log2),
                enc(&d.map(|x| x / l), cfg.max_freq_log2_viewdirs),
            )
        })
        .unzip()
}

fn net_of(model: &Model, volume: Volume) -> &MlpNet {
    model.levels[0].net(volume)
}

/// The forward's tile walk at every driver shape equals the fp16-storage twin within fp16
/// rounding; the same walk with the B tiles transposed does not.
#[test]
fn coopmat_forward_tiles_match_the_fp16_twin_at_every_driver_shape() {
    for cfg in ["tiny", "paper"] {
        let model = Model::load(&fixture(&format!("nerfnet_{cfg}.safetensors"))).expect("model");
        for shape in DRIVER_SHAPES {
            let (w16, bias, nets) = pack(&model, shape).expect("packs");
            for (v, volume) in [Volume::Fg, Volume::Bg].into_iter().enumerate() {
                let arena = Arena {
                    w16: &w16,
                    bias: &bias,
                    net: &nets[v],
                };
                // 37 samples: tiles of 32 and 16 leave a partial last tile.
                let (pos, dir) = inputs(&model, volume, 37, 7 + v as u64);
                let twin: Vec<([f64; 3], f64)> = pos
                    .iter()
                    .zip(&dir)
                    .map(|(p, d)| {
                        forward_storage(net_of(&model, volume), &model.config, p, d, Storage::F16)
                    })
                    .collect();
                let err = |out: &[([f32; 3], f32)]| {
                    let mut rgb = 0f64;
                    let mut sig = 0f64;
                    for (o, t) in out.iter().zip(&twin) {
                        for c in 0..3 {
                            rgb = rgb.max((o.0[c] as f64 - t.0[c]).abs());
                        }
                        sig = sig.max((o.1 as f64 - t.1).abs() / (t.1.abs() + 1e-2));
                    }
                    (rgb, sig)
                };
                for tile_m in [16, 32] {
                    let out = fwd::forward(arena, shape, tile_m, &pos, &dir);
                    assert_eq!(out.len(), pos.len());
                    let (rgb, sig) = err(&out);
                    eprintln!("{cfg} {volume:?} {shape} tile {tile_m}: rgb max {rgb:.2e}, σ rel {sig:.2e}");
                    // fp32 sums round a hidden activation to the neighbouring fp16 value now
                    // and then (the twin sums in f64): a few fp16 ulps at the outputs.
                    assert!(
                        rgb <= 2e-3 && sig <= 1e-2,
                        "{cfg} {volume:?} {shape}: {rgb:.2e} / {sig:.2e}"
                    );
                }
                let broken = fwd::forward_reading_b(arena, shape, 16, &pos, &dir, Layout::RowMajor);
                let (rgb, sig) = err(&broken);
                assert!(
                    rgb > 2e-2 || sig > 1e-1,
                    "{cfg} {volume:?} {shape}: a transposed B tile went unnoticed ({rgb:.2e} / {sig:.2e})"
                );
            }
        }
    }
}

/// Per-layer relative L2 distance of the tile walk's gradients to the f64 twin's.
fn layer_errors(emu: &[Vec<Vec<f32>>], twin: &[Vec<Vec<f64>>]) -> Vec<f64> {
    (0..twin[0].len())
        .map(|l| {
            let (mut d, mut n) = (0f64, 0f64);
            for (e, t) in emu.iter().zip(twin) {
                for (a, b) in e[l].iter().zip(&t[l]) {
                    d += (*a as f64 - b).powi(2);
                    n += b * b;
                }
            }
            if n == 0.0 {
                d.sqrt()
            } else {
                (d / n).sqrt()
            }
        })
        .collect()
}

/// The backward's tile walk (dy rows scaled into fp16's range, dx = dy·W over K blocks of the
/// padded outputs) equals the f64 gradients within fp16 rounding at every driver shape, for
/// upstream gradients of ordinary size and of 1e-7 of it; without the row scaling, the small
/// ones underflow fp16 and the comparison fails.
#[test]
fn coopmat_backward_tiles_and_dy_scaling_match_the_f64_twin_at_every_driver_shape() {
    let model = Model::load(&fixture("nerfnet_paper.safetensors")).expect("model");
    let cfg = &model.config;
    let tile_m = nerfpp::abi::render::BWD_COOPMAT_TILE_M;
    for shape in DRIVER_SHAPES {
        let (w16, bias, nets) = pack(&model, shape).expect("packs");
        for l in &nets[0].layers[..cfg.netdepth + 4] {
            assert!(
                l.n_out % shape.n == 0 && l.n_out % shape.k == 0,
                "{shape}: outputs padded"
            );
        }
        for (v, volume) in [Volume::Fg, Volume::Bg].into_iter().enumerate() {
            let arena = Arena {
                w16: &w16,
                bias: &bias,
                net: &nets[v],
            };
            let (pos, dir) = inputs(&model, volume, 21, 11 + v as u64);
            let mut r = Rng(3 + v as u64);
            for size in [1e-2, 1e-9] {
                let d_raw: Vec<[f64; 4]> = (0..pos.len())
                    .map(|_| [r.next(), r.next(), r.next(), r.next()].map(|x| x * size))
                    .collect();
                let (acts, twin): (Vec<SampleActs>, Vec<Vec<Vec<f64>>>) = pos
                    .iter()
                    .zip(&dir)
                    .zip(&d_raw)
                    .map(|((p, d), g)| {
                        sample_grads(
                            net_of(&model, volume),
                            cfg,
                            volume,
                            p,
                            d,
                            [g[0], g[1], g[2]],
                            g[3],
                        )
                    })
                    .unzip();
                let emu = bwd::backward(arena, shape, tile_m, &acts, &d_raw, true);
                let errs = layer_errors(&emu, &twin);
                let worst = errs.iter().cloned().fold(0.0, f64::max);
                eprintln!("{volume:?} {shape} |∂| {size:.0e}: worst layer rel L2 {worst:.2e}");
                // fp16 operands (11 bits) through up to a dozen layers.
                assert!(
                    worst <= 1e-2,
                    "{volume:?} {shape} {size:.0e}: layers {errs:?}"
                );
                if size < 1e-6 {
                    let raw = bwd::backward(arena, shape, tile_m, &acts, &d_raw, false);
                    let worst_raw = layer_errors(&raw, &twin).into_iter().fold(0.0, f64::max);
                    assert!(
                        worst_raw > 0.1,
                        "{volume:?} {shape}: unscaled fp16 dy should lose small gradients ({worst_raw:.2e})"
                    );
                }
            }
        }
    }
}

fn listed(m: u32, n: u32, k: u32, a: &str, c: &str, scope: &str) -> CoopMatShape {
    CoopMatShape {
        m,
        n,
        k,
        a: a.into(),
        b: a.into(),
        c: c.into(),
        result: c.into(),
        scope: scope.into(),
    }
}

/// Every driver shape is accepted; what the kernels cannot run is refused with its reason,
/// and the weight gradient declines shapes too fine for the device's widest subgroup.
#[test]
fn shape_choice_refuses_unusable_shapes_with_a_reason() {
    for s in DRIVER_SHAPES {
        let l = listed(s.m, s.n, s.k, "f16", "f32", "SUBGROUP");
        assert_eq!(refusal(&l), None, "{s}");
    }
    for (l, why) in [
        (
            listed(16, 16, 16, "f16", "f16", "SUBGROUP"),
            "fp16×fp16→fp32",
        ),
        (
            listed(16, 16, 32, "i8", "i32", "SUBGROUP"),
            "fp16×fp16→fp32",
        ),
        (listed(16, 16, 16, "f16", "f32", "WORKGROUP"), "subgroup"),
        (listed(32, 8, 16, "f16", "f32", "SUBGROUP"), "M = 32"),
        (listed(16, 32, 16, "f16", "f32", "SUBGROUP"), "N = 32"),
        (listed(16, 16, 32, "f16", "f32", "SUBGROUP"), "K = 32"),
        (listed(16, 16, 12, "f16", "f32", "SUBGROUP"), "K = 12"),
    ] {
        let r = refusal(&l).unwrap_or_else(|| panic!("{}x{}x{} {} accepted", l.m, l.n, l.k, l.a));
        assert!(r.contains(why), "{r}");
    }
    // A list with only refused shapes: none chosen; with a usable one among them: that one.
    let dev = |shapes| DeviceInfo {
        max_shared_memory: 49152,
        cooperative_matrix: shapes,
        ..Default::default()
    };
    assert_eq!(
        choose_shape(&dev(vec![listed(32, 8, 16, "f16", "f32", "SUBGROUP")])),
        None
    );
    assert_eq!(
        choose_shape(&dev(vec![
            listed(32, 8, 16, "f16", "f32", "SUBGROUP"),
            listed(16, 8, 16, "f16", "f32", "SUBGROUP"),
        ])),
        Some(sh(16, 8, 16))
    );
    // wgrad_coopmat: (32/M)·(32/N) sub-tiles, 4 per subgroup, 128/subgroup subgroups.
    assert_eq!(wgrad_refusal(sh(16, 16, 16), 64), None);
    assert_eq!(wgrad_refusal(sh(8, 16, 16), 64), None);
    assert_eq!(wgrad_refusal(sh(8, 8, 8), 32), None);
    let why = wgrad_refusal(sh(8, 8, 8), 64).expect("16 sub-tiles, 2 subgroups");
    assert!(why.contains("16 sub-tiles"), "{why}");
}
