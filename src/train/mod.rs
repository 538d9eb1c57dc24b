//! The training run: its settings ([`TrainConfig`]), the loop ([`run`]) and its checkpoints
//! ([`checkpoint`]); each step is [`crate::nerf::train_step`]'s.
//!
//! The official training loop (`ddp_train_nerf.py`) on the GPU trainer: each iteration picks a
//! random training image and `n_rand` random pixels of it, renders both levels with the official
//! training sampling, takes each level's MSE gradient and an Adam step with
//! `lr · decay_factor^(step / decay_steps)`. All randomness derives from (seed, iteration), so a
//! resumed run reproduces an uninterrupted one exactly. Checkpoints (model + optimizer state) are
//! written atomically.

mod checkpoint;
mod curves;
mod optim_file;
mod pick;
mod report;
mod run;
mod written;

pub use checkpoint::{
    import_official_run, load_checkpoint, resume_config, save_checkpoint, saved_config,
    truncate_metrics, write_checkpoint, Checkpoint, Manifest, RunPaths,
};
pub use curves::{draw_curves, read_curves, Curves};
pub use optim_file::{load_grid, load_optimizer, optimizer_clock};
pub use pick::{pick_for, pick_preset, PresetPick, PICK_RAYS};
pub use run::{
    batch, init_model, load_images, occupancy_of, run, run_on, test_psnr, LoopOptions, StepReport,
    TrainImage, TEST_RAYS,
};

use serde::{Deserialize, Serialize};

use crate::model::{ModelConfig, NumericMode};

/// Where the default schedule's learning rate ends at the run's horizon, as a share of its
/// start (docs/PERFORMANCE.md "Learning-rate schedule").
pub const DEFAULT_DECAY_TO: f64 = 0.1;
/// The share of the run's horizon after which the default schedule starts to decay.
pub const DEFAULT_DECAY_FROM: f64 = 0.5;
use crate::nerf::{RenderError, Setting};

/// Everything a run is configured by (presets fill it; JSON and CLI flags override fields).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    pub preset: String,
    /// Where the preset's rays per step and learning rate came from (runs of an older nerfpp:
    /// the official ones).
    #[serde(default = "official")]
    pub schedule: Schedule,
    pub model: ModelConfig,
    /// Rays per iteration (official `N_rand`).
    pub n_rand: usize,
    /// Where a step's rays come from (runs of an older nerfpp: one image, the official way).
    #[serde(default)]
    pub rays_from: RaySource,
    /// The step the run stops at. None (the presets'): the run's horizon decides — no step
    /// cap with a time budget ([`Self::minutes`]: the deadline ends the run), else the preset's
    /// step count ([`Self::preset_steps`]). See [`Self::step_cap`].
    pub iters: Option<u64>,
    pub lr: f64,
    pub lrate_decay_factor: f64,
    pub lrate_decay_steps: f64,
    /// How the learning rate falls (runs of an older nerfpp: the official exponential decay).
    #[serde(default)]
    pub lr_decay: LrDecay,
    /// The run's training-time horizon in minutes (`--minutes`, the whole run's, resumed legs
    /// included), which [`LrDecay::Horizon`] decays to; None: the horizon is `iters`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub minutes: Option<f64>,
    pub seed: u64,
    pub checkpoint_every: u64,
    pub eval_every: u64,
    pub min_depth: f32,
    /// Numeric mode of sampling, forward and backward (robust for models trained by nerfpp;
    /// `official` for comparisons with the official code). Written to the model's metadata.
    #[serde(default = "robust")]
    pub numeric: NumericMode,
    /// Occupancy-guided training (off in runs of an older nerfpp, whose train.json lacks it).
    #[serde(default)]
    pub grid: GridConfig,
    /// Early ray termination in the last level: a ray's samples behind the point where its
    /// transmittance fell below this get no MLP work, forward or backward
    /// ([`crate::nerf::train_step::Trainer::set_early_stop`]); 0: off.
    #[serde(default)]
    pub early_stop: f64,
    /// Samples per ray and segment of early ray termination.
    #[serde(default = "default_segment")]
    pub segment: u32,
    /// Groups a step's rays are cut into, each group's gradient summed from zero and the
    /// groups added in order: the sum a data-parallel run spreads over its devices
    /// ([`crate::nerf::data_parallel`]), so a run's model depends on this, not on how many
    /// devices ran it. 1 (runs of an older nerfpp): the whole step, one device.
    #[serde(default = "one_group", skip_serializing_if = "is_one_group")]
    pub sum_groups: usize,
    /// What the run depends on beyond these settings, recorded when it starts (runs of an
    /// older nerfpp: nothing); a resume checks it ([`RunRecord::check_resume`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recorded: Option<RunRecord>,
}

/// What a run's results depend on besides its settings: the MLP path its gradients take, the
/// device, and the training data.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// The weight-gradient path in use (`portable`, `coopmat 16x16x16`, …): `--mlp auto` picks
    /// by device, and the two paths round differently.
    pub mlp: String,
    /// The device's name; another device gives other roundings.
    pub device: String,
    /// The device's driver and its version (`llvmpipe Mesa 26.2.6-1 (LLVM 22.1.8)`); another
    /// driver's compiler may round otherwise too. Empty in runs of an older nerfpp.
    #[serde(default)]
    pub driver: String,
    /// SHA-256 of the training and held-out cameras (names, sizes, intrinsics, poses) in order.
    pub dataset_sha256: String,
}

impl RunRecord {
    /// The record of a run on `device` whose gradients take the `mlp` path, on `views`.
    pub fn of<'a>(
        device: &crate::gpu::DeviceInfo,
        mlp: String,
        views: impl IntoIterator<Item = &'a crate::scene::dataset::View>,
    ) -> Self {
        RunRecord {
            mlp,
            device: device.name.clone(),
            driver: device.driver.clone(),
            dataset_sha256: dataset_sha256(views),
        }
    }

    /// Whether a run recorded as `saved` may continue as `now`: another MLP path or dataset is an
    /// error (the run would no longer be the one it resumes); another device is allowed, with
    /// the returned warning that the continuation is no longer bit-identical.
    pub fn check_resume(
        saved: &Self,
        now: &Self,
        path: &std::path::Path,
    ) -> Result<Option<String>, RenderError> {
        if saved.dataset_sha256 != now.dataset_sha256 {
            return Err(RenderError::setting(
                Setting::Resume,
                "",
                format!(
                    "{} was trained on other cameras (dataset SHA-256 {}, these have {}): a resumed run keeps its data; train into a new folder",
                    path.display(),
                    saved.dataset_sha256,
                    now.dataset_sha256
                ),
            ));
        }
        if saved.mlp != now.mlp {
            return Err(RenderError::setting(
                Setting::Resume,
                "",
                format!(
                    "{} trains on the `{}` MLP path but this device gives `{}`: ask for that MLP path, or train into a new folder",
                    path.display(),
                    saved.mlp,
                    now.mlp
                ),
            ));
        }
        let driver_moved = !saved.driver.is_empty() && saved.driver != now.driver;
        Ok((saved.device != now.device || driver_moved).then(|| {
            let (was, is) = if saved.device != now.device {
                (&saved.device, &now.device)
            } else {
                (&saved.driver, &now.driver)
            };
            format!(
                "resuming: {} was trained on `{was}`, this is `{is}`: the run continues, but no longer bit-identical to an uninterrupted one",
                path.display(),
            )
        }))
    }
}

/// SHA-256 of a run's cameras: each view's name, size, intrinsics and pose, in order.
pub fn dataset_sha256<'a>(
    views: impl IntoIterator<Item = &'a crate::scene::dataset::View>,
) -> String {
    use sha2::Digest as _;
    let mut h = sha2::Sha256::new();
    for v in views {
        h.update((v.name.len() as u64).to_le_bytes());
        h.update(v.name.as_bytes());
        h.update((v.width as u64).to_le_bytes());
        h.update((v.height as u64).to_le_bytes());
        for m in [&v.intrinsics, &v.c2w] {
            for x in m.iter().flatten() {
                h.update(x.to_le_bytes());
            }
        }
    }
    hex(&h.finalize())
}

pub use crate::model::hex;

fn one_group() -> usize {
    1
}

fn is_one_group(n: &usize) -> bool {
    *n == 1
}

fn default_segment() -> u32 {
    16
}

/// Occupancy-guided training: from step `warmup` on, every `every` steps, the occupancy grids
/// of every level are rebuilt from the nets' own density (the renderer's grids:
/// [`crate::nerf::occupancy`], σ at each cell's corners and centre, dilated by one cell) and
/// the samples in clear cells get no forward or backward MLP work until the next rebuild
/// ([`crate::nerf::train_step::Trainer::set_occupancy`]). A cell is clear when the opacity a ray
/// would collect crossing it, α = 1 − exp(−σ·δ), stays below `alpha` (δ: the cell's edge,
/// 2/res in the foreground, 1/bg_res of 1/r in the background).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GridConfig {
    /// Cells per axis of the foreground grid (0: off; the background's is res/4).
    pub res: u32,
    pub warmup: u64,
    pub every: u64,
    pub alpha: f64,
}

impl Default for GridConfig {
    /// Off.
    fn default() -> Self {
        Self {
            res: 0,
            warmup: 0,
            every: 1,
            alpha: 0.01,
        }
    }
}

impl GridConfig {
    /// The grid a bounded scene trains with unless told otherwise: 64³ from step 100, rebuilt
    /// every 50 steps. On lego (bounded, tiny, five minutes) it made 1,451 steps against 1,208
    /// without, the forward evaluating 23 % of the samples, and reached 19.62 dB against 19.20
    /// (docs/PERFORMANCE.md); on mold_gold_cape, an unbounded capture, it did not pay.
    pub fn bounded_default() -> Self {
        Self {
            res: 64,
            warmup: 100,
            every: 50,
            alpha: 0.01,
        }
    }

    /// Whether the grids are rebuilt before step `step` (0-based).
    pub fn due(&self, step: u64) -> bool {
        self.res > 0 && step >= self.warmup && (step - self.warmup) % self.every.max(1) == 0
    }

    /// The σ thresholds [fg, bg] that make a cell of opacity `alpha` (see [`GridConfig`]).
    pub fn sigma_below(&self) -> [f32; 2] {
        let per_unit = -(1.0 - self.alpha).ln();
        let bg_res = crate::nerf::occupancy::bg_res_for(self.res) as f64;
        [
            (per_unit * self.res as f64 / 2.0) as f32,
            (per_unit * bg_res) as f32,
        ]
    }

    /// Checks the settings (flag names as the CLI has them).
    pub fn validate(&self) -> Result<(), RenderError> {
        let bad = |s: Setting, v: String, why: &str| Err(RenderError::setting(s, v, why));
        if self.res > 0 && !crate::nerf::occupancy::GRID_RES.contains(&self.res) {
            return bad(
                Setting::Grid,
                self.res.to_string(),
                &format!(
                    "cells per axis must be 0 (off) or within {:?}",
                    crate::nerf::occupancy::GRID_RES
                ),
            );
        }
        if self.every == 0 {
            return bad(
                Setting::GridEvery,
                "0".into(),
                "rebuild at least every N ≥ 1 steps",
            );
        }
        if !(self.alpha > 0.0 && self.alpha < 1.0) {
            return bad(
                Setting::GridAlpha,
                self.alpha.to_string(),
                "the opacity threshold must lie in (0, 1)",
            );
        }
        Ok(())
    }
}

/// Where the `n_rand` distinct pixels of a training step are drawn from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RaySource {
    /// One random training image per step (the official loop).
    #[default]
    Image,
    /// All training images together: each step's pixels are a uniform draw from every pixel
    /// of the set, so one step's gradient sees many views.
    All,
}

impl RaySource {
    pub fn name(self) -> &'static str {
        match self {
            RaySource::Image => "image",
            RaySource::All => "all",
        }
    }
}

fn robust() -> NumericMode {
    NumericMode::Robust
}

/// Where a preset's step settings (rays per step, learning rate) come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Schedule {
    /// The settings that learned fastest per second in nerfpp's measurements: each step's
    /// rays drawn from every training image; tiny: 32 rays per step at lr 2e-3
    /// (docs/PERFORMANCE.md); small and paper keep the official rays and learning rate.
    Default,
    /// The official loop: 1,024 rays per step of one random image, at lr 5e-4
    /// (`--schedule official`).
    Official,
}

impl Schedule {
    pub fn name(self) -> &'static str {
        match self {
            Schedule::Default => "default",
            Schedule::Official => "official",
        }
    }
}

/// The learning rate's course over a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LrDecay {
    /// `lr · lrate_decay_factor^(step / lrate_decay_steps)`: the official code's (with its
    /// factor 0.1 over 50,000,000 steps, in effect constant over any run here).
    #[default]
    Official,
    /// Constant until the share `from` of the run's horizon is done, then exponential down to
    /// `lr · to` at the horizon: `lr · to^(max(0, p − from) / (1 − from))`, `p` the share done
    /// (training seconds over `minutes · 60` with `--minutes`, else `step / iters`). The last
    /// minutes of a run are spent at a low rate, where a constant one only rattles.
    Horizon {
        to: f64,
        #[serde(default)]
        from: f64,
    },
}

fn official() -> Schedule {
    Schedule::Official
}

/// The presets: name, architecture, and the steps of a run without a time budget.
pub const PRESETS: [(&str, fn() -> ModelConfig, u64); 3] = [
    ("paper", ModelConfig::paper, 500_000),
    ("small", ModelConfig::small, 50_000),
    ("tiny", ModelConfig::tiny, 5_000),
];

/// The preset of a run that names none: the smallest (the last of [`PRESETS`]), also what a
/// time budget gets where it buys a larger one too few rays ([`pick_for`]).
pub const DEFAULT_PRESET: &str = PRESETS[PRESETS.len() - 1].0;

/// Rays between two default test evaluations: every 100 steps, or every this many rays where
/// a step has fewer than 64 (`train --eval-every`'s help states it; a test checks).
pub const EVAL_EVERY_RAYS: u64 = 6_400;

impl TrainConfig {
    /// `paper` (the official config), `small`, `tiny` (CPU/CI), with the default schedule.
    pub fn preset(name: &str) -> Option<Self> {
        Self::preset_with(name, Schedule::Default)
    }

    /// `preset` with the step settings of `schedule`.
    pub fn preset_with(name: &str, schedule: Schedule) -> Option<Self> {
        let (_, model, _) = PRESETS.iter().find(|(n, _, _)| *n == name)?;
        let model = model();
        // tiny: at the same rays seen (a step's time is linear in its rays), 64 rays per step
        // learned more than 128 on four real captures and the built-in scene, and 32 at lr
        // 2e-3 more than 64 at 3e-3 on all of them; 32 at 3e-3 (and 64 at 5e-3) failed
        // mary_rose. docs/PERFORMANCE.md, "Settings across captures".
        let (n_rand, lr) = match (schedule, name) {
            (Schedule::Default, "tiny") => (32, 2e-3),
            _ => (1024, 5e-4),
        };
        // Rays from every image learned more than one image's on every real capture measured
        // (docs/PERFORMANCE.md, "Settings across captures").
        let rays_from = match schedule {
            Schedule::Default => RaySource::All,
            Schedule::Official => RaySource::Image,
        };
        Some(Self {
            preset: name.into(),
            schedule,
            model,
            n_rand,
            rays_from,
            iters: None,
            lr,
            lrate_decay_factor: 0.1,
            lrate_decay_steps: 50_000_000.0,
            lr_decay: match schedule {
                Schedule::Default => LrDecay::Horizon {
                    to: DEFAULT_DECAY_TO,
                    from: DEFAULT_DECAY_FROM,
                },
                Schedule::Official => LrDecay::Official,
            },
            minutes: None,
            seed: 777,
            checkpoint_every: 100,
            // Every 100 steps, or every EVAL_EVERY_RAYS rays where steps are smaller, so small
            // steps do not double the evaluations' share of the wall clock.
            eval_every: (EVAL_EVERY_RAYS / n_rand as u64).max(100),
            min_depth: 1e-4,
            recorded: None,
            numeric: NumericMode::Robust,
            grid: GridConfig::default(),
            early_stop: 0.0,
            segment: default_segment(),
            sum_groups: 1,
        })
    }

    /// The steps of a preset's run without a time budget ([`PRESETS`]); None for a name that
    /// is not a preset.
    pub fn preset_steps(name: &str) -> Option<u64> {
        PRESETS
            .iter()
            .find(|(n, _, _)| *n == name)
            .map(|(_, _, steps)| *steps)
    }

    /// The step count the run stops at: `iters` where given; else none with a time budget
    /// (`u64::MAX`: the deadline ends the run, which 32-ray steps on a fast device would
    /// otherwise outlast), else the preset's step count. A run that has none of the three is
    /// refused by [`Self::validate`] (`u64::MAX` here).
    pub fn step_cap(&self) -> u64 {
        self.horizon_steps().unwrap_or(u64::MAX)
    }

    /// [`Self::step_cap`], or None where the settings give no horizon at all.
    fn horizon_steps(&self) -> Option<u64> {
        match (self.iters, self.minutes) {
            (Some(n), _) => Some(n),
            (None, Some(_)) => Some(u64::MAX),
            (None, None) => Self::preset_steps(&self.preset),
        }
    }

    /// Checks the settings a run cannot start with.
    pub fn validate(&self) -> Result<(), RenderError> {
        let bad = |s: Setting, v: String, why: &str| Err(RenderError::setting(s, v, why));
        if self.sum_groups == 0 {
            return bad(
                Setting::SumGroups,
                "0".into(),
                "a step is at least one group",
            );
        }
        if self.n_rand == 0 {
            return bad(
                Setting::Rays,
                "0".into(),
                "a training step needs at least one ray",
            );
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad(
                Setting::Lr,
                self.lr.to_string(),
                "the learning rate must be a finite number > 0",
            );
        }
        match self.horizon_steps() {
            Some(0) => return bad(Setting::Iters, "0".into(), "at least one step"),
            None => {
                return bad(
                    Setting::Iters,
                    "none".into(),
                    "a run that is not a preset's needs a step count or a time budget (minutes)",
                )
            }
            _ => {}
        }
        if !(self.lrate_decay_factor.is_finite() && self.lrate_decay_factor > 0.0)
            || !(self.lrate_decay_steps.is_finite() && self.lrate_decay_steps > 0.0)
        {
            return bad(
                Setting::Config("lrate_decay_factor / lrate_decay_steps"),
                String::new(),
                "must be finite and > 0",
            );
        }
        if !(self.min_depth.is_finite() && self.min_depth >= 0.0) {
            return bad(
                Setting::Config("min_depth"),
                self.min_depth.to_string(),
                "must be finite and ≥ 0",
            );
        }
        if let LrDecay::Horizon { to, from } = self.lr_decay {
            if !(to.is_finite() && to > 0.0 && to <= 1.0) {
                return bad(
                    Setting::Config("lr_decay.horizon.to"),
                    to.to_string(),
                    "must be in (0, 1]",
                );
            }
            if !(from.is_finite() && (0.0..1.0).contains(&from)) {
                return bad(
                    Setting::Config("lr_decay.horizon.from"),
                    from.to_string(),
                    "must be in [0, 1)",
                );
            }
        }
        if let Some(m) = self.minutes {
            if !(m.is_finite() && m > 0.0) {
                return bad(
                    Setting::Minutes,
                    m.to_string(),
                    "must be a finite number > 0",
                );
            }
        }
        crate::nerf::options::check_early_stop(self.early_stop as f32, self.segment)?;
        self.grid.validate()
    }

    /// Learning rate at `step` (0-based) after `train_seconds` of training (the run's clock,
    /// test evaluations off it; [`LrDecay`]).
    pub fn lr_at(&self, step: u64, train_seconds: f64) -> f64 {
        match self.lr_decay {
            LrDecay::Official => {
                self.lr
                    * self
                        .lrate_decay_factor
                        .powf(step as f64 / self.lrate_decay_steps)
            }
            LrDecay::Horizon { to, from } => {
                let p = self.progress(step, train_seconds);
                self.lr * to.powf(((p - from) / (1.0 - from)).max(0.0))
            }
        }
    }

    /// The share of the run's horizon done, in [0, 1]: `train_seconds / (minutes · 60)` with a
    /// time horizon, else `step / iters`.
    pub fn progress(&self, step: u64, train_seconds: f64) -> f64 {
        let p = match self.minutes {
            Some(m) => train_seconds / (m * 60.0),
            None => step as f64 / self.step_cap().max(1) as f64,
        };
        p.clamp(0.0, 1.0)
    }
}

/// A run file that cannot be read, written or used: the error names it.
pub(crate) fn opt_err(path: &std::path::Path, e: impl std::fmt::Display) -> RenderError {
    RenderError::File {
        path: path.to_path_buf(),
        why: e.to_string(),
    }
}

#[cfg(test)]
mod schedule_tests;
