//! GPU gradients (fused forward with stored activations → composite_bwd → mlp_bwd → wgrad) and
//! the GPU Adam step against one official training iteration (`grad_tiny.json`) and the f64 twin.

mod common;
use common::*;
use nerfpp::model::Model;
use nerfpp::model::NumericMode;
use nerfpp::nerf::backward::BackwardTile;
use nerfpp::nerf::train_step::{AdamConfig, Trainer};
use nerfpp::nerf::MlpChoice;

fn as_vec(v: &serde_json::Value) -> Vec<f64> {
    if v.as_array()
        .expect("array")
        .first()
        .map(|x| x.is_array())
        .unwrap_or(false)
    {
        flat2(&vec2(v))
    } else {
        vec1(v)
    }
}

#[test]
fn gpu_gradients_and_adam_match_the_official_iteration() {
    let Some(ctx) = gpu() else { return };
    let g = load_json("grad_tiny.json");
    let model = Model::load(&fixture("nerfnet_tiny.safetensors")).expect("model");
    let f = |v: &[f64; 3]| [v[0] as f32, v[1] as f32, v[2] as f32];
    let rays = json_rays(&g["rays"], 1e-4);
    let target: Vec<[f32; 3]> = vec3(&g["rgb_target"]).iter().map(f).collect();
    // The fp32 kernels: the oracle's 1e-3 budget is not the fp16 path's.
    let mut t = Trainer::with_options(&ctx, &model, NumericMode::Official, MlpChoice::Portable)
        .expect("trainer");
    let losses = t.gradients(&rays, &target, None).expect("gradients");
    let grads = t.gradient_tensors().expect("download");
    let twin = nerfpp::reference::backward::level_grads(&model, &rays, &vec3(&g["rgb_target"]));
    let named: Vec<(String, Vec<f64>)> = grads
        .named_tensors()
        .into_iter()
        .map(|(n, _, d)| (n, d.iter().map(|x| *x as f64).collect()))
        .collect();
    for m in 0..2 {
        let want = &g["levels"][m];
        let loss = num(&want["loss"]);
        assert!(
            (losses[m] - loss).abs() / loss < 1e-5,
            "L{m} loss {} vs official {loss}",
            losses[m]
        );
        let twin_named = nerfpp::reference::backward::named_level_grads(
            &model.config,
            &model.levels[m],
            &twin[m],
        );
        let mut worst = (0.0f64, String::new());
        for (name, _, tw) in &twin_named {
            let key = format!("net_{m}.{name}");
            let gv = &named.iter().find(|(n, _)| *n == key).expect("tensor").1;
            let norm = gv.iter().map(|x| x * x).sum::<f64>().sqrt();
            let want_norm = num(&want["grad_l2_norm"][&key]);
            let e = (norm - want_norm).abs() / want_norm.max(1e-30);
            let et = rel_l2(gv, tw);
            if e.max(et) > worst.0 {
                worst = (e.max(et), key.clone());
            }
            assert!(
                e <= 1e-3,
                "{key}: GPU |grad| {norm:.6e} vs official {want_norm:.6e} (rel {e:.2e})"
            );
            assert!(et <= 1e-3, "{key}: GPU gradient vs f64 twin rel {et:.2e}");
            if let Some(full) = want["grad_full"].get(&key) {
                let e = rel_l2(gv, &as_vec(full));
                assert!(e <= 1e-3, "{key}: full gradient rel {e:.2e}");
            }
        }
        eprintln!(
            "GPU L{m}: loss {:.7} (official {loss:.7}); worst per-tensor error {:.2e} ({})",
            losses[m], worst.0, worst.1
        );
    }
    // One Adam step on the GPU equals the official parameters after the step.
    t.adam_step(&AdamConfig::default()).expect("adam");
    let after = t.model().expect("params");
    let after_named: Vec<(String, Vec<f64>)> = after
        .named_tensors()
        .into_iter()
        .map(|(n, _, d)| (n, d.iter().map(|x| *x as f64).collect()))
        .collect();
    let before_named: Vec<(String, Vec<f64>)> = model
        .named_tensors()
        .into_iter()
        .map(|(n, _, d)| (n, d.iter().map(|x| *x as f64).collect()))
        .collect();
    for m in 0..2 {
        let want = &g["levels"][m]["param_after_adam_step"];
        for (key, w) in want.as_object().expect("object") {
            let ours = &after_named
                .iter()
                .find(|(n, _)| n == key)
                .expect("tensor")
                .1;
            let before = &before_named
                .iter()
                .find(|(n, _)| n == key)
                .expect("tensor")
                .1;
            let w = as_vec(w);
            let step_ours: Vec<f64> = ours.iter().zip(before).map(|(a, b)| a - b).collect();
            let step_off: Vec<f64> = w.iter().zip(before).map(|(a, b)| a - b).collect();
            let e = rel_l2(&step_ours, &step_off);
            assert!(e <= 1e-3, "{key}: GPU Adam update rel {e:.2e}");
        }
    }
    drop(t);
    assert_no_validation_errors(&ctx);
}

/// The cooperative-matrix backward (mlp_bwd_coopmat + wgrad_coopmat: fp16 operands, fp32 sums)
/// against the portable kernels on the oracle's training batch, both levels, every tensor:
/// relative L2 error ≤ 1e-2 (the fp16 budget), finite everywhere; then one Adam step and a
/// second pass, so the fp16 weights are seen to follow the updated parameters (pack_f16). Runs where the device lists a usable
/// shape (Mesa 26 lavapipe through `.ci/mesa-next`, NVIDIA through `.ci/gpu-check`).
#[test]
fn coopmat_backward_matches_portable_within_the_fp16_budget() {
    let Some(ctx) = gpu() else { return };
    if !has_coopmat(&ctx, "coopmat backward agreement") {
        return;
    }
    let g = load_json("grad_tiny.json");
    let rays = json_rays(&g["rays"], 1e-4);
    let f = |v: &[f64; 3]| [v[0] as f32, v[1] as f32, v[2] as f32];
    let target: Vec<[f32; 3]> = vec3(&g["rgb_target"]).iter().map(f).collect();
    for cfg in ["tiny", "paper"] {
        let model = Model::load(&fixture(&format!("nerfnet_{cfg}.safetensors"))).expect("model");
        let grads = |mlp| {
            let mut t =
                Trainer::with_options(&ctx, &model, NumericMode::Official, mlp).expect("trainer");
            let rays = if cfg == "paper" {
                rays.slice(0, 16)
            } else {
                rays.clone()
            };
            let target = &target[..rays.len()];
            t.gradients(&rays, target, None).expect("gradients");
            let named: Vec<(String, Vec<f64>)> = t
                .gradient_tensors()
                .expect("download")
                .named_tensors()
                .into_iter()
                .map(|(n, _, d)| (n, d.iter().map(|x| *x as f64).collect()))
                .collect();
            t.adam_step(&AdamConfig::default()).expect("adam");
            let losses = t.gradients(&rays, target, None).expect("gradients");
            if let Some(w16) = t.coopmat_weights().expect("download") {
                // pack_f16 refreshed the fp16 arena from the stepped parameters, exactly.
                let shape = nerfpp::nerf::coopmat::choose_shape(ctx.info()).expect("shape");
                let stepped = t.model().expect("params");
                let (want, _, _) = nerfpp::nerf::coopmat::pack(&stepped, shape).expect("pack");
                let want: Vec<u16> = want.iter().map(|h| h.to_bits()).collect();
                // And its twin, from the stepped fp32 arena through the source map.
                let (arena, _) = nerfpp::nerf::params::pack(&stepped).expect("fp32 arena");
                let flat: Vec<f32> = arena.iter().flatten().copied().collect();
                let (map, _, _) = nerfpp::nerf::coopmat::source_map(&stepped, shape).expect("map");
                let twin: Vec<u16> = nerfpp::reference::pack_f16::pack_f16(&flat, &map)
                    .iter()
                    .map(|h| h.to_bits())
                    .collect();
                assert!(twin == w16, "{cfg}: pack_f16 differs from its twin");
                assert!(
                    w16 == want,
                    "{cfg}: the fp16 weights do not follow the Adam step"
                );
            }
            (losses, named)
        };
        let (lp, p) = grads(MlpChoice::Portable);
        let (lc, c) = grads(MlpChoice::Coopmat);
        // The forward kernels are the same; after one Adam step (≈ lr·sign(g) per parameter)
        // the parameters differ only where fp16 rounding flipped a tiny gradient's sign.
        for (a, b) in lp.iter().zip(&lc) {
            let e = (a - b).abs() / a;
            eprintln!("{cfg}: loss after one step {a:.7} portable, {b:.7} coopmat (rel {e:.1e})");
            assert!(e <= 1e-3, "{cfg}: losses after one Adam step {a} vs {b}");
        }
        let mut worst = (0.0f64, String::new());
        for ((name, a), (name_c, b)) in p.iter().zip(&c) {
            assert_eq!(name, name_c);
            assert!(b.iter().all(|x| x.is_finite()), "{cfg} {name}: non-finite");
            let e = rel_l2(b, a);
            if e > worst.0 {
                worst = (e, name.clone());
            }
            assert!(
                e <= 1e-2,
                "{cfg} {name}: coopmat vs portable rel L2 {e:.2e}"
            );
        }
        eprintln!(
            "coopmat backward {cfg}: worst per-tensor rel L2 {:.2e} ({})",
            worst.0, worst.1
        );
    }
    assert_no_validation_errors(&ctx);
}

/// A step recorded in chunks of rays (`--train-chunk`) gives the gradient of the whole step bit
/// for bit, and the same losses: the training sampling's random stream is keyed by the ray's
/// index in the step, the loss is the step's mean, the weight gradients' sample blocks end at
/// chunk boundaries and the chunks add up in order. Tiny (128 rays) at chunks of one quantum,
/// three (the last chunk partial) and the automatic one; paper (6 rays, a quantum of 2) at 2
/// and 4 rays (the last chunk partial).
/// Both portable backward tiles give the same gradient bit for bit, too.
/// Then the chunk's bad inputs: 0, not a multiple of the quantum, larger than the step.
#[test]
fn chunked_steps_give_the_whole_steps_gradient_bit_for_bit() {
    use nerfpp::nerf::train_step::TrainChunk;
    let Some(ctx) = gpu() else { return };
    // The oracle's rays four times over, so that tiny's quantum (32 rays) splits the step
    // into several chunks.
    let (rays, target) = oracle_training_batch(4);
    for (cfg, n) in [("tiny", rays.len()), ("paper", 6)] {
        let model = Model::load(&fixture(&format!("nerfnet_{cfg}.safetensors"))).expect("model");
        let rays = rays.slice(0, n);
        let target = &target[..n];
        let mut t = Trainer::with_options(&ctx, &model, NumericMode::Robust, MlpChoice::Auto)
            .expect("trainer");
        let q = t.chunk_quantum();
        let step = |t: &mut Trainer, chunk: TrainChunk| {
            t.set_chunk(chunk).expect("chunk");
            // The training sampling (perturbed depths, random u), so the stream's keying counts.
            let losses = t.gradients(&rays, target, Some(12345)).expect("gradients");
            let bits: Vec<u32> = t
                .gradient_tensors()
                .expect("download")
                .named_tensors()
                .into_iter()
                .flat_map(|(_, _, d)| d.iter().map(|x| x.to_bits()).collect::<Vec<_>>())
                .collect();
            (losses, bits)
        };
        let (whole_loss, whole) = step(&mut t, TrainChunk::Fixed(n));
        assert!(whole.iter().any(|b| *b != 0), "{cfg}: an all-zero gradient");
        let chunks: Vec<TrainChunk> = if cfg == "tiny" {
            assert!(q > 1 && n > 3 * q, "tiny's quantum {q} splits {n} rays");
            vec![
                TrainChunk::Fixed(q),
                TrainChunk::Fixed(3 * q),
                TrainChunk::Auto,
            ]
        } else {
            vec![TrainChunk::Fixed(q), TrainChunk::Fixed(2 * q)]
        };
        for c in chunks {
            let (loss, bits) = step(&mut t, c);
            assert_eq!(loss, whole_loss, "{cfg} at {c:?}: losses differ");
            let diff = bits.iter().zip(&whole).filter(|(a, b)| a != b).count();
            assert_eq!(
                diff,
                0,
                "{cfg} at {c:?}: {diff} of {} gradient values differ from the whole step's",
                whole.len()
            );
        }
        eprintln!("{cfg}: quantum {q} rays, chunked gradients bit-identical");
        // Every portable backward tile sums each gradient in the same order.
        let default = t.backward_tile();
        for tile in [BackwardTile::NARROW, BackwardTile::WIDE] {
            t.set_backward_tile(tile).expect("tile");
            let (loss, bits) = step(&mut t, TrainChunk::Fixed(n));
            assert_eq!(loss, whole_loss, "{cfg} at {tile:?}: losses differ");
            let diff = bits.iter().zip(&whole).filter(|(a, b)| a != b).count();
            assert_eq!(diff, 0, "{cfg} at {tile:?}: {diff} gradient values differ");
        }
        t.set_backward_tile(default).expect("tile");
        // A warm-up pass (other rays, another seed) leaves no trace in a fresh trainer: its
        // first step is the whole step's, and its automatic chunk is the one it had.
        let mut w = Trainer::with_options(&ctx, &model, NumericMode::Robust, MlpChoice::Auto)
            .expect("trainer");
        let auto = w.chunk_rays(usize::MAX);
        w.warm_up(&rays.slice(n / 2, n), &target[n / 2..], Some(999))
            .expect("warm-up");
        assert_eq!(w.chunk_rays(usize::MAX), auto, "{cfg}: the chunk moved");
        let (loss, bits) = step(&mut w, TrainChunk::Fixed(n));
        assert_eq!(loss, whole_loss, "{cfg} after a warm-up: losses differ");
        let diff = bits.iter().zip(&whole).filter(|(a, b)| a != b).count();
        assert_eq!(
            diff, 0,
            "{cfg} after a warm-up: {diff} gradient values differ"
        );
        // Bad chunks: clear errors naming the flag.
        let err = |c: usize, t: &mut Trainer| {
            let e = t
                .set_chunk(TrainChunk::Fixed(c))
                .and_then(|_| t.check_batch(n))
                .expect_err("a bad chunk");
            assert!(
                matches!(&e, nerfpp::nerf::RenderError::Setting { setting: nerfpp::nerf::Setting::TrainChunk, value, .. } if *value == c.to_string()),
                "{e}"
            );
            e.to_string()
        };
        let e0 = err(0, &mut t);
        assert!(e0.contains("train_chunk 0"), "{e0}");
        if q > 1 {
            let e = err(q + 1, &mut t);
            assert!(
                e.contains("multiple of") && e.contains(&format!("{}", 2 * q)),
                "{e}"
            );
        }
        let e = err(n + q, &mut t);
        assert!(
            e.contains("larger than") && e.contains(&format!("{n} rays")),
            "{e}"
        );
    }
    assert_no_validation_errors(&ctx);
}

/// Occupancy-guided training: the samples in clear cells get σ = 0, rgb = 0 and no forward or
/// backward MLP work. With every cell occupied the gradient is the grid-less one bit for bit
/// (and again after the grid is taken away); with a grid that clears cells at random it
/// matches the f64 twin (`level_grads_culled`) at the oracle's tolerance, and the forward
/// evaluated exactly the samples the twin did.
#[test]
fn occupancy_guided_gradients_match_their_twin_and_a_full_grid_changes_nothing() {
    use nerfpp::nerf::occupancy::Occupancy;
    let Some(ctx) = gpu() else { return };
    let (model, rays, target64, target) = oracle_batch();
    let levels = model.config.cascade_samples.len();
    let mut t =
        Trainer::with_options(&ctx, &model, NumericMode::Robust, MlpChoice::Auto).expect("trainer");
    let step = |t: &mut Trainer| {
        let losses = t.gradients(&rays, &target, None).expect("gradients");
        (losses, named_gradients(t))
    };
    let bits = |v: &[(String, Vec<f32>)]| -> Vec<u32> {
        v.iter()
            .flat_map(|(_, d)| d.iter().map(|x| x.to_bits()))
            .collect()
    };
    // The grid-less step on the same (portable) kernels the grid's steps take.
    let mut p = Trainer::with_options(&ctx, &model, NumericMode::Robust, MlpChoice::Portable)
        .expect("trainer");
    let (l0, g0) = step(&mut p);
    let res = 8;
    let full = Occupancy {
        res,
        sigma_below: [1.0; 2],
        levels: vec![vec![u32::MAX; Occupancy::words_per_level(res)]; levels],
        bg_levels: vec![vec![u32::MAX; Occupancy::bg_words_per_level(4)]; levels],
    };
    t.set_occupancy(Some(full)).expect("fits");
    let (l1, g1) = step(&mut t);
    assert_eq!(l1, l0, "a full grid changed the losses");
    assert!(bits(&g1) == bits(&g0), "a full grid changed the gradient");
    assert!((t.evaluated_share() - 1.0).abs() < 1e-12);
    // Cells cleared by a hash: about 40 % of a grid. One case clears cells of level 0's grids
    // only, one of level 1's only. (Where level 0 was culled, level 1 samples a pdf that is
    // flat to 1e-5 over the emptied bins, and fp32 sample placement there is ill-conditioned:
    // its gradients part from the f64 twin's by ~1e-2 though both cull the same samples. So
    // the first case checks level 0's gradients, the second both levels'.)
    for culled in 0..levels {
        let grid = hashed_grid(res, levels, culled);
        t.set_occupancy(Some(grid.clone())).expect("fits");
        let (l2, g2) = step(&mut t);
        let share = t.evaluated_share();
        let evaluated = t.evaluated().to_vec();
        let twin_fwd = nerfpp::reference::render::render_culled(
            &model,
            &rays,
            NumericMode::Robust,
            nerfpp::reference::mlp_fwd::Storage::F64,
            &nerfpp::reference::cull::Cull {
                grid: Some(&grid),
                segment: 1,
                ..Default::default()
            },
        )
        .expect("twin");
        assert_eq!(
            evaluated, twin_fwd.mlp_evals,
            "grid at level {culled}: samples evaluated per level and volume, GPU vs twin"
        );
        let left_out = evaluated[culled].iter().sum::<u64>() as f64
            / (2 * rays.len() * model.config.samples_at(culled)) as f64;
        assert!(
            left_out < 0.8,
            "level {culled}: the grid left out too little"
        );
        let twin = nerfpp::reference::backward::level_grads_culled(
            &model,
            &rays,
            &target64,
            NumericMode::Robust,
            Some(&grid),
        );
        // (Level 0 culled: its gradients only, see above.)
        let checked = if culled == 0 { 1 } else { levels };
        let worst = assert_grads_match_twin(
            &format!("grid at level {culled}"),
            &model,
            &l2,
            &g2,
            &twin[..checked],
        );
        eprintln!(
            "grid at level {culled}: {:.1} % of the step's samples evaluated; worst per-tensor error vs twin {:.2e} ({})",
            100.0 * share,
            worst.0,
            worst.1
        );
    }
    t.set_occupancy(None).expect("none");
    let (l3, g3) = step(&mut t);
    assert_eq!(l3, l0);
    assert!(
        bits(&g3) == bits(&g0),
        "the grid left a trace after it was taken away"
    );
    assert_no_validation_errors(&ctx);
}

/// Early ray termination in training (`Trainer::set_early_stop`): the last level's segments
/// behind a spent transmittance get no MLP work forward or backward. The samples evaluated
/// and the gradients match the f64 twin (`reference::backward::level_grads_cull`, whose
/// forward decides the segments as the renderer's twin does); switched off, the step is
/// bit-identical to one that never had it; bad settings are errors naming the flag.
#[test]
fn early_terminated_training_gradients_match_their_twin() {
    let Some(ctx) = gpu() else { return };
    let (model, rays, target64, target) = oracle_batch();
    let levels = model.config.cascade_samples.len();
    let named_grads = named_gradients;
    let (eps, segment) = (0.5f32, 4u32);
    for mode in [NumericMode::Official, NumericMode::Robust] {
        let mut t =
            Trainer::with_options(&ctx, &model, mode, MlpChoice::Portable).expect("trainer");
        let (l0, g0) = {
            let l = t.gradients(&rays, &target, None).expect("gradients");
            (l, named_grads(&t))
        };
        t.set_early_stop(eps, segment).expect("valid");
        let l1 = t.gradients(&rays, &target, None).expect("gradients");
        let g1 = named_grads(&t);
        let evaluated = t.evaluated().to_vec();
        let cull = nerfpp::reference::cull::Cull {
            stop_below: eps as f64,
            segment: segment as usize,
            ..Default::default()
        };
        let (twin_fwd, _) = nerfpp::reference::render::render_culled_flags(
            &model,
            &rays,
            mode,
            nerfpp::reference::mlp_fwd::Storage::F64,
            &cull,
        )
        .expect("twin");
        assert_eq!(
            evaluated, twin_fwd.mlp_evals,
            "{mode:?}: samples evaluated per level and volume, GPU vs twin"
        );
        let last = levels - 1;
        let full = (rays.len() * model.config.samples_at(last)) as u64;
        let left = evaluated[last].iter().sum::<u64>() as f64 / (2 * full) as f64;
        assert!(
            left < 0.9,
            "{mode:?}: early termination left out too little ({left:.2})"
        );
        assert!(evaluated[0] == [(rays.len() * model.config.samples_at(0)) as u64; 2]);
        assert_eq!(l1[0], l0[0], "{mode:?}: level 0 does not terminate early");
        let twin =
            nerfpp::reference::backward::level_grads_cull(&model, &rays, &target64, mode, &cull);
        let worst = assert_grads_match_twin(&format!("{mode:?}"), &model, &l1, &g1, &twin);
        eprintln!(
            "{mode:?}: early stop below {eps} in segments of {segment}: {:.1} % of the last level's samples evaluated; worst gradient error vs twin {:.2e} ({})",
            100.0 * left,
            worst.0,
            worst.1
        );
        t.set_early_stop(0.0, segment).expect("off");
        let l2 = t.gradients(&rays, &target, None).expect("gradients");
        assert_eq!(l2, l0);
        assert!(
            named_grads(&t) == g0,
            "{mode:?}: early stop left a trace when off"
        );
        use nerfpp::nerf::{RenderError, Setting};
        for (bad, seg, setting, value) in [
            (1.0, 4, Setting::StopBelow, "1"),
            (-0.1, 4, Setting::StopBelow, "-0.1"),
            (0.5, 0, Setting::Segment, "0"),
        ] {
            let e = t.set_early_stop(bad, seg).expect_err("bad");
            assert!(
                matches!(&e, RenderError::Setting { setting: s, value: v, .. } if *s == setting && v == value),
                "{e}"
            );
        }
    }
    assert_no_validation_errors(&ctx);
}

/// A grid whose level `culled` has about 40 % of its cells cleared by a hash (fg and bg), the
/// other levels full.
fn hashed_grid(res: u32, levels: usize, culled: usize) -> nerfpp::nerf::occupancy::Occupancy {
    use nerfpp::nerf::occupancy::Occupancy;
    let hashed = |words: usize, salt: u32| -> Vec<u32> {
        (0..words as u32)
            .map(|w| {
                (0..32).fold(0u32, |acc, b| {
                    let h = (w * 32 + b + salt)
                        .wrapping_mul(2_654_435_761)
                        .rotate_left(13);
                    acc | (u32::from(h % 10 < 6) << b)
                })
            })
            .collect()
    };
    let pick = |m: usize, words: usize, salt: u32| {
        if m == culled {
            hashed(words, salt)
        } else {
            vec![u32::MAX; words]
        }
    };
    Occupancy {
        res,
        sigma_below: [1.0; 2],
        levels: (0..levels)
            .map(|m| pick(m, Occupancy::words_per_level(res), 0))
            .collect(),
        bg_levels: (0..levels)
            .map(|m| pick(m, Occupancy::bg_words_per_level(4), 100))
            .collect(),
    }
}
