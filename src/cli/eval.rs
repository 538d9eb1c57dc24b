//! `nerfpp eval`: the library's evaluation ([`nerfpp::job::Evaluation`]) from the flags, a
//! row per view as it is scored, the means, and where `eval.json` went.

use indicatif::{ProgressBar, ProgressStyle};

use super::EvalArgs;
use nerfpp::job::{Evaluation, Event};

pub fn run(a: EvalArgs) -> anyhow::Result<()> {
    let mut job = Evaluation::new(&a.model, &a.data);
    job.split = a.split.clone();
    job.limit = a.limit;
    job.json = a.json.clone();
    job.images = a.images.clone();
    job.background = a
        .background
        .as_deref()
        .map(|s| super::parse_rgb("--background", s))
        .transpose()?;
    job.min_depth = a.min_depth;
    job.tuning = a.tuning.settings();
    let ctx = a.device.context()?;
    let table = Table {
        bar: std::sync::OnceLock::new(),
    };
    let done = job.run(&ctx, &table)?;
    if let Some(pb) = table.bar.get() {
        pb.finish_and_clear();
    }
    if done.identical_views > 0 {
        println!(
            "{} view(s) equal the ground truth exactly (PSNR +∞): counted at {} dB",
            done.identical_views,
            nerfpp::metrics::PSNR_IDENTICAL_DB
        );
    }
    let m = &done.mean;
    println!(
        "{:<16} {:>8} {:>8} {:>10} {:>10} {:>8}",
        "mean",
        f(m.psnr),
        f(m.ssim),
        f(m.psnr_masked),
        f(m.ssim_masked),
        f(m.seconds)
    );
    println!("-> {}", a.json.display());
    Ok(())
}

fn f(x: Option<f64>) -> String {
    x.map(|v| format!("{v:.4}")).unwrap_or_else(|| "-".into())
}

/// The table's rows as the views are scored, under a header printed with the first, and a
/// bar of the views.
struct Table {
    bar: std::sync::OnceLock<ProgressBar>,
}

impl nerfpp::job::Progress for Table {
    fn event(&self, e: &Event<'_>) {
        let Event::Scored { row, of, .. } = e else {
            return super::progress::say(e);
        };
        let pb = self.bar.get_or_init(|| {
            println!(
                "{:<16} {:>8} {:>8} {:>10} {:>10} {:>8}",
                "view", "PSNR", "SSIM", "PSNR(mask)", "SSIM(mask)", "s"
            );
            let pb = ProgressBar::new(*of as u64);
            pb.set_style(
                ProgressStyle::with_template(
                    "eval [{bar:40}] {pos}/{len} views {elapsed_precise} ETA {eta}",
                )
                .expect("template")
                .progress_chars("=> "),
            );
            pb
        });
        pb.suspend(|| {
            println!(
                "{:<16} {:>8.3} {:>8.4} {:>10} {:>10} {:>8.2}",
                row.view,
                row.psnr,
                row.ssim,
                f(row.psnr_masked),
                f(row.ssim_masked),
                row.seconds
            );
        });
        pb.inc(1);
    }
}
