//! Helpers shared by the integration tests: fixture paths, oracle JSON with NaN/Inf strings,
//! the Vulkan test context (validation on; a validation error fails the test).
#![allow(dead_code)]

pub mod formats;
mod oracle;
#[allow(unused_imports)] // not every test binary takes the oracle batch
pub use oracle::*;

use std::path::PathBuf;

use serde_json::Value;

/// Runs `cmd`, asserting that it succeeded (its stderr in the message); its output.
pub fn succeeds(cmd: &mut std::process::Command) -> std::process::Output {
    let out = cmd.output().expect("runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// A command's stderr as text.
pub fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Asserts that a command failed with an error (not a panic, not a signal) whose text holds
/// each of `want`.
pub fn fails_with(o: &std::process::Output, want: &[&str]) {
    let err = stderr(o);
    assert!(
        !o.status.success(),
        "expected a failure, got success: {err}"
    );
    assert!(!err.contains("panicked"), "a panic, not an error: {err}");
    assert!(
        o.status.code().is_some_and(|c| c < 128),
        "ended by a signal or above 128 ({:?}): {err}",
        o.status
    );
    for w in want {
        assert!(err.contains(w), "`{w}` missing from: {err}");
    }
}

/// Asserts that a command succeeded (its stderr in the message).
pub fn ok(o: &std::process::Output) {
    assert!(o.status.success(), "failed: {}", stderr(o));
}

/// A training configuration small enough for a few steps a second on lavapipe.
pub const SMALL_TRAIN_CFG: &str = r#"{"model": {"netdepth": 2, "netwidth": 16, "max_freq_log2": 4, "max_freq_log2_viewdirs": 2, "cascade_samples": [8, 8], "skips": [4]}, "n_rand": 32, "eval_every": 0, "checkpoint_every": 1}"#;

/// A folder `tmp_dir(prefix, name)` with the built-in scene at 16x12 (3 train, 1 test, 4
/// camera-path views) in `scene/` and [`SMALL_TRAIN_CFG`] in `cfg.json`: (the folder, the scene).
pub fn small_scene(prefix: &str, name: &str) -> (PathBuf, PathBuf) {
    let root = tmp_dir(prefix, name);
    let data = root.join("scene");
    synth_scene(&data, (16, 12), (3, 1, 4), 4);
    std::fs::write(root.join("cfg.json"), SMALL_TRAIN_CFG).expect("cfg");
    (root, data)
}

/// `nerfpp train` of `data` into `run` with the configuration `root/cfg.json`.
pub fn train_cmd(
    root: &std::path::Path,
    data: &std::path::Path,
    run: &std::path::Path,
    extra: &[&str],
) -> std::process::Command {
    let mut c = nerfpp_cmd();
    c.arg("train")
        .arg("--data")
        .arg(data)
        .arg("--out")
        .arg(run)
        .arg("--config")
        .arg(root.join("cfg.json"))
        .args(extra);
    c
}

/// A fresh, empty temporary folder unique to this test process and `name`.
pub fn tmp_dir(prefix: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("nerfpp-{prefix}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

/// The built-in scene at `width`x`height` with `(train, test, path)` views, written to `dir`.
pub fn synth_scene(
    dir: &std::path::Path,
    (width, height): (usize, usize),
    (n_train, n_test, n_path): (usize, usize, usize),
    seed: u64,
) -> nerfpp::scene::dataset::Dataset {
    let opts = nerfpp::scene::synth::SynthOptions {
        width,
        height,
        n_train,
        n_test,
        n_path,
        seed,
    };
    nerfpp::scene::synth::write(&opts, dir, &|_, _| {}).expect("synth")
}

/// `nerfpp render` of the camera path `path` with the tiny fixture model into `out`.
pub fn render_path_cmd(path: &std::path::Path, out: &std::path::Path) -> std::process::Command {
    render_path_cmd_with(&fixture("nerfnet_tiny.safetensors"), path, out)
}

/// `nerfpp render` of the camera path `path` with `model` into `out`.
pub fn render_path_cmd_with(
    model: &std::path::Path,
    path: &std::path::Path,
    out: &std::path::Path,
) -> std::process::Command {
    let mut c = nerfpp_cmd();
    c.arg("render")
        .arg("--model")
        .arg(model)
        .arg("--path")
        .arg(path)
        .arg("--out")
        .arg(out);
    c
}

/// A file of `tests/fixtures/`. `NERFPP_FIXTURES` overrides the folder (test executables run on
/// another machine, e.g. by `.ci/gpu-check`, where the build's source path does not exist).
pub fn fixture(name: &str) -> PathBuf {
    std::env::var_os("NERFPP_FIXTURES")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures"))
        .join(name)
}

/// The bundled demo model (`assets/`; `NERFPP_ASSETS` overrides the folder, as above).
pub fn demo_model_path() -> PathBuf {
    std::env::var_os("NERFPP_ASSETS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets"))
        .join("demo_model.safetensors")
}

pub fn load_json(name: &str) -> Value {
    let text = std::fs::read_to_string(fixture(name)).expect("fixture present");
    serde_json::from_str(&text).expect("fixture is JSON")
}

/// A number of the oracle files: a JSON number or one of the strings "NaN", "Infinity", "-Infinity".
pub fn num(v: &Value) -> f64 {
    match v {
        Value::Number(n) => n.as_f64().expect("finite number"),
        Value::String(s) if s == "NaN" => f64::NAN,
        Value::String(s) if s == "Infinity" => f64::INFINITY,
        Value::String(s) if s == "-Infinity" => f64::NEG_INFINITY,
        other => panic!("not a number: {other}"),
    }
}

pub fn vec1(v: &Value) -> Vec<f64> {
    v.as_array().expect("array").iter().map(num).collect()
}

pub fn vec2(v: &Value) -> Vec<Vec<f64>> {
    v.as_array().expect("array").iter().map(vec1).collect()
}

pub fn vec3(v: &Value) -> Vec<[f64; 3]> {
    vec2(v).into_iter().map(|r| [r[0], r[1], r[2]]).collect()
}

/// The oracle rays of `oracle_{cfg}.json`.
pub fn oracle_rays(oracle: &Value) -> nerfpp::rays::Rays {
    json_rays(&oracle["rays"], num(&oracle["min_depth"]) as f32)
}

/// The rays of a fixture object with `ray_o` and `ray_d` (lists of 3-vectors), as f32.
pub fn json_rays(v: &Value, min_depth: f32) -> nerfpp::rays::Rays {
    let f = |v: &[f64; 3]| [v[0] as f32, v[1] as f32, v[2] as f32];
    let o = vec3(&v["ray_o"]);
    nerfpp::rays::Rays {
        origin: o.iter().map(f).collect(),
        dir: vec3(&v["ray_d"]).iter().map(f).collect(),
        min_depth: vec![min_depth; o.len()],
    }
}

/// Max |a - b| over matching entries.
pub fn max_abs(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "length mismatch");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Max |a - b| / max(|b|, floor).
pub fn max_rel(a: &[f64], b: &[f64], floor: f64) -> f64 {
    assert_eq!(a.len(), b.len(), "length mismatch");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / y.abs().max(floor))
        .fold(0.0, f64::max)
}

pub fn flat3(v: &[[f64; 3]]) -> Vec<f64> {
    v.iter().flatten().copied().collect()
}

pub fn flat2(v: &[Vec<f64>]) -> Vec<f64> {
    v.iter().flatten().copied().collect()
}

/// Compares one level of a render against the oracle with the issue's tolerances:
/// max |Δ| ≤ `abs_tol` on colours and bg_lambda, relative ≤ `rel_tol` on depths and sample positions.
pub fn assert_level_matches(
    what: &str,
    got: &nerfpp::output::LevelOutput,
    want: &Value,
    abs_tol: f64,
    rel_tol: f64,
) {
    let mut report = Vec::new();
    let mut check = |name: &str, err: f64, tol: f64| {
        report.push(format!("{name}: {err:.3e} (tol {tol:.0e})"));
        err <= tol
    };
    let mut ok = true;
    ok &= check(
        "rgb",
        max_abs(&flat3(&got.rgb), &flat3(&vec3(&want["rgb"]))),
        abs_tol,
    );
    ok &= check(
        "fg_rgb",
        max_abs(&flat3(&got.fg_rgb), &flat3(&vec3(&want["fg_rgb"]))),
        abs_tol,
    );
    ok &= check(
        "bg_rgb",
        max_abs(&flat3(&got.bg_rgb), &flat3(&vec3(&want["bg_rgb"]))),
        abs_tol,
    );
    ok &= check(
        "bg_lambda",
        max_abs(&got.bg_lambda, &vec1(&want["bg_lambda"])),
        abs_tol,
    );
    ok &= check(
        "fg_depth",
        max_rel(&got.fg_depth, &vec1(&want["fg_depth"]), 1e-6),
        rel_tol,
    );
    ok &= check(
        "bg_depth",
        max_rel(&got.bg_depth, &vec1(&want["bg_depth"]), 1e-6),
        rel_tol,
    );
    if !got.fg_z_vals.is_empty() {
        ok &= check(
            "fg_z_vals",
            max_rel(
                &flat2(&got.fg_z_vals),
                &flat2(&vec2(&want["fg_z_vals"])),
                1e-6,
            ),
            rel_tol,
        );
        ok &= check(
            "bg_z_vals",
            max_rel(
                &flat2(&got.bg_z_vals),
                &flat2(&vec2(&want["bg_z_vals"])),
                1e-3,
            ),
            rel_tol,
        );
        ok &= check(
            "fg_weights",
            max_abs(&flat2(&got.fg_weights), &flat2(&vec2(&want["fg_weights"]))),
            abs_tol,
        );
        ok &= check(
            "bg_weights",
            max_abs(&flat2(&got.bg_weights), &flat2(&vec2(&want["bg_weights"]))),
            abs_tol,
        );
    }
    eprintln!("{what}: {}", report.join(", "));
    assert!(
        ok,
        "{what} does not match the oracle: {}",
        report.join(", ")
    );
}

/// A test's Vulkan context: validation (and synchronization validation) on unless
/// NERFPP_VALIDATION=0. Dropping it fails the test if the layer reported any error, so every
/// GPU test checks the layer without having to remember to.
pub struct TestGpu(pub nerfpp::gpu::Context);

impl std::ops::Deref for TestGpu {
    type Target = nerfpp::gpu::Context;
    fn deref(&self) -> &nerfpp::gpu::Context {
        &self.0
    }
}

impl Drop for TestGpu {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            assert_no_validation_errors(&self.0);
        }
    }
}

fn env_flag(name: &str) -> bool {
    std::env::var(name).map(|v| v == "1").unwrap_or(false)
}

/// Records that a test (or part of one) did not run: prints SKIPPED and appends a line to the
/// file NERFPP_SKIP_LOG names (`.ci/run` counts them). `required` (an env var set to 1) turns the
/// skip into a failure.
pub fn skip(required: &str, what: &str) {
    if env_flag(required) {
        panic!("{required}=1 but {what}");
    }
    eprintln!("SKIPPED: {what}");
    if let Some(log) = std::env::var_os("NERFPP_SKIP_LOG") {
        use std::io::Write as _;
        let test = std::thread::current().name().unwrap_or("?").to_string();
        if let Ok(mut f) = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(log)
        {
            let _ = writeln!(f, "{test}: {what}");
        }
    }
}

/// A Vulkan context for tests, with the validation layer on (unless NERFPP_VALIDATION=0).
/// Without a device (or without the validation layer) the test is skipped loudly, unless
/// NERFPP_REQUIRE_GPU=1 (set by CI), where it fails.
pub fn gpu() -> Option<TestGpu> {
    gpu_with(|_| {})
}

/// [`gpu`] with `edit` applied to the context's description (a fault injected on one device).
pub fn gpu_with(edit: impl FnOnce(&mut nerfpp::gpu::ContextDesc)) -> Option<TestGpu> {
    let _ = env_logger::builder().is_test(true).try_init();
    let validation = std::env::var("NERFPP_VALIDATION")
        .map(|v| v != "0")
        .unwrap_or(true);
    let mut desc = nerfpp::gpu::ContextDesc {
        device: std::env::var("NERFPP_DEVICE").ok(),
        validation,
        sync_validation: std::env::var("NERFPP_SYNC_VALIDATION")
            .map(|v| v != "0")
            .unwrap_or(true),
        ..Default::default()
    };
    edit(&mut desc);
    match nerfpp::gpu::Context::new(&desc) {
        Ok(ctx) => Some(TestGpu(ctx)),
        Err(e) => {
            skip(
                "NERFPP_REQUIRE_GPU",
                &format!("no usable Vulkan device with validation ({e})"),
            );
            None
        }
    }
}

/// Whether `ctx` offers a cooperative-matrix shape the kernels can use; where not, records the
/// skip of `what` (a failure under NERFPP_REQUIRE_COOPMAT=1).
pub fn has_coopmat(ctx: &nerfpp::gpu::Context, what: &str) -> bool {
    if nerfpp::nerf::coopmat::choose_shape(ctx.info()).is_some() {
        return true;
    }
    skip(
        "NERFPP_REQUIRE_COOPMAT",
        &format!(
            "{}: no cooperative-matrix shape; {what} not run",
            ctx.info().name
        ),
    );
    false
}

/// Fails the test if the validation layer reported any error on `ctx`.
pub fn assert_no_validation_errors(ctx: &nerfpp::gpu::Context) {
    let c = ctx.canary();
    assert_eq!(c.errors(), 0, "validation errors: {:#?}", c.messages());
}

/// Relative L2 error ‖a − b‖ / ‖b‖ (per tensor).
pub fn rel_l2(a: &[f64], b: &[f64]) -> f64 {
    let num = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        .sqrt();
    num / b.iter().map(|y| y * y).sum::<f64>().sqrt().max(1e-30)
}

/// Mean symmetric relative error 2|a − b| / (|a| + |b|) (the fp16 budget's measure).
pub fn mean_sym_rel(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| 2.0 * (x - y).abs() / (x.abs() + y.abs()).max(1e-12))
        .sum::<f64>()
        / a.len() as f64
}

/// The `nerfpp` binary as a command, with the validation layer on unless NERFPP_VALIDATION says
/// otherwise. With NERFPP_TEST_WRAPPER set (e.g. `.ci/mesa-next`), the binary runs through it,
/// so CLI tests follow the in-process ones onto another driver.
pub fn nerfpp_cmd() -> std::process::Command {
    let bin = env!("CARGO_BIN_EXE_nerfpp");
    let mut c = match std::env::var("NERFPP_TEST_WRAPPER") {
        Ok(w) if !w.is_empty() => {
            let mut c = std::process::Command::new(w);
            c.arg(bin);
            c
        }
        _ => std::process::Command::new(bin),
    };
    c.env(
        "NERFPP_VALIDATION",
        std::env::var("NERFPP_VALIDATION").unwrap_or_else(|_| "1".into()),
    );
    // The CLI runs on the driver the in-process tests run on (the binary would otherwise move
    // itself to a prepared newer lavapipe; tests/cli/lavapipe.rs checks that on its own).
    c.env(
        "NERFPP_LAVAPIPE",
        std::env::var("NERFPP_LAVAPIPE").unwrap_or_else(|_| "system".into()),
    );
    c
}

/// The GPU's gradients of one step (`named`: the trainer's `gradient_tensors`, by name) and
/// its level losses against the f64 twin's (`reference::backward`): every level's loss within
/// 1e-5 relative, every tensor of the twin (the model's own: a bounded scene has no
/// background tensors) within 1e-3 relative L2, for the levels `twin` holds (a prefix of the
/// model's). Returns the worst tensor error and its name.
pub fn assert_grads_match_twin(
    what: &str,
    model: &nerfpp::model::Model,
    losses: &[f64],
    named: &[(String, Vec<f32>)],
    twin: &[nerfpp::reference::backward::LevelGrad],
) -> (f64, String) {
    let mut worst = (0.0f64, String::new());
    for (m, tw) in twin.iter().enumerate() {
        assert!(
            (losses[m] - tw.loss).abs() / tw.loss < 1e-5,
            "{what} L{m}: loss {} vs twin {}",
            losses[m],
            tw.loss
        );
        let twin_named =
            nerfpp::reference::backward::named_level_grads(&model.config, &model.levels[m], tw);
        let prefix = format!("net_{m}.");
        assert_eq!(
            twin_named.len(),
            named.iter().filter(|(n, _)| n.starts_with(&prefix)).count(),
            "{what} L{m}: tensors"
        );
        for (name, _, t) in &twin_named {
            let key = format!("net_{m}.{name}");
            let gv: Vec<f64> = named
                .iter()
                .find(|(n, _)| *n == key)
                .unwrap_or_else(|| panic!("{what}: no GPU gradient of {key}"))
                .1
                .iter()
                .map(|x| *x as f64)
                .collect();
            let e = rel_l2(&gv, t);
            if e > worst.0 {
                worst = (e, key.clone());
            }
            assert!(
                e <= 1e-3,
                "{what}: {key}: GPU gradient vs f64 twin rel {e:.2e}"
            );
        }
    }
    worst
}

/// The last gradient pass of `t`, by tensor name.
pub fn named_gradients(t: &nerfpp::nerf::train_step::Trainer) -> Vec<(String, Vec<f32>)> {
    t.gradient_tensors()
        .expect("download")
        .named_tensors()
        .into_iter()
        .map(|(n, _, d)| (n, d.to_vec()))
        .collect()
}

/// Whether test `test` (its name, for `--exact`) of the layered MLP goes on here: on a GPU,
/// or on a CPU driver that runs the layered MLP by default (Mesa ≥ 26 llvmpipe; Mesa 25 takes
/// minutes to compile it). On an older lavapipe with the newer one prepared, the test runs
/// again whole on that one (a failure there fails it here); else the skip of `what` is
/// recorded (a failure under NERFPP_REQUIRE_GPU=1 or NERFPP_REQUIRE_LAYERED=1, which CI sets).
pub fn has_layered_driver(ctx: &nerfpp::gpu::Context, test: &str, what: &str) -> bool {
    if ctx.info().kind != "CPU" || nerfpp::nerf::MlpChoice::Auto.layered(ctx.info()) {
        return true;
    }
    let here = format!("{} ({})", ctx.info().name, ctx.info().driver);
    // On an older lavapipe, the test runs again, whole, on the prepared newer one.
    if std::env::var_os(ON_NEWER_MESA).is_none() {
        if let Some(mesa) = nerfpp::gpu::NewerMesa::prepared() {
            let exe = std::env::current_exe().expect("the test binary");
            let out = mesa
                .command(&exe)
                .args(["--exact", test, "--nocapture", "--test-threads=1"])
                .env(ON_NEWER_MESA, "1")
                .env("NERFPP_REQUIRE_LAYERED", "1")
                .env("NERFPP_REQUIRE_GPU", "1")
                .output()
                .expect("run the test on the newer lavapipe");
            let text = String::from_utf8_lossy(&out.stdout).into_owned()
                + &String::from_utf8_lossy(&out.stderr);
            assert!(
                out.status.success() && text.contains("1 passed"),
                "{test} on the newer lavapipe in {} ({}):\n{text}",
                mesa.lib.display(),
                out.status
            );
            eprintln!(
                "{here}: {what} ran on the newer lavapipe in {}",
                mesa.lib.display()
            );
            return false;
        }
    }
    // Where the suite must run every check (CI), a driver the layered MLP is not for and no
    // newer lavapipe prepared is a failure.
    let required = if env_flag("NERFPP_REQUIRE_LAYERED") {
        "NERFPP_REQUIRE_LAYERED"
    } else {
        "NERFPP_REQUIRE_GPU"
    };
    skip(
        required,
        &format!("{here}: not a driver the layered MLP is for, and no newer lavapipe prepared (.ci/install-deps prepares it); {what} not run"),
    );
    false
}

/// Set in a test run again on the newer lavapipe by [`has_layered_driver`].
const ON_NEWER_MESA: &str = "NERFPP_TEST_ON_NEWER_MESA";

/// Every `step`-th ray of the built-in scene's first camera-path view.
pub fn demo_rays(step: usize) -> nerfpp::rays::Rays {
    let scene = nerfpp::scene::synth::cameras(&nerfpp::scene::synth::SynthOptions::default());
    let all = scene.splits["camera_path"][0].camera().rays(1e-4);
    fn every<T: Copy>(v: &[T], step: usize) -> Vec<T> {
        v.iter().step_by(step).copied().collect()
    }
    nerfpp::rays::Rays {
        origin: every(&all.origin, step),
        dir: every(&all.dir, step),
        min_depth: every(&all.min_depth, step),
    }
}
