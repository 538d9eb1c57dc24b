//! A checked render job (`nerf::job`): every frame rendered with approximations checks itself
//! against exact rays and falls back where its bound breaks the budget. Measured here against
//! separate exact renders of every frame, on a path built to defeat a first-frames probe: it
//! starts looking up into the empty sky of the built-in scene and turns onto the object.

mod common;
use common::*;
use nerfpp::model::Model;
use nerfpp::nerf::fast::Knobs;
use nerfpp::nerf::{job, RenderOptions, Renderer};
use nerfpp::scene::dataset::View;
use nerfpp::scene::geometry::{look_at, pinhole};

/// The official-trained model of the built-in scene (bundled beside the demo model).
fn official_model() -> Model {
    let path = demo_model_path().with_file_name("official_synth96_tiny.safetensors");
    Model::load(&path).expect("the official-trained model")
}

/// `n` frames of `w`x`h` on the built-in scene's path radius: the first look straight up (the
/// sky, nothing near), the last at the object, the target swept between them.
pub fn turning_path(n: usize, w: usize, h: usize) -> Vec<View> {
    let f = 0.75 * w as f64;
    let k = pinhole(f, f, w as f64 / 2.0, h as f64 / 2.0);
    (0..n)
        .map(|i| {
            let t = i as f64 / (n - 1).max(1) as f64;
            let a = 0.4 + 0.8 * t;
            let pos = [0.7 * a.cos(), -0.1, 0.7 * a.sin()];
            // Up is −y in this scene.
            let sky = [pos[0] * 0.9, -1.5, pos[2] * 0.9];
            let s = (t * 1.6).min(1.0);
            let target = [
                sky[0] * (1.0 - s),
                sky[1] * (1.0 - s) + 0.05 * s,
                sky[2] * (1.0 - s),
            ];
            View::without_image(
                format!("{i:04}"),
                w,
                h,
                k,
                look_at(pos, target, [0.0, -1.0, 0.0]),
            )
        })
        .collect()
}

fn options(model: &Model) -> RenderOptions {
    RenderOptions {
        all_levels: false,
        numeric: model.numeric_mode(),
        background: model.config.background.is_nerf(),
        ..RenderOptions::default()
    }
}

fn measured(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    nerfpp::metrics::psnr(a, b, None).expect("same size")
}

/// An aggressive set: coarse termination, high emptiness thresholds, the density lattice and
/// few importance samples — it errs on frames with content and little where there is none.
fn aggressive() -> Knobs {
    Knobs {
        early_stop: 0.05,
        segment: 4,
        empty_below: 0.5,
        empty_below_bg: 8.0,
        empty_grid: 32,
        coarse_lattice: true,
        adaptive: 8.0,
        pixel_interp: 0.0,
    }
}

/// The set the probe usually picks on the official-trained model's test views: early stop,
/// the grids, per-ray importance counts at 32 (it errs on a few silhouette pixels).
fn usual() -> Knobs {
    Knobs::from_flags(
        "--early-stop 0.01 --segment 8 --empty-below 0.1 --empty-below-bg 2 --empty-grid 32 --adaptive-samples 32",
    )
    .expect("flags")
}

#[test]
fn every_kept_frame_holds_the_budget_against_a_separate_exact_render() {
    let Some(gpu) = gpu() else { return };
    let model = official_model();
    let base = options(&model);
    let mut r = Renderer::new(&gpu, &model, &base).expect("renderer");
    let views = turning_path(10, 64, 48);
    let cams: Vec<_> = views.iter().map(|v| v.camera()).collect();
    // The exact frames, and what the aggressive set gives on each (the truth the checks are
    // measured against).
    let exact: Vec<Vec<[f64; 3]>> = cams
        .iter()
        .map(|c| {
            r.render(&c.rays(1e-4), &base)
                .expect("exact")
                .levels
                .remove(0)
                .rgb
        })
        .collect();
    let fast: Vec<f64> = cams
        .iter()
        .zip(&exact)
        .map(|(c, e)| {
            measured(
                &r.render(&c.rays(1e-4), &aggressive().apply(&base))
                    .expect("fast")
                    .levels
                    .remove(0)
                    .rgb,
                e,
            )
        })
        .collect();
    // The budget between the frames' own errors (their median), so that the path has frames
    // on both sides of it, whatever the platform's arithmetic.
    let mut sorted = fast.clone();
    sorted.sort_by(f64::total_cmp);
    let budget = sorted[sorted.len() / 2];
    eprintln!("aggressive set, PSNR to exact per frame: {fast:.2?}; budget {budget:.2} dB");
    assert!(
        sorted[0] + 3.0 < sorted[sorted.len() - 1],
        "the path's frames differ in error: {fast:.2?}"
    );
    let plan = job::Plan {
        chain: vec![job::Rung::new(aggressive(), 1.0), job::Rung::exact()],
        min_psnr: budget,
        z: nerfpp::nerf::check::Z_95,
        check_rays: Some(512),
    };
    let mut records = Vec::new();
    for (i, cam) in cams.iter().enumerate() {
        let frame = job::Frame {
            camera: cam,
            min_depth: 1e-4,
            index: i,
            name: "frame",
        };
        let (mut out, rec) =
            job::render_frame(&mut r, &frame, &base, &plan, &|_, _| {}).expect("checked frame");
        let kept = out.levels.remove(0).rgb;
        let truth = measured(&kept, &exact[i]);
        let first = rec.attempts[0]
            .estimate
            .expect("the approximate try has a check");
        eprintln!(
            "frame {i}: measured {:.2} dB, estimated {:.2} dB (bound {:.2}), kept {} ({:.1} ms check, {:.1} ms frame)",
            fast[i],
            first.psnr,
            first.psnr_lower,
            rec.flags,
            1e3 * rec.check_seconds,
            1e3 * rec.seconds
        );
        // The estimate is within 1 dB of the frame's measured PSNR to exact.
        assert!(
            (first.psnr - fast[i]).abs() <= 1.0,
            "frame {i}: estimated {:.2} dB, measured {:.2} dB",
            first.psnr,
            fast[i]
        );
        if rec.fell_back {
            // Rendered again exactly: the exact render, bit for bit.
            assert_eq!(
                kept, exact[i],
                "frame {i}: a fallback to exact is the exact render"
            );
            assert!(first.psnr_lower < budget);
        } else {
            // Kept: its bound held, and so does the measured error.
            assert!(first.psnr_lower >= budget);
            assert!(
                truth >= budget,
                "frame {i}: kept at {truth:.2} dB, under the {budget:.2} dB budget"
            );
        }
        records.push(rec);
    }
    let s = job::summarise(&records, budget, nerfpp::nerf::check::Z_95);
    assert!(
        s.fell_back >= 1 && s.fell_back < records.len(),
        "some frames fall back, not all: {s:?}"
    );
    // The first frames (the sky) keep the fast set: a first-frames probe would have seen only
    // them.
    assert!(
        !records[0].fell_back,
        "the sky frame keeps the aggressive set"
    );
    assert!(records.last().expect("frames").fell_back || fast[fast.len() - 1] >= budget);
}

/// `--pixel-interp`: the two-pass render (the lattice, then the pixels whose neighbourhood is
/// not smooth) is the twin applied to the full render with the same knobs, bit for bit in
/// every per-ray output, and traces fewer rays; on a frame with content the default tolerance
/// keeps the exact render's interpolation above the default budget.
#[test]
fn an_interpolated_frame_is_its_twin_of_the_full_render() {
    use nerfpp::nerf::pixel_interp::{interpolate, lattice, DEFAULT_TOL};
    let Some(gpu) = gpu() else { return };
    let model = official_model();
    let base = options(&model);
    let mut r = Renderer::new(&gpu, &model, &base).expect("renderer");
    let cam = turning_path(3, 48, 36)[2].camera();
    let (w, h) = (cam.width, cam.height);
    let exact = r.render(&cam.rays(1e-4), &base).expect("exact");
    for k in [Knobs::exact(), usual()] {
        let full = r.render(&cam.rays(1e-4), &k.apply(&base)).expect("full");
        let (out, traced) = k
            .interpolated(DEFAULT_TOL)
            .render(&mut r, &cam, 1e-4, &base, &|_, _| {})
            .expect("interpolated");
        let (twin, twin_traced) = interpolate(&full.levels[0], w, h, DEFAULT_TOL);
        assert_eq!(out.levels.len(), 1);
        assert_eq!(out.levels[0], twin, "{}: the render is its twin", k.flags());
        assert_eq!(traced, twin_traced);
        assert!(
            traced > lattice(w, h).len() && traced < w * h,
            "{}: {traced} of {} rays traced",
            k.flags(),
            w * h
        );
        assert!(out.mlp_evals_per_ray() < full.mlp_evals_per_ray());
        let psnr = measured(&out.levels[0].rgb, &exact.levels[0].rgb);
        eprintln!(
            "{}: {traced} of {} rays, {:.1} → {:.1} MLP evaluations per pixel, {psnr:.2} dB to exact",
            k.flags(),
            w * h,
            full.mlp_evals_per_ray(),
            out.mlp_evals_per_ray()
        );
        if k == Knobs::exact() {
            assert!(psnr >= nerfpp::nerf::fast::DEFAULT_MIN_PSNR, "{psnr:.2} dB");
        }
    }
}

#[test]
fn a_plan_of_the_exact_render_alone_is_the_exact_render_without_a_check() {
    let Some(gpu) = gpu() else { return };
    let model = official_model();
    let base = options(&model);
    let mut r = Renderer::new(&gpu, &model, &base).expect("renderer");
    let cam = turning_path(3, 32, 24)[2].camera();
    let plan = job::Plan {
        chain: vec![job::Rung::exact()],
        min_psnr: 45.0,
        z: nerfpp::nerf::check::Z_95,
        check_rays: None,
    };
    let frame = job::Frame {
        camera: &cam,
        min_depth: 1e-4,
        index: 0,
        name: "view",
    };
    let (out, rec) = job::render_frame(&mut r, &frame, &base, &plan, &|_, _| {}).expect("frame");
    let exact = r.render(&cam.rays(1e-4), &base).expect("exact");
    assert_eq!(out.levels[0].rgb, exact.levels[0].rgb);
    assert!(rec.estimate.is_none() && !rec.fell_back && rec.check_seconds == 0.0);
}

#[test]
fn render_fast_records_every_frames_check_and_a_time_budget_is_taken() {
    if gpu().is_none() {
        return;
    }
    let root = tmp_dir("job", "cli");
    let data = root.join("scene");
    synth_scene(&data, (24, 18), (1, 1, 4), 3);
    // The path's frames each get a record: knobs, estimate and bound, seconds, check seconds.
    let out = root.join("fast");
    let o = render_path_cmd(&data, &out)
        .args(["--fast", "--min-psnr", "30"])
        .output()
        .expect("runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("render.json")).expect("render.json"))
            .expect("json");
    let frames = j["frames"].as_array().expect("per-frame records");
    // The sets leave out half the MLP work or more at a 30 dB budget: the probe picks one,
    // and the per-frame checks run.
    assert_ne!(j["fast"]["chosen_flags"], "exact", "{}", j["fast"]);
    assert_eq!(frames.len(), 4, "{j}");
    for f in frames {
        assert!(
            f["name"].is_string()
                && f["flags"].is_string()
                && f["seconds"].as_f64().is_some()
                && f["check_seconds"].as_f64().is_some(),
            "{f}"
        );
        if let Some(e) = f["estimate"].as_object() {
            let (p, lo) = (
                e["psnr"].as_f64().expect("psnr"),
                e["psnr_lower"].as_f64().expect("bound"),
            );
            assert!(lo <= p && lo >= 30.0, "kept frames hold the budget: {f}");
        }
    }
    assert_eq!(j["checked"]["frames"], 4);
    // The first frame tries the probe's set interpolated first (nerf::job::chain).
    assert!(
        frames[0]["attempts"][0]["flags"]
            .as_str()
            .is_some_and(|f| f.contains("--pixel-interp 0.08")),
        "{}",
        frames[0]
    );
    // --pixel-interp alone: no probe, every frame interpolated and checked, none falling back.
    let out = root.join("interp");
    let o = render_path_cmd(&data, &out)
        .args(["--pixel-interp", "0.05"])
        .output()
        .expect("runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("render.json")).expect("render.json"))
            .expect("json");
    assert!(j["fast"].is_null(), "{j}");
    // The job's knobs are the set its frames start with, interpolation included.
    assert_eq!(
        j["knobs"]["pixel_interp"].as_f64(),
        Some(0.05f32 as f64),
        "{}",
        j["knobs"]
    );
    for f in j["frames"].as_array().expect("per-frame records") {
        assert_eq!(f["flags"], "--pixel-interp 0.05", "{f}");
        assert!(f["estimate"]["psnr"].as_f64().is_some(), "{f}");
        assert!(f["attempts"][0]["rays_traced"].as_u64().expect("traced") < 24 * 18);
    }
    let o = render_path_cmd(&data, &root.join("bad-tol"))
        .args(["--pixel-interp", "2"])
        .output()
        .expect("runs");
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("[0, 1]"));
    assert!(j["checked"]["guarantee"]
        .as_str()
        .expect("words")
        .contains("99 %"));
    // A time budget: taken, and every frame still reports what it cost in error.
    let out = root.join("timed");
    let o = render_path_cmd(&data, &out)
        .args(["--seconds-per-frame", "100"])
        .output()
        .expect("runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--seconds-per-frame 100"), "{err}");
    // 100 s a frame fits the exact render: nothing approximated, nothing to check.
    assert!(err.contains("--seconds-per-frame 100: exact"), "{err}");
    let o = render_path_cmd(&data, &root.join("bad"))
        .args(["--seconds-per-frame", "0"])
        .output()
        .expect("runs");
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("positive"));
    let _ = std::fs::remove_dir_all(&root);
}

/// The study of the check (`CheckDesign::simulate`, `examples/check_coverage.rs`) draws its
/// checks from one full exact render: it is the job's own check only where a check's exact
/// rays render as the full frame's pixels, bit for bit. Checked on a frame with content at
/// the size the study ran at, with the set that errs most (its first draws are imprecise, so
/// a second draw joins them).
#[test]
fn a_simulated_check_is_the_jobs_check_on_a_rendered_frame() {
    let Some(gpu) = gpu() else { return };
    let model = official_model();
    let base = options(&model);
    let mut r = Renderer::new(&gpu, &model, &base).expect("renderer");
    let cam = turning_path(3, 96, 72)[2].camera();
    let exact = r
        .render(&cam.rays(1e-4), &base)
        .expect("exact")
        .levels
        .remove(0)
        .rgb;
    // The aggressive set's error is spread (its first draws suffice); the probe's usual set
    // errs on a few silhouette pixels (they do not).
    let mut grown = 0;
    for k in [aggressive(), usual()] {
        let out = r.render(&cam.rays(1e-4), &k.apply(&base)).expect("fast");
        let plan = job::Plan {
            chain: vec![job::Rung::new(k, 1.7), job::Rung::exact()],
            min_psnr: 45.0,
            z: nerfpp::nerf::check::BOUND_Z,
            check_rays: None,
        };
        for index in 0..4 {
            let frame = job::Frame {
                camera: &cam,
                min_depth: 1e-4,
                index,
                name: "frame",
            };
            let got = job::check(
                &mut r,
                &frame,
                &base,
                &plan,
                &out,
                cam.width * cam.height,
                0,
            )
            .expect("check");
            let want = nerfpp::nerf::check::CheckDesign::default().simulate(
                (cam.width, cam.height),
                &out.levels[0],
                &exact,
                plan.chain[0].speedup,
                plan.z,
                index as u64,
            );
            assert_eq!(got, want, "{}: check {index}", k.flags());
            grown += usize::from(got.rays > nerfpp::nerf::check::MIN_CHECK_RAYS);
        }
    }
    assert!(grown > 0, "a second draw joined some of the checks");
}
