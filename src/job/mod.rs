//! The jobs the command line runs, as the library's API: a camera path or a view rendered
//! ([`PathRender`], [`ViewRender`]), rays rendered level by level ([`RaysRender`]), a split
//! evaluated against its images ([`Evaluation`]), a training run ([`Training`]), the demo
//! ([`Demo`]), the render benchmark ([`bench`]) and its suite that compares machines
//! ([`suite`]). Each is a settings struct whose defaults are
//! the command line's; `run` does the job, writes what the command line writes (frames,
//! `render.json`, `eval.json`, plots) and returns what it measured. Progress and decisions go
//! to a [`Progress`] as values; the command line draws and words them, and maps a setting's
//! library name in a [`JobError`] to its flag.
//!
//! A path job's data flow: cameras → (probe → plan, in the fast mode) → frames, each checked
//! against exact rays under the plan ([`crate::nerf::job`]) → files under the folder's frames
//! record ([`crate::frames_record`]) → summary.
//!
//! ```no_run
//! use nerfpp::job::{PathRender, Quiet};
//! let ctx = nerfpp::gpu::Context::new(&Default::default())?;
//! let mut job = PathRender::new("model.safetensors", "scene/camera_path", "frames");
//! job.tuning.fast = true; // the fastest knob sets within 45 dB of exact, every frame checked
//! let done = job.run(&ctx, &Quiet)?;
//! println!("{} frames, {:.2} s each", done.rendered, done.seconds_per_frame);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod bench;
pub mod demo;
pub mod error;
pub mod eval;
pub mod path;
pub mod plan;
pub mod probe;
pub mod progress;
pub mod rays;
pub mod render;
pub mod scores;
pub mod suite;
pub mod train;
pub mod tuning;

pub use demo::{Demo, DemoSummary};
pub use error::JobError;
pub use eval::{EvalSummary, Evaluation, ViewScores};
pub use progress::{Event, Progress, Quiet};
pub use rays::RaysRender;
pub use render::{PathRender, PathSummary, ViewRender, ViewSummary};
pub use train::Training;
pub use tuning::RenderTuning;
