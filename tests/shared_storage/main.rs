//! Shared storage, the second layer, through the CLI: no write through a link nerfpp did not
//! make (lock files, the training log, `checkpoints/`), a frames record that tells the truth
//! about every frame (a forced render that stops half-way, shards of two jobs), no merge into
//! older output (`synth`, `import`, `path`), a video of the job's own frames, every read of a
//! regular file and bounded, paths of a capture inside it, strict COLMAP text, a budget for
//! images, and degenerate cameras refused.

#[path = "../common/mod.rs"]
mod common;
use common::*;

mod captures;
mod frames;
mod links;

use std::path::{Path, PathBuf};

/// A folder with the built-in scene at 16x12 (3 train, 1 test, 4 camera-path views) and the
/// small training configuration.
pub fn setup(name: &str) -> (PathBuf, PathBuf) {
    small_scene("storage", name)
}

/// `nerfpp train` of `data` into `run` with the small configuration.
pub fn train(root: &Path, data: &Path, run: &Path, extra: &[&str]) -> std::process::Command {
    train_cmd(root, data, run, extra)
}

/// Runs `cmd` to its end, failing the test if it takes longer than `limit` (a hang).
pub fn output_within(
    cmd: &mut std::process::Command,
    limit: std::time::Duration,
) -> std::process::Output {
    use std::process::Stdio;
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawns");
    let t = std::time::Instant::now();
    while child.try_wait().expect("waits").is_none() {
        if t.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("still running after {limit:?}: a hang");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    child.wait_with_output().expect("output")
}

/// Every file below `dir` with its bytes (what a refused command must leave as it was).
pub fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in rd.flatten() {
            let p = e.path();
            let t = e.file_type().expect("type");
            if t.is_dir() {
                stack.push(p);
            } else if t.is_file() {
                out.push((p.clone(), std::fs::read(&p).expect("read")));
            }
        }
    }
    out.sort();
    out
}
