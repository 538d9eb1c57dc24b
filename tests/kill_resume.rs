//! Real kills: `nerfpp train` and `nerfpp render --path` are SIGKILLed at random moments (many
//! seeds, checkpoint and frame writes included) and re-run until they finish; the result must be
//! bit-identical to an uninterrupted run, with no temporary file left behind.
//!
//! NERFPP_KILL_POINTS_TRAIN / NERFPP_KILL_POINTS_RENDER set how many kills each test makes
//! (default 50 and 20).

mod common;
use common::*;
use nerfpp::model::SplitMix64;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn kill_points(var: &str, default: usize) -> usize {
    std::env::var(var)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Runs `cmd` to completion; panics with its stderr if it fails.
fn run_ok(mut cmd: Command, what: &str) -> Duration {
    let t = Instant::now();
    let out = cmd.output().expect("runs");
    assert!(
        out.status.success(),
        "{what}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    t.elapsed()
}

/// How a leg of a chain ended.
enum Leg {
    Killed,
    /// It finished (and succeeded) before the kill, after this long.
    Finished(Duration),
}

/// Starts `cmd` and SIGKILLs it after `delay` unless it finished first (a finished run must have
/// succeeded).
fn run_and_kill(mut cmd: Command, delay: Duration, what: &str) -> Leg {
    let mut child = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawns");
    let t = Instant::now();
    loop {
        if let Some(status) = child.try_wait().expect("waits") {
            let mut err = String::new();
            use std::io::Read as _;
            if let Some(mut e) = child.stderr.take() {
                let _ = e.read_to_string(&mut err);
            }
            assert!(status.success(), "{what} (not killed) failed: {err}");
            return Leg::Finished(t.elapsed());
        }
        if t.elapsed() >= delay {
            child.kill().expect("SIGKILL");
            let _ = child.wait();
            return Leg::Killed;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Where a chain's first leg finished before its kill (`took`, a whole uninterrupted run), the
/// CPU is quicker than when the reference ran (the sibling test shares it): the run's times
/// (`whole`, and `startup` in proportion) follow the quicker run, so later kills land inside it.
fn follow_quicker(took: Duration, whole: &mut Duration, startup: Option<&mut Duration>) {
    if took < *whole {
        if let Some(s) = startup {
            *s = s.mul_f64(took.as_secs_f64() / whole.as_secs_f64());
        }
        *whole = took;
    }
}

fn uniform(rng: &mut SplitMix64, lo: Duration, hi: Duration) -> Duration {
    let u = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    lo + (hi.saturating_sub(lo)).mul_f64(u)
}

/// Every file under `dir` (relative names, sorted).
fn tree(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("dir").flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(
                    p.strip_prefix(dir)
                        .expect("inside")
                        .to_string_lossy()
                        .into_owned(),
                );
            }
        }
    }
    out.sort();
    out
}

fn no_temporaries(dir: &Path) {
    let tmp: Vec<String> = tree(dir)
        .into_iter()
        .filter(|f| f.ends_with(".tmp"))
        .collect();
    assert!(
        tmp.is_empty(),
        "temporary files left in {}: {tmp:?}",
        dir.display()
    );
}

const TRAIN_CFG: &str = r#"{"model": {"netdepth": 2, "netwidth": 16, "max_freq_log2": 4, "max_freq_log2_viewdirs": 2, "cascade_samples": [8, 8], "skips": [4]}, "n_rand": 32, "eval_every": 3, "checkpoint_every": 1}"#;
const TRAIN_ITERS: u64 = 10;

fn train_cmd(root: &Path, run: &Path, resume: bool) -> Command {
    let mut c = nerfpp_cmd();
    c.args([
        "train",
        "--data",
        root.join("scene").to_str().expect("utf8"),
        "--out",
        run.to_str().expect("utf8"),
        "--config",
        root.join("cfg.json").to_str().expect("utf8"),
        "--iters",
        &TRAIN_ITERS.to_string(),
    ]);
    if resume {
        c.arg("--resume");
    }
    c
}

/// Runs an uninterrupted `train` writing to `run`: how long until its first step was recorded,
/// and how long it took in all.
fn timed_train(mut cmd: Command, run: &Path) -> (Duration, Duration) {
    let t = Instant::now();
    let mut child = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawns");
    let mut startup = None;
    let status = loop {
        if let Some(s) = child.try_wait().expect("waits") {
            break s;
        }
        if startup.is_none()
            && std::fs::metadata(run.join("metrics.jsonl"))
                .map(|m| m.len() > 0)
                .unwrap_or(false)
        {
            startup = Some(t.elapsed());
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    assert!(status.success(), "the uninterrupted run failed");
    let whole = t.elapsed();
    (startup.unwrap_or(whole / 2), whole)
}

fn metric_steps(run: &Path) -> Vec<u64> {
    std::fs::read_to_string(run.join("metrics.jsonl"))
        .expect("metrics")
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).expect("a whole JSON line")["step"]
                .as_u64()
                .expect("step")
        })
        .collect()
}

#[test]
fn train_killed_anywhere_resumes_to_the_same_parameters() {
    if gpu().is_none() {
        return;
    }
    let root = tmp_dir("kill", "train");
    synth_scene(&root.join("scene"), (16, 12), (4, 1, 1), 5);
    std::fs::write(root.join("cfg.json"), TRAIN_CFG).expect("cfg");

    // The uninterrupted run, and how long its start-up and its whole run take. It runs twice and
    // the second is timed: the first also fills the driver's shader cache, which on lavapipe can
    // make a cold start many times slower than every later one.
    let reference = root.join("reference");
    let (mut startup, mut whole) = (Duration::ZERO, Duration::ZERO);
    for warm in [false, true] {
        let _ = std::fs::remove_dir_all(&reference);
        (startup, whole) = timed_train(train_cmd(&root, &reference, false), &reference);
        if !warm {
            eprintln!("cold: first step after {startup:?}, {TRAIN_ITERS} steps in {whole:?}");
        }
    }
    let want = nerfpp::model::Model::load(&reference.join("model.safetensors")).expect("model");
    eprintln!("uninterrupted: first step after {startup:?}, {TRAIN_ITERS} steps in {whole:?}");

    let target = kill_points("NERFPP_KILL_POINTS_TRAIN", 50);
    let mut rng = SplitMix64(0x5eed);
    let (mut kills, mut chains) = (0usize, 0usize);
    while kills < target {
        chains += 1;
        assert!(
            chains <= target,
            "too few kills landed ({kills} in {chains} chains)"
        );
        let run = root.join(format!("chain{chains}"));
        let mut legs = 0;
        // Kill, resume, kill, … until a leg finishes.
        loop {
            legs += 1;
            assert!(legs < 100, "the run never finished");
            let delay = uniform(&mut rng, startup / 2, whole + whole / 10);
            match run_and_kill(train_cmd(&root, &run, true), delay, "train --resume") {
                Leg::Killed => kills += 1,
                Leg::Finished(took) => {
                    if legs == 1 {
                        follow_quicker(took, &mut whole, Some(&mut startup));
                    }
                    break;
                }
            }
        }
        let got = nerfpp::model::Model::load(&run.join("model.safetensors")).expect("model");
        assert_eq!(got.metadata.get("step").map(String::as_str), Some("10"));
        for ((name, _, a), (_, _, b)) in got.named_tensors().iter().zip(want.named_tensors().iter())
        {
            let same = a.len() == b.len()
                && a.iter()
                    .zip(b.iter())
                    .all(|(x, y)| x.to_bits() == y.to_bits());
            assert!(
                same,
                "chain {chains}: `{name}` differs from the uninterrupted run"
            );
        }
        assert_eq!(
            metric_steps(&run),
            (1..=TRAIN_ITERS).collect::<Vec<_>>(),
            "chain {chains}: metrics.jsonl holds each step once"
        );
        no_temporaries(&run);
        // One committed checkpoint, beside the record of the files the run wrote.
        let ckpts: Vec<_> = tree(&run.join("checkpoints"))
            .into_iter()
            .filter(|f| f != "written.json")
            .collect();
        assert_eq!(ckpts.len(), 2, "one committed checkpoint: {ckpts:?}");
    }
    eprintln!("{kills} kills over {chains} runs: every run resumed bit-identically");
    let _ = std::fs::remove_dir_all(&root);
}

fn render_cmd(data: &Path, out: &Path) -> Command {
    let mut c = render_path_cmd(data, out);
    c.args(["--outputs", "rgb,depth,bg_lambda", "--tile-rays", "256"]);
    c
}

#[test]
fn render_path_killed_anywhere_finishes_with_identical_frames() {
    if gpu().is_none() {
        return;
    }
    let root = tmp_dir("kill", "render");
    let data = root.join("scene");
    synth_scene(&data, (24, 18), (1, 1, 8), 2);
    let reference = root.join("reference");
    // Timed on its second run, as the training reference is (the first fills shader caches).
    run_ok(render_cmd(&data, &reference), "render");
    let _ = std::fs::remove_dir_all(&reference);
    let mut whole = run_ok(render_cmd(&data, &reference), "render");
    // The frames: not the summaries, the folder's lock or its record of the frames' source.
    let frames: Vec<String> = tree(&reference)
        .into_iter()
        .filter(|f| !f.starts_with("render") && !f.starts_with(".nerfpp.") && f != "frames.json")
        .collect();
    assert_eq!(frames.len(), 8 * 3, "{frames:?}");

    let target = kill_points("NERFPP_KILL_POINTS_RENDER", 20);
    let mut rng = SplitMix64(0xfeed);
    let (mut kills, mut chains) = (0usize, 0usize);
    while kills < target {
        chains += 1;
        assert!(
            chains <= target,
            "too few kills landed ({kills} in {chains} chains)"
        );
        let out: PathBuf = root.join(format!("chain{chains}"));
        let mut legs = 0;
        loop {
            legs += 1;
            assert!(legs < 100, "the render never finished");
            let delay = uniform(&mut rng, whole / 10, whole);
            match run_and_kill(render_cmd(&data, &out), delay, "render") {
                Leg::Killed => kills += 1,
                Leg::Finished(took) => {
                    if legs == 1 {
                        follow_quicker(took, &mut whole, None);
                    }
                    break;
                }
            }
        }
        no_temporaries(&out);
        for f in &frames {
            let a = std::fs::read(reference.join(f)).expect("reference frame");
            let b =
                std::fs::read(out.join(f)).unwrap_or_else(|e| panic!("chain {chains}: {f}: {e}"));
            assert!(
                a == b,
                "chain {chains}: {f} differs from the uninterrupted render"
            );
        }
    }
    eprintln!("{kills} kills over {chains} renders: every frame identical");
    let _ = std::fs::remove_dir_all(&root);
}
