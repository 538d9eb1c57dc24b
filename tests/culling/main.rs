//! Leaving out samples a render does not need (`cull_fg` / `cull_bg` + the compacted MLP):
//! known-empty space from the foreground occupancy grid, and the background behind a spent
//! foreground. Each is an approximation with an exact definition — σ = 0 and rgb = 0 at the
//! samples left out — whose CPU twin is `reference::render::render_culled`; the GPU must match
//! that twin to the forward oracle tolerance, and compaction alone must change nothing.

#[path = "../common/mod.rs"]
mod common;

mod knobs;
use common::*;
use nerfpp::model::{Model, Volume};
use nerfpp::nerf::occupancy::Occupancy;
use nerfpp::nerf::{MlpChoice, RenderOptions, Renderer};
use nerfpp::rays::Rays;
use nerfpp::reference::cull::Cull;
use nerfpp::reference::occupancy::twin_sigma;
use nerfpp::reference::render::render_culled;
use nerfpp::reference::{sphere::depth2pts_outside, to64};

/// The GPU's level `g` equals the twin's `t` on the rays `keep`, at the forward oracle's
/// tolerance: colours, opacity to 1e-4 absolute, depths to 1e-4 relative.
fn assert_matches_twin(
    g: &nerfpp::output::LevelOutput,
    t: &nerfpp::output::LevelOutput,
    keep: &[usize],
    what: &str,
) {
    let pick3 = |v: &[[f64; 3]]| flat3(&keep.iter().map(|&i| v[i]).collect::<Vec<_>>());
    let pick = |v: &[f64]| keep.iter().map(|&i| v[i]).collect::<Vec<_>>();
    for (name, a, b) in [
        ("rgb", pick3(&g.rgb), pick3(&t.rgb)),
        ("fg_rgb", pick3(&g.fg_rgb), pick3(&t.fg_rgb)),
        ("bg_rgb", pick3(&g.bg_rgb), pick3(&t.bg_rgb)),
        ("bg_lambda", pick(&g.bg_lambda), pick(&t.bg_lambda)),
    ] {
        let d = max_abs(&a, &b);
        assert!(d <= 1e-4, "{what}: {name} max |Δ| {d:.2e} to the twin");
    }
    for (name, a, b) in [
        ("fg_depth", pick(&g.fg_depth), pick(&t.fg_depth)),
        ("bg_depth", pick(&g.bg_depth), pick(&t.bg_depth)),
    ] {
        let d = max_rel(&a, &b, 1e-3);
        assert!(
            d <= 1e-4,
            "{what}: {name} relative error {d:.2e} to the twin"
        );
    }
}

/// The f64 twin's render of `rays` with `cull` left out, in `opts`' numeric mode.
fn twin_render(
    model: &Model,
    rays: &Rays,
    opts: &RenderOptions,
    cull: &Cull,
) -> nerfpp::output::RenderOutput {
    render_culled(
        model,
        rays,
        opts.numeric,
        nerfpp::reference::mlp_fwd::Storage::F64,
        cull,
    )
    .expect("twin renders")
}

/// The rays the twin decides alike on either side of a threshold (`differs(i)`: ray i's
/// results differ between the twin at the threshold's fp32 reach below and above it), and how
/// many it does not; at most 2 % may be that close.
fn unambiguous(n_rays: usize, what: &str, differs: impl Fn(usize) -> bool) -> (Vec<usize>, usize) {
    let ambiguous: Vec<bool> = (0..n_rays).map(differs).collect();
    let n_amb = ambiguous.iter().filter(|&&a| a).count();
    assert!(
        n_amb * 50 <= n_rays,
        "{what}: {n_amb} of {n_rays} rays within fp32 reach of the threshold"
    );
    ((0..n_rays).filter(|&i| !ambiguous[i]).collect(), n_amb)
}

fn demo_model() -> Model {
    Model::load(&demo_model_path()).expect("demo model")
}

/// The exact render of `model` in its own numeric mode, with the debug outputs (sample depths
/// and weights) that the twin comparisons read.
fn exact_options(model: &Model) -> RenderOptions {
    RenderOptions {
        numeric: model.numeric_mode(),
        debug: true,
        ..Default::default()
    }
}

/// The demo model, every fifth ray of its view, the exact options, a renderer and the exact
/// render: what the knob tests compare against.
fn exact_render(
    ctx: &nerfpp::gpu::Context,
) -> (
    Model,
    Rays,
    RenderOptions,
    Renderer,
    nerfpp::output::RenderOutput,
) {
    let model = demo_model();
    let rays = demo_rays(5);
    let base = exact_options(&model);
    let mut r = Renderer::new(ctx, &model, &base).expect("renderer");
    let exact = r.render(&rays, &base).expect("renders");
    (model, rays, base, r, exact)
}

/// The GPU's σ probes equal the twin's (fg and bg nets), and the GPU's grids equal the twin's:
/// each threshold is put in the middle of the widest gap between the twin's σ values of one
/// volume around their median, so that fp32 rounding is unlikely to decide a point differently.
#[test]
fn occupancy_grid_matches_the_twin() {
    let Some(ctx) = gpu() else { return };
    let model = demo_model();
    let res = 32;
    let opts = RenderOptions {
        numeric: model.numeric_mode(),
        ..Default::default()
    };
    let mut r = Renderer::new(&ctx, &model, &opts).expect("renderer");
    // σ on a few thousand points: GPU vs twin.
    // Probe points: fg in the cube, bg on the sphere with 1/r in [0, 1].
    let pts: Vec<[f32; 4]> = (0..4096)
        .map(|i| {
            let f = |k: u32| {
                ((i as u32).wrapping_mul(2_654_435_761).rotate_left(k) % 2001) as f32 / 1000.0 - 1.0
            };
            [f(0), f(11), f(22), 0.5 * f(5) + 0.5]
        })
        .collect();
    let on_sphere: Vec<[f32; 4]> = pts
        .iter()
        .map(|p| {
            let n = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt().max(1e-3);
            [p[0] / n, p[1] / n, p[2] / n, p[3]]
        })
        .collect();
    let levels = model.config.cascade_samples.len();
    let mut twin = twin_sigma(&model);
    use nerfpp::nerf::occupancy::SigmaSource;
    let mut twin_values = [Vec::new(), Vec::new()];
    for (level, volume, pts) in
        (0..levels).flat_map(|l| [(l, Volume::Fg, &pts), (l, Volume::Bg, &on_sphere)])
    {
        let g = r.sigma(level, volume, pts).expect("gpu σ");
        let t = twin.sigma(level, volume, pts).unwrap();
        let worst = g
            .iter()
            .zip(&t)
            .map(|(a, b)| (a - b).abs() / b.abs().max(1.0))
            .fold(0.0f32, f32::max);
        eprintln!("level {level} {volume:?}: σ GPU vs twin, max rel/abs error {worst:.2e}");
        assert!(
            worst < 1e-4,
            "level {level} {volume:?}: σ differs by {worst:.2e}"
        );
        twin_values[volume as usize].extend(t);
    }
    // One threshold from each volume's σ values, so that both grids are tested non-trivially.
    for (v, values) in twin_values.iter_mut().enumerate() {
        values.sort_by(f32::total_cmp);
        let n = values.len();
        // (A background cell takes the max over 27 points and 80 neighbours: its threshold
        // must sit high in the σ distribution for the grid to have clear cells.)
        let range = if v == 0 {
            n / 4..3 * n / 4
        } else {
            90 * n / 100..97 * n / 100
        };
        let (gap, tau) = range
            .map(|i| (values[i + 1] - values[i], 0.5 * (values[i + 1] + values[i])))
            .fold((0.0f32, 0.0f32), |a, b| if b.0 > a.0 { b } else { a });
        eprintln!(
            "threshold σ = {tau:.4} (gap {gap:.2e} between {} probe σ values)",
            ["fg", "bg"][v]
        );
        let gpu_grid = r.occupancy(res, [tau; 2]).expect("gpu grid").clone();
        let twin_grid = Occupancy::build(res, [tau; 2], levels, twin_sigma(&model)).unwrap();
        for level in 0..levels {
            let (f, b) = (
                gpu_grid.occupied_fraction(level),
                gpu_grid.bg_occupied_fraction(level),
            );
            eprintln!(
                "  level {level}: {:.1} % of the fg cells occupied, {:.1} % of the bg cells",
                100.0 * f,
                100.0 * b
            );
            let frac = [f, b][v];
            assert!(
                frac > 0.0 && frac < 1.0,
                "level {level}: a trivial grid ({frac})"
            );
        }
        // (A lattice σ within fp32 reach of the threshold would decide a cell differently; the
        // probe's gap makes that unlikely, and the message says how many cells.)
        let differ = |a: Vec<u32>, b: Vec<u32>| {
            a.iter()
                .zip(&b)
                .map(|(x, y)| (x ^ y).count_ones())
                .sum::<u32>()
        };
        let d_fg = differ(gpu_grid.words(), twin_grid.words());
        let d_bg = differ(gpu_grid.bg_words(), twin_grid.bg_words());
        assert_eq!(
            (d_fg, d_bg),
            (0, 0),
            "GPU and twin grids differ in (fg, bg) cells at σ threshold {tau}"
        );
    }
    drop(r);
    assert_no_validation_errors(&ctx);
}

/// Compaction alone changes nothing: with every cell occupied, `empty_below > 0` runs the
/// cull and the compacted MLP over every sample and must give the exact render, bit for bit
/// (samples are independent, so their order in the list does not matter) — on the portable
/// MLP, and on the cooperative-matrix one where the device has a shape.
#[test]
fn compaction_with_nothing_left_out_is_bit_identical() {
    let Some(ctx) = gpu() else { return };
    let model = demo_model();
    let rays = demo_rays(7);
    let levels = model.config.cascade_samples.len();
    let full = Occupancy {
        res: 4,
        sigma_below: [1.0; 2],
        levels: vec![vec![u32::MAX; Occupancy::words_per_level(4)]; levels],
        bg_levels: vec![vec![u32::MAX; Occupancy::bg_words_per_level(4)]; levels],
    };
    let mut paths = vec![MlpChoice::Portable];
    if has_coopmat(&ctx, "culling on the coopmat path") {
        paths.push(MlpChoice::Coopmat);
    }
    for mlp in paths {
        let exact = RenderOptions {
            mlp,
            ..exact_options(&model)
        };
        let mut r = Renderer::new(&ctx, &model, &exact).expect("renderer");
        let a = r.render(&rays, &exact).expect("renders");
        r.set_occupancy(full.clone()).expect("fits");
        let culled = RenderOptions {
            empty_below: 1.0,
            empty_grid: 4,
            ..exact.clone()
        };
        let b = r.render(&rays, &culled).expect("renders");
        assert_eq!(a, b, "{mlp:?}: compacted render differs from the exact one");
        // Early ray termination whose threshold no ray reaches (official transmittance keeps
        // TINY_NUMBER per sample, so it never falls below 1e-30): segments, the running
        // transmittance and the indirect grids alone, bit for bit.
        for segment in [1, 7, 16] {
            let segmented = RenderOptions {
                stop_below: 1e-30,
                segment,
                ..exact.clone()
            };
            let c = r.render(&rays, &segmented).expect("renders");
            assert_eq!(
                a, c,
                "{mlp:?}: segments of {segment} differ from the exact render"
            );
        }
    }
    assert_no_validation_errors(&ctx);
}

/// Early ray termination: the GPU equals its twin (the same segments, the same transmittance
/// rule) to the forward oracle's tolerance on every ray whose decision is not within fp32 reach
/// of the threshold, counts the same MLP evaluations, leaves real work out, and moves every
/// output of every ray by at most ε times the largest value it can take (colour and opacity:
/// 1; foreground depth: the ray's far bound; background depth in 1/r: 1).
#[test]
fn early_termination_matches_its_twin_and_its_bound() {
    let Some(ctx) = gpu() else { return };
    let (model, rays, base, mut r, exact) = exact_render(&ctx);
    let last = exact.levels.len() - 1;
    let n_s = model.config.samples_at(last);
    let twin = |eps: f64, segment: usize| {
        let cull = Cull {
            stop_below: eps,
            segment,
            ..Default::default()
        };
        twin_render(&model, &rays, &base, &cull)
    };
    for (eps, segment) in [(0.3f32, 8u32), (0.6, 5), (0.05, 16)] {
        let o = RenderOptions {
            stop_below: eps,
            segment,
            ..base.clone()
        };
        let gpu = r.render(&rays, &o).expect("renders");
        let t = twin(eps as f64, segment as usize);
        // Rays whose decision a relative 1e-4 of ε changes: fp32 may decide those either way.
        let (lo, hi) = (
            twin(eps as f64 * (1.0 - 1e-4), segment as usize),
            twin(eps as f64 * (1.0 + 1e-4), segment as usize),
        );
        let l = last;
        let (keep, n_amb) = unambiguous(rays.len(), &format!("ε {eps}"), |i| {
            lo.levels[l].rgb[i] != hi.levels[l].rgb[i]
                || lo.levels[l].bg_lambda[i] != hi.levels[l].bg_lambda[i]
        });
        let g = &gpu.levels[l];
        assert_matches_twin(
            g,
            &t.levels[l],
            &keep,
            &format!("ε {eps}, segment {segment}"),
        );
        // The same work: the twin's evaluations, up to the ambiguous rays' samples.
        for v in 0..2 {
            let (ge, te) = (gpu.mlp_evals[l][v] as i64, t.mlp_evals[l][v] as i64);
            assert!(
                (ge - te).unsigned_abs() as usize <= n_amb * n_s,
                "ε {eps}: volume {v}: GPU evaluated {ge} samples, the twin {te}"
            );
        }
        let total = 2 * rays.len() * n_s;
        let evaluated = (gpu.mlp_evals[l][0] + gpu.mlp_evals[l][1]) as usize;
        assert!(
            evaluated < total,
            "ε {eps}: nothing left out ({evaluated} of {total})"
        );
        // The bound, on every ray.
        let e = &exact.levels[l];
        let slack = 1.0 + 1e-3;
        for i in 0..rays.len() {
            let far = e.fg_z_max[i];
            let checks = [
                (
                    "rgb",
                    (0..3)
                        .map(|c| (g.rgb[i][c] - e.rgb[i][c]).abs())
                        .fold(0.0, f64::max),
                    1.0,
                ),
                (
                    "fg_rgb",
                    (0..3)
                        .map(|c| (g.fg_rgb[i][c] - e.fg_rgb[i][c]).abs())
                        .fold(0.0, f64::max),
                    1.0,
                ),
                (
                    "bg_rgb",
                    (0..3)
                        .map(|c| (g.bg_rgb[i][c] - e.bg_rgb[i][c]).abs())
                        .fold(0.0, f64::max),
                    1.0,
                ),
                ("bg_lambda", (g.bg_lambda[i] - e.bg_lambda[i]).abs(), 1.0),
                ("fg_depth", (g.fg_depth[i] - e.fg_depth[i]).abs(), far),
                ("bg_depth", (g.bg_depth[i] - e.bg_depth[i]).abs(), 1.0),
            ];
            for (what, d, max) in checks {
                assert!(
                    d <= eps as f64 * max * slack + 1e-6,
                    "ε {eps}, segment {segment}, ray {i}: {what} moved by {d:.3e}, more than ε·{max:.3}"
                );
            }
        }
        eprintln!(
            "ε {eps}, segment {segment}: {:.1} % of the last level's samples evaluated, {n_amb} ambiguous rays",
            100.0 * evaluated as f64 / total as f64
        );
    }
    drop(r);
    assert_no_validation_errors(&ctx);
}

/// Leaving out known-empty space and spent backgrounds on the bundled model's view of the
/// built-in scene: the GPU render equals the twin of the approximation (σ = 0, rgb = 0 at the
/// samples left out) to the forward oracle's tolerance on every ray whose decisions are not
/// within fp32 reach of a cell boundary or the threshold, and a real share of the foreground
/// samples is left out.
#[test]
fn leaving_out_samples_matches_the_twin_of_the_approximation() {
    let Some(ctx) = gpu() else { return };
    let (model, rays, base, mut r, exact) = exact_render(&ctx);
    for (empty_below, spent_below) in [(2.0f32, 0.0f32), (2.0, 0.05), (0.0, 0.05)] {
        let o = RenderOptions {
            empty_below,
            empty_grid: 32,
            spent_below,
            ..base.clone()
        };
        let gpu = r.render(&rays, &o).expect("renders");
        let grid =
            (empty_below > 0.0).then(|| r.occupancy(32, [empty_below; 2]).expect("grid").clone());
        let cull = Cull {
            grid: grid.as_ref(),
            spent_below: spent_below as f64,
            ..Default::default()
        };
        let twin = twin_render(&model, &rays, &base, &cull);
        // Rays where the GPU decided a sample differently from the twin: its fp32 depths put a
        // point in another cell, or its transmittance fell on the other side of the threshold.
        // (The cull kernel's point is o + z·d in f32 without fusing, reproduced here exactly.)
        let last = gpu.levels.len() - 1;
        let ambiguous: Vec<bool> = (0..rays.len())
            .map(|i| {
                let (o, d) = (rays.origin[i], rays.dir[i]);
                let cell_differs = grid.as_ref().is_some_and(|g| {
                    (0..=last).any(|m| {
                        gpu.levels[m].fg_z_vals[i]
                            .iter()
                            .zip(&twin.levels[m].fg_z_vals[i])
                            .any(|(&zg, &zt)| {
                                let p = |z: f32| [0, 1, 2].map(|k| o[k] + z * d[k]);
                                g.occupied(m, p(zg as f32)) != g.occupied(m, p(zt as f32))
                            })
                    })
                });
                // Background: the twin's mapping of the GPU's and its own 1/r, and a margin of
                // 2e-5 cell for the GPU's fp32 mapping (its trigonometry is not the twin's; the
                // mapping agrees to ~1e-6, tests/forward_oracle.rs).
                let bg_differs = grid.as_ref().is_some_and(|g| {
                    (0..=last).any(|m| {
                        gpu.levels[m].bg_z_vals[i]
                            .iter()
                            .zip(&twin.levels[m].bg_z_vals[i])
                            .any(|(&zg, &zt)| {
                                let (o, d) = (to64(o), to64(d));
                                let pg = depth2pts_outside(o, d, zg).0;
                                let pt = depth2pts_outside(o, d, zt).0;
                                let f = |p: [f64; 4]| p.map(|v| v as f32);
                                let res = g.bg_res() as f64;
                                // (1/r itself is exact on the GPU: no margin there.)
                                let near_edge = (0..3).any(|k| {
                                    let q = (pg[k] + 1.0) * 0.5 * res;
                                    let e = q.round();
                                    e > 0.0 && e < res && (q - e).abs() < 2e-5
                                });
                                near_edge || g.bg_occupied(m, f(pg)) != g.bg_occupied(m, f(pt))
                            })
                    })
                });
                let eps = spent_below as f64;
                let spent_differs = spent_below > 0.0
                    && (gpu.levels[last].bg_lambda[i] < eps)
                        != (twin.levels[last].bg_lambda[i] < eps);
                cell_differs || bg_differs || spent_differs
            })
            .collect();
        let n_amb = ambiguous.iter().filter(|&&a| a).count();
        assert!(
            n_amb * 50 <= rays.len(),
            "{n_amb} of {} rays decided differently from the twin",
            rays.len()
        );
        let keep: Vec<usize> = (0..rays.len()).filter(|&i| !ambiguous[i]).collect();
        for m in 0..=last {
            assert_matches_twin(
                &gpu.levels[m],
                &twin.levels[m],
                &keep,
                &format!("empty_below {empty_below}, spent_below {spent_below}, level {m}"),
            );
        }
        // How much was left out, and what it did to the last level (against the exact render).
        let (e, g) = (&exact.levels[last], &gpu.levels[last]);
        let left_fg = g.fg_weights.iter().flatten().filter(|&&w| w == 0.0).count() as f64
            - e.fg_weights.iter().flatten().filter(|&&w| w == 0.0).count() as f64;
        let total = e.fg_weights.iter().map(Vec::len).sum::<usize>() as f64;
        let err = max_abs(&flat3(&e.rgb), &flat3(&g.rgb));
        eprintln!(
            "empty_below {empty_below}, spent_below {spent_below}: {n_amb} rays decided differently; last level: {:.1} % more fg samples with zero weight, rgb max |Δ| to exact {err:.2e}",
            100.0 * left_fg / total
        );
        if empty_below > 0.0 {
            let grid = grid.as_ref().expect("built");
            let clear_samples = (0..rays.len())
                .flat_map(|i| {
                    let (o, d) = (rays.origin[i], rays.dir[i]);
                    e.fg_z_vals[i].iter().map(move |&z| {
                        let z = z as f32;
                        [0, 1, 2].map(|k| o[k] + z * d[k])
                    })
                })
                .filter(|&p| !grid.occupied(last, p))
                .count() as f64;
            eprintln!(
                "  {:.1} % of the last level's fg samples in clear cells",
                100.0 * clear_samples / total
            );
            assert!(clear_samples > 0.2 * total, "too little empty space found");
        }
    }
    drop(r);
    assert_no_validation_errors(&ctx);
}
