//! The renderer's and the trainer's errors: typed, each naming what it is about. A setting is
//! named as the library names it ([`Setting`]); the command line maps it to its flag.

use crate::gpu::GpuError;
use crate::nerf::params::Unsupported;

/// A setting of a render or a training run, by the name the library gives it (the field that
/// holds it); the command line maps each to the flag that sets it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Setting {
    TileRays,
    SpentBelow,
    StopBelow,
    Segment,
    EmptyBelow,
    EmptyBelowBg,
    EmptyGrid,
    AdaptiveSamples,
    CoarseLattice,
    MinPsnr,
    Mlp,
    MlpSpt,
    MlpAcc,
    MlpUnroll,
    Rays,
    TrainChunk,
    /// Groups a data-parallel step is cut into (the gradient sum's definition).
    SumGroups,
    /// The devices a step is spread over.
    Devices,
    Lr,
    Iters,
    Minutes,
    Grid,
    GridEvery,
    GridAlpha,
    /// Continuing a run (what it was started with must hold).
    Resume,
    /// Samples per cascade level of a render (the model's own unless given).
    Samples,
    /// The outputs of a path job's frames.
    Outputs,
    /// A single view's width and height.
    Size,
    /// The scale of a path's frame sizes.
    Scale,
    /// Which shard of an array job a process renders.
    Shard,
    /// How many frames of its path the demo renders.
    Frames,
    /// The model preset of a benchmark.
    Preset,
    /// A field of a training configuration that no flag sets.
    Config(&'static str),
}

impl Setting {
    /// The library's name: the field of [`RenderOptions`] or of the training configuration.
    pub fn name(self) -> &'static str {
        match self {
            Setting::TileRays => "tile_rays",
            Setting::SpentBelow => "spent_below",
            Setting::StopBelow => "stop_below",
            Setting::Segment => "segment",
            Setting::EmptyBelow => "empty_below",
            Setting::EmptyBelowBg => "empty_below_bg",
            Setting::EmptyGrid => "empty_grid",
            Setting::AdaptiveSamples => "adaptive",
            Setting::CoarseLattice => "coarse_lattice",
            Setting::MinPsnr => "min_psnr",
            Setting::Mlp => "mlp",
            Setting::MlpSpt => "mlp_spt",
            Setting::MlpAcc => "mlp_acc",
            Setting::MlpUnroll => "mlp_unroll",
            Setting::Rays => "n_rand",
            Setting::TrainChunk => "train_chunk",
            Setting::SumGroups => "sum_groups",
            Setting::Devices => "devices",
            Setting::Lr => "lr",
            Setting::Iters => "iters",
            Setting::Minutes => "minutes",
            Setting::Grid => "grid.res",
            Setting::GridEvery => "grid.every",
            Setting::GridAlpha => "grid.alpha",
            Setting::Resume => "resume",
            Setting::Samples => "samples",
            Setting::Outputs => "outputs",
            Setting::Size => "width/height",
            Setting::Scale => "scale",
            Setting::Shard => "shard",
            Setting::Frames => "frames",
            Setting::Preset => "preset",
            Setting::Config(field) => field,
        }
    }
}

impl std::fmt::Display for Setting {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// `setting value: why` (the value left out where there is none to show).
fn setting_message(setting: &Setting, value: &str, why: &str) -> String {
    if value.is_empty() {
        format!("{setting}: {why}")
    } else {
        format!("{setting} {value}: {why}")
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error(transparent)]
    Gpu(#[from] GpuError),
    #[error(transparent)]
    Unsupported(#[from] Unsupported),
    #[error("ray {index}: {reason}")]
    BadRay { index: usize, reason: String },
    #[error(transparent)]
    Lock(#[from] crate::lock::LockError),
    #[error(transparent)]
    Metric(#[from] crate::metrics::MetricError),
    /// A model file (its reader names the file and the tensor).
    #[error(transparent)]
    Model(#[from] crate::model::ModelError),
    /// A file of a run (checkpoint, optimizer state, settings, manifest) that cannot be read,
    /// written or used, and why.
    #[error("{}: {why}", path.display())]
    File {
        path: std::path::PathBuf,
        why: String,
    },
    /// A frame of a job that could not be rendered, and why.
    #[error("camera `{name}`: {cause}")]
    Frame {
        name: String,
        cause: Box<RenderError>,
    },
    /// A render that returned no level (a model with no cascade level).
    #[error("the render returned no level")]
    NoLevel,
    /// The frame writer of a job stopped (its own error says why).
    #[error("the frame writer stopped")]
    WriterStopped,
    #[error("the frame writer thread panicked")]
    WriterPanicked,
    /// A setting that cannot be used: which, its value (empty where none applies), and why.
    #[error("{}", setting_message(.setting, .value, .why))]
    Setting {
        setting: Setting,
        value: String,
        why: String,
    },
    /// Two things that must agree do not (a caller's inputs, or a file's parts): what, and the
    /// counts.
    #[error("{what}: {got}, expected {want}")]
    Mismatch {
        what: &'static str,
        got: usize,
        want: usize,
    },
    /// A renderer asked for other numerics than it was built for.
    #[error("renderer built for {built} numerics, asked for {asked}")]
    Numerics {
        built: &'static str,
        asked: &'static str,
    },
    /// Occupancy grids whose levels or sizes do not fit the model.
    #[error("occupancy grids ({fg_levels} + {bg_levels} levels, {res}³ fg and {bg_res}⁴ bg cells) do not fit this model's {levels} levels")]
    GridShape {
        fg_levels: usize,
        bg_levels: usize,
        res: u32,
        bg_res: u32,
        levels: usize,
    },
    /// An official checkpoint imported as a run holds no optimizer state to continue from.
    #[error("the checkpoint holds no optimizer state (optim_M) to continue from")]
    NoOptimizerState,
    /// A checked render with no knob set to try.
    /// A run folder that already holds a run, where none was asked to be continued.
    #[error("{}: already holds a training run ({holds})", path.display())]
    RunExists {
        path: std::path::PathBuf,
        holds: &'static str,
    },
    #[error("a checked render needs at least one knob set")]
    EmptyPlan,
}

impl RenderError {
    /// [`RenderError::Setting`].
    pub fn setting(setting: Setting, value: impl ToString, why: impl Into<String>) -> Self {
        RenderError::Setting {
            setting,
            value: value.to_string(),
            why: why.into(),
        }
    }
}
