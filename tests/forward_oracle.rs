//! The GPU forward pipeline (portable fp32) against the official implementation's numbers and
//! against the f64 CPU twin.

mod common;
use common::*;
use nerfpp::model::Model;
use nerfpp::nerf::{RenderOptions, Renderer};

fn check(cfg: &str, opts: RenderOptions) {
    let Some(ctx) = gpu() else { return };
    let oracle = load_json(&format!("oracle_{cfg}.json"));
    let model = Model::load(&fixture(&format!("nerfnet_{cfg}.safetensors"))).expect("model loads");
    let rays = oracle_rays(&oracle);
    let mut r = Renderer::new(&ctx, &model, &opts).expect("renderer");
    let out = r.render(&rays, &RenderOptions { debug: true, ..opts.clone() }).expect("renders");
    for (m, level) in out.levels.iter().enumerate() {
        assert_level_matches(&format!("gpu {cfg} L{m} (tile {} rays, mlp {}x{})", opts.tile_rays, opts.mlp_spt, opts.mlp_acc), level, &oracle["levels"][m], 1e-4, 1e-4);
    }
    let twin = nerfpp::reference::render::render(&model, &rays).expect("twin renders");
    for (m, (g, t)) in out.levels.iter().zip(&twin.levels).enumerate() {
        let e = max_abs(&flat3(&g.rgb), &flat3(&t.rgb));
        eprintln!("gpu vs twin {cfg} L{m}: rgb max |Δ| {e:.3e}");
        assert!(e <= 1e-4, "gpu vs f64 twin {cfg} L{m}: rgb {e:.3e}");
    }
    drop(r);
    assert_no_validation_errors(&ctx);
}

#[test]
fn gpu_matches_official_tiny() {
    check("tiny", RenderOptions::default());
}

#[test]
fn gpu_matches_official_paper() {
    check("paper", RenderOptions::default());
}

#[test]
fn tiling_does_not_change_results() {
    // Ray tiles of 7 (a partial last tile), other MLP tile shapes: the same numbers.
    check("tiny", RenderOptions { tile_rays: 7, mlp_spt: 1, mlp_acc: 1, ..Default::default() });
    check("tiny", RenderOptions { tile_rays: 64, mlp_spt: 3, mlp_acc: 2, ..Default::default() });
    check("tiny", RenderOptions { tile_rays: 33, mlp_spt: 5, mlp_acc: 8, ..Default::default() });
}

#[test]
fn bad_mlp_option_is_a_clear_error() {
    let Some(ctx) = gpu() else { return };
    let model = Model::load(&fixture("nerfnet_tiny.safetensors")).expect("model loads");
    let err = Renderer::new(&ctx, &model, &RenderOptions { mlp_spt: 9, ..Default::default() }).err().expect("rejected");
    assert!(err.to_string().contains("1..=8"), "{err}");
    let err = Renderer::new(&ctx, &model, &RenderOptions { mlp_acc: 9, ..Default::default() }).err().expect("rejected");
    assert!(err.to_string().contains("1..=8"), "{err}");
    assert_no_validation_errors(&ctx);
}
