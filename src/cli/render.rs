//! `nerfpp render`: one view to a PNG, or a whole camera path to a folder of frames — tiled,
//! outputs chosen by `--outputs`, frames written atomically, finished frames skipped on a re-run,
//! `--shard K/N` for array jobs; a summary on stdout and in `render.json`. The job itself (which
//! frames, their files, the render loop and writer) is the library's [`nerfpp::path_job`]; this
//! module parses, checks and prints.

use std::path::Path;
use std::time::Instant;

use anyhow::Context as _;
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

use super::render_plan::plan_job;
use super::RenderArgs;
use nerfpp::model::Model;
use nerfpp::nerf::fast::Knobs;
use nerfpp::path_job::{PathJob, OUTPUTS};
use nerfpp::scene::dataset::View;
use nerfpp::scene::formats::{self, ReadOptions};
use nerfpp::scene::matrix_txt;

/// The most pixels one view may have (2^28: a 16k x 16k image). Larger sizes are a typo or a
/// hostile camera file, and would allocate their rays on the host without bound.
pub const MAX_PIXELS: u64 = nerfpp::scene::dataset::MAX_VIEW_PIXELS;

fn check_size(w: usize, h: usize, what: &str) -> anyhow::Result<()> {
    anyhow::ensure!(
        w > 0 && h > 0,
        "{what}: width and height must be positive (got {w}x{h})"
    );
    anyhow::ensure!(
        (w as u64).saturating_mul(h as u64) <= MAX_PIXELS,
        "{what}: {w}x{h} is more than the {MAX_PIXELS} pixels a view may have"
    );
    Ok(())
}

/// The cameras of `--path`, and the frame rate the path file states (nerfstudio's `fps`).
fn load_path(
    args: &RenderArgs,
    path: &Path,
    split: &str,
) -> anyhow::Result<(Vec<View>, Option<f64>)> {
    // A split folder itself (intrinsics/ + pose/, e.g. a dataset's camera_path/).
    if path.join("pose").is_dir() && path.join("intrinsics").is_dir() {
        return Ok((formats::nerfpp::read_split(path, None, 1)?, None));
    }
    if path.is_dir() {
        let ds = formats::read(path, formats::Format::Auto, &ReadOptions::default())?;
        let views = ds.splits.get(split).cloned().with_context(|| {
            format!(
                "{}: no split `{split}` (has: {})",
                path.display(),
                ds.splits.keys().cloned().collect::<Vec<_>>().join(", ")
            )
        })?;
        return Ok((views, None));
    }
    let dp = args
        .path_transform
        .as_deref()
        .map(nerfpp::scene::nerfstudio::DataparserTransform::read)
        .transpose()?;
    let scene = args
        .path_scene
        .as_deref()
        .map(nerfpp::scene::nerfstudio::scene_similarity)
        .transpose()?;
    Ok(nerfpp::scene::camera_file::read_camera_file(
        path,
        dp.as_ref(),
        scene.as_ref(),
    )?)
}

pub fn run(args: RenderArgs) -> anyhow::Result<()> {
    let loaded = Model::load_hashed(&args.model)?;
    let model = args.tuning.with_samples(loaded.model)?;
    match (&args.path, &args.intrinsics, &args.pose) {
        (Some(_), _, _) => render_path(args, model, loaded.sha256),
        (None, Some(k), Some(p)) => render_view(&args, &model, k, p),
        _ => anyhow::bail!("give --intrinsics and --pose (one view) or --path (a camera path)"),
    }
}

fn render_view(args: &RenderArgs, model: &Model, kp: &Path, pp: &Path) -> anyhow::Result<()> {
    let (w, h) = (
        args.width
            .context("--width is required for a single view")?,
        args.height
            .context("--height is required for a single view")?,
    );
    check_size(w, h, "--width/--height")?;
    let k = matrix_txt::load(kp)?;
    matrix_txt::check_intrinsics(&k, kp)?;
    let c2w = matrix_txt::load(pp)?;
    matrix_txt::check_pose(&c2w, pp)?;
    let cam = nerfpp::rays::Camera {
        width: w,
        height: h,
        intrinsics: k,
        c2w,
    };
    cam.check()
        .map_err(|why| anyhow::anyhow!("{}: {why}", kp.display()))?;
    let rays = cam.rays(args.min_depth);
    nerfpp::nerf::check_rays(&rays).with_context(|| format!("camera {}", pp.display()))?;
    let ctx = args.device.context()?;
    let mut opts = args.tuning.options(false, model);
    opts.all_levels = false; // the image is the last level's
    let mut r = super::renderer(&ctx, model, &opts)?;
    // --fast: the view checks itself like a path's frame (nerf::job).
    let plan = plan_job(args, &mut r, std::slice::from_ref(&cam), &opts)?;
    let t = Instant::now();
    let (out, record) = match &plan {
        Some((plan, _)) if !plan.is_exact() => {
            let frame = nerfpp::nerf::job::Frame {
                camera: &cam,
                min_depth: args.min_depth,
                index: 0,
                name: "view",
            };
            let (out, rec) =
                nerfpp::nerf::job::render_frame(&mut r, &frame, &opts, plan, &|_, _| {})?;
            (out, Some(rec))
        }
        _ => (r.render(&rays, &opts)?, None),
    };
    let secs = t.elapsed().as_secs_f64();
    let fine = out.levels.last().context("the render returned no level")?;
    nerfpp::image_io::write_png(&args.out, w, h, &fine.rgb)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    println!(
        "{w}x{h} in {secs:.2} s ({:.0} rays/s) on {} -> {}",
        rays.len() as f64 / secs,
        ctx.info().name,
        args.out.display()
    );
    if let Some(rec) = record {
        match rec.estimate {
            Some(e) => println!(
                "checked: {}; estimated PSNR to exact {:.2} dB ({} bound {:.2} dB, {} exact rays, {:.1} % of the time){}",
                rec.flags,
                nerfpp::nerf::job::confidence_words(
                    plan.as_ref().map_or(nerfpp::nerf::check::BOUND_Z, |(p, _)| p.z)
                ),
                e.psnr,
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

fn render_path(args: RenderArgs, model: Model, model_sha256: String) -> anyhow::Result<()> {
    let src = args.path.clone().expect("path mode");
    check_outputs(&args, &model)?;
    let (mut views, path_fps) = load_path(&args, &src, &args.split)?;
    let fps = args.fps.or(path_fps).unwrap_or(24.0);
    anyhow::ensure!(
        !views.is_empty(),
        "{}: the path has no cameras",
        src.display()
    );
    for v in &mut views {
        let (w, h) = frame_size(&args, v)?;
        *v = v.resized(w, h);
        // Every camera of the path, whatever file it came from, at the size rendered.
        v.camera()
            .check()
            .map_err(|why| anyhow::anyhow!("{}: frame `{}`: {why}", src.display(), v.name))?;
    }
    let (k, n) = shard_of(&args)?;
    for v in &views {
        // A name read from a path file never becomes a path unchecked.
        nerfpp::scene::names::check(&v.name, &src)?;
    }
    let record = begin_record(&args, &model, model_sha256, &views, (k, n))?;
    let job = PathJob {
        views: &views,
        out: &args.out,
        outputs: &args.outputs,
        shard: (k, n),
        force: args.force,
        min_depth: args.min_depth,
        record: Some(&record),
    };
    let mine = job.mine().len();
    let todo = job.todo();
    let skipped = mine - todo.len();
    job.remove_temp_files();
    let ctx = args.device.context()?;
    let mut opts = args.tuning.options(false, &model);
    opts.all_levels = false; // every output is the last level's
    opts.background = args
        .outputs
        .iter()
        .any(|o| matches!(o.as_str(), "rgb" | "bg" | "bg_lambda"));
    let mut renderer = super::renderer(&ctx, &model, &opts)?;
    let cams: Vec<nerfpp::rays::Camera> = todo.iter().map(|v| v.camera()).collect();
    // --fast / --seconds-per-frame: a probe spanning this shard's frames picks the knob sets;
    // every frame then checks itself against exact rays (nerf::job).
    let base = opts.clone();
    let (opts, plan, probe) = job_plan(&args, &mut renderer, &cams, opts)?;
    ctx.reset_peak();
    let bars = Bars::new(todo.len());
    let report = job
        .render(
            &mut renderer,
            &todo,
            &opts,
            plan.as_ref().map(|p| (p, &base)),
            &bars,
        )
        .with_context(|| src.display().to_string())?;
    bars.mp.clear().ok();
    let secs = report.seconds;
    let spf = if todo.is_empty() {
        0.0
    } else {
        secs / todo.len() as f64
    };
    let rps = if secs > 0.0 {
        report.rays as f64 / secs
    } else {
        0.0
    };
    let info = ctx.info();
    println!("rendered {} frames ({} skipped as complete, shard {k}/{n}) in {secs:.1} s: {spf:.2} s/frame, {rps:.0} rays/s on {} ({})", todo.len(), skipped, info.name, info.driver);
    println!(
        "outputs {} -> {}; peak device memory {:.1} MiB",
        args.outputs.join(","),
        args.out.display(),
        ctx.peak_bytes() as f64 / (1 << 20) as f64
    );
    // Per frame: the knobs kept, the estimated PSNR to exact with its bound, MLP work, seconds.
    let check = plan
        .as_ref()
        .map(|p| nerfpp::nerf::job::summarise(&report.records, p.min_psnr, p.z));
    if let Some(c) = &check {
        println!(
            "checked: {} frames, {} fell back to a milder set ({} rendered exactly); lowest estimated PSNR to exact {} (lowest {} bound {}); the checks took {:.1} % of the time",
            c.frames,
            c.fell_back,
            c.exact,
            c.min_psnr_estimate.map_or("-".into(), |x| format!("{x:.2} dB")),
            nerfpp::nerf::job::confidence_words(plan.as_ref().map_or(nerfpp::nerf::check::BOUND_Z, |p| p.z)),
            c.min_psnr_lower.map_or("-".into(), |x| format!("{x:.2} dB")),
            100.0 * c.check_share
        );
    }
    let summary = serde_json::json!({
        "frames_rendered": todo.len(), "frames_skipped": skipped, "shard": [k, n], "seconds": secs, "seconds_per_frame": spf,
        "rays_per_second": rps, "device": info.name, "driver": info.driver, "outputs": args.outputs, "numeric": opts.numeric.name(),
        "samples": model.config.cascade_samples, "background_pass": opts.background_pass(&model.config), "tile_rays": opts.tile_rays, "peak_device_bytes": ctx.peak_bytes(),
        "mlp_evals_per_ray": report.mlp_evals_per_ray, "knobs": plan.as_ref().map_or(Knobs::of(&opts), |p| p.first()), "fast": probe,
        "checked": check, "frames": report.records,
    });
    let name = if n > 1 {
        format!("render.{k}of{n}.json")
    } else {
        "render.json".into()
    };
    nerfpp::io::write_atomic(
        &args.out.join(name),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    if let Some(video) = &args.video {
        write_video(&args, &views, video, fps)?;
    }
    Ok(())
}

/// What the frames come from, frame by frame, and one process per output folder (shards of one
/// job side by side, each shard once), held until the job ends: a re-run with another model or
/// other settings never keeps frames of the old one while render.json describes the new.
fn begin_record(
    args: &RenderArgs,
    model: &Model,
    model_sha256: String,
    views: &[View],
    shard: (usize, usize),
) -> anyhow::Result<nerfpp::frames_record::FramesRecord> {
    let key = super::frames_key::key(args, model, model_sha256, views);
    let names: Vec<String> = views.iter().map(|v| v.name.clone()).collect();
    Ok(nerfpp::frames_record::FramesRecord::begin(
        &args.out,
        key,
        &names,
        shard,
        args.force,
        &|name| {
            nerfpp::path_job::frame_files(&args.out, name, &args.outputs)
                .into_iter()
                .map(|(_, p)| p)
                .collect()
        },
    )?)
}

/// The options the job starts with, its checked plan (None: every frame exactly) and the
/// probe that made it: `--fast` / `--seconds-per-frame` probe knob sets on rays spanning the
/// shard's frames; where no set pays, the job renders exactly and says so.
fn job_plan(
    args: &RenderArgs,
    renderer: &mut nerfpp::nerf::Renderer,
    cams: &[nerfpp::rays::Camera],
    opts: nerfpp::nerf::RenderOptions,
) -> anyhow::Result<(
    nerfpp::nerf::RenderOptions,
    Option<nerfpp::nerf::job::Plan>,
    Option<nerfpp::nerf::fast::Probe>,
)> {
    Ok(match plan_job(args, renderer, cams, &opts)? {
        None => (opts, None, None),
        Some((plan, probe)) if plan.is_exact() => {
            if args.seconds_per_frame.is_some() {
                eprintln!("--seconds-per-frame: the exact render fits; rendering the job exactly");
            } else {
                eprintln!("--fast: no knob set pays on this job; rendering it exactly");
            }
            (Knobs::exact().apply(&opts), None, probe)
        }
        Some((plan, probe)) => (plan.first().apply(&opts), Some(plan), probe),
    })
}

/// `--video`: the whole path's colour frames as H.264.
fn write_video(args: &RenderArgs, views: &[View], video: &Path, fps: f64) -> anyhow::Result<()> {
    // The job's frames as its record has them (all finished: this job rendered its own).
    let files = nerfpp::video::job_frames(&args.out)?;
    debug_assert_eq!(files.len(), views.len());
    let (frames, w, h) = super::video::encode(&files, video, fps)?;
    println!(
        "video: {frames} frames of {w}x{h} at {fps} fps -> {}",
        video.display()
    );
    Ok(())
}

/// `--outputs`: known names, and no background output of a bounded model.
fn check_outputs(args: &RenderArgs, model: &Model) -> anyhow::Result<()> {
    for o in &args.outputs {
        anyhow::ensure!(
            OUTPUTS.contains(&o.as_str()),
            "--outputs: unknown output `{o}` (choose from {})",
            OUTPUTS.join(", ")
        );
        anyhow::ensure!(
            o != "bg" || model.config.background.is_nerf(),
            "--outputs bg: {} is a bounded scene (background `none`): it has no background volume to render (fg, rgb, depth, bg_lambda and weights_sum are there)",
            args.model.display()
        );
    }
    Ok(())
}

/// A path camera's frame size after `--scale`, `--width` and `--height`.
fn frame_size(args: &RenderArgs, v: &View) -> anyhow::Result<(usize, usize)> {
    let (mut w, mut h) = (v.width, v.height);
    if let Some(s) = args.scale {
        anyhow::ensure!(s > 0.0, "--scale must be positive");
        (w, h) = (
            ((w as f64) * s).round().max(1.0) as usize,
            ((h as f64) * s).round().max(1.0) as usize,
        );
    }
    (w, h) = (args.width.unwrap_or(w), args.height.unwrap_or(h));
    check_size(
        w,
        h,
        &format!("camera `{}` (after --scale/--width/--height)", v.name),
    )?;
    Ok((w, h))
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

/// The job's progress as two bars (frames of the path, rays of the frame) and notes above
/// them.
struct Bars {
    mp: MultiProgress,
    all: ProgressBar,
    frame: ProgressBar,
}

impl Bars {
    fn new(frames: usize) -> Self {
        let mp = MultiProgress::new();
        let all = mp.add(ProgressBar::new(frames as u64));
        all.set_style(
            ProgressStyle::with_template(
                "path  [{bar:40}] {pos}/{len} frames {elapsed_precise} ETA {eta}",
            )
            .expect("template")
            .progress_chars("=> "),
        );
        let frame = mp.add(ProgressBar::new(1));
        frame.set_style(
            ProgressStyle::with_template("frame [{bar:40}] {pos}/{len} rays {per_sec}")
                .expect("template")
                .progress_chars("=> "),
        );
        Self { mp, all, frame }
    }
}

impl nerfpp::path_job::Progress for Bars {
    fn rays(&self, done: usize, total: usize) {
        self.frame.set_length(total as u64);
        self.frame.set_position(done as u64);
    }
    fn frame_written(&self) {
        self.all.inc(1);
    }
    fn note(&self, line: &str) {
        self.mp.println(line).ok();
    }
}
