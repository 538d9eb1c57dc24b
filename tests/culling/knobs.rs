//! The render knobs beyond compaction: the `--fast` probe's choice within its budget, the
//! coarse density lattice and per-ray importance counts, each against its twin.

use super::*;

/// `--fast`: the probe measures every knob set against the exact render and never takes one
/// over its budget, nor one that leaves no work out (its time can only be the timer's noise) —
/// with none left, the exact render is the choice.
#[test]
fn fast_probe_never_takes_a_knob_set_over_its_budget() {
    use nerfpp::nerf::fast::{choose, Knobs};
    let Some(ctx) = gpu() else { return };
    let model = demo_model();
    let rays = demo_rays(3);
    // The probe's rays (how a job's are drawn is fast::path_probe's, tested there).
    let probe = rays.clone();
    let base = RenderOptions {
        all_levels: false,
        numeric: model.numeric_mode(),
        ..Default::default()
    };
    let mut r = Renderer::new(&ctx, &model, &base).expect("renderer");
    let coarse = Knobs {
        early_stop: 0.9,
        segment: 1,
        ..Knobs::exact()
    };
    let harmless = Knobs {
        early_stop: 1e-30,
        ..Knobs::exact()
    };
    let (o, p) =
        choose(&mut r, &probe, &base, 40.0, &[coarse, harmless], &|_, _| {}).expect("probes");
    assert!(
        !p.rows[0].within_budget && p.rows[0].psnr_to_exact < 40.0,
        "{}",
        p.report()
    );
    assert!(
        p.rows[0].mlp_evals_per_ray < p.exact_mlp_evals_per_ray,
        "{}",
        p.report()
    );
    assert!(
        p.rows[1].within_budget && p.rows[1].psnr_to_exact.is_infinite(),
        "{}",
        p.report()
    );
    assert!(
        p.chosen == Knobs::exact() || p.chosen == harmless,
        "{}",
        p.report()
    );
    assert_eq!(Knobs::of(&o), p.chosen);
    // Each row against the exact time interpolated to its place between the exact render's
    // timings before and after the rows.
    assert!(
        p.exact_seconds > 0.0 && p.exact_seconds_after > 0.0,
        "{}",
        p.report()
    );
    for (i, row) in p.rows.iter().enumerate() {
        let exact_here =
            p.exact_seconds + (p.exact_seconds_after - p.exact_seconds) * (i as f64 + 0.5) / 2.0;
        assert!(
            (row.speedup - exact_here / row.seconds).abs() <= 1e-12 * row.speedup,
            "{}",
            p.report()
        );
    }
    let (o, p) = choose(&mut r, &probe, &base, 40.0, &[coarse], &|_, _| {}).expect("probes");
    assert_eq!(p.chosen, Knobs::exact(), "{}", p.report());
    assert_eq!(o.stop_below, 0.0);
    assert!(choose(&mut r, &probe, &base, f64::NAN, &[coarse], &|_, _| {}).is_err());
    drop(r);
    assert_no_validation_errors(&ctx);
}

/// The coarse level's density lattice (`--coarse-lattice`): the GPU's render equals its twin's
/// (the same lattice, trilinear at the coarse samples, the fine samples placed from it) to the
/// forward oracle's tolerance; the coarse foreground gets no MLP work; the lattice is σ of the
/// coarse net at its corners (the twin's σ there); and a render that returns every level is
/// refused, naming the flag.
#[test]
fn coarse_density_lattice_matches_its_twin() {
    let Some(ctx) = gpu() else { return };
    let model = demo_model();
    let rays = demo_rays(5);
    let base = RenderOptions {
        all_levels: false,
        ..exact_options(&model)
    };
    let mut r = Renderer::new(&ctx, &model, &base).expect("renderer");
    let exact = r.render(&rays, &base).expect("renders");
    let res = 16;
    let o = RenderOptions {
        coarse_lattice: true,
        empty_grid: res,
        ..base.clone()
    };
    let gpu = r.render(&rays, &o).expect("renders");
    let lattices = r.density_lattices(res).expect("lattice").to_vec();
    assert_eq!(lattices.len(), 1, "one level before the last");
    // The lattice holds the coarse net's σ at the corners of the cells touching the ball.
    let corners: Vec<[f32; 4]> = (0..(res as usize + 1).pow(3))
        .step_by(97)
        .map(|i| {
            let n = res as usize + 1;
            let at = |k: usize| (-1.0 + 2.0 * k as f64 / res as f64) as f32;
            [at(i % n), at(i / n % n), at(i / (n * n)), 0.0]
        })
        .filter(|p| p[0] * p[0] + p[1] * p[1] + p[2] * p[2] < 0.8)
        .collect();
    use nerfpp::nerf::occupancy::SigmaSource;
    let twin_s = twin_sigma(&model)
        .sigma(0, Volume::Fg, &corners)
        .expect("twin σ");
    for (p, s) in corners.iter().zip(&twin_s) {
        let l = nerfpp::reference::lattice_fg::sigma_at(&lattices[0], [p[0], p[1], p[2]]);
        assert!(
            (l - *s as f64).abs() <= 1e-4 * (1.0 + s.abs() as f64),
            "corner {p:?}: lattice σ {l}, twin σ {s}"
        );
    }
    let cull = Cull {
        coarse_lattice: &lattices,
        ..Default::default()
    };
    let twin = twin_render(&model, &rays, &base, &cull);
    let last = twin.levels.len() - 1;
    let all: Vec<usize> = (0..rays.len()).collect();
    assert_matches_twin(&gpu.levels[0], &twin.levels[last], &all, "coarse lattice");
    // No coarse foreground MLP work, every other sample evaluated.
    assert_eq!((gpu.mlp_evals[0][0], twin.mlp_evals[0][0]), (0, 0));
    let n = rays.len() as u64;
    assert_eq!(gpu.mlp_evals[0][1], n * model.config.samples_at(0) as u64);
    assert_eq!(
        gpu.mlp_evals[last][0],
        n * model.config.samples_at(last) as u64
    );
    // An approximation that moves the fine samples, not a copy of the exact render.
    assert_ne!(gpu.levels[0].rgb, exact.levels[0].rgb);
    let every = RenderOptions {
        all_levels: true,
        ..o.clone()
    };
    let e = r.render(&rays, &every).expect_err("every level returned");
    assert!(
        matches!(
            &e,
            nerfpp::nerf::RenderError::Setting {
                setting: nerfpp::nerf::Setting::CoarseLattice,
                ..
            }
        ),
        "{e}"
    );
    drop(r);
    assert_no_validation_errors(&ctx);
}

/// Per-ray importance counts (`--adaptive-samples K`): the GPU's render equals its twin's (a
/// ray draws a subset of its importance samples per volume, every s-th of the exact render's
/// for ⌈K·c⌉·s ≤ n < 2·⌈K·c⌉·s (`reference::sample::adaptive_draws`), the other slots repeat its first coarse
/// sample and get no MLP work) to the forward oracle's tolerance on every ray whose count is
/// not within fp32 reach of an integer, each ray draws the twin's count, the work is the
/// twin's, and it is less than the exact render's.
#[test]
fn adaptive_sample_counts_match_their_twin() {
    let Some(ctx) = gpu() else { return };
    let (model, rays, base, mut r, exact) = exact_render(&ctx);
    let last = exact.levels.len() - 1;
    let n_s = model.config.samples_at(last);
    let twin = |k: f64| {
        let cull = Cull {
            adaptive: k,
            ..Default::default()
        };
        twin_render(&model, &rays, &base, &cull)
    };
    for k in [4.0f32, 12.0] {
        let o = RenderOptions {
            adaptive: k,
            ..base.clone()
        };
        let gpu = r.render(&rays, &o).expect("renders");
        let t = twin(k as f64);
        // Rays whose count a relative 1e-4 of K changes: fp32 may count those either way.
        let (lo, hi) = (twin(k as f64 * (1.0 - 1e-4)), twin(k as f64 * (1.0 + 1e-4)));
        let (keep, n_amb) = unambiguous(rays.len(), &format!("K {k}"), |i| {
            lo.levels[last].fg_z_vals[i] != hi.levels[last].fg_z_vals[i]
                || lo.levels[last].bg_z_vals[i] != hi.levels[last].bg_z_vals[i]
        });
        let (g, tl) = (&gpu.levels[last], &t.levels[last]);
        assert_matches_twin(g, tl, &keep, &format!("K {k}"));
        // The count: the slots left unused repeat the first sample (empty intervals).
        let repeats = |z: &[f64]| z.iter().take_while(|&&v| v == z[0]).count();
        for &i in &keep {
            for (name, a, b) in [
                ("fg", &g.fg_z_vals[i], &tl.fg_z_vals[i]),
                ("bg", &g.bg_z_vals[i], &tl.bg_z_vals[i]),
            ] {
                assert_eq!(
                    repeats(a),
                    repeats(b),
                    "K {k}, ray {i}: {name} samples drawn, the GPU's {a:?}, the twin's {b:?}"
                );
            }
        }
        for v in 0..2 {
            let (ge, te) = (gpu.mlp_evals[last][v] as i64, t.mlp_evals[last][v] as i64);
            assert!(
                (ge - te).unsigned_abs() as usize <= n_amb * n_s,
                "K {k}: volume {v}: GPU evaluated {ge} samples, the twin {te}"
            );
            assert!(
                gpu.mlp_evals[last][v] < exact.mlp_evals[last][v],
                "K {k}: volume {v}: nothing left out"
            );
        }
        // An approximation, not a copy of the exact render.
        assert_ne!(g.rgb, exact.levels[last].rgb, "K {k}");
        eprintln!(
            "K {k}: {:.1} of {n_s} fg and {:.1} bg samples per ray evaluated, {n_amb} ambiguous rays",
            gpu.mlp_evals[last][0] as f64 / rays.len() as f64,
            gpu.mlp_evals[last][1] as f64 / rays.len() as f64,
        );
    }
    drop(r);
    assert_no_validation_errors(&ctx);
}
