//! Data safety where folders are shared and files are hostile: one process per run or output
//! folder (a requeued job meets the one still running), a resume keeps the run's own settings
//! and data, nothing nerfpp did not write is deleted or overwritten, view names from a capture
//! never become paths outside `--out` nor overwrite each other, a re-render never mixes frames
//! of two models, and empty or absurd sizes are clear errors.

mod common;
use common::*;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn train(root: &Path, data: &Path, run: &Path, extra: &[&str]) -> Command {
    train_cmd(root, data, run, extra)
}

fn setup(name: &str) -> (PathBuf, PathBuf) {
    small_scene("shared", name)
}

/// Waits until `path` exists (a process started), at most `limit`.
fn wait_for(path: &Path, limit: Duration) {
    let t = Instant::now();
    while !path.exists() {
        assert!(t.elapsed() < limit, "{} never appeared", path.display());
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn a_second_process_on_a_run_or_output_folder_is_refused_and_a_killed_one_leaves_no_lock() {
    if gpu().is_none() {
        return;
    }
    let (root, data) = setup("lock");
    let run = root.join("run");
    // The first run trains for a long time (a job the scheduler requeued while it still runs).
    let mut first = train(&root, &data, &run, &["--iters", "1000000"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawns");
    wait_for(&run.join("checkpoint.json"), Duration::from_secs(120));
    let second = train(&root, &data, &run, &["--iters", "1000000", "--resume"])
        .output()
        .expect("runs");
    fails_with(
        &second,
        &[
            "in use by another nerfpp process",
            &format!("pid {}", first.id()),
            "nerfpp train",
        ],
    );
    // The first run went on untouched: its checkpoint is still the one it commits.
    assert!(run.join("checkpoint.json").is_file());
    // kill -9: the kernel drops the lock with the process; the run resumes at once.
    first.kill().expect("kill");
    first.wait().expect("reaped");
    ok(&train(&root, &data, &run, &["--iters", "3", "--resume"])
        .output()
        .expect("runs"));

    // Two renders into one folder: the second is refused; shards of one job share it.
    let out = root.join("frames");
    let mut slow = render_path_cmd(&data, &out)
        .args(["--scale", "8"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawns");
    wait_for(&out.join("frames.json"), Duration::from_secs(60));
    let other = render_path_cmd(&data, &out).output().expect("runs");
    let alive = slow.try_wait().expect("status").is_none();
    if alive {
        fails_with(
            &other,
            &["in use by another nerfpp process", "nerfpp render"],
        );
    }
    let _ = slow.kill();
    let _ = slow.wait();
    assert!(
        alive,
        "the slow render ended before the second started; nothing was checked"
    );
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_resume_before_the_first_checkpoint_keeps_the_runs_settings_and_checks_its_data() {
    if gpu().is_none() {
        return;
    }
    let (root, data) = setup("resume");
    let run = root.join("run");
    std::fs::write(
        root.join("cfg.json"),
        SMALL_TRAIN_CFG.replace("\"checkpoint_every\": 1", "\"checkpoint_every\": 1000"),
    )
    .expect("cfg");
    // Lost on an early submission: train.json exists, no checkpoint does.
    let lost = train(
        &root,
        &data,
        &run,
        &["--iters", "50", "--rays", "24", "--lr", "1e-3"],
    )
    .env("NERFPP_INJECT_DEVICE_LOST", "12")
    .output()
    .expect("runs");
    fails_with(&lost, &["device was lost"]);
    assert!(run.join("train.json").is_file() && !run.join("checkpoint.json").exists());
    // Without --resume the folder is not silently restarted.
    fails_with(
        &train(&root, &data, &run, &["--iters", "2"])
            .output()
            .expect("runs"),
        &["already holds a training run", "--resume"],
    );
    // --resume with no flags: the run's own 24 rays at lr 1e-3, not the preset's.
    let mut c = nerfpp_cmd();
    c.arg("train")
        .arg("--data")
        .arg(&data)
        .arg("--out")
        .arg(&run)
        .args(["--resume", "--iters", "2"]);
    ok(&c.output().expect("runs"));
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("train.json")).expect("json"))
            .expect("json");
    assert_eq!(cfg["n_rand"], 24, "{cfg}");
    assert_eq!(cfg["lr"], 1e-3, "{cfg}");
    // What the run depends on is recorded.
    let rec = &cfg["recorded"];
    assert!(rec["mlp"].is_string() && rec["device"].is_string(), "{cfg}");
    // And the driver with its version (lavapipe's: `llvmpipe Mesa 25.0.7 …`).
    assert!(
        rec["driver"].as_str().is_some_and(|d| !d.is_empty()),
        "{cfg}"
    );
    assert_eq!(
        rec["dataset_sha256"].as_str().map(str::len),
        Some(64),
        "{cfg}"
    );
    // Another capture under the same run: refused, the run folder unchanged.
    let other = root.join("other");
    synth_scene(&other, (16, 12), (3, 1, 4), 5);
    let before = std::fs::read(run.join("train.json")).expect("read");
    let mut c = nerfpp_cmd();
    c.arg("train")
        .arg("--data")
        .arg(&other)
        .arg("--out")
        .arg(&run)
        .args(["--resume", "--iters", "4"]);
    fails_with(
        &c.output().expect("runs"),
        &["other cameras", "train into a new folder"],
    );
    assert_eq!(std::fs::read(run.join("train.json")).expect("read"), before);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn files_nerfpp_did_not_write_are_kept() {
    if gpu().is_none() {
        return;
    }
    let (root, data) = setup("keep");
    let run = root.join("run");
    ok(&train(&root, &data, &run, &["--iters", "2"])
        .output()
        .expect("runs"));
    let mine = run.join("checkpoints").join("notes.txt");
    std::fs::write(&mine, b"my notes").expect("write");
    let near_miss = run
        .join("checkpoints")
        .join("model_00000001.safetensors.bak");
    std::fs::write(&near_miss, b"a backup").expect("write");
    ok(&train(&root, &data, &run, &["--iters", "5", "--resume"])
        .output()
        .expect("runs"));
    assert_eq!(std::fs::read(&mine).expect("kept"), b"my notes");
    assert!(near_miss.is_file());
    // Older checkpoints of nerfpp's own naming are gone; the committed one stays.
    let names: Vec<String> = std::fs::read_dir(run.join("checkpoints"))
        .expect("dir")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".safetensors"))
        .collect();
    assert_eq!(names.len(), 2, "{names:?}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn import_model_never_writes_over_a_run() {
    let root = tmp_dir("shared", "import");
    let run = root.join("legacy");
    std::fs::create_dir_all(&run).expect("dir");
    std::fs::write(run.join("train.json"), b"{\"a legacy run\": true}").expect("write");
    let o = nerfpp_cmd()
        .arg("import-model")
        .arg(fixture("official/model_000096.pth"))
        .arg("--args")
        .arg(fixture("official/args.txt"))
        .arg("--out")
        .arg(root.join("m.safetensors"))
        .arg("--run")
        .arg(&run)
        .output()
        .expect("runs");
    fails_with(&o, &["already holds a training run", "train.json"]);
    assert_eq!(
        std::fs::read(run.join("train.json")).expect("kept"),
        b"{\"a legacy run\": true}"
    );
    let _ = std::fs::remove_dir_all(&root);
}

/// A `cam_dict_norm.json` capture whose views are named `names`, with tiny images.
fn camdict_capture(dir: &Path, names: &[&str]) {
    std::fs::create_dir_all(dir).expect("dir");
    let mut m = serde_json::Map::new();
    for (i, n) in names.iter().enumerate() {
        let t = 0.1 * i as f64;
        m.insert(
            n.to_string(),
            serde_json::json!({
                "K": [8.0, 0.0, 4.0, 0.0, 0.0, 8.0, 3.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0],
                "W2C": [1.0, 0.0, 0.0, t, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0],
                "img_size": [8, 6]
            }),
        );
    }
    std::fs::write(
        dir.join("cam_dict_norm.json"),
        serde_json::to_string(&m).expect("json"),
    )
    .expect("write");
}

/// Every file below `dir`.
fn files_below(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p)
            } else {
                out.push(p)
            }
        }
    }
    out
}

#[test]
fn view_names_stay_inside_the_output_folder_and_never_collide() {
    let root = tmp_dir("shared", "names");
    let outside = root.join("outside");
    std::fs::create_dir_all(&outside).expect("dir");
    let escape = outside.join("escaped");
    let src = root.join("capture");
    let names = [
        // Sorted first: the every-8th test view, so that the colliding pair below is in train.
        "0/0000.png",
        "a/0001.png",
        "b/0001.png",
        "c/0002.png",
        "d/0003.png",
        "e/0004.png",
        "f/0005.png",
        "g/0006.png",
    ];
    camdict_capture(&src, &names);
    let out = root.join("imported");
    let o = nerfpp_cmd()
        .args(["import"])
        .arg(&src)
        .arg("--out")
        .arg(&out)
        .arg("--no-normalize")
        .output()
        .expect("runs");
    ok(&o);
    // Nothing outside --out; every view has its own pose file.
    assert!(
        files_below(&outside).is_empty(),
        "{:?}",
        files_below(&outside)
    );
    assert!(
        !root.join("sneaky.txt").exists()
            && !root.parent().expect("tmp").join("sneaky.txt").exists()
    );
    let poses: Vec<PathBuf> = files_below(&out)
        .into_iter()
        .filter(|p| {
            p.extension().is_some_and(|e| e == "txt")
                && p.parent().is_some_and(|d| d.ends_with("pose"))
        })
        .collect();
    assert_eq!(poses.len(), names.len(), "{poses:?}");
    assert!(
        out.join("train/pose/a_0001.txt").is_file() && out.join("train/pose/b_0001.txt").is_file()
    );
    // The renames are said and kept in scene.json.
    let scene: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("scene.json")).expect("json"))
            .expect("json");
    assert_eq!(
        scene["view_names"]["train"]["a_0001"], "a/0001.png",
        "{scene}"
    );
    assert!(String::from_utf8_lossy(&o.stdout).contains("a_0001") || stderr(&o).contains("a_0001"));
    // A key that is absolute or climbs out of the capture is refused, naming it, and nothing
    // is written anywhere.
    for hostile in [escape.to_str().expect("utf8"), "../../sneaky.png"] {
        let cap = root.join("hostile");
        let _ = std::fs::remove_dir_all(&cap);
        camdict_capture(&cap, &["ok.png", hostile]);
        let o = nerfpp_cmd()
            .arg("import")
            .arg(&cap)
            .arg("--out")
            .arg(root.join("hostile_out"))
            .arg("--no-normalize")
            .output()
            .expect("runs");
        fails_with(&o, &[hostile, "not a path inside the capture"]);
        assert!(files_below(&outside).is_empty());
        assert!(!root.join("hostile_out").exists());
        assert!(
            !root.join("sneaky.txt").exists()
                && !root.parent().expect("tmp").join("sneaky.txt").exists()
        );
    }
    // A name with nothing left is refused, naming the entry.
    let bad = root.join("bad");
    camdict_capture(&bad, &["ok.png", "sub/.."]);
    let o = nerfpp_cmd()
        .arg("import")
        .arg(&bad)
        .arg("--out")
        .arg(root.join("bad_out"))
        .arg("--no-normalize")
        .output()
        .expect("runs");
    fails_with(&o, &["sub/..", "cam_dict_norm.json"]);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_rerender_with_another_model_never_keeps_the_old_frames() {
    if gpu().is_none() {
        return;
    }
    let (root, data) = setup("stale");
    let out = root.join("frames");
    ok(&render_path_cmd(&data, &out).output().expect("runs"));
    let first = std::fs::read(out.join("0000.png")).expect("frame");
    // The same job again: every frame skipped as complete.
    let again = render_path_cmd(&data, &out).output().expect("runs");
    ok(&again);
    assert!(
        String::from_utf8_lossy(&again.stdout).contains("4 skipped"),
        "{}",
        String::from_utf8_lossy(&again.stdout)
    );
    // Another model into the same folder: refused without --force.
    let other = || render_path_cmd_with(&fixture("official/model.safetensors"), &data, &out);
    fails_with(
        &other().output().expect("runs"),
        &["another model", "--force"],
    );
    assert_eq!(std::fs::read(out.join("0000.png")).expect("frame"), first);
    // Other settings likewise; with --overwrite every frame is rendered again.
    fails_with(
        &render_path_cmd(&data, &out)
            .args(["--samples", "12,12"])
            .output()
            .expect("runs"),
        &["other settings"],
    );
    let o = other().arg("--overwrite").output().expect("runs");
    ok(&o);
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("rendered 4 frames (0 skipped"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    assert_ne!(std::fs::read(out.join("0000.png")).expect("frame"), first);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn empty_and_absurd_sizes_are_clear_errors_or_empty_results() {
    let root = tmp_dir("shared", "empty");
    // No test views: a scene without a test split.
    let o = nerfpp_cmd()
        .args([
            "synth", "--width", "8", "--height", "6", "--train", "2", "--test", "0", "--path", "0",
            "--out",
        ])
        .arg(root.join("s"))
        .output()
        .expect("runs");
    ok(&o);
    assert!(root.join("s/train/pose").is_dir() && !root.join("s/test").exists());
    let o = nerfpp_cmd()
        .args(["path", "orbit", "--frames", "0", "--data"])
        .arg(root.join("s"))
        .arg("--out")
        .arg(root.join("p"))
        .output()
        .expect("runs");
    fails_with(&o, &["--frames", "at least 1"]);
    // A 200-byte model asking for a network of 2,000,000 x 100,000,000: refused at once.
    for (key, v) in [("netwidth", "2000000"), ("netdepth", "100000000")] {
        let cfg = format!(
            "{{\"netdepth\": 4, \"netwidth\": 64, \"max_freq_log2\": 6, \"max_freq_log2_viewdirs\": 2, \"cascade_samples\": \"16,32\"}}"
        )
        .replace(&format!("\"{key}\": {}", if key == "netwidth" { "64" } else { "4" }), &format!("\"{key}\": {v}"));
        let header = format!(
            "{{\"__metadata__\": {{\"config\": {}}}}}",
            serde_json::to_string(&cfg).expect("json")
        );
        let mut bytes = (header.len() as u64).to_le_bytes().to_vec();
        bytes.extend_from_slice(header.as_bytes());
        assert!(bytes.len() < 300);
        let model = root.join(format!("{key}.safetensors"));
        std::fs::write(&model, &bytes).expect("write");
        let rays = root.join("rays.json");
        std::fs::write(&rays, r#"{"ray_o": [[0, 0, 0]], "ray_d": [[0, 0, 1]]}"#).expect("write");
        let t = Instant::now();
        let o = nerfpp_cmd()
            .arg("render-rays")
            .arg("--model")
            .arg(&model)
            .arg("--rays")
            .arg(&rays)
            .arg("--out")
            .arg(root.join("o.json"))
            .output()
            .expect("runs");
        fails_with(
            &o,
            &[&format!("{key}.safetensors"), "the kernels hold at most"],
        );
        assert!(t.elapsed() < Duration::from_secs(30), "{:?}", t.elapsed());
    }
    let _ = std::fs::remove_dir_all(&root);
}
