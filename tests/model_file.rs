//! Model files: the oracle's safetensors load as they are; bad files give errors naming the
//! file and the tensor, never a panic.

mod common;
use common::fixture;
use nerfpp::model::{Model, ModelConfig, ModelError};
use safetensors::tensor::TensorView;
use safetensors::Dtype;
use std::collections::HashMap;

fn tensors_of(model: &Model) -> Vec<(String, Vec<usize>, Vec<u8>)> {
    model
        .named_tensors()
        .into_iter()
        .map(|(n, s, d)| (n, s, bytemuck::cast_slice(d).to_vec()))
        .collect()
}

fn write(
    tensors: &[(String, Vec<usize>, Vec<u8>)],
    meta: Option<HashMap<String, String>>,
    dtype: Dtype,
) -> Vec<u8> {
    let views: Vec<(String, TensorView<'_>)> = tensors
        .iter()
        .map(|(n, s, d)| {
            (
                n.clone(),
                TensorView::new(dtype, s.clone(), d).expect("view"),
            )
        })
        .collect();
    safetensors::serialize(views, meta).expect("serialize")
}

#[test]
fn oracle_models_load_with_their_configs() {
    let tiny = Model::load(&fixture("nerfnet_tiny.safetensors")).expect("tiny loads");
    assert_eq!(tiny.config, ModelConfig::tiny());
    assert_eq!(tiny.n_params(), 2 * 81_928);
    let paper = Model::load(&fixture("nerfnet_paper.safetensors")).expect("paper loads");
    assert_eq!(paper.config, ModelConfig::paper());
    assert_eq!(paper.n_params(), 2 * 1_202_440);
    assert_eq!(
        paper.levels[0].fg.base[5].n_in,
        256 + 63,
        "skip layer takes [pos, h]"
    );
    assert_eq!(paper.levels[0].bg.base[5].n_in, 256 + 84);
}

#[test]
fn config_is_inferred_from_shapes_without_metadata() {
    let tiny = Model::load(&fixture("nerfnet_tiny.safetensors")).expect("loads");
    let bytes = write(&tensors_of(&tiny), None, Dtype::F32);
    let m = Model::from_bytes(&bytes, "no-meta.safetensors".as_ref()).expect("inferred");
    assert_eq!(m.config.netdepth, 4);
    assert_eq!(m.config.netwidth, 64);
    assert_eq!(m.config.max_freq_log2, 6);
    assert_eq!(m.config.max_freq_log2_viewdirs, 2);
    assert_eq!(m.levels, tiny.levels);
    let paper = Model::load(&fixture("nerfnet_paper.safetensors")).expect("loads");
    let m = Model::from_bytes(&write(&tensors_of(&paper), None, Dtype::F32), "p".as_ref())
        .expect("inferred");
    assert_eq!(m.config, ModelConfig::paper());
}

#[test]
fn save_then_load_round_trips() {
    let tiny = Model::load(&fixture("nerfnet_tiny.safetensors")).expect("loads");
    let dir = std::env::temp_dir().join(format!("nerfpp-model-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp dir");
    let p = dir.join("m.safetensors");
    tiny.save(&p).expect("saves");
    let back = Model::load(&p).expect("loads back");
    assert_eq!(back.config, tiny.config);
    assert_eq!(back.levels, tiny.levels);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_files_name_the_tensor() {
    let tiny = Model::load(&fixture("nerfnet_tiny.safetensors")).expect("loads");
    let meta = tiny.metadata.clone().into_iter().collect::<HashMap<_, _>>();
    let base = tensors_of(&tiny);
    let path = std::path::Path::new("bad.safetensors");

    let mut wrong_shape = base.clone();
    let i = wrong_shape
        .iter()
        .position(|t| t.0 == "net_1.bg_net.rgb_layers.0.weight")
        .expect("tensor");
    wrong_shape[i].1 = vec![16, 542];
    let e = Model::from_bytes(&write(&wrong_shape, Some(meta.clone()), Dtype::F32), path)
        .expect_err("shape");
    assert!(matches!(e, ModelError::Shape { .. }), "{e}");
    assert!(
        e.to_string().contains("net_1.bg_net.rgb_layers.0.weight")
            && e.to_string().contains("bad.safetensors"),
        "{e}"
    );

    let missing: Vec<_> = base
        .iter()
        .filter(|t| t.0 != "net_0.fg_net.sigma_layers.0.bias")
        .cloned()
        .collect();
    let e = Model::from_bytes(&write(&missing, Some(meta.clone()), Dtype::F32), path)
        .expect_err("missing");
    assert!(
        e.to_string().contains("net_0.fg_net.sigma_layers.0.bias")
            && e.to_string().contains("missing"),
        "{e}"
    );

    let mut nonfinite = base.clone();
    let i = nonfinite
        .iter()
        .position(|t| t.0 == "net_0.bg_net.base_layers.2.0.weight")
        .expect("tensor");
    nonfinite[i].2[40..44].copy_from_slice(&f32::NAN.to_le_bytes());
    let e = Model::from_bytes(&write(&nonfinite, Some(meta.clone()), Dtype::F32), path)
        .expect_err("nan");
    assert!(
        e.to_string()
            .contains("net_0.bg_net.base_layers.2.0.weight")
            && e.to_string().contains("index 10"),
        "{e}"
    );

    let halves: Vec<_> = base
        .iter()
        .map(|(n, s, d)| (n.clone(), s.clone(), d[..d.len() / 2].to_vec()))
        .collect();
    let e = Model::from_bytes(&write(&halves, Some(meta.clone()), Dtype::F16), path)
        .expect_err("dtype");
    assert!(matches!(e, ModelError::Dtype { .. }), "{e}");

    let mut extra = base.clone();
    extra.push(("net_0.fg_net.extra.weight".into(), vec![1], vec![0; 4]));
    let e =
        Model::from_bytes(&write(&extra, Some(meta.clone()), Dtype::F32), path).expect_err("extra");
    assert!(e.to_string().contains("net_0.fg_net.extra.weight"), "{e}");

    let mut bad_meta = meta.clone();
    bad_meta.insert("config".into(), "{\"netdepth\": 4}".into());
    let e = Model::from_bytes(&write(&base, Some(bad_meta), Dtype::F32), path).expect_err("config");
    assert!(matches!(e, ModelError::Config { .. }), "{e}");

    let e = Model::from_bytes(b"definitely not safetensors", path).expect_err("garbage");
    assert!(matches!(e, ModelError::Format { .. }), "{e}");
    let e = Model::load("/nonexistent/model.safetensors".as_ref()).expect_err("io");
    assert!(
        e.to_string().contains("/nonexistent/model.safetensors"),
        "{e}"
    );
}
