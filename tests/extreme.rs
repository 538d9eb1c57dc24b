//! Stiff and extreme cases (`extreme.json`, produced by the official code): `official` mode equals
//! the official outputs wherever those are finite; `robust` mode is finite everywhere, keeps
//! weights in [0, 1] summing to ≤ 1 + 1e-6, and agrees with the f64 twin.

mod common;
use common::*;
use nerfpp::model::{Model, NumericMode};
use nerfpp::nerf::{RenderOptions, Renderer};
use nerfpp::output::LevelOutput;
use nerfpp::rays::Rays;

/// The per-case weight modification described in `extreme.json`.
fn model_for(case: &str) -> Model {
    let mut m = Model::load(&fixture("nerfnet_tiny.safetensors")).expect("tiny loads");
    let edit = |m: &mut Model, f: &dyn Fn(&mut f32, bool)| {
        for level in &mut m.levels {
            for net in [&mut level.fg, &mut level.bg] {
                net.sigma.weight.iter_mut().for_each(|w| f(w, false));
                net.sigma.bias.iter_mut().for_each(|b| f(b, true));
            }
        }
    };
    match case {
        "sigma_x1e4" | "tangent_o_0.99_sigma_x1e4" => edit(&mut m, &|v, _| *v *= 1e4),
        "zero_density" => edit(&mut m, &|v, _| *v = 0.0),
        "sigma_inf" => edit(&mut m, &|v, is_bias| {
            *v = if is_bias { f32::INFINITY } else { 0.0 }
        }),
        _ => {}
    }
    m
}

/// The cases robust mode renders (the rays nerfpp accepts): name, rays, model.
fn robust_cases() -> Vec<(String, Rays, Model)> {
    let ex = load_json("extreme.json");
    ex["cases"]
        .as_array()
        .expect("cases")
        .iter()
        .filter_map(|case| {
            let name = case["name"].as_str().expect("name");
            let rays = rays_of(case);
            nerfpp::nerf::check_rays(&rays)
                .is_ok()
                .then(|| (name.to_string(), rays, model_for(name)))
        })
        .collect()
}

fn rays_of(case: &serde_json::Value) -> Rays {
    json_rays(case, 1e-4)
}

fn render(
    ctx: &nerfpp::gpu::Context,
    model: &Model,
    rays: &Rays,
    numeric: NumericMode,
) -> Vec<LevelOutput> {
    let opts = RenderOptions {
        debug: true,
        numeric,
        ..Default::default()
    };
    let mut r = Renderer::new(ctx, model, &opts).expect("renderer");
    r.render_unchecked(rays, &opts).expect("renders").levels
}

/// Wherever the official b is finite: |a − b| ≤ tol (absolute), or with `rel`,
/// |a − b| ≤ max(tol·|b|, 1e-6) — relative with an absolute floor, since a depth that is a sum of
/// tiny weights (a tangent ray's short foreground) is not meaningful to 1e-4 relative.
/// Returns the worst error.
fn finite_match(what: &str, a: &[f64], b: &[f64], tol: f64, rel: bool) -> f64 {
    let mut worst = 0.0f64;
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        if !y.is_finite() {
            continue;
        }
        let e = if rel {
            (x - y).abs() / (y.abs() * tol).max(1e-6) * tol
        } else {
            (x - y).abs()
        };
        assert!(e <= tol, "{what}[{i}]: {x} vs official {y} (err {e:.2e})");
        worst = worst.max(e);
    }
    worst
}

/// Cases whose camera sits within 1e-6 of the sphere: there the official float32 inverted-sphere
/// points are rounding residue (`o × p_sphere` cancels; the oracle's sphere_vectors cases 187/188
/// show the official f32 result up to 6e-3 off its own f64 result), so background outputs are
/// compared for finiteness only and their deviation is printed; everything the background mapping
/// does not touch (fg outputs and weights, bg_lambda) must match.
const NOISY_BG: &[&str] = &["tangent_o_0.999999", "far_less_than_near"];

#[test]
fn official_mode_equals_official_outputs_where_finite() {
    let Some(ctx) = gpu() else { return };
    let ex = load_json("extreme.json");
    for case in ex["cases"].as_array().expect("cases") {
        let name = case["name"].as_str().expect("name");
        let rays = rays_of(case);
        if case.get("exception").is_some() || name == "camera_on_or_outside_sphere" {
            // The official code raises (or silently samples behind the camera): nerfpp rejects
            // these batches up front, naming the ray.
            let e = nerfpp::nerf::check_rays(&rays).expect_err("rejected");
            assert!(e.to_string().contains("ray 0"), "{name}: {e}");
            continue;
        }
        nerfpp::nerf::check_rays(&rays).unwrap_or_else(|e| panic!("{name}: {e}"));
        if case["levels"][0].get("rgb").is_none() {
            continue; // `baseline` stores no arrays: it is oracle_tiny.json, checked by forward_oracle
        }
        let got = render(&ctx, &model_for(name), &rays, NumericMode::Official);
        let mut report = Vec::new();
        for (m, (g, w)) in got
            .iter()
            .zip(case["levels"].as_array().expect("levels"))
            .enumerate()
        {
            let tag = |k: &str| format!("{name} L{m} {k}");
            let mut worst = finite_match(
                &tag("fg_rgb"),
                &flat3(&g.fg_rgb),
                &flat3(&vec3(&w["fg_rgb"])),
                1e-4,
                false,
            );
            worst = worst.max(finite_match(
                &tag("bg_lambda"),
                &g.bg_lambda,
                &vec1(&w["bg_lambda"]),
                1e-4,
                false,
            ));
            finite_match(
                &tag("fg_depth"),
                &g.fg_depth,
                &vec1(&w["fg_depth"]),
                1e-4,
                true,
            );
            finite_match(
                &tag("fg_weights"),
                &flat2(&g.fg_weights),
                &flat2(&vec2(&w["fg_weights"])),
                1e-4,
                false,
            );
            if NOISY_BG.contains(&name) {
                for (k, gv, wv) in [
                    ("rgb", flat3(&g.rgb), flat3(&vec3(&w["rgb"]))),
                    ("bg_rgb", flat3(&g.bg_rgb), flat3(&vec3(&w["bg_rgb"]))),
                ] {
                    assert!(
                        gv.iter()
                            .zip(&wv)
                            .all(|(x, y)| !y.is_finite() || x.is_finite()),
                        "{}: non-finite where official is finite",
                        tag(k)
                    );
                    report.push(format!(
                        "L{m} {k} (bg rounding noise) {:.1e}",
                        max_abs(&gv, &wv)
                    ));
                }
                continue;
            }
            worst = worst.max(finite_match(
                &tag("rgb"),
                &flat3(&g.rgb),
                &flat3(&vec3(&w["rgb"])),
                1e-4,
                false,
            ));
            worst = worst.max(finite_match(
                &tag("bg_rgb"),
                &flat3(&g.bg_rgb),
                &flat3(&vec3(&w["bg_rgb"])),
                1e-4,
                false,
            ));
            finite_match(
                &tag("bg_depth"),
                &g.bg_depth,
                &vec1(&w["bg_depth"]),
                1e-4,
                true,
            );
            finite_match(
                &tag("bg_weights"),
                &flat2(&g.bg_weights),
                &flat2(&vec2(&w["bg_weights"])),
                1e-4,
                false,
            );
            report.push(format!("L{m} colour {worst:.1e}"));
        }
        eprintln!("official {name}: {}", report.join(", "));
    }
    assert_no_validation_errors(&ctx);
}

fn assert_sane(what: &str, l: &LevelOutput) {
    let all = flat3(&l.rgb)
        .into_iter()
        .chain(flat3(&l.fg_rgb))
        .chain(flat3(&l.bg_rgb))
        .chain(l.fg_depth.clone())
        .chain(l.bg_depth.clone())
        .chain(l.bg_lambda.clone());
    for v in all {
        assert!(v.is_finite(), "{what}: non-finite output {v}");
    }
    for (r, (fw, bw)) in l.fg_weights.iter().zip(&l.bg_weights).enumerate() {
        for w in fw.iter().chain(bw) {
            assert!(
                w.is_finite() && (0.0..=1.0).contains(w),
                "{what} ray {r}: weight {w}"
            );
        }
        let (fs, bs): (f64, f64) = (fw.iter().sum(), bw.iter().sum());
        assert!(
            fs <= 1.0 + 1e-6 && bs <= 1.0 + 1e-6,
            "{what} ray {r}: weight sums {fs}, {bs}"
        );
        assert!(
            (fs + l.bg_lambda[r] - 1.0).abs() <= 1e-5,
            "{what} ray {r}: Σw_fg + bg_lambda = {}",
            fs + l.bg_lambda[r]
        );
        assert!(
            (0.0..=1.0 + 1e-6).contains(&l.bg_lambda[r]),
            "{what} ray {r}: bg_lambda {}",
            l.bg_lambda[r]
        );
    }
}

#[test]
fn robust_mode_is_finite_bounded_and_matches_the_twin() {
    let Some(ctx) = gpu() else { return };
    for (name, rays, model) in robust_cases() {
        let name = name.as_str();
        let got = render(&ctx, &model, &rays, NumericMode::Robust);
        let twin = nerfpp::reference::render::render_mode(&model, &rays, NumericMode::Robust)
            .expect("twin");
        for (m, (g, t)) in got.iter().zip(&twin.levels).enumerate() {
            assert_sane(&format!("robust {name} L{m}"), g);
            assert_sane(&format!("twin {name} L{m}"), t);
            let e = max_abs(&flat3(&g.rgb), &flat3(&t.rgb));
            let el = max_abs(&g.bg_lambda, &t.bg_lambda);
            eprintln!("robust {name} L{m}: gpu vs f64 twin rgb {e:.1e}, bg_lambda {el:.1e}");
            assert!(
                e <= 1e-4 && el <= 1e-4,
                "robust {name} L{m}: gpu vs twin rgb {e:.2e} bg_lambda {el:.2e}"
            );
        }
    }
    assert_no_validation_errors(&ctx);
}

/// `n` random rays from cameras inside the sphere (`generic`), and `n` rays cycling through the
/// edge classes (`edge`): camera at the centre, through the centre outward and inward, |o| → 1
/// looking out (far < near), tangent to the sphere, near the sphere.
fn random_and_edge_rays(seed: u64, n: usize) -> (Rays, Rays) {
    let mut rng = nerfpp::model::SplitMix64(seed);
    let mut u = || rng.next_f64() * 2.0 - 1.0;
    let (mut generic, mut edge) = (Rays::default(), Rays::default());
    let unit = |v: [f64; 3]| {
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        [v[0] / n, v[1] / n, v[2] / n]
    };
    let push = |rays: &mut Rays, o: [f64; 3], d: [f64; 3]| {
        rays.origin.push(o.map(|x| x as f32));
        rays.dir.push(d.map(|x| x as f32));
        rays.min_depth.push(1e-4);
    };
    for i in 0..n {
        let dir = unit([u(), u(), u()]);
        let r = 0.95 * u().abs().cbrt();
        let o = unit([u(), u(), u()]);
        let s = 0.5 + 1.5 * u().abs();
        push(&mut generic, o.map(|x| x * r), dir.map(|x| x * s));
        let (eo, ed): ([f64; 3], [f64; 3]) = match i % 6 {
            0 => ([0.0; 3], dir),
            1 => (o.map(|x| x * 0.5), o),
            2 => (o.map(|x| x * 0.5), o.map(|x| -x)),
            3 => (o.map(|x| x * 0.999999), o),
            4 => {
                let t = unit([
                    dir[1] * o[2] - dir[2] * o[1],
                    dir[2] * o[0] - dir[0] * o[2],
                    dir[0] * o[1] - dir[1] * o[0],
                ]);
                (o.map(|x| x * 0.99), t)
            }
            _ => (o.map(|x| x * 0.9999), dir),
        };
        push(&mut edge, eo, ed);
    }
    (generic, edge)
}

/// Random rays and cameras, including the edge classes (camera at the centre, rays through it,
/// tangent rays, |o| → 1 looking out, 1/r = 0): no NaN or Inf in robust mode; official mode too
/// on generic rays.
#[test]
fn property_no_nan_or_inf_over_random_and_edge_rays() {
    let Some(ctx) = gpu() else { return };
    let (generic, edge) = random_and_edge_rays(2024, 256);
    for name in ["baseline", "sigma_x1e4", "zero_density", "sigma_inf"] {
        let model = model_for(name);
        for (set, rays) in [("generic", &generic), ("edge", &edge)] {
            let got = render(&ctx, &model, rays, NumericMode::Robust);
            for (m, l) in got.iter().enumerate() {
                assert_sane(&format!("robust {name} {set} L{m}"), l);
            }
        }
        if name == "baseline" || name == "sigma_x1e4" {
            let got = render(&ctx, &model, &generic, NumericMode::Official);
            for (m, l) in got.iter().enumerate() {
                assert!(
                    flat3(&l.rgb)
                        .iter()
                        .chain(&l.bg_lambda)
                        .all(|v| v.is_finite()),
                    "official {name} generic L{m}: non-finite"
                );
            }
        }
    }
    assert_no_validation_errors(&ctx);
}

/// Every gradient tensor of a trainer (GPU) as f64, by official name.
fn gpu_grads(
    ctx: &nerfpp::gpu::Context,
    model: &Model,
    rays: &Rays,
    numeric: NumericMode,
) -> Vec<(String, Vec<f64>)> {
    let mut t =
        nerfpp::nerf::train_step::Trainer::with_numeric(ctx, model, numeric).expect("trainer");
    let target = vec![[0.5f32, 0.25, 0.75]; rays.len()];
    let losses = t.gradients(rays, &target, None).expect("gradients");
    assert!(losses.iter().all(|l| l.is_finite()), "losses {losses:?}");
    t.gradient_tensors()
        .expect("download")
        .named_tensors()
        .into_iter()
        .map(|(n, _, d)| (n, d.iter().map(|x| *x as f64).collect()))
        .collect()
}

fn twin_grads(model: &Model, rays: &Rays, numeric: NumericMode) -> Vec<(String, Vec<f64>)> {
    let target = vec![[0.5, 0.25, 0.75]; rays.len()];
    let g = nerfpp::reference::backward::level_grads_mode(model, rays, &target, numeric);
    let mut out = Vec::new();
    for (m, lg) in g.iter().enumerate() {
        for (name, _, v) in
            nerfpp::reference::backward::named_level_grads(&model.config, &model.levels[m], lg)
        {
            out.push((format!("net_{m}.{name}"), v.to_vec()));
        }
    }
    out
}

/// Robust mode's backward on every extreme case and stiff density: all GPU and twin gradients
/// finite, and the GPU equal to the f64 twin (relative 1e-3 per tensor, the training issue's
/// tolerance) wherever the twin's gradient is not zero. Cameras at |o| = 0.999999 are the
/// ill-conditioned class of the forward tests (1 − |o|² ≈ 2e-6 carries a few per cent of f32
/// rounding, so fp32 sample positions differ from f64 by ~2e-5): there only finiteness is
/// asserted and the error is printed.
#[test]
fn robust_gradients_are_finite_and_match_the_twin_on_extreme_cases() {
    let Some(ctx) = gpu() else { return };
    for (name, rays, model) in robust_cases() {
        let name = name.as_str();
        let gpu = gpu_grads(&ctx, &model, &rays, NumericMode::Robust);
        let twin = twin_grads(&model, &rays, NumericMode::Robust);
        let mut worst = (0.0f64, String::new());
        for (key, tv) in &twin {
            assert!(
                tv.iter().all(|x| x.is_finite()),
                "twin {name} {key}: non-finite"
            );
            let gv = &gpu.iter().find(|(n, _)| n == key).expect("tensor").1;
            assert!(
                gv.iter().all(|x| x.is_finite()),
                "GPU {name} {key}: non-finite gradient"
            );
            if tv.iter().all(|x| *x == 0.0) {
                assert!(
                    gv.iter().all(|x| *x == 0.0),
                    "{name} {key}: twin zero, GPU not"
                );
                continue;
            }
            let e = rel_l2(gv, tv);
            if e > worst.0 {
                worst = (e, key.clone());
            }
            if !name.contains("0.999999") {
                assert!(
                    e <= 1e-3,
                    "robust {name} {key}: GPU vs twin gradient rel {e:.2e}"
                );
            }
        }
        eprintln!(
            "robust backward {name}: worst GPU vs twin {:.1e} ({})",
            worst.0, worst.1
        );
    }
    assert_no_validation_errors(&ctx);
}

/// Random and edge-class rays (as in the forward property test) through the GPU backward in
/// robust mode, for every density variant: no NaN or Inf in any gradient.
#[test]
fn property_robust_gradients_are_finite_over_random_and_edge_rays() {
    let Some(ctx) = gpu() else { return };
    // Half generic, half edge-class rays, in one batch.
    let (generic, edge) = random_and_edge_rays(77, 96);
    let mut rays = generic;
    rays.origin.extend(edge.origin);
    rays.dir.extend(edge.dir);
    rays.min_depth.extend(edge.min_depth);
    for name in ["baseline", "sigma_x1e4", "zero_density", "sigma_inf"] {
        let model = model_for(name);
        for (key, g) in gpu_grads(&ctx, &model, &rays, NumericMode::Robust) {
            assert!(
                g.iter().all(|x| x.is_finite()),
                "robust {name} {key}: non-finite gradient"
            );
        }
    }
    assert_no_validation_errors(&ctx);
}
