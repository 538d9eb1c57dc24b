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
        knobs_with_plot(&ctx, &model, &args)?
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

/// `--knobs`: the knob table and its plot (error against time per knob).
fn knobs_with_plot(
    ctx: &nerfpp::gpu::Context,
    model: &Model,
    args: &BenchArgs,
) -> anyhow::Result<Vec<nerfpp::bench::KnobRow>> {
    let rows = knob_table(ctx, model, args)?;
    let points: Vec<nerfpp::plot::Point> = rows
        .iter()
        .map(|r| nerfpp::plot::Point {
            label: r.knob.clone(),
            seconds: r.seconds,
            value: r.psnr_to_reference,
            within_budget: None,
        })
        .collect();
    let title = format!(
        "{}: each speed knob's PSNR to the fp32 exact render against its seconds per {}x{} frame",
        ctx.info().name,
        args.knob_width,
        args.knob_height
    );
    let budget = args
        .tuning
        .min_psnr
        .unwrap_or(nerfpp::nerf::fast::DEFAULT_MIN_PSNR);
    let label = format!("{budget} dB");
    let drawn = nerfpp::plot::scatter_png(
        &args.plot,
        &nerfpp::plot::Scatter {
            title: &title,
            x_label: "seconds per frame",
            y_label: "PSNR to the fp32 exact render (dB)",
            points: &points,
            chosen: None,
            budget_line: Some(nerfpp::plot::Budget {
                value: budget,
                label: &label,
                meaning: "the PSNR to exact that --fast holds every frame to (--min-psnr)",
            }),
            outside_budget: None,
        },
    )?;
    let text = drawn.has_font;
    println!(
        "plot        {}{}",
        args.plot.display(),
        if text {
            ""
        } else {
            " (no TrueType font found: drawn without text; set NERFPP_FONT)"
        }
    );
    Ok(rows)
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

/// Measures and prints the knob table (`--knobs`).
fn knob_table(
    ctx: &nerfpp::gpu::Context,
    model: &Model,
    args: &BenchArgs,
) -> anyhow::Result<Vec<nerfpp::bench::KnobRow>> {
    let base = args.tuning.options(false, model);
    let budget = args
        .tuning
        .min_psnr
        .unwrap_or(nerfpp::nerf::fast::DEFAULT_MIN_PSNR);
    let rows = nerfpp::bench::knob_table(
        ctx,
        model,
        &base,
        (args.knob_width, args.knob_height),
        budget,
    )?;
    println!();
    println!(
        "knob table: {}x{} frame, reference = {} numerics with {:?} samples (4x), fp32",
        args.knob_width,
        args.knob_height,
        base.numeric.name(),
        model
            .config
            .cascade_samples
            .iter()
            .map(|n| n * 4)
            .collect::<Vec<_>>()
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
