//! `nerfpp bench`: forward throughput, with the device and the weights' origin stated.

use anyhow::Context as _;

use super::BenchArgs;
use nerfpp::model::{Model, ModelConfig};

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    let (model, origin) = match &args.model {
        Some(p) => (Model::load(p)?, format!("model {}", p.display())),
        None => {
            let cfg = match args.preset.as_str() {
                "tiny" => ModelConfig::tiny(),
                "paper" => ModelConfig::paper(),
                other => anyhow::bail!("unknown preset `{other}` (tiny, paper)"),
            };
            (
                Model::random(cfg, 0),
                format!("preset {} with seeded random weights (seed 0)", args.preset),
            )
        }
    };
    let model = args.tuning.with_samples(model)?;
    let ctx = args.device.context()?;
    let opts = args.tuning.options(false, &model);
    let mut renderer = super::renderer(&ctx, &model, &opts)?;
    let side = (args.rays as f64).sqrt().ceil() as usize;
    let mut rays = nerfpp::bench::timing_camera(side, side).rays(1e-4);
    rays = rays.slice(0, args.rays.min(rays.len()));
    // Every level returned; the coarse levels' density lattice applies where only the last is.
    let all_opts = nerfpp::nerf::RenderOptions {
        coarse_lattice: false,
        ..opts.clone()
    };
    let t = nerfpp::bench::forward(&mut renderer, &model, &rays, &all_opts, args.repeats)?;
    // What `render`, `eval` and camera paths run: the same last level, earlier levels σ only.
    let last_opts = nerfpp::nerf::RenderOptions {
        all_levels: false,
        ..opts.clone()
    };
    let t_last = nerfpp::bench::forward(&mut renderer, &model, &rays, &last_opts, args.repeats)?;
    let frame_rays = args.width * args.height;
    let frame_s = frame_rays as f64 / t.rays_per_s;
    let info = ctx.info();
    println!("device      {} ({}, {})", info.name, info.kind, info.driver);
    println!("weights     {origin}");
    println!(
        "config      {}x{}, samples {:?}, {} MLP evaluations per ray",
        model.config.netdepth,
        model.config.netwidth,
        model.config.cascade_samples,
        t.mlp_evals_per_ray
    );
    let tile = renderer.mlp_shape();
    println!("MLP path    {}", renderer.mlp_path());
    println!(
        "timed       {} rays, median of {} after a warm-up: {:.3} s",
        t.rays, args.repeats, t.seconds
    );
    println!(
        "throughput  {:.0} rays/s, {:.1} GFLOP/s in the MLPs{}",
        t.rays_per_s,
        t.mlp_gflops,
        match args.peak_tflops {
            Some(p) => format!(
                " = {:.3} TFLOP/s, {:.1}% of the given {p} TFLOP/s fp16 peak",
                t.mlp_gflops / 1e3,
                100.0 * t.mlp_gflops / 1e3 / p
            ),
            None => String::new(),
        }
    );
    println!(
        "last level  {:.0} rays/s ({:.2}x), {:.1} GFLOP/s: only the last level returned, as render, eval \
         and camera paths do (earlier levels σ only; {})",
        t_last.rays_per_s,
        t_last.rays_per_s / t.rays_per_s,
        t_last.mlp_gflops,
        if opts.coarse_lattice {
            "their foreground σ from the density lattice, the throughput line without it"
        } else {
            "same last-level result"
        }
    );
    let ceiling = nerfpp::bench::alu_ceiling(&ctx)?;
    println!(
        "ceiling     {:.1} GFLOP/s fp32 multiply-add in registers (alu_peak, unroll {}): the MLPs reach {:.0}% of it",
        ceiling.gflops,
        ceiling.unroll,
        100.0 * t.mlp_gflops / ceiling.gflops
    );
    println!(
        "frame       {}x{}: {:.1} s (extrapolated from the timed rays)",
        args.width, args.height, frame_s
    );
    println!(
        "peak device memory {:.1} MiB",
        ctx.peak_bytes() as f64 / (1 << 20) as f64
    );
    let stages = stage_table(
        &ctx,
        &mut renderer,
        &rays,
        if opts.coarse_lattice {
            &last_opts
        } else {
            &all_opts
        },
    )?;
    let knobs = if args.knobs {
        let rows = knob_table(&ctx, &model, &args)?;
        let points: Vec<nerfpp::plot::Point> = rows
            .iter()
            .map(|r| nerfpp::plot::Point {
                label: r.knob.clone(),
                seconds: r.seconds,
                value: r.psnr_to_reference,
            })
            .collect();
        let title = format!(
            "{}: error vs time per knob, {}x{} frame",
            info.name, args.knob_width, args.knob_height
        );
        let text = nerfpp::plot::scatter_png(
            &args.plot,
            &title,
            "PSNR to fp32 reference (dB)",
            &points,
            None,
        )?;
        println!(
            "plot        {}{}",
            args.plot.display(),
            if text {
                ""
            } else {
                " (no TrueType font found: drawn without text; set NERFPP_FONT)"
            }
        );
        rows
    } else {
        Vec::new()
    };
    if let Some(path) = &args.json {
        let v = serde_json::json!({
            "knobs": knobs,
            "stages": stages,
            "device": info.name, "driver": info.driver, "weights": origin, "config": model.config,
            "mlp_path": renderer.mlp_path(), "mlp_coopmat_shape": renderer.coopmat_shape(), "mlp_samples_per_invocation": tile.spt, "mlp_outputs_per_tile": 4 * tile.acc, "mlp_unroll": tile.unroll, "throughput": t, "throughput_last_level": t_last, "alu_ceiling": ceiling, "frame": {"width": args.width, "height": args.height, "seconds_extrapolated": frame_s},
            "peak_device_bytes": ctx.peak_bytes(), "peak_tflops_given": args.peak_tflops,
        });
        nerfpp::io::write_atomic(path, serde_json::to_string_pretty(&v)?.as_bytes())
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

/// Renders the timed rays once more with timestamp queries on and prints GPU time per stage
/// (ray setup and sampling, MLP per volume and level, compositing, transfers), plus the host
/// time around them. Devices without timestamps get a note instead.
fn stage_table(
    ctx: &nerfpp::gpu::Context,
    renderer: &mut nerfpp::nerf::Renderer,
    rays: &nerfpp::rays::Rays,
    opts: &nerfpp::nerf::RenderOptions,
) -> anyhow::Result<Vec<nerfpp::bench::StageRow>> {
    if let Err(e) = ctx.set_profiling(true) {
        println!("stages      not timed: {e}");
        return Ok(Vec::new());
    }
    let t = std::time::Instant::now();
    let r = renderer.render(rays, opts);
    let wall = t.elapsed().as_secs_f64();
    let profile = ctx.profile()?.unwrap_or_default();
    ctx.set_profiling(false)?;
    r?;
    println!();
    println!(
        "GPU time per stage (timestamp queries, one render of the timed rays, {:.3} s wall):",
        wall
    );
    let rows = nerfpp::bench::stage_rows(&profile, wall);
    nerfpp::bench::print_stage_rows(&rows);
    println!();
    Ok(rows)
}

/// One row of the knob table.
#[derive(serde::Serialize)]
struct KnobRow {
    knob: String,
    seconds: f64,
    rays_per_s: f64,
    psnr_to_reference: f64,
    /// PSNR to the model's exact render (last level, its own sample counts).
    psnr_to_exact: f64,
    max_abs_error: f64,
    /// MLP evaluations per ray, per cascade level and volume ([fg, bg]).
    mlp_evals_per_ray: Vec<[f64; 2]>,
}

fn knob_table(
    ctx: &nerfpp::gpu::Context,
    model: &Model,
    args: &BenchArgs,
) -> anyhow::Result<Vec<KnobRow>> {
    use nerfpp::model::NumericMode;
    use nerfpp::nerf::{RenderOptions, Renderer};
    let rays = nerfpp::bench::timing_camera(args.knob_width, args.knob_height).rays(1e-4);
    let base_opts = args.tuning.options(false, model);
    let with_samples = |f: f64| {
        let mut m = model.clone();
        m.config.cascade_samples = model
            .config
            .cascade_samples
            .iter()
            .map(|&n| ((n as f64 * f).round() as usize).max(3))
            .collect();
        m
    };
    type Rendered = (Vec<[f64; 3]>, f64, Vec<[f64; 2]>);
    // `r`: a renderer that already holds what `o` needs built (its grids), else a new one.
    let render = |m: &Model, o: &RenderOptions, r: Option<Renderer>| -> anyhow::Result<Rendered> {
        let mut r = match r {
            Some(r) => r,
            None => Renderer::new(ctx, m, o)?,
        };
        // A warm-up render of a few rays first: llvmpipe compiles a pipeline at its first
        // dispatch, which is not what the knob costs.
        r.render(&rays.slice(0, rays.len().min(8)), o)?;
        // The median of three renders (this platform's run-to-run spread is large).
        let mut times = Vec::new();
        let mut out = None;
        for _ in 0..3 {
            let t = std::time::Instant::now();
            out = Some(r.render(&rays, o)?);
            times.push(t.elapsed().as_secs_f64());
        }
        times.sort_by(f64::total_cmp);
        let mut out = out.expect("rendered");
        let per_ray = |n: u64| n as f64 / rays.len().max(1) as f64;
        let evals = out.mlp_evals.iter().map(|e| e.map(per_ray)).collect();
        Ok((out.levels.pop().expect("a level").rgb, times[1], evals))
    };
    let (reference, _, _) = render(&with_samples(4.0), &base_opts, None)?;
    let last_only = RenderOptions {
        all_levels: false,
        ..base_opts.clone()
    };
    let (exact, _, _) = render(model, &last_only, None)?;
    let mut rows = Vec::new();
    let mut add =
        |name: String, m: &Model, o: &RenderOptions, r: Option<Renderer>| -> anyhow::Result<()> {
            let (rgb, secs, evals) = render(m, o, r)?;
            let max = nerfpp::metrics::max_abs_error(&rgb, &reference);
            rows.push(KnobRow {
                knob: name,
                seconds: secs,
                rays_per_s: rays.len() as f64 / secs,
                psnr_to_reference: nerfpp::metrics::psnr(&rgb, &reference, None)?,
                psnr_to_exact: if m.config.cascade_samples == model.config.cascade_samples {
                    nerfpp::metrics::psnr(&rgb, &exact, None)?
                } else {
                    f64::NAN
                },
                max_abs_error: max,
                mlp_evals_per_ray: evals,
            });
            Ok(())
        };
    let s = &model.config.cascade_samples;
    for f in [0.5, 1.0, 2.0] {
        let m = with_samples(f);
        add(
            format!(
                "samples {:?}{}",
                m.config.cascade_samples,
                if f == 1.0 { " (model)" } else { "" }
            ),
            &m,
            &base_opts,
            None,
        )?;
    }
    // What `render`, `eval` and camera paths do: earlier levels only for their weights.
    add(
        "last level only (coarse colour left out)".into(),
        model,
        &RenderOptions {
            all_levels: false,
            ..base_opts.clone()
        },
        None,
    )?;
    // Leaving out the background behind a spent foreground (approximate, bounded by ε).
    for eps in [1e-2f32, 1e-1] {
        add(
            format!("skip bg behind spent fg (eps {eps})"),
            model,
            &RenderOptions {
                all_levels: false,
                skip_spent: eps,
                ..base_opts.clone()
            },
            None,
        )?;
    }
    // Leaving out known-empty space (approximate: σ = 0 in grid cells where the model's σ stays
    // below the threshold at every lattice point, one cell of margin; fg and bg grids).
    for sigma in [0.1f32, 0.5, 2.0] {
        let o = RenderOptions {
            all_levels: false,
            empty_below: sigma,
            ..base_opts.clone()
        };
        let mut r = Renderer::new(ctx, model, &o)?;
        let t = std::time::Instant::now();
        let grid = r.occupancy(o.empty_grid, [sigma; 2])?;
        let built = t.elapsed().as_secs_f64();
        let last = model.config.cascade_samples.len() - 1;
        let (fg, bg) = (
            100.0 * grid.occupied_fraction(last),
            100.0 * grid.bg_occupied_fraction(last),
        );
        add(
            format!(
                "last level, empty space σ < {sigma} (occupied: fg {fg:.0} %, bg {bg:.0} %; grids built in {built:.1} s)"
            ),
            model,
            &o,
            Some(r),
        )?;
    }
    // The coarse level's foreground σ from a density lattice of its own net (approximate:
    // the fine samples move with the interpolated σ).
    {
        let o = RenderOptions {
            all_levels: false,
            coarse_lattice: true,
            ..base_opts.clone()
        };
        let mut r = Renderer::new(ctx, model, &o)?;
        let t = std::time::Instant::now();
        r.density_lattices(o.empty_grid)?;
        let built = t.elapsed().as_secs_f64();
        add(
            format!(
                "last level, coarse σ from a {}³ density lattice (built in {built:.1} s)",
                o.empty_grid
            ),
            model,
            &o,
            Some(r),
        )?;
    }
    // Early ray termination in the last level (approximate, bounded by ε per output).
    for (eps, segment) in [(0.01f32, 16u32), (0.01, 8), (0.02, 8), (0.05, 8)] {
        add(
            format!("last level, early stop ε {eps}, segments of {segment}"),
            model,
            &RenderOptions {
                all_levels: false,
                stop_below: eps,
                segment,
                ..base_opts.clone()
            },
            None,
        )?;
    }
    // Per-ray importance counts in the last level (approximate: rays a volume hardly colours
    // draw fewer importance samples there).
    for k in [16.0f32, 32.0, 64.0] {
        add(
            format!("last level, per-ray importance counts ⌈{k}·share⌉"),
            model,
            &RenderOptions {
                all_levels: false,
                adaptive: k,
                ..base_opts.clone()
            },
            None,
        )?;
    }
    // --fast: the probe on this frame's rays picks the knobs; the row is their render.
    {
        let mut r = Renderer::new(ctx, model, &last_only)?;
        let budget = args
            .tuning
            .min_psnr
            .unwrap_or(nerfpp::nerf::fast::DEFAULT_MIN_PSNR);
        let (o, probe) = nerfpp::nerf::fast::choose(
            &mut r,
            &rays,
            &last_only,
            budget,
            &nerfpp::nerf::fast::candidates(base_opts.empty_grid),
            &|_, _| {},
        )?;
        add(
            format!("--fast (≥ {budget} dB to exact): {}", probe.chosen_flags),
            model,
            &o,
            Some(r),
        )?;
    }
    for tile in [256usize, 1024] {
        add(
            format!("tile {tile} rays"),
            model,
            &RenderOptions {
                tile_rays: tile,
                ..base_opts.clone()
            },
            None,
        )?;
    }
    // Portable MLP tile shapes (same numbers, other speed): the smallest, and the defaults of
    // every device family (MlpTile::default_for), less the one the rows above already ran.
    use nerfpp::nerf::MlpTile;
    let base_tile = MlpTile::resolve(&base_opts, ctx.info())?;
    let smallest = MlpTile {
        spt: 1,
        acc: 1,
        unroll: 1,
    };
    for tile in [smallest, MlpTile::LARGE, MlpTile::CHUNKED, MlpTile::GPU] {
        if tile == base_tile {
            continue;
        }
        let MlpTile { spt, acc, unroll } = tile;
        add(
            format!(
                "MLP tile {spt} samples x {} outputs, unrolled by {unroll}",
                4 * acc
            ),
            model,
            &RenderOptions {
                mlp_spt: spt,
                mlp_acc: acc,
                mlp_unroll: unroll,
                ..base_opts.clone()
            },
            None,
        )?;
    }
    // The background-pdf quirk on its own: same model, numeric mode and sample budget.
    for (name, pdf) in [
        (
            "bg pdf mirrored (official quirk)",
            nerfpp::nerf::BgPdf::Mirrored,
        ),
        ("bg pdf correct", nerfpp::nerf::BgPdf::Correct),
    ] {
        add(
            format!("{name}, {} numerics", base_opts.numeric.name()),
            model,
            &RenderOptions {
                bg_pdf: Some(pdf),
                ..base_opts.clone()
            },
            None,
        )?;
    }
    if nerfpp::nerf::coopmat::choose_shape(ctx.info()).is_some() {
        for (name, mlp) in [
            ("MLP portable fp32", nerfpp::nerf::MlpChoice::Portable),
            (
                "MLP cooperative matrix fp16",
                nerfpp::nerf::MlpChoice::Coopmat,
            ),
        ] {
            add(
                name.into(),
                model,
                &RenderOptions {
                    mlp,
                    ..base_opts.clone()
                },
                None,
            )?;
        }
    }
    for mode in [NumericMode::Official, NumericMode::Robust] {
        let pdf = if mode == NumericMode::Official {
            "mirrored bg pdf"
        } else {
            "correct bg pdf"
        };
        add(
            format!("numeric {} ({pdf})", mode.name()),
            model,
            &RenderOptions {
                numeric: mode,
                ..base_opts.clone()
            },
            None,
        )?;
    }
    println!();
    println!(
        "knob table: {}x{} frame, reference = {} numerics with {:?} samples (4x), fp32",
        args.knob_width,
        args.knob_height,
        base_opts.numeric.name(),
        s.iter().map(|n| n * 4).collect::<Vec<_>>()
    );
    println!(
        "{:<44} {:>9} {:>10} {:>12} {:>13} {:>10} {:>17}",
        "knob", "seconds", "rays/s", "PSNR to ref", "PSNR to exact", "max |Δ|", "MLP evals fg/bg"
    );
    for r in &rows {
        let evals: (f64, f64) = r
            .mlp_evals_per_ray
            .iter()
            .fold((0.0, 0.0), |a, e| (a.0 + e[0], a.1 + e[1]));
        println!(
            "{:<44} {:>9.3} {:>10.0} {:>12.2} {:>13.2} {:>10.5} {:>8.1}/{:<8.1}",
            r.knob,
            r.seconds,
            r.rays_per_s,
            r.psnr_to_reference,
            r.psnr_to_exact,
            r.max_abs_error,
            evals.0,
            evals.1
        );
    }
    Ok(rows)
}
