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
    };
    cfg.n_rand = 64;
    cfg.checkpoint_every = 3;
    cfg.eval_every = 0;
    (root, images, cfg)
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
    cfg.iters = 6;
    let straight = run(
        &ctx,
        &cfg,
        &images,
        None,
        &root.join("a"),
        &LoopOptions::default(),
        &mut |_| {},
    )
    .expect("run");
    // The same run stopped after 3 steps (as a kill after the step-3 checkpoint leaves it), then resumed.
    let mut half = cfg.clone();
    half.iters = 3;
    run(
        &ctx,
        &half,
        &images,
        None,
        &root.join("b"),
        &LoopOptions::default(),
        &mut |_| {},
    )
    .expect("first half");
    let resumed = run(
        &ctx,
        &cfg,
        &images,
        None,
        &root.join("b"),
        &LoopOptions {
            resume: true,
            ..Default::default()
        },
        &mut |_| {},
    )
    .expect("resumed");
    let (a, b) = (straight.named_tensors(), resumed.named_tensors());
    let mut worst = 0.0f32;
    for ((na, _, da), (nb, _, db)) in a.iter().zip(&b) {
        assert_eq!(na, nb);
        worst = da
            .iter()
            .zip(db.iter())
            .map(|(x, y)| (x - y).abs())
            .fold(worst, f32::max);
    }
    assert!(
        worst <= 1e-6,
        "resumed parameters differ from the uninterrupted run by {worst:e}"
    );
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

#[test]
fn training_lowers_the_loss_on_the_built_in_scene() {
    let Some(ctx) = gpu() else { return };
    let (root, images, mut cfg) = setup("loss");
    cfg.iters = 60;
    cfg.lr = 5e-3;
    let mut losses = Vec::new();
    run(
        &ctx,
        &cfg,
        &images,
        None,
        &root.join("run"),
        &LoopOptions::default(),
        &mut |r| losses.push(r.loss[1]),
    )
    .expect("run");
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
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn kill_minus_9_leaves_a_readable_checkpoint() {
    if gpu().is_none() {
        return;
    }
    let root = tmp_dir("train", "kill");
    small_scene(&root, 6);
    std::fs::write(root.join("cfg.json"), r#"{"model": {"netdepth": 2, "netwidth": 16, "max_freq_log2": 4, "max_freq_log2_viewdirs": 2, "cascade_samples": [8, 8], "skips": [4]}, "n_rand": 32, "eval_every": 0, "checkpoint_every": 1}"#).expect("cfg");
    let run = root.join("run");
    let mut child = nerfpp_cmd()
        .args([
            "train",
            "--data",
            root.join("scene").to_str().expect("utf8"),
            "--out",
            run.to_str().expect("utf8"),
            "--config",
            root.join("cfg.json").to_str().expect("utf8"),
            "--iters",
            "100000",
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("spawns");
    let t0 = std::time::Instant::now();
    while !run.join("model.safetensors").is_file() && t0.elapsed().as_secs() < 120 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    // Kill it mid-run, a few checkpoints later, at an arbitrary moment.
    std::thread::sleep(std::time::Duration::from_millis(700));
    child.kill().expect("SIGKILL");
    let _ = child.wait();
    let m = nerfpp::model::Model::load(&run.join("model.safetensors"))
        .expect("the last checkpoint is a readable model");
    let (mm, vv, step) = nerfpp::train::load_optimizer(&run.join("optim.safetensors"))
        .expect("and a readable optimizer state");
    assert!(step >= 1 && mm.len() == vv.len() && !mm.is_empty());
    assert!(
        m.metadata
            .get("step")
            .and_then(|s| s.parse::<u32>().ok())
            .expect("step")
            <= step,
        "the model is never newer than its optimizer state"
    );
    // And the run resumes from it.
    let st = nerfpp_cmd()
        .args([
            "train",
            "--data",
            root.join("scene").to_str().expect("utf8"),
            "--out",
            run.to_str().expect("utf8"),
            "--config",
            root.join("cfg.json").to_str().expect("utf8"),
            "--iters",
            &(step + 1).to_string(),
            "--resume",
        ])
        .output()
        .expect("runs");
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let _ = std::fs::remove_dir_all(&root);
}
