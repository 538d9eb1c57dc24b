//! nerfpp: NeRF++ (Zhang et al. 2020) on raw Vulkan.
//!
//! Data flow (forward): rays → samples (fg depths in the unit sphere, bg inverse radii outside it)
//! → positional encoding → fused MLP → compositing (Eq. 4) → image. Every GPU stage has an f64
//! CPU twin in [`reference`](mod@reference); [`nerf`] holds the GPU pipeline, [`gpu`] the Vulkan layer.
//!
//! Errors are typed per module and self-contained: a variant that wraps an I/O or parse error
//! quotes it in its message and keeps it in a `cause` field, not as `Error::source`, so a chain
//! printed with `{:#}` (the CLI's) names every cause once.

pub mod abi;
pub mod bench;
pub mod contact_sheet;
pub mod frames_record;
pub mod gpu;
pub mod image_io;
pub mod io;
pub mod job;
pub mod kernels;
pub mod lock;
pub mod metrics;
pub mod model;
pub mod nerf;
pub mod output;

pub mod plot;
pub mod rays;
pub mod rays_json;
pub mod reference;
pub mod scene;
pub mod train;
pub mod video;
