//! The GPU NeRF++ pipeline: the parameter arena ([`params`]), one level's forward list
//! ([`forward`]: rays → samples → encoding → fused MLP → compositing) and its mirror
//! ([`backward`]), the optimiser ([`adam`]), the renderer ([`renderer`]) and the trainer
//! ([`train_step`]: one training step on the device; the run around it is [`crate::train`]); the knobs that leave work out ([`occupancy`], [`lattice`]), `--fast`'s probe
//! ([`fast`], [`probe_rays`]) and the checked render job ([`job`], [`check`]).

pub mod adam;
pub mod backward;
pub mod check;
pub mod coopmat;
pub mod data_parallel;
pub mod error;
pub mod fast;
pub mod forward;
pub mod job;
pub mod lattice;
pub mod level_buffers;
pub mod occupancy;
pub mod options;
pub mod params;
pub mod pixel_interp;
pub mod probe_rays;
pub mod renderer;
pub mod train_step;

pub use error::{RenderError, Setting};
pub use options::{check_rays, BgPdf, MlpChoice, MlpTile, RenderOptions};
pub use renderer::Renderer;
