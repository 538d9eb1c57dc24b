//! The cooperative-matrix MLP path: shape choice from the device's list, the fp16 arena the
//! kernel reads, run-time selection (lavapipe has no VK_KHR_cooperative_matrix: auto falls back
//! to portable, a forced coopmat is a clear error), and — on a device that has it — agreement
//! with the portable path and the fp16-storage twin on the oracle rays. The coopmat kernels'
//! SPIR-V is validated by spirv-val in build.rs like every kernel.

mod common;
use common::*;
use nerfpp::gpu::{CoopMatShape, DeviceInfo};
use nerfpp::model::{Model, NumericMode};
use nerfpp::nerf::coopmat::{auto_shape, choose_shape, pack, shared_bytes, tile_samples, Shape};
use nerfpp::nerf::{MlpChoice, RenderOptions, Renderer};

fn shape(m: u32, n: u32, k: u32, a: &str, c: &str) -> CoopMatShape {
    CoopMatShape {
        m,
        n,
        k,
        a: a.into(),
        b: a.into(),
        c: c.into(),
        result: c.into(),
        scope: "SUBGROUP".into(),
    }
}

#[test]
fn shape_choice_follows_the_device_list() {
    let dev = |shapes: Vec<CoopMatShape>| DeviceInfo {
        max_shared_memory: 49152,
        cooperative_matrix: shapes,
        ..Default::default()
    };
    // An NVIDIA-like list: int8 and fp16-accumulator shapes are not usable, 16x16x16 f32 is.
    let nv = dev(vec![
        shape(16, 16, 32, "i8", "i32"),
        shape(16, 16, 16, "f16", "f16"),
        shape(16, 8, 16, "f16", "f32"),
        shape(16, 16, 16, "f16", "f32"),
    ]);
    assert_eq!(
        choose_shape(&nv),
        Some(Shape {
            m: 16,
            n: 16,
            k: 16
        })
    );
    // Newer lavapipe lists 8x8 tiles only.
    let lvp = dev(vec![shape(8, 8, 8, "f16", "f32")]);
    assert_eq!(choose_shape(&lvp), Some(Shape { m: 8, n: 8, k: 8 }));
    assert_eq!(tile_samples(&lvp, Shape { m: 8, n: 8, k: 8 }), Some(32));
    // lavapipe's 32 KiB of shared memory: 16 samples per workgroup.
    let lvp32k = DeviceInfo {
        max_shared_memory: 32768,
        ..lvp.clone()
    };
    assert_eq!(choose_shape(&lvp32k), Some(Shape { m: 8, n: 8, k: 8 }));
    assert_eq!(tile_samples(&lvp32k, Shape { m: 8, n: 8, k: 8 }), Some(16));
    assert!(shared_bytes(16) <= 32768 && shared_bytes(32) > 32768);
    // More shared memory, larger tiles (each weight layer read once per more samples): 64 at
    // 96 KiB, 128 at 192 KiB; NVIDIA's 48 KiB (above) keeps 32.
    let big = |bytes: u32| DeviceInfo {
        max_shared_memory: bytes,
        ..lvp.clone()
    };
    let s8 = Shape { m: 8, n: 8, k: 8 };
    assert_eq!(tile_samples(&big(96 << 10), s8), Some(64));
    assert_eq!(tile_samples(&big(192 << 10), s8), Some(128));
    assert_eq!(tile_samples(&big(64 << 10), s8), Some(32));
    assert!(shared_bytes(64) > 64 << 10 && shared_bytes(128) <= 192 << 10);
    // `--mlp auto`: a GPU with fp16 takes the shape; a CPU device (emulated matrices) does not.
    let fp16 = |kind: &str, base: &DeviceInfo| DeviceInfo {
        kind: kind.into(),
        shader_float16: true,
        storage_16bit: true,
        ..base.clone()
    };
    assert_eq!(
        auto_shape(&fp16("discrete GPU", &nv)),
        Ok(Shape {
            m: 16,
            n: 16,
            k: 16
        })
    );
    assert!(auto_shape(&fp16("CPU", &lvp32k)).is_err());
    assert!(auto_shape(&nv).is_err(), "no fp16 arithmetic");
    // No list, or too little shared memory even for 16 samples: none.
    assert_eq!(choose_shape(&dev(vec![])), None);
    let small = DeviceInfo {
        max_shared_memory: shared_bytes(16) - 1,
        ..nv.clone()
    };
    assert_eq!(choose_shape(&small), None);
}

/// The shapes the arena tests pack for: NVIDIA/AMD's and lavapipe's.
const ARENA_SHAPES: [Shape; 2] = [
    Shape {
        m: 16,
        n: 16,
        k: 16,
    },
    Shape { m: 8, n: 8, k: 8 },
];

/// The arena holds every weight (fp16-rounded) where the kernel's segment layout says, zero
/// elsewhere, and each bias replicated over M rows.
#[test]
fn fp16_arena_layout_holds_every_weight() {
    for cfg in ["tiny", "paper"] {
        let model = Model::load(&fixture(&format!("nerfnet_{cfg}.safetensors"))).expect("model");
        for sh in ARENA_SHAPES {
            let (w16, bias, nets) = pack(&model, sh).expect("packs");
            let c = &model.config;
            let mut nonzero = 0usize;
            for (m, level) in model.levels.iter().enumerate() {
                for (v, net) in [(0, &level.fg), (1, &level.bg)] {
                    let d = &nets[m * 2 + v];
                    for (li, layer) in net.layers().into_iter().enumerate() {
                        let l = &d.layers[li];
                        assert_eq!(l.n_out % sh.n, 0);
                        assert!(l.n_out as usize >= layer.n_out);
                        // Column of input i in the padded pitch.
                        let pe = layer.n_in.min(if v == 0 {
                            c.pos_embed_dim(nerfpp::model::Volume::Fg)
                        } else {
                            c.pos_embed_dim(nerfpp::model::Volume::Bg)
                        });
                        let pp = pe.div_ceil(sh.k as usize) * sh.k as usize;
                        let col = |i: usize| -> usize {
                            if li == 0 || (li < c.netdepth && c.skip_before(li)) {
                                if i < pe {
                                    i
                                } else {
                                    pp + (i - pe)
                                }
                            } else {
                                i
                            }
                        };
                        let mut seen = vec![false; l.n_in as usize];
                        for o in 0..layer.n_out {
                            for i in 0..layer.n_in {
                                let got = w16[(l.w_off + o as u32 * l.n_in) as usize + col(i)];
                                let want = half::f16::from_f32(layer.weight[o * layer.n_in + i]);
                                assert_eq!(got, want, "{cfg} net {m}/{v} layer {li} W[{o}][{i}]");
                                seen[col(i)] = true;
                            }
                            for r in 0..sh.m {
                                let b = bias[(l.b_off + r * l.n_out) as usize + o];
                                assert_eq!(b, layer.bias[o], "{cfg} bias row {r}");
                            }
                        }
                        // Padding columns and rows are zero.
                        for o in 0..l.n_out as usize {
                            for (cix, s) in seen.iter().enumerate() {
                                let x = w16[l.w_off as usize + o * l.n_in as usize + cix];
                                if !*s || o >= layer.n_out {
                                    assert_eq!(x.to_f32(), 0.0, "{cfg} padding at [{o}][{cix}]");
                                } else if x.to_f32() != 0.0 {
                                    nonzero += 1;
                                }
                            }
                        }
                    }
                }
            }
            assert!(
                nonzero > model.n_params() / 2,
                "{cfg}: the weights are there"
            );
        }
    }
}

#[test]
fn selection_falls_back_to_portable_and_forcing_coopmat_is_a_clear_error() {
    let Some(ctx) = gpu() else { return };
    let model = Model::load(&fixture("nerfnet_tiny.safetensors")).expect("model");
    let auto_coop = auto_shape(ctx.info()).is_ok();
    let auto = Renderer::new(&ctx, &model, &RenderOptions::default()).expect("auto");
    assert_eq!(
        auto.coopmat_shape().is_some(),
        auto_coop,
        "{}",
        auto.mlp_path()
    );
    // Without a cooperative-matrix path: the layered MLP where it is the driver's default
    // (Mesa ≥ 26 llvmpipe), else the fused portable kernel.
    let fallback = if MlpChoice::Auto.layered(ctx.info()) {
        "layered"
    } else {
        "portable"
    };
    if !auto_coop {
        assert!(auto.mlp_path().starts_with(fallback), "{}", auto.mlp_path());
    }
    if choose_shape(ctx.info()).is_none() {
        assert!(auto.mlp_path().starts_with(fallback), "{}", auto.mlp_path());
        let err = Renderer::new(
            &ctx,
            &model,
            &RenderOptions {
                mlp: MlpChoice::Coopmat,
                ..Default::default()
            },
        )
        .err()
        .expect("coopmat must fail without the extension");
        assert!(
            matches!(&err, nerfpp::nerf::RenderError::Setting { setting: nerfpp::nerf::Setting::Mlp, value, why }
                if value == "coopmat" && why.contains(&ctx.info().name)),
            "{err}"
        );
    }
    assert_no_validation_errors(&ctx);
}

/// On a device with a usable shape (Mesa 26 lavapipe through `.ci/mesa-next`, an NVIDIA GPU
/// through `.ci/gpu-check`): coopmat forward vs portable and vs the fp16-storage twin on the oracle
/// rays, the fp16 budget of the issue (mean symmetric relative error ≤ 1e-2, rgb max ≤ 2e-3).
#[test]
fn coopmat_forward_matches_portable_within_the_fp16_budget() {
    let Some(ctx) = gpu() else { return };
    if !has_coopmat(&ctx, "coopmat forward agreement") {
        return;
    }
    for cfg in ["tiny", "paper"] {
        let oracle = load_json(&format!("oracle_{cfg}.json"));
        let model = Model::load(&fixture(&format!("nerfnet_{cfg}.safetensors"))).expect("model");
        let rays = oracle_rays(&oracle);
        let run = |mlp, all_levels| {
            let o = RenderOptions {
                mlp,
                all_levels,
                ..Default::default()
            };
            Renderer::new(&ctx, &model, &o)
                .expect("renderer")
                .render(&rays, &o)
                .expect("renders")
        };
        let (p, c) = (
            run(MlpChoice::Portable, true),
            run(MlpChoice::Coopmat, true),
        );
        // The coarse level σ-only (what render and eval run): the same last level, exactly.
        let last = run(MlpChoice::Coopmat, false);
        assert_eq!(last.levels.len(), 1);
        assert_eq!(
            &last.levels[0],
            c.levels.last().unwrap(),
            "{cfg}: coopmat last level"
        );
        let twin16 = nerfpp::reference::render::render_storage(
            &model,
            &rays,
            NumericMode::Official,
            nerfpp::reference::mlp_fwd::Storage::F16,
        )
        .expect("twin");
        for m in 0..2 {
            let (a, b) = (flat3(&c.levels[m].rgb), flat3(&p.levels[m].rgb));
            let max = max_abs(&a, &b);
            let msre = mean_sym_rel(&a, &b);
            let t16 = max_abs(&a, &flat3(&twin16.levels[m].rgb));
            eprintln!("coopmat {cfg} L{m}: vs portable max {max:.2e} msre {msre:.2e}; vs fp16 twin {t16:.2e}");
            assert!(
                max <= 2e-3 && msre <= 1e-2,
                "{cfg} L{m}: {max:.2e} / {msre:.2e}"
            );
            assert!(a.iter().all(|x| x.is_finite()));
        }
    }
    assert_no_validation_errors(&ctx);
}

/// The trainer refreshes the fp16 arena from the fp32 one through `source_map`: every element
/// must copy exactly the float `pack` put there, and padding must map to nothing.
#[test]
fn fp16_source_map_reproduces_the_packed_arena() {
    for cfg in ["tiny", "paper"] {
        let model = Model::load(&fixture(&format!("nerfnet_{cfg}.safetensors"))).expect("model");
        let (arena, _) = nerfpp::nerf::params::pack(&model).expect("fp32 arena");
        let flat: Vec<f32> = arena.iter().flatten().copied().collect();
        for sh in ARENA_SHAPES {
            let (w16, bias, nets) = pack(&model, sh).expect("fp16 arena");
            let (map, map_bias, map_nets) =
                nerfpp::nerf::coopmat::source_map(&model, sh).expect("map");
            assert_eq!(map.len(), w16.len());
            assert!(
                map_bias == bias && map_nets == nets,
                "{cfg} {sh}: same layout"
            );
            // The kernel's twin packs the same arena through the map.
            let twin = nerfpp::reference::pack_f16::pack_f16(&flat, &map);
            assert!(
                twin.iter()
                    .zip(&w16)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{cfg} {sh}: pack_f16's twin differs from the packed arena"
            );
            let mut copied = 0;
            for (e, (&src, w)) in map.iter().zip(&w16).enumerate() {
                if src == u32::MAX {
                    assert_eq!(w.to_f32(), 0.0, "{cfg} {sh}: padding element {e}");
                } else {
                    let want = half::f16::from_f32(flat[src as usize]);
                    assert_eq!(w.to_bits(), want.to_bits(), "{cfg} {sh}: element {e}");
                    copied += 1;
                }
            }
            assert!(
                copied > model.n_params() / 2,
                "{cfg} {sh}: the weights are mapped"
            );
        }
    }
}
