//! No write through a link nerfpp did not make: lock files, `metrics.jsonl`, a linked
//! `checkpoints/`; a run deletes only the checkpoints it recorded itself.

use super::*;

#[cfg(unix)]
#[test]
fn lock_files_and_the_training_log_are_never_written_through_a_link() {
    if gpu().is_none() {
        return;
    }
    let (root, data) = setup("links");
    let victim = root.join("someone_elses.txt");
    std::fs::write(&victim, b"precious").expect("victim");
    // A render folder whose lock file is a link to someone else's file.
    let out = root.join("frames");
    std::fs::create_dir_all(&out).expect("out");
    std::os::unix::fs::symlink(&victim, out.join(".nerfpp.lock")).expect("link");
    fails_with(
        &render_path_cmd(&data, &out).output().expect("runs"),
        &[".nerfpp.lock", "symbolic link"],
    );
    // The record lock likewise.
    std::fs::remove_file(out.join(".nerfpp.lock")).expect("rm");
    // (The refused render took the record lock first: its file is there, nerfpp's own.)
    std::fs::remove_file(out.join(".nerfpp.frames.lock")).expect("rm");
    std::os::unix::fs::symlink(&victim, out.join(".nerfpp.frames.lock")).expect("link");
    fails_with(
        &render_path_cmd(&data, &out).output().expect("runs"),
        &[".nerfpp.frames.lock", "symbolic link"],
    );
    // A lock file with someone's content (a file that is not a lock) is left as it is.
    std::fs::remove_file(out.join(".nerfpp.frames.lock")).expect("rm");
    std::fs::write(out.join(".nerfpp.lock"), b"my notes").expect("notes");
    fails_with(
        &render_path_cmd(&data, &out).output().expect("runs"),
        &["not a nerfpp lock file"],
    );
    assert_eq!(
        std::fs::read(out.join(".nerfpp.lock")).expect("kept"),
        b"my notes"
    );
    // A hard link to someone's file at the lock's name.
    std::fs::remove_file(out.join(".nerfpp.lock")).expect("rm");
    std::fs::hard_link(&victim, out.join(".nerfpp.lock")).expect("hard link");
    fails_with(
        &render_path_cmd(&data, &out).output().expect("runs"),
        &["hard link"],
    );
    // A training run whose log is a link.
    let run = root.join("run");
    std::fs::create_dir_all(&run).expect("run");
    std::os::unix::fs::symlink(&victim, run.join("metrics.jsonl")).expect("link");
    fails_with(
        &train(&root, &data, &run, &["--iters", "2"])
            .output()
            .expect("runs"),
        &["metrics.jsonl", "symbolic link"],
    );
    assert_eq!(std::fs::read(&victim).expect("victim"), b"precious");
    let _ = std::fs::remove_dir_all(&root);
}

#[cfg(unix)]
#[test]
fn a_run_deletes_only_the_checkpoints_it_wrote_and_never_through_a_linked_folder() {
    if gpu().is_none() {
        return;
    }
    let (root, data) = setup("ckpt");
    // Another run's checkpoints, reached through a link named `checkpoints`.
    let other = root.join("other_run_checkpoints");
    std::fs::create_dir_all(&other).expect("other");
    std::fs::write(other.join("model_00000001.safetensors"), b"theirs").expect("theirs");
    let run = root.join("linked");
    std::fs::create_dir_all(&run).expect("run");
    std::os::unix::fs::symlink(&other, run.join("checkpoints")).expect("link");
    fails_with(
        &train(&root, &data, &run, &["--iters", "2"])
            .output()
            .expect("runs"),
        &["checkpoints", "symbolic link"],
    );
    assert_eq!(
        snapshot(&other).len(),
        1,
        "nothing written into the linked folder"
    );
    assert_eq!(
        std::fs::read(other.join("model_00000001.safetensors")).expect("kept"),
        b"theirs"
    );
    // A checkpoints folder holding a file with a checkpoint's name that this run did not
    // write: kept, while the run's own older checkpoints go.
    let run = root.join("own");
    std::fs::create_dir_all(run.join("checkpoints")).expect("dir");
    let foreign = run.join("checkpoints/model_00000099.safetensors");
    std::fs::write(&foreign, b"a user's file").expect("foreign");
    ok(&train(&root, &data, &run, &["--iters", "3"])
        .output()
        .expect("runs"));
    assert_eq!(std::fs::read(&foreign).expect("kept"), b"a user's file");
    let mut names: Vec<String> = std::fs::read_dir(run.join("checkpoints"))
        .expect("dir")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "model_00000003.safetensors",
            "model_00000099.safetensors",
            "optim_00000003.safetensors",
            "written.json"
        ],
        "the run's older checkpoints removed, the user's file kept"
    );
    let _ = std::fs::remove_dir_all(&root);
}
