//! Faults and limits: a validation error fails the command that caused it; out of device memory
//! (a memory cap) halves the tile once and otherwise names the limit; a lost device and a GPU
//! timeout end with a clear error and free nothing the GPU may still use; counts and sizes are
//! checked against the device; small or mismatched evaluation images are clear errors.

#[path = "../common/mod.rs"]
mod common;

mod mid_work;
use common::*;
use std::path::{Path, PathBuf};
use std::process::Output;

fn scene(dir: &Path, width: usize, height: usize) {
    synth_scene(dir, (width, height), (3, 1, 2), 4);
}

fn render(data: &Path, out: &Path, extra: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = render_path_cmd(data, out);
    c.args(extra);
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().expect("runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A failed run: non-zero exit, the message contains every one of `want`, and no panic.
fn fails_with(o: &Output, want: &[&str]) {
    let err = stderr(o);
    assert!(
        !o.status.success(),
        "expected a failure, got success: {err}"
    );
    assert!(!err.contains("panicked"), "a panic, not an error: {err}");
    for w in want {
        assert!(err.contains(w), "`{w}` missing from: {err}");
    }
}

fn peak(out: &Path) -> u64 {
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("render.json")).expect("json"))
            .expect("json");
    j["peak_device_bytes"].as_u64().expect("peak")
}

#[test]
fn a_validation_error_fails_the_command() {
    if gpu().is_none() {
        return;
    }
    let root = tmp_dir("faults", "validation");
    let data = root.join("scene");
    scene(&data, 16, 12);
    let ok = render(&data, &root.join("a"), &[], &[]);
    assert!(ok.status.success(), "{}", stderr(&ok));
    let bad = render(
        &data,
        &root.join("b"),
        &[],
        &[("NERFPP_INJECT_VALIDATION_ERROR", "1")],
    );
    fails_with(
        &bad,
        &[
            "validation layer reported 1 error",
            "NERFPP_INJECT_VALIDATION_ERROR",
        ],
    );
    // The work itself was done: the error is the layer's alone.
    assert!(root.join("b/render.json").is_file());
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn the_test_context_fails_a_test_on_a_validation_error() {
    if gpu().is_none() {
        return;
    }
    let desc = nerfpp::gpu::ContextDesc {
        validation: true,
        inject_validation_error: true,
        ..Default::default()
    };
    let ctx = nerfpp::gpu::Context::new(&desc).expect("context");
    assert_eq!(ctx.canary().errors(), 1);
    let guarded =
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(move || drop(TestGpu(ctx))));
    assert!(
        guarded.is_err(),
        "dropping a TestGpu with an error must fail the test"
    );
}

#[test]
fn out_of_device_memory_halves_the_tile_once_then_names_the_limit() {
    if gpu().is_none() {
        return;
    }
    let root = tmp_dir("faults", "oom");
    let data = root.join("scene");
    scene(&data, 16, 12);
    let big = render(&data, &root.join("big"), &["--tile-rays", "8192"], &[]);
    assert!(big.status.success(), "{}", stderr(&big));
    let small = render(&data, &root.join("small"), &["--tile-rays", "4096"], &[]);
    assert!(small.status.success(), "{}", stderr(&small));
    let (p_big, p_small) = (peak(&root.join("big")), peak(&root.join("small")));
    assert!(p_big > p_small, "{p_big} vs {p_small}");
    // A cap between the two: tiles of 8192 do not fit, tiles of 4096 do.
    let cap = format!("{}", (p_big + p_small) / 2 + (1 << 20));
    let retried = render(
        &data,
        &root.join("retried"),
        &["--tile-rays", "8192"],
        &[("NERFPP_DEVICE_MEMORY_LIMIT", &cap)],
    );
    let err = stderr(&retried);
    assert!(retried.status.success(), "{err}");
    assert!(
        err.contains("out of device memory for tiles of 8192 rays")
            && err.contains("retrying with 4096"),
        "the retry is said: {err}"
    );
    for f in ["0000.png", "0001.png"] {
        assert_eq!(
            std::fs::read(root.join("retried").join(f)).expect("frame"),
            std::fs::read(root.join("small").join(f)).expect("frame"),
            "{f}: the halved tile renders the same frame"
        );
    }
    // A cap nothing fits under: a clear error naming the limit and what to do.
    let none = render(
        &data,
        &root.join("none"),
        &[],
        &[("NERFPP_DEVICE_MEMORY_LIMIT", "64K")],
    );
    fails_with(
        &none,
        &[
            "out of device memory",
            "NERFPP_DEVICE_MEMORY_LIMIT",
            "--tile-rays",
        ],
    );
    let bad = render(
        &data,
        &root.join("none"),
        &[],
        &[("NERFPP_DEVICE_MEMORY_LIMIT", "lots")],
    );
    fails_with(&bad, &["NERFPP_DEVICE_MEMORY_LIMIT=`lots`"]);
    let _ = std::fs::remove_dir_all(&root);
}

fn train_args(root: &Path, run: &Path, extra: &[&str]) -> Vec<String> {
    let mut v: Vec<String> = [
        "train",
        "--data",
        root.join("scene").to_str().expect("utf8"),
        "--out",
        run.to_str().expect("utf8"),
        "--config",
        root.join("cfg.json").to_str().expect("utf8"),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    v.extend(extra.iter().map(|s| s.to_string()));
    v
}

const CFG: &str = r#"{"model": {"netdepth": 2, "netwidth": 16, "max_freq_log2": 4, "max_freq_log2_viewdirs": 2, "cascade_samples": [8, 8], "skips": [4]}, "n_rand": 32, "eval_every": 0, "checkpoint_every": 1}"#;

#[test]
fn a_lost_device_is_a_clear_error_and_keeps_the_last_checkpoint() {
    if gpu().is_none() {
        return;
    }
    let root = tmp_dir("faults", "lost");
    let data = root.join("scene");
    scene(&data, 16, 12);
    std::fs::write(root.join("cfg.json"), CFG).expect("cfg");
    let lost = render(
        &data,
        &root.join("r"),
        &[],
        &[("NERFPP_INJECT_DEVICE_LOST", "2")],
    );
    fails_with(&lost, &["device was lost", "injected"]);
    let run = root.join("run");
    let st = nerfpp_cmd()
        .args(train_args(&root, &run, &["--iters", "50"]))
        .env("NERFPP_INJECT_DEVICE_LOST", "40")
        .output()
        .expect("runs");
    fails_with(&st, &["device was lost"]);
    // The committed checkpoint is intact and the run resumes from it.
    let st = nerfpp_cmd()
        .args(train_args(&root, &run, &["--iters", "50", "--resume"]))
        .output()
        .expect("runs");
    assert!(st.status.success(), "{}", stderr(&st));
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn counts_and_sizes_are_checked_against_the_device() {
    if gpu().is_none() {
        return;
    }
    let root = tmp_dir("faults", "limits");
    let data = root.join("scene");
    scene(&data, 16, 12);
    std::fs::write(root.join("cfg.json"), CFG).expect("cfg");
    let o = render(&data, &root.join("a"), &["--tile-rays", "100000000"], &[]);
    fails_with(
        &o,
        &[
            "--tile-rays 100000000",
            "maxStorageBufferRange",
            "use tiles of at most",
        ],
    );
    let o = render(&data, &root.join("a"), &["--tile-rays", "0"], &[]);
    fails_with(&o, &["--tile-rays 0"]);
    let o = render(
        &data,
        &root.join("a"),
        &["--width", "100000", "--height", "100000"],
        &[],
    );
    fails_with(&o, &["100000x100000", "pixels"]);
    let run: PathBuf = root.join("run");
    // (A huge --rays alone is no error: a step runs in chunks of rays that fit the device; a
    // chunk of that size is.)
    for (flags, want) in [
        (&["--rays", "0"][..], "--rays 0"),
        (
            &["--rays", "50000000", "--train-chunk", "50000000"][..],
            "maxStorageBufferRange",
        ),
        (&["--lr", "0"][..], "--lr 0"),
    ] {
        let mut args = flags.to_vec();
        args.extend(["--iters", "2"]);
        let st = nerfpp_cmd()
            .args(train_args(&root, &run, &args))
            .output()
            .expect("runs");
        fails_with(&st, &[want]);
        let _ = std::fs::remove_dir_all(&run);
    }
    let st = nerfpp_cmd()
        .args(train_args(&root, &run, &["--iters", "0"]))
        .output()
        .expect("runs");
    fails_with(&st, &["--iters 0"]);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn small_images_and_mismatched_masks_are_clear_errors_in_eval() {
    if gpu().is_none() {
        return;
    }
    let root = tmp_dir("faults", "eval");
    let model = fixture("nerfnet_tiny.safetensors");
    let eval = |data: &Path| {
        nerfpp_cmd()
            .args([
                "eval",
                "--model",
                model.to_str().expect("utf8"),
                "--data",
                data.to_str().expect("utf8"),
            ])
            .output()
            .expect("runs")
    };
    let small = root.join("small");
    scene(&small, 8, 6);
    fails_with(&eval(&small), &["8x6", "SSIM needs at least 11x11"]);
    let data = root.join("scene");
    scene(&data, 16, 12);
    let mask_dir = data.join("test/mask");
    let mask = std::fs::read_dir(&mask_dir)
        .expect("test masks")
        .flatten()
        .next()
        .expect("a mask")
        .path();
    image::RgbImage::new(8, 8)
        .save(&mask)
        .expect("smaller mask");
    fails_with(&eval(&data), &["mask is 8x8", "16x12"]);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_failed_frame_write_stops_the_path_and_names_the_file() {
    if gpu().is_none() {
        return;
    }
    let root = tmp_dir("faults", "writer");
    let data = root.join("scene");
    synth_scene(&data, (16, 12), (1, 1, 6), 4);
    let out = root.join("out");
    // A folder where the first frame's file goes: its rename fails (as a full disk would).
    std::fs::create_dir_all(out.join("0000.png")).expect("blocker");
    let o = render(&data, &out, &[], &[]);
    fails_with(&o, &["cannot write", "0000.png"]);
    let later: Vec<_> = std::fs::read_dir(&out)
        .expect("out")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        // The folder's locks and the record of what its frames come from precede any frame.
        .filter(|n| {
            ![
                "0000.png",
                ".nerfpp.lock",
                ".nerfpp.frames.lock",
                "frames.json",
            ]
            .contains(&n.as_str())
        })
        .collect();
    assert!(
        later.is_empty(),
        "nothing written after the failed frame: {later:?}"
    );
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn the_pipeline_cache_is_kept_per_device_and_a_corrupt_one_is_ignored() {
    let Some(ctx) = gpu() else { return };
    let i = ctx.info();
    let key = nerfpp::gpu::pipeline_cache::CacheKey {
        vendor_id: i.vendor_id,
        device_id: i.device_id,
        driver_version: i.driver_version,
        uuid: i.pipeline_cache_uuid,
    };
    drop(ctx);
    let root = tmp_dir("faults", "pcache");
    let data = root.join("scene");
    scene(&data, 16, 12);
    let cache = root.join("cache");
    let cache_s = cache.to_str().expect("utf8").to_string();
    let env = [("NERFPP_CACHE_DIR", cache_s.as_str())];
    let file = cache.join(key.file_name());
    let valid = |p: &Path| {
        std::fs::read(p)
            .map(|b| key.matches(&b).is_ok())
            .unwrap_or(false)
    };
    let o = render(&data, &root.join("a"), &[], &env);
    assert!(o.status.success(), "{}", stderr(&o));
    // A driver that fills the cache gets this device's file; lavapipe keeps nothing in it.
    assert!(!file.exists() || valid(&file), "{}", file.display());
    let o = render(&data, &root.join("b"), &[], &env);
    assert!(
        o.status.success() && !stderr(&o).contains("pipeline cache"),
        "{}",
        stderr(&o)
    );
    // A corrupt file (or another driver's) is ignored with a warning, and removed or rewritten.
    std::fs::create_dir_all(&cache).expect("dir");
    std::fs::write(&file, b"not a pipeline cache at all, just some bytes").expect("corrupt");
    let o = render(&data, &root.join("c"), &[], &env);
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("pipeline cache") && err.contains("ignored"),
        "{err}"
    );
    assert!(
        !file.exists() || valid(&file),
        "the corrupt file does not stay"
    );
    assert_eq!(
        std::fs::read(root.join("a/0000.png")).expect("a"),
        std::fs::read(root.join("c/0000.png")).expect("c"),
        "the cache changes nothing but start-up"
    );
    let _ = std::fs::remove_dir_all(&root);
}
