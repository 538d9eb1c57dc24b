//! What a training run is told (how long, which path) and what each of its steps reports.

use serde::Serialize;

/// What one iteration reports (also one line of `metrics.jsonl`).
#[derive(Clone, Debug, Serialize)]
pub struct StepReport {
    pub step: u64,
    pub seconds: f64,
    pub loss: Vec<f64>,
    pub psnr: Vec<f64>,
    pub lr: f64,
    pub rays_per_s: f64,
    /// Rays per submission of this step ([`crate::nerf::train_step::Trainer::chunk_rays`]).
    pub chunk: usize,
    /// Share of the step's samples its forward evaluated (below 1 with an occupancy grid).
    pub evaluated: f64,
    /// Share of the step's seconds spent moving gradients and parameters between the host
    /// and the devices and adding the groups up (runs of several devices or sum groups).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub exchange: Option<f64>,
    /// Seconds the test evaluations of this leg took so far (off the `--minutes` clock;
    /// `seconds` is wall-clock and includes them).
    pub eval_seconds: f64,
    /// The run's training clock after this step: every leg's seconds less their test
    /// evaluations (what `--minutes` counts).
    pub clock: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub test_psnr: Option<f64>,
}

/// How long to run.
#[derive(Clone, Debug, Default)]
pub struct LoopOptions {
    /// Stop once the run has trained this many minutes (checkpointing first): wall-clock time
    /// less the periodic test evaluations, summed over the run's legs (the clock is saved in
    /// each checkpoint); the learning rate of [`super::LrDecay::Horizon`] decays to it. A
    /// resume without it keeps the run's recorded horizon.
    pub minutes: Option<f64>,
    /// Stop this leg after this many steps (checkpointing first), as a scheduler's time slice
    /// or a kill after that checkpoint would: the run's horizon stays its `iters`.
    pub stop_after: Option<u64>,
    /// Continue from `model.safetensors` + `optim.safetensors` in the run folder.
    pub resume: bool,
    /// MLP path of the weight gradients (`--mlp`; see [`crate::nerf::train_step::Trainer::with_options`]).
    pub mlp: crate::nerf::MlpChoice,
    /// Rays per submission (`--train-chunk`; None: chosen from the device, see
    /// [`crate::nerf::train_step::TrainChunk`]). Never changes the result.
    pub train_chunk: Option<usize>,
}
