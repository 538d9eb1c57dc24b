//! The GPU forward pipeline (portable fp32) against the official implementation's numbers and
//! against the f64 CPU twin.

mod common;
use common::*;
use nerfpp::model::Model;
use nerfpp::nerf::{RenderOptions, Renderer};

fn check(cfg: &str, opts: RenderOptions) {
    let Some(ctx) = gpu() else { return };
    let oracle = load_json(&format!("oracle_{cfg}.json"));
    let model = Model::load(&fixture(&format!("nerfnet_{cfg}.safetensors"))).expect("model loads");
    let rays = oracle_rays(&oracle);
    let mut r = Renderer::new(&ctx, &model, &opts).expect("renderer");
    let out = r
        .render(
            &rays,
            &RenderOptions {
                debug: true,
                ..opts.clone()
            },
        )
        .expect("renders");
    for (m, level) in out.levels.iter().enumerate() {
        assert_level_matches(
            &format!(
                "gpu {cfg} L{m} (tile {} rays, mlp {}x{} unrolled by {})",
                opts.tile_rays, opts.mlp_spt, opts.mlp_acc, opts.mlp_unroll
            ),
            level,
            &oracle["levels"][m],
            1e-4,
            1e-4,
        );
    }
    let twin = nerfpp::reference::render::render(&model, &rays).expect("twin renders");
    for (m, (g, t)) in out.levels.iter().zip(&twin.levels).enumerate() {
        let e = max_abs(&flat3(&g.rgb), &flat3(&t.rgb));
        eprintln!("gpu vs twin {cfg} L{m}: rgb max |Δ| {e:.3e}");
        assert!(e <= 1e-4, "gpu vs f64 twin {cfg} L{m}: rgb {e:.3e}");
    }
    drop(r);
    assert_no_validation_errors(&ctx);
}

#[test]
fn gpu_matches_official_tiny() {
    check("tiny", RenderOptions::default());
}

#[test]
fn gpu_matches_official_paper() {
    check("paper", RenderOptions::default());
}

#[test]
fn tiling_does_not_change_results() {
    // Ray tiles of 7 (a partial last tile), 64 and 33; other MLP tile shapes (samples x vec4
    // output blocks x inputs per unrolled chunk; 0 = the driver's default): the same numbers.
    // The tiny net's inputs are 39 (fg position), 52 (bg), 64, 256 (remap) + 15 (view) and 32
    // wide, so at 5 most layers also run the remainder loop; 1 x 16 by 4 is the GPU default.
    // (Mesa 26's default shape, 4 x 8 unrolled by 8, is what the tests above run there.)
    for (tile_rays, mlp_spt, mlp_acc, mlp_unroll) in [
        (7, 1, 1, 0),
        (64, 3, 2, 0),
        (33, 5, 8, 1),
        (64, 3, 2, 5),
        (64, 1, 4, 4),
    ] {
        check(
            "tiny",
            RenderOptions {
                tile_rays,
                mlp_spt,
                mlp_acc,
                mlp_unroll,
                ..Default::default()
            },
        );
    }
}

#[test]
fn bad_mlp_option_is_a_clear_error() {
    let Some(ctx) = gpu() else { return };
    let model = Model::load(&fixture("nerfnet_tiny.safetensors")).expect("model loads");
    use nerfpp::nerf::{RenderError, Setting};
    let bad = |o: RenderOptions| Renderer::new(&ctx, &model, &o).err().expect("rejected");
    for (err, want) in [
        (
            bad(RenderOptions {
                mlp_spt: 9,
                ..Default::default()
            }),
            (Setting::MlpSpt, "9", "1..=8"),
        ),
        (
            bad(RenderOptions {
                mlp_acc: 9,
                ..Default::default()
            }),
            (Setting::MlpAcc, "9", "1..=8"),
        ),
        (
            bad(RenderOptions {
                mlp_unroll: 17,
                ..Default::default()
            }),
            (Setting::MlpUnroll, "17", "1..=16"),
        ),
    ] {
        assert!(
            matches!(&err, RenderError::Setting { setting, value, why }
                if *setting == want.0 && value == want.1 && why.contains(want.2)),
            "{err}"
        );
    }
    assert_no_validation_errors(&ctx);
}

/// The GPU inverted-sphere mapping (official arithmetic) against the official values.
/// Well-conditioned points (the official f32 result agrees with its own f64 result to 1e-6, an
/// order below the tolerance): within 1e-5 of the official f32. Ill-conditioned points (|o| → 1
/// with the ray leaving the sphere: `o × p_sphere` is rounding residue, and the official f32
/// result is itself up to 6e-3 off its f64 result, see the oracle README) are rounding noise in
/// any f32 port of the official formula: they must be finite here, and their distance to the f64
/// truth is printed. Accuracy there is the robust mapping's job (stable axis `o × d`).
#[test]
fn gpu_sphere_mapping_matches_official_where_finite() {
    let Some(ctx) = gpu() else { return };
    let sv = load_json("sphere_vectors.json");
    let depths = vec1(&sv["depths"]);
    let mut items = Vec::new();
    let mut want = Vec::new();
    let mut rejected = 0;
    for case in sv["cases"].as_array().expect("cases") {
        let f = &case["f32"];
        let o = vec1(&f["ray_o"]);
        let d = vec1(&f["ray_d"]);
        if f["intersect_sphere"].is_null() {
            // The official code raises for these rays; nerfpp rejects them up front, naming the ray.
            let rays = nerfpp::rays::Rays {
                origin: vec![[o[0] as f32, o[1] as f32, o[2] as f32]],
                dir: vec![[d[0] as f32, d[1] as f32, d[2] as f32]],
                min_depth: vec![1e-4],
            };
            let e = nerfpp::nerf::check_rays(&rays).expect_err("rejected");
            assert!(
                e.to_string().contains("ray 0") && e.to_string().contains("unit sphere"),
                "{e}"
            );
            rejected += 1;
            continue;
        }
        for (k, &z) in depths.iter().enumerate() {
            items.push((
                [o[0] as f32, o[1] as f32, o[2] as f32],
                [d[0] as f32, d[1] as f32, d[2] as f32],
                z as f32,
            ));
            want.push((
                case["id"].as_u64().expect("id"),
                z,
                vec1(&f["pts"][k]),
                vec1(&case["f64"]["pts"][k]),
            ));
        }
    }
    let got = nerfpp::nerf::renderer::bg_points(&ctx, &items, nerfpp::model::NumericMode::Official)
        .expect("bg_points");
    let (mut well, mut ill, mut worst_well, mut failures) = (0, 0, 0.0f64, Vec::new());
    for (g, (id, z, w32, w64)) in got.iter().zip(&want) {
        if w32.iter().chain(w64).any(|v| !v.is_finite()) {
            continue;
        }
        let g64: Vec<f64> = g.iter().map(|v| *v as f64).collect();
        let official_err = max_abs(w32, w64);
        if official_err <= 1e-6 {
            well += 1;
            let e = max_abs(&g64, w32);
            worst_well = worst_well.max(e);
            if e > 1e-5 {
                failures.push(format!(
                    "case {id}, 1/r = {z}: |gpu − official f32| = {e:.2e}"
                ));
            }
        } else {
            ill += 1;
            if !g64.iter().all(|v| v.is_finite()) {
                failures.push(format!(
                    "case {id}, 1/r = {z}: non-finite {g:?} where the official value is finite"
                ));
            }
            eprintln!("  ill-conditioned case {id}, 1/r = {z}: |gpu − f64| = {:.2e}, |official f32 − f64| = {official_err:.2e}", max_abs(&g64, w64));
        }
    }
    eprintln!("bg_points: {well} well-conditioned points (worst |Δ| {worst_well:.2e}), {ill} ill-conditioned, {rejected} rays rejected as the official code raises");
    assert_eq!(
        rejected, 2,
        "official f32 intersect_sphere raises for cases 194 and 195"
    );
    assert!(
        failures.is_empty(),
        "{} failures:\n{}",
        failures.len(),
        failures.join("\n")
    );
    assert!(well > 1300, "{well} well-conditioned points checked");
    // The robust mapping against its twin at the same well-conditioned points (f32 kernel,
    // f64 twin; where the official f32 mapping is within 1e-6 of f64, as above) whose chord
    // distance m = |o × d|/|d| is at most 0.999: the robust rotation angle asin(m) − asin(m/r)
    // amplifies f32 rounding of m by 1/√(1 − m²), 22x there. (Near-tangent rays from origins
    // near the sphere, m ≈ 0.99997, are off by up to 4e-5 in x', y', z' — see
    // docs/ARCHITECTURE.md "Robust mode".)
    let robust =
        nerfpp::nerf::renderer::bg_points(&ctx, &items, nerfpp::model::NumericMode::Robust)
            .expect("bg_points");
    let (mut worst_robust, mut compared, mut near_tangent) = (0.0f64, 0, 0);
    for ((g, (o, d, z)), (_, _, w32, w64)) in robust.iter().zip(&items).zip(&want) {
        let finite = w32.iter().chain(w64).all(|v| v.is_finite());
        let to64 = |v: &[f32; 3]| v.map(f64::from);
        let m = nerfpp::reference::norm(nerfpp::reference::cross(to64(o), to64(d)))
            / nerfpp::reference::norm(to64(d));
        if !finite || max_abs(w32, w64) > 1e-6 || m > 0.999 {
            near_tangent += usize::from(finite && max_abs(w32, w64) <= 1e-6);
            continue;
        }
        let twin = nerfpp::reference::bg_points::bg_point(to64(o), to64(d), *z as f64, true);
        let g64: Vec<f64> = g.iter().map(|v| *v as f64).collect();
        worst_robust = worst_robust.max(max_abs(&g64, &twin));
        compared += 1;
    }
    eprintln!("bg_points robust: worst |gpu − twin| {worst_robust:.2e} over {compared} points ({near_tangent} near-tangent left out)");
    assert!(
        compared + near_tangent == well && compared > 1300,
        "{compared} points compared"
    );
    assert!(
        worst_robust < 1e-5,
        "robust bg_points: |gpu − twin| = {worst_robust:.2e}"
    );
    assert_no_validation_errors(&ctx);
}

/// The background-pdf knob: `Mirrored` is the official path (equal to the default official
/// render); `Correct` changes only the fine level's background samples, which then equal the
/// twin's `sample_pdf` over the level-0 background weights in ascending-bin order.
#[test]
fn bg_pdf_knob_draws_from_the_correctly_ordered_weights() {
    use nerfpp::nerf::BgPdf;
    use nerfpp::reference::sample;
    let Some(ctx) = gpu() else { return };
    let oracle = load_json("oracle_tiny.json");
    let model = Model::load(&fixture("nerfnet_tiny.safetensors")).expect("model loads");
    let rays = oracle_rays(&oracle);
    let render = |bg_pdf| {
        let o = RenderOptions {
            debug: true,
            bg_pdf,
            ..Default::default()
        };
        Renderer::new(&ctx, &model, &o)
            .expect("renderer")
            .render(&rays, &o)
            .expect("renders")
    };
    let (def, mir, cor) = (
        render(None),
        render(Some(BgPdf::Mirrored)),
        render(Some(BgPdf::Correct)),
    );
    assert_eq!(def.levels[1].bg_z_vals, mir.levels[1].bg_z_vals);
    assert_eq!(def.levels[1].rgb, mir.levels[1].rgb);
    assert_eq!(def.levels[0].bg_weights, cor.levels[0].bg_weights);
    assert_eq!(def.levels[1].fg_z_vals, cor.levels[1].fg_z_vals);
    let n1 = model.config.cascade_samples[1];
    let u: Vec<f64> = sample::torch_linspace_f32(0.0, 1.0, n1)
        .into_iter()
        .map(f64::from)
        .collect();
    let mut worst = 0.0f64;
    let mut moved = 0usize;
    for r in 0..rays.len() {
        let z0 = &cor.levels[0].bg_z_vals[r];
        let mut w: Vec<f64> = cor.levels[0].bg_weights[r].clone();
        w.reverse(); // the official bg_weights are near → far; bins ascend in 1/r
        let want = sample::sorted_union(
            z0,
            &sample::sample_pdf(&sample::midpoints(z0), &w[1..w.len() - 1], &u),
        );
        let got = &cor.levels[1].bg_z_vals[r];
        worst = got
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b).abs())
            .fold(worst, f64::max);
        if got != &mir.levels[1].bg_z_vals[r] {
            moved += 1;
        }
    }
    eprintln!(
        "correct bg pdf: max |Δz| vs twin sample_pdf {worst:.2e}; {moved}/{} rays' samples moved",
        rays.len()
    );
    assert!(worst <= 1e-5, "correct-pdf samples vs twin: {worst:.2e}");
    assert!(
        moved > rays.len() / 2,
        "the correct pdf must move the samples of most rays"
    );
    assert_no_validation_errors(&ctx);
}

/// Frames streamed through one tile pipeline (tiles crossing frame boundaries, an empty frame)
/// give each frame exactly what a render of that frame alone gives, in order.
#[test]
fn streamed_frames_equal_single_renders() {
    let Some(ctx) = gpu() else { return };
    let oracle = load_json("oracle_tiny.json");
    let model = Model::load(&fixture("nerfnet_tiny.safetensors")).expect("model loads");
    let rays = oracle_rays(&oracle);
    let parts = [(0, 37), (37, 37), (37, 42), (42, 64)];
    let opts = RenderOptions {
        tile_rays: 16,
        ..Default::default()
    };
    let mut r = Renderer::new(&ctx, &model, &opts).expect("renderer");
    let mut got = Vec::new();
    r.render_frames(
        parts.iter().map(|&(a, b)| Ok(rays.slice(a, b))),
        &opts,
        &|_, _, _| {},
        &mut |f, out| {
            got.push((f, out));
            Ok(())
        },
    )
    .expect("streams");
    assert_eq!(
        got.iter().map(|g| g.0).collect::<Vec<_>>(),
        vec![0, 1, 2, 3]
    );
    for ((a, b), (_, out)) in parts.iter().zip(&got) {
        let single = r.render(&rays.slice(*a, *b), &opts).expect("renders");
        for m in 0..2 {
            assert_eq!(
                out.levels[m].rgb, single.levels[m].rgb,
                "frame {a}..{b} L{m}"
            );
            assert_eq!(out.levels[m].bg_lambda, single.levels[m].bg_lambda);
        }
    }
    assert_no_validation_errors(&ctx);
}

/// `all_levels: false` (what render, eval and camera paths use) leaves out the coarse level's
/// colour branch: it must return exactly the last level of a full render, in both numeric modes
/// and with the background left out too, and nothing else.
#[test]
fn last_level_only_equals_the_full_renders_last_level() {
    let Some(ctx) = gpu() else { return };
    let oracle = load_json("oracle_tiny.json");
    let model = Model::load(&fixture("nerfnet_tiny.safetensors")).expect("model loads");
    let rays = oracle_rays(&oracle);
    for numeric in [
        nerfpp::model::NumericMode::Official,
        nerfpp::model::NumericMode::Robust,
    ] {
        for background in [true, false] {
            let full = RenderOptions {
                numeric,
                background,
                debug: true,
                ..Default::default()
            };
            let mut r = Renderer::new(&ctx, &model, &full).expect("renderer");
            let all = r.render(&rays, &full).expect("renders");
            let last = r
                .render(
                    &rays,
                    &RenderOptions {
                        all_levels: false,
                        ..full.clone()
                    },
                )
                .expect("renders");
            assert_eq!(all.levels.len(), 2);
            assert_eq!(last.levels.len(), 1, "only the last level is returned");
            assert_eq!(
                &last.levels[0],
                all.levels.last().unwrap(),
                "{numeric:?}, background {background}: last level differs"
            );
            // The coarse level's colour is real in the full render (so the test can fail).
            assert!(all.levels[0]
                .rgb
                .iter()
                .any(|p| p.iter().any(|&c| c > 1e-3)));
        }
    }
    assert_no_validation_errors(&ctx);
}

/// `spent_below: ε` leaves out the last level's background behind a spent foreground. On the
/// bundled model's view of the built-in scene (the object fills part of the frame): every output
/// moves by less than ε, the foreground outputs not at all, and some rays really were skipped
/// (their background is exactly 0, which no exact render gives them).
#[test]
fn skipping_spent_rays_changes_outputs_by_less_than_the_threshold() {
    let Some(ctx) = gpu() else { return };
    let model = Model::load(&demo_model_path()).expect("demo model");
    let scene = nerfpp::scene::synth::cameras(&nerfpp::scene::synth::SynthOptions::default());
    let view = &scene.splits["camera_path"][0];
    let rays = view.camera().rays(1e-4);
    let exact = RenderOptions {
        numeric: model.numeric_mode(),
        all_levels: false,
        ..Default::default()
    };
    let mut r = Renderer::new(&ctx, &model, &exact).expect("renderer");
    let a = r.render(&rays, &exact).expect("renders").levels.remove(0);
    // (The tiny demo model is nowhere quite opaque: no ray has bg_lambda < 1e-3, about 5 % have
    // < 1e-2 and 18 % < 0.1.)
    for eps in [1e-2f32, 0.1] {
        let o = RenderOptions {
            spent_below: eps,
            ..exact.clone()
        };
        let b = r.render(&rays, &o).expect("renders").levels.remove(0);
        let e = eps as f64;
        assert_eq!(a.fg_rgb, b.fg_rgb, "foreground untouched");
        assert_eq!(a.fg_depth, b.fg_depth);
        assert_eq!(a.bg_lambda, b.bg_lambda);
        for (what, x, y) in [
            ("rgb", flat3(&a.rgb), flat3(&b.rgb)),
            ("bg_rgb", flat3(&a.bg_rgb), flat3(&b.bg_rgb)),
            ("bg_depth", a.bg_depth.clone(), b.bg_depth.clone()),
        ] {
            let d = max_abs(&x, &y);
            assert!(d < e, "spent_below {eps}: {what} moved by {d:.2e}");
        }
        let skipped = (0..a.n_rays)
            .filter(|&i| b.bg_rgb[i] == [0.0; 3] && a.bg_rgb[i] != [0.0; 3])
            .count();
        eprintln!(
            "spent_below {eps}: {skipped} of {} rays skipped; rgb max |Δ| {:.2e}",
            a.n_rays,
            max_abs(&flat3(&a.rgb), &flat3(&b.rgb))
        );
        if eps >= 0.1 {
            assert!(skipped > 0, "spent_below {eps}: no ray was left out");
        }
    }
    // Out-of-range thresholds are a clear error.
    let bad = RenderOptions {
        spent_below: 1.5,
        ..exact.clone()
    };
    let err = Renderer::new(&ctx, &model, &bad).err().expect("rejected");
    assert!(
        matches!(&err, nerfpp::nerf::RenderError::Setting { setting: nerfpp::nerf::Setting::SpentBelow, value, .. } if value == "1.5"),
        "{err}"
    );
    drop(r);
    assert_no_validation_errors(&ctx);
}
