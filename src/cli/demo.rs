//! `nerfpp demo`: the README's main job, the library's [`nerfpp::job::Demo`]: the built-in
//! scene's camera path rendered with the bundled model exactly and with `--fast`, both scored
//! against the exact ray-traced truth; this module draws the progress and prints the two side
//! by side.

use indicatif::{ProgressBar, ProgressStyle};

use super::DemoArgs;
use nerfpp::job::demo::Pass;
use nerfpp::job::{Demo, Event};

pub fn run(a: DemoArgs) -> anyhow::Result<()> {
    let job = Demo {
        out: a.out.clone(),
        frames: a.frames,
        model: a.model.clone(),
        numeric: a.numeric.map(Into::into),
    };
    let ctx = a.device.context()?;
    let bars = PassBars {
        bar: std::sync::Mutex::new(None),
    };
    let d = job.run(&ctx, &bars)?;
    let (w, h) = d.size;
    println!(
        "nerfpp demo: built-in scene, camera path of {} frames, {w}x{h}",
        d.frames
    );
    println!("model       {}, {} numerics", d.origin, d.numeric.name());
    println!("device      {} ({})", d.device, d.driver);
    println!(
        "frames      {} (exact), {} (--fast)",
        d.exact_dir.display(),
        d.fast_dir.display()
    );
    println!("truth       {} (exact ray tracing)", d.truth_dir.display());
    print_passes(&d.exact, &d.fast);
    println!(
        "--fast      {:.2}x the exact render's speed, {:+.3} dB against the ground truth ({:.1} s in all, probe {:.1} s)",
        d.exact.seconds_per_frame / d.fast.seconds_per_frame,
        d.fast.mean_psnr - d.exact.mean_psnr,
        d.seconds,
        d.probe.probe_seconds
    );
    let c = &d.checked;
    println!(
        "checked     {} frames, {} fell back to a milder set ({} rendered exactly); lowest estimated PSNR to exact {}; the checks took {:.1} % of the time",
        c.frames,
        c.fell_back,
        c.exact,
        c.min_psnr_estimate
            .map_or_else(|| "-".into(), |v| format!("{v:.2} dB")),
        100.0 * c.check_share
    );
    println!(
        "pictures    {} (frames side by side{}), {} (quality against time)",
        d.sheet.display(),
        super::progress::no_font(d.sheet_has_font),
        d.plot.display()
    );
    println!("summary     {}", d.json.display());
    Ok(())
}

/// The two passes side by side: seconds per frame, rays per second, MLP work, PSNR, SSIM.
fn print_passes(exact: &Pass, fast: &Pass) {
    println!(
        "{:<12} {:>11} {:>10} {:>12} {:>10} {:>8}  knobs",
        "", "s/frame", "rays/s", "MLP evals", "PSNR", "SSIM"
    );
    for (name, p) in [("exact", exact), ("--fast", fast)] {
        println!(
            "{name:<12} {:>11.3} {:>10.0} {:>12.1} {:>10.2} {:>8.3}  {}",
            p.seconds_per_frame,
            p.rays_per_second,
            p.mlp_evals_per_ray,
            p.mean_psnr,
            p.mean_ssim,
            p.knobs
        );
    }
}

/// A bar per pass over the path's frames; the job's other events on stderr.
struct PassBars {
    bar: std::sync::Mutex<Option<ProgressBar>>,
}

impl nerfpp::job::Progress for PassBars {
    fn event(&self, e: &Event<'_>) {
        let Event::PassFrame { pass, done, of } = e else {
            return super::progress::say(e);
        };
        let mut bar = self.bar.lock().expect("the bar's lock");
        let pb = bar.get_or_insert_with(|| {
            let pb = ProgressBar::new(*of as u64);
            pb.set_style(
                ProgressStyle::with_template(&format!(
                    "{pass:<5} [{{bar:40}}] {{pos}}/{{len}} frames {{elapsed_precise}} ETA {{eta}}"
                ))
                .expect("template")
                .progress_chars("=> "),
            );
            pb
        });
        pb.set_position(*done as u64);
        if done >= of {
            pb.finish_and_clear();
            *bar = None;
        }
    }
}
