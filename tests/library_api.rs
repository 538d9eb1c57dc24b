//! The render job through the library's API (`nerfpp::job`), as `examples/render_path_fast.rs`
//! calls it: the same frames as the command line's for the same settings, byte for byte, under
//! the same frames key; in the fast mode every frame checked within the budget.

#[path = "common/mod.rs"]
mod common;
#[path = "../examples/render_path_fast.rs"]
mod example;

use common::*;
use std::path::Path;

fn frame_bytes(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .expect("the frames' folder")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".png"))
        .map(|n| {
            let bytes = std::fs::read(dir.join(&n)).expect("a frame");
            (n, bytes)
        })
        .collect();
    v.sort();
    v
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).expect("a JSON file")).expect("JSON")
}

/// The CLI's and the library's runs of one job: the same frames, the same key, the same
/// per-frame knobs.
fn same_job(cli: &Path, lib: &Path, what: &str) {
    let (a, b) = (frame_bytes(cli), frame_bytes(lib));
    assert_eq!(a.len(), 6, "{what}: the CLI's frames");
    assert_eq!(
        a.iter().map(|f| &f.0).collect::<Vec<_>>(),
        b.iter().map(|f| &f.0).collect::<Vec<_>>(),
        "{what}: frame names"
    );
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        assert!(
            x == y,
            "{what}: frame {name} differs between the CLI and the library"
        );
    }
    let (ka, kb) = (
        json(&cli.join("frames.json")),
        json(&lib.join("frames.json")),
    );
    assert_eq!(ka["key"], kb["key"], "{what}: the frames key");
    let flags = |d: &Path| -> Vec<serde_json::Value> {
        json(&d.join("render.json"))["frames"]
            .as_array()
            .expect("frames")
            .iter()
            .map(|f| f["flags"].clone())
            .collect()
    };
    assert_eq!(flags(cli), flags(lib), "{what}: each frame's knobs");
}

#[test]
fn the_library_renders_the_clis_frames_and_checks_every_fast_frame() {
    let Some(ctx) = gpu() else { return };
    let dir = tmp_dir("api", "path");
    let (model, path) = example::built_in(&dir).expect("the built-in scene and model");

    // Exact: the example's call and `render --path`.
    let lib = dir.join("lib_exact");
    let done = example::run(&ctx, &model, &path, &lib, false).expect("the library's exact job");
    assert_eq!((done.rendered, done.skipped), (6, 0));
    assert!(done.checked.is_none(), "an exact job has no checks");
    let cli = dir.join("cli_exact");
    succeeds(render_path_cmd_with(&model, &path, &cli).env("NERFPP_VALIDATION", "1"));
    same_job(&cli, &lib, "exact");

    // A checked plan without a probe (knobs as given, interpolation, every frame checked).
    let lib = dir.join("lib_checked");
    let mut job = nerfpp::job::PathRender::new(&model, &path, &lib);
    job.tuning.early_stop = 0.01;
    job.pixel_interp = Some(0.05);
    let done = job
        .run(&ctx, &nerfpp::job::Quiet)
        .expect("the library's checked job");
    let (c, _) = done.checked.expect("a checked plan records its frames");
    assert_eq!(c.frames, 6);
    let cli = dir.join("cli_checked");
    succeeds(
        render_path_cmd_with(&model, &path, &cli)
            .args(["--early-stop", "0.01", "--pixel-interp", "0.05"])
            .env("NERFPP_VALIDATION", "1"),
    );
    same_job(&cli, &lib, "checked");

    // The fast mode: the probe's choice, every frame checked against exact pixels; a kept
    // approximate frame's 99 % bound holds the budget, any other frame fell back to exact.
    let lib = dir.join("lib_fast");
    let done = example::run(&ctx, &model, &path, &lib, true).expect("the library's fast job");
    let (c, _) = done.checked.expect("the fast mode checks its frames");
    assert_eq!(c.frames, 6);
    let frames = json(&lib.join("render.json"))["frames"].clone();
    for f in frames.as_array().expect("frames") {
        match f["estimate"]["psnr_lower"].as_f64() {
            Some(lower) => assert!(
                lower >= 45.0,
                "frame {}: bound {lower} under 45 dB",
                f["name"]
            ),
            None => assert_eq!(f["flags"], "exact", "frame {}: {f}", f["name"]),
        }
    }
    // A re-run keeps every frame (the same key), as the command line's would.
    let again = example::run(&ctx, &model, &path, &lib, true).expect("a re-run");
    assert_eq!((again.rendered, again.skipped), (0, 6));
}

/// The library's errors name settings by the library's names; the command line's, by flags.
#[test]
fn a_bad_setting_is_named_by_its_library_name() {
    let Some(ctx) = gpu() else { return };
    let dir = tmp_dir("api", "errors");
    let (model, path) = example::built_in(&dir).expect("the built-in scene and model");
    let mut job = nerfpp::job::PathRender::new(&model, &path, dir.join("out"));
    job.outputs = vec!["nope".into()];
    let e = job
        .run(&ctx, &nerfpp::job::Quiet)
        .expect_err("an unknown output");
    assert!(
        matches!(e.layer(), Some(l) if l.is::<nerfpp::nerf::RenderError>()),
        "{e}"
    );
    assert_eq!(
        e.to_string(),
        "outputs: unknown output `nope` (choose from rgb, depth, fg, bg, bg_lambda, weights_sum)"
    );
    let o = render_path_cmd_with(&model, &path, &dir.join("cli"))
        .args(["--outputs", "nope"])
        .output()
        .expect("runs");
    fails_with(&o, &["--outputs: unknown output `nope`"]);
}
