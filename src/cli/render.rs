//! `nerfpp render`: one view to a PNG, or a whole camera path to a folder of frames — tiled,
//! outputs chosen by `--outputs`, frames written atomically, finished frames skipped on a re-run,
//! `--shard K/N` for array jobs; a summary on stdout and in `render.json`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context as _;
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

use super::frames_key::FramesKey;
use super::render_plan::plan_job;
use super::RenderArgs;
use nerfpp::model::Model;
use nerfpp::nerf::fast::Knobs;
use nerfpp::output::LevelOutput;
use nerfpp::scene::dataset::View;
use nerfpp::scene::formats::{self, ReadOptions};
use nerfpp::scene::matrix_txt;

pub const OUTPUTS: [&str; 6] = ["rgb", "depth", "fg", "bg", "bg_lambda", "weights_sum"];

/// The files one frame's outputs go to.
pub fn frame_files(dir: &Path, name: &str, outputs: &[String]) -> Vec<(String, PathBuf)> {
    outputs
        .iter()
        .map(|o| {
            let file = match o.as_str() {
                "rgb" => format!("{name}.png"),
                "fg" | "bg" => format!("{name}_{o}.png"),
                _ => format!("{name}_{o}.exr"),
            };
            (o.clone(), dir.join(file))
        })
        .collect()
}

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
    let model = args.tuning.with_samples(Model::load(&args.model)?)?;
    match (&args.path, &args.intrinsics, &args.pose) {
        (Some(_), _, _) => render_path(args, model),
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
        Some((plan, _)) if plan.chain != [Knobs::exact()] => {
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
                "checked: {}; estimated PSNR to exact {:.2} dB (95 % bound {:.2} dB, {} exact rays, {:.1} % of the time){}",
                rec.flags,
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

fn render_path(args: RenderArgs, model: Model) -> anyhow::Result<()> {
    let src = args.path.clone().expect("path mode");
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
    let (mut views, path_fps) = load_path(&args, &src, &args.split)?;
    let fps = args.fps.or(path_fps).unwrap_or(24.0);
    anyhow::ensure!(
        !views.is_empty(),
        "{}: the path has no cameras",
        src.display()
    );
    for v in &mut views {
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
        *v = v.resized(w, h);
    }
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
    for v in &views {
        // A name read from a path file never becomes a path unchecked.
        nerfpp::scene::names::check(&v.name, &src)?;
    }
    // One process per output folder (shards of one job side by side, each shard once),
    // held until the job ends.
    let _lock = nerfpp::lock::FolderLock::shard(&args.out, k, n, "render")?;
    // What the frames come from: a re-run with another model or other settings never keeps
    // frames of the old one while render.json describes the new.
    let key = FramesKey::new(&args, &model, &views)?;
    let force = key.check(&args.out, &views, args.force)?;
    key.write(&args.out)?;
    let mine: Vec<&View> = views
        .iter()
        .enumerate()
        .filter(|(i, _)| i % n == k)
        .map(|(_, v)| v)
        .collect();
    let todo: Vec<&View> = mine
        .iter()
        .copied()
        .filter(|v| {
            force
                || !frame_files(&args.out, &v.name, &args.outputs)
                    .iter()
                    .all(|(_, p)| p.is_file())
        })
        .collect();
    let skipped = mine.len() - todo.len();
    // Temporary files a killed run left for this shard's frames (no other shard writes them).
    for v in &mine {
        for (_, p) in frame_files(&args.out, &v.name, &args.outputs) {
            nerfpp::io::remove_temp_files_of(&p);
        }
    }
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
    let (opts, plan, probe) = match plan_job(&args, &mut renderer, &cams, &opts)? {
        None => (opts, None, None),
        Some((plan, probe)) if plan.chain == [Knobs::exact()] => {
            if args.seconds_per_frame.is_some() {
                eprintln!("--seconds-per-frame: the exact render fits; rendering the job exactly");
            } else {
                eprintln!("--fast: no knob set pays on this job; rendering it exactly");
            }
            (Knobs::exact().apply(&opts), None, Some(probe))
        }
        Some((plan, probe)) => (plan.chain[0].apply(&opts), Some(plan), Some(probe)),
    };
    let mut records: Vec<nerfpp::nerf::job::FrameRecord> = Vec::new();
    let evals = std::cell::Cell::new(0.0f64);
    ctx.reset_peak();
    let mp = MultiProgress::new();
    let all = mp.add(ProgressBar::new(todo.len() as u64));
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
    let t0 = Instant::now();
    let mut rays_total = 0usize;
    // Frames are encoded and written on a second thread while the next one renders.
    let (tx, rx) = std::sync::mpsc::sync_channel::<(String, usize, usize, LevelOutput)>(1);
    let out_dir = args.out.clone();
    let outputs = args.outputs.clone();
    std::thread::scope(|scope| -> anyhow::Result<()> {
        let all_w = all.clone();
        let writer = scope.spawn(move || -> anyhow::Result<()> {
            for (name, w, h, l) in rx {
                write_frame(&out_dir, &outputs, &name, w, h, &l)?;
                all_w.inc(1);
            }
            Ok(())
        });
        let rendered = match &plan {
            None => {
                // One tile pipeline across all frames: the next frame's first tiles are uploaded while
                // the GPU finishes this one; each finished frame goes to the writer thread.
                let frames = todo.iter().map(|v| {
                    let rays = v.camera().rays(args.min_depth);
                    nerfpp::nerf::check_rays(&rays).map_err(|e| {
                        nerfpp::nerf::RenderError::Option(format!(
                            "{}: camera `{}`: {e}",
                            src.display(),
                            v.name
                        ))
                    })?;
                    rays_total += rays.len();
                    Ok(rays)
                });
                renderer
                    .render_frames(
                        frames,
                        &opts,
                        &|_, done, total| {
                            frame.set_length(total as u64);
                            frame.set_position(done as u64);
                        },
                        &mut |f, mut out| {
                            evals.set(evals.get() + out.mlp_evals_per_ray() / todo.len() as f64);
                            let v = &todo[f];
                            let l = out.levels.pop().expect("at least one level");
                            // A send fails only when the writer stopped (a failed write): stop rendering
                            // at once; the writer's error is the one reported below.
                            tx.send((v.name.clone(), v.width, v.height, l))
                                .map_err(|_| {
                                    nerfpp::nerf::RenderError::Option(
                                        "the frame writer stopped".into(),
                                    )
                                })
                        },
                    )
                    .map_err(anyhow::Error::from)
            }
            Some(plan) => {
                let mut done = Ok(());
                let mut ladder = nerfpp::nerf::job::Ladder::default();
                for (f, v) in todo.iter().enumerate() {
                    let this = ladder.plan(plan);
                    let index = views.iter().position(|w| std::ptr::eq(w, *v)).unwrap_or(f);
                    let spec = nerfpp::nerf::job::Frame {
                        camera: &cams[f],
                        min_depth: args.min_depth,
                        index,
                        name: &v.name,
                    };
                    let r = nerfpp::nerf::job::render_frame(
                        &mut renderer,
                        &spec,
                        &base,
                        &this,
                        &|done, total| {
                            frame.set_length(total as u64);
                            frame.set_position(done as u64);
                        },
                    )
                    .with_context(|| format!("{}: camera `{}`", src.display(), v.name));
                    let (mut out, mut rec) = match r {
                        Ok(x) => x,
                        Err(e) => {
                            done = Err(e);
                            break;
                        }
                    };
                    ladder.update(plan, &mut rec);
                    let tried_more = rec.attempts.len() > 1;
                    rays_total += v.width * v.height;
                    evals.set(evals.get() + rec.mlp_evals_per_ray / todo.len() as f64);
                    if tried_more {
                        let tried: Vec<String> = rec.attempts[..rec.attempts.len() - 1]
                            .iter()
                            .map(|a| match a.estimate {
                                Some(e) => format!(
                                    "{} (estimated {:.2} dB, bound {:.2} dB)",
                                    a.flags, e.psnr, e.psnr_lower
                                ),
                                None => a.flags.clone(),
                            })
                            .collect();
                        mp.println(format!(
                            "frame `{}`: under the {} dB budget with {}; rendered with {}",
                            v.name,
                            plan.min_psnr,
                            tried.join(", then "),
                            rec.flags
                        ))
                        .ok();
                    }
                    let Some(l) = out.levels.pop() else {
                        done = Err(anyhow::anyhow!(
                            "camera `{}`: the render returned no level",
                            v.name
                        ));
                        break;
                    };
                    records.push(rec);
                    if tx.send((v.name.clone(), v.width, v.height, l)).is_err() {
                        // The writer stopped (a failed write): its error is the one reported.
                        break;
                    }
                }
                done
            }
        };
        drop(tx);
        let written = writer
            .join()
            .map_err(|_| anyhow::anyhow!("the frame writer thread panicked"))?;
        written.and(rendered)
    })?;
    mp.clear().ok();
    let secs = t0.elapsed().as_secs_f64();
    let spf = if todo.is_empty() {
        0.0
    } else {
        secs / todo.len() as f64
    };
    let rps = if secs > 0.0 {
        rays_total as f64 / secs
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
        .map(|p| nerfpp::nerf::job::summarise(&records, p.min_psnr, p.z));
    if let Some(c) = &check {
        println!(
            "checked: {} frames, {} fell back to a milder set ({} rendered exactly); lowest estimated PSNR to exact {} (lowest 95 % bound {}); the checks took {:.1} % of the time",
            c.frames,
            c.fell_back,
            c.exact,
            c.min_psnr_estimate.map_or("-".into(), |x| format!("{x:.2} dB")),
            c.min_psnr_lower.map_or("-".into(), |x| format!("{x:.2} dB")),
            100.0 * c.check_share
        );
    }
    let summary = serde_json::json!({
        "frames_rendered": todo.len(), "frames_skipped": skipped, "shard": [k, n], "seconds": secs, "seconds_per_frame": spf,
        "rays_per_second": rps, "device": info.name, "driver": info.driver, "outputs": args.outputs, "numeric": opts.numeric.name(),
        "samples": model.config.cascade_samples, "background_pass": opts.background_pass(&model.config), "tile_rays": opts.tile_rays, "peak_device_bytes": ctx.peak_bytes(),
        "mlp_evals_per_ray": evals.get(), "knobs": Knobs::of(&opts), "fast": probe,
        "checked": check, "frames": records,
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
        let files: Vec<PathBuf> = views
            .iter()
            .map(|v| args.out.join(format!("{}.png", v.name)))
            .collect();
        let (frames, w, h) = nerfpp::video::encode(&files, video, fps)?;
        println!(
            "video: {frames} frames of {w}x{h} at {fps} fps -> {}",
            video.display()
        );
    }
    Ok(())
}

/// Writes the requested outputs of one frame (each file atomically).
fn write_frame(
    dir: &Path,
    outputs: &[String],
    name: &str,
    w: usize,
    h: usize,
    l: &LevelOutput,
) -> anyhow::Result<()> {
    let f32s = |v: &[f64]| v.iter().map(|x| *x as f32).collect::<Vec<_>>();
    for (o, file) in frame_files(dir, name, outputs) {
        let res = match o.as_str() {
            "rgb" => nerfpp::image_io::write_png(&file, w, h, &l.rgb),
            "fg" => nerfpp::image_io::write_png(&file, w, h, &l.fg_rgb),
            "bg" => nerfpp::image_io::write_png(&file, w, h, &l.bg_rgb),
            "depth" => nerfpp::image_io::write_exr_channel(&file, w, h, "Z", &f32s(&l.fg_depth)),
            "bg_lambda" => {
                nerfpp::image_io::write_exr_channel(&file, w, h, "Y", &f32s(&l.bg_lambda))
            }
            _ => nerfpp::image_io::write_exr_channel(&file, w, h, "Y", &f32s(&l.fg_weights_sum)),
        };
        res.with_context(|| format!("cannot write {}", file.display()))?;
    }
    Ok(())
}
