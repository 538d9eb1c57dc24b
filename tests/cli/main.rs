//! The `nerfpp` binary end to end: render-rays against the oracle, single-view render, and bad
//! input giving a clear error that names the file, never a panic.

#[path = "../common/mod.rs"]
mod common;

mod bench_demo;
mod bench_suite;
mod lavapipe;
use common::*;
use std::path::PathBuf;
use std::process::Command;

fn bin() -> Command {
    nerfpp_cmd()
}

fn tmp(name: &str) -> PathBuf {
    tmp_dir("cli", name)
}

/// Runs nerfpp with `args`, which must succeed; returns its stdout.
fn run_ok<S: AsRef<std::ffi::OsStr> + std::fmt::Debug>(args: &[S]) -> String {
    let out = bin().args(args).output().expect("runs");
    assert!(
        out.status.success(),
        "{args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn run_err(args: &[&str]) -> String {
    let out = bin().args(args).output().expect("runs");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "expected failure for {args:?}");
    assert!(!stderr.contains("panicked"), "panic for {args:?}: {stderr}");
    stderr
}

#[test]
fn render_rays_matches_the_oracle_and_documents_its_schema() {
    if gpu().is_none() {
        return;
    }
    let oracle = load_json("oracle_tiny.json");
    let dir = tmp("rr");
    let rays = dir.join("rays.json");
    let input = serde_json::json!({"ray_o": oracle["rays"]["ray_o"], "ray_d": oracle["rays"]["ray_d"], "min_depth": oracle["min_depth"]});
    std::fs::write(&rays, input.to_string()).expect("write rays");
    let model = fixture("nerfnet_tiny.safetensors");
    for debug in [false, true] {
        let out = dir.join(format!("out-{debug}.json"));
        let mut args = vec![
            "render-rays",
            "--model",
            model.to_str().expect("utf8"),
            "--rays",
            rays.to_str().expect("utf8"),
            "--out",
            out.to_str().expect("utf8"),
        ];
        if debug {
            args.push("--debug");
        }
        run_ok(&args);
        let got: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&out).expect("output")).expect("json");
        let levels = got["levels"].as_array().expect("levels");
        assert_eq!(levels.len(), 2);
        for (m, l) in levels.iter().enumerate() {
            for key in [
                "rgb",
                "fg_rgb",
                "bg_rgb",
                "fg_depth",
                "bg_depth",
                "bg_lambda",
            ] {
                assert!(l.get(key).is_some(), "level {m} lacks {key}");
            }
            assert_eq!(
                l.get("fg_z_vals").is_some(),
                debug,
                "debug arrays only with --debug"
            );
            let e = max_abs(
                &flat3(&vec3(&l["rgb"])),
                &flat3(&vec3(&oracle["levels"][m]["rgb"])),
            );
            assert!(e <= 1e-4, "level {m} rgb {e:.2e}");
            if debug {
                let e = max_rel(
                    &flat2(&vec2(&l["bg_z_vals"])),
                    &flat2(&vec2(&oracle["levels"][m]["bg_z_vals"])),
                    1e-3,
                );
                assert!(e <= 1e-4, "level {m} bg_z_vals {e:.2e}");
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn render_writes_a_png_of_the_requested_size() {
    if gpu().is_none() {
        return;
    }
    let dir = tmp("render");
    let (k, p, png) = (dir.join("K.txt"), dir.join("pose.txt"), dir.join("img.png"));
    std::fs::write(&k, "6 0 4 0\n0 6 3 0\n0 0 1 0\n0 0 0 1\n").expect("K");
    std::fs::write(&p, "1 0 0 0.1\n0 1 0 -0.2\n0 0 1 0.05\n0 0 0 1\n").expect("pose");
    // The view, then the leaving-out knobs on it, and their range checks.
    let args = |extra: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = [
            "render",
            "--model",
            fixture("nerfnet_tiny.safetensors").to_str().expect("utf8"),
            "--intrinsics",
            k.to_str().expect("utf8"),
            "--pose",
            p.to_str().expect("utf8"),
            "--width",
            "8",
            "--height",
            "6",
            "--out",
            png.to_str().expect("utf8"),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    for extra in [
        &[][..],
        &[
            "--empty-below",
            "0.5",
            "--empty-grid",
            "16",
            "--skip-spent",
            "0.05",
        ][..],
        &["--early-stop", "0.05", "--segment", "3"][..],
        &["--coarse-lattice", "--empty-grid", "8"][..],
        &["--adaptive-samples", "4", "--early-stop", "0.01"][..],
        // Other sample counts for the same weights.
        &["--samples", "8,12"][..],
        // The probe: every knob set on the view's rays, then the render with the winner.
        &["--fast", "--min-psnr", "30"][..],
    ] {
        run_ok(&args(extra));
        let img = image::open(&png).expect("png decodes").to_rgb8();
        assert_eq!((img.width(), img.height()), (8, 6));
    }
    for (extra, needle) in [
        (
            &["--empty-below", "1", "--empty-grid", "1000"][..],
            "--empty-grid 1000",
        ),
        (&["--empty-below=-1"][..], "--empty-below -1"),
        (&["--skip-spent", "2"][..], "--skip-spent 2"),
        (&["--early-stop", "1"][..], "--early-stop 1"),
        (
            &["--empty-below-bg", "1"][..],
            "--empty-below-bg 1: needs the foreground's threshold",
        ),
        (
            &["--empty-below", "0.5", "--empty-below-bg=-1"][..],
            "--empty-below-bg -1",
        ),
        (&["--early-stop=-0.1"][..], "--early-stop -0.1"),
        (&["--early-stop", "NaN"][..], "--early-stop NaN"),
        (
            &["--early-stop", "0.1", "--segment", "0"][..],
            "--segment 0",
        ),
        (&["--min-psnr", "0"][..], "--min-psnr 0"),
        (&["--fast", "--min-psnr", "NaN"][..], "--min-psnr NaN"),
        (&["--min-psnr=-5"][..], "--min-psnr -5"),
        (
            &["--coarse-lattice", "--empty-grid", "2"][..],
            "--empty-grid 2",
        ),
        (
            &["--samples", "8"][..],
            "--samples 8: the model has 2 cascade levels",
        ),
        (&["--adaptive-samples=-2"][..], "--adaptive-samples -2"),
        (&["--adaptive-samples", "NaN"][..], "--adaptive-samples NaN"),
        (&["--adaptive-samples", "inf"][..], "--adaptive-samples inf"),
        (
            &["--samples", "2,8"][..],
            "--samples 2,8: cascade_samples [2, 8]: every level needs at least 3",
        ),
        (
            &["--samples", "300,300"][..],
            "--samples 300,300: cascade_samples [300, 300]: 600 samples per ray, the kernels hold at most 512",
        ),
    ] {
        let a = args(extra);
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        let e = run_err(&a);
        assert!(e.contains(needle), "{extra:?}: {e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_input_is_a_clear_error_naming_the_file() {
    let dir = tmp("bad");
    let model = fixture("nerfnet_tiny.safetensors");
    let m = model.to_str().expect("utf8");
    let rays = dir.join("rays.json");
    let out = dir.join("out.json");
    let (r, o) = (rays.to_str().expect("utf8"), out.to_str().expect("utf8"));

    std::fs::write(&rays, r#"{"ray_o": [[0,0,0]]}"#).expect("write");
    let e = run_err(&["render-rays", "--model", m, "--rays", r, "--out", o]);
    assert!(
        e.contains("rays.json") && e.contains("ray_d") && e.contains("missing"),
        "{e}"
    );

    // The coarse level's density lattice computes no coarse colour: render-rays, which
    // returns every level, refuses it.
    std::fs::write(&rays, r#"{"ray_o": [[0,0,0]], "ray_d": [[1,0,0]]}"#).expect("write");
    let e = run_err(&[
        "render-rays",
        "--model",
        m,
        "--rays",
        r,
        "--out",
        o,
        "--coarse-lattice",
    ]);
    assert!(
        e.contains("--coarse-lattice") && e.contains("render-rays"),
        "{e}"
    );
    // --samples: the same weights at other sample counts, one per level.
    run_ok(&[
        "render-rays",
        "--model",
        m,
        "--rays",
        r,
        "--out",
        o,
        "--debug",
        "--samples",
        "5,7",
    ]);
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).expect("out")).expect("json");
    for (level, n) in [(0, 5), (1, 12)] {
        let z = j["levels"][level]["fg_z_vals"][0]
            .as_array()
            .expect("fg_z_vals");
        assert_eq!(z.len(), n, "level {level}");
    }

    std::fs::write(&rays, r#"{"ray_o": [[0,0,0]], "ray_d": [[1,0]]}"#).expect("write");
    let e = run_err(&["render-rays", "--model", m, "--rays", r, "--out", o]);
    assert!(e.contains("ray_d") && e.contains("entry 0"), "{e}");

    // Camera outside the sphere whose line crosses it: the official check lets it through.
    std::fs::write(
        &rays,
        r#"{"ray_o": [[0,0,0], [2,0,0]], "ray_d": [[1,0,0], [-1,0,0]]}"#,
    )
    .expect("write");
    let e = run_err(&["render-rays", "--model", m, "--rays", r, "--out", o]);
    assert!(
        e.contains("ray 1") && e.contains("outside the unit sphere"),
        "{e}"
    );

    std::fs::write(&rays, "not json").expect("write");
    let e = run_err(&["render-rays", "--model", m, "--rays", r, "--out", o]);
    assert!(e.contains("rays.json") && e.contains("not JSON"), "{e}");

    let e = run_err(&[
        "render-rays",
        "--model",
        "/nonexistent/m.safetensors",
        "--rays",
        r,
        "--out",
        o,
    ]);
    assert!(e.contains("/nonexistent/m.safetensors"), "{e}");
    // The cause once, not once from the message and again from the error chain.
    assert_eq!(e.matches("os error 2").count(), 1, "cause repeated: {e}");

    let _ = std::fs::remove_dir_all(&dir);
}

/// A bad camera file (`render --intrinsics/--pose`): a clear error naming the file and line.
#[test]
fn bad_camera_files_are_a_clear_error_naming_the_file() {
    let dir = tmp("bad_camera");
    let model = fixture("nerfnet_tiny.safetensors");
    let m = model.to_str().expect("utf8");
    let out = dir.join("out.json");
    let o = out.to_str().expect("utf8");
    let (k, p) = (dir.join("K.txt"), dir.join("pose.txt"));
    std::fs::write(&k, "6 0 4 0\n0 6 3 0\n0 0 1 0\n0 0 0 1\n").expect("K");
    std::fs::write(&p, "1 0 0 0\n0 1 x 0\n0 0 1 0\n0 0 0 1\n").expect("pose");
    let (ks, ps) = (k.to_str().expect("utf8"), p.to_str().expect("utf8"));
    let render = || {
        run_err(&[
            "render",
            "--model",
            m,
            "--intrinsics",
            ks,
            "--pose",
            ps,
            "--width",
            "4",
            "--height",
            "4",
            "--out",
            o,
        ])
    };
    let e = render();
    assert!(e.contains("pose.txt:2") && e.contains("`x`"), "{e}");
    std::fs::write(&p, "2 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n").expect("pose");
    let e = render();
    assert!(
        e.contains("pose.txt") && e.contains("not a rotation"),
        "{e}"
    );
    std::fs::write(&p, "1 0 0 0\n0 1 0 0\n0 0 1 0\n").expect("pose");
    let e = render();
    assert!(e.contains("expected 16 numbers"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn help_explains_every_command() {
    let out = bin().arg("--help").output().expect("runs");
    let text = String::from_utf8_lossy(&out.stdout);
    for c in ["info", "render-rays", "render", "bench"] {
        assert!(text.contains(c), "--help lists {c}");
    }
    let out = bin()
        .args(["render-rays", "--help"])
        .output()
        .expect("runs");
    assert!(String::from_utf8_lossy(&out.stdout).contains("min_depth"));
}

#[test]
fn info_names_the_driver_and_its_mlp_tile() {
    let Some(ctx) = gpu() else { return };
    let tile = nerfpp::nerf::MlpTile::default_for(ctx.info());
    drop(ctx);
    let text = run_ok(&["info"]);
    let want = format!(
        "portable MLP tile    {} samples x {} outputs, inputs unrolled by {}",
        tile.spt,
        4 * tile.acc,
        tile.unroll
    );
    assert!(text.contains("driver") && text.contains(&want), "{text}");
    // The path `--mlp auto` runs, named on every device.
    assert!(text.contains("MLP path (--mlp auto) "), "{text}");
}

/// `train --mlp coopmat` and `render --mlp coopmat` end to end with the validation layer on,
/// where the device lists a usable shape (CI's cooperative-matrix leg): `info` marks the shape
/// usable, the run records the coopmat gradient path and learns, and the trained model renders
/// on the coopmat forward. Elsewhere a skip, which NERFPP_REQUIRE_COOPMAT makes a failure.
#[test]
fn coopmat_train_and_render_through_the_cli() {
    let Some(ctx) = gpu() else { return };
    if !has_coopmat(&ctx, "train and render --mlp coopmat through the CLI") {
        return;
    }
    drop(ctx);
    assert!(run_ok(&["info"]).contains("usable"), "info marks the shape");
    let dir = tmp("coopmat");
    synth_scene(&dir.join("scene"), (16, 12), (4, 1, 0), 5);
    let cfg = dir.join("cfg.json");
    std::fs::write(
        &cfg,
        r#"{"model": {"netdepth": 2, "netwidth": 32, "max_freq_log2": 4, "max_freq_log2_viewdirs": 2, "cascade_samples": [8, 8], "skips": [4]}, "n_rand": 64, "eval_every": 0, "checkpoint_every": 100}"#,
    )
    .expect("config");
    let run = dir.join("run");
    let s = |p: &std::path::Path| p.to_str().expect("utf8").to_string();
    run_ok(&[
        "train".to_string(),
        "--data".into(),
        s(&dir.join("scene")),
        "--out".into(),
        s(&run),
        "--config".into(),
        s(&cfg),
        "--iters".into(),
        "8".into(),
        "--mlp".into(),
        "coopmat".into(),
    ]);
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("train.json")).expect("train.json"))
            .expect("json");
    let path = record["recorded"]["mlp"]
        .as_str()
        .unwrap_or_default()
        .to_string();
    assert!(
        path.starts_with("cooperative matrix"),
        "gradient path {path}"
    );
    let steps: Vec<Vec<f64>> = std::fs::read_to_string(run.join("metrics.jsonl"))
        .expect("metrics")
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).expect("json");
            v["loss"]
                .as_array()
                .expect("loss per level")
                .iter()
                .map(|x| x.as_f64().expect("loss"))
                .collect()
        })
        .collect();
    assert_eq!(steps.len(), 8);
    assert!(
        steps.iter().flatten().all(|l| l.is_finite() && *l > 0.0),
        "{steps:?}"
    );
    let (k, p, png) = (dir.join("K.txt"), dir.join("pose.txt"), dir.join("img.png"));
    std::fs::write(&k, "12 0 8 0\n0 12 6 0\n0 0 1 0\n0 0 0 1\n").expect("K");
    std::fs::write(&p, "1 0 0 0.1\n0 1 0 -0.2\n0 0 1 0.05\n0 0 0 1\n").expect("pose");
    let out = run_ok(&[
        "render".to_string(),
        "--model".into(),
        s(&run.join("model.safetensors")),
        "--intrinsics".into(),
        s(&k),
        "--pose".into(),
        s(&p),
        "--width".into(),
        "16".into(),
        "--height".into(),
        "12".into(),
        "--mlp".into(),
        "coopmat".into(),
        "--out".into(),
        s(&png),
    ]);
    let img = image::open(&png).expect("png").to_rgb8();
    assert_eq!(img.dimensions(), (16, 12), "{out}");
}
