//! `render --fast` / `--seconds-per-frame`: the probe over the job and the plan every frame
//! follows (`nerf::job`); its quality-against-time plot is `tuning::write_probe_plot`.

use anyhow::Context as _;

use super::RenderArgs;

/// With `--fast` or `--seconds-per-frame`: probes knob sets on rays spanning the job's frames
/// (sized to about a tenth of the exact job) and returns the plan every frame follows — the
/// first set (interpolated, `--pixel-interp`), the milder fallbacks, the exact render — with
/// the probe's figures. With `--pixel-interp` alone: the job's knobs interpolated, every frame
/// checked and none falling back (no probe). None: exact.
pub fn plan_job(
    args: &RenderArgs,
    renderer: &mut nerfpp::nerf::Renderer,
    cams: &[nerfpp::rays::Camera],
    opts: &nerfpp::nerf::RenderOptions,
) -> anyhow::Result<Option<(nerfpp::nerf::job::Plan, Option<nerfpp::nerf::fast::Probe>)>> {
    use nerfpp::nerf::{check, fast, job};
    let time = args.seconds_per_frame;
    if cams.is_empty() {
        return Ok(None);
    }
    if !(args.tuning.fast() || time.is_some()) {
        return Ok(match args.pixel_interp {
            Some(tol) if tol > 0.0 => Some((
                job::Plan {
                    // The job's own knobs, unmeasured (no probe): no speed-up of their own.
                    // Interpolation's share is the rays each frame leaves untraced, which
                    // `job::check` sizes the check by.
                    chain: vec![job::Rung::new(fast::Knobs::of(opts).interpolated(tol), 1.0)],
                    min_psnr: 0.0,
                    z: check::BOUND_Z,
                    check_rays: None,
                },
                None,
            )),
            _ => None,
        });
    }
    let p = args
        .tuning
        .probe(renderer, cams, args.min_depth, opts, None)?;
    let budget = p.min_psnr;
    let job_rays: usize = cams.iter().map(|c| c.width * c.height).sum();
    let frame_rays = job_rays / cams.len();
    let (first, chain) = match time {
        None => (p.chosen, None),
        Some(s) => {
            let (k, t) = fast::for_time(&p, frame_rays, check::check_rays_for(frame_rays, 2.0), s);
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
            (
                k,
                args.tuning
                    .min_psnr
                    .is_none()
                    .then(|| vec![job::Rung::probed(k, &p)]),
            )
        }
    };
    if args.path.is_some() {
        // Plots live in a folder of their own: a frame is never named like one, and `video`
        // never takes one for a frame.
        let plots = args.out.join("plots");
        nerfpp::io::owned::create_dir(&plots)
            .with_context(|| format!("cannot create {}", plots.display()))?;
        let device = renderer.context().info().name.clone();
        let subject = super::tuning::plot_subject(
            Some(&args.model),
            &device,
            (cams[0].width, cams[0].height),
        );
        super::tuning::write_probe_plot(
            &plots.join("fast.png"),
            &p,
            (frame_rays, &subject),
            first,
            super::tuning::PlotAgainst::Exact,
        )?;
    }
    let interp = args
        .pixel_interp
        .unwrap_or(nerfpp::nerf::pixel_interp::DEFAULT_TOL);
    let chain = chain.unwrap_or_else(|| job::chain(first, &p, 1, interp));
    Ok(Some((
        job::Plan {
            chain,
            min_psnr: if time.is_some() && args.tuning.min_psnr.is_none() {
                0.0
            } else {
                budget
            },
            z: check::BOUND_Z,
            check_rays: None,
        },
        Some(p),
    )))
}
