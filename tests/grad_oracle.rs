//! The backward twin against one official training iteration (`grad_tiny.json`: tiny config,
//! rays 0–31, deterministic samples) and against finite differences of the twin's forward.

mod common;
use common::*;
use nerfpp::model::{Model, NumericMode};
use nerfpp::reference::adam::{adam_step, AdamState};
use nerfpp::reference::backward::{level_grads, named_level_grads};

#[test]
fn gradients_and_adam_step_match_the_official_iteration() {
    let g = load_json("grad_tiny.json");
    let model = Model::load(&fixture("nerfnet_tiny.safetensors")).expect("model");
    let rays = json_rays(&g["rays"], 1e-4);
    let target = vec3(&g["rgb_target"]);
    let grads = level_grads(&model, &rays, &target);
    for (m, lg) in grads.iter().enumerate() {
        let want = &g["levels"][m];
        let loss = num(&want["loss"]);
        assert!(
            (lg.loss - loss).abs() / loss < 1e-5,
            "L{m} loss {} vs official {loss}",
            lg.loss
        );
        let named = named_level_grads(&model.config, &model.levels[m], lg);
        let mut worst = (0.0f64, String::new());
        for (name, params, grad) in &named {
            let key = format!("net_{m}.{name}");
            let norm: f64 = grad.iter().map(|x| x * x).sum::<f64>().sqrt();
            let want_norm = num(&want["grad_l2_norm"][&key]);
            let e = (norm - want_norm).abs() / want_norm.max(1e-30);
            if e > worst.0 {
                worst = (e, key.clone());
            }
            assert!(
                e <= 1e-3,
                "{key}: |grad| {norm:.6e} vs official {want_norm:.6e} (rel {e:.2e})"
            );
            if let Some(full) = want["grad_full"].get(&key) {
                let w: Vec<f64> = flat2(&match full.as_array().expect("array")[0].is_array() {
                    true => vec2(full),
                    false => vec![vec1(full)],
                });
                let e = rel_l2(grad, &w);
                assert!(e <= 1e-3, "{key}: full gradient rel {e:.2e}");
                // One Adam step from these gradients equals the official parameters after the step.
                let mut p = params.to_vec();
                adam_step(
                    &mut p,
                    grad,
                    &mut AdamState::default(),
                    1,
                    5e-4,
                    0.9,
                    0.999,
                    1e-8,
                );
                let after: Vec<f64> = flat2(&match want["param_after_adam_step"][&key]
                    .as_array()
                    .expect("array")[0]
                    .is_array()
                {
                    true => vec2(&want["param_after_adam_step"][&key]),
                    false => vec![vec1(&want["param_after_adam_step"][&key])],
                });
                let before: Vec<f64> = params.iter().map(|x| *x as f64).collect();
                let step_ours: Vec<f64> =
                    p.iter().zip(&before).map(|(a, b)| *a as f64 - b).collect();
                let step_official: Vec<f64> =
                    after.iter().zip(&before).map(|(a, b)| a - b).collect();
                let e = rel_l2(&step_ours, &step_official);
                assert!(e <= 1e-3, "{key}: Adam update rel {e:.2e}");
            }
        }
        eprintln!("L{m}: loss {:.7} (official {loss:.7}); worst per-tensor gradient-norm error {:.2e} ({})", lg.loss, worst.0, worst.1);
    }
}

#[test]
fn gradients_match_finite_differences_of_the_twin() {
    fd_check(NumericMode::Official);
}

#[test]
fn robust_gradients_match_finite_differences_of_the_twin() {
    fd_check(NumericMode::Robust);
}

fn fd_check(mode: NumericMode) {
    let level_grads = |m: &Model, r: &nerfpp::rays::Rays, t: &[[f64; 3]]| {
        nerfpp::reference::backward::level_grads_mode(m, r, t, mode)
    };
    let g = load_json("grad_tiny.json");
    let model = Model::load(&fixture("nerfnet_tiny.safetensors")).expect("model");
    let rays = json_rays(&g["rays"], 1e-4).slice(0, 6);
    let target = vec3(&g["rgb_target"])[..6].to_vec();
    let grads = level_grads(&model, &rays, &target);
    // Central differences on a few parameters of every layer kind, level 0 (f32 weights,
    // so the step is large enough to be representable).
    let loss = |m: &Model| level_grads(m, &rays, &target)[0].loss;
    let layers = [
        (0usize, "fg"),
        (3, "fg"),
        (4, "fg"),
        (5, "fg"),
        (6, "fg"),
        (7, "fg"),
        (1, "bg"),
        (4, "bg"),
        (7, "bg"),
    ];
    for (layer, vol) in layers {
        for idx in [0usize, 7] {
            let h = 1e-3f32;
            let mut plus = model.clone();
            let mut minus = model.clone();
            let pick = |m: &mut Model| -> *mut f32 {
                let net = if vol == "fg" {
                    &mut m.levels[0].fg
                } else {
                    &mut m.levels[0].bg
                };
                let mut ls: Vec<&mut nerfpp::model::Linear> = net.base.iter_mut().collect();
                ls.extend([&mut net.sigma, &mut net.remap, &mut net.rgb0, &mut net.rgb2]);
                let l = &mut ls[layer];
                let i = idx % l.weight.len();
                &mut l.weight[i] as *mut f32
            };
            // SAFETY: the pointers point into the two clones, alive for this scope, one write each.
            unsafe {
                *pick(&mut plus) += h;
                *pick(&mut minus) -= h;
            }
            let fd = (loss(&plus) - loss(&minus)) / (2.0 * h as f64);
            let lg = if vol == "fg" {
                &grads[0].fg
            } else {
                &grads[0].bg
            };
            let an = lg.layers[layer].d_weight[idx % lg.layers[layer].d_weight.len()];
            let scale = an.abs().max(fd.abs()).max(1e-7);
            assert!(
                (an - fd).abs() / scale < 2e-2,
                "{mode:?} {vol} layer {layer}[{idx}]: analytic {an:.6e} vs finite difference {fd:.6e}"
            );
        }
    }
}
