//! The training loop: a resumed run reproduces an uninterrupted one; training lowers the loss on
//! the built-in scene; checkpoints load as models.

mod common;
use common::*;
use nerfpp::model::ModelConfig;
use nerfpp::train::{load_images, run, LoopOptions, TrainConfig};

fn setup(
    name: &str,
) -> (
    std::path::PathBuf,
    Vec<nerfpp::train::TrainImage>,
    TrainConfig,
) {
    let root = tmp_dir("train", name);
    let opts = nerfpp::scene::synth::SynthOptions {
        width: 16,
        height: 12,
        n_train: 6,
        n_test: 2,
        n_path: 2,
        seed: 3,
    };
    let ds = nerfpp::scene::synth::write(&opts, &root.join("scene"), &|_, _| {}).expect("synth");
    let images = load_images(&ds.splits["train"], [1.0; 3]).expect("images");
    let mut cfg = TrainConfig::preset("tiny").expect("preset");
    cfg.model = ModelConfig {
        netdepth: 2,
        netwidth: 16,
        max_freq_log2: 4,
        max_freq_log2_viewdirs: 2,
        cascade_samples: vec![8, 8],
        skips: vec![4],
        background: Default::default(),
    };
    cfg.n_rand = 64;
    cfg.checkpoint_every = 3;
    cfg.eval_every = 0;
    (root, images, cfg)
}

/// `run` into `dir` (resuming when asked), every step reported to `on_step`.
fn train_into(
    ctx: &nerfpp::gpu::Context,
    cfg: &TrainConfig,
    images: &[nerfpp::train::TrainImage],
    dir: &std::path::Path,
    resume: bool,
    on_step: &mut dyn FnMut(&nerfpp::train::StepReport),
) -> nerfpp::model::Model {
    train_leg(ctx, cfg, images, dir, resume, None, on_step)
}

/// [`train_into`] stopping after `stop_after` steps of this leg (as a kill after that
/// step's checkpoint leaves the run).
fn train_leg(
    ctx: &nerfpp::gpu::Context,
    cfg: &TrainConfig,
    images: &[nerfpp::train::TrainImage],
    dir: &std::path::Path,
    resume: bool,
    stop_after: Option<u64>,
    on_step: &mut dyn FnMut(&nerfpp::train::StepReport),
) -> nerfpp::model::Model {
    let opts = LoopOptions {
        resume,
        stop_after,
        ..Default::default()
    };
    run(ctx, cfg, images, None, dir, &opts, on_step).expect("run")
}

/// Every parameter of the resumed run equals the uninterrupted run's, bit for bit.
fn assert_same_parameters(straight: &nerfpp::model::Model, resumed: &nerfpp::model::Model) {
    let (a, b) = (straight.named_tensors(), resumed.named_tensors());
    assert_eq!(a.len(), b.len());
    for ((na, _, da), (nb, _, db)) in a.iter().zip(&b) {
        assert_eq!(na, nb);
        let same = da.len() == db.len()
            && da
                .iter()
                .zip(db.iter())
                .all(|(x, y)| x.to_bits() == y.to_bits());
        assert!(
            same,
            "`{na}`: resumed parameters differ from the uninterrupted run"
        );
    }
}

/// A 4-view 16x12 built-in scene (1 test view) in `root/scene` for the CLI runs.
fn small_scene(root: &std::path::Path, seed: u64) {
    let opts = nerfpp::scene::synth::SynthOptions {
        width: 16,
        height: 12,
        n_train: 4,
        n_test: 1,
        n_path: 1,
        seed,
    };
    nerfpp::scene::synth::write(&opts, &root.join("scene"), &|_, _| {}).expect("synth");
}

#[test]
fn resume_reproduces_an_uninterrupted_run() {
    let Some(ctx) = gpu() else { return };
    let (root, images, mut cfg) = setup("resume");
    cfg.iters = Some(6);
    let straight = train_into(&ctx, &cfg, &images, &root.join("a"), false, &mut |_| {});
    // The same run stopped after 3 steps (as a kill after the step-3 checkpoint leaves it), then resumed.
    train_leg(
        &ctx,
        &cfg,
        &images,
        &root.join("b"),
        false,
        Some(3),
        &mut |_| {},
    );
    let resumed = train_into(&ctx, &cfg, &images, &root.join("b"), true, &mut |_| {});
    assert_same_parameters(&straight, &resumed);
    // The checkpoint is a model the renderer reads, marked with the run's numeric mode (robust
    // by default for models trained by nerfpp).
    let m =
        nerfpp::model::Model::load(&root.join("b/model.safetensors")).expect("checkpoint loads");
    assert_eq!(m.metadata.get("step").map(String::as_str), Some("6"));
    assert_eq!(m.numeric_mode(), cfg.numeric);
    assert_eq!(cfg.numeric, nerfpp::model::NumericMode::Robust);
    let lines = std::fs::read_to_string(root.join("b/metrics.jsonl"))
        .expect("metrics")
        .lines()
        .count();
    assert_eq!(lines, 6, "one metrics line per step across both halves");
    assert_no_validation_errors(&ctx);
    let _ = std::fs::remove_dir_all(&root);
}

/// Occupancy-guided training resumes exactly: the grid in use at a checkpoint is saved with it
/// and restored, so a run killed between two grid rebuilds continues with the same grid and
/// ends at the uninterrupted run's parameters, bit for bit; and the grid really left samples
/// out.
#[test]
fn resume_with_an_occupancy_grid_continues_with_the_checkpoints_grid() {
    let Some(ctx) = gpu() else { return };
    let (root, images, mut cfg) = setup("resume_grid");
    cfg.iters = Some(7);
    cfg.grid = nerfpp::train::GridConfig {
        res: 8,
        warmup: 2,
        every: 3,
        alpha: 0.3,
    };
    let mut shares = Vec::new();
    let straight = train_into(&ctx, &cfg, &images, &root.join("a"), false, &mut |r| {
        shares.push(r.evaluated)
    });
    eprintln!("evaluated share per step: {shares:.3?}");
    assert!(
        shares[..2].iter().all(|s| *s == 1.0),
        "warm-up steps cull nothing"
    );
    assert!(
        shares[2..].iter().all(|s| *s < 0.95),
        "the grid left out too little: {shares:?}"
    );
    // Killed after the step-3 checkpoint: the grid built before step 3 (at 2) is in use until
    // the rebuild before step 6.
    train_leg(
        &ctx,
        &cfg,
        &images,
        &root.join("b"),
        false,
        Some(3),
        &mut |_| {},
    );
    let optim = std::fs::read_dir(root.join("b/checkpoints"))
        .expect("checkpoints")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| p.to_string_lossy().contains("optim_"))
        .expect("optimizer file");
    let grid = nerfpp::train::load_grid(&optim)
        .expect("reads")
        .expect("a grid");
    assert_eq!(grid.res, 8);
    let mut resumed_shares = Vec::new();
    let resumed = train_into(&ctx, &cfg, &images, &root.join("b"), true, &mut |r| {
        resumed_shares.push(r.evaluated)
    });
    assert_eq!(
        resumed_shares,
        shares[3..],
        "the resumed steps evaluated other samples"
    );
    assert_same_parameters(&straight, &resumed);
    assert_no_validation_errors(&ctx);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn training_lowers_the_loss_on_the_built_in_scene() {
    let Some(ctx) = gpu() else { return };
    let (root, images, mut cfg) = setup("loss");
    cfg.iters = Some(60);
    cfg.lr = 5e-3;
    // The gradients and Adam lower the loss (at a constant rate; the schedule is tested apart).
    cfg.lr_decay = nerfpp::train::LrDecay::Official;
    let mut losses = Vec::new();
    train_into(&ctx, &cfg, &images, &root.join("run"), false, &mut |r| {
        losses.push(r.loss[1])
    });
    let first: f64 = losses[..10].iter().sum::<f64>() / 10.0;
    let last: f64 = losses[losses.len() - 10..].iter().sum::<f64>() / 10.0;
    eprintln!("fine-level loss: first 10 steps {first:.4}, last 10 steps {last:.4}");
    assert!(last < 0.7 * first, "loss {first:.4} -> {last:.4}");
    assert!(losses.iter().all(|l| l.is_finite()));
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn train_cli_runs_resumes_and_rejects_bad_input() {
    if gpu().is_none() {
        return;
    }
    let root = tmp_dir("train", "cli");
    small_scene(&root, 5);
    std::fs::write(root.join("cfg.json"), r#"{"model": {"netdepth": 2, "netwidth": 16, "max_freq_log2": 4, "max_freq_log2_viewdirs": 2, "cascade_samples": [8, 8], "skips": [4]}, "n_rand": 32, "eval_every": 2}"#).expect("cfg");
    let run = |extra: &[&str]| {
        let mut args: Vec<String> = vec![
            "train".to_string(),
            "--data".to_string(),
            root.join("scene").to_str().expect("utf8").to_string(),
            "--out".to_string(),
            root.join("run").to_str().expect("utf8").to_string(),
            "--config".to_string(),
            root.join("cfg.json").to_str().expect("utf8").to_string(),
        ];
        args.extend(extra.iter().map(|s| s.to_string()));
        nerfpp_cmd().args(&args).output().expect("runs")
    };
    let st = run(&["--iters", "2"]);
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let st = run(&["--iters", "3", "--resume"]);
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    assert!(
        String::from_utf8_lossy(&st.stdout).contains("step 3"),
        "{}",
        String::from_utf8_lossy(&st.stdout)
    );
    let metrics = std::fs::read_to_string(root.join("run/metrics.jsonl")).expect("metrics");
    assert_eq!(metrics.lines().count(), 3);
    assert!(
        metrics.lines().nth(1).expect("line").contains("test_psnr"),
        "held-out PSNR every 2 steps"
    );
    // The evaluations' time is recorded (it is off the --minutes clock).
    let line: serde_json::Value =
        serde_json::from_str(metrics.lines().nth(1).expect("line")).expect("json");
    let (eval_s, secs) = (
        line["eval_seconds"].as_f64().expect("eval_seconds"),
        line["seconds"].as_f64().expect("seconds"),
    );
    assert!(eval_s > 0.0 && eval_s < secs, "eval {eval_s} s of {secs} s");
    // The curves people look at: psnr.png, drawn at each evaluation from metrics.jsonl, with
    // the resumed run's clock continuing the first run's.
    let png = image::open(root.join("run/psnr.png")).expect("psnr.png decodes");
    assert_eq!((png.width(), png.height()), (1000, 600));
    let curves = nerfpp::train::read_curves(&root.join("run/metrics.jsonl")).expect("curves");
    let (train, test) = (&curves.train, &curves.test);
    assert_eq!((train.len(), test.len(), curves.lr.len()), (3, 2, 3));
    assert!(train.windows(2).all(|w| w[1].0 >= w[0].0), "{train:?}");
    bad_flags_are_clear_errors_before_any_step(&root);
    let _ = std::fs::remove_dir_all(&root);
}

/// `train --minutes` without --preset measures the device and trains the preset its budget
/// suits, saying so; the measurement follows the library's rule (`pick_for`), and on a CPU
/// (no budget of minutes buys a larger preset PICK_RAYS rays there) it is tiny.
#[test]
fn a_time_budget_without_a_preset_picks_the_preset_for_the_device() {
    let Some(ctx) = gpu() else { return };
    let pick = nerfpp::train::pick_preset(&ctx, 15.0, nerfpp::nerf::MlpChoice::Auto).expect("pick");
    assert!(
        pick.macs_per_s > 0.0 && pick.probe_seconds.is_some_and(|s| s > 0.0),
        "{pick:?}"
    );
    assert_eq!(
        pick.preset,
        nerfpp::train::pick_for(pick.macs_per_s, 900.0).preset
    );
    if ctx.info().kind == "CPU" {
        assert_eq!(pick.preset, "tiny", "{}", pick.describe());
    }
    let root = tmp_dir("train", "pick");
    small_scene(&root, 9);
    let run = root.join("run");
    let out = nerfpp_cmd()
        .args(["train", "--data"])
        .arg(root.join("scene"))
        .arg("--out")
        .arg(&run)
        .args(["--minutes", "0.01", "--eval-every", "0"])
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let said = format!("preset `{}` for this budget", pick.preset);
    assert!(stderr.contains(&said), "`{said}` not in:\n{stderr}");
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("train.json")).expect("train.json"))
            .expect("json");
    assert_eq!(saved["preset"], pick.preset);
    // A resume keeps the run's preset: nothing is measured again.
    let out = nerfpp_cmd()
        .args(["train", "--data"])
        .arg(root.join("scene"))
        .arg("--out")
        .arg(&run)
        .args(["--minutes", "0.02", "--eval-every", "0", "--resume"])
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(!stderr.contains("for this budget"), "{stderr}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_checkpoint_is_one_unit_and_resume_keeps_the_run() {
    let Some(ctx) = gpu() else { return };
    let (root, images, mut cfg) = setup("unit");
    cfg.checkpoint_every = 1;
    let go = |cfg: &TrainConfig, dir: &str, resume: bool| {
        run(
            &ctx,
            cfg,
            &images,
            None,
            &root.join(dir),
            &LoopOptions {
                resume,
                ..Default::default()
            },
            &mut |_| {},
        )
        .map(|_| ())
        .map_err(|e| e.to_string())
    };
    cfg.iters = Some(3);
    go(&cfg, "three", false).expect("run");
    cfg.iters = Some(4);
    go(&cfg, "four", false).expect("run");
    // One committed checkpoint: the manifest names the step's model and optimizer files.
    let m: nerfpp::train::Manifest = serde_json::from_str(
        &std::fs::read_to_string(root.join("four/checkpoint.json")).expect("manifest"),
    )
    .expect("manifest");
    assert_eq!(m.step, 4);
    assert!(
        root.join("four").join(&m.model).is_file() && root.join("four").join(&m.optim).is_file()
    );
    // A folder with a checkpoint is not overwritten by a run without --resume.
    let err = go(&cfg, "four", false).expect_err("refused");
    assert!(
        err.ends_with("already holds a training run (a checkpoint)"),
        "{err}"
    );
    // A manifest whose step does not match its files: refused, naming both steps.
    let tampered = root.join("four/checkpoint.json");
    let good = std::fs::read_to_string(&tampered).expect("manifest");
    std::fs::write(&tampered, good.replace("\"step\": 4", "\"step\": 3")).expect("write");
    let err = go(&cfg, "four", true).expect_err("mismatch refused");
    assert!(
        err.contains("does not match") && err.contains("step 4"),
        "{err}"
    );
    std::fs::write(&tampered, &good).expect("restore");
    // An older run folder (model + optimizer side by side, no manifest) of mismatched steps.
    let legacy = root.join("legacy");
    std::fs::create_dir_all(&legacy).expect("dir");
    std::fs::copy(
        root.join("four").join(&m.model),
        legacy.join("model.safetensors"),
    )
    .expect("copy");
    std::fs::copy(
        root.join("three/checkpoints/optim_00000003.safetensors"),
        legacy.join("optim.safetensors"),
    )
    .expect("copy");
    let err = go(&cfg, "legacy", true).expect_err("legacy mismatch refused");
    assert!(err.contains("step 4") && err.contains("step 3"), "{err}");
    // Resume keeps the run's settings: a different learning rate or seed is refused.
    let changes: [fn(&mut TrainConfig); 3] = [|c| c.lr *= 2.0, |c| c.seed += 1, |c| c.n_rand += 1];
    for change in changes {
        let mut other = cfg.clone();
        change(&mut other);
        let err = go(&other, "four", true).expect_err("changed setting refused");
        // The setting named as the library names it (the CLI says `--resume`).
        assert!(
            err.starts_with("resume: ") && err.contains("train.json"),
            "{err}"
        );
    }
    // Steps a killed run logged past its checkpoint (and half a line) are dropped on resume.
    {
        use std::io::Write as _;
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(root.join("four/metrics.jsonl"))
            .expect("metrics");
        write!(f, "{{\"step\": 5, \"loss\": [1.0]}}\n{{\"step\": 6, \"lo").expect("write");
    }
    cfg.iters = Some(6);
    go(&cfg, "four", true).expect("resumes");
    let steps: Vec<u64> = std::fs::read_to_string(root.join("four/metrics.jsonl"))
        .expect("metrics")
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).expect("json")["step"]
                .as_u64()
                .expect("step")
        })
        .collect();
    assert_eq!(steps, vec![1, 2, 3, 4, 5, 6]);
    let saved: TrainConfig = serde_json::from_str(
        &std::fs::read_to_string(root.join("four/train.json")).expect("train.json"),
    )
    .expect("config");
    assert_eq!(saved.iters, Some(6), "the safe change is recorded");
    let _ = std::fs::remove_dir_all(&root);
}

/// Bad chunks and grids, and an unknown config field: clear errors naming the flag or the
/// file, before any step (this model's chunk quantum is 16 rays: 20 is not a multiple, 48 is
/// but exceeds --rays 32).
fn bad_flags_are_clear_errors_before_any_step(root: &std::path::Path) {
    for (flags, want) in [
        (&["--train-chunk", "0"][..], "--train-chunk 0"),
        (&["--train-chunk", "20"][..], "multiple of 16"),
        (&["--train-chunk", "48"][..], "larger than"),
        (&["--grid", "3"][..], "--grid 3"),
        (
            &["--grid", "16", "--grid-alpha", "1.5"][..],
            "--grid-alpha 1.5",
        ),
        (&["--grid", "16", "--grid-every", "0"][..], "--grid-every 0"),
    ] {
        let mut args = vec!["--iters", "1"];
        args.extend_from_slice(flags);
        let out = tmp_dir("train", "cli_bad");
        let st = nerfpp_cmd()
            .args([
                "train",
                "--data",
                root.join("scene").to_str().expect("utf8"),
                "--out",
                out.to_str().expect("utf8"),
                "--config",
                root.join("cfg.json").to_str().expect("utf8"),
            ])
            .args(&args)
            .output()
            .expect("runs");
        let err = String::from_utf8_lossy(&st.stderr);
        assert!(
            !st.status.success() && err.contains(want) && !err.contains("panicked"),
            "{flags:?}: {err}"
        );
        assert!(
            !out.join("metrics.jsonl").exists()
                || std::fs::read_to_string(out.join("metrics.jsonl"))
                    .expect("reads")
                    .is_empty(),
            "{flags:?}: a step ran"
        );
        let _ = std::fs::remove_dir_all(&out);
    }
    std::fs::write(root.join("bad.json"), r#"{"n_rays": 3}"#).expect("cfg");
    let st = nerfpp_cmd()
        .args([
            "train",
            "--data",
            root.join("scene").to_str().expect("utf8"),
            "--out",
            root.join("run2").to_str().expect("utf8"),
            "--config",
            root.join("bad.json").to_str().expect("utf8"),
        ])
        .output()
        .expect("runs");
    let err = String::from_utf8_lossy(&st.stderr);
    assert!(
        !st.status.success()
            && err.contains("bad.json")
            && err.contains("unknown field `n_rays`")
            && !err.contains("panicked"),
        "{err}"
    );
}
