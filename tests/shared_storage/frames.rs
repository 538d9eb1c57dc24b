//! A frames record that tells the truth about every frame, shards that agree, `video` of the
//! job's own frames.

use super::*;

/// The render of the path with another model (the official checkpoint's weights).
fn other_model(data: &Path, out: &Path) -> std::process::Command {
    render_path_cmd_with(&fixture("official/model.safetensors"), data, out)
}

/// `nerfpp video DIR --out VIDEO`.
fn video(dir: &Path, to: &Path) -> std::process::Output {
    nerfpp_cmd()
        .arg("video")
        .arg(dir)
        .arg("--out")
        .arg(to)
        .output()
        .expect("runs")
}

fn stdout(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The frames of the built-in scene's 4-view camera path, in order.
fn frame_names() -> Vec<String> {
    (0..4).map(|i| format!("{i:04}")).collect()
}

#[test]
fn a_forced_render_that_stops_half_way_leaves_no_old_frame_under_the_new_key() {
    if gpu().is_none() {
        return;
    }
    let (root, data) = setup("halfway");
    let out = root.join("frames");
    ok(&render_path_cmd(&data, &out).output().expect("runs"));
    let names = frame_names();
    assert_eq!(names.len(), 4);
    let old: Vec<Vec<u8>> = names
        .iter()
        .map(|n| std::fs::read(out.join(format!("{n}.png"))).expect("frame"))
        .collect();
    // Another model, forced, one shard of two: frames 0 and 2 are the new model's, 1 and 3
    // still the old one's.
    let o = other_model(&data, &out)
        .args(["--force", "--shard", "0/2"])
        .output()
        .expect("runs");
    ok(&o);
    assert!(
        stdout(&o).contains("rendered 2 frames (0 skipped"),
        "{}",
        stdout(&o)
    );
    // The other shard, not forced: the old frames are not this key's, so it renders them.
    let o = other_model(&data, &out)
        .args(["--shard", "1/2"])
        .output()
        .expect("runs");
    ok(&o);
    assert!(
        stdout(&o).contains("rendered 2 frames (0 skipped"),
        "{}",
        stdout(&o)
    );
    for (n, old) in names.iter().zip(&old) {
        let now = std::fs::read(out.join(format!("{n}.png"))).expect("frame");
        assert_ne!(&now, old, "frame {n} is still the old model's");
    }
    // The whole job now: every frame finished under the key.
    let o = other_model(&data, &out).output().expect("runs");
    ok(&o);
    assert!(
        stdout(&o).contains("rendered 0 frames (4 skipped"),
        "{}",
        stdout(&o)
    );
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn shards_of_another_job_are_refused_while_one_runs_naming_both() {
    if gpu().is_none() {
        return;
    }
    let (root, data) = setup("jobs");
    let out = root.join("frames");
    ok(&render_path_cmd(&data, &out)
        .args(["--shard", "0/2"])
        .output()
        .expect("runs"));
    // Shard 1/2 of that job is running (its lock held, here by the test).
    let held = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(out.join(".nerfpp.shard-1-of-2.lock"))
        .expect("lock file");
    held.try_lock().expect("held");
    // The same model and settings cut into three shards: refused, both counts named.
    fails_with(
        &render_path_cmd(&data, &out)
            .args(["--shard", "0/3"])
            .output()
            .expect("runs"),
        &["shard 1/2", "2 shards", "3 shards"],
    );
    // Another model, even forced: refused while the other job's shard runs.
    fails_with(
        &other_model(&data, &out)
            .args(["--force", "--shard", "0/2"])
            .output()
            .expect("runs"),
        &["shard 1/2", "model", "official/model.safetensors"],
    );
    drop(held);
    // Once it has ended, the same job's other shard runs.
    ok(&render_path_cmd(&data, &out)
        .args(["--shard", "1/2"])
        .output()
        .expect("runs"));
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn video_takes_the_jobs_frames_in_order_and_names_the_missing_ones() {
    if gpu().is_none() {
        return;
    }
    let (root, data) = setup("video");
    let out = root.join("frames");
    ok(&render_path_cmd(&data, &out).output().expect("runs"));
    let names = frame_names();
    // A plot of another size and a frame of an older, longer path beside the job's frames.
    nerfpp::image_io::write_png(&out.join("fast.png"), 5, 3, &[[0.5; 3]; 15]).expect("plot");
    std::fs::copy(out.join(format!("{}.png", names[0])), out.join("9999.png")).expect("old frame");
    let mp4 = root.join("v.mp4");
    let o = video(&out, &mp4);
    ok(&o);
    assert!(stdout(&o).contains("4 frames of 16x12"), "{}", stdout(&o));
    // A frame of the job gone: the error names it.
    std::fs::remove_file(out.join(format!("{}.png", names[2]))).expect("rm");
    fails_with(&video(&out, &mp4), &[&names[2], "1 of the job's 4 frames"]);
    // A record whose frame names climb out of the folder: refused, nothing read there.
    let record = out.join("frames.json");
    let text = std::fs::read_to_string(&record).expect("record");
    let hostile = text.replacen(&format!("\"{}\"", names[0]), "\"../outside\"", 1);
    assert_ne!(hostile, text);
    std::fs::write(&record, hostile).expect("record");
    fails_with(&video(&out, &mp4), &["../outside", "not a plain file name"]);
    // A folder of PNGs with no record is not a render folder.
    let loose = root.join("loose");
    std::fs::create_dir_all(&loose).expect("dir");
    std::fs::copy(out.join(format!("{}.png", names[0])), loose.join("a.png")).expect("copy");
    fails_with(&video(&loose, &mp4), &["frames.json", "missing"]);
    let _ = std::fs::remove_dir_all(&root);
}
