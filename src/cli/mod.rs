//! Command-line interface: the commands and their argument structs live here, the flags' value
//! types in [`values`]; one module per subcommand.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

pub mod bench;
mod bench_suite;
pub mod demo;
mod devices;
pub mod errors;
pub mod eval;
pub mod import_model;
pub mod info;
pub mod lavapipe;
mod progress;
pub mod render;
pub mod render_rays;
pub mod scene;
mod shard;
pub mod train;
mod tuning;
pub mod values;
pub mod video;

use values::{interp_tolerance, positive, positive_seconds};
pub use values::{parse_rgb, FormatArg, MlpArg, NumericArg, PathFormat, RaySourceArg, ScheduleArg};

pub use tuning::RenderTuning;

#[derive(Parser, Debug)]
#[command(name = "nerfpp", version, about = "NeRF++ on Vulkan: render, evaluate and benchmark NeRF++ models on any Vulkan device (lavapipe included)", long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// The main job: render the built-in scene's camera path with the bundled nerfpp-trained
    /// model, evaluate against the exact ground truth, print PSNR/SSIM/time and where images are.
    Demo(DemoArgs),
    /// List Vulkan devices: driver, subgroup size, shared memory, fp16, cooperative-matrix shapes.
    Info(InfoArgs),
    /// Render rays given as JSON through every cascade level; output uses the oracle's key names.
    RenderRays(RenderRaysArgs),
    /// Render one view (--intrinsics/--pose) to a PNG, or every camera of a path (--path) to a
    /// folder of frames, headless.
    Render(RenderArgs),
    /// Render each view of a split and compare with its image: PSNR, SSIM (masked where masks
    /// exist), seconds per image; a table and eval.json.
    Eval(EvalArgs),
    /// Measure forward render throughput (rays/s) for a model or a preset with random weights.
    Bench(BenchArgs),
    /// Read a posed capture (NeRF++, cam_dict, Blender/instant-ngp, LLFF, COLMAP) and write a
    /// normalised NeRF++ layout plus scene.json.
    Import(ImportArgs),
    /// Summarise a dataset (counts, resolutions, camera radii, warnings) and plot its cameras.
    Inspect(InspectArgs),
    /// Write a NeRF++ camera_path: orbit/spiral around the cameras' axis, or interpolate key views.
    Path(PathArgs),
    /// Generate the built-in scene: exact ray-traced 360° unbounded scene with depth and masks.
    Synth(SynthArgs),
    /// Assemble the colour frames a render folder's frames.json lists as finished, in path
    /// order, into an H.264 MP4 through ffmpeg, one frame at a time (e.g. after sharded renders).
    Video(VideoArgs),
    /// Convert an official NeRF++ checkpoint (model_NNNNNN.pth) to a nerfpp model file, and
    /// optionally into a run folder that `train --resume` continues with its Adam state.
    ImportModel(ImportModelArgs),
    /// Train a NeRF++ model on a NeRF++-layout dataset (the official two-level loop, on the GPU).
    Train(TrainArgs),
}

#[derive(Args, Debug)]
pub struct VideoArgs {
    /// The folder `render --path` wrote.
    pub frames: PathBuf,
    /// The video file (MP4, H.264).
    #[arg(long)]
    pub out: PathBuf,
    /// Frames per second.
    #[arg(long, default_value_t = 24.0)]
    pub fps: f64,
}

#[derive(Args, Debug)]
pub struct ImportModelArgs {
    /// The official checkpoint: `model_NNNNNN.pth` as `ddp_train_nerf.py` saves it (torch zip
    /// container or the legacy pre-1.6 stream). Every `--model` also takes it directly.
    pub checkpoint: PathBuf,
    /// The nerfpp model file to write (safetensors; the architecture in its metadata).
    #[arg(long)]
    pub out: PathBuf,
    /// The official `args.txt` with the architecture (default: the one beside the
    /// checkpoint; without one it is inferred from the shapes, the sample counts defaulted).
    #[arg(long)]
    pub args: Option<PathBuf>,
    /// Also make this folder a nerfpp run at the checkpoint's step (its Adam moments, the
    /// official learning-rate schedule and rays per step): `nerfpp train --data D --out DIR
    /// --resume` continues the official run.
    #[arg(long)]
    pub run: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Dataset in the NeRF++ layout (`nerfpp import` writes one); cameras inside the unit sphere.
    #[arg(long)]
    pub data: PathBuf,
    /// Run folder: model.safetensors (the latest model), train.json (the run's settings),
    /// metrics.jsonl, checkpoint.json (the committed checkpoint) and checkpoints/.
    #[arg(long)]
    pub out: PathBuf,
    /// tiny (4x64, γ6/γ2, 16+32), small (6x128, γ8/γ4, 32+64) or paper (8x256, γ10/γ4, 64+128).
    /// Default tiny; with --minutes (and no --config) the preset the budget suits on this
    /// device: a few seconds of training measure it, and the largest preset whose step would
    /// see 10 million rays in the minutes is taken (tiny on a CPU). A resumed run keeps its own.
    #[arg(long)]
    pub preset: Option<String>,
    /// The preset's rays per step and learning rate: `default` = what learned fastest per
    /// second in nerfpp's measurements (tiny: 32 rays at lr 2e-3; small and paper: the
    /// official values), `official` = the official loop (1,024 rays at 5e-4), for comparisons.
    /// --rays and --lr override either.
    #[arg(long, value_enum)]
    pub schedule: Option<ScheduleArg>,
    /// JSON object overriding config fields (see train.json of a run for the names).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Total iterations (stop there; a resumed run continues to it). Default: the preset's
    /// (tiny 5,000, small 50,000, paper 500,000), or no cap with --minutes (the deadline ends
    /// the run).
    #[arg(long)]
    pub iters: Option<u64>,
    /// Training budget in minutes for the whole run (checkpoints, then stops; a resumed run
    /// continues the clock saved in its checkpoint, and keeps its recorded budget unless this
    /// is given again). The default schedule's learning rate decays towards this deadline
    /// (without it, towards --iters). The periodic test evaluations are off this clock
    /// (metrics.jsonl: `seconds` is wall-clock, `eval_seconds` what the evaluations took), and
    /// so is the kernels' first dispatch before step 1 (a driver may compile them then:
    /// lavapipe with a cold shader cache takes about a minute).
    #[arg(long)]
    pub minutes: Option<f64>,
    /// Continue from the run folder's last checkpoint with the run's own settings (train.json):
    /// a flag that changes the result (--rays, --lr, --seed, --numeric, the model) is an error;
    /// --iters, --minutes, --checkpoint-every and --eval-every may change. Without a
    /// checkpoint in the folder, a new run starts.
    #[arg(long)]
    pub resume: bool,
    /// Rays per iteration (official N_rand; the preset's schedule sets the default).
    #[arg(long)]
    pub rays: Option<usize>,
    /// Where a step's rays come from: `image` = distinct pixels of one random training image
    /// (the official loop), `all` = distinct pixels drawn from every training image together
    /// (the preset's schedule sets the default).
    #[arg(long, value_enum)]
    pub rays_from: Option<RaySourceArg>,
    /// Adam learning rate (official 5e-4; the preset's schedule sets the default).
    #[arg(long)]
    pub lr: Option<f64>,
    /// Seed of the ray batches, stratified jitter and importance samples (a run is reproducible).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Numeric mode of sampling, forward and backward (default robust; `official` reproduces
    /// the official arithmetic and its mirrored background pdf). Stored in the model file.
    #[arg(long, value_enum)]
    pub numeric: Option<NumericArg>,
    /// Checkpoint (model + optimizer state, atomically) every K steps.
    #[arg(long)]
    pub checkpoint_every: Option<u64>,
    /// Held-out test-view PSNR every K steps (0: never; default 100, or every 6,400 rays
    /// where a step has fewer than 64: tiny's 32-ray steps every 200).
    #[arg(long)]
    pub eval_every: Option<u64>,
    /// Backward path: `auto` takes the cooperative-matrix fp16 kernels (backward MLP and weight
    /// gradients; fp32 sums, fp16 range kept by power-of-two scaling) on a GPU that lists a
    /// usable VK_KHR_cooperative_matrix shape, else the portable fp32 kernels; `portable` /
    /// `coopmat` force one. The forward pass that records the activations stays fp32.
    #[arg(long, value_enum, default_value = "auto")]
    pub mlp: MlpArg,
    /// Rays per submission: a step's rays are recorded in chunks of this many, their gradients
    /// added up (the same gradient, bit for bit, at any chunk), so device memory is bounded by
    /// the chunk, not by --rays. A multiple of the model's weight-gradient block (the error
    /// names it), at most --rays. Default: chosen per step, at most 1 GiB of buffers (a
    /// quarter of the device's memory if less), sized so one submission takes about 2 s.
    /// May change on --resume.
    #[arg(long, value_name = "RAYS")]
    pub train_chunk: Option<usize>,
    /// Devices every step is spread over (data-parallel): indices or names as `nerfpp info`
    /// lists them, comma-separated (one named twice is two logical devices on it), or `all`.
    /// Each step's gradient is summed in --sum-groups groups, so the model is the same, bit for
    /// bit, on any number of devices of one kind, and a run may resume on another number. The
    /// first device holds the optimiser and renders the test views. Takes the place of
    /// --device (and NERFPP_DEVICE). Default: --device alone.
    #[arg(long, env = "NERFPP_DEVICES", value_name = "LIST")]
    pub devices: Option<String>,
    /// Groups a step's rays are cut into, each group's gradient summed from zero and the groups
    /// added in order (the sum --devices spreads; each device takes whole groups, in proportion
    /// to its measured speed). Default: 1, or the number of --devices for a new run. Recorded
    /// in train.json; a resume keeps it. At most --rays over the model's weight-gradient block.
    #[arg(long, value_name = "N")]
    pub sum_groups: Option<usize>,
    /// A bounded scene: no background network; the foreground is composited over this constant
    /// colour (white, black or r,g,b in [0, 1]), and RGBA training images over the same colour.
    /// Such a run also trains with the occupancy grid unless --grid says otherwise (64³ from step
    /// 100, every 50 steps; --grid 0 turns it off). Default: the paper's background NeRF (RGBA
    /// images over white). A resumed run keeps its own.
    #[arg(long, value_name = "COLOUR")]
    pub background: Option<String>,
    /// Early ray termination in the last level: a ray's samples, in segments of --segment per
    /// ray near to far (foreground, then background), get no MLP work forward or backward once
    /// its transmittance in front of them is below this (0 = off, the default; e.g. 0.01).
    #[arg(long, value_name = "EPS")]
    pub early_stop: Option<f64>,
    /// Samples per ray and segment of --early-stop.
    #[arg(long, value_name = "N")]
    pub segment: Option<u32>,
    /// Occupancy-guided training: foreground grid cells per axis (4–256; the background's is a
    /// quarter; 0 = off). From --grid-warmup on, every --grid-every steps, the grids are rebuilt
    /// from the nets' own density, and samples in cells a ray crossing them would collect less
    /// than --grid-alpha opacity from get no MLP work, forward or backward. Saved in each
    /// checkpoint; a resumed run continues with its grid.
    #[arg(long, value_name = "RES")]
    pub grid: Option<u32>,
    /// Steps before the first grid (the nets' density means nothing at initialisation).
    #[arg(long, value_name = "STEPS")]
    pub grid_warmup: Option<u64>,
    /// Steps between grid rebuilds.
    #[arg(long, value_name = "STEPS")]
    pub grid_every: Option<u64>,
    /// Opacity over one cell below which the cell is clear, in (0, 1).
    #[arg(long, value_name = "ALPHA")]
    pub grid_alpha: Option<f64>,
    #[command(flatten)]
    pub device: DeviceArgs,
}

#[derive(Args, Debug)]
pub struct ImportArgs {
    /// Capture folder (or its transforms*.json / cam_dict_norm.json / poses_bounds.npy).
    pub src: PathBuf,
    #[arg(long, value_enum, default_value = "auto")]
    pub format: FormatArg,
    /// Output folder for the NeRF++ layout.
    #[arg(long)]
    pub out: PathBuf,
    /// Integer image downscale (intrinsics scaled alike; area resampling).
    #[arg(long, default_value_t = 1)]
    pub downscale: usize,
    /// Normalise as the official normalize_cam_dict: mean camera centre → origin, farthest camera
    /// at target_radius / 1.1. The default for every format whose cameras are not already
    /// NeRF++-normalised (Blender, instant-ngp, LLFF, COLMAP); this flag forces it for the
    /// NeRF++ layout and cam_dict_norm.json too.
    #[arg(long, conflicts_with = "no_normalize")]
    pub normalize: bool,
    /// Keep the capture's own frame (cameras must then already lie inside the unit sphere).
    #[arg(long)]
    pub no_normalize: bool,
    #[arg(long, default_value_t = 1.0)]
    pub target_radius: f64,
    /// Background colour RGBA images are composited on: white, black or r,g,b in [0, 1].
    #[arg(long, default_value = "1,1,1")]
    pub background: String,
    /// Replace OUT if it exists and is not empty: its whole content goes, and the new folder
    /// takes its place in one rename once it is complete (without this flag such an OUT is an
    /// error; nothing is ever merged into older output).
    #[arg(long, visible_alias = "force")]
    pub overwrite: bool,
}

#[derive(Args, Debug)]
pub struct InspectArgs {
    /// Dataset folder (any format `import` reads).
    pub dir: PathBuf,
    /// Camera plot PNG (default: DIR/cameras.png).
    #[arg(long)]
    pub plot: Option<PathBuf>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PathKind {
    Orbit,
    Spiral,
    Interpolate,
}

#[derive(Args, Debug)]
pub struct PathArgs {
    #[arg(value_enum)]
    pub kind: PathKind,
    /// Dataset whose train cameras define the axis, radius, intrinsics (and the key views).
    #[arg(long)]
    pub data: PathBuf,
    /// Output folder: OUT/camera_path/{pose,intrinsics}/.
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = 60, value_parser = positive)]
    pub frames: usize,
    /// Orbit radius relative to the cameras' mean radius around the axis.
    #[arg(long, default_value_t = 1.0)]
    pub radius_scale: f64,
    /// Key views for `interpolate` (train view names, in order).
    #[arg(long, value_delimiter = ',')]
    pub keys: Vec<String>,
    /// `nerfpp`: OUT/camera_path/{pose,intrinsics}/; `nerfstudio`: OUT as nerfstudio's
    /// camera_path.json (OpenGL axes, vertical fov), in the NeRF++ frame.
    #[arg(long, value_enum, default_value = "nerfpp")]
    pub format: PathFormat,
    /// Frames per second recorded in a nerfstudio camera path.
    #[arg(long, default_value_t = 24.0)]
    pub fps: f64,
    /// Replace OUT if it exists (a folder that is not empty, or the nerfstudio file): its whole content goes, and the new folder
    /// takes its place in one rename once it is complete (without this flag such an OUT is an
    /// error; nothing is ever merged into older output).
    #[arg(long, visible_alias = "force")]
    pub overwrite: bool,
}

#[derive(Args, Debug)]
pub struct SynthArgs {
    /// Output folder for the NeRF++ layout (train, test, camera_path) with depth/ and mask/.
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = 64, value_parser = positive)]
    pub width: usize,
    #[arg(long, default_value_t = 48, value_parser = positive)]
    pub height: usize,
    /// Training views (at least 1).
    #[arg(long, default_value_t = 32, value_parser = positive)]
    pub train: usize,
    /// Held-out views (0: no test split).
    #[arg(long, default_value_t = 8)]
    pub test: usize,
    /// Camera-path frames (0: no camera_path split).
    #[arg(long, default_value_t = 24)]
    pub path: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Replace OUT if it exists and is not empty: its whole content goes, and the new folder
    /// takes its place in one rename once it is complete (without this flag such an OUT is an
    /// error; nothing is ever merged into older output).
    #[arg(long, visible_alias = "force")]
    pub overwrite: bool,
}

/// Which Vulkan device to use and whether to validate.
#[derive(Args, Debug, Clone)]
pub struct DeviceArgs {
    /// Device index (see `nerfpp info`) or a substring of its name. Default: first discrete GPU,
    /// else integrated, else CPU (lavapipe).
    #[arg(long, env = "NERFPP_DEVICE", global = true)]
    pub device: Option<String>,
    /// Enable the Khronos validation layer (needs vulkan-validationlayers).
    #[arg(long, env = "NERFPP_VALIDATION", global = true, action = clap::ArgAction::SetTrue, value_parser = clap::builder::BoolishValueParser::new())]
    pub validation: bool,
}

#[derive(Args, Debug)]
pub struct InfoArgs {
    #[command(flatten)]
    pub device: DeviceArgs,
}

#[derive(Args, Debug)]
pub struct RenderRaysArgs {
    /// Model file (safetensors, official parameter names).
    #[arg(long)]
    pub model: PathBuf,
    /// Rays JSON: {"ray_o": [[x,y,z],…], "ray_d": [[x,y,z],…], "min_depth": 1e-4 or [..]}.
    #[arg(long)]
    pub rays: PathBuf,
    /// Output JSON: {"levels": [coarse, fine]} with rgb, fg_rgb, bg_rgb, fg_depth, bg_depth, bg_lambda.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write per-sample fg_z_vals, bg_z_vals, fg_weights, bg_weights and fg_z_max.
    #[arg(long)]
    pub debug: bool,
    /// Render with the f64 CPU twin instead of the GPU (slow; the readable reference).
    #[arg(long)]
    pub cpu_reference: bool,
    #[command(flatten)]
    pub tuning: RenderTuning,
    #[command(flatten)]
    pub device: DeviceArgs,
}

#[derive(Args, Debug)]
pub struct RenderArgs {
    /// Model file (safetensors, official parameter names).
    #[arg(long)]
    pub model: PathBuf,
    /// Single view: intrinsics, 4x4 row-major text (NeRF++ `intrinsics/*.txt`).
    #[arg(long, conflicts_with = "path", requires = "pose")]
    pub intrinsics: Option<PathBuf>,
    /// Single view: camera-to-world pose, 4x4 row-major text, OpenCV axes (NeRF++ `pose/*.txt`).
    #[arg(long, conflicts_with = "path", requires = "intrinsics")]
    pub pose: Option<PathBuf>,
    /// Camera path: a NeRF++ dataset folder (its `--split`), a split folder itself
    /// (intrinsics/ + pose/, e.g. DATA/camera_path), a nerfstudio camera_path.json, or a path
    /// JSON {"width": W, "height": H, "frames": [{"intrinsics": [16], "c2w": [16]}, ...]}.
    #[arg(long)]
    pub path: Option<PathBuf>,
    /// Split of a dataset folder to render.
    #[arg(long, default_value = "camera_path")]
    pub split: String,
    /// With a nerfstudio camera_path.json: nerfstudio's dataparser_transforms.json, to take
    /// the path from nerfstudio's world back to the capture's frame.
    #[arg(long)]
    pub path_transform: Option<PathBuf>,
    /// With a nerfstudio camera_path.json: the target dataset's scene.json (what `nerfpp
    /// import` normalised by), to move the path into the NeRF++-normalised frame.
    #[arg(long)]
    pub path_scene: Option<PathBuf>,
    /// Image size (single view: required; path: overrides the cameras' size, intrinsics rescaled).
    #[arg(long)]
    pub width: Option<usize>,
    #[arg(long)]
    pub height: Option<usize>,
    /// Path: scale every camera's resolution by this factor (intrinsics rescaled).
    #[arg(long)]
    pub scale: Option<f64>,
    /// Outputs (path mode), one file per output and frame: rgb → NAME.png, fg → NAME_fg.png,
    /// bg → NAME_bg.png (8-bit); depth → NAME_depth.exr (expected fg z-depth), bg_lambda →
    /// NAME_bg_lambda.exr, weights_sum → NAME_weights_sum.exr (fg opacity), float OpenEXR.
    /// Only what is asked for is computed: without rgb, bg and bg_lambda no background pass runs.
    #[arg(long, value_delimiter = ',', default_value = "rgb")]
    pub outputs: Vec<String>,
    /// Re-render frames whose outputs already exist (default: skip them, so a killed run
    /// resumes). Without it, a folder whose frames came from another model or other settings
    /// (its `frames.json` says) is an error rather than a mix.
    #[arg(long, visible_alias = "overwrite")]
    pub force: bool,
    /// Render every N-th frame starting at K (`K/N`, 0 ≤ K < N), for array jobs with no
    /// coordinator. `auto`: K and N from the scheduler: Slurm (SLURM_ARRAY_TASK_ID minus
    /// SLURM_ARRAY_TASK_MIN, SLURM_ARRAY_TASK_COUNT) or a Kubernetes Indexed Job
    /// (JOB_COMPLETION_INDEX, with N from --shard-count or NERFPP_SHARD_COUNT).
    #[arg(long)]
    pub shard: Option<String>,
    /// After the path: an H.264 MP4 of its colour frames (needs ffmpeg, and `rgb` among the
    /// outputs; with several shards, run `nerfpp video` once they have all finished).
    #[arg(long)]
    pub video: Option<PathBuf>,
    /// Frames per second of `--video` (default: a nerfstudio path's own `fps`, else 24).
    #[arg(long)]
    pub fps: Option<f64>,
    /// With --path: a time budget, seconds per frame (implies --fast). The probe predicts
    /// each knob set's time per frame (its frame check included); the mildest that fits is
    /// used (the exact render if it does; the fastest if none does), and every frame's PSNR
    /// to the exact render is estimated and reported. With --min-psnr as well, a frame under
    /// that budget falls back to milder sets.
    #[arg(long, value_name = "S", value_parser = positive_seconds)]
    pub seconds_per_frame: Option<f64>,
    /// Image-space interpolation: every other pixel of each row and column is rendered, and a
    /// pixel between them is the mean of its two or four neighbours where they and the next
    /// rendered pixels out span at most TOL in every colour channel and in foreground opacity
    /// (elsewhere it is rendered too). Every frame is then checked against exact pixels and its
    /// estimated PSNR to the exact render reported, as --fast's frames are. With --fast: the
    /// tolerance every knob set of its chain is tried with, a frame under the budget falling
    /// back along them and last to the exact render without it (default 0.08; 0: none).
    #[arg(long, value_name = "TOL", value_parser = interp_tolerance, conflicts_with = "seconds_per_frame")]
    pub pixel_interp: Option<f32>,
    /// The number of shards of `--shard auto` where the scheduler does not say (Kubernetes:
    /// the Job's `completions`).
    #[arg(long, env = "NERFPP_SHARD_COUNT")]
    pub shard_count: Option<usize>,
    /// Near bound of the foreground samples.
    #[arg(long, default_value_t = 1e-4)]
    pub min_depth: f32,
    /// Output: a PNG (single view) or a folder (path).
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub tuning: RenderTuning,
    #[command(flatten)]
    pub device: DeviceArgs,
}

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Output folder: frames/ (exact), frames_fast/ (--fast), ground_truth/ and demo.json.
    #[arg(long, default_value = "nerfpp-demo")]
    pub out: PathBuf,
    /// Render only the first N frames of the path (24).
    #[arg(long)]
    pub frames: Option<usize>,
    /// A model to use instead of the bundled one (the official code's, trained on the built-in
    /// scene at 96x72).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Numeric mode (default: the model's metadata).
    #[arg(long, value_enum)]
    pub numeric: Option<NumericArg>,
    #[command(flatten)]
    pub device: DeviceArgs,
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Model file (safetensors, official parameter names).
    #[arg(long)]
    pub model: PathBuf,
    /// Dataset folder (any format `import` reads).
    #[arg(long)]
    pub data: PathBuf,
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Evaluate at most this many views (in name order).
    #[arg(long)]
    pub limit: Option<usize>,
    /// Results JSON (default: eval.json in the current folder).
    #[arg(long, default_value = "eval.json")]
    pub json: PathBuf,
    /// Also write side-by-side (ground truth | render | 4x error) PNGs here.
    #[arg(long)]
    pub images: Option<PathBuf>,
    /// Background colour RGBA ground-truth images are composited on: white, black or r,g,b
    /// in [0, 1] (default: a bounded model's own background colour, else white).
    #[arg(long)]
    pub background: Option<String>,
    #[arg(long, default_value_t = 1e-4)]
    pub min_depth: f32,
    #[command(flatten)]
    pub tuning: RenderTuning,
    #[command(flatten)]
    pub device: DeviceArgs,
}

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Model to benchmark; without it, seeded random weights of `--preset` (stated as such).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Architecture for random weights: tiny (4x64, 16+32 samples) or paper (8x256, 64+128).
    #[arg(long, default_value = "tiny")]
    pub preset: String,
    /// Rays per timed render (from the official timing camera).
    #[arg(long, default_value_t = 4096)]
    pub rays: usize,
    /// Timed repeats after one warm-up (the median is reported).
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    /// Frame size for the seconds-per-frame estimate (extrapolated from the timed rays).
    #[arg(long, default_value_t = 1280)]
    pub width: usize,
    #[arg(long, default_value_t = 720)]
    pub height: usize,
    /// Also write the results as JSON here (with --suite: the report, default
    /// bench_suite.json).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Run the fixed suite that compares machines instead: the official-trained tiny model of
    /// the built-in scene and a paper-configuration model (seeded random weights), each exact
    /// and with --fast, on the same rays of the built-in scene's camera path; prints a table and
    /// writes one self-describing JSON report (device, driver, nerfpp version and commit, MLP
    /// path and tile, GFLOP/s and share of the device's multiply-add ceiling, rays/s, seconds
    /// per 1280x720 frame, PSNR to exact). A few minutes on a CPU.
    #[arg(long, conflicts_with_all = ["model", "knobs", "compare"])]
    pub suite: bool,
    /// Put two or more --suite reports side by side: a markdown table on stdout and a bar chart
    /// (--chart). Reports of different suites (or versions, or cases) are an error naming the
    /// difference. Opens no device.
    #[arg(long, num_args = 2.., value_name = "REPORT.json")]
    pub compare: Vec<PathBuf>,
    /// Where --compare draws its bar chart (PNG).
    #[arg(long, default_value = "bench_compare.png")]
    pub chart: PathBuf,
    /// Also time every speed knob (samples per level, last level only, tile size, MLP tile shape,
    /// numeric mode) on one frame, with its error against the dense fp32 reference (4x the
    /// samples per level).
    #[arg(long)]
    pub knobs: bool,
    /// The device's dense fp16 peak in TFLOP/s (e.g. 989 for an H100 SXM), to report the MLPs'
    /// achieved arithmetic as a fraction of it; Vulkan does not expose the peak.
    #[arg(long)]
    pub peak_tflops: Option<f64>,
    /// Where the knob table's error-vs-time plot goes (PNG; with --knobs).
    #[arg(long, default_value = "bench_knobs.png")]
    pub plot: PathBuf,
    /// Frame size of the knob table (small: the reference is 4x the samples).
    #[arg(long, default_value_t = 48)]
    pub knob_width: usize,
    #[arg(long, default_value_t = 36)]
    pub knob_height: usize,
    #[command(flatten)]
    pub tuning: RenderTuning,
    #[command(flatten)]
    pub device: DeviceArgs,
}

#[cfg(test)]
mod help_tests;
#[cfg(test)]
mod reference_tests;
