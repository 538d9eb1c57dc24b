//! The Vulkan layer: context and device selection ([`context`]), RAII buffers ([`buffer`]),
//! pipelines built from the reflected kernel table ([`pipeline`]), recording and
//! timeline-semaphore submission ([`submit`]), and the validation messenger ([`debug`]).

pub mod buffer;
pub mod context;
pub mod debug;
pub mod error;
pub mod pipeline;
pub mod pipeline_cache;
pub mod profile;
pub mod submit;

pub use buffer::{Buffer, Memory};
pub use context::{list_devices, parse_bytes, Context, ContextDesc, CoopMatShape, DeviceInfo};
pub use debug::process_validation_errors;
pub use error::{GpuError, Result};
pub use pipeline::Pipeline;
pub use profile::{Profile, StageTime};
pub use submit::{grid, Recorder};
