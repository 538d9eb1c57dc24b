//! The layered MLP (glsl/mlp/mlp_layer.comp and its encoding and head stages) against the
//! fused kernel it replaces on Mesa ≥ 26 llvmpipe: the same arithmetic in the same order, so
//! every output of every level is bit-identical, over several slices of samples, on the
//! compacted (culled) path, for the σ-only levels and in both numeric modes. The f64 twin and
//! the official numbers are checked on this path by tests/forward_oracle.rs, whose default
//! options run it on that driver. Runs in CI's newer-lavapipe leg (NERFPP_REQUIRE_LAYERED=1).

mod common;
use common::*;
use nerfpp::model::{Model, NumericMode};
use nerfpp::nerf::occupancy::Occupancy;
use nerfpp::nerf::{MlpChoice, RenderOptions, Renderer};
use nerfpp::rays::Rays;

/// Renders `rays` with the fused kernel and with the layered one under `opts` and asserts
/// that every output is the same bit for bit; returns the layered renderer's MLP path.
fn same(ctx: &TestGpu, model: &Model, rays: &Rays, opts: &RenderOptions, what: &str) -> String {
    let fused = RenderOptions {
        mlp: MlpChoice::Portable,
        ..opts.clone()
    };
    let layered = RenderOptions {
        mlp: MlpChoice::Layered,
        ..opts.clone()
    };
    let mut rf = Renderer::new(ctx, model, &fused).expect("fused renderer");
    let mut rl = Renderer::new(ctx, model, &layered).expect("layered renderer");
    assert!(rf.mlp_path().starts_with("portable"), "{}", rf.mlp_path());
    let a = rf.render(rays, &fused).expect("fused renders");
    let b = rl.render(rays, &layered).expect("layered renders");
    assert_eq!(
        a, b,
        "{what}: the layered MLP differs from the fused kernel"
    );
    rl.mlp_path()
}

#[test]
fn layered_equals_fused_bit_for_bit() {
    let Some(ctx) = gpu() else { return };
    if !has_layered_driver(
        &ctx,
        "layered_equals_fused_bit_for_bit",
        "the layered MLP against the fused kernel",
    ) {
        return;
    }
    // The official-trained tiny model on 1,383 rays: 48 fine samples per ray, so the fine
    // level's 66,384 samples fill four slices of 16,384 and part of a fifth.
    let model = Model::load(&demo_model_path()).expect("demo model");
    let rays = demo_rays(5);
    for numeric in [NumericMode::Official, NumericMode::Robust] {
        let opts = RenderOptions {
            numeric,
            debug: true,
            ..Default::default()
        };
        let path = same(&ctx, &model, &rays, &opts, &format!("tiny, {numeric:?}"));
        assert!(path.starts_with("layered"), "{path}");
        // Only the last level returned: the coarse level runs σ only (no colour branch).
        let last = RenderOptions {
            all_levels: false,
            ..opts.clone()
        };
        same(&ctx, &model, &rays, &last, "tiny, last level only");
        // The foreground alone (no background sampling or MLP).
        let fg = RenderOptions {
            background: false,
            ..opts
        };
        same(&ctx, &model, &rays, &fg, "tiny, foreground only");
    }
    // The paper's architecture (8 x 256, skip at layer 4, 84-wide bg encoding).
    let paper = Model::load(&fixture("nerfnet_paper.safetensors")).expect("paper model");
    let opts = RenderOptions {
        debug: true,
        ..Default::default()
    };
    same(&ctx, &paper, &demo_rays(97), &opts, "paper");
    // The default picks the layered path on a CPU driver it is for.
    if MlpChoice::Auto.layered(ctx.info()) {
        let r = Renderer::new(&ctx, &model, &RenderOptions::default()).expect("renderer");
        assert!(r.mlp_path().starts_with("layered"), "{}", r.mlp_path());
    }
    let layered = RenderOptions {
        mlp: MlpChoice::Layered,
        ..Default::default()
    };
    let r = Renderer::new(&ctx, &model, &layered).expect("renderer");
    // What bench reports of it: one sample per invocation, 16 outputs (the tiny model's layers
    // are wider than 16), the widest input unrolled whole: the view layer's (the 256-wide
    // remap and the direction's encoding; the tiny model has no wider skip layer).
    let p = nerfpp::job::bench::MlpPath::of(&r);
    let cfg = &model.config;
    let view_layer = nerfpp::model::REMAP_WIDTH + cfg.dir_embed_dim();
    assert!(cfg
        .volumes()
        .iter()
        .all(|&v| (0..cfg.netdepth).all(|l| cfg.base_in_dim(v, l) <= view_layer)));
    assert_eq!(
        (p.samples_per_invocation, p.outputs_per_tile, p.unroll),
        (1, 16, view_layer as u32),
        "{p:?}"
    );
}

#[test]
fn layered_compacted_equals_fused_bit_for_bit() {
    let Some(ctx) = gpu() else { return };
    if !has_layered_driver(
        &ctx,
        "layered_compacted_equals_fused_bit_for_bit",
        "the compacted layered MLP against the fused kernel",
    ) {
        return;
    }
    let model = Model::load(&demo_model_path()).expect("demo model");
    let rays = demo_rays(5);
    let base = RenderOptions {
        numeric: model.numeric_mode(),
        debug: true,
        ..Default::default()
    };
    // Early ray termination with a threshold rays reach (segments of 8 samples, most lists
    // shorter than the level), and per-ray importance counts: the lists the device writes
    // size the layered grids (dispatch_args_slices).
    for (stop_below, segment, adaptive) in [(1e-2, 8, 0.0), (0.0, 1, 0.05), (1e-3, 16, 0.02)] {
        let o = RenderOptions {
            stop_below,
            segment,
            adaptive,
            ..base.clone()
        };
        same(
            &ctx,
            &model,
            &rays,
            &o,
            &format!("stop {stop_below} segment {segment} adaptive {adaptive}"),
        );
    }
    // Known-empty space left out: an occupancy grid with every other cell clear.
    let levels = model.config.cascade_samples.len();
    let half = Occupancy {
        res: 4,
        sigma_below: [1.0; 2],
        levels: vec![vec![0x5555_5555; Occupancy::words_per_level(4)]; levels],
        bg_levels: vec![vec![0x5555_5555; Occupancy::bg_words_per_level(4)]; levels],
    };
    let grid = RenderOptions {
        empty_below: 1.0,
        empty_grid: 4,
        ..base.clone()
    };
    let mut outs = Vec::new();
    for mlp in [MlpChoice::Portable, MlpChoice::Layered] {
        let o = RenderOptions {
            mlp,
            ..grid.clone()
        };
        let mut r = Renderer::new(&ctx, &model, &o).expect("renderer");
        r.set_occupancy(half.clone()).expect("fits");
        outs.push(r.render(&rays, &o).expect("renders"));
    }
    assert_eq!(
        outs[0], outs[1],
        "grid: the layered MLP differs from the fused kernel"
    );
}

/// `dispatch_args_slices` writes its twin's grids (reference::dispatch_args::slices) for lists
/// that end inside, at the edge of and before a batch of slices, from the first slice and from
/// a later one, and adds the list's length to its counter once (from the first slice only).
#[test]
fn slice_grids_match_their_twin() {
    use nerfpp::abi::layer::DispatchArgsSlicesPush;
    use nerfpp::gpu::{Buffer, Pipeline, Recorder};
    use nerfpp::kernels::k;
    let Some(ctx) = gpu() else { return };
    let pipe = Pipeline::new(&ctx, k::DISPATCH_ARGS_SLICES, &[]).expect("pipeline");
    let gx = [1u32, 4, 16, 1];
    let slice_tiles = 3;
    for (live, slice0, n_slices) in [
        (0u32, 0u32, 5u32),
        (1, 0, 5),
        (640, 0, 5),
        (577, 1, 4),
        (5000, 2, 7),
    ] {
        let mut list = vec![0u32; 8];
        list[0] = live;
        let live_buf = Buffer::from_slice(&ctx, "test.live", &list).expect("buffer");
        let args = Buffer::from_slice(&ctx, "test.args", &vec![7u32; 3 * 64]).expect("buffer");
        let stats = Buffer::from_slice(&ctx, "test.stats", &[5u32; 4]).expect("buffer");
        let push = DispatchArgsSlicesPush {
            slice0,
            n_slices,
            slice_tiles,
            n_gx: 3,
            stat: 2,
            gx0: gx,
            ..Default::default()
        };
        let mut rec = Recorder::new(&ctx).expect("recorder");
        let bind = [("live", &live_buf), ("args", &args), ("stats", &stats)];
        rec.dispatch(&pipe, &bind, &push, pipe.groups((n_slices * 3) as usize, 1))
            .expect("dispatch");
        rec.finish().expect("runs");
        let got: Vec<u32> = args.download(3 * 64).expect("download");
        let want =
            nerfpp::reference::dispatch_args::slices(live, slice0, n_slices, slice_tiles, &gx[..3]);
        let got3: Vec<[u32; 3]> = got
            .chunks(3)
            .take(want.len())
            .map(|c| [c[0], c[1], c[2]])
            .collect();
        assert_eq!(got3, want, "{live} samples from slice {slice0}");
        assert!(
            got[3 * want.len()..].iter().all(|&v| v == 7),
            "nothing written past the batch"
        );
        let s: Vec<u32> = stats.download(4).expect("download");
        let added = if slice0 == 0 { live } else { 0 };
        assert_eq!(
            s,
            [5, 5, 5 + added, 5],
            "{live} samples from slice {slice0}: the counter"
        );
    }
}
