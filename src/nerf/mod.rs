//! The GPU NeRF++ pipeline: the parameter arena ([`params`]) and the forward renderer
//! ([`renderer`]): rays → samples → encoding → fused MLP → compositing.

pub mod coopmat;
pub mod forward;
pub mod occupancy;
pub mod params;
pub mod renderer;
pub mod train_layout;
pub mod trainer;

pub use renderer::{check_rays, BgPdf, MlpChoice, MlpTile, RenderError, RenderOptions, Renderer};
