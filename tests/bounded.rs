//! Bounded scenes (`background: none`): a model with no background networks, its foreground
//! composited over a constant colour. The model file's round trip, the GPU forward and
//! gradients against their f64 twins in both numeric modes, and the CLI: `train --background`,
//! `render --outputs bg` refused, `eval` and `bench` on such a model.

mod common;
use common::*;
use nerfpp::model::{Background, Model, NumericMode};
use nerfpp::nerf::train_step::Trainer;
use nerfpp::nerf::{MlpChoice, RenderOptions, Renderer};

const COLOUR: [f32; 3] = [0.2, 0.5, 0.9];

#[test]
fn a_bounded_model_round_trips_and_its_forward_and_gradients_match_their_twins() {
    let Some(ctx) = gpu() else { return };
    let (two, rays, target64, target) = oracle_batch();
    let mut model = two.clone();
    model.config.background = Background::Colour(COLOUR);
    // The file: the foreground's tensors only, the colour in the config.
    let dir = tmp_dir("bounded", "file");
    let path = dir.join("bounded.safetensors");
    model.save(&path).expect("save");
    let loaded = Model::load(&path).expect("load");
    assert_eq!(loaded.config, model.config);
    let names: Vec<String> = loaded
        .named_tensors()
        .into_iter()
        .map(|(n, _, _)| n)
        .collect();
    assert!(names.iter().all(|n| n.contains(".fg_net.")), "{names:?}");
    let fg_two: Vec<(String, Vec<f32>)> = two
        .named_tensors()
        .into_iter()
        .filter(|(n, _, _)| n.contains(".fg_net."))
        .map(|(n, _, d)| (n, d.to_vec()))
        .collect();
    let fg_loaded: Vec<(String, Vec<f32>)> = loaded
        .named_tensors()
        .into_iter()
        .map(|(n, _, d)| (n, d.to_vec()))
        .collect();
    assert!(fg_loaded == fg_two, "the foreground changed in the file");

    for mode in [NumericMode::Official, NumericMode::Robust] {
        // Forward: GPU vs twin; the twin's colour is fg + λ·colour, not the background net's.
        let opts = RenderOptions {
            numeric: mode,
            debug: true,
            mlp: MlpChoice::Portable,
            ..Default::default()
        };
        // The model with a background first: its buffers, freed, hold background samples that
        // the bounded render's may be allocated over.
        Renderer::new(&ctx, &two, &opts)
            .and_then(|mut r| r.render(&rays, &opts))
            .expect("the unbounded model renders");
        let mut r = Renderer::new(&ctx, &loaded, &opts).expect("renderer");
        let out = r.render(&rays, &opts).expect("renders");
        assert_no_background_samples(&out, &loaded.config, rays.len(), mode);
        let twin = nerfpp::reference::render::render_mode(&loaded, &rays, mode).expect("twin");
        let twin_two = nerfpp::reference::render::render_mode(&two, &rays, mode).expect("twin");
        for (m, (gl, tl)) in out.levels.iter().zip(&twin.levels).enumerate() {
            for (r, (rgb, (fg, lambda))) in tl
                .rgb
                .iter()
                .zip(tl.fg_rgb.iter().zip(&tl.bg_lambda))
                .enumerate()
            {
                for c in 0..3 {
                    let want = fg[c] + lambda * COLOUR[c] as f64;
                    assert!(
                        (rgb[c] - want).abs() < 1e-12,
                        "{mode:?} L{m} ray {r}: twin rgb {} vs fg + λ·colour {want}",
                        rgb[c]
                    );
                }
            }
            let e = max_abs(&flat3(&gl.rgb), &flat3(&tl.rgb));
            let e_fg = max_abs(&flat3(&gl.fg_rgb), &flat3(&tl.fg_rgb));
            let e_l = max_abs(&gl.bg_lambda, &tl.bg_lambda);
            eprintln!("bounded {mode:?} L{m}: GPU vs twin rgb {e:.2e}, fg {e_fg:.2e}, λ {e_l:.2e}");
            assert!(e <= 1e-4 && e_fg <= 1e-4 && e_l <= 1e-4, "{mode:?} L{m}");
            let apart = max_abs(&flat3(&tl.rgb), &flat3(&twin_two.levels[m].rgb));
            assert!(
                apart > 1e-2,
                "{mode:?} L{m}: the bounded render equals the two-volume one ({apart:.2e})"
            );
        }
        assert_eq!(
            out.mlp_evals.iter().map(|e| e[1]).sum::<u64>(),
            0,
            "{mode:?}: background samples were evaluated"
        );
        drop(r);

        // Gradients: GPU vs twin, foreground tensors only.
        let mut t =
            Trainer::with_options(&ctx, &loaded, mode, MlpChoice::Portable).expect("trainer");
        let losses = t.gradients(&rays, &target, None).expect("gradients");
        let named = named_gradients(&t);
        // No background records: the workspace is the foreground's alone.
        let mut t2 = Trainer::with_options(&ctx, &two, mode, MlpChoice::Portable).expect("trainer");
        t2.gradients(&rays, &target, None).expect("gradients");
        assert!(
            (t.workspace_bytes() as f64) < 0.6 * t2.workspace_bytes() as f64,
            "{mode:?}: bounded workspace {} B vs two volumes {} B",
            t.workspace_bytes(),
            t2.workspace_bytes()
        );
        drop(t2);
        assert!(named.iter().all(|(n, _)| n.contains(".fg_net.")));
        let twin = nerfpp::reference::backward::level_grads_mode(&loaded, &rays, &target64, mode);
        let worst = assert_grads_match_twin(
            &format!("bounded {mode:?}"),
            &loaded,
            &losses,
            &named,
            &twin,
        );
        eprintln!(
            "bounded {mode:?}: worst gradient error vs twin {:.2e} ({})",
            worst.0, worst.1
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert_no_validation_errors(&ctx);
}

#[test]
fn train_background_makes_a_bounded_run_that_render_eval_and_bench_take() {
    if gpu().is_none() {
        return;
    }
    let root = tmp_dir("bounded", "cli");
    synth_scene(&root.join("scene"), (16, 12), (4, 2, 2), 1);
    std::fs::write(
        root.join("cfg.json"),
        r#"{"model": {"netdepth": 2, "netwidth": 16, "max_freq_log2": 4, "max_freq_log2_viewdirs": 2, "cascade_samples": [8, 8], "skips": [4]}, "n_rand": 32, "eval_every": 0}"#,
    )
    .expect("cfg");
    let run = root.join("run");
    let train = |extra: &[&str]| {
        let mut c = nerfpp_cmd();
        c.arg("train")
            .arg("--data")
            .arg(root.join("scene"))
            .arg("--out")
            .arg(&run)
            .arg("--config")
            .arg(root.join("cfg.json"))
            .args(extra);
        c.output().expect("runs")
    };
    let bad = train(&["--iters", "2", "--background", "purple"]);
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("--background `purple`"), "{err}");
    let ok = train(&["--iters", "2", "--background", "black"]);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let model = run.join("model.safetensors");
    let m = Model::load(&model).expect("the run's model");
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("train.json")).expect("train.json"))
            .expect("JSON");
    assert_eq!(
        cfg["grid"]["res"], 64,
        "a bounded run trains with the grid by default"
    );
    assert_eq!(m.config.background, Background::Colour([0.0; 3]));
    assert!(m
        .named_tensors()
        .iter()
        .all(|(n, _, _)| n.contains(".fg_net.")));
    // A resumed run keeps its background; asking for another is refused.
    let other = train(&["--iters", "3", "--resume", "--background", "white"]);
    assert!(!other.status.success());
    let err = String::from_utf8_lossy(&other.stderr);
    assert!(err.contains("model"), "{err}");

    let render = |outputs: &str, out: &str| {
        nerfpp_cmd()
            .arg("render")
            .arg("--model")
            .arg(&model)
            .arg("--path")
            .arg(root.join("scene"))
            .arg("--split")
            .arg("camera_path")
            .args(["--outputs", outputs, "--out"])
            .arg(root.join(out))
            .output()
            .expect("runs")
    };
    let bg = render("rgb,bg", "with_bg");
    assert!(!bg.status.success());
    let err = String::from_utf8_lossy(&bg.stderr);
    assert!(
        err.contains("--outputs bg") && err.contains("bounded scene"),
        "{err}"
    );
    let fine = render("rgb,fg,bg_lambda", "frames");
    assert!(
        fine.status.success(),
        "{}",
        String::from_utf8_lossy(&fine.stderr)
    );
    let eval = nerfpp_cmd()
        .arg("eval")
        .arg("--model")
        .arg(&model)
        .arg("--data")
        .arg(root.join("scene"))
        .arg("--json")
        .arg(root.join("eval.json"))
        .output()
        .expect("runs");
    assert!(
        eval.status.success(),
        "{}",
        String::from_utf8_lossy(&eval.stderr)
    );
    let bench = nerfpp_cmd()
        .arg("bench")
        .arg("--model")
        .arg(&model)
        .args(["--rays", "64", "--repeats", "1", "--json"])
        .arg(root.join("bench.json"))
        .output()
        .expect("runs");
    assert!(
        bench.status.success(),
        "{}",
        String::from_utf8_lossy(&bench.stderr)
    );
    let _ = std::fs::remove_dir_all(&root);
}

/// A render with no background pass has no background samples: its debug depths and weights
/// are 0 (not whatever the device buffers held).
fn assert_no_background_samples(
    out: &nerfpp::output::RenderOutput,
    cfg: &nerfpp::model::ModelConfig,
    n: usize,
    mode: NumericMode,
) {
    for (m, l) in out.levels.iter().enumerate() {
        let rows = [&l.bg_z_vals, &l.bg_weights];
        assert!(
            rows.iter().all(|v| v.len() == n
                && v.iter()
                    .all(|r| r.len() == cfg.samples_at(m) && r.iter().all(|x| *x == 0.0))),
            "{mode:?} L{m}: a bounded scene's debug output has background samples"
        );
    }
}
