//! The official training loop (`ddp_train_nerf.py`) on the GPU trainer: each iteration picks a
//! random training image and `n_rand` random pixels of it, renders both levels with the official
//! training sampling, takes each level's MSE gradient and an Adam step with
//! `lr · decay_factor^(step / decay_steps)`. All randomness derives from (seed, iteration), so a
//! resumed run reproduces an uninterrupted one exactly. Checkpoints (model + optimizer state) are
//! written atomically.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::model::{Model, ModelConfig, NumericMode, SplitMix64};
use crate::nerf::trainer::{AdamConfig, Trainer};
use crate::nerf::RenderError;
use crate::reference::rays::Rays;
use crate::scene::dataset::View;

/// Everything a run is configured by (presets fill it; JSON and CLI flags override fields).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    pub preset: String,
    pub model: ModelConfig,
    /// Rays per iteration (official `N_rand`).
    pub n_rand: usize,
    pub iters: u64,
    pub lr: f64,
    pub lrate_decay_factor: f64,
    pub lrate_decay_steps: f64,
    pub seed: u64,
    pub checkpoint_every: u64,
    pub eval_every: u64,
    pub min_depth: f32,
    /// Numeric mode of sampling, forward and backward (robust for models trained by nerfpp;
    /// `official` for comparisons with the official code). Written to the model's metadata.
    #[serde(default = "robust")]
    pub numeric: NumericMode,
}

fn robust() -> NumericMode {
    NumericMode::Robust
}

impl TrainConfig {
    /// `paper` (the official config), `small`, `tiny` (CPU/CI).
    pub fn preset(name: &str) -> Option<Self> {
        let (model, iters) = match name {
            "paper" => (ModelConfig::paper(), 500_000),
            "small" => (ModelConfig::small(), 50_000),
            "tiny" => (ModelConfig::tiny(), 5_000),
            _ => return None,
        };
        Some(Self {
            preset: name.into(),
            model,
            n_rand: 1024,
            iters,
            lr: 5e-4,
            lrate_decay_factor: 0.1,
            lrate_decay_steps: 50_000_000.0,
            seed: 777,
            checkpoint_every: 100,
            eval_every: 100,
            min_depth: 1e-4,
            numeric: NumericMode::Robust,
        })
    }

    /// Learning rate at `step` (0-based): `lr · decay_factor^(step / decay_steps)`.
    pub fn lr_at(&self, step: u64) -> f64 {
        self.lr
            * self
                .lrate_decay_factor
                .powf(step as f64 / self.lrate_decay_steps)
    }
}

/// One training image in memory.
pub struct TrainImage {
    pub view: View,
    pub rgb: Vec<[f32; 3]>,
}

/// The rays and target colours of iteration `step`: image `hash(seed, step) mod n`, `n_rand`
/// distinct pixels.
pub fn batch(images: &[TrainImage], cfg: &TrainConfig, step: u64) -> (Rays, Vec<[f32; 3]>, u32) {
    let mut rng = SplitMix64(cfg.seed ^ step.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let img = &images[(rng.next_u64() % images.len() as u64) as usize];
    let n_px = img.view.width * img.view.height;
    let k = cfg.n_rand.min(n_px);
    // Floyd's algorithm: k distinct pixels, in draw order.
    let mut chosen = std::collections::HashSet::with_capacity(k);
    let mut pixels = Vec::with_capacity(k);
    for j in (n_px - k)..n_px {
        let t = (rng.next_u64() % (j as u64 + 1)) as usize;
        let p = if chosen.insert(t) {
            t
        } else {
            chosen.insert(j);
            j
        };
        pixels.push(p);
    }
    let all = img
        .view
        .camera()
        .rays(img.view.near.map(|x| x as f32).unwrap_or(cfg.min_depth));
    let rays = Rays {
        origin: pixels.iter().map(|&p| all.origin[p]).collect(),
        dir: pixels.iter().map(|&p| all.dir[p]).collect(),
        min_depth: pixels.iter().map(|&p| all.min_depth[p]).collect(),
    };
    let target = pixels.iter().map(|&p| img.rgb[p]).collect();
    (rays, target, (rng.next_u64() >> 32) as u32)
}

/// Files of a run folder.
pub struct RunPaths {
    pub model: PathBuf,
    pub optim: PathBuf,
    pub config: PathBuf,
    pub metrics: PathBuf,
}

impl RunPaths {
    pub fn new(dir: &Path) -> Self {
        Self {
            model: dir.join("model.safetensors"),
            optim: dir.join("optim.safetensors"),
            config: dir.join("train.json"),
            metrics: dir.join("metrics.jsonl"),
        }
    }
}

/// Writes the model and the optimizer state atomically (the model last, so a model file always
/// has its optimizer state beside it from the same or a later step).
pub fn save_checkpoint(
    trainer: &Trainer,
    cfg: &TrainConfig,
    paths: &RunPaths,
) -> Result<(), RenderError> {
    let (m, v, step) = trainer.optimizer_state()?;
    let mut meta = std::collections::HashMap::new();
    meta.insert("step".to_string(), step.to_string());
    meta.insert("seed".to_string(), cfg.seed.to_string());
    let (mb, vb): (&[u8], &[u8]) = (bytemuck::cast_slice(&m), bytemuck::cast_slice(&v));
    let views = vec![
        (
            "adam_m".to_string(),
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![m.len(), 4], mb)
                .expect("shape matches"),
        ),
        (
            "adam_v".to_string(),
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![v.len(), 4], vb)
                .expect("shape matches"),
        ),
    ];
    let bytes = safetensors::serialize(views, Some(meta))
        .map_err(|e| RenderError::Option(format!("optimizer state: {e}")))?;
    crate::io::write_atomic(&paths.optim, &bytes)
        .map_err(|e| RenderError::Option(format!("{}: {e}", paths.optim.display())))?;
    let mut model = trainer.model()?;
    model
        .metadata
        .insert("numeric_mode".into(), cfg.numeric.name().into());
    model.metadata.insert("step".into(), step.to_string());
    model.metadata.insert("preset".into(), cfg.preset.clone());
    model
        .save(&paths.model)
        .map_err(|e| RenderError::Option(e.to_string()))
}

/// Loads the optimizer state of a run; returns (m, v, step).
pub fn load_optimizer(path: &Path) -> Result<(Vec<[f32; 4]>, Vec<[f32; 4]>, u32), String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let st = safetensors::SafeTensors::deserialize(&bytes)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let step: u32 = meta
        .metadata()
        .as_ref()
        .and_then(|m| m.get("step"))
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| format!("{}: metadata `step` missing", path.display()))?;
    let get = |name: &str| -> Result<Vec<[f32; 4]>, String> {
        let t = st
            .tensor(name)
            .map_err(|e| format!("{}: `{name}`: {e}", path.display()))?;
        Ok(bytemuck::pod_collect_to_vec(t.data()))
    };
    Ok((get("adam_m")?, get("adam_v")?, step))
}

/// Starting model of a run: PyTorch-default random init from the seed.
pub fn init_model(cfg: &TrainConfig) -> Model {
    let mut m = Model::random(cfg.model.clone(), cfg.seed);
    m.metadata
        .insert("numeric_mode".into(), cfg.numeric.name().into());
    m
}

/// What one iteration reports (also one line of `metrics.jsonl`).
#[derive(Clone, Debug, Serialize)]
pub struct StepReport {
    pub step: u64,
    pub seconds: f64,
    pub loss: Vec<f64>,
    pub psnr: Vec<f64>,
    pub lr: f64,
    pub rays_per_s: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub test_psnr: Option<f64>,
}

/// How long to run.
#[derive(Clone, Debug, Default)]
pub struct LoopOptions {
    /// Stop after this many wall-clock minutes (checkpointing first).
    pub minutes: Option<f64>,
    /// Continue from `model.safetensors` + `optim.safetensors` in the run folder.
    pub resume: bool,
    /// MLP path of the weight gradients (`--mlp`; see [`Trainer::with_options`]).
    pub mlp: crate::nerf::MlpChoice,
}

/// PSNR of a rendering of `view` against its image, with the current parameters.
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
    let out = r.render(&img.view.camera().rays(min_depth), &opts)?;
    let pred = &out.levels.last().expect("a level").rgb;
    let gt: Vec<[f64; 3]> = img.rgb.iter().map(|p| p.map(f64::from)).collect();
    Ok(crate::metrics::psnr(pred, &gt, None))
}

/// Runs (or resumes) training into `dir` until `cfg.iters` or the time budget; returns the model.
pub fn run(
    ctx: &crate::gpu::Context,
    cfg: &TrainConfig,
    images: &[TrainImage],
    test: Option<&TrainImage>,
    dir: &Path,
    opts: &LoopOptions,
    on_step: &mut dyn FnMut(&StepReport),
) -> Result<Model, RenderError> {
    use std::io::Write as _;
    let io = |p: &Path, e: std::io::Error| RenderError::Option(format!("{}: {e}", p.display()));
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let paths = RunPaths::new(dir);
    let (model, state) = if opts.resume && paths.model.is_file() {
        let model = Model::load(&paths.model).map_err(|e| RenderError::Option(e.to_string()))?;
        if model.config != cfg.model {
            return Err(RenderError::Option(format!(
                "{}: the checkpoint's architecture differs from the configuration",
                paths.model.display()
            )));
        }
        (
            model,
            Some(load_optimizer(&paths.optim).map_err(RenderError::Option)?),
        )
    } else {
        let text = serde_json::to_string_pretty(cfg).expect("config serialises");
        crate::io::write_atomic(&paths.config, text.as_bytes())
            .map_err(|e| io(&paths.config, e))?;
        (init_model(cfg), None)
    };
    let mut trainer = Trainer::with_options(ctx, &model, cfg.numeric, opts.mlp)?;
    if let Some((m, v, step)) = &state {
        trainer.set_optimizer_state(m, v, *step)?;
    }
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&paths.metrics)
        .map_err(|e| io(&paths.metrics, e))?;
    let t0 = std::time::Instant::now();
    let start = trainer.step() as u64;
    for step in start..cfg.iters {
        let t = std::time::Instant::now();
        let (rays, target, seed) = batch(images, cfg, step);
        let loss = trainer.gradients(&rays, &target, Some(seed))?;
        let lr = cfg.lr_at(step);
        trainer.adam_step(&AdamConfig {
            lr,
            ..AdamConfig::default()
        })?;
        let done = step + 1;
        let test_psnr = match test {
            Some(img)
                if cfg.eval_every > 0 && (done % cfg.eval_every == 0 || done == cfg.iters) =>
            {
                Some(test_psnr(ctx, &trainer.model()?, img, cfg.min_depth)?)
            }
            _ => None,
        };
        let report = StepReport {
            step: done,
            seconds: t0.elapsed().as_secs_f64(),
            psnr: loss.iter().map(|l| -10.0 * l.log10()).collect(),
            loss,
            lr,
            rays_per_s: rays.len() as f64 / t.elapsed().as_secs_f64(),
            test_psnr,
        };
        writeln!(
            log,
            "{}",
            serde_json::to_string(&report).expect("report serialises")
        )
        .map_err(|e| io(&paths.metrics, e))?;
        on_step(&report);
        let out_of_time = opts
            .minutes
            .map(|m| t0.elapsed().as_secs_f64() >= m * 60.0)
            .unwrap_or(false);
        if done % cfg.checkpoint_every.max(1) == 0 || done == cfg.iters || out_of_time {
            save_checkpoint(&trainer, cfg, &paths)?;
        }
        if out_of_time {
            break;
        }
    }
    if trainer.step() as u64 == start {
        save_checkpoint(&trainer, cfg, &paths)?;
    }
    Ok(trainer.model()?)
}

/// Loads the images of `views` (alpha composited on `background`).
pub fn load_images(
    views: &[View],
    background: [f32; 3],
) -> Result<Vec<TrainImage>, crate::scene::dataset::DatasetError> {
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
