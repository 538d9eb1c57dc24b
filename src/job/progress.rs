//! What a job tells its caller while it runs: progress (rays of a frame, frames written) and
//! [`Event`]s (the probe, the grids, the plan, a plot, a scored view), each a value the caller
//! words as it likes; the command line prints them in its own terms. Every method has a
//! do-nothing default, so [`Quiet`] watches nothing.

use std::path::Path;

use crate::nerf::fast::{Knobs, Probe};

/// How a job reports its progress (the command line draws bars and prints the events).
pub trait Progress: Sync {
    /// Rays of the frame being rendered: `done` of `total`.
    fn rays(&self, _done: usize, _total: usize) {}
    /// A frame's files were written.
    fn frame_written(&self) {}
    /// A line for the user (a frame that fell back to a milder knob set).
    fn note(&self, _line: &str) {}
    /// Something the job did or decided.
    fn event(&self, _event: &Event<'_>) {}
}

/// Progress nobody watches.
pub struct Quiet;
impl Progress for Quiet {}

/// What a job did or decided, as it happens.
#[derive(Debug)]
pub enum Event<'a> {
    /// The knob-set probe starts: `sets` sets on `rays` rays from `frames_probed` of the
    /// job's `frames` frames, about `share` of the exact job's rays, under `budget` dB PSNR
    /// to the exact render.
    ProbeStarted {
        sets: usize,
        rays: usize,
        frames_probed: usize,
        frames: usize,
        share: f64,
        budget: f64,
    },
    /// Knob set `done` of `of` is being probed (`done == of`: the probe is over).
    ProbeStep { done: usize, of: usize },
    /// The probe's figures ([`Probe::report`] is its table).
    Probed(&'a Probe),
    /// Occupancy grids are being built: cells per axis, σ thresholds (fg, bg) and the opacity
    /// a cell can hide (fg over a cell edge, bg over a 1/r bin).
    GridsBuilding {
        fg_cells: u32,
        bg_cells: u32,
        thresholds: [f32; 2],
        opacity: [f64; 2],
    },
    /// The occupancy grids are built: seconds, and the last level's occupied shares.
    GridsBuilt {
        seconds: f64,
        fg_occupied: f64,
        bg_occupied: f64,
    },
    /// The coarse levels' density lattices are being built (cells per axis).
    LatticesBuilding { cells: u32 },
    /// The density lattices are built.
    LatticesBuilt { seconds: f64 },
    /// A time budget chose `knobs`, predicted to take `predicted` seconds per frame (more
    /// than `seconds` where no set fits: the fastest).
    TimeBudget {
        seconds: f64,
        knobs: Knobs,
        predicted: f64,
    },
    /// The job renders exactly after its probe: the exact render fits the time budget
    /// (`by_time`), or no knob set pays.
    Exact { by_time: bool },
    /// A plot was written (`has_font`: with its text; without a TrueType font it is drawn
    /// without).
    Plot { path: &'a Path, has_font: bool },
    /// A view of an evaluation was rendered and scored: the `index`-th of `of`.
    Scored {
        row: &'a super::scores::ViewScores,
        index: usize,
        of: usize,
    },
    /// A path job's shard has `todo` frames to render and `skipped` already complete.
    Frames { todo: usize, skipped: usize },
    /// A frame of the demo's `pass` was rendered: `done` of `of`.
    PassFrame {
        pass: &'a str,
        done: usize,
        of: usize,
    },
}
