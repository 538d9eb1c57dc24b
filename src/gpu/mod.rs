//! The Vulkan layer: the instance ([`instance`]), devices and their features ([`adapter`]),
//! the context ([`context`], created from a [`desc::ContextDesc`]), RAII buffers ([`buffer`]),
//! pipelines built from the reflected kernel table ([`pipeline`]), recording and
//! timeline-semaphore submission ([`submit`]), and the validation messenger ([`debug`]).

pub mod adapter;
pub mod buffer;
pub mod context;
pub mod debug;
pub mod desc;
pub mod error;
pub mod instance;
pub mod newer_mesa;
pub mod pipeline;
pub mod pipeline_cache;
pub mod profile;
pub mod submit;
pub mod timestamps;
pub mod transfer;

pub use adapter::{list_devices, CoopMatShape, DeviceInfo};
pub use buffer::{Buffer, Memory};
pub use context::Context;
pub use debug::process_validation_errors;
pub use desc::{parse_bytes, ContextDesc, DEFAULT_TIMEOUT};
pub use error::{GpuError, Result};
pub use newer_mesa::{mesa_major, NewerMesa};
pub use pipeline::grid;
pub use pipeline::Pipeline;
pub use submit::Recorder;
pub use timestamps::{Profile, StageTime};
