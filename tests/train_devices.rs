//! `nerfpp train --devices`: a run spread over two logical devices (one device named twice) is
//! bit-identical to the run on one device with the same `--sum-groups`, also when it resumes
//! on the other number of devices or after a device was lost; the optimiser state too.

mod common;
use common::*;

/// Every tensor of the model and the optimiser state of `run`'s committed checkpoint, as bits.
fn state_bits(run: &std::path::Path) -> Vec<(String, Vec<u32>)> {
    let manifest: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(run.join("checkpoint.json")).expect("checkpoint.json"),
    )
    .expect("manifest");
    let mut out = Vec::new();
    for key in ["model", "optim"] {
        let file = manifest[key].as_str().expect("a checkpoint file");
        let bytes = std::fs::read(run.join(file)).expect(file);
        let st = safetensors::SafeTensors::deserialize(&bytes).expect(file);
        let mut names: Vec<String> = st.names().into_iter().map(str::to_string).collect();
        names.sort();
        for n in names {
            let t = st.tensor(&n).expect("tensor");
            let bits = t
                .data()
                .chunks_exact(4)
                .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            out.push((format!("{key}:{n}"), bits));
        }
    }
    out
}

fn assert_same_state(a: &std::path::Path, b: &std::path::Path, what: &str) {
    let (x, y) = (state_bits(a), state_bits(b));
    assert_eq!(x.len(), y.len(), "{what}: tensor counts differ");
    assert!(!x.is_empty(), "{what}: no tensors");
    for ((na, da), (nb, db)) in x.iter().zip(&y) {
        assert_eq!(na, nb);
        assert!(da == db, "{what}: `{na}` differs");
    }
}

#[test]
fn two_devices_train_as_one_device_with_the_same_groups_and_resume_across_counts() {
    if gpu().is_none() {
        return;
    }
    let (root, data) = small_scene("train_devices", "two");
    let one = root.join("one");
    let two = root.join("two");
    let mixed = root.join("mixed");
    // Two devices: a new run sums in two groups (16 + 16 of the 32 rays). --devices takes the
    // place of a NERFPP_DEVICE in the environment.
    ok(
        &train_cmd(&root, &data, &two, &["--iters", "4", "--devices", "0,0"])
            .env("NERFPP_DEVICE", "0")
            .output()
            .expect("train"),
    );
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(two.join("train.json")).expect("json"))
            .expect("train.json");
    assert_eq!(cfg["sum_groups"], 2, "the run records its groups");
    let metrics = std::fs::read_to_string(two.join("metrics.jsonl")).expect("metrics");
    let first: serde_json::Value =
        serde_json::from_str(metrics.lines().next().expect("a step")).expect("json");
    let share = first["exchange"].as_f64().expect("the exchange's share");
    assert!((0.0..1.0).contains(&share), "exchange share {share}");
    // One device, the same groups.
    ok(
        &train_cmd(&root, &data, &one, &["--iters", "4", "--sum-groups", "2"])
            .output()
            .expect("train"),
    );
    assert_same_state(&one, &two, "two devices against one");
    // Two steps on two devices, then resumed on one (the run keeps its two groups).
    ok(
        &train_cmd(&root, &data, &mixed, &["--iters", "2", "--devices", "0,0"])
            .output()
            .expect("train"),
    );
    ok(
        &train_cmd(&root, &data, &mixed, &["--iters", "4", "--resume"])
            .output()
            .expect("resume"),
    );
    assert_same_state(&one, &mixed, "resumed on one device");
    // A device lost mid-step (injected on both: the first to reach its sixth submission loses
    // it) ends the run with a clear error and keeps the committed checkpoint, which resumes to
    // the uninterrupted run's state.
    let lost = root.join("lost");
    ok(
        &train_cmd(&root, &data, &lost, &["--iters", "2", "--devices", "0,0"])
            .output()
            .expect("train"),
    );
    fails_with(
        &train_cmd(
            &root,
            &data,
            &lost,
            &["--iters", "10", "--resume", "--devices", "0,0"],
        )
        .env("NERFPP_INJECT_DEVICE_LOST", "after:6")
        .output()
        .expect("train"),
        &["device was lost"],
    );
    ok(
        &train_cmd(&root, &data, &lost, &["--iters", "10", "--resume"])
            .output()
            .expect("resume"),
    );
    let straight = root.join("straight");
    ok(&train_cmd(
        &root,
        &data,
        &straight,
        &["--iters", "10", "--sum-groups", "2"],
    )
    .output()
    .expect("train"));
    assert_same_state(&straight, &lost, "resumed after a lost device");
    // A resume cannot change the sum; a bad list is a clear error.
    fails_with(
        &train_cmd(
            &root,
            &data,
            &mixed,
            &["--iters", "5", "--resume", "--sum-groups", "1"],
        )
        .output()
        .expect("train"),
        &["sum_groups"],
    );
    fails_with(
        &train_cmd(
            &root,
            &data,
            &root.join("bad"),
            &["--iters", "1", "--devices", "0,,0"],
        )
        .output()
        .expect("train"),
        &["--devices `0,,0`"],
    );
    fails_with(
        &train_cmd(
            &root,
            &data,
            &root.join("many"),
            &["--iters", "1", "--sum-groups", "3"],
        )
        .output()
        .expect("train"),
        &["--sum-groups 3", "1 to 2 groups"],
    );
    let _ = std::fs::remove_dir_all(&root);
}
