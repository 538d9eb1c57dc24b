//! `nerfpp bench`: the library's render benchmark ([`nerfpp::job::bench::Bench`]) from the
//! flags, printed with the device and the weights' origin stated, and its JSON; `--suite` and
//! `--compare` are [`super::bench_suite`].

use anyhow::Context as _;

use super::BenchArgs;
use nerfpp::job::bench::{Bench, BenchReport};
use nerfpp::job::Event;

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    if !args.compare.is_empty() {
        return super::bench_suite::compare(&args);
    }
    if args.suite {
        return super::bench_suite::suite(&args);
    }
    let job = Bench {
        model: args.model.clone(),
        preset: args.preset.clone(),
        rays: args.rays,
        repeats: args.repeats,
        frame: (args.width, args.height),
        knobs: args.knobs.then_some((args.knob_width, args.knob_height)),
        plot: args.plot.clone(),
        tuning: args.tuning.settings(),
    };
    let ctx = args.device.context()?;
    let printed = Printed {
        plot: std::sync::Mutex::new(None),
    };
    let b = job.run(&ctx, &printed)?;
    print_report(&b, args.peak_tflops);
    if !b.knobs.is_empty() {
        print_knobs(&b, &job);
    }
    if let Some(line) = printed.plot.into_inner().expect("the plot line's lock") {
        println!("{line}");
    }
    if let Some(path) = &args.json {
        let (w, h, frame_s) = b.frame;
        let info = &b.device;
        let v = serde_json::json!({
            "knobs": b.knobs,
            "stages": b.stages.as_ref().map_or(&[][..], |(rows, _)| &rows[..]),
            "device": info.name, "driver": info.driver, "weights": b.origin, "config": b.config,
            "mlp_path": b.mlp.path, "mlp_coopmat_shape": b.mlp.coopmat_shape, "mlp_samples_per_invocation": b.mlp.samples_per_invocation,
            "mlp_outputs_per_tile": b.mlp.outputs_per_tile, "mlp_unroll": b.mlp.unroll, "throughput": b.throughput, "throughput_last_level": b.last_level,
            "alu_ceiling": b.ceiling, "frame": {"width": w, "height": h, "seconds_extrapolated": frame_s},
            "peak_device_bytes": b.peak_device_bytes, "peak_tflops_given": args.peak_tflops,
        });
        nerfpp::io::write_atomic(path, serde_json::to_string_pretty(&v)?.as_bytes())
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

/// The benchmark's events: the knob plot's line kept for stdout under the table, the rest on
/// stderr.
struct Printed {
    plot: std::sync::Mutex<Option<String>>,
}

impl nerfpp::job::Progress for Printed {
    fn event(&self, e: &Event<'_>) {
        match e {
            Event::Plot { path, has_font } => {
                *self.plot.lock().expect("the plot line's lock") = Some(format!(
                    "plot        {}{}",
                    path.display(),
                    super::progress::no_font(*has_font)
                ))
            }
            e => super::progress::say(e),
        }
    }
}

fn print_report(b: &BenchReport, peak_tflops: Option<f64>) {
    let (t, t_last) = (&b.throughput, &b.last_level);
    let info = &b.device;
    println!("device      {} ({}, {})", info.name, info.kind, info.driver);
    println!("weights     {}", b.origin);
    println!(
        "config      {}x{}, samples {:?}, {} MLP evaluations per ray",
        b.config.netdepth, b.config.netwidth, b.config.cascade_samples, t.mlp_evals_per_ray
    );
    println!("MLP path    {}", b.mlp.path);
    println!(
        "timed       {} rays, median of {} after a warm-up: {:.3} s",
        t.rays, b.repeats, t.seconds
    );
    println!(
        "throughput  {:.0} rays/s, {:.1} GFLOP/s in the MLPs{}",
        t.rays_per_s,
        t.mlp_gflops,
        match peak_tflops {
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
        if b.coarse_lattice {
            "their foreground σ from the density lattice, the throughput line without it"
        } else {
            "same last-level result"
        }
    );
    println!(
        "ceiling     {:.1} GFLOP/s fp32 multiply-add in registers (alu_peak, unroll {}): the MLPs reach {:.0}% of it",
        b.ceiling.gflops,
        b.ceiling.unroll,
        100.0 * t.mlp_gflops / b.ceiling.gflops
    );
    let (w, h, frame_s) = b.frame;
    println!("frame       {w}x{h}: {frame_s:.1} s (extrapolated from the timed rays)");
    println!(
        "peak device memory {:.1} MiB",
        b.peak_device_bytes as f64 / (1 << 20) as f64
    );
    match &b.stages {
        Err(why) => println!("stages      not timed: {why}"),
        Ok((rows, wall)) => {
            println!();
            println!(
                "GPU time per stage (timestamp queries, one render of the timed rays, {wall:.3} s wall):"
            );
            nerfpp::bench::print_stage_rows(rows);
            println!();
        }
    }
}

/// The knob table (`--knobs`).
fn print_knobs(b: &BenchReport, job: &Bench) {
    let (w, h) = job.knobs.unwrap_or_default();
    let numeric = b.numeric;
    println!();
    println!(
        "knob table: {w}x{h} frame, reference = {} numerics with {:?} samples (4x), fp32",
        numeric.name(),
        b.config
            .cascade_samples
            .iter()
            .map(|n| n * 4)
            .collect::<Vec<_>>()
    );
    println!(
        "{:<44} {:>9} {:>10} {:>12} {:>13} {:>10} {:>17}",
        "knob", "seconds", "rays/s", "PSNR to ref", "PSNR to exact", "max |Δ|", "MLP evals fg/bg"
    );
    for r in &b.knobs {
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
}
