//! `render --fast` / `--seconds-per-frame`: the probe over the job and the plan every frame
//! follows (`nerf::job`), and the probe's quality-against-time plot.

use std::path::Path;

use super::RenderArgs;
use nerfpp::nerf::fast::Knobs;

/// With `--fast` or `--seconds-per-frame`: probes knob sets on rays spanning the job's frames
/// (sized to about a tenth of the exact job) and returns the plan every frame follows — the
/// first set, the milder fallbacks, the exact render — with the probe's figures. None: exact.
pub fn plan_job(
    args: &RenderArgs,
    renderer: &mut nerfpp::nerf::Renderer,
    cams: &[nerfpp::rays::Camera],
    opts: &nerfpp::nerf::RenderOptions,
) -> anyhow::Result<Option<(nerfpp::nerf::job::Plan, nerfpp::nerf::fast::Probe)>> {
    use nerfpp::nerf::{fast, job};
    let time = args.seconds_per_frame;
    if cams.is_empty() || !(args.tuning.fast() || time.is_some()) {
        return Ok(None);
    }
    let p = args.tuning.probe(renderer, cams, args.min_depth, opts)?;
    let budget = p.min_psnr;
    let job_rays: usize = cams.iter().map(|c| c.width * c.height).sum();
    let frame_rays = job_rays / cams.len();
    let (first, chain) = match time {
        None => (p.chosen, None),
        Some(s) => {
            let (k, t) = fast::for_time(&p, frame_rays, job::check_rays_for(frame_rays, 2.0), s);
            eprintln!(
                "--seconds-per-frame {s}: {} (predicted {t:.3} s per frame{})",
                k.flags(),
                if t > s {
                    "; no knob set fits, this is the fastest"
                } else {
                    ""
                }
            );
            // A time budget alone keeps its set on every frame (the frames' PSNR reported);
            // with --min-psnr, frames under it still fall back.
            (k, args.tuning.min_psnr.is_none().then(|| vec![k]))
        }
    };
    if args.path.is_some() {
        write_probe_plot(&args.out.join("fast.png"), &p, frame_rays, first)?;
    }
    let speedup = p
        .rows
        .iter()
        .find(|r| r.knobs == first)
        .map_or(1.0, |r| r.speedup);
    let chain = chain.unwrap_or_else(|| job::chain(first, &p, 1));
    Ok(Some((
        job::Plan {
            chain,
            min_psnr: if time.is_some() && args.tuning.min_psnr.is_none() {
                0.0
            } else {
                budget
            },
            z: job::Z_95,
            check_rays: None,
            speedup,
        },
        p,
    )))
}

/// The probe's quality-against-time plot: PSNR to the exact render against the seconds a frame
/// of `frame_rays` rays takes at each set's probe rate (the exact render at the top, the Pareto
/// front drawn, the job's first set in red).
pub fn write_probe_plot(
    path: &Path,
    p: &nerfpp::nerf::fast::Probe,
    frame_rays: usize,
    first: Knobs,
) -> anyhow::Result<()> {
    let rate = p.exact_rays_per_s.max(1e-9);
    let mut points = vec![nerfpp::plot::Point {
        label: "exact".into(),
        seconds: frame_rays as f64 / rate,
        value: f64::INFINITY,
    }];
    points.extend(p.rows.iter().map(|r| {
        nerfpp::plot::Point {
            label: r
                .flags
                .replace("--", "")
                .replace("empty-below", "empty")
                .replace("adaptive-samples", "adaptive"),
            seconds: frame_rays as f64 / (rate * r.speedup.max(1e-9)),
            value: r.psnr_to_exact,
        }
    }));
    let chosen = if first == Knobs::exact() {
        Some(0)
    } else {
        p.rows.iter().position(|r| r.knobs == first).map(|i| i + 1)
    };
    let title = format!(
        "probe: PSNR to exact vs seconds per frame (budget {} dB)",
        p.min_psnr
    );
    let text = nerfpp::plot::scatter_png(
        path,
        &title,
        "PSNR to the exact render (dB)",
        &points,
        chosen,
    )?;
    eprintln!(
        "quality against time: {}{}",
        path.display(),
        if text {
            ""
        } else {
            " (no TrueType font found: drawn without text; set NERFPP_FONT)"
        }
    );
    Ok(())
}
