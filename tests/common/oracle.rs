//! The gradient oracle's batch (`grad_tiny.json` and the tiny fixture), as the training tests
//! take it.

use super::{fixture, json_rays, load_json, vec3};

/// The oracle's training batch (`grad_tiny.json`) and the tiny fixture model: (model, rays,
/// targets in f64 as the twin takes them, the same in f32 as the trainer does).
pub fn oracle_batch() -> (
    nerfpp::model::Model,
    nerfpp::rays::Rays,
    Vec<[f64; 3]>,
    Vec<[f32; 3]>,
) {
    let g = load_json("grad_tiny.json");
    let model =
        nerfpp::model::Model::load(&fixture("nerfnet_tiny.safetensors")).expect("fixture model");
    let target64 = vec3(&g["rgb_target"]);
    let target = target64.iter().map(|v| v.map(|x| x as f32)).collect();
    (model, json_rays(&g["rays"], 1e-4), target64, target)
}

/// The gradient oracle's rays (`grad_tiny.json`) and target colours, `copies` times over (each
/// copy is sampled apart in training: the random stream is keyed by the ray's index).
pub fn oracle_training_batch(copies: usize) -> (nerfpp::rays::Rays, Vec<[f32; 3]>) {
    let g = load_json("grad_tiny.json");
    let once = json_rays(&g["rays"], 1e-4);
    let rays = nerfpp::rays::Rays {
        origin: once.origin.repeat(copies),
        dir: once.dir.repeat(copies),
        min_depth: once.min_depth.repeat(copies),
    };
    let f = |v: &[f64; 3]| [v[0] as f32, v[1] as f32, v[2] as f32];
    let target = vec3(&g["rgb_target"]).iter().map(f).collect::<Vec<_>>();
    (rays, target.repeat(copies))
}
