//! `nerfpp render --path` and `nerfpp eval` end to end on the built-in scene: output selection,
//! tile-size invariance, skip/resume, sharding, bounded device memory, eval.json.

#[path = "../common/mod.rs"]
mod common;

mod nerfstudio;
use common::*;
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    tmp_dir("path", name)
}

fn scene(dir: &Path) {
    let opts = nerfpp::scene::synth::SynthOptions {
        width: 16,
        height: 12,
        n_train: 6,
        n_test: 2,
        n_path: 6,
        seed: 1,
    };
    nerfpp::scene::synth::write(&opts, dir, &|_, _| {}).expect("synth");
}

fn render(data: &Path, out: &Path, extra: &[&str]) -> serde_json::Value {
    let st = render_path_cmd(data, out)
        .args(extra)
        .env("NERFPP_VALIDATION", "1")
        .output()
        .expect("runs");
    assert!(
        st.status.success(),
        "render {extra:?}: {}",
        String::from_utf8_lossy(&st.stderr)
    );
    let shard = extra
        .iter()
        .position(|a| *a == "--shard")
        .map(|i| extra[i + 1].replace('/', "of"));
    let name = shard
        .map(|s| format!("render.{s}.json"))
        .unwrap_or_else(|| "render.json".into());
    serde_json::from_str(&std::fs::read_to_string(out.join(name)).expect("render.json"))
        .expect("json")
}

fn files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .expect("dir")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        // The frames: not the summaries, the folder's locks or its record of what the frames
        // come from.
        .filter(|n| !n.starts_with("render") && !n.starts_with(".nerfpp.") && n != "frames.json")
        .collect();
    v.sort();
    v
}

#[test]
fn outputs_tiles_resume_shards_and_memory() {
    if gpu().is_none() {
        return;
    }
    let root = tmp("all");
    let data = root.join("scene");
    scene(&data);

    // Output selection: exactly the requested files; fg-only runs no background pass.
    let full = requested_outputs(&data, &root);

    // Tiling: 7-ray tiles give the same frames as whole-frame tiles.
    let tiled = root.join("tiled");
    render(
        &data,
        &tiled,
        &["--outputs", "rgb,depth", "--tile-rays", "7"],
    );
    for i in 0..6 {
        same_files(
            &tiled,
            &full,
            &[format!("{i:04}.png"), format!("{i:04}_depth.exr")],
            "tile size changes nothing",
        );
    }

    // Resume: complete frames are skipped; a deleted frame is re-rendered; --force redoes all.
    let j = render(
        &data,
        &tiled,
        &["--outputs", "rgb,depth", "--tile-rays", "7"],
    );
    assert_eq!(
        (j["frames_rendered"].as_u64(), j["frames_skipped"].as_u64()),
        (Some(0), Some(6))
    );
    std::fs::remove_file(tiled.join("0003_depth.exr")).expect("rm");
    let j = render(&data, &tiled, &["--outputs", "rgb,depth"]);
    assert_eq!(
        j["frames_rendered"].as_u64(),
        Some(1),
        "only the incomplete frame"
    );
    let j = render(&data, &tiled, &["--outputs", "rgb,depth", "--force"]);
    assert_eq!(j["frames_rendered"].as_u64(), Some(6));

    // Shards: disjoint, and together the whole path.
    let sh = root.join("sharded");
    let mut count = 0;
    for k in 0..4 {
        let spec = format!("{k}/4");
        let before = if sh.exists() { files(&sh).len() } else { 0 };
        let j = render(&data, &sh, &["--outputs", "rgb", "--shard", &spec]);
        count += j["frames_rendered"].as_u64().expect("count");
        assert_eq!(
            files(&sh).len() - before,
            j["frames_rendered"].as_u64().expect("count") as usize,
            "shard {spec} writes only its frames"
        );
    }
    assert_eq!(count, 6);
    assert_eq!(
        files(&sh),
        (0..6).map(|i| format!("{i:04}.png")).collect::<Vec<_>>(),
        "union of the shards is the path"
    );
    for i in 0..6 {
        same_files(
            &sh,
            &full,
            &[format!("{i:04}.png")],
            "a shard's frame is the path's",
        );
    }

    // Device memory is bounded by the tile, not the image: two sizes, same peak.
    let small = render(
        &data,
        &root.join("m1"),
        &["--outputs", "rgb", "--tile-rays", "64", "--scale", "1"],
    );
    let large = render(
        &data,
        &root.join("m2"),
        &["--outputs", "rgb", "--tile-rays", "64", "--scale", "3"],
    );
    assert_eq!(
        small["peak_device_bytes"], large["peak_device_bytes"],
        "peak device memory at 16x12 and 48x36 with 64-ray tiles"
    );
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn eval_writes_per_view_and_mean_metrics() {
    if gpu().is_none() {
        return;
    }
    let root = tmp("eval");
    let data = root.join("scene");
    scene(&data);
    let json = root.join("eval.json");
    let model = fixture("nerfnet_tiny.safetensors");
    succeeds(nerfpp_cmd().args([
        "eval",
        "--model",
        model.to_str().expect("utf8"),
        "--data",
        data.to_str().expect("utf8"),
        "--json",
        json.to_str().expect("utf8"),
        "--images",
        root.join("img").to_str().expect("utf8"),
    ]));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("eval.json")).expect("json");
    let views = j["views"].as_array().expect("views");
    assert_eq!(views.len(), 2, "both test views");
    let mean_psnr = views
        .iter()
        .map(|v| v["psnr"].as_f64().expect("psnr"))
        .sum::<f64>()
        / 2.0;
    assert!((j["mean"]["psnr"].as_f64().expect("mean") - mean_psnr).abs() < 1e-12);
    for v in views {
        let (p, s) = (
            v["psnr"].as_f64().expect("psnr"),
            v["ssim"].as_f64().expect("ssim"),
        );
        assert!(p.is_finite() && (-1.0..=1.0).contains(&s), "{v}");
        assert!(
            v["psnr_masked"].as_f64().is_some(),
            "the built-in scene has masks: masked metrics reported"
        );
    }
    assert!(root.join("img/0000.png").is_file(), "side-by-side image");
    // --fast: the probe's sets against the views' images too, plotted beside the JSON.
    let fast_json = root.join("fast.json");
    succeeds(
        nerfpp_cmd()
            .args(["eval", "--fast", "--min-psnr", "30", "--model"])
            .arg(&model)
            .arg("--data")
            .arg(&data)
            .arg("--json")
            .arg(&fast_json),
    );
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&fast_json).expect("fast.json"))
            .expect("json");
    let p = &j["fast"];
    assert!(
        p["exact_psnr_to_truth"]
            .as_f64()
            .is_some_and(f64::is_finite),
        "{p}"
    );
    let rows = p["rows"].as_array().expect("rows");
    assert!(!rows.is_empty());
    for r in rows {
        assert!(
            r["psnr_to_truth"].as_f64().is_some_and(f64::is_finite),
            "{r}"
        );
    }
    assert!(
        root.join("fast_fast.png").is_file(),
        "the probe's plot against the truth"
    );
    let _ = std::fs::remove_dir_all(&root);
}

fn run_ok(args: &[&std::ffi::OsStr], env: &[(&str, &str)]) -> String {
    let mut c = nerfpp_cmd();
    c.args(args);
    for (k, v) in env {
        c.env(k, v);
    }
    let st = c.output().expect("runs");
    assert!(
        st.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&st.stderr)
    );
    String::from_utf8_lossy(&st.stdout).into_owned()
}

fn run_err(args: &[&std::ffi::OsStr], env: &[(&str, &str)]) -> String {
    let mut c = nerfpp_cmd();
    c.args(args);
    for (k, v) in env {
        c.env(k, v);
    }
    let st = c.output().expect("runs");
    let err = String::from_utf8_lossy(&st.stderr).into_owned();
    assert!(
        !st.status.success() && !err.contains("panicked"),
        "{args:?}: {err}"
    );
    err
}

fn os(v: &[&dyn AsRef<std::ffi::OsStr>]) -> Vec<std::ffi::OsString> {
    v.iter().map(|s| s.as_ref().to_os_string()).collect()
}

fn refs(v: &[std::ffi::OsString]) -> Vec<&std::ffi::OsStr> {
    v.iter().map(|s| s.as_os_str()).collect()
}

fn pixels(p: &Path) -> Vec<u8> {
    image::open(p).expect("png").to_rgb8().into_raw()
}

#[test]
fn shards_from_slurm_and_kubernetes_cover_the_path() {
    if gpu().is_none() {
        return;
    }
    let root = tmp("sched");
    let data = root.join("scene");
    scene(&data);
    let model = fixture("nerfnet_tiny.safetensors");
    let base = |out: &Path| {
        os(&[
            &"render", &"--model", &model, &"--path", &data, &"--out", &out, &"--shard", &"auto",
        ])
    };
    let slurm = root.join("slurm");
    for id in 10..13 {
        let id = id.to_string();
        run_ok(
            &refs(&base(&slurm)),
            &[
                ("SLURM_ARRAY_TASK_ID", &id),
                ("SLURM_ARRAY_TASK_MIN", "10"),
                ("SLURM_ARRAY_TASK_COUNT", "3"),
            ],
        );
    }
    let k8s = root.join("k8s");
    for id in 0..2 {
        let id = id.to_string();
        run_ok(
            &refs(&base(&k8s)),
            &[("JOB_COMPLETION_INDEX", &id), ("NERFPP_SHARD_COUNT", "2")],
        );
    }
    let full = root.join("full");
    let _ = render(&data, &full, &[]);
    assert_eq!(
        files(&slurm),
        files(&full),
        "the Slurm shards' union is the path"
    );
    assert_eq!(
        files(&k8s),
        files(&full),
        "the Kubernetes shards' union is the path"
    );
    for f in files(&full) {
        assert_eq!(pixels(&slurm.join(&f)), pixels(&full.join(&f)), "{f}");
    }
    assert!(slurm.join("render.2of3.json").is_file() && k8s.join("render.1of2.json").is_file());
    let err = run_err(&refs(&base(&root.join("none"))), &[]);
    assert!(err.contains("neither Slurm"), "{err}");
    let err = run_err(
        &refs(&base(&root.join("none"))),
        &[("JOB_COMPLETION_INDEX", "0")],
    );
    assert!(err.contains("--shard-count"), "{err}");
    let _ = std::fs::remove_dir_all(&root);
}

/// Output selection: exactly the requested files; fg-only runs no background pass. Returns
/// the folder of the render with every output.
fn requested_outputs(data: &Path, root: &Path) -> PathBuf {
    let full = root.join("full");
    let j = render(
        data,
        &full,
        &["--outputs", "rgb,fg,depth,weights_sum,bg,bg_lambda"],
    );
    assert_eq!(j["background_pass"], true);
    assert_eq!(files(&full).len(), 6 * 6, "six outputs for six frames");
    let fg = root.join("fg");
    let j = render(data, &fg, &["--outputs", "fg,depth"]);
    assert_eq!(
        j["background_pass"], false,
        "no background pass when only foreground outputs are asked for"
    );
    assert_eq!(
        files(&fg),
        (0..6)
            .flat_map(|i| [format!("{i:04}_depth.exr"), format!("{i:04}_fg.png")])
            .collect::<Vec<_>>()
    );
    for i in 0..6 {
        let f = format!("{i:04}_fg.png");
        assert_eq!(
            std::fs::read(fg.join(&f)).expect("fg"),
            std::fs::read(full.join(&f)).expect("fg"),
            "{f}: the fg output does not depend on the background pass"
        );
    }
    full
}

/// The files `names` of folder `a` are byte for byte those of folder `b`.
fn same_files(a: &Path, b: &Path, names: &[String], why: &str) {
    for f in names {
        assert_eq!(
            std::fs::read(a.join(f)).unwrap_or_else(|e| panic!("{}: {e}", a.join(f).display())),
            std::fs::read(b.join(f)).unwrap_or_else(|e| panic!("{}: {e}", b.join(f).display())),
            "{f}: {why}"
        );
    }
}
