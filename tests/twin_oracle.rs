//! The CPU twin (f64) against the official implementation's numbers.

mod common;
use common::*;
use nerfpp::model::Model;
use nerfpp::reference::{mlp_fwd, sample, sphere};

#[test]
fn twin_matches_official_render_tiny_and_paper() {
    for cfg in ["tiny", "paper"] {
        let oracle = load_json(&format!("oracle_{cfg}.json"));
        let model =
            Model::load(&fixture(&format!("nerfnet_{cfg}.safetensors"))).expect("model loads");
        let rays = oracle_rays(&oracle);
        let out = nerfpp::reference::render::render(&model, &rays).expect("renders");
        for (m, level) in out.levels.iter().enumerate() {
            assert_level_matches(
                &format!("twin {cfg} L{m}"),
                level,
                &oracle["levels"][m],
                1e-4,
                1e-4,
            );
        }
    }
}

#[test]
fn torch_linspace_matches_the_oracle_table() {
    for cfg in ["tiny", "paper"] {
        let oracle = load_json(&format!("oracle_{cfg}.json"));
        for (n, table) in oracle["torch_linspace_0_1_float32"]
            .as_object()
            .expect("table")
        {
            let n: usize = n.parse().expect("size");
            let want = vec1(&table["values"]);
            let got = sample::torch_linspace_f32(0.0, 1.0, n);
            for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                assert_eq!(*g, *w as f32, "linspace({n})[{i}] bit-exact");
            }
        }
    }
}

#[test]
fn embedder_matches_the_oracle() {
    let oracle = load_json("oracle_tiny.json");
    let e = &oracle["embedder_check"];
    for (inp, outp, l) in [
        ("fg_position_input", "fg_position_output", 6),
        ("bg_position_input", "bg_position_output", 6),
        ("viewdir_input", "viewdir_output", 2),
    ] {
        for (x, want) in vec2(&e[inp]).iter().zip(vec2(&e[outp])) {
            let x32: Vec<f64> = x.iter().map(|v| *v as f32 as f64).collect();
            let got = mlp_fwd::embed(&x32, l);
            assert!(
                max_abs(&got, &want) < 1e-6,
                "{inp}: {:.3e}",
                max_abs(&got, &want)
            );
        }
    }
}

#[test]
fn sphere_mapping_matches_official_f64_where_finite() {
    let sv = load_json("sphere_vectors.json");
    let depths = vec1(&sv["depths"]);
    let mut checked = 0;
    for case in sv["cases"].as_array().expect("cases") {
        let o = vec1(&case["ray_o"]);
        let d = vec1(&case["ray_d"]);
        let (o, d) = ([o[0], o[1], o[2]], [d[0], d[1], d[2]]);
        let f = &case["f64"];
        match (&f["intersect_sphere"], sphere::intersect_sphere(o, d)) {
            (serde_json::Value::Null, got) => {
                assert!(got.is_none(), "case {}: official raised", case["id"])
            }
            (want, Some(got)) => assert!(
                (got - num(want)).abs() <= 1e-9 * num(want).abs().max(1.0),
                "case {} far",
                case["id"]
            ),
            (_, None) => panic!(
                "case {}: twin rejects a ray the official code accepts",
                case["id"]
            ),
        }
        for (k, &depth) in depths.iter().enumerate() {
            let want = vec1(&f["pts"][k]);
            if want.iter().any(|v| v.is_nan()) {
                continue;
            }
            let (p, dr) = sphere::depth2pts_outside(o, d, depth);
            assert!(
                max_abs(&p, &want) <= 1e-5,
                "case {} depth {depth}: {:?} vs {:?}",
                case["id"],
                p,
                want
            );
            let want_dr = num(&f["depth_real"][k]);
            assert!(
                (dr - want_dr).abs() <= 1e-5 * want_dr.abs().max(1.0),
                "case {} depth_real",
                case["id"]
            );
            checked += 1;
        }
    }
    assert!(checked > 1400, "checked {checked} finite points");
}

/// The fp16-storage twin (the cooperative-matrix path's arithmetic: fp16 weights, encodings and
/// hidden activations, wide accumulation) against the f64 twin on the oracle rays: the fp16
/// error budget of the coopmat path (VK_KHR_cooperative_matrix issue: rgb max |Δ| ≤ 2e-3, mean
/// symmetric relative error ≤ 1e-2) holds for the design itself, before any GPU runs it.
#[test]
fn fp16_storage_twin_stays_within_the_fp16_budget() {
    use nerfpp::model::NumericMode;
    use nerfpp::reference::mlp_fwd::Storage;
    for cfg in ["tiny", "paper"] {
        let oracle = load_json(&format!("oracle_{cfg}.json"));
        let model =
            Model::load(&fixture(&format!("nerfnet_{cfg}.safetensors"))).expect("model loads");
        // The paper config on 16 of the 64 rays: the f64 twin of 8x256 nets is slow in debug builds.
        let rays = oracle_rays(&oracle);
        let rays = if cfg == "paper" {
            rays.slice(0, 16)
        } else {
            rays
        };
        let render = |st| {
            nerfpp::reference::render::render_storage(&model, &rays, NumericMode::Official, st)
                .expect("renders")
        };
        let (wide, half) = (render(Storage::F64), render(Storage::F16));
        for m in 0..2 {
            let (a, b) = (flat3(&half.levels[m].rgb), flat3(&wide.levels[m].rgb));
            let max = max_abs(&a, &b);
            let msre = mean_sym_rel(&a, &b);
            eprintln!("fp16 storage {cfg} L{m}: rgb max |Δ| {max:.2e}, mean sym. rel. {msre:.2e}");
            assert!(
                max <= 2e-3 && msre <= 1e-2,
                "{cfg} L{m}: {max:.2e} / {msre:.2e}"
            );
            assert!(max > 0.0, "fp16 storage must round something");
        }
    }
}

/// fp16 range limits: with every weight scaled by 100 the hidden activations pass 65504 within
/// two layers; the fp16-storage twin (the coopmat path's arithmetic: clamp to ±65504 before each
/// fp16 store, fp32/f64 accumulation) keeps every output finite, in both numeric modes.
#[test]
fn fp16_storage_clamps_at_the_range_limit() {
    use nerfpp::model::NumericMode;
    use nerfpp::reference::mlp_fwd::Storage;
    let mut model = Model::load(&fixture("nerfnet_tiny.safetensors")).expect("model loads");
    for level in &mut model.levels {
        for net in [&mut level.fg, &mut level.bg] {
            for l in net.base.iter_mut() {
                l.weight.iter_mut().for_each(|w| *w *= 100.0);
            }
        }
    }
    let oracle = load_json("oracle_tiny.json");
    let rays = oracle_rays(&oracle).slice(0, 8);
    assert_eq!(Storage::F16.store(1e6), 65504.0);
    assert_eq!(Storage::F16.store(-1e30), -65504.0);
    for mode in [NumericMode::Official, NumericMode::Robust] {
        let out = nerfpp::reference::render::render_storage(&model, &rays, mode, Storage::F16)
            .expect("renders");
        for l in &out.levels {
            for v in flat3(&l.rgb).iter().chain(&l.bg_lambda).chain(&l.fg_depth) {
                assert!(v.is_finite(), "{mode:?}: non-finite output {v}");
            }
        }
    }
}
