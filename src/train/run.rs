//! The training loop: batches, the step, test-view PSNR, the metrics log.

use std::path::Path;

use crate::model::{Model, SplitMix64};
use crate::nerf::data_parallel::DataParallel;
use crate::nerf::train_step::AdamConfig;
use crate::nerf::{RenderError, Setting};
use crate::rays::Rays;
use crate::scene::dataset::View;

use super::checkpoint::{
    load_checkpoint, resume_config, save_checkpoint, saved_config, truncate_metrics, RunPaths,
};
use super::curves::draw_curves;
pub use super::report::{LoopOptions, StepReport};
use super::{RaySource, RunRecord, TrainConfig};

/// One training image in memory.
pub struct TrainImage {
    pub view: View,
    pub rgb: Vec<[f32; 3]>,
}

/// The rays and target colours of iteration `step` and the seed of its sampling. Where the
/// `n_rand` distinct pixels come from is [`TrainConfig::rays_from`]: one training image
/// `hash(seed, step) mod n` (the official loop) or all of them together.
pub fn batch(images: &[TrainImage], cfg: &TrainConfig, step: u64) -> (Rays, Vec<[f32; 3]>, u32) {
    let mut rng = SplitMix64(cfg.seed ^ step.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    // (image, pixel) of each ray, in draw order.
    let picks: Vec<(usize, usize)> = match cfg.rays_from {
        RaySource::Image => {
            let i = (rng.next_u64() % images.len() as u64) as usize;
            let n_px = images[i].view.width * images[i].view.height;
            distinct(&mut rng, n_px, cfg.n_rand.min(n_px))
                .into_iter()
                .map(|p| (i, p))
                .collect()
        }
        RaySource::All => {
            // Pixel g of the whole set lies in image i where start[i] ≤ g < start[i + 1].
            let mut start = Vec::with_capacity(images.len() + 1);
            start.push(0usize);
            for img in images {
                start.push(start.last().expect("pushed") + img.view.width * img.view.height);
            }
            let total = *start.last().expect("pushed");
            distinct(&mut rng, total, cfg.n_rand.min(total))
                .into_iter()
                .map(|g| {
                    let i = start.partition_point(|&s| s <= g) - 1;
                    (i, g - start[i])
                })
                .collect()
        }
    };
    let mut rays = Rays::default();
    let mut target = Vec::with_capacity(picks.len());
    let mut camera = None;
    for &(i, p) in &picks {
        let img = &images[i];
        let cam = match &camera {
            Some((j, c)) if *j == i => c,
            _ => &camera.insert((i, img.view.camera())).1,
        };
        let (o, d) = cam.ray(p % img.view.width, p / img.view.width);
        rays.origin.push(o);
        rays.dir.push(d);
        rays.min_depth
            .push(img.view.near.map(|x| x as f32).unwrap_or(cfg.min_depth));
        target.push(img.rgb[p]);
    }
    (rays, target, (rng.next_u64() >> 32) as u32)
}

/// `k` distinct indices in `0..n`, in draw order (Floyd's algorithm: k draws from `rng`).
fn distinct(rng: &mut SplitMix64, n: usize, k: usize) -> Vec<usize> {
    let mut chosen = std::collections::HashSet::with_capacity(k);
    let mut picks = Vec::with_capacity(k);
    for j in (n - k)..n {
        let t = (rng.next_u64() % (j as u64 + 1)) as usize;
        let p = if chosen.insert(t) {
            t
        } else {
            chosen.insert(j);
            j
        };
        picks.push(p);
    }
    picks
}

/// Starting model of a run: PyTorch-default random init from the seed.
pub fn init_model(cfg: &TrainConfig) -> Model {
    let mut m = Model::random(cfg.model.clone(), cfg.seed);
    m.metadata
        .insert("numeric_mode".into(), cfg.numeric.name().into());
    m
}

/// PSNR of a rendering of `view` against its image, with the current parameters, on the fixed
/// subset of its pixels [`TEST_RAYS`] says (all of them for images of up to 4,096 pixels).
pub fn test_psnr(
    ctx: &crate::gpu::Context,
    model: &Model,
    img: &TrainImage,
    min_depth: f32,
) -> Result<f64, RenderError> {
    // The numeric mode the model is trained in (its metadata).
    let opts = crate::nerf::RenderOptions {
        numeric: model.numeric_mode(),
        all_levels: false, // PSNR of the last level only
        ..Default::default()
    };
    let mut r = crate::nerf::Renderer::new(ctx, model, &opts)?;
    // A fixed subset: every k-th pixel, at most TEST_RAYS of them, so that an evaluation costs
    // a few percent of the training time whatever the image size.
    let all = img.view.camera().rays(min_depth);
    let k = all.len().div_ceil(TEST_RAYS).max(1);
    let pick = |i: &usize| i % k == 0;
    let rays = crate::rays::Rays {
        origin: (0..all.len()).filter(pick).map(|i| all.origin[i]).collect(),
        dir: (0..all.len()).filter(pick).map(|i| all.dir[i]).collect(),
        min_depth: (0..all.len())
            .filter(pick)
            .map(|i| all.min_depth[i])
            .collect(),
    };
    let out = r.render(&rays, &opts)?;
    let pred = &out.levels.last().expect("a level").rgb;
    let gt: Vec<[f64; 3]> = (0..img.rgb.len())
        .filter(pick)
        .map(|i| img.rgb[i].map(f64::from))
        .collect();
    Ok(crate::metrics::psnr(pred, &gt, None)?)
}

/// The occupancy grids of `model` for occupancy-guided training ([`super::GridConfig`]): the
/// renderer's, from the nets' σ at the lattice of each grid.
pub fn occupancy_of(
    ctx: &crate::gpu::Context,
    model: &Model,
    grid: &super::GridConfig,
) -> Result<crate::nerf::occupancy::Occupancy, RenderError> {
    let opts = crate::nerf::RenderOptions {
        numeric: model.numeric_mode(),
        ..Default::default()
    };
    let mut r = crate::nerf::Renderer::new(ctx, model, &opts)?;
    Ok(r.occupancy(grid.res, grid.sigma_below())?.clone())
}

/// Pixels of the held-out view a periodic test evaluation renders (every k-th, at most this).
pub const TEST_RAYS: usize = 4096;

/// What a leg of a run (its start, or a resume) trains with.
struct Leg {
    /// The run's settings as this leg runs them (written to train.json).
    cfg: TrainConfig,
    /// At the checkpoint resumed (or the initial model), with its optimizer state and grid,
    /// on every device of the run.
    trainer: DataParallel,
    /// The run's training clock (seconds, test evaluations off it) at the checkpoint resumed.
    clock_before: f64,
}

/// Starts a leg of the run in `paths`: the checkpoint and settings a resume continues (checked
/// against what it is asked for), the trainer at that step, train.json rewritten for this leg.
fn prepare(
    ctxs: &[crate::gpu::Context],
    cfg: &TrainConfig,
    images: &[TrainImage],
    test: Option<&TrainImage>,
    paths: &RunPaths,
    opts: &LoopOptions,
) -> Result<Leg, RenderError> {
    let io = |p: &Path, e: std::io::Error| super::opt_err(p, e);
    let checkpoint = if opts.resume {
        load_checkpoint(paths)?
    } else {
        None
    };
    // A resumed run keeps the settings it was started with: train.json is the run's from the
    // moment it exists, checkpoint or not.
    let saved = if opts.resume {
        saved_config(paths)?
    } else {
        None
    };
    let mut cfg = match &saved {
        Some(saved) => {
            let (c, notes) = resume_config(saved, cfg, &paths.config)?;
            for n in notes {
                log::warn!("{n}");
            }
            c
        }
        None => cfg.clone(),
    };
    // The run's training clock (seconds, test evaluations off it) at the checkpoint resumed.
    let mut clock_before = 0.0;
    // `--minutes` is the whole run's horizon; a resume without it keeps the recorded one.
    if opts.minutes.is_some() {
        if let Some(old) = saved
            .as_ref()
            .and_then(|s| s.minutes)
            .filter(|m| Some(*m) != opts.minutes)
        {
            log::warn!(
                "the run's horizon changes from {old} to {} minutes",
                opts.minutes.unwrap_or(old)
            );
        }
        cfg.minutes = opts.minutes;
    }
    cfg.validate()?;
    let mut resumed_grid = None;
    let (model, state) = match checkpoint {
        Some(c) => {
            if c.model.config != cfg.model {
                return Err(super::opt_err(
                    &paths.dir,
                    "the checkpoint's architecture differs from the configuration",
                ));
            }
            truncate_metrics(&paths.metrics, c.step as u64)?;
            // The run folder is locked: temporary files in it are a killed writer's.
            crate::io::remove_temp_files(&paths.dir);
            crate::io::remove_temp_files(&paths.checkpoints);
            resumed_grid = c.grid;
            clock_before = c.train_seconds;
            (c.model, Some((c.adam_m, c.adam_v, c.step)))
        }
        None => {
            // No step of this run is committed: it starts from step 0 (with its own settings).
            truncate_metrics(&paths.metrics, 0)?;
            (init_model(&cfg), None)
        }
    };
    let ctx = &ctxs[0];
    let devices: Vec<&crate::gpu::Context> = ctxs.iter().collect();
    let mut trainer = DataParallel::new(&devices, &model, cfg.numeric, opts.mlp, cfg.sum_groups)?;
    // What the run depends on besides its settings; a resume must match it.
    let views = images.iter().chain(test).map(|i| &i.view);
    let record = RunRecord::of(
        ctx.info(),
        trainer.primary().backward_path().to_string(),
        views,
    );
    if let Some(saved) = saved.as_ref().and_then(|s| s.recorded.as_ref()) {
        if let Some(w) = RunRecord::check_resume(saved, &record, &paths.config)? {
            log::warn!("{w}");
            eprintln!("warning: {w}");
        }
    }
    cfg.recorded = Some(record);
    // train.json is the run's; write what this leg runs with (safe changes included).
    let text = serde_json::to_string_pretty(&cfg).expect("config serialises");
    crate::io::write_atomic(&paths.config, text.as_bytes()).map_err(|e| io(&paths.config, e))?;
    if let Some((_, _, step)) = &state {
        log::info!("resuming {} at step {step}", paths.dir.display());
    }
    if let Some(c) = opts.train_chunk {
        trainer.for_each(|t| t.set_chunk(crate::nerf::train_step::TrainChunk::Fixed(c)))?;
    }
    // The batch as asked for (a step draws min(n_rand, pixels) rays), against the device.
    trainer.check_batch(cfg.n_rand)?;
    if let Some((m, v, step)) = &state {
        trainer.set_optimizer_state(m, v, *step)?;
    }
    // A resumed run continues with the grid its checkpoint was taken with.
    trainer.set_occupancy(resumed_grid)?;
    trainer.for_each(|t| t.set_early_stop(cfg.early_stop as f32, cfg.segment))?;
    warm_up(&mut trainer, images, &cfg)?;
    Ok(Leg {
        cfg,
        trainer,
        clock_before,
    })
}

/// Off the run's clock: the kernels' first dispatch on every device, which compiles them on
/// some drivers (lavapipe with a cold shader cache: the tiny preset's first step took 79 s of
/// a five-minute run on two cores). A resumed run already at its step cap has no step to warm.
fn warm_up(
    trainer: &mut DataParallel,
    images: &[TrainImage],
    cfg: &TrainConfig,
) -> Result<(), RenderError> {
    if (trainer.step() as u64) < cfg.step_cap() {
        let warm = std::time::Instant::now();
        let (rays, target, seed) = batch(images, cfg, trainer.step() as u64);
        trainer.for_each(|t| t.warm_up(&rays, &target, Some(seed)))?;
        log::info!(
            "training kernels dispatched once in {:.1} s",
            warm.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

/// Runs (or resumes) training into `dir` until [`TrainConfig::step_cap`] or the time budget
/// (`opts.minutes`, or the run's recorded one); returns the model.
pub fn run(
    ctx: &crate::gpu::Context,
    cfg: &TrainConfig,
    images: &[TrainImage],
    test: Option<&TrainImage>,
    dir: &Path,
    opts: &LoopOptions,
    on_step: &mut dyn FnMut(&StepReport),
) -> Result<Model, RenderError> {
    run_on(
        std::slice::from_ref(ctx),
        cfg,
        images,
        test,
        dir,
        opts,
        on_step,
    )
}

/// [`run`] with every step spread over `ctxs` (data-parallel, [`DataParallel`]): the run's
/// [`TrainConfig::sum_groups`] define its sums, so the same run on any number of these
/// devices, resumed on any other number, gives the same model bit for bit. The first device
/// holds the Adam state and renders the test evaluations.
pub fn run_on(
    ctxs: &[crate::gpu::Context],
    cfg: &TrainConfig,
    images: &[TrainImage],
    test: Option<&TrainImage>,
    dir: &Path,
    opts: &LoopOptions,
    on_step: &mut dyn FnMut(&StepReport),
) -> Result<Model, RenderError> {
    use std::io::Write as _;
    let ctx = ctxs.first().ok_or_else(|| {
        RenderError::setting(Setting::Devices, "", "a run needs at least one device")
    })?;
    let io = |p: &Path, e: std::io::Error| super::opt_err(p, e);
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    // One process per run folder: a second (a requeued job while the first still runs) is
    // refused before it touches anything. Held until the run returns.
    let _lock = crate::lock::FolderLock::exclusive(dir, "train")?;
    let paths = RunPaths::new(dir);
    cfg.validate()?;
    let has_checkpoint = paths.manifest.is_file() || paths.dir.join("optim.safetensors").is_file();
    if (has_checkpoint || paths.config.is_file()) && !opts.resume {
        return Err(RenderError::RunExists {
            path: paths.dir.clone(),
            holds: if has_checkpoint {
                "a checkpoint"
            } else {
                "its train.json, no checkpoint yet"
            },
        });
    }
    let Leg {
        cfg,
        mut trainer,
        clock_before,
    } = prepare(ctxs, cfg, images, test, &paths, opts)?;
    let cfg = &cfg;
    // Appended in place: never through a link, never a file with another name.
    let mut log =
        crate::io::owned::open_append(&paths.metrics).map_err(|e| io(&paths.metrics, e))?;
    let t0 = std::time::Instant::now();
    // Seconds of test evaluations in this leg: off the --minutes clock.
    let mut eval_seconds = 0.0;
    let start = trainer.step() as u64;
    let last = cfg.step_cap();
    for step in start..last {
        let t = std::time::Instant::now();
        if cfg.grid.due(step) {
            let grid = occupancy_of(ctx, &trainer.primary().model()?, &cfg.grid)?;
            trainer.set_occupancy(Some(grid))?;
        }
        let (rays, target, seed) = batch(images, cfg, step);
        let chunk = trainer.primary().chunk_rays(rays.len());
        let loss = trainer.gradients(&rays, &target, Some(seed))?;
        let lr = cfg.lr_at(
            step,
            clock_before + t0.elapsed().as_secs_f64() - eval_seconds,
        );
        trainer.adam_step(&AdamConfig {
            lr,
            ..AdamConfig::default()
        })?;
        let done = step + 1;
        let step_seconds = t.elapsed().as_secs_f64();
        let te = std::time::Instant::now();
        let test_psnr = match test {
            Some(img) if cfg.eval_every > 0 && (done % cfg.eval_every == 0 || done == last) => {
                Some(test_psnr(
                    ctx,
                    &trainer.primary().model()?,
                    img,
                    cfg.min_depth,
                )?)
            }
            _ => None,
        };
        if test_psnr.is_some() {
            eval_seconds += te.elapsed().as_secs_f64();
        }
        let report = StepReport {
            step: done,
            seconds: t0.elapsed().as_secs_f64(),
            psnr: loss.iter().map(|l| -10.0 * l.log10()).collect(),
            loss,
            lr,
            rays_per_s: rays.len() as f64 / step_seconds,
            eval_seconds,
            clock: clock_before + t0.elapsed().as_secs_f64() - eval_seconds,
            chunk,
            evaluated: trainer.evaluated_share(),
            exchange: (ctxs.len() > 1 || cfg.sum_groups > 1)
                .then(|| trainer.last_times().exchange_s / step_seconds),
            test_psnr,
        };
        writeln!(
            log,
            "{}",
            serde_json::to_string(&report).expect("report serialises")
        )
        .map_err(|e| io(&paths.metrics, e))?;
        on_step(&report);
        if report.test_psnr.is_some() {
            log.flush().map_err(|e| io(&paths.metrics, e))?;
            draw_curves(&paths.metrics, &paths.dir.join("psnr.png"));
        }
        let clock = report.clock;
        let out_of_time = cfg.minutes.map(|m| clock >= m * 60.0).unwrap_or(false)
            || opts.stop_after.is_some_and(|n| done >= start + n);
        if done % cfg.checkpoint_every.max(1) == 0 || done == last || out_of_time {
            save_checkpoint(trainer.primary(), cfg, &paths, clock)?;
        }
        if out_of_time {
            break;
        }
    }
    if trainer.step() as u64 == start {
        save_checkpoint(trainer.primary(), cfg, &paths, clock_before)?;
    }
    Ok(trainer.primary().model()?)
}

/// Loads the images of `views` (alpha composited on `background`). Their pixels together must
/// fit the image budget ([`crate::image_io::image_pixel_budget`]), checked from the files'
/// headers before any image is decoded.
pub fn load_images(
    views: &[View],
    background: [f32; 3],
) -> Result<Vec<TrainImage>, crate::scene::dataset::DatasetError> {
    let budget = crate::image_io::image_pixel_budget();
    let mut total = 0u64;
    for p in views.iter().filter_map(|v| v.image.as_ref()) {
        let (w, h) = crate::image_io::image_dimensions(p)
            .map_err(|e| crate::scene::dataset::invalid(p, e))?;
        total = total.saturating_add(w as u64 * h as u64);
        if total > budget {
            return Err(crate::scene::dataset::DatasetError::OverImageBudget {
                path: p.clone(),
                what: "the training images up to this one hold".into(),
                pixels: total,
                budget,
            });
        }
    }
    views
        .iter()
        .filter(|v| v.image.is_some())
        .map(|v| {
            let p = v.image.as_ref().expect("filtered");
            let (w, h, rgb) = crate::scene::formats::nerfpp::load_rgb(p, background)?;
            if (w, h) != (v.width, v.height) {
                return Err(crate::scene::dataset::invalid(
                    p,
                    format!("image is {w}x{h}, its camera says {}x{}", v.width, v.height),
                ));
            }
            Ok(TrainImage {
                view: v.clone(),
                rgb,
            })
        })
        .collect()
}

#[cfg(test)]
mod batch_tests {
    use super::*;

    fn images() -> Vec<TrainImage> {
        let k = [
            [20.0, 0.0, 8.0, 0.0],
            [0.0, 20.0, 6.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        (0..5)
            .map(|i| {
                let mut c2w = [[0.0; 4]; 4];
                for (d, row) in c2w.iter_mut().enumerate() {
                    row[d] = 1.0;
                }
                c2w[0][3] = 0.1 * i as f64;
                let (w, h) = (16 + i, 12);
                TrainImage {
                    view: View::without_image(format!("v{i}"), w, h, k, c2w),
                    // Pixel p of image i has colour (i, p, 0): a target names its source.
                    rgb: (0..w * h).map(|p| [i as f32, p as f32, 0.0]).collect(),
                }
            })
            .collect()
    }

    #[test]
    fn a_step_of_one_image_is_its_pixels_and_a_step_of_all_draws_from_every_image() {
        let imgs = images();
        let mut cfg =
            TrainConfig::preset_with("tiny", super::super::Schedule::Official).expect("preset");
        cfg.n_rand = 40;
        // One image: the rays are that image's own camera rays at the drawn pixels.
        let (rays, target, seed) = batch(&imgs, &cfg, 7);
        assert_eq!(batch(&imgs, &cfg, 7), (rays.clone(), target.clone(), seed));
        let i = target[0][0] as usize;
        let all = imgs[i].view.camera().rays(cfg.min_depth);
        for (r, t) in target.iter().enumerate() {
            assert_eq!(t[0] as usize, i, "one image per step");
            let p = t[1] as usize;
            assert_eq!((rays.origin[r], rays.dir[r]), (all.origin[p], all.dir[p]));
        }
        // All images: distinct pixels of several images, each ray its own camera's.
        cfg.rays_from = RaySource::All;
        cfg.n_rand = 200;
        let (rays, target, _) = batch(&imgs, &cfg, 7);
        assert_eq!(rays.len(), 200);
        let mut seen = std::collections::HashSet::new();
        for (r, t) in target.iter().enumerate() {
            let (i, p) = (t[0] as usize, t[1] as usize);
            assert!(seen.insert((i, p)), "pixel {p} of image {i} drawn twice");
            let (o, d) = imgs[i]
                .view
                .camera()
                .ray(p % imgs[i].view.width, p / imgs[i].view.width);
            assert_eq!((rays.origin[r], rays.dir[r]), (o, d));
        }
        let images_used: std::collections::HashSet<usize> =
            target.iter().map(|t| t[0] as usize).collect();
        assert_eq!(
            images_used.len(),
            imgs.len(),
            "200 of 1,010 pixels miss no image"
        );
        // More rays than pixels: every pixel once.
        cfg.n_rand = 5_000;
        let (rays, _, _) = batch(&imgs, &cfg, 1);
        assert_eq!(
            rays.len(),
            imgs.iter().map(|i| i.view.width * 12).sum::<usize>()
        );
    }
}
