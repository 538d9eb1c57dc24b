//! `nerfpp render`: one view to a PNG, or a whole camera path to a folder of frames. The job is
//! the library's ([`nerfpp::job::PathRender`], [`nerfpp::job::ViewRender`]); this module
//! fills it from the flags, checks what only the flags can get wrong (`--shard`, `--video`),
//! draws the progress and prints the summary.

use std::path::Path;

use anyhow::Context as _;
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

use super::RenderArgs;
use nerfpp::job::{Event, PathRender, PathSummary, ViewRender};

pub fn run(args: RenderArgs) -> anyhow::Result<()> {
    match (&args.path, &args.intrinsics, &args.pose) {
        (Some(path), _, _) => render_path(&args, path),
        (None, Some(k), Some(p)) => render_view(&args, k, p),
        _ => anyhow::bail!("give --intrinsics and --pose (one view) or --path (a camera path)"),
    }
}

fn render_view(args: &RenderArgs, kp: &Path, pp: &Path) -> anyhow::Result<()> {
    let (w, h) = (
        args.width
            .context("--width is required for a single view")?,
        args.height
            .context("--height is required for a single view")?,
    );
    let mut job = ViewRender::new(&args.model, (kp, pp), (w, h), &args.out);
    job.min_depth = args.min_depth;
    job.pixel_interp = args.pixel_interp;
    job.seconds_per_frame = args.seconds_per_frame;
    job.tuning = args.tuning.settings();
    let ctx = args.device.context()?;
    let done = job.run(&ctx, &super::progress::Stderr)?;
    println!(
        "{w}x{h} in {:.2} s ({:.0} rays/s) on {} -> {}",
        done.seconds,
        done.rays_per_second,
        done.device,
        args.out.display()
    );
    if let Some((rec, z)) = done.check {
        match rec.estimate {
            Some(e) => println!(
                "checked: {}; estimated PSNR to exact {:.2} dB ({} bound {:.2} dB, {} exact rays, {:.1} % of the time){}",
                rec.flags,
                e.psnr,
                nerfpp::nerf::job::confidence_words(z),
                e.psnr_lower,
                e.rays,
                100.0 * rec.check_seconds / (rec.check_seconds + rec.seconds).max(1e-12),
                if rec.fell_back { "; fell back from the probe's choice" } else { "" }
            ),
            None => println!("checked: under the budget with every faster set; rendered exactly"),
        }
    }
    Ok(())
}

fn render_path(args: &RenderArgs, path: &Path) -> anyhow::Result<()> {
    let shard = shard_of(args)?;
    let mut job = PathRender::new(&args.model, path, &args.out);
    job.split = args.split.clone();
    job.path_transform = args.path_transform.clone();
    job.path_scene = args.path_scene.clone();
    job.scale = args.scale;
    job.width = args.width;
    job.height = args.height;
    job.outputs = args.outputs.clone();
    job.force = args.force;
    job.shard = shard;
    job.seconds_per_frame = args.seconds_per_frame;
    job.pixel_interp = args.pixel_interp;
    job.min_depth = args.min_depth;
    job.tuning = args.tuning.settings();
    let ctx = args.device.context()?;
    let bars = Bars::new();
    let done = job.run(&ctx, &bars)?;
    bars.mp.clear().ok();
    let (k, n) = shard;
    println!(
        "rendered {} frames ({} skipped as complete, shard {k}/{n}) in {:.1} s: {:.2} s/frame, {:.0} rays/s on {} ({})",
        done.rendered, done.skipped, done.seconds, done.seconds_per_frame, done.rays_per_second, done.device, done.driver
    );
    println!(
        "outputs {} -> {}; peak device memory {:.1} MiB",
        args.outputs.join(","),
        args.out.display(),
        done.peak_device_bytes as f64 / (1 << 20) as f64
    );
    // Per frame: the knobs kept, the estimated PSNR to exact with its bound, MLP work, seconds.
    if let Some((c, z)) = &done.checked {
        println!(
            "checked: {} frames, {} fell back to a milder set ({} rendered exactly); lowest estimated PSNR to exact {} (lowest {} bound {}); the checks took {:.1} % of the time",
            c.frames,
            c.fell_back,
            c.exact,
            c.min_psnr_estimate.map_or("-".into(), |x| format!("{x:.2} dB")),
            nerfpp::nerf::job::confidence_words(*z),
            c.min_psnr_lower.map_or("-".into(), |x| format!("{x:.2} dB")),
            100.0 * c.check_share
        );
    }
    if let Some(video) = &args.video {
        write_video(args, &done, video)?;
    }
    Ok(())
}

/// `--video`: the whole path's colour frames as H.264, at `--fps`, else the path file's rate,
/// else 24.
fn write_video(args: &RenderArgs, done: &PathSummary, video: &Path) -> anyhow::Result<()> {
    let fps = args.fps.or(done.path_fps).unwrap_or(24.0);
    // The job's frames as its record has them (all finished: this job rendered its own).
    let files = nerfpp::video::job_frames(&args.out)?;
    debug_assert_eq!(files.len(), done.views.len());
    let (frames, w, h) = super::video::encode(&files, video, fps)?;
    println!(
        "video: {frames} frames of {w}x{h} at {fps} fps -> {}",
        video.display()
    );
    Ok(())
}

/// `--shard` (K/N, or `auto` from the scheduler's environment), checked against `--video`
/// and `--fps`.
fn shard_of(args: &RenderArgs) -> anyhow::Result<(usize, usize)> {
    if let Some(v) = &args.video {
        anyhow::ensure!(
            args.outputs.iter().any(|o| o == "rgb"),
            "--video {}: the video is of the colour frames; add rgb to --outputs",
            v.display()
        );
        if let Some(f) = args.fps {
            nerfpp::video::check_fps(f)?;
        }
    }
    let (k, n) = match args.shard.as_deref() {
        None => (0, 1),
        Some("auto") => super::shard::from_env(&|v| std::env::var(v).ok(), args.shard_count)?,
        Some(s) => super::shard::parse(s)?,
    };
    if let Some(video) = &args.video {
        anyhow::ensure!(
            n == 1,
            "--video with --shard {k}/{n}: this shard renders only every {n}-th frame; once every shard has finished, run `nerfpp video {} --out {}`",
            args.out.display(),
            video.display()
        );
    }
    Ok((k, n))
}

/// The job's progress as two bars (frames of the path, rays of the frame), drawn once the job
/// knows its frames, and its events and notes above them.
struct Bars {
    mp: MultiProgress,
    bars: std::sync::OnceLock<(ProgressBar, ProgressBar)>,
}

impl Bars {
    fn new() -> Self {
        Self {
            mp: MultiProgress::new(),
            bars: std::sync::OnceLock::new(),
        }
    }

    fn show(&self, frames: usize) {
        let all = self.mp.add(ProgressBar::new(frames as u64));
        all.set_style(
            ProgressStyle::with_template(
                "path  [{bar:40}] {pos}/{len} frames {elapsed_precise} ETA {eta}",
            )
            .expect("template")
            .progress_chars("=> "),
        );
        let frame = self.mp.add(ProgressBar::new(1));
        frame.set_style(
            ProgressStyle::with_template("frame [{bar:40}] {pos}/{len} rays {per_sec}")
                .expect("template")
                .progress_chars("=> "),
        );
        self.bars.set((all, frame)).ok();
    }
}

impl nerfpp::job::Progress for Bars {
    fn rays(&self, done: usize, total: usize) {
        if let Some((_, frame)) = self.bars.get() {
            frame.set_length(total as u64);
            frame.set_position(done as u64);
        }
    }
    fn frame_written(&self) {
        if let Some((all, _)) = self.bars.get() {
            all.inc(1);
        }
    }
    fn note(&self, line: &str) {
        self.mp.println(line).ok();
    }
    fn event(&self, e: &Event<'_>) {
        match e {
            Event::Frames { todo, .. } => self.show(*todo),
            e => super::progress::say(e),
        }
    }
}
