//! Checkpoints of the official NeRF++ code (`tests/fixtures/official/`: 96 steps of the official
//! trainer with autoexposure on, as `model_000096.pth` in the torch zip container and the
//! legacy stream, with the same weights as nerfpp safetensors): imported bit-identically with
//! the architecture from args.txt (or inferred), autoexposure kept in the metadata, the Adam
//! state carried into a run that `train --resume` continues; malformed and foreign files are
//! clear errors.

mod common;
use common::*;

use std::io::{Read as _, Write as _};
use std::path::{Path, PathBuf};

use nerfpp::model::{pth, Model};

fn official(name: &str) -> PathBuf {
    fixture(&format!("official/{name}"))
}

fn assert_same_tensors(what: &str, a: &Model, b: &Model) {
    let (ta, tb) = (a.named_tensors(), b.named_tensors());
    assert_eq!(ta.len(), tb.len(), "{what}: tensor count");
    for ((na, sa, da), (nb, sb, db)) in ta.iter().zip(&tb) {
        assert_eq!((na, sa), (nb, sb), "{what}");
        let same = da.len() == db.len()
            && da
                .iter()
                .zip(db.iter())
                .all(|(x, y)| x.to_bits() == y.to_bits());
        assert!(same, "{what}: `{na}` differs");
    }
}

#[test]
fn zip_and_legacy_checkpoints_import_bit_identically() {
    let want = Model::load(&official("model.safetensors")).expect("reference weights");
    let images: Vec<String> = serde_json::from_str(
        &std::fs::read_to_string(official("train_images.json")).expect("train_images.json"),
    )
    .expect("json");
    for file in ["model_000096.pth", "model_000096_legacy.pth"] {
        let ckpt = pth::read(&official(file), None).expect("reads");
        assert!(
            ckpt.warnings.is_empty(),
            "{file}: args.txt beside it: {:?}",
            ckpt.warnings
        );
        assert_eq!(
            ckpt.model.config, want.config,
            "{file}: architecture from args.txt"
        );
        assert_eq!(ckpt.model.config.cascade_samples, vec![16, 32]);
        assert_same_tensors(file, &ckpt.model, &want);
        assert_eq!(
            ckpt.model.numeric_mode(),
            nerfpp::model::NumericMode::Official
        );
        assert_eq!(
            ckpt.model.metadata.get("step").map(String::as_str),
            Some("96")
        );
        let ae: serde_json::Value = serde_json::from_str(
            ckpt.model
                .metadata
                .get("autoexpo_params")
                .expect("autoexposure kept"),
        )
        .expect("json");
        for net in ["net_0", "net_1"] {
            let params = ae[net].as_object().expect("per level");
            assert_eq!(
                params.len(),
                images.len(),
                "{file}: one pair per training image"
            );
            assert!(params
                .values()
                .all(|v| v.as_array().map(|a| a.len()) == Some(2)));
        }
        let adam = ckpt.adam.expect("optimizer state");
        assert_eq!(adam.step, 96);
        assert!(adam
            .exp_avg_sq
            .named_tensors()
            .iter()
            .all(|(_, _, d)| d.iter().all(|x| *x >= 0.0)));
        // Every --model takes the .pth directly.
        assert_same_tensors(
            "Model::load",
            &Model::load(&official(file)).expect("loads"),
            &want,
        );
    }
}

#[test]
fn without_args_txt_the_architecture_is_inferred_and_said() {
    let dir = tmp_dir("pth", "noargs");
    let p = dir.join("model_000096.pth");
    std::fs::copy(official("model_000096.pth"), &p).expect("copy");
    let ckpt = pth::read(&p, None).expect("reads");
    assert!(
        ckpt.warnings
            .iter()
            .any(|w| w.contains("inferred") && w.contains("sample counts")),
        "{:?}",
        ckpt.warnings
    );
    let want = Model::load(&official("model.safetensors")).expect("reference");
    assert_eq!(ckpt.model.config.netwidth, want.config.netwidth);
    assert_eq!(ckpt.model.config.netdepth, want.config.netdepth);
    // --args names another file.
    let with = pth::read(&p, Some(&official("args.txt"))).expect("reads");
    assert_eq!(with.model.config, want.config);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A copy of the zip checkpoint with its `data.pkl` rewritten by `edit`.
fn edited_zip(dir: &Path, name: &str, edit: impl Fn(Vec<u8>) -> Vec<u8>) -> PathBuf {
    let src = std::fs::File::open(official("model_000096.pth")).expect("open");
    let mut zin = zip::ZipArchive::new(src).expect("zip");
    let out = dir.join(name);
    let mut zout = zip::ZipWriter::new(std::fs::File::create(&out).expect("create"));
    for i in 0..zin.len() {
        let mut e = zin.by_index(i).expect("entry");
        let entry_name = e.name().expect("entry name").to_string();
        let mut bytes = Vec::new();
        e.read_to_end(&mut bytes).expect("read");
        if entry_name.ends_with("data.pkl") {
            bytes = edit(bytes);
        }
        let opts = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Stored);
        zout.start_file(entry_name, opts).expect("start");
        zout.write_all(&bytes).expect("write");
    }
    zout.finish().expect("finish");
    out
}

fn replace(bytes: Vec<u8>, from: &[u8], to: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    let mut n = 0;
    while i < bytes.len() {
        if bytes[i..].starts_with(from) {
            out.extend_from_slice(to);
            i += from.len();
            n += 1;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    assert!(
        n > 0,
        "pattern {:?} not in data.pkl",
        String::from_utf8_lossy(from)
    );
    out
}

#[test]
fn malformed_and_foreign_checkpoints_are_clear_errors() {
    let dir = tmp_dir("pth", "bad");
    std::fs::copy(official("args.txt"), dir.join("args.txt")).expect("args");
    let err = |p: &Path| -> String {
        let r = std::panic::catch_unwind(|| pth::read(p, None).map(|_| ()));
        match r {
            Ok(Err(e)) => e.to_string(),
            Ok(Ok(())) => panic!("{}: accepted", p.display()),
            Err(_) => panic!("{}: panicked", p.display()),
        }
    };
    // Truncated, both containers.
    for file in ["model_000096.pth", "model_000096_legacy.pth"] {
        let bytes = std::fs::read(official(file)).expect("read");
        for cut in [bytes.len() / 2, bytes.len() - 100, 64] {
            let p = dir.join(format!("cut_{cut}_{file}"));
            std::fs::write(&p, &bytes[..cut]).expect("write");
            let e = err(&p);
            assert!(e.contains(&p.display().to_string()), "names the file: {e}");
        }
    }
    // A state dict of another network.
    let foreign = edited_zip(&dir, "foreign.pth", |b| {
        replace(replace(b, b"net_", b"fcx_"), b"optim_", b"sgdst_")
    });
    let e = err(&foreign);
    assert!(
        e.contains("not part of a NeRF++ checkpoint") || e.contains("not a NeRF++ checkpoint"),
        "{e}"
    );
    // A pickle that names an unexpected global (as a malicious file would): refused, not run.
    let hostile = edited_zip(&dir, "hostile.pth", |b| {
        replace(b, b"torch._utils\n_rebuild_tensor_v2\n", b"posix\nsystem\n")
    });
    let e = err(&hostile);
    assert!(e.contains("hostile.pth"), "{e}");
    // Not a checkpoint at all.
    let junk = dir.join("junk.pth");
    std::fs::write(&junk, b"definitely not a torch file, just text").expect("write");
    assert!(err(&junk).contains("junk.pth"));
    // Through the CLI: an error, never a panic.
    let st = nerfpp_cmd()
        .args(["import-model", hostile.to_str().expect("utf8"), "--out"])
        .arg(dir.join("x.safetensors"))
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&st.stderr);
    assert!(
        !st.status.success() && !stderr.contains("panicked") && stderr.contains("hostile.pth"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_imported_official_run_resumes_with_its_adam_state() {
    let Some(ctx) = gpu() else { return };
    drop(ctx);
    let root = tmp_dir("pth", "resume");
    synth_scene(&root.join("scene"), (16, 12), (3, 1, 1), 1);
    let model = root.join("imported.safetensors");
    let run = root.join("run");
    succeeds(
        nerfpp_cmd()
            .arg("import-model")
            .arg(official("model_000096.pth"))
            .arg("--out")
            .arg(&model)
            .arg("--run")
            .arg(&run),
    );
    assert_same_tensors(
        "import-model",
        &Model::load(&model).expect("written"),
        &Model::load(&official("model.safetensors")).expect("reference"),
    );
    // The run's checkpoint holds the official moments in the trainer's layout.
    let ckpt = pth::read(&official("model_000096.pth"), None).expect("reads");
    let adam = ckpt.adam.expect("adam");
    let c = nerfpp::train::load_checkpoint(&nerfpp::train::RunPaths::new(&run))
        .expect("reads")
        .expect("a checkpoint");
    assert_eq!(c.step, 96);
    let (m, _) = nerfpp::nerf::params::pack(&adam.exp_avg).expect("packs");
    let (v, _) = nerfpp::nerf::params::pack(&adam.exp_avg_sq).expect("packs");
    assert!(
        c.adam_m == m && c.adam_v == v,
        "moments carried over exactly"
    );
    let cfg: nerfpp::train::TrainConfig =
        serde_json::from_str(&std::fs::read_to_string(run.join("train.json")).expect("json"))
            .expect("cfg");
    assert_eq!(
        (cfg.lr, cfg.n_rand),
        (1e-3, 1024),
        "the official lrate and N_rand"
    );
    assert_eq!(cfg.numeric, nerfpp::model::NumericMode::Official);
    succeeds(
        nerfpp_cmd()
            .args(["train", "--data"])
            .arg(root.join("scene"))
            .arg("--out")
            .arg(&run)
            .args(["--resume", "--iters", "98", "--eval-every", "0"]),
    );
    let m: nerfpp::train::Manifest = serde_json::from_str(
        &std::fs::read_to_string(run.join("checkpoint.json")).expect("manifest"),
    )
    .expect("manifest");
    assert_eq!(m.step, 98, "continued from the official step");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn expanded_and_misshapen_tensors_are_refused_before_they_are_materialised() {
    let dir = tmp_dir("pth", "expand");
    std::fs::copy(official("args.txt"), dir.join("args.txt")).expect("args");
    // The first weight, size (64, 39) stride (39, 1), becomes size (30,000,000, 39) stride
    // (0, 1): an `expand` of its 2,496-element storage to 4.7 GB.
    let expanded = edited_zip(&dir, "expanded.pth", |b| {
        replace(
            b,
            b"K@K'\x86q\x0bK'K\x01\x86",
            b"J\x80\xc3\xc9\x01K'\x86q\x0bK\x00K\x01\x86",
        )
    });
    let t = std::time::Instant::now();
    let e = pth::read(&expanded, None).expect_err("refused").to_string();
    assert!(
        e.contains("expanded.pth") && e.contains("past the file"),
        "{e}"
    );
    assert!(
        t.elapsed().as_secs() < 5,
        "refused before reading: {:?}",
        t.elapsed()
    );
    // The same weight as a vector (no args.txt, so the architecture is inferred from it): an
    // error naming the tensor, not an index out of bounds.
    let flat_dir = tmp_dir("pth", "flat");
    let flat = edited_zip(&flat_dir, "flat.pth", |b| {
        replace(b, b"K@K'\x86q\x0bK'K\x01\x86", b"M\xc0\t\x85q\x0bK\x01\x85")
    });
    let r = std::panic::catch_unwind(|| pth::read(&flat, None).map(|_| ()));
    let e = match r {
        Ok(Err(e)) => e.to_string(),
        Ok(Ok(())) => panic!("a vector weight was accepted"),
        Err(_) => panic!("a vector weight panicked"),
    };
    assert!(
        e.contains("flat.pth") && e.contains("base_layers.0.0.weight"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&flat_dir);
}
